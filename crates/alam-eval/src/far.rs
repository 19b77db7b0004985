//! §4.5, Fig. 7: far goals, 0.5–10 m in 0.5 m steps (training goals are within 2 m); a success
//! is the manipulation foot within 0.05 m of the goal.

use alam_task::goals::protocols;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::config::FarConfig;
use crate::harness::{EvalSetup, Policy, Scene};
use crate::touch::{self, TouchRules, TouchTrial};

/// The trials at one distance.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FarRow {
    /// Goal distance from the start, m.
    pub distance_m: f32,
    /// Trials.
    pub trials: usize,
    /// Successes.
    pub successes: usize,
    /// Trials ended by a fall.
    pub falls: usize,
    /// successes / trials.
    pub success_rate: f32,
    /// Mean time to success over the successes, s.
    pub mean_seconds: Option<f32>,
}

/// The experiment's result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FarResult {
    /// Successes / trials over every distance.
    pub success_rate: f32,
    /// Success rate over the distances beyond the run's training goals (paper: 2 m).
    pub success_rate_beyond_training: f32,
    /// Per distance.
    pub rows: Vec<FarRow>,
}

/// Runs the experiment.
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &FarConfig,
    batch: usize,
    scene: Option<&mut Scene>,
) -> Result<FarResult, EvalError> {
    let groups = protocols::far(cfg.trials, cfg.height, cfg.seed);
    let sequences: Vec<_> = groups.iter().flat_map(|(_, goals)| goals.iter().map(|&g| vec![g])).collect();
    let rules = TouchRules {
        experiment: "far",
        threshold: cfg.success_threshold,
        timeout_seconds: cfg.timeout_seconds,
        seed: cfg.seed,
        batch,
    };
    let trials = touch::run(setup, policy, &sequences, &rules, &|_| false, scene)?;
    let rows: Vec<FarRow> = groups
        .iter()
        .zip(trials.chunks(cfg.trials))
        .map(|((d, _), chunk)| {
            let times: Vec<f32> = chunk.iter().filter_map(TouchTrial::completion_seconds).collect();
            FarRow {
                distance_m: *d,
                trials: chunk.len(),
                successes: times.len(),
                falls: chunk.iter().filter(|t| t.fell).count(),
                success_rate: times.len() as f32 / chunk.len() as f32,
                mean_seconds: crate::mean(&times),
            }
        })
        .collect();
    let trained = setup.task_config().goals.max_distance;
    let rate = |rows: &mut dyn Iterator<Item = &FarRow>| {
        let (s, n) = rows.fold((0, 0), |(s, n), r| (s + r.successes, n + r.trials));
        s as f32 / n.max(1) as f32
    };
    Ok(FarResult {
        success_rate: rate(&mut rows.iter()),
        success_rate_beyond_training: rate(&mut rows.iter().filter(|r| r.distance_m > trained)),
        rows,
    })
}
