//! The workspace's crates depend one way. Cargo already refuses a path into a crate that is not a
//! dependency, so what is left to check is the graph itself: `cargo metadata` lists every
//! workspace crate and its normal dependencies, and this test holds them to the architecture:
//!
//! - every crate of `crates/` is in [`ORDER`] (a new crate must be placed, not slip past), and
//!   every workspace dependency of a crate stands before it in the order;
//! - the experiments and the run log know only the rig port, never the simulation;
//! - the rig protocol depends on no other workspace crate and on no crate that needs `std`, and
//!   the rig core (the firmware's logic) on the rig protocol alone;
//! - the binary depends on the libraries, and no library on the binary.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// The architecture, bottom to top: each crate may use only crates before it.
const ORDER: [&str; 14] = [
    "flexloop-model",
    "flexloop-control",
    "flexloop-rig-protocol",
    "flexloop-rig-core",
    "flexloop-rig",
    "flexloop-scene",
    "flexloop-experiment",
    "flexloop-log",
    "flexloop-sim",
    "flexloop-viz",
    "flexloop-run",
    "flexloop-regress",
    "flexloop-study",
    "flexloop",
];

/// Edges the order would allow but the architecture forbids: (crate, must not use).
const FORBIDDEN: [(&str, &str); 5] = [
    // The studies and the regression suite are siblings over the runs.
    ("flexloop-study", "flexloop-regress"),
    ("flexloop-experiment", "flexloop-sim"),
    ("flexloop-log", "flexloop-sim"),
    ("flexloop-scene", "flexloop-rig"),
    ("flexloop-control", "flexloop-rig"),
];

/// The only crates the microcontroller's protocol crate may pull in (each `no_std`-capable).
const PROTOCOL_DEPENDENCIES: [&str; 2] = ["crc32fast", "serde"];

/// The only crate the rig core (the firmware's logic, `no_std`, no heap) may use.
const RIG_CORE_DEPENDENCIES: [&str; 1] = ["flexloop-rig-protocol"];

/// Each workspace crate with the names of its normal (not dev, not build) dependencies.
fn workspace_graph() -> BTreeMap<String, BTreeSet<String>> {
    let out = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    graph_of(&serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON"))
}

fn graph_of(meta: &Value) -> BTreeMap<String, BTreeSet<String>> {
    let mut graph = BTreeMap::new();
    for package in meta["packages"].as_array().expect("packages") {
        let deps = package["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].is_null())
            .map(|d| d["name"].as_str().expect("a name").to_string())
            .collect();
        let name = package["name"].as_str().expect("a name").to_string();
        graph.insert(name, deps);
    }
    graph
}

/// Every way `graph` breaks the architecture, one line each.
fn violations(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<String> {
    let level = |name: &str| ORDER.iter().position(|c| *c == name);
    let mut found = Vec::new();
    for (name, deps) in graph {
        let Some(at) = level(name) else {
            found.push(format!("`{name}` is not placed in tests/rooms.rs ORDER"));
            continue;
        };
        for dep in deps {
            match level(dep) {
                Some(d) if d >= at => found.push(format!("`{name}` uses `{dep}`, above it")),
                Some(_) if FORBIDDEN.contains(&(name.as_str(), dep.as_str())) => {
                    found.push(format!("`{name}` uses `{dep}`, which it must not know"))
                }
                _ => {}
            }
        }
    }
    if let Some(deps) = graph.get("flexloop-rig-protocol") {
        for dep in deps {
            if !PROTOCOL_DEPENDENCIES.contains(&dep.as_str()) {
                found.push(format!("`flexloop-rig-protocol` uses `{dep}`"));
            }
        }
    }
    if let Some(deps) = graph.get("flexloop-rig-core") {
        for dep in deps {
            if !RIG_CORE_DEPENDENCIES.contains(&dep.as_str()) {
                found.push(format!("`flexloop-rig-core` uses `{dep}`"));
            }
        }
    }
    found
}

#[test]
fn crates_depend_only_on_the_crates_below_them() {
    let graph = workspace_graph();
    for name in ORDER {
        assert!(
            graph.contains_key(name),
            "workspace crate {name} is missing"
        );
    }
    let found = violations(&graph);
    assert!(found.is_empty(), "the crate graph:\n{}", found.join("\n"));
}

#[test]
fn the_checker_names_an_upward_edge_an_unplaced_crate_and_a_forbidden_one() {
    let graph: BTreeMap<String, BTreeSet<String>> = [
        ("flexloop-model", vec!["flexloop-control"]),
        ("flexloop-scene", vec!["flexloop-rig"]),
        ("flexloop-newcomer", vec![]),
        ("flexloop-rig-protocol", vec!["std-only-crate"]),
        ("flexloop-sim", vec!["flexloop-rig", "flexloop-scene"]),
        (
            "flexloop-rig-core",
            vec!["flexloop-rig-protocol", "flexloop-model"],
        ),
    ]
    .into_iter()
    .map(|(n, d)| (n.to_string(), d.into_iter().map(String::from).collect()))
    .collect();
    let found = violations(&graph);
    let said = |text: &str| found.iter().any(|f| f.contains(text));
    assert_eq!(found.len(), 5, "{found:?}");
    assert!(said("`flexloop-model` uses `flexloop-control`, above it"));
    assert!(said(
        "`flexloop-scene` uses `flexloop-rig`, which it must not know"
    ));
    assert!(said("`flexloop-newcomer` is not placed"));
    assert!(said("`flexloop-rig-protocol` uses `std-only-crate`"));
    assert!(said("`flexloop-rig-core` uses `flexloop-model`"));
}
