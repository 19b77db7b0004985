//! Training curves from a run's `train.mcap` files (`alam report`): stage 1's fall rate on three
//! legs and on four, and stage 3's sample efficiency (the tracking error of its checkpoints),
//! against env-steps, as PNGs, and the points as CSV.

use std::path::{Path, PathBuf};

use crate::EvalError;
use crate::config::{ShuttleConfig, StandConfig, TrackingConfig};
use crate::harness::{EvalSetup, Policy};
use crate::tracking::{self, TrackingResult};
use alam_train::RunDir;
use serde_json::{Value, json};

/// One logged locomotion iteration: env-steps, and the windowed fall rates of three-leg and
/// four-leg episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FallPoint {
    /// Iteration.
    pub iteration: u64,
    /// Env-steps trained so far.
    pub env_steps: u64,
    /// Three-leg episodes' fall rate over the log's window (None: none ended yet).
    pub three_leg: Option<f64>,
    /// Four-leg episodes' fall rate over the window.
    pub four_leg: Option<f64>,
}

/// Stage 1's fall-rate points of every log of `run`, by iteration (a resumed run's repeats of
/// an iteration keep the latest).
pub fn locomotion_falls(run: &RunDir) -> Result<Vec<FallPoint>, EvalError> {
    let records = latest_by_iteration(run, "/train/locomotion")?;
    Ok(records
        .iter()
        .map(|r| {
            let rate = |kind: &str| r[kind]["fall_rate"].as_f64();
            FallPoint {
                iteration: r["iteration"].as_u64().unwrap_or(0),
                env_steps: r["env_steps"].as_u64().unwrap_or(0),
                three_leg: rate("three_leg"),
                four_leg: rate("four_leg"),
            }
        })
        .collect())
}

/// The records of `topic` in every log of `run`, one per iteration (a resumed run's repeat of
/// an iteration keeps the latest), by iteration.
fn latest_by_iteration(run: &RunDir, topic: &str) -> Result<Vec<Value>, EvalError> {
    let mut records: Vec<Value> = Vec::new();
    for file in run.log_files() {
        for r in alam_log::read_json_records(&file, topic).map_err(|e| EvalError::Read(file.clone(), e.to_string()))? {
            records.retain(|q| q["iteration"] != r["iteration"]);
            records.push(r);
        }
    }
    records.sort_by_key(|r| r["iteration"].as_u64().unwrap_or(0));
    Ok(records)
}

/// The tracking eval of a stage-3 checkpoint that training logs (issue 18, sample efficiency).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackingPoint {
    /// Iteration of the checkpoint.
    pub iteration: u64,
    /// Env-steps trained so far.
    pub env_steps: u64,
    /// Goals evaluated.
    pub goals: u64,
    /// Mean error of the goals without a fall, m.
    pub mean_error_m: Option<f64>,
    /// Median error, m.
    pub median_error_m: Option<f64>,
    /// Goals that ended in a fall.
    pub falls: u64,
    /// Validation shuttle trials completed, of `log.validation_shuttle_trials` (None: not run).
    pub shuttle_completed: Option<u64>,
}

/// The seed of the checkpoint evals' goals (the same goals at every checkpoint).
const CHECKPOINT_GOALS_SEED: u64 = 7;

/// A short tracking eval (§4.3's protocol on `goals` goals) of a checkpoint's `policy`, as the
/// record training logs at `/train/manipulation/checkpoint_eval`.
pub fn checkpoint_tracking(
    setup: &EvalSetup,
    policy: &dyn Policy,
    goals: usize,
    batch: usize,
) -> Result<Value, EvalError> {
    let cfg = TrackingConfig { goals, seed: CHECKPOINT_GOALS_SEED, ..TrackingConfig::default() };
    let drawn = alam_task::goals::protocols::tracking(goals, cfg.seed);
    let r: TrackingResult = tracking::run(setup, policy, &cfg, &drawn, batch, None)?;
    Ok(json!({
        "goals": goals,
        "mean_error_m": r.mean_error_m,
        "median_error_m": r.median_error_m,
        "p90_error_m": r.p90_error_m,
        "falls": r.falls,
    }))
}

/// The validation shuttle of stage-3 checkpoints (`log.validation_shuttle_trials` trials): its
/// own seed, and goal lines turned by up to ±30° (`alam eval`'s: seed 3, ±10°), so that a
/// checkpoint chosen by it is not chosen on the eval's own trials.
pub fn validation_shuttle(trials: usize) -> ShuttleConfig {
    ShuttleConfig { seed: 101, trials, heading_spread_degrees: 30.0, ..ShuttleConfig::default() }
}

/// The validation shuttle of a checkpoint's `policy`, as the fields training adds to its
/// checkpoint eval record.
pub fn checkpoint_shuttle(
    setup: &EvalSetup,
    policy: &dyn Policy,
    trials: usize,
) -> Result<serde_json::Map<String, Value>, EvalError> {
    let r = crate::shuttle::run(setup, policy, &validation_shuttle(trials), trials, None)?;
    Ok(fields(json!({
        "shuttle_trials": trials,
        "shuttle_completed": r.completed,
        "shuttle_mean_touches": r.mean_touches,
        "shuttle_mean_seconds": r.mean_total_seconds,
    })))
}

/// Where on its Lissajous figure the validation stand's goal path starts, s (`alam eval`'s
/// stand: 0), so that a checkpoint chosen by it is not chosen on the eval's own trials.
pub const VALIDATION_STAND_PHASE_SECONDS: f32 = 10.0;

/// The validation stand of stage-3 checkpoints (`log.validation_stand_trials` trials, trial k
/// on leg k mod 4): §4.2's stand with its goal path started elsewhere.
pub fn validation_stand(trials: usize) -> StandConfig {
    StandConfig { trials, phase_seconds: VALIDATION_STAND_PHASE_SECONDS, ..StandConfig::default() }
}

/// The validation stand of a checkpoint's `policy`, as the fields training adds to its
/// checkpoint eval record: per trial whether the base stayed put and the foot–goal mean after
/// the settling time (null: fell before it).
pub fn checkpoint_stand(
    setup: &EvalSetup,
    policy: &dyn Policy,
    trials: usize,
) -> Result<serde_json::Map<String, Value>, EvalError> {
    let r = crate::stand::run(setup, policy, &validation_stand(trials), trials, None)?;
    Ok(fields(json!({
        "stand_trials": trials,
        "stand_stayed_put": r.trials.iter().map(|t| t.stayed_put).collect::<Vec<_>>(),
        "stand_goal_distance_m": r.trials.iter().map(|t| t.mean_goal_distance_m).collect::<Vec<_>>(),
    })))
}

/// The fields of a JSON object literal.
fn fields(object: Value) -> serde_json::Map<String, Value> {
    match object {
        Value::Object(map) => map,
        _ => unreachable!("called with a JSON object literal"),
    }
}

/// Stage 3's checkpoint evals in every log of `run`, by iteration (empty: none logged).
pub fn tracking_curve(run: &RunDir) -> Result<Vec<TrackingPoint>, EvalError> {
    let records = latest_by_iteration(run, "/train/manipulation/checkpoint_eval")?;
    Ok(records
        .iter()
        .map(|r| TrackingPoint {
            iteration: r["iteration"].as_u64().unwrap_or(0),
            env_steps: r["env_steps"].as_u64().unwrap_or(0),
            goals: r["goals"].as_u64().unwrap_or(0),
            mean_error_m: r["mean_error_m"].as_f64(),
            median_error_m: r["median_error_m"].as_f64(),
            falls: r["falls"].as_u64().unwrap_or(0),
            shuttle_completed: r["shuttle_completed"].as_u64(),
        })
        .collect())
}

/// Writes `tracking_curve.png` and `tracking_curve.csv` into `out`; returns the files.
pub fn write_tracking_report(points: &[TrackingPoint], out: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.5}"));
    let mut csv = String::from("iteration,env_steps,goals,mean_error_m,median_error_m,falls,shuttle_completed\n");
    for p in points {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            p.iteration,
            p.env_steps,
            p.goals,
            opt(p.mean_error_m),
            opt(p.median_error_m),
            p.falls,
            p.shuttle_completed.map_or(String::new(), |n| n.to_string())
        ));
    }
    let csv_path = out.join("tracking_curve.csv");
    alam_train::run::write_atomically(&csv_path, csv.as_bytes())
        .map_err(|e| EvalError::Write(csv_path.clone(), e.to_string()))?;
    let png = crate::figures::tracking_curve(points, out)?;
    Ok(vec![png, csv_path])
}

/// Writes `locomotion_falls.png` and `locomotion_falls.csv` into `out`; returns the files.
pub fn write_report(points: &[FallPoint], out: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
    let mut csv = String::from("iteration,env_steps,three_leg_fall_rate,four_leg_fall_rate\n");
    for p in points {
        csv.push_str(&format!("{},{},{},{}\n", p.iteration, p.env_steps, opt(p.three_leg), opt(p.four_leg)));
    }
    let csv_path = out.join("locomotion_falls.csv");
    alam_train::run::write_atomically(&csv_path, csv.as_bytes())
        .map_err(|e| EvalError::Write(csv_path.clone(), e.to_string()))?;
    let png = crate::figures::fall_curve(points, out)?;
    Ok(vec![png, csv_path])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EvalConfig;

    #[test]
    fn training_runs_the_validation_shuttle_the_experiments_ran_with_alam_eval() {
        let file = include_str!("../../../experiments/stage3/symmetry/validation-shuttle.toml");
        let cfg = EvalConfig::from_toml(file, "validation-shuttle.toml").unwrap();
        assert_eq!(cfg.shuttle, validation_shuttle(5));
        let eval = ShuttleConfig::default();
        assert_ne!(cfg.shuttle.seed, eval.seed, "not alam eval's trials");
        assert_ne!(cfg.shuttle.heading_spread_degrees, eval.heading_spread_degrees);
    }

    #[test]
    fn training_runs_the_validation_stand_the_experiments_ran_with_alam_eval() {
        let file = include_str!("../../../experiments/stage3/validation-stand/validation-stand.toml");
        let cfg = EvalConfig::from_toml(file, "validation-stand.toml").unwrap();
        assert_eq!(cfg.stand, validation_stand(4));
        assert_ne!(cfg.stand.phase_seconds, StandConfig::default().phase_seconds, "not alam eval's path");
    }
}
