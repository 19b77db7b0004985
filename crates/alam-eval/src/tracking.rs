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
    /// Changes of the manipulation leg (the nearest-hip selection) before the window ended
    /// or the robot fell.
    #[serde(default)]
    pub leg_switches: u32,
    /// Where the robot fell: its last policy step before the fall (None: it did not fall).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall: Option<FallContext>,
}

/// The robot's last policy step before a fall: what it was doing when it fell.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FallContext {
    /// Seconds since the episode start.
    pub time_s: f32,
    /// The manipulation leg.
    pub leg: String,
    /// The base command c in force (v_x, v_y m/s, yaw rate rad/s), base frame.
    pub command: [f32; 3],
    /// The base's velocity (v_x, v_y m/s, yaw rate rad/s), base frame.
    pub base_velocity: [f32; 3],
    /// The manipulation foot in the base frame, m.
    pub manipulation_foot_base: [f32; 3],
    /// The manipulation foot's distance to the goal, m.
    pub goal_distance_m: f32,
    /// Seconds since the manipulation leg last changed (None: it never did).
    pub since_leg_switch_s: Option<f32>,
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
    /// Each trial's last step not yet fallen (the fall's context once it fell).
    last: Vec<Option<FallContext>>,
    /// Each trial's leg changes and the step of the last one.
    switches: Vec<(u32, Option<usize>)>,
    dt: f32,
}

impl Trials for Tracking<'_> {
    fn begin(&mut self, first: usize, agent: &mut dyn Agent) {
        let task = agent.task_mut();
        for i in 0..task.num_envs() {
            task.set_goal(i, self.goals[first + i]);
            self.legs[first + i] = task.manipulation_leg(i);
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
            let l = task.manipulation_leg(i);
            if l != self.legs[k] {
                self.switches[k] = (self.switches[k].0 + 1, Some(step));
            }
            self.legs[k] = l;
            let s = task.sim().state(i);
            let (v, w) = (s.base_lin_vel, s.base_ang_vel);
            let foot = s.foot_pos_base[l];
            self.last[k] = Some(FallContext {
                time_s: (step + 1) as f32 * self.dt,
                // Named when the trial's result is written (no allocation per step).
                leg: String::new(),
                command: task.base_command(i),
                base_velocity: [v.x, v.y, w.z],
                manipulation_foot_base: [foot.x, foot.y, foot.z],
                goal_distance_m: foot_and_distance(task, i).1,
                since_leg_switch_s: self.switches[k].1.map(|at| (step - at) as f32 * self.dt),
            });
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
    let mut exp = Tracking {
        goals,
        window_start,
        sums: vec![(0.0, 0); n],
        fell: vec![false; n],
        legs: vec![0; n],
        last: vec![None; n],
        switches: vec![(0, None); n],
        dt: setup.policy_dt(),
    };
    run_batches(setup, policy, n, batch, cfg.seed, seconds, scene.as_deref_mut(), &mut exp)?;
    let trials: Vec<TrackingTrial> = (0..n)
        .map(|k| TrackingTrial {
            goal: [goals[k].x, goals[k].y, goals[k].z],
            error_m: (!exp.fell[k] && exp.sums[k].1 > 0).then(|| (exp.sums[k].0 / exp.sums[k].1 as f64) as f32),
            leg: LEG_NAMES[exp.legs[k]].to_string(),
            leg_switches: exp.switches[k].0,
            fall: exp.last[k]
                .take()
                .filter(|_| exp.fell[k])
                .map(|f| FallContext { leg: LEG_NAMES[exp.legs[k]].into(), ..f }),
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
