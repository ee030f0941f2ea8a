//! Scenes share their parts: the bundled scenes name the prototype's shared mechanism file, and
//! each is the same scene as the one with that file's text written inline.

mod common;

use common::{crate_path, inline_scene_text, PROTOTYPE_MECHANISM};
use flexloop_scene::{self as scene, Scene};
use std::path::PathBuf;

/// The names of the bundled scenes (the `.toml` files of `scenes/`, not of its subfolders).
fn bundled() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(crate_path("scenes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.file_stem().unwrap().to_str().unwrap().to_string())
        .collect();
    names.sort();
    names
}

fn prototype_file() -> PathBuf {
    crate_path("scenes").join(PROTOTYPE_MECHANISM)
}

#[test]
fn a_scene_naming_the_mechanism_file_is_the_scene_with_it_inline() {
    let names = bundled();
    assert!(names.len() >= 6, "the bundled scenes: {names:?}");
    for name in &names {
        let path = crate_path(&format!("scenes/{name}.toml"));
        let shared = scene::load(&path).unwrap();
        assert_eq!(shared.mechanism_file, Some(prototype_file()), "{name}");
        // The same scene, at the same path (its materials resolve the same), written inline.
        let inline = scene::parse(&inline_scene_text(name), &path).unwrap();
        assert_eq!(inline.mechanism_file, None, "{name}");
        let shared = Scene {
            text: inline.text.clone(),
            mechanism_file: None,
            ..shared
        };
        assert_eq!(shared, inline, "{name}");
        // Debug writes every float in its shortest round-trip form: equal to the bit (and
        // -0.0 apart from 0.0, which == would not tell).
        assert_eq!(format!("{shared:?}"), format!("{inline:?}"), "{name}");
    }
}

#[test]
fn no_bundled_scene_writes_the_prototype_out_again() {
    // Every bundled scene with the prototype's mechanism and drive has them from the shared
    // file: one that defines its own must define another mechanism or drive.
    let prototype = scene::load(crate_path("scenes/paper-10r.toml")).unwrap();
    assert_eq!(prototype.mechanism_file, Some(prototype_file()));
    for name in bundled() {
        let s = scene::load(crate_path(&format!("scenes/{name}.toml"))).unwrap();
        if s.mechanism_file.is_none() {
            assert!(
                (&s.mechanism, &s.drive) != (&prototype.mechanism, &prototype.drive),
                "{name} repeats the prototype inline: name {PROTOTYPE_MECHANISM} under [scene]"
            );
        }
    }
}

#[test]
fn the_drive_comes_from_the_mechanism_file() {
    // The prototype's [actuators] are the defaults, so the bundled scenes cannot show that the
    // file's drive is read: a copy of the file with half the gear ratio must halve the joint
    // torque limit, (P / ω_m) · N · η (docs/model.md §7), to rounding.
    let dir = std::env::temp_dir().join(format!("flexloop-scene-drive-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("mechanisms")).unwrap();
    let scene = dir.join("paper-10r.toml");
    std::fs::copy(crate_path("scenes/paper-10r.toml"), &scene).unwrap();
    let text = std::fs::read_to_string(prototype_file()).unwrap();
    assert_eq!(text.matches("gear_ratio = 100.0").count(), 1);
    let half = text.replace("gear_ratio = 100.0", "gear_ratio = 50.0");
    std::fs::write(dir.join(PROTOTYPE_MECHANISM), half).unwrap();
    let geared = scene::load(&scene).unwrap();
    let bundled = scene::load(crate_path("scenes/paper-10r.toml")).unwrap();
    assert_eq!(geared.drive.gear_ratio, 50.0);
    let ratio = geared.drive.joint_torque_limit() / bundled.drive.joint_torque_limit();
    assert!((ratio - 0.5).abs() < 1e-15, "{ratio}");
    std::fs::remove_dir_all(&dir).unwrap();
}
