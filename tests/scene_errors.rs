//! Bad scene files are errors that name the file, line and column and say what would fix them:
//! the scene's, or those of a file it names (its shared mechanism file, its materials).

mod common;

use common::{crate_path, inline_scene_text, PROTOTYPE_MECHANISM};
use flexloop_scene::{self as scene, Part, SceneError};
use std::path::{Path, PathBuf};

/// The paper's scene with the prototype's mechanism written inline (no other file to read).
fn paper_text() -> String {
    inline_scene_text("paper-10r")
}

/// The (file, line, column, message) of an `Invalid` error.
fn invalid(err: SceneError) -> (PathBuf, usize, usize, String) {
    match err {
        SceneError::Invalid {
            path,
            line,
            column,
            message,
        } => (path, line, column, message),
        other => panic!("expected an Invalid error, got {other}"),
    }
}

/// Parses `text` as `bad.toml` and returns (line, column, message).
fn error_of(text: &str) -> (usize, usize, String) {
    let (path, line, column, message) =
        invalid(scene::parse(text, Path::new("bad.toml")).unwrap_err());
    assert_eq!(path, Path::new("bad.toml"));
    (line, column, message)
}

/// A fresh folder `elsewhere/` in a fresh folder under the temporary directory (so that the
/// bundled scenes' `../assets/` from it is a folder this test owns, and absent).
fn elsewhere(tag: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("flexloop-scene-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let dir = root.join("elsewhere");
    std::fs::create_dir_all(dir.join("mechanisms")).unwrap();
    dir
}

/// Copies the bundled scene `name` into `dir`, and its mechanism file with it when `mechanism`
/// is given (that text in place of the file's); returns the copy's path.
fn copy_scene(name: &str, dir: &Path, mechanism: Option<&str>) -> PathBuf {
    let copy = dir.join(format!("{name}.toml"));
    std::fs::copy(crate_path(&format!("scenes/{name}.toml")), &copy).unwrap();
    if let Some(text) = mechanism {
        std::fs::write(dir.join(PROTOTYPE_MECHANISM), text).unwrap();
    }
    copy
}

fn mechanism_text() -> String {
    std::fs::read_to_string(crate_path(&format!("scenes/{PROTOTYPE_MECHANISM}"))).unwrap()
}

/// 1-based column of the first `needle` on line `line` of `text`.
fn column_of(text: &str, line: usize, needle: &str) -> usize {
    text.lines().nth(line - 1).unwrap().find(needle).unwrap() + 1
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle in text")
        + 1
}

#[test]
fn unknown_key_names_its_line_and_the_keys_allowed() {
    let text = paper_text().replace("base_width = 0.25", "base_width = 0.25\nbase_widht = 0.3");
    let (line, column, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "base_widht"));
    assert_eq!(column, 1);
    assert!(message.contains("unknown field `base_widht`"), "{message}");
    assert!(message.contains("`base_width`") && message.contains("remove or rename"));
}

#[test]
fn wrong_type_is_reported_at_the_value() {
    let text = paper_text().replace("base_width = 0.25", "base_width = \"wide\"");
    let (line, column, message) = error_of(&text);
    assert_eq!((line, column), (line_of(&text, "base_width"), 14));
    assert!(
        message.contains("invalid type") && message.contains("expected"),
        "{message}"
    );
}

#[test]
fn missing_value_names_the_key_to_add() {
    let text = paper_text().replace("base_width = 0.25\n", "");
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "[mechanism]"));
    assert!(message.contains("missing field `base_width`") && message.contains("add the key"));
}

#[test]
fn negative_length_is_refused_with_the_rule() {
    let text = paper_text().replacen(
        "link_lengths = [0.100, 0.100]",
        "link_lengths = [-0.100, 0.100]",
        1,
    );
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "[-0.100"));
    assert!(
        message.contains("-0.1") && message.contains("greater than 0"),
        "{message}"
    );
}

#[test]
fn zero_spring_rate_is_refused() {
    let text = paper_text().replace(
        "spring_rates_n_mm_per_deg = [2.0, 2.0",
        "spring_rates_n_mm_per_deg = [0.0, 2.0",
    );
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "spring_rates_n_mm_per_deg = [0.0"));
    assert!(message.contains("greater than 0"), "{message}");
}

#[test]
fn array_length_mismatch_says_how_many_are_needed() {
    let text = paper_text().replacen("joint_min_deg = [0.0, -170.0]", "joint_min_deg = [0.0]", 1);
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "joint_min_deg = [0.0]"));
    assert!(
        message.contains("has 1 entries") && message.contains("give exactly 2"),
        "{message}"
    );
}

#[test]
fn spring_rates_must_count_every_elastic_joint() {
    let text = paper_text().replace(
        "spring_rates_n_mm_per_deg = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]",
        "spring_rates_n_mm_per_deg = [2.0, 2.0, 2.0, 2.0, 2.0]",
    );
    let (_, _, message) = error_of(&text);
    assert!(message.contains("6 elastic joints"), "{message}");
}

#[test]
fn inverted_joint_limits_are_refused() {
    let text = paper_text().replacen(
        "joint_max_deg = [180.0, 170.0]",
        "joint_max_deg = [-10.0, 170.0]",
        1,
    );
    let (_, _, message) = error_of(&text);
    assert!(message.contains("not above joint_min_deg"), "{message}");
}

#[test]
fn control_point_on_a_missing_link_is_refused() {
    let text = paper_text().replace("link = 5", "link = 7");
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "link = 7"));
    assert!(message.contains("links 1..=5"), "{message}");
}

#[test]
fn malformed_toml_points_at_the_syntax_error() {
    let (line, _, message) = error_of("[scene]\nname = \"x\"\nfoo = [\n");
    assert!(line >= 3, "line {line}: {message}");
}

#[test]
fn a_scene_copied_elsewhere_names_its_missing_mechanism_file() {
    let dir = elsewhere("copied");
    let copy = copy_scene("grasp-octagon-i", &dir, None);
    let text = std::fs::read_to_string(&copy).unwrap();
    let key_line = line_of(&text, "mechanism = ");
    let err = scene::load(&copy).unwrap_err();
    let expected = dir.join(PROTOTYPE_MECHANISM);
    match &err {
        SceneError::Part {
            part: Part::Mechanism,
            path,
            scene,
            line,
            column,
            defaulted: false,
            reason,
        } => {
            assert_eq!((path, scene), (&expected, &copy));
            assert_eq!(
                (*line, *column),
                (key_line, column_of(&text, key_line, "\""))
            );
            assert_eq!(reason.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("expected the mechanism file to be missing, got {other}"),
    }
    let message = err.to_string();
    let named = format!(
        "the mechanism file {} named by {} line {key_line} does not exist",
        expected.display(),
        copy.display()
    );
    assert!(message.contains(&named), "{message}");
    assert!(message.contains("relative to its own folder") && message.contains("copy the file"));
    assert!(!message.contains("cannot read the scene file"), "{message}");
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

#[test]
fn a_scene_copied_with_its_mechanism_names_its_missing_materials_file() {
    let dir = elsewhere("materials");
    let copy = copy_scene("grasp-sponge-i", &dir, Some(&mechanism_text()));
    let text = std::fs::read_to_string(&copy).unwrap();
    let expected = dir.join("../assets/materials.toml");
    let key_line = line_of(&text, "materials = ");
    let err = scene::load(&copy).unwrap_err();
    match &err {
        SceneError::Part {
            part: Part::Materials,
            path,
            line,
            defaulted: false,
            ..
        } => assert_eq!((path, *line), (&expected, key_line)),
        other => panic!("expected the materials file to be missing, got {other}"),
    }
    let message = err.to_string();
    let named = format!(
        "the materials file {} named by {} line {key_line} does not exist",
        expected.display(),
        copy.display()
    );
    assert!(message.contains(&named), "{message}");
    // Without the key, the default path is named as the default, at the [grasp] section.
    let unnamed = text.replace("materials = \"../assets/materials.toml\"\n", "");
    std::fs::write(&copy, &unnamed).unwrap();
    let err = scene::load(&copy).unwrap_err();
    match &err {
        SceneError::Part {
            part: Part::Materials,
            path,
            line,
            defaulted: true,
            ..
        } => assert_eq!((path, *line), (&expected, line_of(&unnamed, "[grasp]"))),
        other => panic!("expected the default materials file to be missing, got {other}"),
    }
    assert!(
        err.to_string().contains("the default of `materials`"),
        "{err}"
    );
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

#[test]
fn a_bad_key_in_the_mechanism_file_names_that_file_its_line_and_column() {
    let dir = elsewhere("bad-mechanism");
    let bad = mechanism_text().replace("base_width = 0.25", "base_width = 0.25\nbase_widht = 0.3");
    let copy = copy_scene("paper-10r", &dir, Some(&bad));
    let (path, line, column, message) = invalid(scene::load(&copy).unwrap_err());
    assert_eq!(path, dir.join(PROTOTYPE_MECHANISM));
    assert_eq!((line, column), (line_of(&bad, "base_widht"), 1));
    assert!(message.contains("unknown field `base_widht`"), "{message}");
    // A fault found after reading (a control point on a link the spring part lacks) too.
    let bad = mechanism_text().replace("link = 5", "link = 7");
    std::fs::write(dir.join(PROTOTYPE_MECHANISM), &bad).unwrap();
    let err = scene::load(&copy).unwrap_err();
    let expected = format!("{}:{}:", path.display(), line_of(&bad, "link = 7"));
    assert!(err.to_string().starts_with(&expected), "{err}");
    assert!(err.to_string().contains("links 1..=5"), "{err}");
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

#[test]
fn a_bad_key_in_a_scene_with_a_shared_mechanism_names_the_scene() {
    // Parsed as the bundled scene, so its mechanism file is read from scenes/.
    let path = crate_path("scenes/paper-10r.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = text.replace("tolerance = 0.1", "tolerance = 0.1\ntolerence = 0.2");
    let (file, line, column, message) = invalid(scene::parse(&bad, &path).unwrap_err());
    assert_eq!(
        (file, line, column),
        (path.clone(), line_of(&bad, "tolerence"), 1)
    );
    assert!(message.contains("unknown field `tolerence`"), "{message}");
    // A scene fault that needs the mechanism file's joint count to be found.
    let bad = text.replace("q_deg = [90.0, -30.0, 90.0, 30.0]", "q_deg = [90.0]");
    let (file, line, _, message) = invalid(scene::parse(&bad, &path).unwrap_err());
    assert_eq!((file, line), (path, line_of(&bad, "q_deg = [90.0]")));
    assert!(message.contains("4 actuated joints"), "{message}");
}

#[test]
fn a_mechanism_both_inline_and_named_is_refused_naming_both_places() {
    let path = crate_path("scenes/paper-10r.toml");
    let key = format!("mechanism = \"{PROTOTYPE_MECHANISM}\"\n");
    let both = paper_text().replacen("[scene]\n", &format!("[scene]\n{key}"), 1);
    let (file, line, column, message) = invalid(scene::parse(&both, &path).unwrap_err());
    assert_eq!(file, path);
    assert_eq!((line, column), (line_of(&both, "[mechanism]"), 1));
    let key_line = line_of(&both, key.trim_end());
    assert!(
        message.contains(&format!(
            "line {key_line} names the shared mechanism file `{PROTOTYPE_MECHANISM}`"
        )) && message.contains("keep one"),
        "{message}"
    );
    // The drive comes with the mechanism file: a scene's own [actuators] is the same conflict.
    let text = std::fs::read_to_string(&path).unwrap();
    let actuators = format!("{text}\n[actuators]\ngear_ratio = 50.0\n");
    let (_, line, _, message) = invalid(scene::parse(&actuators, &path).unwrap_err());
    assert_eq!(line, line_of(&actuators, "[actuators]"));
    assert!(
        message.starts_with("[actuators] is defined here"),
        "{message}"
    );
}

#[test]
fn a_scene_without_a_mechanism_says_how_to_give_one() {
    let (line, _, message) = error_of("[scene]\nname = \"x\"\n");
    assert_eq!(line, 1);
    assert!(
        message.contains("no mechanism") && message.contains("[mechanism] section"),
        "{message}"
    );
    // The file named at the top level, where a [mechanism] section would go: the key's place.
    let text = std::fs::read_to_string(crate_path("scenes/paper-10r.toml")).unwrap();
    let key = format!("mechanism = \"{PROTOTYPE_MECHANISM}\"\n");
    let top = format!("{key}{}", text.replacen(&key, "", 1));
    let (line, _, message) = error_of(&top);
    assert_eq!(line, 1);
    assert!(message.contains("named under [scene]"), "{message}");
}

#[test]
fn missing_file_names_the_path() {
    let err = scene::load("no/such/scene.toml").unwrap_err();
    assert!(matches!(err, SceneError::Io { .. }));
    assert!(err.to_string().contains("no/such/scene.toml"));
}

#[test]
fn paper_scene_holds_the_prototype_of_the_spec() {
    let s = common::paper_scene();
    let m = &s.mechanism;
    assert_eq!(m.left.pivot, nalgebra::Vector2::new(-0.125, 0.0));
    assert_eq!(m.right.pivot, nalgebra::Vector2::new(0.125, 0.0));
    assert_eq!(m.left.link_lengths, vec![0.1, 0.1]);
    assert_eq!(m.spring.link_lengths, vec![0.05; 5]);
    for k in &m.spring.spring_rates {
        assert!((k - 0.114_591_559_026_164_6).abs() < 1e-15);
    }
    assert_eq!(m.control_points.len(), 5);
    assert!(m.control_points.iter().all(|c| c.fraction == 0.5));
    assert_eq!(s.drive.counts_per_joint_turn(), 204_800.0);
}

#[test]
fn robot_with_the_wrong_number_of_angles_is_refused() {
    let text = paper_text().replace(
        "q_deg = [90.0, -30.0, 90.0, 30.0]",
        "q_deg = [90.0, -30.0, 90.0]",
    );
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "q_deg = [90.0, -30.0, 90.0]"));
    assert!(
        message.contains("lists 3 actuator angles") && message.contains("4 actuated joints"),
        "{message}"
    );
}

#[test]
fn unknown_object_shape_is_refused_with_the_kinds_allowed() {
    let text = format!(
        "{}\n[[objects]]\nname = \"blob\"\nshape = {{ kind = \"blob\" }}\nposition = [0.0, 0.2]\nmass = 0.01\n",
        paper_text()
    );
    let (_, _, message) = error_of(&text);
    assert!(
        message.contains("unknown variant `blob`") && message.contains("box"),
        "{message}"
    );
}

#[test]
fn a_torque_share_beyond_the_limit_is_refused_and_a_smaller_one_limits_plans() {
    let text = paper_text().replace(
        "stability_margin = 0.01",
        "stability_margin = 0.01\ntorque_share = 1.5",
    );
    let (line, _, message) = error_of(&text);
    assert_eq!(line, line_of(&text, "torque_share"));
    assert!(message.contains("at most 1"), "{message}");
    let text = paper_text().replace(
        "stability_margin = 0.01",
        "stability_margin = 0.01\ntorque_share = 0.9",
    );
    let s = scene::parse(&text, Path::new("headroom.toml")).unwrap();
    let limit = s.planner_limits.actuator_torque.unwrap();
    assert!((limit - 0.9 * s.drive.joint_torque_limit()).abs() < 1e-12);
}

#[test]
fn the_missed_reply_budget_is_a_control_key_and_a_count() {
    let text = paper_text();
    let with = text.replacen("[control]", "[control]\nmissed_reply_budget = 7", 1);
    let s = scene::parse(&with, Path::new("budget.toml")).unwrap();
    assert_eq!(s.missed_reply_budget, Some(7));
    assert_eq!(
        scene::parse(&text, Path::new("p.toml"))
            .unwrap()
            .missed_reply_budget,
        None
    );
    // A budget is a count of commands: a negative one is refused at its value.
    let bad = text.replacen("[control]", "[control]\nmissed_reply_budget = -1", 1);
    let (line, _, message) = error_of(&bad);
    assert_eq!(line, line_of(&bad, "missed_reply_budget"), "{message}");
}
