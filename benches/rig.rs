//! Rig-bridge benchmarks (loopback TCP, `TCP_NODELAY`), as percentiles rather than means:
//!
//! - `exchange`: one command/state exchange for four joints through the protocol's codec and
//!   the bridge's transport, against a minimal rig that decodes each command and answers with a
//!   state: 20 000 exchanges after 2 000 of warm-up;
//! - `fuzz`: 10⁷ frames, each a random message encoded and then bit-flipped, byte-replaced or
//!   cut, through the frame splitter and decoder: how many corrupted frames were accepted;
//! - `soak`: the bridge driving the emulated prototype (`scenes/paper-10r.toml`) at 1 kHz for
//!   60 s (`FLEXLOOP_SOAK_SECONDS` to change): achieved rate, period deviation, longest cycle.
//!
//! `cargo bench --bench rig` runs all three; `cargo bench --bench rig -- exchange` one of them.

use flexloop_rig::protocol::{
    decode, encode, FrameSplitter, InstrumentReadings, Message, Mode, PerJoint, PerRobot,
    WireJoint, MAX_WIRE,
};
use flexloop_rig::transport::{precise_timers, sleep_until, FdTransport, RigAddress, Transport};
use flexloop_rig::{joints_of, BridgeSettings, JointCommand, RigBridge, RigPort};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn exchange() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let rig = std::thread::spawn(move || {
        precise_timers();
        let (s, _) = listener.accept().unwrap();
        s.set_nodelay(true).unwrap();
        let mut link = FdTransport::new(s);
        let mut splitter = FrameSplitter::default();
        let mut buf = [0u8; 2048];
        let mut out = [0u8; MAX_WIRE];
        loop {
            let n = match link.recv(&mut buf, Duration::from_millis(200)) {
                Ok(n) => n,
                Err(_) => return,
            };
            let mut answers = Vec::new();
            splitter.feed(&buf[..n], |f| {
                if let Ok((seq, Message::Command { targets, .. })) = decode(f) {
                    answers.push((seq, targets));
                }
            });
            for (seq, targets) in answers {
                let state = Message::State {
                    answers: seq,
                    rig_time_us: 0,
                    mode: Mode::Enabled,
                    joints: PerJoint::try_from_iter(targets.iter().map(|&position| WireJoint {
                        position,
                        velocity: 0,
                        current_ma: 100,
                        saturated: false,
                        fault: None,
                    }))
                    .unwrap(),
                    tracked: PerRobot::new(),
                    instruments: InstrumentReadings::NONE,
                };
                let n = encode(seq, &state, &mut out).unwrap();
                if link.send(&out[..n]).is_err() {
                    return;
                }
            }
        }
    });
    precise_timers();
    let s = TcpStream::connect(addr).unwrap();
    s.set_nodelay(true).unwrap();
    let mut link = FdTransport::new(s);
    let mut splitter = FrameSplitter::default();
    let mut buf = [0u8; 2048];
    let mut frame = [0u8; MAX_WIRE];
    let mut times = Vec::new();
    for i in 0..22_000u32 {
        let cmd = Message::Command {
            targets: PerJoint::from_slice(&[1000, -2000, 3000, -4000]).unwrap(),
            velocities: None,
            torques: None,
            stage: None,
        };
        let t0 = Instant::now();
        let n = encode(i, &cmd, &mut frame).unwrap();
        link.send(&frame[..n]).unwrap();
        let mut got = false;
        while !got {
            let n = link.recv(&mut buf, Duration::from_millis(100)).unwrap();
            splitter.feed(&buf[..n], |f| {
                if let Ok((_, Message::State { answers, .. })) = decode(f) {
                    got |= answers == i;
                }
            });
        }
        if i >= 2_000 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    drop(link);
    rig.join().unwrap();
    times.sort_by(f64::total_cmp);
    println!(
        "exchange (4 joints, loopback TCP): p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs over {} exchanges",
        1e6 * percentile(&times, 0.5),
        1e6 * percentile(&times, 0.99),
        1e6 * percentile(&times, 0.999),
        1e6 * times.last().unwrap(),
        times.len()
    );
}

fn fuzz() {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut accepted_bad, mut decoded_ok, mut frames) = (0u64, 0u64, 0u64);
    let t0 = Instant::now();
    let mut encoded = [0u8; MAX_WIRE];
    let total = 10_000_000u64;
    for i in 0..total {
        let n = (rand() % 9) as usize;
        let msg = match i % 3 {
            0 => Message::Command {
                targets: PerJoint::try_from_iter((0..n).map(|_| rand() as i32)).unwrap(),
                velocities: None,
                torques: None,
                stage: None,
            },
            1 => Message::State {
                answers: rand() as u32,
                rig_time_us: rand(),
                mode: Mode::Enabled,
                joints: PerJoint::try_from_iter((0..n).map(|_| WireJoint {
                    position: rand() as i32,
                    velocity: rand() as i32,
                    current_ma: rand() as i16,
                    saturated: rand() % 2 == 0,
                    fault: None,
                }))
                .unwrap(),
                tracked: PerRobot::new(),
                instruments: InstrumentReadings::NONE,
            },
            _ => Message::Heartbeat,
        };
        let seq = rand() as u32;
        let len = encode(seq, &msg, &mut encoded).unwrap();
        let mut wire = encoded[..len].to_vec();
        let body = wire.len() - 1;
        // Corrupt it: flip 1-8 bits, replace a byte, or cut it short.
        match rand() % 3 {
            0 => {
                for _ in 0..1 + rand() % 8 {
                    let at = (rand() as usize) % body;
                    wire[at] ^= 1 << (rand() % 8);
                }
            }
            1 => {
                let at = (rand() as usize) % body;
                wire[at] = wire[at].wrapping_add(1 + (rand() % 255) as u8);
            }
            _ => {
                let keep = (rand() as usize) % body;
                wire.truncate(keep);
                wire.push(0);
            }
        }
        let mut splitter = FrameSplitter::default();
        splitter.feed(&wire, |f| {
            frames += 1;
            if let Ok(got) = decode(f) {
                decoded_ok += 1;
                if got != (seq, msg.clone()) {
                    accepted_bad += 1;
                }
            }
        });
    }
    println!(
        "fuzz: {total} corrupted frames ({frames} pieces after splitting) in {:.1} s: {accepted_bad} accepted with wrong content, {decoded_ok} decoded (corruption that undid itself)",
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(accepted_bad, 0);
}

fn soak() {
    let seconds: f64 = std::env::var("FLEXLOOP_SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let scene = flexloop_scene::load(root.join("scenes/paper-10r.toml")).unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let address = RigAddress::Tcp(listener.local_addr().unwrap().to_string());
    let stop = Arc::new(AtomicBool::new(false));
    let world = flexloop_run::emulated_world(&scene).unwrap();
    let settings =
        flexloop_sim::emulator::EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    let s = stop.clone();
    let emulator = std::thread::spawn(move || {
        let (stream, _) = listener.accept().unwrap();
        stream.set_nodelay(true).unwrap();
        let mut link = FdTransport::new(stream);
        flexloop_sim::emulator::emulate(world, settings, &mut link as &mut dyn Transport, &s)
            .unwrap()
    });
    // The soak counts unanswered periods instead of ending at the third in a row.
    let settings = BridgeSettings {
        stale_after: u32::MAX,
        missed_reply_budget: u64::MAX,
        ..BridgeSettings::for_drive(&scene.drive)
    };
    let mut rig = RigBridge::connect(
        &address,
        joints_of(&scene.mechanism, &scene.drive, &["robot0".to_string()]),
        &scene.drive,
        settings,
    )
    .unwrap();
    rig.configure().unwrap();
    rig.activate().unwrap();
    let q: Vec<f64> = rig.read().unwrap().positions();
    let cmd = JointCommand::positions(q);
    let ticks = (seconds * 1000.0).round() as usize;
    let mut periods = Vec::with_capacity(ticks);
    let t0 = Instant::now();
    let mut last = t0;
    // A stall of the machine longer than the rig's watchdog (10 ms) makes the rig zero its
    // outputs, as the firmware must; the soak counts it, enables the motors again and goes on.
    let mut rig_watchdog_trips = 0;
    for _ in 0..ticks {
        rig.write(&cmd).unwrap();
        match rig.tick() {
            Ok(_) => {}
            Err(flexloop_rig::RigError::StoppedByRig {
                stop: flexloop_rig::RigStop::Disabled,
                ..
            }) => {
                rig_watchdog_trips += 1;
                rig.activate().unwrap();
            }
            Err(e) => panic!("{e}"),
        }
        let now = Instant::now();
        periods.push(now.duration_since(last).as_secs_f64());
        last = now;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let stats = rig.stats().clone();
    rig.shutdown().unwrap();
    stop.store(true, Ordering::SeqCst);
    let report = emulator.join().unwrap();
    let (sd, max, over_2ms, over_1_1ms) = period_stats(&periods);
    let mut rt = stats.round_trips.clone();
    rt.sort_by(f64::total_cmp);
    println!(
        "soak {seconds:.0} s at 1 kHz: achieved {:.2} Hz ({:+.3} %), period sd {:.1} µs, longest cycle {:.0} µs, {over_1_1ms} cycles over 1.1 ms, {over_2ms} over 2 ms, {} unanswered periods (longest run {}), round trip p50 {:.0} µs p99 {:.0} µs, emulator overruns {}, rig watchdog trips {rig_watchdog_trips}",
        ticks as f64 / elapsed,
        100.0 * (ticks as f64 / elapsed - 1000.0) / 1000.0,
        1e6 * sd,
        1e6 * max,
        stats.missed,
        stats.longest_gap,
        1e6 * percentile(&rt, 0.5),
        1e6 * percentile(&rt, 0.99),
        report.overruns
    );
}

/// Of a schedule's periods (the first, from before the schedule, left out): standard
/// deviation, longest (s), and how many exceed 2 ms and 1.1 ms.
fn period_stats(periods: &[f64]) -> (f64, f64, usize, usize) {
    let p = &periods[1.min(periods.len())..];
    let mean = p.iter().sum::<f64>() / p.len() as f64;
    let sd = (p.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / p.len() as f64).sqrt();
    let max = p.iter().copied().fold(0.0, f64::max);
    let over = |limit: f64| p.iter().filter(|&&x| x > limit).count();
    (sd, max, over(2e-3), over(1.1e-3))
}

/// The machine's own timing: one thread keeping a 1 ms schedule (sleep, then spin for the last
/// 200 µs, as the bridge does) with nothing else to do, for `seconds`.
fn machine_jitter(seconds: f64) {
    precise_timers();
    let period = Duration::from_millis(1);
    let n = (seconds * 1000.0) as usize;
    let mut deadline = Instant::now() + period;
    let mut last = Instant::now();
    let mut periods = Vec::with_capacity(n);
    for _ in 0..n {
        sleep_until(deadline);
        let now = Instant::now();
        periods.push(now.duration_since(last).as_secs_f64());
        last = now;
        deadline += period;
    }
    let (sd, max, over_2ms, _) = period_stats(&periods);
    println!(
        "machine alone, {seconds:.0} s of a 1 ms schedule in one thread: period sd {:.1} µs, longest {:.0} µs, {over_2ms} over 2 ms",
        1e6 * sd,
        1e6 * max
    );
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let want = |name: &str| args.is_empty() || args.iter().any(|a| a == name);
    if want("exchange") {
        exchange();
    }
    if want("fuzz") {
        fuzz();
    }
    if want("soak") {
        machine_jitter(20.0);
        soak();
    }
}
