//! References cached on disk by the content of the task (J* and the best static gain of a
//! (64, 8) task take ≈ 35 s here; every run of that task needs the same numbers).
//!
//! The file is `<dir>/<sha3-256 of the evaluator's reference key>.json`, where `<dir>` is
//! `$TIMELESS_CACHE_DIR` (empty: no cache), else `$XDG_CACHE_HOME/timeless/references`, else
//! `$HOME/.cache/timeless/references`. A missing or unreadable entry is computed and written
//! (atomically); a failure to write only costs the next run the computation.

use std::path::PathBuf;
use std::sync::Arc;

use sha3::{Digest, Sha3_256};
use timeless_core::eval::References;
use timeless_core::eval::{Evaluate, Evaluation, LatencyScore};
use timeless_core::policy::ControlLaw;
use timeless_core::sim::latency::Pipeline;

/// The folder of the cache, or None when `TIMELESS_CACHE_DIR` is set empty.
pub fn cache_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("TIMELESS_CACHE_DIR") {
        return (!dir.is_empty()).then(|| PathBuf::from(dir));
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("timeless").join("references"))
}

/// The cache file of `evaluator`'s references, if it has a key and a cache folder is set.
fn entry(evaluator: &dyn Evaluate) -> Option<PathBuf> {
    evaluator.reference_key().zip(cache_dir()).map(|(key, dir)| {
        let digest = Sha3_256::digest(&key);
        dir.join(format!("{}.json", digest.iter().map(|b| format!("{b:02x}")).collect::<String>()))
    })
}

/// The cached references of `evaluator`, if an earlier run wrote them.
fn cached(evaluator: &dyn Evaluate) -> Option<References> {
    let path = entry(evaluator)?;
    let refs = std::fs::read(&path).ok().and_then(|bytes| serde_json::from_slice(&bytes).ok())?;
    tracing::debug!(path = %path.display(), "references from the cache");
    Some(refs)
}

/// `evaluator.references()`, read from the cache when an earlier run computed them.
pub fn references(evaluator: &dyn Evaluate) -> timeless_core::Result<References> {
    let Some(path) = entry(evaluator) else {
        return evaluator.references();
    };
    if let Some(cached) = cached(evaluator) {
        return Ok(cached);
    }
    let computed = evaluator.references()?;
    if let Err(e) = write(&path, &computed) {
        tracing::debug!(path = %path.display(), error = %e, "references not cached");
    }
    Ok(computed)
}

fn write(path: &std::path::Path, refs: &References) -> std::io::Result<()> {
    let dir = path.parent().expect("a file in the cache folder");
    std::fs::create_dir_all(dir)?;
    // Another process may write the same entry: each writes its own file, then renames it.
    let tmp = dir.join(format!(".{}.{}", std::process::id(), path.file_name().unwrap_or_default().to_string_lossy()));
    std::fs::write(&tmp, serde_json::to_vec(refs).map_err(std::io::Error::other)?)?;
    std::fs::rename(&tmp, path)
}

/// An evaluator whose references come through the cache (everything else is the inner one's).
#[derive(Clone)]
pub struct CachedReferences(pub Arc<dyn Evaluate>);

impl Evaluate for CachedReferences {
    fn evaluate(&self, law: &ControlLaw) -> Evaluation {
        self.0.evaluate(law)
    }
    fn references(&self) -> timeless_core::Result<References> {
        references(self.0.as_ref())
    }
    fn has_quick_references(&self) -> bool {
        self.0.has_quick_references()
    }
    /// The complete references when the cache has them, else the inner quick ones.
    fn quick_references(&self) -> timeless_core::Result<References> {
        cached(self.0.as_ref()).map_or_else(|| self.0.quick_references(), Ok)
    }
    fn reference_key(&self) -> Option<Vec<u8>> {
        self.0.reference_key()
    }
    fn under_latency(
        &self,
        law: &ControlLaw,
        pipeline: &Pipeline,
        model: Option<&timeless_core::model::AffineModel>,
    ) -> Option<LatencyScore> {
        self.0.under_latency(law, pipeline, model)
    }
}

#[cfg(test)]
mod tests {
    use timeless_core::lqr::LqrTask;

    use super::*;

    #[test]
    fn a_cached_entry_is_the_computed_one_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("timeless-ref-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::env::set_var("TIMELESS_CACHE_DIR", &dir);
        let task = LqrTask::random(4, 2, 3).unwrap();
        let computed = task.references().unwrap();
        let first = references(&task).unwrap();
        let files: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(files.len(), 1, "one entry written");
        let second = references(&task).unwrap();
        assert_eq!(first, computed);
        assert_eq!(second, computed);
        // Another task is another entry.
        references(&LqrTask::random(4, 2, 4).unwrap()).unwrap();
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
        std::env::remove_var("TIMELESS_CACHE_DIR");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
