//! A grasp run streamed to a Rerun recording: the saved `.rrd` is read back with the SDK's
//! decoder and holds the documented entities with one row per recorded step.

mod common;

use common::flexloop;
use re_sdk::external::re_log_encoding::DecoderApp;
use re_sdk::log::{Chunk, LogMsg};
use std::collections::BTreeMap;

fn rows_per_entity(path: &std::path::Path) -> BTreeMap<String, usize> {
    let reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut rows = BTreeMap::new();
    for msg in DecoderApp::decode_lazy(reader) {
        if let LogMsg::ArrowMsg(_, arrow) = msg.unwrap() {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            *rows.entry(chunk.entity_path().to_string()).or_insert(0) += chunk.num_rows();
        }
    }
    rows
}

#[test]
fn a_saved_recording_holds_the_documented_entities() {
    let dir = std::env::temp_dir().join(format!("flexloop-rrd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("octagon.rrd");
    let out = dir.join("out");
    let target = format!("save={}", rrd.display());
    let (code, _, err) = flexloop(&[
        "run",
        "scenes/grasp-octagon-i.toml",
        "--rerun",
        &target,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let rows = rows_per_entity(&rrd);
    // One row per recorded step: the CSV's rows (every 10 ms).
    let csv_rows = std::fs::read_to_string(out.join("grasp-octagon-i.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    for entity in [
        "/robots/lower/actuator_chains",
        "/robots/lower/spring_part",
        "/robots/upper/spring_part",
        "/robots/lower/control_points",
        "/robots/lower/actuator_angles/L1",
        "/robots/upper/spring_torques/J6",
        "/objects/outline",
        "/stiffness_ellipses",
        "/grasp/pull_force",
        "/grasp/contact_force/lower",
    ] {
        assert_eq!(
            rows.get(entity).copied(),
            Some(csv_rows),
            "{entity}: {rows:?}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_rerun_target_is_refused() {
    let (code, _, err) = flexloop(&["run", "scenes/grasp-octagon-i.toml", "--rerun", "somewhere"]);
    assert_eq!(code, 2);
    assert!(err.contains("save=FILE.rrd"), "{err}");
}
