//! §4.4.2, Fig. 6: the radial reach test: goals at 1–5 m every 30°, the time to touch each.

use alam_task::goals::protocols;
use serde::{Deserialize, Serialize};

use crate::config::RadialConfig;
use crate::harness::{EvalSetup, Policy, Scene};
use crate::touch::{self, TouchRules, TouchTrial};
use crate::{EvalError, mean};

/// One ring of goals at the same distance.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RadialRing {
    /// Distance from the start, m.
    pub distance_m: f32,
    /// Trials whose goal was touched.
    pub reached: usize,
    /// Trials.
    pub trials: usize,
    /// Mean time to touch over the trials that did, s.
    pub mean_seconds: Option<f32>,
}

/// The experiment's result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RadialResult {
    /// Mean time to touch over every touched goal, s.
    pub mean_seconds: Option<f32>,
    /// Goals touched / trials.
    pub reached: usize,
    /// Per distance.
    pub rings: Vec<RadialRing>,
    /// Every trial, goal by goal in the order of [`protocols::radial`] (1 m ring first,
    /// 0° first, counter-clockwise), trials of one goal together; the 5 m goals' first trials
    /// keep their base paths.
    pub trials: Vec<TouchTrial>,
}

/// Goals per ring (every 30°).
pub const ANGLES: usize = 12;

impl RadialResult {
    /// Mean time to touch of each goal over its trials (None: never touched), in the order of
    /// [`protocols::radial`].
    pub fn goal_mean_seconds(&self) -> Vec<Option<f32>> {
        let per_goal = (self.trials.len() / (5 * ANGLES)).max(1);
        self.trials
            .chunks(per_goal)
            .map(|c| mean(&c.iter().filter_map(TouchTrial::completion_seconds).collect::<Vec<_>>()))
            .collect()
    }
}

/// Runs the experiment.
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &RadialConfig,
    batch: usize,
    scene: Option<&mut Scene>,
) -> Result<RadialResult, EvalError> {
    let goals = protocols::radial(cfg.height);
    let sequences: Vec<_> = goals.iter().flat_map(|&g| std::iter::repeat_n(vec![g], cfg.trials)).collect();
    let last_ring = (goals.len() - ANGLES) * cfg.trials;
    let record = |k: usize| k >= last_ring && (k - last_ring).is_multiple_of(cfg.trials);
    let rules = TouchRules {
        experiment: "radial",
        threshold: cfg.touch_threshold,
        timeout_seconds: cfg.timeout_seconds,
        seed: cfg.seed,
        batch,
    };
    let trials = touch::run(setup, policy, &sequences, &rules, &record, scene)?;
    let per_ring = ANGLES * cfg.trials;
    let rings = trials
        .chunks(per_ring)
        .enumerate()
        .map(|(r, ring)| {
            let times: Vec<f32> = ring.iter().filter_map(TouchTrial::completion_seconds).collect();
            RadialRing {
                distance_m: (r + 1) as f32,
                reached: times.len(),
                trials: ring.len(),
                mean_seconds: mean(&times),
            }
        })
        .collect();
    let times: Vec<f32> = trials.iter().filter_map(TouchTrial::completion_seconds).collect();
    Ok(RadialResult { mean_seconds: mean(&times), reached: times.len(), rings, trials })
}
