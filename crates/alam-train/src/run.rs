//! The run folder: the resolved config, per-stage checkpoints and the logs.
//!
//! ```text
//! RUN/config.toml              the resolved config
//! RUN/train.mcap               metrics, text log, scenes (train.2.mcap… after a resume)
//! RUN/<stage>/iter_000100/     periodic checkpoints (locomotion, adaptation, manipulation);
//!                              the newest also holds envs.msgpack, the envs' whole state
//! RUN/<stage>/final/           the stage's result
//! RUN/<stage>/last/            the last iteration, where `keep_best` made another one final
//! ```

use std::path::{Path, PathBuf};

use alam_ppo::CheckpointError;
use alam_ppo::checkpoint::write_dir_atomically;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::config::{ConfigError, TrainConfig};

/// The file of a checkpoint that holds the envs' state (MessagePack).
pub const ENV_STATE: &str = "envs.msgpack";

/// A checkpoint's eval record (stage 3's tracking eval of it, as logged at
/// `/train/manipulation/checkpoint_eval`), written into the checkpoint folder when one ran.
pub const CHECKPOINT_EVAL: &str = "checkpoint_eval.json";

/// The validation shuttle and stand part of a checkpoint eval's one-line summary ("" without them).
pub fn validation_summary(record: &Value) -> String {
    let mut text = match (record["shuttle_completed"].as_u64(), record["shuttle_trials"].as_u64()) {
        (Some(done), Some(trials)) => format!(
            "; validation shuttle {done}/{trials} (mean touches {:.1})",
            record["shuttle_mean_touches"].as_f64().unwrap_or(f64::NAN)
        ),
        _ => String::new(),
    };
    if let (Some(put), Some(d)) = (record["stand_stayed_put"].as_array(), record["stand_goal_distance_m"].as_array()) {
        let cm: Vec<String> =
            d.iter().map(|d| d.as_f64().map_or("–".into(), |d| format!("{:.2}", 100.0 * d))).collect();
        let stayed = put.iter().filter(|p| p.as_bool() == Some(true)).count();
        text.push_str(&format!(
            "; validation stand {stayed}/{} stayed put, foot–goal {} cm",
            put.len(),
            cm.join(" / ")
        ));
    }
    text
}

/// A checkpoint eval record's validation stand: the trials whose base stayed put, and the
/// largest foot–goal mean of its trials, m (infinite where one fell before the settling time);
/// None where the record has none.
pub fn validation_stand(record: &Value) -> Option<(u64, f64)> {
    let (put, d) = (record["stand_stayed_put"].as_array()?, record["stand_goal_distance_m"].as_array()?);
    let stayed = put.iter().filter(|p| p.as_bool() == Some(true)).count() as u64;
    let worst = d.iter().map(|d| d.as_f64().unwrap_or(f64::INFINITY)).fold(0.0, f64::max);
    Some((stayed, worst))
}

/// The bounds `keep_best` ranks stage-3 checkpoints by ([`RunDir::best_checkpoint`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeepBestRule {
    /// Most share of a checkpoint's tracking-eval goals that may end in a fall.
    pub max_fall_share: f64,
    /// Largest tracking-eval mean error of a checkpoint ranked by its validation trials, m.
    pub max_error_m: f64,
    /// The validation stand's foot–goal target, m: its largest trial mean is ranked against it.
    pub stand_max_goal_distance_m: f64,
}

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

    /// Where [`RunDir::promote_to_final`] keeps a stage's last iteration when `final` is another.
    pub fn last_checkpoint(&self, stage: Stage) -> PathBuf {
        self.stage_dir(stage).join("last")
    }

    /// The periodic checkpoint after `iteration`.
    pub fn checkpoint(&self, stage: Stage, iteration: u64) -> PathBuf {
        self.stage_dir(stage).join(format!("iter_{iteration:06}"))
    }

    /// Whether a stage has finished.
    pub fn stage_finished(&self, stage: Stage) -> bool {
        self.final_checkpoint(stage).is_dir()
    }

    /// The periodic checkpoints of a stage (`iter_NNNNNN`) with their iterations, oldest first.
    pub fn periodic_checkpoints(&self, stage: Stage) -> Vec<(u64, PathBuf)> {
        let Ok(entries) = std::fs::read_dir(self.stage_dir(stage)) else { return Vec::new() };
        let mut found: Vec<(u64, PathBuf)> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let it = name.strip_prefix("iter_")?.parse::<u64>().ok()?;
                e.path().is_dir().then(|| (it, e.path()))
            })
            .collect();
        found.sort();
        found
    }

    /// The newest periodic checkpoint of a stage and its iteration.
    pub fn latest_checkpoint(&self, stage: Stage) -> Option<(u64, PathBuf)> {
        self.periodic_checkpoints(stage).pop()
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
            copy_checkpoint(&src, &dst).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// The [`CHECKPOINT_EVAL`] record of the checkpoint folder `dir`, if it holds a readable one.
    pub fn checkpoint_eval(dir: &Path) -> Option<Value> {
        serde_json::from_slice(&std::fs::read(dir.join(CHECKPOINT_EVAL)).ok()?).ok()
    }

    /// The stage's checkpoint (periodic or final) whose [`CHECKPOINT_EVAL`] is best, with that
    /// record: of those with at most `rule.max_fall_share` of their goals ending in a fall, the
    /// one with the most validation shuttles completed (then the most mean touches, then the
    /// most validation stand trials that stayed put) among those whose record has a shuttle and
    /// `mean_error_m` ≤ `rule.max_error_m`, of equals the one furthest inside its worst target:
    /// the lowest of `mean_error_m` / `rule.max_error_m` and the validation stand's largest
    /// foot–goal mean / `rule.stand_max_goal_distance_m`, whichever is larger; else the lowest
    /// `mean_error_m`; the later of equals; where none qualifies, the one with the fewest falls
    /// (then the lowest error); None where no checkpoint holds a record.
    pub fn best_checkpoint(&self, stage: Stage, rule: &KeepBestRule) -> Option<(PathBuf, Value)> {
        use std::cmp::Reverse;
        let entries = std::fs::read_dir(self.stage_dir(stage)).ok()?;
        // Ordered by (tier: 0 shuttle-ranked, 1 by error, 2 too many falls; falls if tier 2;
        // shuttles completed; mean touches, negated; stand trials stayed put; the worst of the
        // error and the stand to their bounds; error; later first).
        type Rank = (u8, u64, Reverse<u64>, f64, Reverse<u64>, f64, f64, Reverse<u64>);
        let mut best: Option<(Rank, PathBuf, Value)> = None;
        for e in entries.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().into_owned();
            if name != "final" && !name.starts_with("iter_") {
                continue;
            }
            let Some(record) = Self::checkpoint_eval(&e.path()) else { continue };
            let (Some(error), Some(falls), Some(goals), Some(iteration)) = (
                record["mean_error_m"].as_f64(),
                record["falls"].as_u64(),
                record["goals"].as_u64(),
                record["iteration"].as_u64(),
            ) else {
                continue;
            };
            let shuttle = (record["shuttle_completed"].as_u64(), record["shuttle_mean_touches"].as_f64());
            let key = if falls as f64 > rule.max_fall_share * goals as f64 {
                (2, falls, Reverse(0), 0.0, Reverse(0), 0.0, error, Reverse(iteration))
            } else if let (Some(completed), Some(touches)) = shuttle
                && error <= rule.max_error_m
            {
                let (stayed, stand) = validation_stand(&record).unwrap_or((0, 0.0));
                let worst = (error / rule.max_error_m).max(stand / rule.stand_max_goal_distance_m);
                (0, 0, Reverse(completed), -touches, Reverse(stayed), worst, error, Reverse(iteration))
            } else {
                (1, 0, Reverse(0), 0.0, Reverse(0), 0.0, error, Reverse(iteration))
            };
            if best.as_ref().is_none_or(|(k, ..)| key.partial_cmp(k) == Some(std::cmp::Ordering::Less)) {
                best = Some((key, e.path(), record));
            }
        }
        best.map(|(_, path, record)| (path, record))
    }

    /// Makes checkpoint `best` of `stage` its final one; the final it replaces moves to
    /// `last` (both through a temporary folder and a rename).
    pub fn promote_to_final(&self, stage: Stage, best: &Path) -> Result<(), CheckpointError> {
        let (last, fin) = (self.last_checkpoint(stage), self.final_checkpoint(stage));
        copy_checkpoint(&fin, &last)?;
        copy_checkpoint(best, &fin)
    }

    /// Undoes [`Self::promote_to_final`]: the last iteration (in `last`, where a promotion put
    /// it) becomes the stage's final again and `last` goes.
    pub fn unpromote_final(&self, stage: Stage) -> Result<(), CheckpointError> {
        let (last, fin) = (self.last_checkpoint(stage), self.final_checkpoint(stage));
        if !last.is_dir() {
            return Ok(());
        }
        copy_checkpoint(&last, &fin)?;
        std::fs::remove_dir_all(&last).map_err(|source| CheckpointError::Io { path: last, source })
    }

    /// Checks the folder holds the final checkpoints every stage before `stage` leaves.
    pub fn require_earlier(&self, stage: Stage) -> Result<(), String> {
        stage.earlier().iter().try_for_each(|&s| self.require_final(s).map(drop))
    }
}

/// Copies checkpoint folder `src` to `dst` (replacing it) without its env state.
fn copy_checkpoint(src: &Path, dst: &Path) -> Result<(), CheckpointError> {
    write_dir_atomically(dst, |tmp| {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| CheckpointError::Io { path, source }
        };
        for e in std::fs::read_dir(src).map_err(io(src))? {
            let e = e.map_err(io(src))?;
            if e.file_name() != ENV_STATE {
                std::fs::copy(e.path(), tmp.join(e.file_name())).map_err(io(&e.path()))?;
            }
        }
        Ok(())
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint folder with a model file saying `tag` and, with `eval`, its eval record.
    fn checkpoint(dir: &Path, tag: &str, eval: Option<(u64, f64, u64)>) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("model.bpk"), tag).unwrap();
        std::fs::write(dir.join(ENV_STATE), "envs").unwrap();
        if let Some((iteration, error, falls)) = eval {
            let record =
                serde_json::json!({ "iteration": iteration, "mean_error_m": error, "falls": falls, "goals": 100 });
            std::fs::write(dir.join(CHECKPOINT_EVAL), record.to_string()).unwrap();
        }
    }

    /// Sets `fields` in a checkpoint's eval record.
    fn add_to_record(dir: &Path, fields: Value) {
        let path = dir.join(CHECKPOINT_EVAL);
        let mut record: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        record.as_object_mut().unwrap().extend(fields.as_object().unwrap().clone());
        std::fs::write(path, record.to_string()).unwrap();
    }

    /// Adds a validation shuttle's `completed` trials and mean touches to a checkpoint's record.
    fn with_shuttle(dir: &Path, completed: u64, touches: f64) {
        add_to_record(dir, serde_json::json!({ "shuttle_completed": completed, "shuttle_mean_touches": touches }));
    }

    /// Adds a validation stand (per trial: stayed put, foot–goal mean) to a checkpoint's record.
    fn with_stand(dir: &Path, trials: &[(bool, Option<f64>)]) {
        let (put, d): (Vec<bool>, Vec<Option<f64>>) = trials.iter().copied().unzip();
        add_to_record(dir, serde_json::json!({ "stand_stayed_put": put, "stand_goal_distance_m": d }));
    }

    fn rule(max_fall_share: f64, max_error_m: f64) -> KeepBestRule {
        KeepBestRule { max_fall_share, max_error_m, stand_max_goal_distance_m: 0.03 }
    }

    #[test]
    fn the_best_checkpoint_is_the_lowest_error_within_the_fall_share_and_becomes_final() {
        let run = RunDir::new(std::env::temp_dir().join(format!("alam-best-{}", std::process::id())));
        let _ = std::fs::remove_dir_all(&run.path);
        let stage = Stage::Manipulation;
        checkpoint(&run.checkpoint(stage, 50), "50", Some((50, 0.05, 0)));
        checkpoint(&run.checkpoint(stage, 100), "100", Some((100, 0.02, 2)));
        checkpoint(&run.checkpoint(stage, 150), "150", Some((150, 0.01, 3))); // 3 % of goals fell
        checkpoint(&run.checkpoint(stage, 200), "200", None);
        checkpoint(&run.final_checkpoint(stage), "final", Some((250, 0.03, 0)));
        let iteration = |b: Option<(PathBuf, Value)>| b.map(|(_, r)| r["iteration"].as_u64().unwrap());
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.03))), Some(100));
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.05, 0.03))), Some(150), "a looser share admits 150");
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.0, 0.03))), Some(250), "no fall allowed: 50 or final");
        checkpoint(&run.checkpoint(stage, 300), "300", Some((300, 0.02, 2)));
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.03))), Some(300), "of equal errors the later");

        let (best, _) = run.best_checkpoint(stage, &rule(0.02, 0.03)).unwrap();
        run.promote_to_final(stage, &best).unwrap();
        let read = |dir: PathBuf, file: &str| std::fs::read_to_string(dir.join(file)).ok();
        assert_eq!(read(run.final_checkpoint(stage), "model.bpk").as_deref(), Some("300"));
        assert_eq!(read(run.final_checkpoint(stage), ENV_STATE), None, "no env state in final");
        assert_eq!(read(run.last_checkpoint(stage), "model.bpk").as_deref(), Some("final"));
        assert!(run.stage_finished(stage));
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.03))), Some(300), "last/ is not a candidate");
        assert_eq!(run.best_checkpoint(Stage::Locomotion, &rule(0.02, 0.03)).map(|(p, _)| p), None);
        std::fs::remove_dir_all(&run.path).unwrap();
    }

    #[test]
    fn with_validation_shuttles_the_most_completed_within_the_error_bound_is_best() {
        let run = RunDir::new(std::env::temp_dir().join(format!("alam-best-shuttle-{}", std::process::id())));
        let _ = std::fs::remove_dir_all(&run.path);
        let stage = Stage::Manipulation;
        let at = |i: u64| run.checkpoint(stage, i);
        for (i, error, falls, completed, touches) in [
            (50, 0.050, 0, 5, 10.0), // every shuttle, but outside the error bound
            (100, 0.025, 0, 4, 9.0),
            (150, 0.028, 0, 4, 9.6),
            (200, 0.020, 5, 5, 10.0), // 5 % of its goals fell
            (250, 0.015, 0, 2, 7.0),
        ] {
            checkpoint(&at(i), &i.to_string(), Some((i, error, falls)));
            with_shuttle(&at(i), completed, touches);
        }
        checkpoint(&run.final_checkpoint(stage), "final", Some((300, 0.010, 0))); // no shuttle
        let iteration = |b: Option<(PathBuf, Value)>| b.map(|(_, r)| r["iteration"].as_u64().unwrap());
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.03))), Some(150), "4 of 5, more touches");
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.05, 0.03))), Some(200), "a looser share admits 200");
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.06))), Some(50), "a looser bound admits 50");
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.01))), Some(300), "none within 1 cm: by error");
        std::fs::remove_dir_all(&run.path).unwrap();
    }

    #[test]
    fn of_equal_validation_shuttles_the_furthest_inside_its_worst_target_is_best() {
        let run = RunDir::new(std::env::temp_dir().join(format!("alam-best-stand-{}", std::process::id())));
        let _ = std::fs::remove_dir_all(&run.path);
        let stage = Stage::Manipulation;
        let at = |i: u64| run.checkpoint(stage, i);
        let ok = |d: f64| (true, Some(d));
        for (i, error, completed, stand) in [
            (50, 0.015, 5, vec![ok(0.02), ok(0.027), ok(0.02), ok(0.02)]), // worst: the stand, 0.9
            (100, 0.024, 5, vec![ok(0.02), ok(0.02), ok(0.02), ok(0.02)]), // worst: tracking, 0.8
            (150, 0.010, 5, vec![ok(0.01), (false, Some(0.01)), ok(0.01), ok(0.01)]), // the base moved
            (200, 0.010, 4, vec![ok(0.01), ok(0.01), ok(0.01), ok(0.01)]), // one shuttle fewer
            (250, 0.012, 5, vec![ok(0.01), ok(0.01), (true, None), ok(0.01)]), // fell before 2 s
        ] {
            checkpoint(&at(i), &i.to_string(), Some((i, error, 0)));
            with_shuttle(&at(i), completed, 10.0);
            with_stand(&at(i), &stand);
        }
        let iteration = |b: Option<(PathBuf, Value)>| b.map(|(_, r)| r["iteration"].as_u64().unwrap());
        assert_eq!(iteration(run.best_checkpoint(stage, &rule(0.02, 0.03))), Some(100), "0.8 of its targets");
        let loose = KeepBestRule { stand_max_goal_distance_m: 0.05, ..rule(0.02, 0.03) };
        assert_eq!(iteration(run.best_checkpoint(stage, &loose)), Some(50), "tracking 0.5, stand 0.54");
        let record = RunDir::checkpoint_eval(&at(150)).unwrap();
        assert_eq!(validation_stand(&record), Some((3, 0.01)));
        assert_eq!(validation_stand(&RunDir::checkpoint_eval(&at(250)).unwrap()), Some((4, f64::INFINITY)));
        assert!(validation_summary(&record).contains("validation stand 3/4 stayed put, foot–goal 1.00 / 1.00"));
        std::fs::remove_dir_all(&run.path).unwrap();
    }
}
