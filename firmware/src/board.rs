//! The board build's hardware (STM32F405RG, docs/firmware.md has the pin map and wiring): four
//! quadrature encoders counted by timers in encoder mode (both edges of both channels: 4 counts
//! a pulse), four H-bridges driven by 20 kHz PWM with a direction pin each, the µs clock.

use crate::clock::Clock;
use crate::config::{JOINTS, JOINT_TORQUE_PER_AMP, TORQUE_LIMIT};
use crate::regs::{self, alternate, modify, output, read, set_pin, write};
use flexloop_rig_core::{Drive, JointSensors, RigHardware};

/// Encoder timers, one per joint (L1, L2, R1, R2): TIM2, TIM3, TIM4, TIM8.
const ENCODERS: [u32; JOINTS] = [0x4000_0000, 0x4000_0400, 0x4000_0800, 0x4001_0400];
/// PWM timers and channels, one per joint: TIM9 CH1, TIM9 CH2, TIM12 CH1, TIM12 CH2.
const PWM: [(u32, u32); JOINTS] = [
    (0x4001_4000, 1),
    (0x4001_4000, 2),
    (0x4000_1800, 1),
    (0x4000_1800, 2),
];
/// Direction pins (port, pin), one per joint: PB0, PB1, PB12, PB13.
const DIRECTION: [(u32, u32); JOINTS] = [(1, 0), (1, 1), (1, 12), (1, 13)];
/// PWM period in timer ticks: 16 MHz / 800 = 20 kHz, above hearing.
const PWM_TICKS: u32 = 800;
/// Velocity is the count difference over at least this long, µs.
const VELOCITY_WINDOW_US: u64 = 1000;

/// The board's timers and pins.
pub struct Hardware {
    clock: Clock,
    /// Each encoder's 16-bit counter extended to 32 bits: the last raw value and the total.
    raw: [u16; JOINTS],
    counts: [i32; JOINTS],
    /// Counts and time of the last velocity sample, and the velocity, counts/s.
    sampled: [(i32, u64); JOINTS],
    velocity: [i32; JOINTS],
    current_ma: [i16; JOINTS],
}

impl Hardware {
    /// Sets up the encoders, the PWM (duty 0) and the direction pins.
    pub fn new(clock: Clock) -> Self {
        modify(regs::RCC_AHB1ENR, 0, 0b111); // GPIOA, B, C
        modify(
            regs::RCC_APB1ENR,
            0,
            (1 << 0) | (1 << 1) | (1 << 2) | (1 << 6),
        ); // TIM2-4, 12
        modify(regs::RCC_APB2ENR, 0, (1 << 1) | (1 << 16)); // TIM8, TIM9
                                                            // Encoder inputs: TIM2 PA15/PB3 (AF1), TIM3 PA6/PA7 (AF2), TIM4 PB6/PB7 (AF2), TIM8
                                                            // PC6/PC7 (AF3).
        for (port, pin, af) in [
            (0, 15, 1),
            (1, 3, 1),
            (0, 6, 2),
            (0, 7, 2),
            (1, 6, 2),
            (1, 7, 2),
            (2, 6, 3),
            (2, 7, 3),
        ] {
            alternate(port, pin, af);
        }
        for &t in &ENCODERS {
            write(t + 0x18, 0x0101 | (0x3 << 4) | (0x3 << 12)); // CC1S = CC2S = TI, filter 3
            write(t + 0x08, 0b011); // SMCR: encoder mode 3, both edges of both inputs
            write(t + 0x2C, 0xFFFF);
            write(t, 1);
        }
        // PWM outputs: TIM9 PA2/PA3 (AF3), TIM12 PB14/PB15 (AF9).
        for (port, pin, af) in [(0, 2, 3), (0, 3, 3), (1, 14, 9), (1, 15, 9)] {
            alternate(port, pin, af);
        }
        for t in [0x4001_4000, 0x4000_1800] {
            write(t + 0x2C, PWM_TICKS - 1);
            write(
                t + 0x18,
                (0b110 << 4) | (1 << 3) | (0b110 << 12) | (1 << 11),
            ); // PWM mode 1
            write(t + 0x34, 0);
            write(t + 0x38, 0);
            write(t + 0x20, (1 << 0) | (1 << 4)); // CC1E, CC2E
            write(t + 0x14, 1);
            write(t, (1 << 7) | 1); // ARPE, CEN
        }
        for (port, pin) in DIRECTION {
            output(port, pin);
        }
        let mut hw = Hardware {
            clock,
            raw: [0; JOINTS],
            counts: [0; JOINTS],
            sampled: [(0, 0); JOINTS],
            velocity: [0; JOINTS],
            current_ma: [0; JOINTS],
        };
        for (raw, &t) in hw.raw.iter_mut().zip(&ENCODERS) {
            *raw = read(t + 0x24) as u16;
        }
        hw
    }

    /// Every PWM duty to zero (the panic handler's last act).
    pub fn all_off() {
        for (t, ch) in PWM {
            write(t + 0x30 + 4 * ch, 0);
        }
    }
}

impl RigHardware for Hardware {
    fn now_us(&mut self) -> u64 {
        self.clock.now_us()
    }
    fn sense(&mut self, joint: usize) -> JointSensors {
        let j = joint.min(JOINTS - 1);
        let raw = read(ENCODERS[j] + 0x24) as u16;
        // The counter moves less than half its range between two reads (1 ms at most apart,
        // 300 counts at the joint's top speed): the wrapped difference is the motion.
        self.counts[j] =
            self.counts[j].wrapping_add(i32::from(raw.wrapping_sub(self.raw[j]) as i16));
        self.raw[j] = raw;
        let now = self.clock.now_us();
        let (c0, t0) = self.sampled[j];
        if now - t0 >= VELOCITY_WINDOW_US {
            let dc = i64::from(self.counts[j]) - i64::from(c0);
            self.velocity[j] = (dc * 1_000_000 / (now - t0) as i64) as i32;
            self.sampled[j] = (self.counts[j], now);
        }
        JointSensors {
            counts: self.counts[j],
            velocity: self.velocity[j],
            // No current sense wired: the set-point (docs/firmware.md).
            current_ma: self.current_ma[j],
        }
    }
    fn drive(&mut self, drives: Option<&[Drive]>) {
        for j in 0..JOINTS {
            let torque = drives.and_then(|d| d.get(j)).map_or(0.0, |d| d.torque);
            // Duty in proportion to the current set-point, full duty at the torque limit.
            let share = (torque / TORQUE_LIMIT).clamp(-1.0, 1.0);
            let duty = if share >= 0.0 { share } else { -share };
            let (t, ch) = PWM[j];
            write(t + 0x30 + 4 * ch, (duty * PWM_TICKS as f64) as u32);
            let (port, pin) = DIRECTION[j];
            set_pin(port, pin, share >= 0.0);
            self.current_ma[j] = (torque / JOINT_TORQUE_PER_AMP * 1e3) as i16;
        }
    }
}
