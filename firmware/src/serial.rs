//! USART1 to the host, 8N1, polled: PA9 TX, PA10 RX (AF7). QEMU puts its first `-serial` here.

use crate::regs::{self, alternate, modify, read, write};

const USART1: u32 = 0x4001_1000;
const SR: u32 = USART1;
const DR: u32 = USART1 + 0x04;
const BRR: u32 = USART1 + 0x08;
const CR1: u32 = USART1 + 0x0C;
const SR_RXNE: u32 = 1 << 5;
const SR_TXE: u32 = 1 << 7;
const SR_ORE: u32 = 1 << 3;

/// The host's default rate, baud (docs/rig-protocol.md: 1 000 000).
pub const BAUD: u32 = 1_000_000;

/// Turns USART1 on at [`BAUD`] from the APB2 clock `pclk2_hz` (oversampling by 16).
pub fn init(pclk2_hz: u32) {
    modify(regs::RCC_AHB1ENR, 0, 1); // GPIOA
    modify(regs::RCC_APB2ENR, 0, 1 << 4); // USART1
    alternate(0, 9, 7);
    alternate(0, 10, 7);
    write(BRR, pclk2_hz / BAUD);
    // UE, TE, RE.
    write(CR1, (1 << 13) | (1 << 3) | (1 << 2));
}

/// A received byte, if one is waiting (an overrun is cleared: its frame will fail its CRC).
pub fn try_read() -> Option<u8> {
    let sr = read(SR);
    if sr & SR_RXNE != 0 {
        Some(read(DR) as u8)
    } else {
        if sr & SR_ORE != 0 {
            let _ = read(DR);
        }
        None
    }
}

/// Sends `bytes`, waiting for room for each.
pub fn write_all(bytes: &[u8]) {
    for &b in bytes {
        while read(SR) & SR_TXE == 0 {}
        write(DR, u32::from(b));
    }
}
