//! Command-line front end: one file per subcommand. It only turns flags into library calls and
//! prints their results; errors get `anyhow` context here.

mod args;
mod compare;
mod learn;
mod log;
mod modes;
mod plan;
mod probe;
mod regress;
mod render;
mod rig;
mod run;
mod speed;
mod stiffness;
mod study;

use clap::{Parser, Subcommand};

/// flexloop: simulation testbed for elastic closed-loop robots and their flexibility control.
#[derive(Debug, Parser)]
#[command(
    name = "flexloop",
    version,
    about,
    long_about = None,
    after_help = "A command that needs a scene takes its file first: `flexloop COMMAND SCENE.toml ..`."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Equilibrium, internal force and stiffness at every control point for given actuator angles.
    Stiffness(stiffness::StiffnessArgs),
    /// The spring part's small-oscillation modes with the actuators held: model and simulation.
    Modes(modes::ModesArgs),
    /// Plan actuator angles for a stiffness distribution while holding a main control point.
    Plan(plan::PlanArgs),
    /// Measure a control point's stiffness with a force gauge on a linear stage (simulated, or a rig's).
    Probe(probe::ProbeArgs),
    /// Steps per second of a scene's simulation.
    Speed(speed::SpeedArgs),
    /// Run one grasp scene headless.
    Run(run::RunArgs),
    /// Run every scene with an [expect] section and compare with the expectations.
    Regress(regress::RegressArgs),
    /// A study over many plans or grasps (atlas, design, robustness), whole or one shard;
    /// `study merge DIR…` makes the report of its shards.
    Study(study::StudyArgs),
    /// Draw a scene's simulation state to PNG (offscreen, wgpu).
    Render(render::RenderArgs),
    /// Read run logs: `log info LOG`, `log export LOG --csv DIR`.
    Log(log::LogArgs),
    /// The rig: `rig emulate SCENE` serves a simulated rig behind the rig protocol;
    /// `rig check --backend rig=…` checks a rig against the protocol.
    Rig(rig::RigArgs),
    /// On-line flexibility control with the learning correction, trial after trial.
    Learn(learn::LearnArgs),
    /// Play a run log's commands back in simulation.
    Replay(compare::ReplayArgs),
    /// Compare two runs (run logs or a ROS 2 bag): lag, RMS and largest difference per signal.
    Compare(compare::CompareArgs),
}

/// Exit status for bad input (scene, flags, geometry).
pub const EXIT_INVALID_INPUT: i32 = 2;
/// Exit status for a computation that failed on valid input.
pub const EXIT_FAILURE: i32 = 1;

/// Runs the command line and returns the process exit status.
pub fn run() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() {
                EXIT_INVALID_INPUT
            } else {
                0
            };
            let _ = e.print();
            return code;
        }
    };
    let result = match cli.command {
        Command::Stiffness(a) => stiffness::run(&a).map(|()| 0),
        Command::Plan(a) => plan::run(&a).map(|()| 0),
        Command::Modes(a) => modes::run(&a).map(|()| 0),
        Command::Probe(a) => probe::run(&a).map(|()| 0),
        Command::Speed(a) => speed::run(&a).map(|()| 0),
        Command::Run(a) => run::run(&a).map(|()| 0),
        Command::Render(a) => render::run(&a).map(|()| 0),
        Command::Log(a) => log::run(&a).map(|()| 0),
        // A rig check with a failing row exits 1.
        Command::Rig(a) => rig::run(&a),
        Command::Learn(a) => learn::run(&a).map(|()| 0),
        Command::Replay(a) => compare::replay(&a).map(|()| 0),
        // A difference beyond a --max exits 1.
        Command::Compare(a) => {
            compare::compare_logs(&a).map(|ok| if ok { 0 } else { EXIT_FAILURE })
        }
        // A regression that ran but fell short exits 1.
        Command::Study(a) => study::run(&a).map(|()| 0),
        Command::Regress(a) => regress::run(&a).map(|pass| if pass { 0 } else { EXIT_FAILURE }),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", said_once(&e));
            args::exit_code(&e)
        }
    }
}

/// The error and its causes, each said once: a library error that names its cause in its own
/// message (`settle phase: the rig did not answer …`) also hands it on as its source, and the
/// chain would say it twice.
fn said_once(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let said = cause.to_string();
        if text.contains(&said) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&said);
    }
    text
}
