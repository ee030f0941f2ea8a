//! Helpers shared by the integration tests.
#![allow(dead_code)]

use flexloop_model::mechanism::Mechanism;
use flexloop_scene::{self as scene, Scene};
use std::path::PathBuf;

/// An empty scratch folder for one test, `flexloop-{tag}-{pid}` in the temporary directory:
/// emptied first, so a run starts clean; the tag names the test file and the test.
pub fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexloop-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A path as the command line's text (the tests' paths are UTF-8).
pub fn path(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

/// Path of a file under the crate root.
pub fn crate_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The paper's prototype, `scenes/paper-10r.toml`.
pub fn paper_scene() -> Scene {
    scene::load(crate_path("scenes/paper-10r.toml")).expect("the bundled scene loads")
}

/// The prototype's shared mechanism file, as the bundled scenes name it (from `scenes/`).
pub const PROTOTYPE_MECHANISM: &str = "mechanisms/prototype-10r.toml";

/// A bundled scene's text with its mechanism written inline: the `[scene] mechanism` line
/// taken out and the shared mechanism file's text appended. The mechanism file opens with its
/// `[mechanism]` section (after comments, checked here), so what is appended parses into its
/// own tables whatever section the scene ends with.
pub fn inline_scene_text(name: &str) -> String {
    let text = std::fs::read_to_string(crate_path(&format!("scenes/{name}.toml"))).unwrap();
    let key = format!("mechanism = \"{PROTOTYPE_MECHANISM}\"\n");
    assert_eq!(
        text.matches(&key).count(),
        1,
        "{name} names the mechanism file once"
    );
    let mechanism =
        std::fs::read_to_string(crate_path(&format!("scenes/{PROTOTYPE_MECHANISM}"))).unwrap();
    let first = mechanism
        .lines()
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    assert_eq!(
        first,
        Some("[mechanism]"),
        "the mechanism file opens with its section"
    );
    format!("{}\n{mechanism}", text.replacen(&key, "", 1))
}

/// Degrees to radians, element-wise.
pub fn deg(q: &[f64]) -> Vec<f64> {
    q.iter().map(|v| v.to_radians()).collect()
}

/// Asymmetric configurations of the prototype (degrees), each closing with an arch above the
/// ground, used by the finite-difference and solver tests.
pub const ASYMMETRIC_DEG: [[f64; 4]; 4] = [
    [80.0, -20.0, 95.0, 40.0],
    [100.0, -50.0, 70.0, 20.0],
    [70.0, -10.0, 100.0, 60.0],
    [110.0, -60.0, 85.0, 45.0],
];

/// Runs the `flexloop` binary with arguments; returns (status, stdout, stderr).
pub fn flexloop(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_flexloop"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the flexloop binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The rig as built: every length and rate off its drawing value by a fixed amount (link lengths
/// by up to 1 %, spring rates by up to 10 %, the left pivot by 1 mm).
pub fn as_built(m: &Mechanism) -> Mechanism {
    let mut p = m.clone();
    let scale = |v: &mut Vec<f64>, f: &[f64]| {
        v.iter_mut()
            .zip(f.iter().cycle())
            .for_each(|(x, s)| *x *= s)
    };
    scale(&mut p.left.link_lengths, &[1.01, 0.992]);
    scale(&mut p.right.link_lengths, &[0.995, 1.008]);
    scale(
        &mut p.spring.link_lengths,
        &[1.004, 0.997, 1.005, 0.996, 1.003],
    );
    scale(
        &mut p.spring.spring_rates,
        &[1.10, 0.90, 1.05, 0.95, 1.08, 0.92],
    );
    p.left.pivot.x -= 0.001;
    p
}

/// The largest element-wise difference `max |a_i − b_i|`.
pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Decodes an 8-bit RGB or RGBA PNG (a screenshot) into RGBA pixels, row by row.
pub fn read_png(path: &std::path::Path) -> (u32, u32, Vec<[u8; 4]>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.bit_depth, png::BitDepth::Eight, "{}", path.display());
    let channels = info.color_type.samples();
    let pixels = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|c| match channels {
            3 => [c[0], c[1], c[2], 255],
            4 => [c[0], c[1], c[2], c[3]],
            _ => panic!("{}: colour type {:?}", path.display(), info.color_type),
        })
        .collect();
    (info.width, info.height, pixels)
}

/// `n` main-point targets, from where control point `point` (0-based) rests at actuator angles
/// `q` (the model's equilibrium) to `span` further, evenly.
#[allow(dead_code)]
pub fn trajectory_from(
    m: &Mechanism,
    q: &[f64],
    point: usize,
    span: flexloop_model::mechanism::Point,
    n: usize,
) -> Vec<flexloop_model::mechanism::Point> {
    let eq = flexloop_model::statics::solve(
        m,
        q,
        flexloop_model::statics::Start::Scratch,
        &[],
        &Default::default(),
    )
    .unwrap();
    let start = flexloop_model::mechanism::LoopGeometry::new(&m.spring, eq.tips, &eq.theta)
        .point_position(m.control_points[point]);
    (0..n)
        .map(|i| start + span * (i as f64 / (n.max(2) - 1) as f64))
        .collect()
}

/// Frictionless plates for squeezing a block of side `side` centred at the origin: a fixed one
/// under it and, over it, one of half-width `top_half_width` free to move only vertically
/// (0.1 mm clear of the block each). Returns the top plate's body.
pub fn squeezing_plates(
    world: &mut rapier2d_f64::prelude::PhysicsWorld,
    side: f64,
    top_half_width: f64,
) -> rapier2d_f64::prelude::RigidBodyHandle {
    use rapier2d_f64::prelude::*;
    let plate = |half_width: f64| {
        ColliderBuilder::cuboid(half_width, 0.005)
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Min)
    };
    world.insert_collider(
        plate(side).translation(Vector::new(0.0, -0.5 * side - 0.005 - 1e-4)),
        None,
    );
    world
        .insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, 0.5 * side + 0.005 + 1e-4))
                .locked_axes(LockedAxes::ROTATION_LOCKED | LockedAxes::TRANSLATION_LOCKED_X)
                .additional_mass(0.01),
            plate(top_half_width).density(0.0),
        )
        .0
}

/// A study report's files in `dir` (every visible file but the shard files), by name.
pub fn report_files(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .filter_map(|p| {
            let name = p.file_name()?.to_str()?.to_string();
            (!name.starts_with('.') && !name.contains("-shard-"))
                .then(|| (name, std::fs::read(&p).unwrap()))
        })
        .collect()
}

/// Asserts that `dir` holds the report of the `kind` study in `reference` (its `.md`, `.json`
/// and `.html` among them), every file byte for byte.
pub fn assert_same_report(dir: &std::path::Path, reference: &std::path::Path, kind: &str) {
    let (got, want) = (report_files(dir), report_files(reference));
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "the merged report's files ({}) are the unsharded run's ({})",
        dir.display(),
        reference.display()
    );
    for (name, bytes) in &want {
        assert!(
            got[name] == *bytes,
            "{name}: the merge's bytes differ from the unsharded run's ({} vs {})",
            dir.join(name).display(),
            reference.join(name).display()
        );
    }
    for ext in ["md", "json", "html"] {
        assert!(
            want.contains_key(&format!("{kind}.{ext}")),
            "{kind}.{ext} written"
        );
    }
}
