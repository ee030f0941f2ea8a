//! The rooms of `src/` depend one way: each uses only the rooms below it in the order
//! mechanism → statics → control → rig → scene → sim → experiment → record → viz → regress, and
//! the experiments and the records do not use the simulation at all (they are written against
//! the rig port, so a rig host builds them without rapier). This test reads every source file and
//! fails on an upward or forbidden `crate::` path, naming the file and line.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const ORDER: [&str; 10] = [
    "mechanism",
    "statics",
    "control",
    "rig",
    "scene",
    "sim",
    "experiment",
    "record",
    "viz",
    "regress",
];

/// Rooms a room may not use although they are below it.
fn forbidden(room: &str) -> &'static [&'static str] {
    match room {
        "experiment" | "record" => &["sim"],
        _ => &[],
    }
}

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The rooms a line names through `crate::ROOM` or `crate::{ROOM, ..}`.
fn rooms_named(line: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = line;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(inner) = rest.strip_prefix('{') {
            // First path segment of every top-level item of the group.
            let mut depth = 0;
            let mut item = String::new();
            for c in inner.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.insert(first_segment(&item));
                        item.clear();
                        continue;
                    }
                    _ => {}
                }
                item.push(c);
            }
            out.insert(first_segment(&item));
        } else {
            out.insert(first_segment(rest));
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

fn first_segment(s: &str) -> String {
    s.trim()
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect()
}

#[test]
fn rooms_depend_only_on_the_rooms_below_them() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut violations = Vec::new();
    for (level, room) in ORDER.iter().enumerate() {
        let mut list = Vec::new();
        files(&src.join(room), &mut list);
        assert!(!list.is_empty(), "room src/{room}/ has no files");
        for file in list {
            let text = std::fs::read_to_string(&file).unwrap();
            for (n, line) in text.lines().enumerate() {
                if line.trim_start().starts_with("//") {
                    continue;
                }
                for used in rooms_named(line) {
                    let Some(at) = ORDER.iter().position(|r| *r == used) else {
                        continue;
                    };
                    if at > level || forbidden(room).contains(&used.as_str()) {
                        violations.push(format!(
                            "{}:{}: room `{room}` uses `{used}`: {}",
                            file.strip_prefix(&src).unwrap().display(),
                            n + 1,
                            line.trim()
                        ));
                    }
                }
            }
        }
    }
    assert!(
        violations.is_empty(),
        "upward imports:\n{}",
        violations.join("\n")
    );
}

#[test]
fn the_checker_sees_grouped_and_plain_paths() {
    let named = rooms_named("use crate::{rig::RigPort, scene::{Scene, GraspSpec}}; crate::sim::x");
    let want: BTreeSet<String> = ["rig", "scene", "sim"].map(String::from).into();
    assert_eq!(named, want);
}
