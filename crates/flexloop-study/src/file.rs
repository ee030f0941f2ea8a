//! The study file: `[study]` names the kind, the scene and the seed; the kind's own section
//! (`[atlas]`, `[design]`, `[robustness]`) says what to run.

use crate::{Study, StudyError};
use flexloop_scene::{self as scene, Scene};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The three kinds of study.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyKind {
    /// The reachable-stiffness atlas over held main-point positions.
    Atlas,
    /// The design search for a target distribution.
    Design,
    /// Monte Carlo robustness of a grasp.
    Robustness,
}

impl StudyKind {
    /// Its name in study files and result files.
    pub fn name(self) -> &'static str {
        match self {
            StudyKind::Atlas => "atlas",
            StudyKind::Design => "design",
            StudyKind::Robustness => "robustness",
        }
    }

    fn parse(text: &str) -> Option<Self> {
        [StudyKind::Atlas, StudyKind::Design, StudyKind::Robustness]
            .into_iter()
            .find(|k| k.name() == text)
    }
}

/// A study file, read.
#[derive(Debug, Clone)]
pub struct StudyFile {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its whole text.
    pub text: String,
    /// `[study] name`.
    pub name: String,
    /// `[study] kind`.
    pub kind: StudyKind,
    /// `[study] scene`, relative to the study file's folder.
    pub scene_path: PathBuf,
    /// `[study] seed` (default 1): every run's numbers are drawn from it and the run's index.
    pub seed: u64,
    /// The kind's own section.
    pub section: toml::Table,
    /// The scene, loaded.
    pub scene: Scene,
}

impl StudyFile {
    /// Reads and checks the study file at `path` and loads its scene.
    pub fn load(path: &Path) -> Result<Self, StudyError> {
        let text = std::fs::read_to_string(path).map_err(|source| StudyError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |message: String| StudyError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| invalid(e.to_string()))?;
        let study = table
            .get("study")
            .and_then(|v| v.as_table())
            .ok_or_else(|| {
                invalid("no [study] section: add one with kind, name and scene".into())
            })?;
        for key in study.keys() {
            if !["kind", "name", "scene", "seed"].contains(&key.as_str()) {
                return Err(invalid(format!(
                    "[study] has no key `{key}` (keys: kind, name, scene, seed)"
                )));
            }
        }
        let text_of = |key: &str| {
            study.get(key).and_then(|v| v.as_str()).ok_or_else(|| {
                invalid(format!(
                    "[study] {key} is missing or not text: write {key} = \"…\""
                ))
            })
        };
        let kind_text = text_of("kind")?;
        let kind = StudyKind::parse(kind_text).ok_or_else(|| {
            invalid(format!(
                "[study] kind = \"{kind_text}\" is not a study: write atlas, design or robustness"
            ))
        })?;
        let name = text_of("name")?.to_string();
        let scene_path = path
            .parent()
            .unwrap_or(Path::new("."))
            .join(text_of("scene")?);
        let seed = match study.get("seed") {
            None => 1,
            Some(v) => v
                .as_integer()
                .and_then(|s| u64::try_from(s).ok())
                .ok_or_else(|| {
                    invalid(format!("[study] seed = {v:?} is not a whole number ≥ 0"))
                })?,
        };
        let section = match table.get(kind.name()) {
            Some(toml::Value::Table(t)) => t.clone(),
            Some(_) => return Err(invalid(format!("[{}] is not a section", kind.name()))),
            None => {
                return Err(invalid(format!(
                    "a {0} study needs a [{0}] section (see docs/studies.md)",
                    kind.name()
                )))
            }
        };
        for key in table.keys() {
            if key != "study" && key != kind.name() {
                return Err(invalid(format!(
                    "section [{key}] is not read by a {} study: remove it",
                    kind.name()
                )));
            }
        }
        let scene = scene::load(&scene_path).map_err(|source| StudyError::Scene {
            study: path.to_path_buf(),
            source,
        })?;
        Ok(StudyFile {
            path: path.to_path_buf(),
            text,
            name,
            kind,
            scene_path,
            seed,
            section,
            scene,
        })
    }

    /// The study's hash: SHA-256 over the study file's text, the scene's and its shared
    /// mechanism file's, so that shards of an edited study (or scene) never merge.
    pub fn hash(&self) -> String {
        let mut h = Sha256::new();
        for part in [self.text.as_str(), self.scene.text.as_str()] {
            h.update((part.len() as u64).to_le_bytes());
            h.update(part.as_bytes());
        }
        if let Some(m) = &self.scene.mechanism_file {
            let text = std::fs::read(m).unwrap_or_default();
            h.update((text.len() as u64).to_le_bytes());
            h.update(&text);
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// An error naming this file.
    pub fn invalid(&self, message: impl Into<String>) -> StudyError {
        StudyError::Invalid {
            path: self.path.clone(),
            message: message.into(),
        }
    }

    /// Builds the study of its kind.
    pub fn build(&self) -> Result<Box<dyn Study>, StudyError> {
        match self.kind {
            StudyKind::Robustness => Ok(Box::new(crate::robustness::RobustnessStudy::new(self)?)),
            StudyKind::Atlas => Ok(Box::new(crate::atlas::AtlasStudy::new(self)?)),
            StudyKind::Design => Ok(Box::new(crate::design::DesignStudy::new(self)?)),
        }
    }
}

/// A deterministic generator for run `index` of a study seeded `seed` (SplitMix64 over the
/// pair): the same numbers on every machine, whatever shard the run falls in.
#[derive(Debug, Clone)]
pub struct RunDice(u64);

impl RunDice {
    /// The generator of run `index`.
    pub fn new(seed: u64, index: usize) -> Self {
        let mut d = RunDice(seed ^ (index as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        d.next_u64();
        d
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform on [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
