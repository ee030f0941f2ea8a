//! The simulated spring part's dynamics against the analytic model: small-oscillation
//! frequencies of the actuator-locked loop against the generalised eigenproblem of the reduced
//! stiffness and mass matrices, and the oscillation energy of the undamped loop against the
//! step size.

mod common;

use common::{deg, paper_scene};
use flexloop_model::mechanism::ControlPointId;
use flexloop_model::mechanism::{LoopGeometry, Mechanism, Point};
use flexloop_model::statics::{
    restore_closure, solve, spring_part_mass_matrix, spring_part_modes, Equilibrium, PointLoad,
    SolveOptions, Start,
};
use flexloop_sim::{Placement, SimSettings, Simulation};
use nalgebra::DVector;

/// Configurations the prototype's motors hold: a symmetric arch and two asymmetric ones.
const CONFIGURATIONS_DEG: [[f64; 4]; 3] = [
    [90.0, -30.0, 90.0, 30.0],
    [110.0, -60.0, 85.0, 45.0],
    [105.0, -35.0, 80.0, 60.0],
];

/// `eq` with its free elastic angles moved by `delta` and put back on the closure.
fn displaced(mech: &Mechanism, eq: &Equilibrium, delta: &DVector<f64>) -> Equilibrium {
    let moved = eq
        .theta
        .iter()
        .zip(delta.iter())
        .map(|(a, d)| a + d)
        .collect();
    let theta = restore_closure(mech, &eq.tips, moved).expect("a closable loop");
    let mut out = eq.clone();
    out.theta_e = LoopGeometry::new(&mech.spring, eq.tips, &theta).theta_e();
    out.theta = theta;
    out
}

/// A world with one undamped prototype-drive robot released at rest in `shape`, its actuators
/// locked; returns the world and the robot's index.
fn locked_loop(mech: &Mechanism, shape: &Equilibrium, timestep: f64) -> (Simulation, usize) {
    let scene = paper_scene();
    let mut sim = Simulation::new(SimSettings {
        timestep,
        ..SimSettings::default()
    });
    let r = sim
        .add_robot_at(mech, &scene.drive, Placement::default(), shape)
        .unwrap();
    sim.robots[r].locked = true;
    (sim, r)
}

/// The frequency of mode `shape` in the simulated free response started along it, Hz: the
/// modal coordinate `s = shapeᵀ M δθ / shapeᵀ M shape` is tracked for `duration` seconds and
/// its upward zero crossings (linearly interpolated) counted.
fn simulated_frequency(
    mech: &Mechanism,
    eq: &Equilibrium,
    shape: &DVector<f64>,
    timestep: f64,
    duration: f64,
) -> f64 {
    // 2 mrad at the largest joint: small enough for the linearisation (the frequency shifts
    // with the square of the amplitude), large against the 1e-12 rad closure noise.
    let start = displaced(mech, eq, &(shape * (2e-3 / shape.amax())));
    let (mut sim, r) = locked_loop(mech, &start, timestep);
    let y = spring_part_mass_matrix(mech, eq) * shape;
    let norm = shape.dot(&y);
    let mut previous: Option<(f64, f64)> = None;
    let mut crossings = Vec::new();
    while sim.time < duration {
        sim.step().unwrap();
        let theta = sim.robots[r].elastic_angles(&sim.world);
        let s: f64 = theta
            .iter()
            .zip(&eq.theta)
            .zip(y.iter())
            .map(|((a, b), w)| (a - b) * w)
            .sum::<f64>()
            / norm;
        if let Some((t0, s0)) = previous {
            if s0 < 0.0 && s >= 0.0 {
                crossings.push(t0 + (sim.time - t0) * (-s0) / (s - s0));
            }
        }
        previous = Some((sim.time, s));
    }
    assert!(crossings.len() >= 10, "the mode must oscillate");
    (crossings.len() - 1) as f64 / (crossings[crossings.len() - 1] - crossings[0])
}

#[test]
fn locked_spring_part_oscillates_at_the_analytic_modal_frequencies() {
    // Every mode of the actuator-locked, undamped spring part, started alone, at three
    // configurations and two steps: within 1 % of the analytic frequency (the contract). The
    // semi-implicit step shortens a period by about (ω dt)²/24, 0.2 % for the 34 Hz mode at
    // 1 ms; the zero-crossing count over 3 s resolves 1e-4 of a period.
    let scene = paper_scene();
    let mut mech = scene.mechanism.clone();
    mech.spring.joint_damping = 0.0;
    for q in CONFIGURATIONS_DEG {
        let eq = solve(
            &mech,
            &deg(&q),
            Start::Scratch,
            &[],
            &SolveOptions::default(),
        )
        .unwrap();
        let modes = spring_part_modes(&mech, &eq).unwrap();
        assert_eq!(modes.len(), mech.spring.free_count() - 2);
        for timestep in [2.5e-4, 1e-3] {
            for (j, mode) in modes.iter().enumerate() {
                let f = simulated_frequency(&mech, &eq, &mode.shape, timestep, 3.0);
                let error = f / mode.frequency_hz - 1.0;
                println!(
                    "q {q:?} dt {timestep:.2e} s mode {j}: analytic {:.4} Hz, simulated {f:.4} Hz ({:+.3} %)",
                    mode.frequency_hz,
                    100.0 * error
                );
                assert!(
                    error.abs() < 0.01,
                    "mode {j} at {q:?}, dt {timestep}: {f} Hz against {} Hz",
                    mode.frequency_hz
                );
            }
        }
    }
}

/// The undamped spring part's energies over 10 s, released from the shape a 0.58 N load on P3
/// gives, with the actuators locked.
struct EnergyRecord {
    /// Mean total energy (kinetic + spring) over the first second, J.
    first: f64,
    /// The same over the last second, J.
    last: f64,
    /// Spring energy of the rest shape, J: the total less this is the oscillation energy.
    rest: f64,
    /// Largest kinetic energy, J.
    kinetic_max: f64,
}

impl EnergyRecord {
    /// Relative change of the oscillation energy from the first second to the last.
    fn oscillation_change(&self) -> f64 {
        (self.last - self.rest) / (self.first - self.rest) - 1.0
    }
}

/// The steps of the energy table, s.
const ENERGY_STEPS: [f64; 4] = [2.5e-4, 5e-4, 1e-3, 2e-3];

fn released_energy(mech: &Mechanism, q: &[f64], timestep: f64) -> EnergyRecord {
    released_energy_in(mech, q, timestep, false)
}

/// [`released_energy`], the step corrected to the momentum form when `momentum`.
fn released_energy_in(mech: &Mechanism, q: &[f64], timestep: f64, momentum: bool) -> EnergyRecord {
    let load = PointLoad {
        point: ControlPointId::new(3).unwrap(),
        force: Point::new(0.3, -0.5),
    };
    let shape = solve(mech, q, Start::Scratch, &[load], &SolveOptions::default()).unwrap();
    let rest = solve(mech, q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let (mut sim, r) = locked_loop(mech, &shape, timestep);
    sim.robots[r].set_momentum_form(momentum);
    let (mut first, mut last, mut nf, mut nl) = (0.0, 0.0, 0, 0);
    let mut kinetic_max: f64 = 0.0;
    while sim.time < 10.0 {
        sim.step().unwrap();
        let robot = &sim.robots[r];
        let kinetic = robot.kinetic_energy(&sim.world);
        kinetic_max = kinetic_max.max(kinetic);
        let e = kinetic + robot.spring_energy(&sim.world);
        if sim.time <= 1.0 {
            first += e;
            nf += 1;
        } else if sim.time > 9.0 {
            last += e;
            nl += 1;
        }
    }
    EnergyRecord {
        first: first / nf as f64,
        last: last / nl as f64,
        rest: rest.energy,
        kinetic_max,
    }
}

#[test]
fn undamped_spring_part_keeps_its_total_energy() {
    // At the default 0.25 ms the total energy (kinetic + spring, dominated by the spring energy
    // the loop stores at rest) of the last second of 10 s is within 1 % of the first's, and the
    // spring part really moves.
    let scene = paper_scene();
    let mut mech = scene.mechanism.clone();
    mech.spring.joint_damping = 0.0;
    let e = released_energy(&mech, &deg(&CONFIGURATIONS_DEG[0]), 2.5e-4);
    let drift = (e.last - e.first).abs() / e.first;
    println!(
        "energy {:.6e} J -> {:.6e} J: drift {:.3} % of the total",
        e.first,
        e.last,
        100.0 * drift
    );
    assert!(
        drift < 0.01,
        "total energy drifted by {:.2} %",
        100.0 * drift
    );
    assert!(
        e.kinetic_max > 0.1 * (e.first - e.rest),
        "the spring part must actually move"
    );
}

/// The oscillation-energy change over 10 s at each configuration and each of [`ENERGY_STEPS`],
/// with the step in velocity form (flexloop's) or corrected to the momentum form.
fn energy_table(mech: &Mechanism, momentum: bool) -> Vec<([f64; 4], Vec<f64>)> {
    CONFIGURATIONS_DEG
        .iter()
        .map(|&q_deg| {
            let q = deg(&q_deg);
            let changes = ENERGY_STEPS
                .iter()
                .map(|&dt| {
                    let e = released_energy_in(mech, &q, dt, momentum);
                    assert!(
                        e.kinetic_max > 0.1 * (e.first - e.rest),
                        "the spring part must actually move"
                    );
                    e.oscillation_change()
                })
                .collect();
            (q_deg, changes)
        })
        .collect()
}

/// The table as markdown rows, one per configuration.
fn energy_rows(table: &[([f64; 4], Vec<f64>)]) -> String {
    let mut out = String::from(
        "| configuration (q, deg) | 0.25 ms | 0.5 ms | 1 ms | 2 ms |\n|---|---|---|---|---|\n",
    );
    for (q, changes) in table {
        let angles: Vec<String> = q.iter().map(|a| a.to_string()).collect();
        let cells: Vec<String> = changes
            .iter()
            .map(|c| format!("{:+.3} %", 100.0 * c))
            .collect();
        let row = format!("| ({}) | {} |\n", angles.join(", "), cells.join(" | "));
        out += &row.replace('-', "−");
    }
    out
}

#[test]
fn undamped_spring_part_keeps_its_oscillation_energy() {
    // The energy table of docs/simulation.md: the oscillation energy (the total less the rest
    // shape's spring energy) of the undamped, actuator-locked loop released from a 0.58 N load
    // on P3, its last second of 10 s against its first, at three configurations and four
    // steps. Asserted at the robot and sponge scenes' 0.25 ms step and the octagon scenes'
    // 0.5 ms: within 1 % at every configuration; at 1 ms within 2.5 % (measured at most
    // +1.98 %: a guard against it growing, not a contract). Before the internal-force pair,
    // the velocity-product correction and the closure tangent energy (src/sim/robot.rs,
    // src/sim/inertia.rs) the first configuration gained 44 % at 0.25 ms and 582 % at 1 ms.
    // With FLEXLOOP_WRITE_RESULTS=1 it also measures the step corrected to the momentum form
    // and writes both tables to docs/results/sim-dynamics.md.
    let scene = paper_scene();
    let mut mech = scene.mechanism.clone();
    mech.spring.joint_damping = 0.0;
    let start = std::time::Instant::now();
    let table = energy_table(&mech, false);
    let seconds = start.elapsed().as_secs_f64();
    let rows = energy_rows(&table);
    println!("{rows}({seconds:.1} s)");
    for (q_deg, changes) in &table {
        for (change, (step, bound)) in
            changes
                .iter()
                .zip([("0.25 ms", 0.01), ("0.5 ms", 0.01), ("1 ms", 0.025)])
        {
            assert!(
                change.abs() < bound,
                "at {q_deg:?} the oscillation energy changed by {:+.2} % in 10 s at {step}",
                100.0 * change
            );
        }
    }
    if std::env::var_os("FLEXLOOP_WRITE_RESULTS").is_some() {
        let momentum = energy_rows(&energy_table(&mech, true));
        println!("momentum form:\n{momentum}");
        write_energy_results(&rows, &momentum, seconds);
    }
}

/// Writes docs/results/sim-dynamics.md: both energy tables.
fn write_energy_results(velocity: &str, momentum: &str, seconds: f64) {
    let body = format!(
        "## Energy against the step\n\n\
The undamped, actuator-locked prototype loop released from a 0.58 N load on P3 (its shape under \
that load, at rest); the change of its oscillation energy (the total, kinetic and spring, less \
the rest shape's spring energy) from the mean of the first second to that of the last second \
of 10 s. Asserted: within 1 % at 0.25 and 0.5 ms, within 2.5 % at 1 ms. The twelve runs took \
{seconds:.1} s.\n\n\
### flexloop's step (velocity form, the default)\n\n{velocity}\n\
### The step corrected to the momentum form (`SimRobot::set_momentum_form`, experimental)\n\n\
The generalised force `∂T/∂q(v*) + c(v*) − dt² c(â)` before rapier's step and the velocity \
map `v ← M(qₙ₊₁)⁻¹ M(qₙ) v` after it (crates/flexloop-sim/src/inertia.rs, \"Momentum form\"). \
It removes the sign pattern that follows the configurations' mass-matrix curvature but leaves \
a gain of the same size at every configuration, so it is not the default:\n\n{momentum}\n\
See [../simulation.md](../simulation.md), \"How the step keeps the energy\", for what was \
measured and what remains. The modal frequencies and the refined loops' modes and energy are \
printed by the file's other tests (`cargo test --test sim_dynamics -- --nocapture`).\n"
    );
    flexloop_log::results::write_results(
        &common::crate_path("docs/results"),
        "sim-dynamics",
        "The simulated spring part's energy against the step",
        "FLEXLOOP_WRITE_RESULTS=1 cargo test --test sim_dynamics oscillation_energy -- --nocapture",
        &body,
    )
    .expect("docs/results/sim-dynamics.md written");
}

#[test]
fn a_finely_cut_loop_is_stabilised_and_keeps_its_modes_and_energy() {
    // A 24-joint loop's fastest mode (1.1 kHz) turns 3.5 rad per 0.5 ms step, beyond the
    // explicit springs' limit of 2: without help it blows up within the first second. With the
    // stabilising armature ½ dt² k on its elastic joints it runs at the octagon scenes' 0.5 ms;
    // its three lowest modes (12.7–52 Hz) stay within the 1 % modal contract (the armature
    // slows a mode by about ¼ (ω dt)², 0.65 % at 52 Hz, less the step's own (ω dt)²/24) and
    // the undamped oscillation energy within the 1 % energy contract over 10 s. The prototype
    // needs no armature at any step up to 1 ms (its fastest mode turns 0.24 rad per step).
    let scene = paper_scene();
    let q = deg(&[80.0, -20.0, 80.0, 20.0]);
    let mut prototype = scene.mechanism.clone();
    prototype.spring.joint_damping = 0.0;
    let eq = solve(
        &prototype,
        &q,
        Start::Scratch,
        &[],
        &SolveOptions::default(),
    )
    .unwrap();
    assert!(!flexloop_sim::needs_stabilising(&prototype, &eq, 1e-3));

    let mut mech = scene.mechanism.with_elastic_joints(24).unwrap();
    mech.spring.joint_damping = 0.0;
    let timestep = 5e-4;
    let eq = solve(&mech, &q, Start::Scratch, &[], &SolveOptions::default()).unwrap();
    let (sim, r) = locked_loop(&mech, &eq, timestep);
    assert!(sim.robots[r].stabilised);
    let modes = spring_part_modes(&mech, &eq).unwrap();
    for (j, mode) in modes.iter().take(3).enumerate() {
        let f = simulated_frequency(&mech, &eq, &mode.shape, timestep, 2.0);
        let error = f / mode.frequency_hz - 1.0;
        println!(
            "24 joints, dt {timestep:.1e} s, mode {j}: analytic {:.4} Hz, simulated {f:.4} Hz ({:+.3} %)",
            mode.frequency_hz,
            100.0 * error
        );
        assert!(
            error.abs() < 0.01,
            "mode {j}: {f} Hz against {} Hz",
            mode.frequency_hz
        );
    }
    let e = released_energy(&mech, &q, timestep);
    let change = e.oscillation_change();
    println!(
        "24 joints, dt {timestep:.1e} s: oscillation energy {:+.3} % in 10 s",
        100.0 * change
    );
    assert!(
        e.kinetic_max > 0.1 * (e.first - e.rest),
        "the spring part must actually move"
    );
    assert!(
        change.abs() < 0.01,
        "oscillation energy changed {:+.2} %",
        100.0 * change
    );
}

/// `flexloop modes` reads what this file tests: at each configuration, every mode's simulated
/// frequency within the 1 % modal contract of the model's and its simulated shape the model's
/// (modal assurance criterion above 0.99: the shapes' mass-weighted cosine squared; the
/// semi-implicit step and the closure's projection leave it within 1e-3 of 1 here), and
/// `flexloop stiffness --json` carries the same model frequencies as `modes_hz`.
#[test]
fn flexloop_modes_puts_the_simulated_modes_beside_the_models() {
    for q in CONFIGURATIONS_DEG {
        let angles = q.map(|a| a.to_string()).join(",");
        let args = ["scenes/paper-10r.toml", "--q", &angles, "--deg", "--json"];
        let (code, out, err) = common::flexloop(&[&["modes"][..], &args].concat());
        assert_eq!(code, 0, "{q:?}: {err}");
        let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        let modes = report["modes"].as_array().unwrap();
        let mech = paper_scene().mechanism;
        assert_eq!(modes.len(), mech.spring.free_count() - 2, "{q:?}");
        for m in modes {
            let analytic = m["analytic_hz"].as_f64().unwrap();
            let simulated = m["simulated_hz"].as_f64().unwrap();
            assert!((simulated / analytic - 1.0).abs() < 0.01, "{q:?}: {m}");
            assert!(m["mac"].as_f64().unwrap() > 0.99, "{q:?}: {m}");
        }
        let (code, out, err) = common::flexloop(&[&["stiffness"][..], &args].concat());
        assert_eq!(code, 0, "{err}");
        let stiffness: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        let listed: Vec<f64> = stiffness["modes_hz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let from_modes: Vec<f64> = modes
            .iter()
            .map(|m| m["analytic_hz"].as_f64().unwrap())
            .collect();
        assert_eq!(listed, from_modes, "{q:?}");
    }
}
