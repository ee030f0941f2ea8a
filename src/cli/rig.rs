//! `flexloop rig emulate`: the rig emulator, serving the rig protocol over TCP or a
//! pseudo-terminal, in real time or in lockstep. `flexloop rig check`: a conformance run of the protocol
//! against any rig (`flexloop_rig::conformance`).

use super::args;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use flexloop_model::mechanism::ControlPointId;
use flexloop_rig::conformance::{self, CheckSettings};
use flexloop_rig::transport::{FdTransport, Transport};
use flexloop_sim::emulator::{
    emulate, measure_headroom, EmulatorReport, EmulatorSettings, FaultPlan, Headroom,
};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct RigArgs {
    #[command(subcommand)]
    command: RigCommand,
}

#[derive(Debug, Subcommand)]
enum RigCommand {
    /// Serve the simulated rig of a scene behind the rig protocol, in real time at 1 kHz (or
    /// one period per command with --lockstep).
    Emulate(EmulateArgs),
    /// Check a rig against the rig protocol: one row per requirement of docs/rig-protocol.md,
    /// with pass or fail and the figure measured; exits 1 when a row fails.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
struct CheckArgs {
    /// The rig: `rig=tcp://HOST:PORT` or `rig=serial:///dev/ttyX?baud=N`.
    #[arg(long, value_name = "BACKEND")]
    backend: args::Backend,
    /// Print the report as JSON (for scripts) instead of a table.
    #[arg(long)]
    json: bool,
    /// The watchdog to configure, ms (default: 10, or eight of the rig's periods if longer).
    #[arg(long)]
    watchdog_ms: Option<u16>,
    /// How long the rate is measured, s (at least 50 periods).
    #[arg(long, default_value_t = 2.0)]
    rate_seconds: f64,
    /// A current at or below this counts as zero output, mA.
    #[arg(long, default_value_t = 10.0)]
    zero_current_ma: f64,
    /// The step the e-stop and fault rows command, rad (keep the rig clear of its travel's
    /// ends by this much).
    #[arg(long, default_value_t = 0.05)]
    step_rad: f64,
    /// A joint (by the rig's name for it) that holds still whatever is commanded, for the
    /// stuck fault (e.g. `flexloop rig emulate --stick robot0/L1@0`).
    #[arg(long, value_name = "JOINT")]
    stuck: Option<String>,
}

/// The conformance run; exit status 1 when a row fails.
fn check(c: &CheckArgs) -> Result<i32> {
    let args::Backend::Rig(address) = &c.backend else {
        bail!("--backend: rig check needs a rig, rig=tcp://HOST:PORT or rig=serial:///dev/ttyX?baud=N");
    };
    if !(c.rate_seconds.is_finite() && c.rate_seconds > 0.0 && c.rate_seconds <= 600.0) {
        bail!(
            "--rate-seconds {}: give more than 0 and at most 600 s",
            c.rate_seconds
        );
    }
    if !(c.step_rad.is_finite() && c.step_rad > 0.0 && c.step_rad <= 0.5) {
        bail!(
            "--step-rad {}: give more than 0 and at most 0.5 rad",
            c.step_rad
        );
    }
    if !(c.zero_current_ma.is_finite() && c.zero_current_ma >= 0.0) {
        bail!("--zero-current-ma {}: give 0 mA or more", c.zero_current_ma);
    }
    let link = flexloop_rig::transport::open(address)
        .with_context(|| format!("cannot open the rig at {address}"))?;
    let settings = CheckSettings {
        watchdog_ms: c.watchdog_ms,
        rate_seconds: c.rate_seconds,
        zero_current_ma: c.zero_current_ma,
        step_rad: c.step_rad,
        stuck_joint: c.stuck.clone(),
    };
    let report = conformance::check(link, &address.to_string(), settings);
    if c.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}\n", report.describe_rig());
        print!("{}", report.table());
        println!(
            "\n{} in {:.1} s",
            if report.passed() {
                "conforms"
            } else {
                "does NOT conform"
            },
            report.seconds
        );
    }
    Ok(if report.passed() {
        0
    } else {
        super::EXIT_FAILURE
    })
}

#[derive(Debug, Args)]
struct EmulateArgs {
    /// Scene file (TOML): a grasp scene (both robots at the grasp's start) or one with [[robots]].
    scene: PathBuf,
    /// Listen for the host on this TCP address.
    #[arg(long, default_value = "127.0.0.1:5800", conflicts_with = "pty")]
    listen: String,
    /// Serve on a new pseudo-terminal instead (its path is printed), as a serial rig.
    #[arg(long)]
    pty: bool,
    /// Serve one connection, then exit.
    #[arg(long)]
    once: bool,
    /// Advance the simulated rig one control period per command instead of in real time (and
    /// say so to the host, which then waits without deadlines): for scenes whose simulation
    /// runs slower than real time here, and for runs that need no timing.
    #[arg(long, conflicts_with = "headroom")]
    lockstep: bool,
    /// Only measure and print the scene's headroom in real time (a control period's simulation
    /// cost against the period), then exit: 0 if it can be served in real time, 1 if not.
    #[arg(long)]
    headroom: bool,
    /// Delay of every answer, µs.
    #[arg(long, default_value_t = 100.0)]
    latency_us: f64,
    /// Standard deviation of the reported motor currents, mA.
    #[arg(long, default_value_t = 2.0)]
    current_noise_ma: f64,
    /// Standard deviation of the tracked control points, µm.
    #[arg(long, default_value_t = 0.0)]
    tracker_noise_um: f64,
    /// Seed of the noise and the faults.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Fault: probability that a received frame is lost.
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// Fault: probability that a sent frame has a bit flipped.
    #[arg(long, default_value_t = 0.0)]
    corrupt: f64,
    /// Fault: answer nothing from this time on (s after the first frame).
    #[arg(long)]
    stall_at: Option<f64>,
    /// Fault: close the link at this time (s).
    #[arg(long)]
    disconnect_at: Option<f64>,
    /// Fault: the rig's own e-stop input trips at this time (s).
    #[arg(long)]
    estop_at: Option<f64>,
    /// Fault: FROM+SECONDS, every frame the rig receives is lost for SECONDS from FROM s on.
    #[arg(long, value_name = "FROM+SECONDS")]
    deaf: Option<String>,
    /// Fault: JOINT@T, the joint sticks from T s on.
    #[arg(long)]
    stick: Option<String>,
    /// Fault: JOINT@T, the joint's motor gives a fifth of its torque from T s on.
    #[arg(long)]
    weak: Option<String>,
    /// The linear stage and force gauge push this control point of the first robot (3 or P3),
    /// as the paper's probe does (a scene without a grasp; a grasp scene's stage pulls the
    /// object through the load cell instead).
    #[arg(long)]
    probe: Option<ControlPointId>,
    /// The probe's push direction NX,NY (normalised).
    #[arg(
        long,
        allow_hyphen_values = true,
        default_value = "0,1",
        requires = "probe"
    )]
    probe_dir: String,
}

/// The instruments `e` asks for on `scene`.
fn instruments(
    e: &EmulateArgs,
    scene: &flexloop_scene::Scene,
) -> Result<Option<flexloop_sim::instruments::InstrumentSettings>> {
    let probe = match e.probe {
        Some(point) => {
            if scene.grasp.is_some() {
                bail!("--probe {point}: a grasp scene's stage pulls the object; probe a scene without [grasp]");
            }
            if scene.mechanism.control_point(point).is_none() {
                bail!(
                    "--probe {point} does not exist: the control points are 1..={}",
                    scene.mechanism.control_points.len()
                );
            }
            let d = args::number_list("--probe-dir", &e.probe_dir)?;
            if d.len() != 2 || (d[0] == 0.0 && d[1] == 0.0) {
                bail!("--probe-dir takes a non-zero direction NX,NY");
            }
            Some((point, flexloop_model::mechanism::Point::new(d[0], d[1])))
        }
        None => None,
    };
    Ok(flexloop_run::emulated_instruments(scene, probe))
}

fn joint_at(flag: &str, v: &Option<String>) -> Result<Option<(String, f64)>> {
    let Some(v) = v else { return Ok(None) };
    let (joint, t) = v
        .split_once('@')
        .with_context(|| format!("{flag} {v}: write JOINT@SECONDS, e.g. lower/L1@1.5"))?;
    let t: f64 = t
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t >= 0.0)
        .with_context(|| format!("{flag} {v}: `{t}` is not a time of at least 0 s"))?;
    Ok(Some((joint.to_string(), t)))
}

fn deaf_window(v: &Option<String>) -> Result<Option<(f64, f64)>> {
    let Some(v) = v else { return Ok(None) };
    let time = |t: &str| {
        t.parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .with_context(|| format!("--deaf {v}: `{t}` is not a time of at least 0 s"))
    };
    let (from, length) = v
        .split_once('+')
        .with_context(|| format!("--deaf {v}: write FROM+SECONDS, e.g. 0.5+0.02"))?;
    Ok(Some((time(from)?, time(length)?)))
}

/// The headroom the scene leaves in real time, said at start; a scene the emulator cannot serve
/// in real time is refused, naming --lockstep.
fn say_headroom(h: &Headroom, scene: &str) -> Result<()> {
    let line = headroom_line(h);
    if !h.serves_real_time() {
        bail!("{scene}: {line}: it cannot be served in real time on this machine; serve it with --lockstep");
    }
    if h.ratio() < 2.0 {
        eprintln!("{line}; warning: contacts under a grasp cost more than rest, periods may be missed (consider --lockstep)");
    } else {
        eprintln!("{line}");
    }
    Ok(())
}

fn headroom_line(h: &Headroom) -> String {
    format!(
        "headroom: a control period of {:.2} ms costs {:.3} ms of simulation here at rest (median of {}), {:.1}x",
        h.period_s * 1e3,
        h.period_cost_s * 1e3,
        h.periods,
        h.ratio()
    )
}

fn print_report(r: &EmulatorReport) {
    eprintln!(
        "served {:.2} s: {} frames, {} commands, {} corrupt frames dropped, {} frames lost (injected), {} sent corrupted (injected), {} overruns, {} watchdog trips; ended: {:?}",
        r.rig_time, r.frames, r.commands, r.corrupt_received, r.dropped, r.corrupted_sent, r.overruns, r.watchdog_trips, r.end
    );
}

pub fn run(a: &RigArgs) -> Result<i32> {
    match &a.command {
        RigCommand::Emulate(e) if e.headroom => headroom(e),
        RigCommand::Emulate(e) => emulate_rig(e).map(|()| 0),
        RigCommand::Check(c) => check(c),
    }
}

/// `--headroom`: the scene's headroom, printed; exit status 1 if it cannot be served in time.
fn headroom(e: &EmulateArgs) -> Result<i32> {
    let scene = args::load_scene(&e.scene)?;
    let settings = EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    let h = measure_headroom(flexloop_run::emulated_world(&scene)?, &settings)?;
    println!("{}: {}", scene.name, headroom_line(&h));
    Ok(if h.serves_real_time() {
        0
    } else {
        super::EXIT_FAILURE
    })
}

fn emulate_rig(e: &EmulateArgs) -> Result<()> {
    let scene = args::load_scene(&e.scene)?;
    for (flag, p) in [("--drop", e.drop), ("--corrupt", e.corrupt)] {
        if !(0.0..=1.0).contains(&p) {
            bail!("{flag} {p}: a probability is between 0 and 1");
        }
    }
    if !(e.latency_us.is_finite() && e.latency_us >= 0.0 && e.latency_us < 1e6) {
        bail!("--latency-us {}: give 0 to 1 000 000 µs", e.latency_us);
    }
    let mut settings = EmulatorSettings::new(scene.drive.joint_torque_per_amp());
    settings.latency = e.latency_us * 1e-6;
    settings.current_noise_ma = e.current_noise_ma.max(0.0);
    settings.tracker_noise_m = e.tracker_noise_um.max(0.0) * 1e-6;
    settings.seed = e.seed;
    settings.faults = FaultPlan {
        drop: e.drop,
        corrupt: e.corrupt,
        stall_at: e.stall_at,
        disconnect_at: e.disconnect_at,
        stick: joint_at("--stick", &e.stick)?,
        weak: joint_at("--weak", &e.weak)?,
        estop_at: e.estop_at,
        deaf: deaf_window(&e.deaf)?,
    };
    settings.lockstep = e.lockstep;
    settings.instruments = instruments(e, &scene)?;
    if let Some(i) = &settings.instruments {
        eprintln!("instruments: {:?}", i.mount);
    }
    // Asked here, on the serving thread, so that the answer is said before serving.
    settings.realtime = false;
    eprintln!(
        "serving thread: {}",
        flexloop_rig::realtime::request_for_this_thread()
    );
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let _ = ctrlc::set_handler(move || s.store(true, Ordering::SeqCst));
    let names = flexloop_run::emulated_world(&scene)?;
    let joints: Vec<String> = flexloop_rig::RigPort::joints(&names)
        .iter()
        .map(|j| j.name.clone())
        .collect();
    drop(names);
    if e.lockstep {
        eprintln!("lockstep: one control period per command, on the emulator's own clock");
    } else {
        say_headroom(
            &measure_headroom(flexloop_run::emulated_world(&scene)?, &settings)?,
            &scene.name,
        )?;
    }
    if e.pty {
        let (master, slave) = serialport::TTYPort::pair().context("opening a pseudo-terminal")?;
        let path = serialport::SerialPort::name(&slave).unwrap_or_default();
        println!(
            "serving {} ({}) on serial://{path}",
            scene.name,
            joints.join(", ")
        );
        let mut link = FdTransport::new(master);
        let rig = flexloop_run::emulated_world(&scene)?;
        let report = emulate(rig, settings, &mut link as &mut dyn Transport, &stop)?;
        print_report(&report);
        drop(slave);
        return Ok(());
    }
    let listener = std::net::TcpListener::bind(&e.listen)
        .with_context(|| format!("--listen {}: cannot listen there", e.listen))?;
    println!(
        "serving {} ({}) on tcp://{}",
        scene.name,
        joints.join(", "),
        listener.local_addr()?
    );
    loop {
        let (stream, peer) = listener.accept()?;
        stream.set_nodelay(true)?;
        eprintln!("host {peer} connected");
        let mut link = FdTransport::new(stream);
        // Every connection finds the rig at its home pose.
        let rig = flexloop_run::emulated_world(&scene)?;
        let report = emulate(
            rig,
            settings.clone(),
            &mut link as &mut dyn Transport,
            &stop,
        )?;
        print_report(&report);
        if e.once || stop.load(Ordering::SeqCst) {
            return Ok(());
        }
    }
}
