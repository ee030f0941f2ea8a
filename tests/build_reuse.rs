//! The README's two commands share one build: `cargo run -- regress` builds the binary's
//! dependency graph, `tests/run` then builds the whole workspace with its dev-dependencies. Cargo
//! compiles a dependency once per feature set, so every package the main build resolves must
//! resolve with the same features in the test build, or the test build compiles it (and all that
//! depends on it) again. The root Cargo.toml pins the features that the dev-dependencies would
//! otherwise add; this test asks `cargo tree` for both resolutions and names any package that
//! differs.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// `package version → feature lists` as `cargo tree` resolves them for `args`.
fn resolution(args: &[&str]) -> BTreeMap<String, BTreeSet<String>> {
    let out = Command::new(env!("CARGO"))
        .arg("tree")
        .args(args)
        .args(["--offline", "--prefix", "none", "--format", "{p}|{f}"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut packages: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some((package, features)) = line.trim_end_matches(" (*)").split_once('|') else {
            continue;
        };
        packages
            .entry(package.trim().to_string())
            .or_default()
            .insert(features.trim().to_string());
    }
    packages
}

#[test]
fn the_test_build_resolves_every_dependency_of_the_main_build_alike() {
    let main = resolution(&["-p", "flexloop", "-e", "normal,build"]);
    let test = resolution(&["--workspace", "-e", "normal,build,dev"]);
    assert!(
        main.len() > 100,
        "the main build resolves {} packages",
        main.len()
    );
    let differ: Vec<String> = main
        .iter()
        .filter(|(package, features)| test.get(*package) != Some(features))
        .map(|(package, features)| {
            format!(
                "{package}: main build {features:?}, test build {:?}",
                test.get(package)
            )
        })
        .collect();
    assert!(
        differ.is_empty(),
        "the test build would compile these again (pin their features in the root Cargo.toml):\n{}",
        differ.join("\n")
    );
}
