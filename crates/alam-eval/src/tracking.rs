//! §4.3, Fig. 5: goal-tracking error: the distance from the manipulation foot (as simulated)
//! to a fixed goal, averaged over a window after a settling time.

use alam_robot::LEG_NAMES;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::config::TrackingConfig;
use crate::harness::{Agent, EvalSetup, Policy, Scene, Trials, foot_and_distance, run_batches};
use crate::{EvalError, mean};

/// One goal.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrackingTrial {
    /// The goal, world frame, m.
    pub goal: [f32; 3],
    /// Mean foot–goal distance over the window, m (None: the robot fell first).
    pub error_m: Option<f32>,
    /// The manipulation leg at the end.
    pub leg: String,
}

/// The tracking error of goals whose height lies in `[from, to)`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HeightBand {
    /// Lower edge, m.
    pub from_m: f32,
    /// Upper edge, m.
    pub to_m: f32,
    /// Goals in the band that did not end in a fall.
    pub goals: usize,
    /// Their mean error, m.
    pub mean_error_m: Option<f32>,
}

/// The experiment's result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrackingResult {
    /// Mean error over the goals without a fall, m (paper: 0.0212; fixed leg 0.043).
    pub mean_error_m: Option<f32>,
    /// Median error, m.
    pub median_error_m: Option<f32>,
    /// 90th percentile of the error, m.
    pub p90_error_m: Option<f32>,
    /// Goals whose episode ended in a fall before the window ended.
    pub falls: usize,
    /// The error by goal height, 0.1 m bands.
    pub by_height: Vec<HeightBand>,
    /// Every goal.
    pub trials: Vec<TrackingTrial>,
}

struct Tracking<'a> {
    goals: &'a [Vector3<f32>],
    window_start: usize,
    sums: Vec<(f64, usize)>,
    fell: Vec<bool>,
    legs: Vec<usize>,
}

impl Trials for Tracking<'_> {
    fn begin(&mut self, first: usize, agent: &mut dyn Agent) {
        let task = agent.task_mut();
        for i in 0..task.num_envs() {
            task.set_goal(i, self.goals[first + i]);
        }
    }

    fn after_step(&mut self, first: usize, step: usize, agent: &mut dyn Agent, ended: &[bool]) -> bool {
        let task = agent.task();
        for i in 0..task.num_envs() {
            let k = first + i;
            self.fell[k] |= ended[i];
            if self.fell[k] {
                continue;
            }
            self.legs[k] = task.manipulation_leg(i);
            if step >= self.window_start {
                let s = &mut self.sums[k];
                *s = (s.0 + foot_and_distance(task, i).1 as f64, s.1 + 1);
            }
        }
        // Nothing left to measure once every env of the batch has fallen.
        self.fell[first..first + task.num_envs()].iter().all(|&f| f)
    }
}

fn quantile(sorted: &[f32], q: f32) -> Option<f32> {
    if sorted.is_empty() {
        return None;
    }
    let x = q * (sorted.len() - 1) as f32;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (x - lo as f32))
}

/// Runs the experiment on `goals` (world frame; the paper's are
/// [`alam_task::goals::protocols::tracking`]).
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &TrackingConfig,
    goals: &[Vector3<f32>],
    batch: usize,
    mut scene: Option<&mut Scene>,
) -> Result<TrackingResult, EvalError> {
    let n = goals.len();
    let seconds = cfg.settle_seconds + cfg.window_seconds;
    let window_start = (cfg.settle_seconds / setup.policy_dt()).round() as usize;
    let mut exp = Tracking { goals, window_start, sums: vec![(0.0, 0); n], fell: vec![false; n], legs: vec![0; n] };
    run_batches(setup, policy, n, batch, cfg.seed, seconds, scene.as_deref_mut(), &mut exp)?;
    let trials: Vec<TrackingTrial> = (0..n)
        .map(|k| TrackingTrial {
            goal: [goals[k].x, goals[k].y, goals[k].z],
            error_m: (!exp.fell[k] && exp.sums[k].1 > 0).then(|| (exp.sums[k].0 / exp.sums[k].1 as f64) as f32),
            leg: LEG_NAMES[exp.legs[k]].to_string(),
        })
        .collect();
    if let Some(s) = scene {
        for (k, t) in trials.iter().enumerate().take(1000) {
            s.log_trial("tracking", &serde_json::to_value(t).expect("serialises"), k as f64);
        }
    }
    let mut errors: Vec<f32> = trials.iter().filter_map(|t| t.error_m).collect();
    errors.sort_by(f32::total_cmp);
    // The paper's goal heights, 0.2–0.5 m, in three 0.1 m bands (the top one closed).
    let band_of = |z: f32| (((z - 0.2) / 0.1).floor().max(0.0) as usize).min(2);
    let by_height = (0..3)
        .map(|b| {
            let band: Vec<f32> = trials.iter().filter(|t| band_of(t.goal[2]) == b).filter_map(|t| t.error_m).collect();
            let from_m = 0.2 + 0.1 * b as f32;
            HeightBand { from_m, to_m: from_m + 0.1, goals: band.len(), mean_error_m: mean(&band) }
        })
        .collect();
    Ok(TrackingResult {
        mean_error_m: mean(&errors),
        median_error_m: quantile(&errors, 0.5),
        p90_error_m: quantile(&errors, 0.9),
        falls: exp.fell.iter().filter(|&&f| f).count(),
        by_height,
        trials,
    })
}
