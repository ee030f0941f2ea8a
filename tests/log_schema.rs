//! The run log's JSON channels against the schemas the log carries: real logs (a simulated grasp
//! pulled along the pads, the same grasp twisted, a simulated probe and a model-rig learning
//! trial) are read with the `mcap` crate, and every message of every JSON channel is checked
//! with Python's `jsonschema` (Draft 2020-12; `FLEXLOOP_PYTHON`, which `tests/run` sets) — a
//! validator independent of the schemars derivation that writes the schemas, and one that leaves
//! the test build's Rust dependencies as the main build's — against its channel's schema with
//! every object closed to the properties the schema names: no field the writer emits is missing
//! from its schema. The other way round,
//! every property the schema names for what a message is (the variant of a tagged union it
//! takes, the branch of an optional it fills) is emitted by some message: no field in a schema
//! that the writer never writes.

mod common;

use common::{crate_path, flexloop};
use flexloop_model::mechanism::Point;
use flexloop_scene::Disturbance;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flexloop-schema-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A simulated octagon grasp under `disturbance`, logged to `dir` under `name`.
fn grasp_log(dir: &Path, name: &str, disturbance: Disturbance) -> PathBuf {
    let mut scene = flexloop_scene::load(crate_path("scenes/grasp-octagon-ii.toml")).unwrap();
    scene.name = name.into();
    let mut grasp = scene.grasp.clone().unwrap();
    grasp.disturbance = disturbance;
    flexloop_run::run_recorded(&scene, &grasp, Some(dir), None).unwrap();
    dir.join(format!("{name}.mcap"))
}

/// The logs checked: every JSON channel has messages in one of them.
fn logs(dir: &Path) -> Vec<PathBuf> {
    let along_the_pads = Point::new(1.0, 0.0);
    let pulled = grasp_log(
        dir,
        "pulled",
        Disturbance::Pull {
            direction: along_the_pads,
        },
    );
    let twisted = grasp_log(dir, "twisted", Disturbance::Twist);
    let scene = crate_path("scenes/paper-10r.toml");
    let probe = [
        "probe",
        "--scene",
        path(&scene),
        "--q",
        "90,-30,90,30",
        "--deg",
        "--point",
        "3",
        "--out",
        path(dir),
    ];
    let (code, _, err) = flexloop(&probe);
    assert_eq!(code, 0, "{err}");
    let learn = [
        "learn",
        "--scene",
        path(&scene),
        "--distribution",
        "i",
        "--trials",
        "1",
        "--points",
        "4",
        "--span",
        "0.002,0.001",
        "--settle",
        "0.05",
        "--backend",
        "model",
        "--out",
        path(dir),
    ];
    let (code, _, err) = flexloop(&learn);
    assert_eq!(code, 0, "{err}");
    vec![
        pulled,
        twisted,
        dir.join("paper-10r-probe-P3.mcap"),
        dir.join("paper-10r-trial-0.mcap"),
    ]
}

/// The Python that validates: `FLEXLOOP_PYTHON`, with `jsonschema` installed.
fn python() -> String {
    std::env::var("FLEXLOOP_PYTHON")
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| {
            panic!(
                "FLEXLOOP_PYTHON is not set: run the tests through tests/run, which installs \
                 Python's jsonschema into .venv, or point FLEXLOOP_PYTHON at a Python that has it"
            )
        })
}

/// Reads `{"schemas": [..], "instances": [[schema index, instance], ..]}` and writes, per
/// instance, its validation errors under Draft 2020-12 (each schema checked first).
const VALIDATE_PY: &str = r#"
import json, sys
from jsonschema import Draft202012Validator
data = json.load(sys.stdin)
for s in data["schemas"]:
    Draft202012Validator.check_schema(s)
validators = [Draft202012Validator(s) for s in data["schemas"]]
json.dump([[f"{e.message} at {list(e.absolute_path)}" for e in validators[i].iter_errors(x)]
           for i, x in data["instances"]], sys.stdout)
"#;

/// Python's `jsonschema` on each `(schema index, instance)`: the errors per instance.
fn validate(schemas: &[Value], instances: &[(usize, Value)]) -> Vec<Vec<String>> {
    use std::io::Write;
    let python = python();
    let mut child = std::process::Command::new(&python)
        .args(["-c", VALIDATE_PY])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{python}: {e}"));
    let input = serde_json::to_vec(&serde_json::json!({
        "schemas": schemas,
        "instances": instances,
    }))
    .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(
        out.status.success(),
        "{python} with jsonschema: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `schema` with every object schema closed to the properties it names.
fn closed(mut schema: Value) -> Value {
    fn close(v: &mut Value) {
        match v {
            Value::Object(map) => {
                if map.get("properties").is_some_and(Value::is_object) {
                    map.entry("additionalProperties")
                        .or_insert(Value::Bool(false));
                }
                map.values_mut().for_each(close);
            }
            Value::Array(items) => items.iter_mut().for_each(close),
            _ => {}
        }
    }
    close(&mut schema);
    schema
}

/// `schema` with its `$ref` (into the root's `$defs`) followed.
fn resolve<'a>(root: &'a Value, schema: &'a Value) -> &'a Value {
    match schema.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.strip_prefix("#/$defs/").expect("a reference into $defs");
            resolve(root, &root["$defs"][name])
        }
        None => schema,
    }
}

/// Whether `value` can be what the branch `schema` describes: its type, and the constants it
/// fixes (a tagged union's `kind`).
fn takes(root: &Value, schema: &Value, value: &Value) -> bool {
    let schema = resolve(root, schema);
    let kind = match value {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    };
    let type_ok = match schema.get("type") {
        None => true,
        Some(Value::String(t)) => t == kind || (t == "integer" && kind == "number"),
        Some(Value::Array(ts)) => ts
            .iter()
            .any(|t| t == kind || (t == "integer" && kind == "number")),
        Some(other) => panic!("a type of {other}"),
    };
    let const_ok = schema.get("const").is_none_or(|c| c == value);
    let tags_ok = match (schema.get("properties"), value) {
        (Some(Value::Object(props)), Value::Object(map)) => props.iter().all(|(k, s)| {
            resolve(root, s)
                .get("const")
                .is_none_or(|c| map.get(k) == Some(c))
        }),
        _ => true,
    };
    type_ok && const_ok && tags_ok
}

/// Per place in a channel's messages (`.metrics.contacts[]`): the properties the schema names
/// there and those the messages hold.
#[derive(Debug, Default)]
struct Fields {
    declared: BTreeSet<String>,
    emitted: BTreeSet<String>,
}

/// Walks `value` along `schema` (the branches it takes), collecting the fields at each place.
fn walk(root: &Value, schema: &Value, value: &Value, at: &str, out: &mut BTreeMap<String, Fields>) {
    let schema = resolve(root, schema);
    for key in ["oneOf", "anyOf", "allOf"] {
        for branch in schema
            .get(key)
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            if takes(root, branch, value) {
                walk(root, branch, value, at, out);
            }
        }
    }
    match value {
        Value::Object(map) => {
            if let Some(props) = schema.get("properties").and_then(Value::as_object) {
                let f = out.entry(at.to_string()).or_default();
                f.declared.extend(props.keys().cloned());
                f.emitted.extend(map.keys().cloned());
                for (k, v) in map {
                    if let Some(s) = props.get(k) {
                        walk(root, s, v, &format!("{at}.{k}"), out);
                    }
                }
            }
        }
        Value::Array(items) => {
            if let Some(s) = schema.get("items") {
                for v in items {
                    walk(root, s, v, &format!("{at}[]"), out);
                }
            }
        }
        _ => {}
    }
}

/// The JSON channels' schemas of `files` (topic, schema; each distinct one once) and every
/// message of those channels (the index of its channel's schema, the message).
fn json_messages(files: &[PathBuf]) -> (Vec<(String, Value)>, Vec<(usize, Value)>) {
    let mut schemas: Vec<(String, Value)> = Vec::new();
    let mut messages = Vec::new();
    for file in files {
        let bytes = std::fs::read(file).unwrap();
        let summary = mcap::Summary::read(&bytes)
            .unwrap()
            .expect("a finished log has a summary");
        let mut of_channel: BTreeMap<u16, usize> = BTreeMap::new();
        for c in summary
            .channels
            .values()
            .filter(|c| c.message_encoding == "json")
        {
            let s = c.schema.as_ref().expect("a JSON channel has a schema");
            assert_eq!(s.encoding, "jsonschema", "{}", c.topic);
            let entry = (c.topic.clone(), serde_json::from_slice(&s.data).unwrap());
            let i = match schemas.iter().position(|x| *x == entry) {
                Some(i) => i,
                None => {
                    schemas.push(entry);
                    schemas.len() - 1
                }
            };
            of_channel.insert(c.id, i);
        }
        let topics: BTreeSet<&str> = of_channel
            .values()
            .map(|&i| schemas[i].0.as_str())
            .collect();
        let expected: BTreeSet<&str> = flexloop_log::JSON_CHANNELS
            .iter()
            .map(|c| c.topic)
            .collect();
        assert_eq!(topics, expected, "{}", file.display());
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let message = message.unwrap();
            if let Some(&i) = of_channel.get(&message.channel.id) {
                messages.push((i, serde_json::from_slice(&message.data).unwrap()));
            }
        }
    }
    (schemas, messages)
}

#[test]
fn every_field_a_log_writes_is_in_its_channels_schema_and_every_schema_field_is_written() {
    let dir = scratch("fields");
    let (schemas, messages) = json_messages(&logs(&dir));
    let closed_schemas: Vec<Value> = schemas.iter().map(|(_, s)| closed(s.clone())).collect();
    let errors = validate(&closed_schemas, &messages);
    for ((i, value), errors) in messages.iter().zip(&errors) {
        assert!(errors.is_empty(), "{}: {errors:?}\n{value}", schemas[*i].0);
    }
    // Per topic: the fields at each place over every log.
    let mut fields: BTreeMap<&str, BTreeMap<String, Fields>> = BTreeMap::new();
    for (i, value) in &messages {
        let (topic, schema) = &schemas[*i];
        walk(schema, schema, value, "", fields.entry(topic).or_default());
    }
    for c in &flexloop_log::JSON_CHANNELS {
        assert!(fields.contains_key(c.topic), "{}: no message", c.topic);
    }
    for (topic, places) in &fields {
        for (at, f) in places {
            let unwritten: Vec<_> = f.declared.difference(&f.emitted).collect();
            let undeclared: Vec<_> = f.emitted.difference(&f.declared).collect();
            assert!(
                unwritten.is_empty(),
                "{topic} {at}: never written: {unwritten:?}"
            );
            assert!(
                undeclared.is_empty(),
                "{topic} {at}: not in the schema: {undeclared:?}"
            );
        }
    }
    // The fields the hand-written schema of version 1 lacked are there, and written.
    let rig_state = &fields["/rig_state"][""];
    assert!(rig_state.declared.contains("pull") && rig_state.declared.contains("twist"));
    println!(
        "{} messages on {} channels valid against their schemas",
        messages.len(),
        fields.len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_field_the_schema_lacks_or_a_missing_field_is_caught() {
    // The check above fails where the writer and the schema part: with the objects closed, a
    // message with a field its schema does not name is refused, and so is one lacking a field
    // the schema requires; the closed schema still takes what the writer writes.
    let channel = flexloop_log::JSON_CHANNELS
        .iter()
        .find(|c| c.topic == "/control_points")
        .unwrap();
    let schema = closed(serde_json::to_value(channel.schema()).unwrap());
    let cases = [
        serde_json::json!({"time": 0.5, "tick": 4, "robots": [[[0.0, 0.1]]]}),
        serde_json::json!({"time": 0.5, "tick": 4, "robots": [], "twist": 0.1}),
        serde_json::json!({"time": 0.5, "robots": []}),
        serde_json::json!({"time": 0.5, "tick": 4, "robots": [[[0.0, 0.1, 0.2]]]}),
    ];
    let errors = validate(&[schema], &cases.clone().map(|c| (0, c)));
    let valid: Vec<bool> = errors.iter().map(Vec::is_empty).collect();
    assert_eq!(valid, [true, false, false, false], "{errors:?}");
    // And the other way: a property the schema names that no message writes is found.
    let mut widened = serde_json::to_value(channel.schema()).unwrap();
    widened["properties"]["pull"] = serde_json::json!({"type": "number"});
    let mut fields = BTreeMap::new();
    walk(&widened, &widened, &cases[0], "", &mut fields);
    let top = &fields[""];
    let unwritten: Vec<_> = top.declared.difference(&top.emitted).collect();
    assert_eq!(unwritten, ["pull"]);
}
