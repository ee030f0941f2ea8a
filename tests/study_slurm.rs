//! A study on a real Slurm cluster: tests/slurm/cluster starts a one-node cluster in a scratch
//! folder (installing munge and Slurm with apt when missing), scenes/studies/jobs/submit sends
//! the small robustness study as a job array of 4 shards (study-array.sbatch, one CPU each) and
//! the merge depending on it (study-merge.sbatch, afterok), and the merged report must equal the
//! unsharded run's byte for byte. The daemons are stopped by their PIDs whatever happened (a
//! guard's drop). The cluster needs no accounting: the test polls `squeue` and the files. One
//! shard is then run again as a job of its own (`study-array.sbatch STUDY OUT K/N`), the same
//! bytes.
//!
//! Not root and no sudo, with the packages missing, the test fails naming them (it is never
//! skipped); tests/run installs them first.

mod common;

use common::{assert_same_report, crate_path, path, scratch};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const STUDY: &str = "tests/data/study-robustness-small.toml";
const KIND: &str = "robustness";
/// The array's tasks: the shard count.
const SHARDS: usize = 4;
/// How long the array and the merge may take, from their submission.
const JOBS_TIMEOUT: Duration = Duration::from_secs(90);

/// The variables a shard command reads, cleared for the unsharded run and the submission (the
/// test may itself run inside a Slurm job or a pod).
/// The states of a job not yet done (squeue may also list jobs just ended, in theirs).
const ACTIVE: [&str; 7] = [
    "PENDING",
    "CONFIGURING",
    "RUNNING",
    "COMPLETING",
    "SUSPENDED",
    "REQUEUED",
    "RESIZING",
];

const SHARD_VARS: [&str; 5] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_COUNT",
    "SLURM_CPUS_PER_TASK",
    "JOB_COMPLETION_INDEX",
];

/// The test cluster in `dir`, stopped (its daemons killed by their recorded PIDs) on drop.
struct Cluster {
    dir: PathBuf,
}

impl Cluster {
    fn script() -> PathBuf {
        crate_path("tests/slurm/cluster")
    }

    /// Starts the cluster; the guard exists before the start, so a half-started cluster (one
    /// daemon up, the next failing) is stopped too.
    fn start(dir: &Path) -> Cluster {
        let cluster = Cluster {
            dir: dir.to_path_buf(),
        };
        let out = Command::new(Self::script())
            .arg("start")
            .arg(dir)
            .output()
            .expect("tests/slurm/cluster runs (bash)");
        assert!(
            out.status.success(),
            "tests/slurm/cluster start {} failed ({}):\n{}{}",
            dir.display(),
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        cluster
    }

    fn conf(&self) -> PathBuf {
        self.dir.join("etc/slurm.conf")
    }

    /// A Slurm client command for this cluster (never the machine's own configuration).
    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", self.conf());
        for v in SHARD_VARS {
            c.env_remove(v);
        }
        c
    }

    /// The jobs `ids` as squeue lists them: all its lines, those of jobs not yet done, and
    /// those of jobs ended otherwise than completed. squeue lists no job that has ended a while
    /// (and refuses ids it no longer knows): none active then.
    fn jobs(&self, ids: &[&str]) -> (String, Vec<String>, Vec<String>) {
        let q = self
            .command("squeue")
            .args(["-h", "-o", "%i %T %r", "-j", &ids.join(",")])
            .output()
            .expect("squeue runs");
        let listed = String::from_utf8_lossy(&q.stdout).into_owned();
        let state = |l: &str| l.split_whitespace().nth(1).unwrap_or("").to_string();
        let active = listed
            .lines()
            .filter(|l| ACTIVE.contains(&state(l).as_str()))
            .map(String::from)
            .collect();
        let ended_badly = listed
            .lines()
            .filter(|l| !ACTIVE.contains(&state(l).as_str()) && state(l) != "COMPLETED")
            .map(String::from)
            .collect();
        (listed, active, ended_badly)
    }

    /// The tail of the daemons' logs, for a failure's message.
    fn logs(&self) -> String {
        tails(&self.dir.join("log"), 30)
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let t = Instant::now();
        match Command::new(Self::script())
            .arg("stop")
            .arg(&self.dir)
            .output()
        {
            Ok(o) if o.status.success() => {
                eprintln!("cluster stop: {:.1} s", t.elapsed().as_secs_f64())
            }
            Ok(o) => eprintln!(
                "tests/slurm/cluster stop {} failed: {}",
                self.dir.display(),
                String::from_utf8_lossy(&o.stderr)
            ),
            Err(e) => eprintln!("tests/slurm/cluster stop: {e}"),
        }
    }
}

/// Stops the clusters of earlier runs of this test whose process is gone without its guard's
/// drop (killed): `flexloop-study_slurm-PID/cluster` in the temporary folder, PID not running.
/// The script stops only daemons whose command line names that folder.
fn stop_abandoned_clusters() {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name.strip_prefix("flexloop-study_slurm-") else {
            continue;
        };
        let cluster = e.path().join("cluster");
        let gone = !Path::new("/proc").join(pid).exists();
        let recorded = std::fs::read_dir(cluster.join("run")).is_ok_and(|d| {
            d.flatten()
                .any(|f| f.file_name().to_string_lossy().ends_with(".pid"))
        });
        if gone && recorded {
            drop(Cluster { dir: cluster });
        }
    }
}

/// The last `n` lines of every file in `dir`, each headed by its name.
fn tails(dir: &Path, n: usize) -> String {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.sort();
    let mut s = String::new();
    for f in files.iter().filter(|f| f.is_file()) {
        let text = std::fs::read_to_string(f).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        s += &format!("--- {}\n", f.display());
        for l in &lines[lines.len().saturating_sub(n)..] {
            s += l;
            s += "\n";
        }
    }
    s
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn slurm_array_of_shards_and_dependent_merge_equal_the_unsharded_run() {
    let whole_test = Instant::now();
    let root = scratch("study_slurm");

    // The unsharded run, for reference.
    let whole = root.join("whole");
    let t = Instant::now();
    let mut c = Command::new(env!("CARGO_BIN_EXE_flexloop"));
    c.args(["study", STUDY, "--out", path(&whole)])
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    for v in SHARD_VARS {
        c.env_remove(v);
    }
    let out = c.output().expect("the flexloop binary runs");
    assert!(out.status.success(), "the unsharded study:\n{}", text(&out));
    let unsharded_s = t.elapsed().as_secs_f64();

    stop_abandoned_clusters();
    let t = Instant::now();
    let cluster = Cluster::start(&root.join("cluster"));
    let start_s = t.elapsed().as_secs_f64();

    // The array (one CPU per task, overriding the script's 4) and the merge after it.
    let results = root.join("results");
    let t = Instant::now();
    let out = cluster
        .command(path(&crate_path("scenes/studies/jobs/submit")))
        .args(["--cpus-per-task=1", STUDY, path(&results)])
        .arg(SHARDS.to_string())
        .env("FLEXLOOP", env!("CARGO_BIN_EXE_flexloop"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("scenes/studies/jobs/submit runs");
    assert!(
        out.status.success(),
        "submit:\n{}\n{}",
        text(&out),
        cluster.logs()
    );
    let ids: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .map(String::from)
        .collect();
    assert_eq!(ids.len(), 2, "submit prints ARRAY MERGE:\n{}", text(&out));
    let (array, merge) = (ids[0].as_str(), ids[1].as_str());

    // Wait until neither job is queued or running (squeue lists no finished job), then for the
    // report.
    let logs = results.join("logs");
    let failure = |what: String| -> String {
        format!(
            "{what}\n=== job logs\n{}=== daemons\n{}",
            tails(&logs, 40),
            cluster.logs()
        )
    };
    let deadline = t + JOBS_TIMEOUT;
    let mut array_done_s = None;
    loop {
        let (listed, active, ended_badly) = cluster.jobs(&[array, merge]);
        assert!(
            ended_badly.is_empty() && !listed.contains("DependencyNeverSatisfied"),
            "{}",
            failure(format!(
                "a job failed (or a shard did, cancelling the merge):\n{listed}"
            ))
        );
        if array_done_s.is_none()
            && !active
                .iter()
                .any(|l| l.starts_with(&format!("{array}_")) || l.starts_with(&format!("{array} ")))
        {
            array_done_s = Some(t.elapsed().as_secs_f64());
        }
        // squeue refuses ids it no longer knows (all finished and purged): as good as done; a
        // controller gone says so below, the report missing.
        if active.is_empty() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{}",
            failure(format!(
                "the array and the merge were not done {} s after their submission:\n{listed}",
                JOBS_TIMEOUT.as_secs()
            ))
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let jobs_s = t.elapsed().as_secs_f64();
    let report = results.join(format!("{KIND}.md"));
    assert!(
        report.is_file(),
        "{}",
        failure(format!(
            "the jobs ended but the merge wrote no {}",
            report.display()
        ))
    );

    // Every task ran its own shard, on the one CPU asked for.
    for k in 0..SHARDS {
        let shard = results.join(format!("{KIND}-shard-{k}-of-{SHARDS}.jsonl"));
        assert!(
            shard.is_file(),
            "{}",
            failure(format!("no {}", shard.display()))
        );
        let log = std::fs::read_to_string(logs.join(format!("shard-{k}.out"))).unwrap_or_default();
        assert!(
            log.contains(&format!("shard {k} of {SHARDS}"))
                && log.contains(", 1 CPUs:")
                && log.contains(&format!("shard {k}/{SHARDS} ("))
                && log.contains(" on 1 threads"),
            "{}",
            failure(format!(
                "task {k}'s log does not say shard {k} of {SHARDS} on 1 CPU (and the binary 1 thread):\n{log}"
            ))
        );
    }
    let merge_log = std::fs::read_to_string(logs.join("merge.out")).unwrap_or_default();
    assert!(
        merge_log.contains("merging the shards"),
        "{}",
        failure("the merge job's log".into())
    );

    // The merged report is the unsharded run's, byte for byte.
    assert_same_report(&results, &whole, KIND);

    // One shard run again as a job of its own (as after Slurm forgot a failed array), naming
    // its shard: the same bytes as the array's task wrote.
    let again = format!("{KIND}-shard-1-of-{SHARDS}.jsonl");
    let first = std::fs::read(results.join(&again)).unwrap();
    std::fs::remove_file(results.join(&again)).unwrap();
    let t = Instant::now();
    let out = cluster
        .command("sbatch")
        .args(["--parsable", "--cpus-per-task=1"])
        .arg(format!(
            "--output={}",
            path(&logs.join("shard-1-again.out"))
        ))
        .arg(crate_path("scenes/studies/jobs/study-array.sbatch"))
        .args([path(&crate_path(STUDY)), path(&results)])
        .arg(format!("1/{SHARDS}"))
        .env("FLEXLOOP", env!("CARGO_BIN_EXE_flexloop"))
        .output()
        .expect("sbatch runs");
    assert!(
        out.status.success(),
        "sbatch of shard 1 again:\n{}",
        text(&out)
    );
    let id = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let id = id.split(';').next().unwrap_or("").to_string();
    loop {
        let (listed, active, ended_badly) = cluster.jobs(&[&id]);
        assert!(
            ended_badly.is_empty(),
            "{}",
            failure(format!("shard 1's job failed:\n{listed}"))
        );
        if active.is_empty() {
            break;
        }
        assert!(
            t.elapsed() < JOBS_TIMEOUT,
            "{}",
            failure(format!(
                "shard 1's job not done in {} s:\n{listed}",
                JOBS_TIMEOUT.as_secs()
            ))
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let rerun_s = t.elapsed().as_secs_f64();
    assert!(
        std::fs::read(results.join(&again)).ok() == Some(first),
        "{}",
        failure(format!(
            "shard 1 run again as a job of its own is not the array's {again}"
        ))
    );

    drop(cluster);
    eprintln!(
        "unsharded run {unsharded_s:.1} s; cluster start {start_s:.1} s; array of {SHARDS} done {:.1} s after submission, merge done {jobs_s:.1} s after; one shard again as a job {rerun_s:.1} s; whole test {:.1} s",
        array_done_s.unwrap_or(jobs_s),
        whole_test.elapsed().as_secs_f64()
    );
}
