//! Deterministic sharding: run `i` belongs to shard `i mod N`; a shard appends each finished
//! run to a partial file (so a cut loses only the runs in flight), renames it into place when
//! all its runs are done, and a merge checks that the shards add up to the whole study.
//!
//! A shard file is JSON lines: a [`ShardHeader`], then one `{"index": i, "row": {…}}` per run, in
//! the order the runs finished.

use crate::{Row, Study, StudyError, StudyFile};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The format's name in every shard header.
pub const SHARD_FORMAT: &str = "flexloop-study-shard";

/// The format's version.
pub const SHARD_VERSION: u32 = 1;

/// Which part of a study to run: shard `index` of `count` (`index` from 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// From 0 to `count − 1`.
    pub index: usize,
    /// How many shards the study is cut into.
    pub count: usize,
}

impl Shard {
    /// The whole study as one shard.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// A shard, checked.
    pub fn new(index: usize, count: usize) -> Result<Self, StudyError> {
        if count == 0 || index >= count {
            return Err(StudyError::ShardSpec(format!(
                "shard {index}/{count} is not a shard: the index runs from 0 to the count less one"
            )));
        }
        Ok(Shard { index, count })
    }

    /// Whether run `run` is this shard's.
    pub fn owns(self, run: usize) -> bool {
        run % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = StudyError;
    /// `K/N`, K from 0.
    fn from_str(s: &str) -> Result<Self, StudyError> {
        let bad = || {
            StudyError::ShardSpec(format!(
                "--shard {s}: write K/N, shard K (from 0) of N, e.g. 0/4"
            ))
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        Shard::new(
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        )
    }
}

/// The shard of this process when none is given: from a Slurm job array or a Kubernetes Indexed
/// Job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardFromEnv {
    /// `SLURM_ARRAY_TASK_ID` less `SLURM_ARRAY_TASK_MIN`, of `SLURM_ARRAY_TASK_COUNT`.
    Slurm(Shard),
    /// `JOB_COMPLETION_INDEX`, of the count passed explicitly.
    Kubernetes(Shard),
    /// Neither: the whole study.
    Whole,
}

impl ShardFromEnv {
    /// Reads the shard from `var` (the process environment in use), with `count` the count
    /// given on the command line (`--shards`; Kubernetes does not put it in the environment).
    pub fn read(
        var: impl Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Self, StudyError> {
        let number = |name: &str| -> Result<Option<usize>, StudyError> {
            match var(name) {
                None => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| {
                    StudyError::ShardSpec(format!("{name}={v} is not a whole number"))
                }),
            }
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let n = number("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| {
                StudyError::ShardSpec(
                    "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not: submit with sbatch --array".into(),
                )
            })?;
            let k = id.checked_sub(min).ok_or_else(|| {
                StudyError::ShardSpec(format!(
                    "SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}"
                ))
            })?;
            if count.is_some_and(|c| c != n) {
                return Err(StudyError::ShardSpec(format!(
                    "--shards {} disagrees with the Slurm array's {n} tasks",
                    count.unwrap_or(0)
                )));
            }
            return Ok(ShardFromEnv::Slurm(Shard::new(k, n)?));
        }
        if let Some(k) = number("JOB_COMPLETION_INDEX")? {
            let n = count.ok_or_else(|| {
                StudyError::ShardSpec(format!(
                    "JOB_COMPLETION_INDEX={k} is set but not the count: pass --shards N (the Job's completions)"
                ))
            })?;
            return Ok(ShardFromEnv::Kubernetes(Shard::new(k, n)?));
        }
        match count {
            Some(n) if n != 1 => Err(StudyError::ShardSpec(format!(
                "--shards {n} without a shard index: give --shard K/{n}, or run in a Slurm array or a Kubernetes Indexed Job"
            ))),
            _ => Ok(ShardFromEnv::Whole),
        }
    }

    /// The shard.
    pub fn shard(self) -> Shard {
        match self {
            ShardFromEnv::Slurm(s) | ShardFromEnv::Kubernetes(s) => s,
            ShardFromEnv::Whole => Shard::WHOLE,
        }
    }
}

/// The first line of a shard file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardHeader {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// [`SHARD_VERSION`].
    pub version: u32,
    /// The study's kind.
    pub kind: String,
    /// The study's name.
    pub study: String,
    /// The study file, as given to the shard's command (the merge reads it unless told another).
    pub study_file: PathBuf,
    /// [`StudyFile::hash`].
    pub study_hash: String,
    /// The shard's index, from 0.
    pub shard: usize,
    /// The shard count.
    pub shards: usize,
    /// The study's run count.
    pub runs: usize,
}

impl ShardHeader {
    fn new(file: &StudyFile, shard: Shard, runs: usize) -> Self {
        ShardHeader {
            format: SHARD_FORMAT.into(),
            version: SHARD_VERSION,
            kind: file.kind.name().into(),
            study: file.name.clone(),
            study_file: file.path.clone(),
            study_hash: file.hash(),
            shard: shard.index,
            shards: shard.count,
            runs,
        }
    }

    /// Whether `other` is a shard file of the same study cut the same way (the study file's
    /// path may differ: the same study may be read from another folder).
    fn same_study(&self, other: &ShardHeader) -> bool {
        self.kind == other.kind
            && self.study_hash == other.study_hash
            && self.shards == other.shards
            && self.runs == other.runs
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunLine {
    index: usize,
    row: Row,
}

/// The name of shard `shard`'s file for a study of `kind`.
pub fn shard_file_name(kind: &str, shard: Shard) -> String {
    format!("{kind}-shard-{}-of-{}.jsonl", shard.index, shard.count)
}

fn partial_name(kind: &str, shard: Shard) -> String {
    format!(".{}.partial", shard_file_name(kind, shard))
}

/// How a shard's run went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardOutcome {
    /// The shard file written.
    pub path: PathBuf,
    /// Runs of the shard.
    pub runs: usize,
    /// Runs found finished from an earlier, cut attempt and kept.
    pub resumed: usize,
}

/// Runs `shard` of `study` (read from `file`) into `dir` on `jobs` threads, calling `progress`
/// with (runs done, runs of the shard) as runs finish. Resumes from the shard's partial file
/// when an earlier attempt was cut; a finished shard file is left as it is.
pub fn run_shard(
    file: &StudyFile,
    study: &dyn Study,
    shard: Shard,
    dir: &Path,
    jobs: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ShardOutcome, StudyError> {
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| StudyError::Write { path, source }
    };
    std::fs::create_dir_all(dir).map_err(write_err(dir))?;
    let header = ShardHeader::new(file, shard, study.runs());
    let mine: Vec<usize> = (0..header.runs).filter(|&i| shard.owns(i)).collect();
    let done_path = dir.join(shard_file_name(&header.kind, shard));
    if done_path.exists() {
        let done = read_shard(&done_path)?;
        if !header.same_study(&done.header) || done.header.shard != shard.index {
            return Err(StudyError::Shard {
                path: done_path,
                message: "a finished shard of another study (or cut another way) is in the way: move it, or give another --out".into(),
            });
        }
        progress(mine.len(), mine.len());
        return Ok(ShardOutcome {
            path: done_path,
            runs: mine.len(),
            resumed: mine.len(),
        });
    }
    let partial = dir.join(partial_name(&header.kind, shard));
    let kept = resume(&partial, &header)?;
    // The kept runs, rewritten without a cut last line, then appended to as runs finish.
    let mut text = serde_json::to_string(&header).expect("a header serialises") + "\n";
    for (index, row) in &kept {
        text += &line(*index, row);
    }
    let tmp = dir.join(format!("{}.tmp", partial_name(&header.kind, shard)));
    std::fs::write(&tmp, &text).map_err(write_err(&tmp))?;
    std::fs::rename(&tmp, &partial).map_err(write_err(&partial))?;
    let out = std::fs::OpenOptions::new()
        .append(true)
        .open(&partial)
        .map_err(write_err(&partial))?;
    let todo: Vec<usize> = mine
        .iter()
        .copied()
        .filter(|i| !kept.contains_key(i))
        .collect();
    let resumed = kept.len();
    progress(resumed, mine.len());
    run_all(study, &todo, jobs, &Mutex::new(out), &partial, |done| {
        progress(resumed + done, mine.len())
    })?;
    std::fs::rename(&partial, &done_path).map_err(write_err(&done_path))?;
    Ok(ShardOutcome {
        path: done_path,
        runs: mine.len(),
        resumed,
    })
}

fn line(index: usize, row: &Row) -> String {
    let l = RunLine {
        index,
        row: row.clone(),
    };
    serde_json::to_string(&l).expect("a row serialises") + "\n"
}

/// The runs a cut attempt finished: every whole line of `partial` after a header matching
/// `header` (a last line cut off by the cut is dropped).
fn resume(partial: &Path, header: &ShardHeader) -> Result<BTreeMap<usize, Row>, StudyError> {
    let Ok(text) = std::fs::read_to_string(partial) else {
        return Ok(BTreeMap::new());
    };
    let bad = |message: String| StudyError::Shard {
        path: partial.to_path_buf(),
        message,
    };
    let mut lines = text.split_inclusive('\n');
    let Some(first) = lines.next().filter(|l| l.ends_with('\n')) else {
        return Ok(BTreeMap::new());
    };
    let found: ShardHeader = serde_json::from_str(first).map_err(|e| {
        bad(format!(
            "line 1 is not a shard header ({e}): delete the file to start the shard afresh"
        ))
    })?;
    if !header.same_study(&found) || found.shard != header.shard {
        return Err(bad(
            "an unfinished shard of another study (or cut another way): delete it to start this one".into(),
        ));
    }
    let mut kept = BTreeMap::new();
    for (n, l) in lines.enumerate() {
        if !l.ends_with('\n') {
            break; // cut off mid-write: the run is run again
        }
        let r: RunLine = serde_json::from_str(l).map_err(|e| {
            bad(format!(
                "line {} is corrupt ({e}): delete the file to run the shard afresh",
                n + 2
            ))
        })?;
        kept.insert(r.index, r.row);
    }
    Ok(kept)
}

/// Runs `todo` on `jobs` threads, appending each row to `out` as it finishes; stops taking new
/// runs at the first error (the runs finished stay in the partial file).
fn run_all(
    study: &dyn Study,
    todo: &[usize],
    jobs: usize,
    out: &Mutex<std::fs::File>,
    path: &Path,
    progress: impl Fn(usize) + Sync,
) -> Result<(), StudyError> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failed: Mutex<Option<StudyError>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(todo.len()) {
            s.spawn(|| loop {
                if failed.lock().map_or(true, |f| f.is_some()) {
                    break;
                }
                let Some(&index) = todo.get(next.fetch_add(1, Ordering::SeqCst)) else {
                    break;
                };
                let written = study.run(index).and_then(|row| {
                    let mut f = out.lock().expect("no thread panicked holding the file");
                    f.write_all(line(index, &row).as_bytes())
                        .and_then(|()| f.flush())
                        .map_err(|source| StudyError::Write {
                            path: path.to_path_buf(),
                            source,
                        })
                });
                match written {
                    Ok(()) => progress(done.fetch_add(1, Ordering::SeqCst) + 1),
                    Err(e) => {
                        if let Ok(mut f) = failed.lock() {
                            f.get_or_insert(e);
                        }
                    }
                }
            });
        }
    });
    match failed.into_inner().ok().flatten() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A shard file, read whole.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardRows {
    /// Its header.
    pub header: ShardHeader,
    /// Its runs, by index.
    pub rows: BTreeMap<usize, Row>,
}

/// Reads a finished shard file, strictly: a header, then whole lines of runs that are the
/// shard's own, each once.
pub fn read_shard(path: &Path) -> Result<ShardRows, StudyError> {
    let bad = |message: String| StudyError::Shard {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    if !text.ends_with('\n') {
        return Err(bad(
            "its last line is cut off: run the shard again (it resumes from its runs)".into(),
        ));
    }
    let mut lines = text.lines();
    let header: ShardHeader = lines
        .next()
        .ok_or_else(|| bad("empty".into()))
        .and_then(|l| serde_json::from_str(l).map_err(|e| bad(format!("line 1: {e}"))))?;
    if header.format != SHARD_FORMAT || header.version != SHARD_VERSION {
        return Err(bad(format!(
            "not a {SHARD_FORMAT} file of version {SHARD_VERSION} (found {} version {})",
            header.format, header.version
        )));
    }
    let shard = Shard::new(header.shard, header.shards).map_err(|e| bad(e.to_string()))?;
    let mut rows = BTreeMap::new();
    for (n, l) in lines.enumerate() {
        let r: RunLine = serde_json::from_str(l).map_err(|e| {
            bad(format!(
                "line {} is corrupt: {e}; run the shard again",
                n + 2
            ))
        })?;
        if r.index >= header.runs || !shard.owns(r.index) {
            return Err(bad(format!(
                "line {}: run {} is not shard {}/{}'s",
                n + 2,
                r.index,
                shard.index,
                shard.count
            )));
        }
        if rows.insert(r.index, r.row).is_some() {
            return Err(bad(format!("line {}: run {} twice", n + 2, r.index)));
        }
    }
    let want = (0..header.runs).filter(|&i| shard.owns(i)).count();
    if rows.len() != want {
        return Err(bad(format!(
            "{} of its {want} runs: run the shard again to finish it",
            rows.len()
        )));
    }
    Ok(ShardRows { header, rows })
}

/// Reads every shard file in `dirs` and checks that they are one study's shards, each present
/// once; returns the header of shard 0 and every run's row in index order.
pub fn merge(dirs: &[PathBuf]) -> Result<(ShardHeader, Vec<Row>), StudyError> {
    let mut shards: BTreeMap<usize, (PathBuf, ShardRows)> = BTreeMap::new();
    let mut first: Option<(PathBuf, ShardHeader)> = None;
    for dir in dirs {
        let entries = std::fs::read_dir(dir).map_err(|e| StudyError::Shard {
            path: dir.clone(),
            message: format!("cannot read the folder: {e}"),
        })?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.contains("-shard-") && n.ends_with(".jsonl"))
            })
            .collect();
        paths.sort();
        for path in paths {
            let s = read_shard(&path)?;
            match &first {
                None => first = Some((path.clone(), s.header.clone())),
                Some((p0, h0)) if !h0.same_study(&s.header) => {
                    return Err(StudyError::Shard {
                        path,
                        message: format!(
                            "not of the same study as {} (kind, hash, shard count or run count differ): merge one study's shards",
                            p0.display()
                        ),
                    })
                }
                Some(_) => {}
            }
            if let Some((other, _)) = shards.get(&s.header.shard) {
                return Err(StudyError::Shard {
                    path,
                    message: format!(
                        "shard {} is also in {}: merge each shard once",
                        s.header.shard,
                        other.display()
                    ),
                });
            }
            shards.insert(s.header.shard, (path, s));
        }
    }
    let Some((_, header)) = first else {
        return Err(StudyError::Shard {
            path: dirs.first().cloned().unwrap_or_default(),
            message: "no shard files (NAME-shard-K-of-N.jsonl) here".into(),
        });
    };
    let missing: Vec<String> = (0..header.shards)
        .filter(|k| !shards.contains_key(k))
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(StudyError::Shard {
            path: dirs.first().cloned().unwrap_or_default(),
            message: format!(
                "shards {} of {} are missing: run them (--shard K/{}) and merge again",
                missing.join(", "),
                header.shards,
                header.shards
            ),
        });
    }
    let mut rows = Vec::with_capacity(header.runs);
    let mut all: BTreeMap<usize, Row> = BTreeMap::new();
    for (_, (_, s)) in shards {
        all.extend(s.rows);
    }
    for i in 0..header.runs {
        rows.push(all.remove(&i).expect("each shard holds all its runs"));
    }
    let header0 = ShardHeader { shard: 0, ..header };
    Ok((header0, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_cover_every_run_once() {
        for n in 1..6 {
            for run in 0..40 {
                let owners = (0..n)
                    .filter(|&k| Shard::new(k, n).unwrap().owns(run))
                    .count();
                assert_eq!(owners, 1, "run {run} of {n} shards");
            }
        }
        assert!("3/3".parse::<Shard>().is_err());
        assert!("0/0".parse::<Shard>().is_err());
        assert!("a/2".parse::<Shard>().is_err());
        assert_eq!(
            "1/4".parse::<Shard>().unwrap(),
            Shard { index: 1, count: 4 }
        );
    }

    #[test]
    fn the_shard_is_read_from_a_slurm_array_or_an_indexed_job() {
        // An array submitted as --array=5-8: task ids 5..8, the shard is the id less the min.
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "7"),
            ("SLURM_ARRAY_TASK_MIN", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(
            ShardFromEnv::read(env(&slurm), None).unwrap(),
            ShardFromEnv::Slurm(Shard { index: 2, count: 4 })
        );
        assert!(ShardFromEnv::read(env(&slurm), Some(3)).is_err());
        let k8s = [("JOB_COMPLETION_INDEX", "2")];
        assert_eq!(
            ShardFromEnv::read(env(&k8s), Some(3)).unwrap(),
            ShardFromEnv::Kubernetes(Shard { index: 2, count: 3 })
        );
        let e = ShardFromEnv::read(env(&k8s), None).unwrap_err().to_string();
        assert!(e.contains("--shards"), "{e}");
        assert!(ShardFromEnv::read(env(&k8s), Some(2)).is_err());
        assert_eq!(
            ShardFromEnv::read(env(&[]), None).unwrap(),
            ShardFromEnv::Whole
        );
        assert!(ShardFromEnv::read(env(&[]), Some(3)).is_err());
        let bad = [
            ("SLURM_ARRAY_TASK_ID", "x"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ];
        assert!(ShardFromEnv::read(env(&bad), None).is_err());
    }
}
