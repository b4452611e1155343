//! The learner's checkpoint: buffer, policy and progress, written atomically.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use timeless_core::model::Transition;

/// One evaluated episode (a row of eval.csv).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Episode index.
    pub episode: u64,
    /// True expected cost of the policy trained after it.
    pub eval_cost: f64,
    /// J*.
    pub optimum: f64,
    /// Seconds of model fitting and policy learning.
    pub train_seconds: f64,
    /// Observations delivered.
    pub samples: u64,
    /// Smallest, mean and largest control interval.
    pub interval_min: f64,
    /// Mean control interval.
    pub interval_mean: f64,
    /// Largest control interval.
    pub interval_max: f64,
    /// Wall seconds from Start to End (sim time: the stack's speed).
    #[serde(default)]
    pub collect_seconds: f64,
}

/// Everything needed to resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Episodes completed.
    pub episodes: u64,
    /// Version of the last published policy.
    pub version: u64,
    /// Policy parameters.
    pub params: Vec<f64>,
    /// The replay buffer.
    pub transitions: Vec<Transition>,
    /// Evaluations so far.
    pub rows: Vec<EpisodeRow>,
    /// (optimum, static optimum, zero cost) once known.
    pub references: Option<(f64, f64, f64)>,
}

/// The checkpoint file in `dir`.
pub fn path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.json")
}

/// Writes `bytes` to `path` atomically: temp file, fsync, rename, fsync the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes).context("writing the checkpoint")?;
        f.sync_all().context("fsync of the checkpoint")?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

impl Checkpoint {
    /// Saves into `dir`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        write_atomic(&path(dir), &serde_json::to_vec(self).context("serialising the checkpoint")?)
    }

    /// Loads from `dir`, if a checkpoint exists.
    pub fn load(dir: &Path) -> Result<Option<Self>> {
        let p = path(dir);
        if !p.exists() {
            return Ok(None);
        }
        let text = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        Ok(Some(serde_json::from_slice(&text).with_context(|| format!("parsing {}", p.display()))?))
    }
}
