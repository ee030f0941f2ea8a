//! The reference firmware's QEMU build (`firmware/`, feature `qemu`) under QEMU's netduinoplus2
//! (an STM32F405) with its USART on a pseudo-terminal, driven through the host bridge
//! (`RigBridge` on `serial:///dev/pts/N`) at the firmware's stated period (50 ms; a
//! COMMAND/STATE exchange took 20-30 ms on the loaded 2-core test machine): the handshake,
//! CONFIGURE, ENABLE, a joint trajectory tracked within its bound, a joint-count mismatch
//! refused; the bridge through a relay that corrupts every fifth STATE, each dropped and
//! counted; then, frame by frame over the same pty: the firmware's watchdog zeroing the outputs
//! after the host goes silent (in the firmware's time), ESTOP latching until REARM, corrupt and
//! cut-off frames dropped (never acted on); then `flexloop rig check` against a fresh QEMU. `tests/run` installs
//! `qemu-system-arm` and the target; a missing one fails this test, it never skips. QEMU is
//! killed by its PID whatever happens (a guard's `Drop`).
//!
//! With `FLEXLOOP_WRITE_RESULTS=1` it also checks the emulator and writes both conformance
//! tables to `docs/results/rig-check.md`.

mod common;
#[path = "common/rig.rs"]
mod rig_check;

use common::crate_path;
use flexloop_rig::conformance::{state_of, FrameLink, StateView};
use flexloop_rig::protocol::{kind, Message, Mode, PerJoint, Refusal};
use flexloop_rig::transport::{self, RigAddress, Transport};
use flexloop_rig::{joints_of, BridgeSettings, JointCommand, RigBridge, RigError, RigPort, Tick};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The firmware's stated control period under QEMU, s (`firmware/src/config.rs`).
const PERIOD: f64 = 50e-3;
/// The rig watchdog the bridge configures, ms: eight periods (the rig core trips up to two
/// periods early, so 400 ms zeroes the outputs after 300-350 ms of silence).
const WATCHDOG_MS: u16 = 400;
/// How long the firmware may take to answer its first frame after QEMU continues: QEMU notices
/// a holder of the pty on a timer of about a second; ten on a loaded machine.
const FIRST_ANSWER: Duration = Duration::from_secs(10);
/// How long a frame-by-frame request may wait for its answer (an exchange took 20-30 ms on the
/// loaded machine; 1 s is thirty of them).
const ANSWER: Duration = Duration::from_secs(1);

/// Builds the QEMU firmware (its own target directory, beside the workspace's); its ELF.
fn build_firmware() -> PathBuf {
    let dir = crate_path("firmware");
    // The workspace's target directory: the test binary's `target/debug/deps/..`.
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_flexloop"));
    let default = bin
        .parent()
        .and_then(Path::parent)
        .map_or_else(|| dir.join("target"), |t| t.join("firmware"));
    let target = std::env::var_os("FLEXLOOP_FIRMWARE_TARGET_DIR").map_or(default, PathBuf::from);
    let t0 = Instant::now();
    let out = Command::new(env!("CARGO"))
        .args(["build", "--release", "--features", "qemu"])
        .current_dir(&dir)
        .env_remove("CARGO_BUILD_BUILD_DIR")
        .env_remove("RUSTFLAGS")
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "the QEMU firmware does not build (is the target installed? `rustup target add thumbv7em-none-eabihf`, as tests/run does):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!(
        "firmware (qemu) built in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    target.join("thumbv7em-none-eabihf/release/flexloop-firmware")
}

/// QEMU running the firmware, killed by its PID when dropped, whatever happened.
struct Qemu {
    child: Child,
    pty: String,
    monitor: PathBuf,
    /// The monitor's connection, kept open (QEMU may not read a command whose connection has
    /// closed).
    _monitor_conn: Option<UnixStream>,
}

impl Drop for Qemu {
    fn drop(&mut self) {
        // `Child::kill` signals the child's PID (SIGKILL); then it is reaped.
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.monitor);
    }
}

impl Qemu {
    /// Starts QEMU halted (`-S`): nothing the firmware writes is lost before a host holds the
    /// pty.
    fn start(elf: &Path, tag: &str) -> Qemu {
        let monitor =
            std::env::temp_dir().join(format!("flexloop-qemu-{}-{tag}.sock", std::process::id()));
        let _ = std::fs::remove_file(&monitor);
        let child = Command::new("qemu-system-arm")
            .args(["-M", "netduinoplus2", "-nographic", "-S", "-serial", "pty"])
            .arg("-kernel")
            .arg(elf)
            .arg("-monitor")
            .arg(format!("unix:{},server,nowait", monitor.display()))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!("qemu-system-arm does not run ({e}): tests/run installs it (apt-get install qemu-system-arm)")
            });
        let mut q = Qemu {
            child,
            pty: String::new(),
            monitor,
            _monitor_conn: None,
        };
        let out = q.child.stdout.take().expect("piped");
        let mut lines = BufReader::new(out).lines();
        let pty = lines
            .by_ref()
            .map_while(Result::ok)
            .find_map(|l| {
                l.split_whitespace()
                    .find(|w| w.starts_with("/dev/pts/"))
                    .map(String::from)
            })
            .expect("QEMU names the pty of its serial port");
        // Keep reading QEMU's output so that it never blocks on a full pipe.
        std::thread::spawn(move || lines.for_each(drop));
        q.pty = pty;
        q
    }

    fn address(&self) -> RigAddress {
        RigAddress::Serial {
            path: self.pty.clone(),
            baud: 1_000_000,
        }
    }

    /// Opens the pty as a host, continues the machine and waits for the firmware's first
    /// answer; the open link (hold it: QEMU drops output while no host holds the pty).
    fn run(&mut self) -> FrameLink {
        // Opened as a plain file: the serial port's open takes the terminal exclusively
        // (TIOCEXCL), and the bridge and `rig check` open it beside this holder. Raw mode, so
        // the line discipline neither echoes nor translates bytes.
        let port = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&self.pty)
            .expect("the pty opens");
        let stty = Command::new("stty")
            .args(["-F", &self.pty, "raw", "-echo"])
            .status()
            .expect("stty runs");
        assert!(stty.success(), "stty -F {} raw -echo", self.pty);
        let mut link = FrameLink::new(Box::new(transport::FdTransport::new(port)));
        let t0 = Instant::now();
        let mut s = loop {
            match UnixStream::connect(&self.monitor) {
                Ok(s) => break s,
                Err(_) if t0.elapsed() < Duration::from_secs(5) => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) => panic!("QEMU's monitor: {e}"),
            }
        };
        s.write_all(b"cont\n").unwrap();
        self._monitor_conn = Some(s);
        let t0 = Instant::now();
        loop {
            assert!(
                t0.elapsed() < FIRST_ANSWER,
                "the firmware never answered in QEMU within {FIRST_ANSWER:?}"
            );
            if link
                .ask(&Message::Heartbeat, "HEARTBEAT", Duration::from_millis(200))
                .is_ok()
            {
                break;
            }
        }
        println!(
            "firmware answered {:.2} s after QEMU continued",
            t0.elapsed().as_secs_f64()
        );
        link
    }
}

fn ask_state(link: &mut FrameLink, msg: &Message) -> StateView {
    let m = link.ask(msg, "a request", ANSWER).unwrap();
    state_of(m, "a request").unwrap()
}

fn ask(link: &mut FrameLink, msg: &Message) -> Message {
    link.ask(msg, "a request", ANSWER).unwrap()
}

/// The longest round trip from a command to its answer so far, s.
fn longest_round_trip(rig: &RigBridge) -> f64 {
    rig.stats().round_trips.iter().copied().fold(0.0, f64::max)
}

/// The trajectory through the bridge: its worst tracking error and the hold error at the end,
/// rad; or the bridge's error.
fn trajectory(rig: &mut RigBridge) -> Result<(f64, f64), RigError> {
    let start: Vec<f64> = rig.read()?.positions();
    // 0.1 rad at 0.5 Hz on every joint for 2 s, then 0.5 s of hold. The STATE that answers a
    // command is sampled when it arrives: the rig has been following the previous target for
    // one period T, lagging it by v/Kp (the position loop's gain Kp = 20/s), so the error is
    // A ω (T + 1/Kp) = 0.1 × π × (0.05 + 0.05) = 31 mrad at the sine's steepest; the velocity
    // loop (2 N·m·s/rad on 5 mkg·m²: 400 rad/s) adds under 1 %, and the exchange's jitter
    // (commands arriving 20-30 ms after they are sent) moves the sample along the same
    // ramp: bound 45 mrad. At rest the hold comes back within 1 mrad (ten time constants of
    // 1/Kp after the last move; 33 counts).
    let (a, w) = (0.1, std::f64::consts::PI);
    let ticks = (2.0 / PERIOD) as usize;
    let hold = (0.5 / PERIOD) as usize;
    let mut worst: f64 = 0.0;
    let mut end = 0.0;
    let mut k = 0;
    while k < ticks + hold {
        let t = k.min(ticks) as f64 * PERIOD;
        let q: Vec<f64> = start.iter().map(|s| s + a * (w * t).sin()).collect();
        rig.write(&JointCommand::positions(q.clone()))?;
        // A stale state is waited out, the target held, as the experiments do.
        let missed = rig.stats().missed;
        if rig.tick()? != Tick::Fresh {
            continue;
        }
        k += 1;
        let s = rig.read()?;
        // The bound holds for a state that answers this period's command: a late answer leaves
        // the last state, a period or more older, which lags the target by more.
        let on_time = rig.stats().missed == missed;
        if on_time && k > (0.25 / PERIOD) as usize && k < ticks {
            for (j, target) in s.joints.iter().zip(&q) {
                worst = worst.max((j.position - target).abs());
            }
        }
        end = s
            .joints
            .iter()
            .zip(&start)
            .map(|(j, s)| (j.position - s).abs())
            .fold(0.0, f64::max);
    }
    Ok((worst, end))
}

#[test]
fn the_qemu_firmware_serves_the_protocol_through_the_bridge() {
    let t_all = Instant::now();
    let elf = build_firmware();
    let mut qemu = Qemu::start(&elf, "bridge");
    // Held for the whole test: a second holder beside the bridge, reading only when the bridge
    // is not connected.
    let mut raw = qemu.run();
    let scene = common::paper_scene();
    let address = qemu.address();
    let settings = BridgeSettings {
        rig_watchdog_ms: WATCHDOG_MS,
        ..BridgeSettings::for_drive(&scene.drive)
    };
    // A scene of two robots (eight joints) does not match the firmware's four: refused, and
    // the motors never enabled.
    let two = vec!["a".to_string(), "b".to_string()];
    let mut wrong = RigBridge::connect(
        &address,
        joints_of(&scene.mechanism, &scene.drive, &two),
        &scene.drive,
        settings,
    )
    .unwrap();
    let err = wrong.configure().unwrap_err();
    assert!(
        matches!(
            err,
            RigError::Mismatch {
                what: "joint count",
                ..
            }
        ),
        "{err}"
    );
    drop(wrong);
    assert_eq!(
        ask_state(&mut raw, &Message::Heartbeat).mode,
        Mode::Unconfigured
    );
    let one = vec!["robot0".to_string()];
    let mut result = None;
    for attempt in 0..2 {
        let mut rig = RigBridge::connect(
            &address,
            joints_of(&scene.mechanism, &scene.drive, &one),
            &scene.drive,
            settings,
        )
        .unwrap();
        rig.configure().unwrap();
        assert!((rig.period() - PERIOD).abs() < 1e-9, "{}", rig.period());
        rig.activate().unwrap();
        let t0 = Instant::now();
        match trajectory(&mut rig) {
            Ok(r) => {
                let stats = rig.stats().clone();
                let mut rt = stats.round_trips.clone();
                rt.sort_by(f64::total_cmp);
                println!(
                    "trajectory: {} commands in {:.2} s, {} unanswered in their period; round trip p50 {:.1} ms, max {:.1} ms",
                    rt.len(),
                    t0.elapsed().as_secs_f64(),
                    stats.missed,
                    rt[rt.len() / 2] * 1e3,
                    rt[rt.len() - 1] * 1e3
                );
                rig.shutdown().unwrap();
                result = Some(r);
                break;
            }
            // A stall of this loaded machine, measured: an answer that took more than three
            // periods (150 ms), after which the firmware's 400 ms watchdog may rightly have
            // zeroed its outputs, or the host given the silent rig up. Retried once.
            Err(e @ (RigError::StoppedByRig { .. } | RigError::Silent { .. }))
                if attempt == 0 && longest_round_trip(&rig) > 3.0 * PERIOD =>
            {
                println!(
                    "trajectory: {e}, after a stall of {:.3} s; retrying once; {:?}",
                    longest_round_trip(&rig),
                    rig.stats()
                );
            }
            Err(e) => panic!("the trajectory: {e}; {:?}", rig.stats()),
        }
    }
    let (worst, hold) = result.expect("the trajectory ran");
    println!(
        "trajectory: worst tracking error {:.2} mrad (bound 45), hold error {:.3} mrad (bound 1)",
        worst * 1e3,
        hold * 1e3
    );
    assert!(worst > 0.0 && worst < 0.045, "{worst}");
    assert!(hold < 1e-3, "{hold}");
    corrupt_states_counted(&qemu, &scene, settings);
    frame_by_frame(&mut raw);
    drop(raw);
    drop(qemu);
    println!("bridge and frames: {:.1} s", t_all.elapsed().as_secs_f64());

    // The conformance run against a fresh machine (unconfigured); again once, on another fresh
    // one, when it failed on a stall of this host that it measured.
    let mut report = serde_json::Value::Null;
    for attempt in 0..2 {
        let t0 = Instant::now();
        let mut fresh = Qemu::start(&elf, "check");
        let holder = fresh.run();
        let pty = format!("serial://{}", fresh.pty);
        let (status, r) = rig_check::rig_check(&pty, &[]);
        drop(holder);
        drop(fresh);
        println!(
            "rig check against the QEMU firmware ({:.1} s):\n{}",
            t0.elapsed().as_secs_f64(),
            rig_check::table(&r)
        );
        report = r;
        if status == 0 {
            break;
        }
        if attempt == 0 && rig_check::host_stalled(&report) {
            println!("a stall of this host measured; once more");
            continue;
        }
        panic!("{:?}", rig_check::failures(&report));
    }
    for id in ["unconfigured", "watchdog", "estop", "rate", "jitter"] {
        assert_eq!(rig_check::row(&report, id)["status"], "pass", "{id}");
    }
    // The watchdog of 400 ms trips two periods early at most: after 300-350 ms of silence.
    let (lo, hi) = (
        rig_check::value(&report, "watchdog", "trip_lo_ms"),
        rig_check::value(&report, "watchdog", "trip_hi_ms"),
    );
    assert!(lo >= 250.0 && hi <= 400.0, "{lo}..{hi}");
    if std::env::var_os("FLEXLOOP_WRITE_RESULTS").is_some() {
        write_results(&report);
    }
    println!("whole test: {:.1} s", t_all.elapsed().as_secs_f64());
}

/// A relay between the bridge (on a pty pair of its own) and QEMU's pty that flips one bit in
/// every fifth `STATE` the firmware sends from the tenth on (the handshake's answers pass
/// untouched).
struct Relay {
    path: String,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<u64>>,
    _slave: serialport::TTYPort,
}

impl Relay {
    fn start(qemu_pty: &str) -> Relay {
        let (master, slave) = serialport::TTYPort::pair().expect("a pty pair");
        let path = serialport::SerialPort::name(&slave).expect("its name");
        let qemu = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(qemu_pty)
            .expect("QEMU's pty opens");
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut host = transport::FdTransport::new(master);
            let mut rig = transport::FdTransport::new(qemu);
            let (mut states, mut flipped) = (0u64, 0u64);
            let mut frame = Vec::new();
            let mut buf = [0u8; 1024];
            let wait = Duration::from_micros(500);
            while !s.load(Ordering::SeqCst) {
                match host.recv(&mut buf, wait) {
                    Ok(up) if up > 0 => {
                        let _ = rig.send(&buf[..up]);
                    }
                    Ok(_) => {}
                    // The bridge has let go of its end: nothing to carry up.
                    Err(_) => std::thread::sleep(wait),
                }
                let Ok(n) = rig.recv(&mut buf, wait) else {
                    std::thread::sleep(wait);
                    continue;
                };
                for &b in &buf[..n] {
                    frame.push(b);
                    if b != 0 {
                        continue;
                    }
                    // COBS keeps the type byte (0x84, not zero) right after the first code.
                    if frame.get(1) == Some(&kind::STATE) {
                        states += 1;
                        if states >= 10 && states % 5 == 0 {
                            // A middle byte (never the closing zero), flipped so that it does
                            // not become a zero: one bad frame, not two.
                            let i = frame.len() / 2;
                            frame[i] ^= if frame[i] == 0x01 { 0x02 } else { 0x01 };
                            flipped += 1;
                        }
                    }
                    let _ = host.send(&frame);
                    frame.clear();
                }
            }
            flipped
        });
        Relay {
            path,
            stop,
            thread: Some(thread),
            _slave: slave,
        }
    }

    /// Stops it; how many STATEs it corrupted.
    fn stop(mut self) -> u64 {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().map_or(0, |t| t.join().unwrap_or(0))
    }
}

/// The bridge through the relay, holding the joints for 40 periods (2 s): every corrupted
/// STATE is dropped and counted (one bad frame each), its command counted unanswered, and the
/// run goes on (never three in a row).
fn corrupt_states_counted(qemu: &Qemu, scene: &flexloop_scene::Scene, settings: BridgeSettings) {
    let relay = Relay::start(&qemu.pty);
    let address = RigAddress::Serial {
        path: relay.path.clone(),
        baud: 1_000_000,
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
    let hold: Vec<f64> = rig.read().unwrap().positions();
    // Forty answered periods: a stale one (the rig late on this loaded machine) is waited out.
    let mut fresh = 0;
    while fresh < 40 {
        match rig
            .write(&JointCommand::positions(hold.clone()))
            .and_then(|()| rig.tick())
        {
            Ok(Tick::Fresh) => fresh += 1,
            Ok(Tick::Stale { .. }) => {}
            Err(e) => panic!("tick {fresh} through the relay: {e}; {:?}", rig.stats()),
        }
    }
    rig.shutdown().unwrap();
    let stats = rig.stats().clone();
    drop(rig);
    let flipped = relay.stop();
    println!(
        "corrupt STATEs: {flipped} corrupted by the relay, {} dropped and counted by the bridge, {} commands unanswered",
        stats.corrupt, stats.missed
    );
    assert!(flipped >= 6, "{flipped}");
    assert_eq!(stats.corrupt, flipped);
    assert!(stats.missed >= flipped, "{stats:?}");
}

/// A round trip longer than this is a stall of the loaded machine (QEMU descheduled), not the
/// firmware's: exchanges took 20-30 ms at worst otherwise.
const STALL_MS: f64 = 60.0;

/// Enabled, silent for `ms`: the silence as the firmware measures it, as the host does, and the
/// two round trips either side (all ms), with the STATE after it. Measured again (twice at
/// most) when a round trip shows a stall.
fn silence(raw: &mut FrameLink, ms: u64) -> ((f64, f64, f64), StateView) {
    let mut last = None;
    for attempt in 0..3 {
        let m = ask(raw, &Message::Enable);
        assert!(matches!(m, Message::Ack { .. }), "{m:?}");
        let t = Instant::now();
        let s0 = ask_state(raw, &Message::Heartbeat);
        let (a0, rt0) = (Instant::now(), t.elapsed());
        assert_eq!(s0.mode, Mode::Enabled);
        std::thread::sleep(Duration::from_millis(ms));
        let t = Instant::now();
        let s1 = ask_state(raw, &Message::Heartbeat);
        let rt1 = t.elapsed();
        let host = a0.elapsed().as_secs_f64() * 1e3;
        let rig = (s1.rig_time_us - s0.rig_time_us) as f64 * 1e-3;
        let trips = (rt0 + rt1).as_secs_f64() * 1e3;
        let stalled = rt0.max(rt1).as_secs_f64() * 1e3 > STALL_MS;
        last = Some(((rig, host, trips), s1));
        if !stalled {
            break;
        }
        println!("silence of {ms} ms: a round trip of {trips:.1} ms measured, a stall; again ({attempt})");
    }
    last.expect("measured")
}

/// The watchdog, the e-stop latch and corrupt frames, frame by frame.
fn frame_by_frame(raw: &mut FrameLink) {
    // Whatever the bridge left unread.
    raw.collect(Duration::from_millis(100)).unwrap();
    // Enabled again (the bridge disabled the motors when it let go).
    let m = ask(raw, &Message::Enable);
    assert!(
        matches!(
            m,
            Message::Ack {
                kind: kind::ENABLE,
                ..
            }
        ),
        "{m:?}"
    );
    // The watchdog (400 ms, tripping up to two 50 ms periods early): silent for 150 ms the rig
    // stays enabled; silent for 450 ms it has zeroed its outputs. Both silences as the
    // firmware's own clock measures them (the rig time of the STATEs either side).
    let (short, s1) = silence(raw, 150);
    assert_eq!(s1.mode, Mode::Enabled, "after {short:?} of silence");
    assert!(short.0 < 300.0, "{short:?}");
    let (long, s2) = silence(raw, 450);
    println!(
        "watchdog: enabled after {:.1} ms of silence, disabled with zero current after {:.1} ms (firmware time; {:.1} and {:.1} ms on the host)",
        short.0, long.0, short.1, long.1
    );
    assert_eq!(s2.mode, Mode::Disabled);
    assert_eq!(s2.max_current_ma(), 0, "{:?}", s2.joints);
    assert!(long.0 >= f64::from(WATCHDOG_MS), "{long:?}");
    // The firmware's clock keeps the host's: its measure spans the arrivals of the two
    // HEARTBEATs, the host's their answers, so they differ by at most the two round trips.
    for (rig, host, trips) in [short, long] {
        assert!(
            (rig - host).abs() <= trips + 0.02 * host,
            "{rig} vs {host} ms"
        );
    }
    // ESTOP latches until REARM.
    assert!(matches!(ask(raw, &Message::Enable), Message::Ack { .. }));
    let m = ask(raw, &Message::EmergencyStop);
    assert!(
        matches!(
            m,
            Message::Ack {
                kind: kind::ESTOP,
                ..
            }
        ),
        "{m:?}"
    );
    let s = ask_state(raw, &Message::Heartbeat);
    assert_eq!((s.mode, s.max_current_ma()), (Mode::EmergencyStopped, 0));
    let cmd = Message::Command {
        targets: PerJoint::from_slice(&s.joints.iter().map(|j| j.position).collect::<Vec<_>>())
            .unwrap(),
        velocities: None,
        torques: None,
        stage: None,
    };
    for m in [&cmd, &Message::Enable] {
        let a = ask(raw, m);
        assert!(
            matches!(
                a,
                Message::Nack {
                    reason: Refusal::EmergencyStopped,
                    ..
                }
            ),
            "{m:?} answered {a:?}"
        );
    }
    std::thread::sleep(Duration::from_millis(200));
    let s = ask_state(raw, &Message::Heartbeat);
    assert_eq!((s.mode, s.max_current_ma()), (Mode::EmergencyStopped, 0));
    assert!(matches!(ask(raw, &Message::Rearm), Message::Ack { .. }));
    let s = ask_state(raw, &Message::Heartbeat);
    assert_eq!((s.mode, s.max_current_ma()), (Mode::Disabled, 0));
    assert!(matches!(ask(raw, &Message::Enable), Message::Ack { .. }));
    // A corrupt ESTOP (one bit of its CRC) and a cut-off one are dropped, never acted on: no
    // answer within 150 ms (five of the slowest exchanges; longer would be a silence the
    // watchdog ends, invalid frames do not feed it), still enabled; the link resynchronises
    // at the next zero.
    let (_, whole) = raw.frame(&Message::EmergencyStop);
    let mut bad = whole.clone();
    let n = bad.len();
    // The byte before the closing zero is the CRC's last (COBS leaves non-zero bytes as they
    // are); 0x01 flipped into it cannot make it zero unless it was 0x01: then flip 0x02.
    bad[n - 2] ^= if bad[n - 2] == 0x01 { 0x02 } else { 0x01 };
    let mut bytes = bad;
    bytes.extend_from_slice(&whole[..n / 2]);
    bytes.push(0);
    raw.send_bytes(&bytes).unwrap();
    let got = raw.collect(Duration::from_millis(150)).unwrap();
    assert!(got.is_empty(), "{got:?}");
    let s = ask_state(raw, &Message::Heartbeat);
    assert_eq!(s.mode, Mode::Enabled);
    assert!(matches!(ask(raw, &Message::Disable), Message::Ack { .. }));
}

/// Checks the emulator too and writes both tables to docs/results/rig-check.md.
fn write_results(qemu: &serde_json::Value) {
    let rig_check::EmulatorCheck {
        report: emulated,
        excused,
        served,
    } = rig_check::check_emulator();
    let note = if excused.is_empty() {
        String::new()
    } else {
        format!(
            "The emulator overran its 1 ms period {} times in this run (it runs its physics in \
             real time on the same loaded machine): the rows {} failed on its lateness, which \
             tests/rig_check.rs excuses after such overruns; every other row passed.\n\n",
            rig_check::overruns(&served),
            excused.join(", ")
        )
    };
    let body = format!(
        "`flexloop rig check --backend rig=…` against two rigs: one row per requirement of \
         [the rig protocol](../rig-protocol.md), its verdict and what was measured \
         ([rig-port.md](../rig-port.md) says how to run it against a board).\n\n\
         ## The emulator (`flexloop rig emulate scenes/paper-10r.toml --stick L1@0`), \
         checked with `--stuck L1 --watchdog-ms 50`\n\n{}\n\n{}\n{note}The emulator: {}\n\n\
         ## The reference firmware under QEMU (`firmware/`, feature `qemu`, netduinoplus2, \
         `serial:///dev/pts/N`)\n\n{}\n\n{}",
        describe(&emulated),
        rig_check::table(&emulated),
        served
            .lines()
            .find(|l| l.starts_with("served"))
            .unwrap_or(""),
        describe(qemu),
        rig_check::table(qemu),
    );
    flexloop_log::results::write_results(
        &crate_path("docs/results"),
        "rig-check",
        "Conformance of the emulator and the QEMU firmware to the rig protocol",
        "FLEXLOOP_WRITE_RESULTS=1 cargo test --test firmware_qemu -- --nocapture",
        &body,
    )
    .unwrap();
    println!("wrote docs/results/rig-check.md");
}

/// The rig's line of a report.
fn describe(report: &serde_json::Value) -> String {
    let r = &report["rig"];
    format!(
        "{} joints ({}), {} counts per turn, period {} µs, watchdog configured {} ms; the check took {:.1} s.",
        r["joints"].as_array().map_or(0, Vec::len),
        r["joints"]
            .as_array()
            .map(|j| j.iter().filter_map(|n| n.as_str()).collect::<Vec<_>>().join(", "))
            .unwrap_or_default(),
        r["counts_per_rev"],
        r["period_us"],
        report["watchdog_ms"],
        report["seconds"].as_f64().unwrap_or(f64::NAN)
    )
}
