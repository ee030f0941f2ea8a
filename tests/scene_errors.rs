//! Bad scene files are errors that name the file, line and column and say what would fix them.

mod common;

use flexloop_scene::{self as scene, SceneError};
use std::path::Path;

fn paper_text() -> String {
    std::fs::read_to_string(common::crate_path("scenes/paper-10r.toml")).unwrap()
}

/// Parses `text` as `bad.toml` and returns (line, column, message).
fn error_of(text: &str) -> (usize, usize, String) {
    match scene::parse(text, Path::new("bad.toml")).unwrap_err() {
        SceneError::Invalid {
            path,
            line,
            column,
            message,
        } => {
            assert_eq!(path, Path::new("bad.toml"));
            (line, column, message)
        }
        other => panic!("expected an Invalid error, got {other}"),
    }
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
