//! The run folder: the resolved config, per-stage checkpoints and the logs.
//!
//! ```text
//! RUN/config.toml              the resolved config
//! RUN/train.mcap               metrics, text log, scenes (train.2.mcap… after a resume)
//! RUN/<stage>/iter_000100/     periodic checkpoints (locomotion, adaptation, manipulation);
//!                              the newest also holds envs.msgpack, the envs' whole state
//! RUN/<stage>/final/           the stage's result
//! ```

use std::path::{Path, PathBuf};

use alam_ppo::CheckpointError;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::{ConfigError, TrainConfig};

/// The file of a checkpoint that holds the envs' state (MessagePack).
pub const ENV_STATE: &str = "envs.msgpack";

/// The tag an env-state file starts with: files of another layout are refused, not misread.
const ENV_STATE_FORMAT: &str = "alam-envs-1";

/// Writes `state` into checkpoint folder `dir` as its [`ENV_STATE`].
pub fn write_env_state(dir: &Path, state: &impl Serialize) -> Result<(), CheckpointError> {
    let path = dir.join(ENV_STATE);
    let bytes = rmp_serde::to_vec(&(ENV_STATE_FORMAT, state))
        .map_err(|e| CheckpointError::Invalid { path: path.clone(), why: format!("cannot encode the envs: {e}") })?;
    std::fs::write(&path, bytes).map_err(|source| CheckpointError::Io { path, source })
}

/// Reads checkpoint folder `dir`'s [`ENV_STATE`]; None where it has none.
pub fn read_env_state<T: DeserializeOwned>(dir: &Path) -> Result<Option<T>, CheckpointError> {
    let path = dir.join(ENV_STATE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(CheckpointError::Io { path, source }),
    };
    let invalid = |why: String| CheckpointError::Invalid { path: path.clone(), why };
    let (format, state): (String, T) =
        rmp_serde::from_slice(&bytes).map_err(|e| invalid(format!("not the envs' state of this build: {e}")))?;
    if format != ENV_STATE_FORMAT {
        return Err(invalid(format!("format `{format}`, expected `{ENV_STATE_FORMAT}`")));
    }
    Ok(Some(state))
}

/// A training stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Stage 1: locomotion policy with the privileged encoder.
    Locomotion,
    /// Stage 2: history adaptation module.
    Adaptation,
    /// Stage 3: manipulation & base-command policy.
    Manipulation,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 3] = [Stage::Locomotion, Stage::Adaptation, Stage::Manipulation];

    /// The stage's name (also its folder in the run).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Locomotion => "locomotion",
            Stage::Adaptation => "adaptation",
            Stage::Manipulation => "manipulation",
        }
    }

    /// Parses a stage name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The stages whose final checkpoints this one builds on.
    pub fn earlier(self) -> &'static [Stage] {
        &Self::ALL[..self as usize]
    }

    pub(crate) fn index(self) -> u64 {
        self as u64
    }
}

/// A run folder.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// Its path.
    pub path: PathBuf,
}

impl RunDir {
    /// The run folder at `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    /// The resolved config file.
    pub fn config_path(&self) -> PathBuf {
        self.path.join("config.toml")
    }

    /// Reads the run's resolved config.
    pub fn config(&self) -> Result<TrainConfig, ConfigError> {
        TrainConfig::load(&self.config_path())
    }

    /// Whether the folder holds a run (a resolved config).
    pub fn exists(&self) -> bool {
        self.config_path().is_file()
    }

    /// A stage's checkpoint folder.
    pub fn stage_dir(&self, stage: Stage) -> PathBuf {
        self.path.join(stage.name())
    }

    /// A stage's final checkpoint.
    pub fn final_checkpoint(&self, stage: Stage) -> PathBuf {
        self.stage_dir(stage).join("final")
    }

    /// The periodic checkpoint after `iteration`.
    pub fn checkpoint(&self, stage: Stage, iteration: u64) -> PathBuf {
        self.stage_dir(stage).join(format!("iter_{iteration:06}"))
    }

    /// Whether a stage has finished.
    pub fn stage_finished(&self, stage: Stage) -> bool {
        self.final_checkpoint(stage).is_dir()
    }

    /// The newest periodic checkpoint of a stage and its iteration.
    pub fn latest_checkpoint(&self, stage: Stage) -> Option<(u64, PathBuf)> {
        let entries = std::fs::read_dir(self.stage_dir(stage)).ok()?;
        entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let it = name.strip_prefix("iter_")?.parse::<u64>().ok()?;
                e.path().is_dir().then(|| (it, e.path()))
            })
            .max_by_key(|(it, _)| *it)
    }

    /// Removes the env state of every checkpoint of `stage` but `keep` (a resume reads only
    /// the newest; each is megabytes).
    pub fn keep_env_state_only_in(&self, stage: Stage, keep: &Path) {
        let Ok(entries) = std::fs::read_dir(self.stage_dir(stage)) else { return };
        for e in entries.filter_map(|e| e.ok()) {
            if e.path() != keep && e.file_name().to_string_lossy().starts_with("iter_") {
                let _ = std::fs::remove_file(e.path().join(ENV_STATE));
            }
        }
    }

    /// The `k`-th log of the run (from 1): `train.mcap`, `train.2.mcap`, … .
    fn log_path(&self, k: usize) -> PathBuf {
        self.path.join(if k == 1 { "train.mcap".to_string() } else { format!("train.{k}.mcap") })
    }

    /// A fresh name for this invocation's log: `train.mcap`, else `train.2.mcap`, … .
    pub fn next_log_path(&self) -> PathBuf {
        (1..).map(|k| self.log_path(k)).find(|p| !p.exists()).expect("a free name")
    }

    /// The run's logs in the order they were written; one still being written (or left by a
    /// killed run) is its `.partial` file.
    pub fn log_files(&self) -> Vec<PathBuf> {
        let mut files = Vec::new();
        for k in 1.. {
            let path = self.log_path(k);
            let mut partial = path.clone().into_os_string();
            partial.push(".partial");
            let partial = PathBuf::from(partial);
            if path.is_file() {
                files.push(path);
            } else if partial.is_file() {
                files.push(partial);
            } else {
                break;
            }
        }
        files
    }

    /// Checks a folder can take a checkpoint of `stage` from an earlier run (`--stage`).
    pub fn require_final(&self, stage: Stage) -> Result<PathBuf, String> {
        let p = self.final_checkpoint(stage);
        if p.is_dir() {
            Ok(p)
        } else {
            Err(format!("{}: no finished {} stage (expected {})", self.path.display(), stage.name(), p.display()))
        }
    }

    /// Copies into this run the final checkpoints of the stages before `stage` that `from`
    /// holds and this run lacks, so a run trained with `--stage S --from DIR` holds every
    /// stage (eval, play, export and a whole-run resume read it alone). Each through a
    /// temporary folder and a rename.
    pub fn adopt_earlier(&self, from: &RunDir, stage: Stage) -> Result<(), String> {
        for &s in stage.earlier() {
            let (src, dst) = (from.require_final(s)?, self.final_checkpoint(s));
            if dst.is_dir() {
                continue;
            }
            let tmp = self.stage_dir(s).join("final.partial");
            let copy = || -> std::io::Result<()> {
                let _ = std::fs::remove_dir_all(&tmp);
                std::fs::create_dir_all(&tmp)?;
                for e in std::fs::read_dir(&src)? {
                    let e = e?;
                    std::fs::copy(e.path(), tmp.join(e.file_name()))?;
                }
                std::fs::rename(&tmp, &dst)
            };
            copy().map_err(|e| format!("copying {} to {}: {e}", src.display(), dst.display()))?;
        }
        Ok(())
    }

    /// Checks the folder holds the final checkpoints every stage before `stage` leaves.
    pub fn require_earlier(&self, stage: Stage) -> Result<(), String> {
        stage.earlier().iter().try_for_each(|&s| self.require_final(s).map(drop))
    }
}

/// Whether `path` is an empty or missing folder.
pub fn is_empty_or_missing(path: &Path) -> bool {
    match std::fs::read_dir(path) {
        Ok(mut entries) => entries.next().is_none(),
        Err(_) => !path.exists(),
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

impl RunDir {
    /// Makes the folder ready for a new run of `cfg`: refuses one that holds a run unless
    /// `force` (then deletes that run), and any other non-empty folder; writes the config.
    pub fn prepare_fresh(&self, cfg: &TrainConfig, force: bool) -> Result<(), String> {
        let shown = self.path.display();
        if self.exists() {
            if !force {
                let what = if self.stage_finished(Stage::Manipulation) { "a finished run" } else { "a run" };
                return Err(format!(
                    "{shown} already holds {what}; pass --resume to continue it or --force to start over"
                ));
            }
            std::fs::remove_dir_all(&self.path).map_err(|e| format!("{shown}: removing the old run: {e}"))?;
        } else if !is_empty_or_missing(&self.path) {
            return Err(format!("{shown} is not empty and holds no alam run; choose another folder"));
        }
        std::fs::create_dir_all(&self.path).map_err(|e| format!("{shown}: {e}"))?;
        write_atomically(&self.config_path(), cfg.to_toml().as_bytes()).map_err(|e| format!("{shown}: {e}"))
    }
}
