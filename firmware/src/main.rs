//! The reference rig firmware: the rig core (`flexloop-rig-core`) on an STM32F405, talking the
//! rig protocol over USART1. The board build drives four H-bridges and reads four quadrature
//! encoders (`board.rs`, docs/firmware.md); the `qemu` build runs the same loop on QEMU's
//! netduinoplus2 with a motor model as the hardware (`model.rs`).

#![no_std]
#![no_main]

mod clock;
mod config;
mod regs;
mod serial;

#[cfg(not(feature = "qemu"))]
mod board;
#[cfg(not(feature = "qemu"))]
use board::Hardware;
#[cfg(feature = "qemu")]
mod model;
#[cfg(feature = "qemu")]
use model::Hardware;

use cortex_m_rt::entry;
use flexloop_rig_core::{Rig, RigHardware};
use flexloop_rig_protocol::FrameSplitter;

/// The core clock after reset (HSI, 16 MHz; this firmware keeps it): the timers' and USART1's.
const CLOCK_HZ: u32 = 16_000_000;
/// What the timer model of QEMU 7.2 counts at, whatever the clock tree says, Hz.
#[cfg(feature = "qemu")]
const TIMER_HZ: u32 = 1_000_000_000;
#[cfg(not(feature = "qemu"))]
const TIMER_HZ: u32 = CLOCK_HZ;

#[entry]
fn main() -> ! {
    serial::init(CLOCK_HZ);
    let clock = clock::Clock::start(TIMER_HZ);
    let mut hw = Hardware::new(clock);
    let Ok(mut rig) = Rig::new(config::rig_config()) else {
        // The configuration is this file's constants; a host test of the core checks its
        // rules. Outputs stay off.
        loop {
            cortex_m::asm::wfi();
        }
    };
    let mut splitter = FrameSplitter::new();
    let period = u64::from(config::PERIOD_US);
    let dt = config::SERVO_US as f64 * 1e-6;
    let start = hw.now_us();
    let (mut next_servo, mut next_period) = (start + config::SERVO_US, start + period);
    loop {
        while let Some(byte) = serial::try_read() {
            splitter.feed(&[byte], |frame| {
                rig.frame(&mut hw, frame, &mut serial::write_all);
            });
        }
        let now = hw.now_us();
        // Behind by more than a few intervals (a debugger halt): start again from now.
        if now > next_servo + 10 * config::SERVO_US {
            next_servo = now;
        }
        if now >= next_servo {
            #[cfg(feature = "qemu")]
            hw.advance(dt);
            rig.servo(&mut hw, dt);
            next_servo += config::SERVO_US;
        }
        if now >= next_period {
            rig.period(&mut hw, &mut serial::write_all);
            next_period = next_period.max(now - period) + period;
        }
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // Nothing in the loop panics on input; should anything, the outputs go off and stay off.
    Hardware::all_off();
    loop {
        cortex_m::asm::wfi();
    }
}
