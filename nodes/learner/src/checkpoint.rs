//! The learner's checkpoint: a small state file rewritten atomically, and the replay buffer
//! appended to (never rewritten), so a checkpoint costs what the episode added.

use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use timeless_core::learner::LearnerSnapshot;
use timeless_core::model::Transition;
use timeless_record::{EpisodeResult, References};

/// Everything but the buffer: enough, with the buffer, to continue bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Episodes completed.
    pub episodes: u64,
    /// Version of the last published policy.
    pub version: u64,
    /// The learner (policy, optimiser moments, model, RNG).
    pub learner: LearnerSnapshot,
    /// Evaluations so far.
    pub rows: Vec<EpisodeResult>,
    /// The plant's references, once known.
    pub references: Option<References>,
    /// The seconds the plant took to compute them.
    #[serde(default)]
    pub references_seconds: Option<f64>,
    /// Transitions in the buffer file that belong to this state.
    pub buffer_len: u64,
    /// Bytes of the buffer file that belong to this state (a torn append beyond is cut off).
    pub buffer_bytes: u64,
}

impl State {
    /// A run before its first episode, its learner as `learner` snapshots it.
    pub fn fresh(learner: LearnerSnapshot) -> Self {
        Self {
            episodes: 0,
            version: 0,
            learner,
            rows: vec![],
            references: None,
            references_seconds: None,
            buffer_len: 0,
            buffer_bytes: 0,
        }
    }
}

/// The checkpoint in one folder.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    dir: PathBuf,
}

/// Writes `bytes` to `path` atomically: temp file, fsync, rename, fsync the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes).with_context(|| format!("writing {}", tmp.display()))?;
        f.sync_all().with_context(|| format!("fsync of {}", tmp.display()))?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

impl Checkpoint {
    /// The checkpoint in `dir`.
    pub fn new(dir: &Path) -> Self {
        Self { dir: dir.to_path_buf() }
    }

    fn state_path(&self) -> PathBuf {
        self.dir.join("state.json")
    }

    /// The append-only buffer file.
    pub fn buffer_path(&self) -> PathBuf {
        self.dir.join("buffer.cbor")
    }

    /// Appends an episode's transitions, then commits the state that includes them.
    pub fn save(&self, state: &mut State, new: &[Transition]) -> Result<()> {
        std::fs::create_dir_all(&self.dir).with_context(|| format!("creating {}", self.dir.display()))?;
        let path = self.buffer_path();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .read(true)
            .write(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        // Whatever lies beyond the committed length is a torn append of a run that died.
        f.set_len(state.buffer_bytes)?;
        f.seek(std::io::SeekFrom::Start(state.buffer_bytes))?;
        let mut frame = Vec::new();
        ciborium::into_writer(&new, &mut frame).context("encoding transitions")?;
        f.write_all(&(frame.len() as u32).to_le_bytes())?;
        f.write_all(&frame)?;
        f.sync_all().context("fsync of the buffer")?;
        state.buffer_bytes += 4 + frame.len() as u64;
        state.buffer_len += new.len() as u64;
        write_atomic(&self.state_path(), &serde_json::to_vec(state).context("serialising the checkpoint")?)
    }

    /// The committed state and buffer, if a checkpoint exists.
    pub fn load(&self) -> Result<Option<(State, Vec<Transition>)>> {
        let p = self.state_path();
        if !p.exists() {
            return Ok(None);
        }
        let text = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        let state: State = serde_json::from_slice(&text).with_context(|| format!("parsing {}", p.display()))?;
        let mut bytes = Vec::new();
        if state.buffer_bytes > 0 {
            let mut f = std::fs::File::open(self.buffer_path()).context("opening the buffer")?;
            f.read_to_end(&mut bytes)?;
        }
        if (bytes.len() as u64) < state.buffer_bytes {
            bail!("the buffer holds {} bytes, the checkpoint needs {}", bytes.len(), state.buffer_bytes);
        }
        let mut rest = &bytes[..state.buffer_bytes as usize];
        let mut transitions = Vec::new();
        while !rest.is_empty() {
            let len = u32::from_le_bytes(rest[..4].try_into().context("a torn frame header")?) as usize;
            let frame = rest.get(4..4 + len).context("a torn frame")?;
            let mut more: Vec<Transition> = ciborium::from_reader(frame).context("decoding the buffer")?;
            transitions.append(&mut more);
            rest = &rest[4 + len..];
        }
        if transitions.len() as u64 != state.buffer_len {
            bail!("the buffer holds {} transitions, the checkpoint {}", transitions.len(), state.buffer_len);
        }
        Ok(Some((state, transitions)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use timeless_core::learner::{Learner, LearnerConfig, Method};
    use timeless_core::sim::intervals::IntervalDistribution;

    fn transition(t: f64) -> Transition {
        // Values whose shortest decimal forms need all 17 digits.
        let v = 0.1 + t / 3.0;
        Transition { t, h: 0.01, x: vec![v, -v], u: vec![v * 7.0], xdot: vec![v / 11.0, 1e-300], x_next: vec![v, v] }
    }

    #[test]
    fn a_checkpoint_round_trips_exactly_appends_and_cuts_a_torn_append() {
        let dir = std::env::temp_dir().join(format!("timeless-ckpt-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let ckpt = Checkpoint::new(&dir);
        let config = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.1).unwrap());
        let learner =
            Learner::new(config, timeless_core::lqr::LqrTask::random(2, 1, 0).unwrap().task_spec(0.01).unwrap())
                .unwrap();
        let mut state = State { episodes: 1, version: 1, ..State::fresh(learner.snapshot()) };
        state.learner.params = vec![1.0 / 3.0, 2.0 / 7.0];
        let first: Vec<Transition> = (0..5).map(|i| transition(i as f64)).collect();
        ckpt.save(&mut state, &first).unwrap();
        let size_after_one = std::fs::metadata(ckpt.buffer_path()).unwrap().len();
        let second: Vec<Transition> = (5..8).map(|i| transition(i as f64)).collect();
        state.episodes = 2;
        ckpt.save(&mut state, &second).unwrap();
        // A run that died mid-append leaves bytes past the committed length.
        let mut f = std::fs::OpenOptions::new().append(true).open(ckpt.buffer_path()).unwrap();
        f.write_all(&[1, 2, 3, 4, 5]).unwrap();
        let (loaded, transitions) = ckpt.load().unwrap().unwrap();
        assert_eq!(loaded, state, "bit for bit, floats included");
        assert_eq!(transitions, [first.clone(), second].concat());
        assert!(size_after_one < state.buffer_bytes, "the second save appended");
        state.episodes = 3;
        ckpt.save(&mut state, &first[..1]).unwrap();
        let (_, transitions) = ckpt.load().unwrap().unwrap();
        assert_eq!(transitions.len(), 9, "the torn bytes were cut before appending");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
