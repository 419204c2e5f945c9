//! Where finished plans are kept between runs: the [`PlanStore`] the planner node is given
//! (so that the node itself does no I/O), and its on-disk form [`FsPlanStore`], one JSON
//! file per cache key ([`crate::plan::cache_key`]).

use std::path::{Path, PathBuf};

use crate::plan::PlanFile;

/// Errors of a plan store; each names the entry.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The entry cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The entry.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The entry is not a plan file.
    #[error("{}: not a plan file: {reason}", path.display())]
    Bad {
        /// The entry.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A cache of plans by key.
pub trait PlanStore {
    /// The plan stored under `key`: `None` if there is none; an error if there is one that
    /// cannot be read (the planner then plans again and replaces it).
    fn load(&mut self, key: &str) -> Result<Option<PlanFile>, StoreError>;

    /// Stores `plan` under `key`, replacing what was there; an interrupted store leaves the
    /// old entry or none, never a partial one.
    fn save(&mut self, key: &str, plan: &PlanFile) -> Result<(), StoreError>;

    /// Where `key` is kept, for the log (e.g. its file).
    fn location(&self, key: &str) -> String;
}

/// Plans as `<dir>/<key>.json`; the directory is created when the first plan is stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FsPlanStore {
    dir: PathBuf,
}

impl FsPlanStore {
    /// A store in `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        FsPlanStore { dir: dir.into() }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of `key`.
    pub fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.json"))
    }
}

impl PlanStore for FsPlanStore {
    fn load(&mut self, key: &str) -> Result<Option<PlanFile>, StoreError> {
        let path = self.path(key);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(StoreError::Io { path, source }),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| StoreError::Bad {
                path,
                reason: e.to_string(),
            })
    }

    fn save(&mut self, key: &str, plan: &PlanFile) -> Result<(), StoreError> {
        let path = self.path(key);
        let text = serde_json::to_string(plan).map_err(|e| StoreError::Bad {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| StoreError::Io { path, source }
        };
        std::fs::create_dir_all(&self.dir).map_err(io(&self.dir))?;
        // Written beside it and renamed over it: a reader sees the old file or the new one.
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text).map_err(io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io(&path))
    }

    fn location(&self, key: &str) -> String {
        self.path(key).display().to_string()
    }
}
