//! Runs streamed to Rerun recordings: saved `.rrd` files read back with the SDK's decoder hold the
//! documented entities with one row per recorded step; a suite saves one recording per scene; and
//! a run streamed live to a windowless `rerun` receiver on loopback arrives the same as the
//! recording it saved at the same time.

mod common;

use common::flexloop;
use re_sdk::external::re_log_encoding::DecoderApp;
use re_sdk::log::{Chunk, LogMsg};
use re_sdk::StoreKind;
use re_sdk_types::archetypes::LineStrips2D;
use re_sdk_types::components::Text;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A scratch directory, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("flexloop-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

/// The `rerun` command of `rerun-sdk==0.36.*`: `FLEXLOOP_RERUN`, else `rerun` on the PATH.
fn rerun_command() -> String {
    std::env::var("FLEXLOOP_RERUN").unwrap_or_else(|_| "rerun".into())
}

/// Every data chunk of a file's recordings, with the recording it belongs to (the viewer
/// layouts, blueprint stores, are counted apart).
fn chunks(path: &Path) -> Vec<(String, Chunk)> {
    chunks_and_layouts(path).0
}

fn chunks_and_layouts(path: &Path) -> (Vec<(String, Chunk)>, usize) {
    let reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut out = Vec::new();
    let mut layouts = BTreeSet::new();
    for msg in DecoderApp::decode_lazy(reader) {
        if let LogMsg::ArrowMsg(store, arrow) = msg.unwrap() {
            if store.kind() == StoreKind::Blueprint {
                layouts.insert(store.recording_id().to_string());
                continue;
            }
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            out.push((store.recording_id().to_string(), chunk));
        }
    }
    (out, layouts.len())
}

fn rows_per_entity(chunks: &[(String, Chunk)]) -> BTreeMap<String, usize> {
    let mut rows = BTreeMap::new();
    for (_, c) in chunks {
        *rows.entry(c.entity_path().to_string()).or_insert(0) += c.num_rows();
    }
    rows
}

/// Runs the octagon grasp with `--rerun` targets and `--out`; returns the CSV's row count.
fn run_octagon(rerun: &[String], out: &Path) -> usize {
    let mut args = vec![
        "run",
        "scenes/grasp-octagon-i.toml",
        "--out",
        out.to_str().unwrap(),
    ];
    for t in rerun {
        args.extend(["--rerun", t.as_str()]);
    }
    let (code, _, err) = flexloop(&args);
    assert_eq!(code, 0, "{err}");
    std::fs::read_to_string(out.join("grasp-octagon-i.csv"))
        .unwrap()
        .lines()
        .count()
        - 1
}

/// The entities a two-robot grasp run logs at every recorded step (every 10 ms).
const GRASP_ENTITIES: [&str; 22] = [
    "/robots/lower/actuator_chains",
    "/robots/lower/spring_part",
    "/robots/lower/elastic_joints",
    "/robots/lower/control_points",
    "/robots/lower/stiffness",
    "/robots/lower/actuator_angles/L1",
    "/robots/lower/actuator_angles/R2",
    "/robots/lower/spring_torques/J1",
    "/robots/lower/internal_force/x",
    "/robots/lower/internal_force/y",
    "/robots/lower/main_point_error",
    "/robots/upper/spring_part",
    "/robots/upper/stiffness",
    "/robots/upper/spring_torques/J6",
    "/robots/upper/main_point_error",
    "/objects/octagon",
    "/contacts/points",
    "/contacts/forces",
    "/grasp/pull_force",
    "/grasp/slip",
    "/grasp/contact_force/lower",
    "/grasp/contact_force/upper",
];

#[test]
fn a_saved_grasp_recording_holds_the_documented_entities() {
    let dir = Scratch::new("rrd-grasp");
    let rrd = dir.path("octagon.rrd");
    let csv_rows = run_octagon(&[format!("save={}", rrd.display())], &dir.path("out"));
    let (chunks, layouts) = chunks_and_layouts(&rrd);
    assert_eq!(layouts, 1, "the recording carries its viewer layout");
    let rows = rows_per_entity(&chunks);
    for entity in GRASP_ENTITIES {
        assert_eq!(
            rows.get(entity).copied(),
            Some(csv_rows),
            "{entity}: {rows:?}"
        );
    }
    // The margin, once, at the end.
    assert_eq!(rows.get("/grasp/margin").copied(), Some(1));
    // The ellipses are labelled with their principal stiffnesses in N/m: the centre point's
    // planned stiffness is in the hundreds of N/m to a few kN/m.
    let labels: Vec<String> = chunks
        .iter()
        .filter(|(_, c)| c.entity_path().to_string() == "/robots/lower/stiffness")
        .flat_map(|(_, c)| {
            c.iter_component::<Text>(LineStrips2D::descriptor_labels().component)
                .flat_map(|row| {
                    row.iter()
                        .map(|t| t.as_str().to_owned())
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let centre = labels
        .iter()
        .find(|l| l.starts_with("P3 "))
        .unwrap_or_else(|| panic!("no label for P3: {labels:?}"));
    let numbers: Vec<f64> = centre
        .trim_start_matches("P3 ")
        .trim_end_matches(" N/m")
        .split('–')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        centre.ends_with(" N/m") && numbers.len() == 2 && numbers[0] <= numbers[1],
        "{centre}"
    );
    assert!(numbers[1] > 100.0 && numbers[1] < 1e4, "{centre}");
}

#[test]
fn a_saved_probe_recording_holds_the_gauge_and_the_robot() {
    let dir = Scratch::new("rrd-probe");
    let rrd = dir.path("probe.rrd");
    let target = format!("save={}", rrd.display());
    let (code, out, err) = flexloop(&[
        "probe",
        "scenes/paper-10r.toml",
        "--q",
        "90,-30,90,30",
        "--deg",
        "--point",
        "3",
        "--rerun",
        &target,
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("relative error"), "{out}");
    let rows = rows_per_entity(&chunks(&rrd));
    let n = rows["/probe/force"];
    // The push lasts about 12 holds of 0.8 s plus the moves: over 1000 rows at 10 ms.
    assert!(n > 1000, "{rows:?}");
    for entity in [
        "/probe/displacement",
        "/robots/robot0/spring_part",
        "/robots/robot0/stiffness",
        "/robots/robot0/internal_force/x",
    ] {
        assert_eq!(rows.get(entity).copied(), Some(n), "{entity}: {rows:?}");
    }
    // The gauge logs its tip and its force arrow at every row.
    assert_eq!(rows.get("/probe/gauge").copied(), Some(2 * n), "{rows:?}");

    // The real viewer, headless (on Mesa's software Vulkan where there is no GPU), opens the
    // recording with its layout and shows the robot upright: in the world view (the left part
    // of the window, right of the side panel) the spring part (red) lies above the actuator
    // chains (blue), which stand on the ground.
    let shot = dir.path("viewer.png");
    let bin = rerun_command();
    let status = Command::new(&bin)
        .arg(&rrd)
        .args(["--headless", "--window-size", "1200x800", "--screenshot-to"])
        .arg(&shot)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("cannot start `{bin}` ({e}): `pip install rerun-sdk==0.36.*`"));
    assert!(status.success(), "the headless viewer failed: {status}");
    let (w, h, pixels) = common::read_png(&shot);
    let world = |x: u32, y: u32| {
        x > w * 17 / 100 && x < w * 52 / 100 && y > h * 5 / 100 && y < h * 69 / 100
    };
    let rows_of = |colour: [u8; 3]| -> Vec<u32> {
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| world(x, y))
            .filter(|&(x, y)| {
                let p = pixels[(y * w + x) as usize];
                (0..3).all(|i| (p[i] as i32 - colour[i] as i32).abs() <= 30)
            })
            .map(|(_, y)| y)
            .collect()
    };
    let mean = |v: &[u32]| v.iter().map(|&y| y as f64).sum::<f64>() / v.len().max(1) as f64;
    let (spring, chains) = (rows_of([200, 60, 40]), rows_of([40, 70, 160]));
    assert!(
        spring.len() > 500 && chains.len() > 500,
        "{} spring and {} chain pixels in the world view",
        spring.len(),
        chains.len()
    );
    assert!(
        mean(&spring) < mean(&chains) - 0.1 * h as f64,
        "spring part at row {:.0}, chains at row {:.0}: the robot is not upright",
        mean(&spring),
        mean(&chains)
    );
}

#[test]
fn a_suite_saves_one_recording_per_scene() {
    let dir = Scratch::new("rrd-suite");
    let rrd = dir.path("suite.rrd");
    let target = format!("save={}", rrd.display());
    let (code, _, err) = flexloop(&["regress", "--rerun", &target]);
    assert_eq!(code, 0, "{err}");
    let chunks = chunks(&rrd);
    let recordings: BTreeSet<&String> = chunks.iter().map(|(r, _)| r).collect();
    assert_eq!(recordings.len(), 4, "{recordings:?}");
    // Each holds a whole grasp run, margin included.
    for r in recordings {
        let margins = chunks
            .iter()
            .filter(|(id, c)| id == r && c.entity_path().to_string() == "/grasp/margin")
            .count();
        assert_eq!(margins, 1, "recording {r}");
    }
}

#[test]
fn a_bad_rerun_target_is_refused() {
    let (code, _, err) = flexloop(&["run", "scenes/grasp-octagon-i.toml", "--rerun", "somewhere"]);
    assert_eq!(code, 2);
    assert!(err.contains("save=FILE.rrd"), "{err}");
}

/// A windowless `rerun` receiver saving what arrives over gRPC, stopped (its whole process
/// group: the Python wrapper and the viewer binary it starts) when dropped.
struct Receiver {
    child: std::process::Child,
    port: u16,
}

impl Receiver {
    fn start(save: &Path) -> Receiver {
        use std::os::unix::process::CommandExt;
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let bin = rerun_command();
        let child = Command::new(&bin)
            .args(["--bind", "127.0.0.1", "--port", &port.to_string(), "--save"])
            .arg(save)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot start `{bin}` ({e}): the live test needs the Rerun command matching the SDK, `pip install rerun-sdk==0.36.*` (or set FLEXLOOP_RERUN to it)"
                )
            });
        let receiver = Receiver { child, port };
        let start = Instant::now();
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "the receiver did not listen on port {port} within 60 s"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        receiver
    }
}

impl Receiver {
    /// Sends `signal` (`INT`, `KILL`) to the receiver's whole process group.
    fn signal(&self, signal: &str) {
        let group = format!("-{}", self.child.id());
        Command::new("kill")
            .args([&format!("-{signal}"), "--", &group])
            .status()
            .ok();
    }

    /// Kills the receiver at once, as a crash would.
    fn crash(mut self) {
        self.signal("KILL");
        self.child.wait().ok();
        std::mem::forget(self);
    }
}

impl Drop for Receiver {
    fn drop(&mut self) {
        self.signal("INT");
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.signal("KILL");
        self.child.wait().ok();
    }
}

#[test]
fn a_run_streamed_live_arrives_as_it_was_saved() {
    let dir = Scratch::new("rrd-live");
    let (live, saved) = (dir.path("live.rrd"), dir.path("saved.rrd"));
    let receiver = Receiver::start(&live);
    let url = format!("connect=rerun+http://127.0.0.1:{}/proxy", receiver.port);
    run_octagon(
        &[url, format!("save={}", saved.display())],
        &dir.path("out"),
    );
    let expected = rows_per_entity(&chunks(&saved));
    assert!(expected.len() >= GRASP_ENTITIES.len(), "{expected:?}");
    // The run flushed its gRPC sink before it exited; the receiver writes to its file on its own
    // time: wait until everything is there.
    let start = Instant::now();
    loop {
        let arrived = rows_per_entity(&chunks(&live));
        if arrived == expected {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "after 30 s the receiver holds {arrived:?}, the saved recording {expected:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    drop(receiver);
    // Component values and timelines too, by the rerun command's own comparison (which leaves
    // out the wall-clock `log_time`).
    let bin = rerun_command();
    let compare = Command::new(&bin)
        .args(["rrd", "compare", "--unordered"])
        .args([&live, &saved])
        .output()
        .unwrap();
    assert!(
        compare.status.success(),
        "rerun rrd compare: {}",
        String::from_utf8_lossy(&compare.stdout)
    );
}

#[test]
fn connecting_to_a_viewer_that_is_not_there_is_refused_at_once() {
    // Port 1 on loopback: nothing listens there.
    let (code, _, err) = flexloop(&[
        "run",
        "scenes/grasp-octagon-i.toml",
        "--rerun",
        "connect=rerun+http://127.0.0.1:1/proxy",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("nothing answers at 127.0.0.1:1") && err.contains("--rerun spawn"),
        "{err}"
    );
}

#[test]
fn a_viewer_that_crashes_mid_run_loses_nothing_of_the_run() {
    let dir = Scratch::new("rrd-dies");
    let live = dir.path("live.rrd");
    let out = dir.path("out");
    let receiver = Receiver::start(&live);
    let url = format!("connect=rerun+http://127.0.0.1:{}/proxy", receiver.port);
    let child = Command::new(env!("CARGO_BIN_EXE_flexloop"))
        .args([
            "run",
            "scenes/grasp-sponge-i.toml",
            "--rerun",
            &url,
            "--out",
        ])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Kill the viewer while the run (about 1 s in the test profile) streams to it.
    std::thread::sleep(Duration::from_millis(250));
    let mut child = child;
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run ended before the viewer was killed: this test needs a longer run"
    );
    receiver.crash();
    let done = child.wait_with_output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&done.stdout),
        String::from_utf8_lossy(&done.stderr),
    );
    // The run goes on to its end: metrics printed, logs written, then the stream's failure.
    assert_ne!(done.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("grasp-sponge-i: held true"), "{stdout}");
    assert!(stderr.contains("streaming to --rerun"), "{stderr}");
    for log in ["grasp-sponge-i.json", "grasp-sponge-i.csv"] {
        assert!(out.join(log).exists(), "{log} missing");
    }
}
