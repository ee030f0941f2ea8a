//! The free-running µs clock: TIM5, 32 bits, counting µs from its prescaler, extended to 64 bits
//! in software. Never an interrupt count: interrupts merge when the core is busy (or QEMU's host
//! is loaded), a hardware counter keeps wall time.

use crate::regs::{self, modify, read, write};

const TIM5: u32 = 0x4000_0C00;
const CR1: u32 = TIM5;
const EGR: u32 = TIM5 + 0x14;
const CNT: u32 = TIM5 + 0x24;
const PSC: u32 = TIM5 + 0x28;
const ARR: u32 = TIM5 + 0x2C;

/// The µs clock.
pub struct Clock {
    high: u64,
    last: u32,
}

impl Clock {
    /// Starts TIM5 counting µs from a timer clock of `tim_hz`.
    pub fn start(tim_hz: u32) -> Self {
        modify(regs::RCC_APB1ENR, 0, 1 << 3);
        write(PSC, tim_hz / 1_000_000 - 1);
        write(ARR, u32::MAX);
        write(EGR, 1); // load the prescaler
        write(CR1, 1);
        Clock {
            high: 0,
            last: read(CNT),
        }
    }

    /// µs since the clock started; call at least once per 71 minutes (the counter's wrap).
    pub fn now_us(&mut self) -> u64 {
        let c = read(CNT);
        if c < self.last {
            self.high += 1 << 32;
        }
        self.last = c;
        self.high + u64::from(c)
    }
}
