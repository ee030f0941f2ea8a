//! A study's shards as a Kubernetes Indexed Job runs them (scenes/studies/jobs/
//! study-indexed-job.yaml), without a cluster: each shard is `flexloop study STUDY --shards N`
//! with its index in `JOB_COMPLETION_INDEX`, the indexes run out of order into one shared
//! folder, one shard is cut and run again (it resumes, keeping its finished runs), and the merge
//! writes the unsharded run's report byte for byte; a merge with a shard missing, with a shard
//! twice, or with a shard of an edited study is refused, naming the file.

mod common;

use common::{assert_same_report, path, scratch};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The small robustness study: 8 samples of the octagon grasp.
const STUDY: &str = "tests/data/study-robustness-small.toml";
const KIND: &str = "robustness";
/// The Job's `completions`: the shard count.
const N: usize = 4;
/// The order the indexes run in (as a Job's pods may), the cut one (3) run twice.
const ORDER: [usize; 4] = [2, 0, 3, 1];
const CUT: usize = 3;

/// The shard and environment variables a shard command reads, cleared so that a test run
/// inside a Slurm job or a pod is not taken for a shard.
const SHARD_VARS: [&str; 5] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_COUNT",
    "SLURM_CPUS_PER_TASK",
    "JOB_COMPLETION_INDEX",
];

/// `flexloop ARGS` from the crate root, with the shard variables cleared.
fn flexloop(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_flexloop"));
    c.args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    for v in SHARD_VARS {
        c.env_remove(v);
    }
    c
}

fn output(c: &mut Command) -> Output {
    c.output().expect("the flexloop binary runs")
}

fn succeeded(what: &str, out: Output) -> Output {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Pod `index` of the Indexed Job: `JOB_COMPLETION_INDEX=index flexloop study STUDY --shards N
/// --out DIR` (on one thread, so that its runs finish one by one).
fn pod(index: usize, dir: &Path) -> Command {
    let mut c = flexloop(&[
        "study",
        STUDY,
        "--shards",
        &N.to_string(),
        "--out",
        path(dir),
        "--jobs",
        "1",
    ]);
    c.env("JOB_COMPLETION_INDEX", index.to_string());
    c
}

fn shard_name(k: usize) -> String {
    format!("{KIND}-shard-{k}-of-{N}.jsonl")
}

fn partial_name(k: usize) -> String {
    format!(".{}.partial", shard_name(k))
}

/// Kills the child on drop, whatever happened.
struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The lines of a file (each with its newline; a last line cut off without one).
fn lines(text: &str) -> Vec<&str> {
    text.split_inclusive('\n').collect()
}

/// The shared run: the study unsharded, then the Job's indexes out of order into one folder
/// with the cut one run twice.
struct Fixture {
    root: PathBuf,
    /// The unsharded run's folder.
    whole: PathBuf,
    /// The Job's shared volume: the four finished shards.
    results: PathBuf,
    /// The cut shard's partial file as the cut left it (whole lines and a cut-off last one).
    cut_partial: String,
    /// The cut shard's finished runs when it was cut.
    cut_kept: usize,
    /// The cut shard's file after its rerun.
    rerun_shard: String,
    /// What the rerun printed.
    rerun_said: String,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let root = scratch("study_shards");
        let whole = root.join("whole");
        let t = Instant::now();
        succeeded(
            "the unsharded study",
            output(&mut flexloop(&["study", STUDY, "--out", path(&whole)])),
        );
        eprintln!("unsharded run: {:.1} s", t.elapsed().as_secs_f64());
        assert!(
            whole.join(format!("{KIND}-shard-0-of-1.jsonl")).is_file(),
            "the unsharded run writes its one shard file"
        );

        let results = root.join("results");
        let t = Instant::now();
        let mut cut = None;
        for k in ORDER {
            if k != CUT {
                succeeded(&format!("index {k}"), output(&mut pod(k, &results)));
                continue;
            }
            // The pod is cut once its first run is written: killed as an eviction would.
            let partial = results.join(partial_name(k));
            let mut child = Kill(
                pod(k, &results)
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            );
            let deadline = Instant::now() + Duration::from_secs(60);
            loop {
                let text = std::fs::read_to_string(&partial).unwrap_or_default();
                if text.matches('\n').count() >= 2 {
                    break; // the header and one run
                }
                assert!(
                    child.0.try_wait().unwrap().is_none(),
                    "index {k} ended before its first run was written"
                );
                assert!(Instant::now() < deadline, "index {k} wrote no run in 60 s");
                std::thread::sleep(Duration::from_millis(5));
            }
            drop(child);
            assert!(
                !results.join(shard_name(k)).exists(),
                "index {k} finished before it was cut: the cut cannot be tested (runs this short?)"
            );
            // And cut mid-write: half a line of the shard's last run.
            let mut text = std::fs::read_to_string(&partial).unwrap();
            let kept = lines(&text).len() - 1;
            text.push_str(&format!("{{\"index\": {}, \"row\": {{\"sam", k + N));
            std::fs::write(&partial, &text).unwrap();
            cut = Some((text, kept));
        }
        let (cut_partial, cut_kept) = cut.expect("the cut index ran");
        // Kubernetes runs the cut index again (a new pod for the same index).
        let rerun = succeeded(
            &format!("index {CUT} run again"),
            output(&mut pod(CUT, &results)),
        );
        let rerun_said = String::from_utf8_lossy(&rerun.stdout).into_owned();
        eprintln!(
            "{N} shards out of order, one cut and run again: {:.1} s",
            t.elapsed().as_secs_f64()
        );
        let rerun_shard = std::fs::read_to_string(results.join(shard_name(CUT))).unwrap();
        Fixture {
            root,
            whole,
            results,
            cut_partial,
            cut_kept,
            rerun_shard,
            rerun_said,
        }
    })
}

#[test]
fn indexed_job_shards_out_of_order_with_a_cut_merge_to_the_unsharded_report() {
    let f = fixture();
    // The rerun resumed: the cut's whole lines (header and finished runs) open the shard file
    // unchanged, the cut-off line is gone, and the shard holds each of its runs once.
    let cut = lines(&f.cut_partial);
    let header: serde_json::Value = serde_json::from_str(cut[0]).unwrap();
    let runs = header["runs"].as_u64().expect("the header counts the runs") as usize;
    let runs_of_cut = (0..runs).filter(|i| i % N == CUT).count();
    let done = lines(&f.rerun_shard);
    assert!(
        f.cut_kept >= 1 && f.cut_kept < runs_of_cut,
        "the cut left {} of {runs_of_cut} runs",
        f.cut_kept
    );
    assert_eq!(
        done[..=f.cut_kept],
        cut[..=f.cut_kept],
        "the rerun keeps the cut's finished runs, first"
    );
    assert_eq!(
        done.len(),
        1 + runs_of_cut,
        "the header and each of the shard's {runs_of_cut} runs once:\n{}",
        f.rerun_shard
    );
    assert!(done.iter().all(|l| l.ends_with('\n')));
    assert!(
        f.rerun_said
            .contains(&format!("{} kept from an earlier attempt", f.cut_kept)),
        "the rerun says it kept the cut's {} runs:\n{}",
        f.cut_kept,
        f.rerun_said
    );
    assert!(
        !f.results.join(partial_name(CUT)).exists(),
        "the partial file is renamed into place"
    );

    // Counting: a resumed shard runs only what the cut did not finish. Here the kept runs are
    // marked by hand; the rerun of a copy keeps exactly those rows (not one run again).
    let copy = f.root.join("resume-count");
    std::fs::create_dir_all(&copy).unwrap();
    let marked: String = cut
        .iter()
        .enumerate()
        .map(|(n, l)| {
            if n == 0 || n > f.cut_kept {
                return l.to_string();
            }
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["row"]["kept_from_the_cut"] = true.into();
            serde_json::to_string(&v).unwrap() + "\n"
        })
        .collect();
    std::fs::write(copy.join(partial_name(CUT)), &marked).unwrap();
    succeeded("the copy's rerun", output(&mut pod(CUT, &copy)));
    let resumed = std::fs::read_to_string(copy.join(shard_name(CUT))).unwrap();
    assert_eq!(
        resumed.matches("\"kept_from_the_cut\":true").count(),
        f.cut_kept,
        "the rerun keeps the {} finished runs and runs only the rest:\n{resumed}",
        f.cut_kept
    );
    assert_eq!(lines(&resumed).len(), 1 + runs_of_cut);

    // An index that finished and runs again (a pod retried after its shard was written) leaves
    // its shard as it is.
    let before = std::fs::read(f.results.join(shard_name(ORDER[0]))).unwrap();
    succeeded(
        "a finished index run again",
        output(&mut pod(ORDER[0], &f.results)),
    );
    assert_eq!(
        std::fs::read(f.results.join(shard_name(ORDER[0]))).unwrap(),
        before
    );

    // The merge Job: the report into the shared folder, the unsharded run's bytes.
    let t = Instant::now();
    succeeded(
        "the merge",
        output(&mut flexloop(&["study", "merge", path(&f.results)])),
    );
    eprintln!("merge: {:.1} s", t.elapsed().as_secs_f64());
    assert_same_report(&f.results, &f.whole, KIND);
    // --out puts the report elsewhere, the same bytes.
    let elsewhere = f.root.join("report-elsewhere");
    succeeded(
        "the merge with --out",
        output(&mut flexloop(&[
            "study",
            "merge",
            path(&f.results),
            "--out",
            path(&elsewhere),
        ])),
    );
    assert_same_report(&elsewhere, &f.whole, KIND);
}

/// A folder named `name` under the fixture's root holding copies of the shards `ks` from
/// `from`.
fn folder_of(name: &str, from: &Path, ks: &[usize]) -> PathBuf {
    let d = fixture().root.join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    for &k in ks {
        std::fs::copy(from.join(shard_name(k)), d.join(shard_name(k))).unwrap();
    }
    d
}

/// Runs a merge that must be refused; returns its error text, having checked that it wrote no
/// report.
fn refused(what: &str, dirs: &[&Path]) -> String {
    let mut args = vec!["study", "merge"];
    args.extend(dirs.iter().map(|d| path(d)));
    let out = output(&mut flexloop(&args));
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !out.status.success(),
        "a merge with {what} is refused; it exited {}:\n{err}",
        out.status
    );
    for d in dirs {
        assert!(
            !d.join(format!("{KIND}.md")).exists(),
            "a refused merge writes no report ({})",
            d.display()
        );
    }
    err
}

/// The study file with `[study] scene` made absolute (so that it can live elsewhere) and its
/// seed changed: an edited study with the same runs.
fn edited_study(root: &Path) -> PathBuf {
    let original = common::crate_path(STUDY);
    let text = std::fs::read_to_string(&original).unwrap();
    let folder = original.parent().unwrap();
    let mut section = String::new();
    let mut seeded = false;
    let mut out = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            if section == "[study]" && !seeded {
                out.push_str("seed = 4242\n");
                seeded = true;
            }
            section = t.to_string();
        }
        let key = t.split('=').next().unwrap_or("").trim();
        if section == "[study]" && key == "scene" {
            let rel: String = t.split('"').nth(1).expect("scene = \"…\"").into();
            out.push_str(&format!("scene = {:?}\n", path(&folder.join(rel))));
        } else if section == "[study]" && key == "seed" {
            let seed: u64 = t.split('=').nth(1).unwrap().trim().parse().unwrap();
            out.push_str(&format!("seed = {}\n", seed + 1000));
            seeded = true;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(seeded, "the study has a [study] section before another");
    let path = root.join("study-robustness-small-edited.toml");
    std::fs::write(&path, out).unwrap();
    path
}

#[test]
fn merge_refuses_a_missing_shard_a_duplicate_and_a_shard_of_an_edited_study() {
    let f = fixture();

    // Shard 2 missing: named, with the fix.
    let missing = folder_of("missing", &f.results, &[0, 1, 3]);
    let err = refused("shard 2 missing", &[&missing]);
    assert!(
        err.contains("missing") && err.contains(&format!("2 of {N}")),
        "the refusal names the missing shard 2 of {N}:\n{err}"
    );

    // Shard 1 twice, in two folders: both files named.
    let all = folder_of("all", &f.results, &[0, 1, 2, 3]);
    let again = folder_of("again", &f.results, &[1]);
    let err = refused("shard 1 twice", &[&all, &again]);
    assert!(
        err.contains(&shard_name(1)) && err.contains("shard 1"),
        "the refusal names the duplicate shard 1 and its file:\n{err}"
    );

    // Shard 2 of an edited study (its seed changed) among the original's: refused, naming it.
    let edited = edited_study(&f.root);
    let edited_out = f.root.join("edited");
    succeeded(
        "shard 2 of the edited study",
        output(&mut flexloop(&[
            "study",
            path(&edited),
            "--shard",
            &format!("2/{N}"),
            "--out",
            path(&edited_out),
            "--jobs",
            "1",
        ])),
    );
    let mixed = folder_of("mixed", &f.results, &[0, 1, 3]);
    std::fs::copy(edited_out.join(shard_name(2)), mixed.join(shard_name(2))).unwrap();
    let err = refused("a shard of an edited study", &[&mixed]);
    assert!(
        err.contains(&shard_name(2)),
        "the refusal names the edited study's shard file:\n{err}"
    );
}
