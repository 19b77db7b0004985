//! The learner's view of an environment: a batch of envs behind flat `f32` buffers. The
//! learner never sees a robot, only this trait.

use crate::symmetry::Symmetry;

/// What one batched step returns, per env.
#[derive(Clone, Debug, Default)]
pub struct Transition {
    /// Reward of the step.
    pub reward: Vec<f32>,
    /// The episode ended (the env has been reset; the next observation is a new episode's).
    pub done: Vec<bool>,
    /// The end was a time limit, not a failure: the value is bootstrapped there.
    pub timeout: Vec<bool>,
}

impl Transition {
    /// Buffers for `n` envs.
    pub fn new(n: usize) -> Self {
        Self { reward: vec![0.0; n], done: vec![false; n], timeout: vec![false; n] }
    }
}

/// A vectorised environment.
pub trait VecEnv {
    /// Number of envs.
    fn num_envs(&self) -> usize;
    /// Observation size (the policy's input).
    fn obs_size(&self) -> usize;
    /// Privileged observation size (0 if none).
    fn privileged_size(&self) -> usize {
        0
    }
    /// Action size.
    fn action_size(&self) -> usize;
    /// Writes the current observations (`num_envs × obs_size`) and privileged observations.
    fn observe(&mut self, obs: &mut [f32], privileged: &mut [f32]);
    /// Per-env action masks (`num_envs × action_size`, 1 = used); all ones by default.
    fn action_mask(&self, out: &mut [f32]) {
        out.fill(1.0);
    }
    /// The task's left–right symmetry, if it declares one (for [`crate::symmetry`]).
    fn symmetry(&self) -> Option<Symmetry> {
        None
    }
    /// Applies actions (`num_envs × action_size`) and fills `out`.
    fn step(&mut self, actions: &[f32], out: &mut Transition);
}
