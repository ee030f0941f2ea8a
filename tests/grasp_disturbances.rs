//! The grasp's disturbances as the protocol defines them, read from what every tick of the
//! disturbance set on the object: a pull is the ramped load along its direction, a shake swings
//! that force through ± the ramped load, a twist is a torque of the load times the object's
//! half-height and no force; only a pull takes a slide onset (Coulomb's check).

mod common;

use common::crate_path;
use flexloop_experiment::grasp::GraspMetrics;
use flexloop_experiment::{Event, Outcome, Phase, Recorder, RunInfo, Sample, TickRecord};
use flexloop_model::mechanism::Point;
use flexloop_scene::{Disturbance, GraspSpec};

/// The force and torque of every tick of the disturbance, and the control period.
#[derive(Default)]
struct Loads {
    period: f64,
    ticks: Vec<(Option<Point>, Option<f64>)>,
}

impl Recorder for Loads {
    fn start(&mut self, info: &RunInfo<'_>) {
        self.period = info.period;
    }
    fn tick(&mut self, t: &TickRecord<'_>) {
        if t.phase == Phase::Pull {
            self.ticks.push((t.pull, t.twist));
        }
    }
    fn sample(&mut self, _: &Sample<'_>) {}
    fn event(&mut self, _: &Event) {}
    fn finish(&mut self, _: &Outcome<'_>) {}
}

/// The octagon (i) grasp under `disturbance`: the grasp, what its ticks set, its metrics.
fn disturbed(disturbance: Disturbance) -> (GraspSpec, Loads, GraspMetrics) {
    let scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-i.toml")).unwrap();
    let mut grasp = scene.grasp.clone().unwrap();
    grasp.disturbance = disturbance;
    let mut loads = Loads::default();
    let run = flexloop_run::simulate_grasp(&scene, &grasp, &mut loads).unwrap();
    let metrics = run.metrics.expect("the simulated rig observes the grasp");
    assert!(metrics.held, "the octagon is held before it is disturbed");
    assert!(!loads.ticks.is_empty(), "the disturbance ran");
    (grasp, loads, metrics)
}

/// The load at the `k`-th tick of the disturbance (from 1), N. The protocol sums the ramp tick
/// by tick; over the few thousand ticks of a run that sum drifts from `k · rate · dt` by
/// rounding only (under 1e-11 N for loads of a few N), well inside [`LOAD_TOLERANCE`].
fn load_at(grasp: &GraspSpec, k: usize, period: f64) -> f64 {
    (k as f64 * grasp.load_rate * period).min(grasp.load_max)
}

/// How closely a tick's setting must follow the ramp, N (or N·m per m of lever).
const LOAD_TOLERANCE: f64 = 1e-9;

/// The margin is the load of the last tick that did not end the disturbance: the one before
/// the slip passed `slip_distance`, unless the load stayed at its maximum until it was capped.
fn check_margin(grasp: &GraspSpec, loads: &Loads, m: &GraspMetrics) {
    assert_eq!(m.slide_onset_n, None, "no onset is taken but under a pull");
    assert_eq!(m.coulomb_ratio(), None);
    if m.margin_capped {
        assert!((m.grasp_margin_n - grasp.load_max).abs() < LOAD_TOLERANCE);
    } else {
        assert!(m.slip_m > grasp.slip_distance, "slip {} m", m.slip_m);
        let before_last = load_at(grasp, loads.ticks.len() - 1, loads.period);
        assert!(
            (m.grasp_margin_n - before_last).abs() < LOAD_TOLERANCE,
            "margin {} N, the load before the last tick {before_last} N",
            m.grasp_margin_n
        );
    }
}

#[test]
fn a_pull_is_the_ramped_load_along_its_direction() {
    let direction = Point::new(0.0, 1.0);
    let (grasp, loads, m) = disturbed(Disturbance::Pull { direction });
    for (k, &(pull, twist)) in loads.ticks.iter().enumerate() {
        assert_eq!(twist, None);
        let f = pull.expect("a pull sets a force every tick");
        let want = direction * load_at(&grasp, k + 1, loads.period);
        assert!(
            (f - want).norm() < LOAD_TOLERANCE,
            "tick {k}: {f:?} ≠ {want:?}"
        );
    }
    // The pull along the squeeze axis, into the upper robot: the grasp bears some of it.
    assert!(m.grasp_margin_n > 0.0);
}

#[test]
fn a_shake_swings_its_force_through_the_ramped_load() {
    let (direction, hz) = (Point::new(1.0, 0.0), 4.0);
    let (grasp, loads, m) = disturbed(Disturbance::Shake { direction, hz });
    let (mut pushed, mut pulled) = (false, false);
    for (k, &(pull, twist)) in loads.ticks.iter().enumerate() {
        assert_eq!(twist, None);
        let f = pull.expect("a shake sets a force every tick");
        let t = (k + 1) as f64 * loads.period;
        let amplitude = load_at(&grasp, k + 1, loads.period);
        let want = amplitude * (std::f64::consts::TAU * hz * t).sin();
        assert!(
            f.perp(&direction).abs() < LOAD_TOLERANCE,
            "along the direction"
        );
        assert!(
            (f.dot(&direction) - want).abs() < LOAD_TOLERANCE,
            "tick {k}"
        );
        assert!(f.norm() <= amplitude + LOAD_TOLERANCE);
        pushed |= f.x > 0.0;
        pulled |= f.x < 0.0;
    }
    assert!(pushed && pulled, "the force swung both ways");
    check_margin(&grasp, &loads, &m);
}

#[test]
fn a_twist_is_the_load_times_the_half_height_and_no_force() {
    let (grasp, loads, m) = disturbed(Disturbance::Twist);
    let lever = grasp.half_height();
    let mut last = 0.0;
    for (k, &(pull, twist)) in loads.ticks.iter().enumerate() {
        assert_eq!(pull, None, "a twist sets no force");
        let torque = twist.expect("a twist sets a torque every tick");
        let want = load_at(&grasp, k + 1, loads.period) * lever;
        assert!((torque - want).abs() < LOAD_TOLERANCE * lever, "tick {k}");
        assert!(torque >= last, "the torque only grows");
        last = torque;
    }
    check_margin(&grasp, &loads, &m);
}
