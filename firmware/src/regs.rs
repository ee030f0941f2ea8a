//! Memory-mapped registers of the STM32F405 (RM0090), read and written whole: the only
//! `unsafe` of the firmware. QEMU's netduinoplus2 maps the same USART and timers at the same
//! addresses, and ignores what it does not model (the clock tree).

/// Reads the 32-bit register at `addr`.
pub fn read(addr: u32) -> u32 {
    // SAFETY: every address passed is a peripheral register of RM0090's memory map.
    unsafe { core::ptr::read_volatile(addr as *const u32) }
}

/// Writes `value` to the 32-bit register at `addr`.
pub fn write(addr: u32, value: u32) {
    // SAFETY: as for `read`.
    unsafe { core::ptr::write_volatile(addr as *mut u32, value) }
}

/// Clears `clear` and sets `set` in the register at `addr`.
pub fn modify(addr: u32, clear: u32, set: u32) {
    write(addr, (read(addr) & !clear) | set);
}

/// Reset and clock control.
pub const RCC: u32 = 0x4002_3800;
/// AHB1 peripheral clock enable (GPIO ports).
pub const RCC_AHB1ENR: u32 = RCC + 0x30;
/// APB1 peripheral clock enable (TIM2..TIM5, TIM12).
pub const RCC_APB1ENR: u32 = RCC + 0x40;
/// APB2 peripheral clock enable (TIM1, TIM8, USART1, TIM9).
pub const RCC_APB2ENR: u32 = RCC + 0x44;

/// GPIO port `n` (0 = A) base.
pub const fn gpio(n: u32) -> u32 {
    0x4002_0000 + 0x400 * n
}

/// Puts pin `pin` of GPIO port `port` in alternate function `af`.
pub fn alternate(port: u32, pin: u32, af: u32) {
    let base = gpio(port);
    modify(base, 0b11 << (2 * pin), 0b10 << (2 * pin));
    let (afr, shift) = if pin < 8 {
        (base + 0x20, 4 * pin)
    } else {
        (base + 0x24, 4 * (pin - 8))
    };
    modify(afr, 0xF << shift, af << shift);
}

/// Makes pin `pin` of GPIO port `port` a push-pull output.
#[cfg(not(feature = "qemu"))]
pub fn output(port: u32, pin: u32) {
    modify(gpio(port), 0b11 << (2 * pin), 0b01 << (2 * pin));
}

/// Drives pin `pin` of GPIO port `port` high or low.
#[cfg(not(feature = "qemu"))]
pub fn set_pin(port: u32, pin: u32, high: bool) {
    let bit = if high { 1 << pin } else { 1 << (pin + 16) };
    write(gpio(port) + 0x18, bit);
}
