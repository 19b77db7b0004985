//! §4.2, Fig. 4: standing (base command zero) while the goal moves continuously inside the
//! manipulation leg's reach; how far the CoM wanders from where it started.

use alam_robot::{LEG_NAMES, LegKinematics};
use alam_task::goals::protocols;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::config::StandConfig;
use crate::harness::{Agent, EvalSetup, Policy, Scene, Trials, foot_and_distance, run_batches};
use crate::{EvalError, mean};

/// One standing trial.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StandTrial {
    /// The leg whose reach the goal moves in.
    pub leg: String,
    /// The robot fell (the trial stopped there).
    pub fell: bool,
    /// The CoM's horizontal path relative to where it stood at the start, one point per policy
    /// step, m.
    pub com_path: Vec<[f32; 2]>,
    /// Mean horizontal distance of the CoM from its start, m.
    pub com_mean_distance_m: f32,
    /// Largest horizontal distance of the CoM from its start, m.
    pub com_max_distance_m: f32,
    /// Largest horizontal displacement of the base, m.
    pub base_max_displacement_m: f32,
    /// The base stayed within `stay_put_radius` and the robot did not fall.
    pub stayed_put: bool,
    /// Mean distance from the manipulation foot to the moving goal after the first
    /// `settle_seconds` (the foot's way up from its stance to the path), m (None: no step
    /// after them).
    pub mean_goal_distance_m: Option<f32>,
    /// The same over the whole trial, m (None: fell at once, or a results file from before).
    #[serde(default)]
    pub mean_goal_distance_whole_m: Option<f32>,
}

/// The experiment's result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StandResult {
    /// The foot–goal means of the trials leave out their first this many seconds (0 in
    /// results files written before it was asked).
    #[serde(default)]
    pub settle_seconds: f32,
    /// Mean over trials of the CoM's mean distance from its start, m.
    pub com_mean_distance_m: f32,
    /// Largest CoM distance from its start over all trials, m.
    pub com_max_distance_m: f32,
    /// Trials whose base stayed put.
    pub stayed_put: usize,
    /// Trials in which the robot fell.
    pub falls: usize,
    /// Every trial.
    pub trials: Vec<StandTrial>,
}

struct Track {
    base: Vector3<f32>,
    start_com: [f32; 2],
    path: Vec<[f32; 2]>,
    base_max: f32,
    goal_distance: Vec<f32>,
    fell: bool,
}

struct Stand {
    kin: Vec<LegKinematics>,
    reachable: bool,
    phase: f32,
    dt: f32,
    tracks: Vec<Track>,
}

impl Stand {
    /// Trial `k`'s goal `t` seconds in, in the world (its leg's path about the base's start).
    fn goal(&self, k: usize, base: Vector3<f32>, t: f32) -> Vector3<f32> {
        base + protocols::stand_goal(&self.kin[k % 4], self.reachable, self.phase + t)
    }
}

impl Trials for Stand {
    fn begin(&mut self, first: usize, agent: &mut dyn Agent) {
        let task = agent.task_mut();
        task.set_zero_base_command(true);
        for i in 0..task.num_envs() {
            let (base, com) = (task.sim().state(i).base_position, task.sim().state(i).com_world);
            task.set_goal(i, self.goal(first + i, base, 0.0));
            let track = Track {
                base,
                start_com: [com.x, com.y],
                path: Vec::new(),
                base_max: 0.0,
                goal_distance: Vec::new(),
                fell: false,
            };
            self.tracks.push(track);
        }
    }

    fn after_step(&mut self, first: usize, step: usize, agent: &mut dyn Agent, ended: &[bool]) -> bool {
        let t = (step + 1) as f32 * self.dt;
        let task = agent.task_mut();
        for i in 0..task.num_envs() {
            let tr = &mut self.tracks[first + i];
            if tr.fell || ended[i] {
                tr.fell = true;
                continue;
            }
            let s = task.sim().state(i);
            tr.path.push([s.com_world.x - tr.start_com[0], s.com_world.y - tr.start_com[1]]);
            let b = s.base_position - tr.base;
            tr.base_max = tr.base_max.max(b.x.hypot(b.y));
            tr.goal_distance.push(foot_and_distance(task, i).1);
            let base = tr.base;
            task.move_goal(i, self.goal(first + i, base, t));
        }
        false
    }
}

/// Runs the experiment.
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &StandConfig,
    batch: usize,
    mut scene: Option<&mut Scene>,
) -> Result<StandResult, EvalError> {
    let kin = (0..4).map(|l| LegKinematics::new(setup.model(), l)).collect();
    let tracks = Vec::with_capacity(cfg.trials);
    let mut stand = Stand { kin, reachable: cfg.reachable, phase: cfg.phase_seconds, dt: setup.policy_dt(), tracks };
    run_batches(setup, policy, cfg.trials, batch, cfg.seed, cfg.seconds, scene.as_deref_mut(), &mut stand)?;
    let settled = (cfg.settle_seconds / setup.policy_dt()).round() as usize;
    let trials: Vec<StandTrial> = stand
        .tracks
        .into_iter()
        .enumerate()
        .map(|(k, tr)| {
            let d: Vec<f32> = tr.path.iter().map(|p| p[0].hypot(p[1])).collect();
            StandTrial {
                leg: LEG_NAMES[k % 4].to_string(),
                fell: tr.fell,
                com_mean_distance_m: mean(&d).unwrap_or(0.0),
                com_max_distance_m: d.iter().cloned().fold(0.0, f32::max),
                base_max_displacement_m: tr.base_max,
                stayed_put: !tr.fell && tr.base_max <= cfg.stay_put_radius,
                mean_goal_distance_m: tr.goal_distance.get(settled..).and_then(mean),
                mean_goal_distance_whole_m: mean(&tr.goal_distance),
                com_path: tr.path,
            }
        })
        .collect();
    if let Some(s) = scene {
        for (k, t) in trials.iter().enumerate() {
            let mut v = serde_json::to_value(t).expect("serialises");
            v.as_object_mut().expect("object").remove("com_path");
            s.log_trial("stand", &v, k as f64);
        }
    }
    Ok(StandResult {
        settle_seconds: cfg.settle_seconds,
        com_mean_distance_m: mean(&trials.iter().map(|t| t.com_mean_distance_m).collect::<Vec<_>>()).unwrap_or(0.0),
        com_max_distance_m: trials.iter().map(|t| t.com_max_distance_m).fold(0.0, f32::max),
        stayed_put: trials.iter().filter(|t| t.stayed_put).count(),
        falls: trials.iter().filter(|t| t.fell).count(),
        trials,
    })
}
