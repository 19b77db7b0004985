//! Goal touching (§4.4, §4.5): each trial is a sequence of goals; a goal is touched when the
//! simulated manipulation foot comes within the threshold, and then the next one is set.

use alam_robot::LEG_NAMES;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::harness::{Agent, EvalSetup, Policy, Scene, Trials, foot_and_distance, run_batches};

/// A goal touched.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Touch {
    /// Time since the trial start, s.
    pub seconds: f32,
    /// The leg that touched it.
    pub leg: String,
}

/// One point of a recorded base path.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct PathPoint {
    /// Time since the trial start, s.
    pub t: f32,
    /// Base position x, y, m.
    pub x: f32,
    /// See `x`.
    pub y: f32,
    /// Base heading, rad.
    pub yaw: f32,
    /// Manipulation leg (index into FR, FL, RR, RL).
    pub leg: u8,
    /// The base command in force (v_x, v_y in the base frame, m/s; yaw rate, rad/s).
    #[serde(default)]
    pub command: [f32; 3],
    /// The base's measured velocity, same frame and units as `command`.
    #[serde(default)]
    pub velocity: [f32; 3],
    /// The manipulation foot's distance to the goal, m.
    #[serde(default)]
    pub foot_goal_m: f32,
}

/// One trial: a goal sequence and what happened.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TouchTrial {
    /// The goals, in order, world frame, m.
    pub goals: Vec<[f32; 3]>,
    /// The goals touched, in order.
    pub touches: Vec<Touch>,
    /// The robot fell (the trial stopped there).
    pub fell: bool,
    /// The closest the foot came to the first goal not touched, m (None when all were).
    pub closest_untouched_m: Option<f32>,
    /// The base path, where recorded.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub path: Vec<PathPoint>,
}

impl TouchTrial {
    /// Whether every goal was touched.
    pub fn completed(&self) -> bool {
        self.touches.len() == self.goals.len()
    }

    /// Time of the last touch if every goal was touched.
    pub fn completion_seconds(&self) -> Option<f32> {
        if self.completed() { self.touches.last().map(|t| t.seconds) } else { None }
    }
}

/// Base-path points are recorded every this many policy steps.
const PATH_EVERY: usize = 5;

struct Touching<'a> {
    sequences: &'a [Vec<Vector3<f32>>],
    threshold: f32,
    dt: f32,
    record_path: &'a dyn Fn(usize) -> bool,
    trials: Vec<TouchTrial>,
    next: Vec<usize>,
    closest: Vec<f32>,
}

impl Touching<'_> {
    fn finished(&self, k: usize) -> bool {
        self.trials[k].fell || self.next[k] >= self.sequences[k].len()
    }
}

impl Trials for Touching<'_> {
    fn begin(&mut self, first: usize, agent: &mut dyn Agent) {
        let task = agent.task_mut();
        for i in 0..task.num_envs() {
            task.set_goal(i, self.sequences[first + i][0]);
        }
    }

    fn after_step(&mut self, first: usize, step: usize, agent: &mut dyn Agent, ended: &[bool]) -> bool {
        let t = (step + 1) as f32 * self.dt;
        let task = agent.task_mut();
        let mut all_finished = true;
        for i in 0..task.num_envs() {
            let k = first + i;
            if self.finished(k) {
                continue;
            }
            if ended[i] {
                self.trials[k].fell = true;
                continue;
            }
            let leg = task.manipulation_leg(i);
            let d = foot_and_distance(task, i).1;
            if (self.record_path)(k) && step.is_multiple_of(PATH_EVERY) {
                let s = task.sim().state(i);
                let (v, w) = (s.base_lin_vel, s.base_ang_vel);
                self.trials[k].path.push(PathPoint {
                    t,
                    x: s.base_position.x,
                    y: s.base_position.y,
                    yaw: s.yaw(),
                    leg: leg as u8,
                    command: task.base_command(i),
                    velocity: [v.x, v.y, w.z],
                    foot_goal_m: d,
                });
            }
            self.closest[k] = self.closest[k].min(d);
            if d <= self.threshold {
                self.trials[k].touches.push(Touch { seconds: t, leg: LEG_NAMES[leg].to_string() });
                self.closest[k] = f32::INFINITY;
                self.next[k] += 1;
                if let Some(&g) = self.sequences[k].get(self.next[k]) {
                    task.set_goal(i, g);
                }
            }
            all_finished &= self.finished(k);
        }
        all_finished
    }
}

/// How the trials of one experiment run.
pub struct TouchRules {
    /// The experiment's name (its MCAP topic `/eval/<name>`).
    pub experiment: &'static str,
    /// A touch: the foot within this distance of the goal, m.
    pub threshold: f32,
    /// A trial ends unfinished after this long, s.
    pub timeout_seconds: f32,
    /// Seed of the envs.
    pub seed: u64,
    /// Envs stepped together at most.
    pub batch: usize,
}

/// Runs one trial per goal sequence; `record_path(k)` says whether trial k's base path is kept.
pub fn run(
    setup: &EvalSetup,
    policy: &dyn Policy,
    sequences: &[Vec<Vector3<f32>>],
    rules: &TouchRules,
    record_path: &dyn Fn(usize) -> bool,
    mut scene: Option<&mut Scene>,
) -> Result<Vec<TouchTrial>, EvalError> {
    let n = sequences.len();
    let trials = sequences
        .iter()
        .map(|seq| TouchTrial {
            goals: seq.iter().map(|g| [g.x, g.y, g.z]).collect(),
            touches: Vec::new(),
            fell: false,
            closest_untouched_m: None,
            path: Vec::new(),
        })
        .collect();
    let (dt, next, closest) = (setup.policy_dt(), vec![0; n], vec![f32::INFINITY; n]);
    let threshold = rules.threshold;
    let mut exp = Touching { sequences, threshold, dt, record_path, trials, next, closest };
    let (batch, seed, timeout) = (rules.batch, rules.seed, rules.timeout_seconds);
    run_batches(setup, policy, n, batch, seed, timeout, scene.as_deref_mut(), &mut exp)?;
    let mut trials = exp.trials;
    for (t, &c) in trials.iter_mut().zip(&exp.closest) {
        t.closest_untouched_m = (!t.completed() && c.is_finite()).then_some(c);
    }
    if let Some(s) = scene {
        for (k, t) in trials.iter().enumerate().take(1000) {
            let mut v = serde_json::to_value(t).expect("serialises");
            v.as_object_mut().expect("object").remove("path");
            s.log_trial(rules.experiment, &v, k as f64);
        }
    }
    Ok(trials)
}
