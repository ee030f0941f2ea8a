//! The run log's JSON channels against the schemas the log carries. Real logs (a simulated grasp
//! pulled along the pads, the same grasp twisted, a simulated probe and a model-rig learning
//! trial) are read with the `mcap` crate; each JSON channel's embedded schema must be the one
//! derived from its message type, and every message of every JSON channel is checked with
//! Python's `jsonschema` (Draft 2020-12; `FLEXLOOP_PYTHON`, which `tests/run` sets, else
//! `.venv/bin/python`) — a validator independent of the schemars derivation that writes the
//! schemas, and one that leaves the test build's Rust dependencies as the main build's —
//! against its channel's schema with every object closed to the properties the schema names
//! (`additionalProperties: false`): no field the writer emits is missing from its schema. The
//! other way round, every property the schema names for what a message is (the variant of a
//! tagged union it takes, the branch of an optional it fills) is emitted by some message: no
//! field in a schema that the writer never writes. A grasp on the emulated rig (in lockstep)
//! adds the pull it measured through the load cell. A version 1 log's messages are valid against
//! version 2's schemas, and docs/run-log.md names every field.

mod common;
#[path = "common/rig.rs"]
mod rig;

use common::{crate_path, flexloop, path, scratch};
use flexloop_model::mechanism::Point;
use flexloop_scene::Disturbance;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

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
    // A grasp on the emulated rig, in lockstep: its pull through the load cell.
    let emulator = rig::Emulator::serve("scenes/grasp-octagon-ii.toml", &["--lockstep"]);
    let backend = format!("rig={}", emulator.address);
    let rig_dir = dir.join("rig");
    std::fs::create_dir_all(&rig_dir).unwrap();
    let grasp = crate_path("scenes/grasp-octagon-ii.toml");
    let run = [
        "run",
        path(&grasp),
        "--backend",
        &backend,
        "--out",
        path(&rig_dir),
    ];
    let (code, _, err) = flexloop(&run);
    assert_eq!(code, 0, "{err}");
    emulator.report();
    vec![
        rig_dir.join("grasp-octagon-ii.mcap"),
        pulled,
        twisted,
        dir.join("paper-10r-probe-P3.mcap"),
        dir.join("paper-10r-trial-0.mcap"),
    ]
}

/// The Python that validates: `FLEXLOOP_PYTHON`, else the project's `.venv` (which
/// `tests/run` makes, with `jsonschema` in it). Neither is a failure that says how to get one.
fn python() -> String {
    if let Some(p) = std::env::var("FLEXLOOP_PYTHON")
        .ok()
        .filter(|s| !s.is_empty())
    {
        return p;
    }
    let venv = crate_path(".venv/bin/python");
    assert!(
        venv.exists(),
        "FLEXLOOP_PYTHON is not set and there is no {}: run the tests through tests/run, which \
         installs Python's jsonschema into .venv, or point FLEXLOOP_PYTHON at a Python that has it",
        venv.display()
    );
    venv.to_str().unwrap().to_string()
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
        "{python} could not validate (is jsonschema installed? tests/run installs it): {}",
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
/// A channel's topic and its schema.
type TopicSchema = (String, Value);
/// A message and the index of its channel's schema.
type Instance = (usize, Value);

fn json_messages(files: &[PathBuf]) -> (Vec<TopicSchema>, Vec<Instance>) {
    let mut schemas: Vec<TopicSchema> = Vec::new();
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
            let embedded: Value = serde_json::from_slice(&s.data).unwrap();
            // The schema the log carries is the one derived from the channel's message type.
            let derived = derived_schema(&c.topic);
            assert_eq!(embedded, derived, "{}: the embedded schema", c.topic);
            let entry = (c.topic.clone(), embedded);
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

/// The schema this flexloop derives for `topic`'s message type.
fn derived_schema(topic: &str) -> Value {
    let channel = flexloop_log::JSON_CHANNELS
        .iter()
        .find(|c| c.topic == topic)
        .unwrap_or_else(|| panic!("{topic}: not a JSON channel of the run log"));
    serde_json::to_value(channel.schema()).unwrap()
}

#[test]
fn every_field_a_log_writes_is_in_its_channels_schema_and_every_schema_field_is_written() {
    let dir = scratch("schema-fields");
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

#[test]
fn a_version_1_logs_messages_are_valid_against_version_2s_schemas() {
    // Version 2 changed the schema records only: the messages of a log written before it (its
    // schemas hand-written) are valid against the derived ones, closed, so the reader reads
    // both with one set of message types.
    let file = crate_path("tests/data/run-log-v1-learning-trial.mcap");
    let bytes = std::fs::read(&file).unwrap();
    let mut topics: Vec<String> = Vec::new();
    let mut instances = Vec::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.message_encoding != "json" {
            continue;
        }
        let topic = &message.channel.topic;
        let i = match topics.iter().position(|t| t == topic) {
            Some(i) => i,
            None => {
                topics.push(topic.clone());
                topics.len() - 1
            }
        };
        instances.push((i, serde_json::from_slice(&message.data).unwrap()));
    }
    let schemas: Vec<Value> = topics.iter().map(|t| closed(derived_schema(t))).collect();
    let errors = validate(&schemas, &instances);
    for ((i, value), errors) in instances.iter().zip(&errors) {
        assert!(errors.is_empty(), "{}: {errors:?}\n{value}", topics[*i]);
    }
    let mut sorted = topics.clone();
    sorted.sort();
    assert_eq!(
        sorted,
        ["/control_points", "/events", "/outcome", "/rig_state"],
        "the version 1 log's JSON channels with messages"
    );
    println!(
        "{} version 1 messages valid against version 2's schemas",
        instances.len()
    );
}

/// Every property name in `schema`, its `$defs` included.
fn property_names(schema: &Value, out: &mut BTreeSet<String>) {
    match schema {
        Value::Object(map) => {
            if let Some(Value::Object(props)) = map.get("properties") {
                out.extend(props.keys().cloned());
            }
            map.values().for_each(|v| property_names(v, out));
        }
        Value::Array(items) => items.iter().for_each(|v| property_names(v, out)),
        _ => {}
    }
}

#[test]
fn the_run_log_document_names_every_field_of_every_json_channel() {
    // docs/run-log.md has a section per channel (`#### `/topic``); each field of the channel's
    // derived schema appears in it as `field`.
    let doc = std::fs::read_to_string(crate_path("docs/run-log.md")).unwrap();
    for c in &flexloop_log::JSON_CHANNELS {
        let heading = format!("#### `{}`", c.topic);
        let at = doc
            .find(&heading)
            .unwrap_or_else(|| panic!("docs/run-log.md has no section {heading}"));
        let rest = &doc[at + heading.len()..];
        let section = &rest[..rest.find("\n#").unwrap_or(rest.len())];
        let mut names = BTreeSet::new();
        property_names(&derived_schema(c.topic), &mut names);
        assert!(names.len() >= 3, "{}: {names:?}", c.topic);
        let missing: Vec<_> = names
            .iter()
            .filter(|n| !section.contains(&format!("`{n}`")))
            .collect();
        assert!(
            missing.is_empty(),
            "docs/run-log.md's {heading} does not name {missing:?}"
        );
    }
}

#[test]
fn the_fault_kinds_schema_names_what_serde_writes() {
    // FaultKind comes from the no_std protocol crate without a derived schema; the host states
    // its names. Every fault kind serialises to a name of the schema, and each name once.
    use flexloop_rig::FaultKindSchema;
    let written: Vec<Value> = FaultKindSchema::ALL
        .iter()
        .map(|f| serde_json::to_value(f).unwrap())
        .collect();
    let names: Vec<Value> = FaultKindSchema::ALL
        .iter()
        .map(|&f| Value::from(FaultKindSchema::name(f)))
        .collect();
    assert_eq!(written, names);
    let schema = derived_schema("/rig_state");
    let listed = &schema["$defs"]["FaultKind"]["enum"];
    assert_eq!(listed, &Value::Array(names.clone()), "{schema}");
    let unique: BTreeSet<String> = names.iter().map(|n| n.to_string()).collect();
    assert_eq!(unique.len(), names.len());
    // And a message carrying each is valid against /rig_state's schema, closed.
    let msg = |fault: Value| {
        serde_json::json!({"seq": 1, "tick": 1, "host_time": 0.0, "rig_time": 0.0,
            "phase": "hold", "saturated": [false], "fault": [fault]})
    };
    let mut cases: Vec<(usize, Value)> = names.iter().map(|n| (0, msg(n.clone()))).collect();
    cases.push((0, msg(Value::Null)));
    cases.push((0, msg(Value::from("melted"))));
    let errors = validate(&[closed(schema)], &cases);
    let valid: Vec<bool> = errors.iter().map(Vec::is_empty).collect();
    let mut expected = vec![true; names.len() + 1];
    expected.push(false);
    assert_eq!(valid, expected, "{errors:?}");
}
