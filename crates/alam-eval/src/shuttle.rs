//! §4.4.1: the shuttle run: goals 2 m ahead and 2 m behind, touched alternately; trial 0 on
//! the paper's line, the others with the line turned a few degrees (`heading_spread_degrees`).

use alam_robot::LEG_NAMES;
use alam_task::goals::protocols;
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::ShuttleConfig;
use crate::harness::{EvalSetup, Policy, Scene};
use crate::touch::{self, TouchRules, TouchTrial};
use crate::{EvalError, mean};

/// The experiment's result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShuttleResult {
    /// Mean time to touch every goal over the trials that did, s (paper: 28.76; fixed leg 42.2).
    pub mean_total_seconds: Option<f32>,
    /// Trials that touched every goal.
    pub completed: usize,
    /// Mean number of goals touched per trial.
    pub mean_touches: f32,
    /// Touches made by each leg (FR, FL, RR, RL), over all trials.
    pub touches_by_leg: [usize; 4],
    /// Every trial (the first with its base path).
    pub trials: Vec<TouchTrial>,
}

/// Runs the experiment.
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &ShuttleConfig,
    batch: usize,
    scene: Option<&mut Scene>,
) -> Result<ShuttleResult, EvalError> {
    let line = protocols::shuttle(cfg.touches, cfg.distance, cfg.height);
    let sequences: Vec<_> = (0..cfg.trials)
        .map(|k| {
            let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), cfg.heading(k));
            line.iter().map(|g| turn * g).collect()
        })
        .collect();
    let rules = TouchRules {
        experiment: "shuttle",
        threshold: cfg.touch_threshold,
        timeout_seconds: cfg.timeout_seconds,
        seed: cfg.seed,
        batch,
    };
    let trials = touch::run(setup, policy, &sequences, &rules, &|k| k == 0, scene)?;
    let totals: Vec<f32> = trials.iter().filter_map(TouchTrial::completion_seconds).collect();
    let mut by_leg = [0; 4];
    for t in trials.iter().flat_map(|t| &t.touches) {
        by_leg[LEG_NAMES.iter().position(|&l| l == t.leg).expect("a leg name")] += 1;
    }
    Ok(ShuttleResult {
        mean_total_seconds: mean(&totals),
        completed: totals.len(),
        mean_touches: trials.iter().map(|t| t.touches.len()).sum::<usize>() as f32 / trials.len() as f32,
        touches_by_leg: by_leg,
        trials,
    })
}
