//! The classic Pendulum swing-up (Gymnasium's Pendulum-v1 dynamics) as a [`VecEnv`]: the
//! learner's proof on a standard task, without the robot.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::env::{Transition, VecEnv};
use crate::symmetry::{SignedPermutation, Symmetry};

const MAX_TORQUE: f32 = 2.0;
const MAX_SPEED: f32 = 8.0;
const DT: f32 = 0.05;
const G: f32 = 10.0;
/// Steps per episode.
pub const EPISODE_STEPS: u32 = 200;

/// A batch of pendulums; observation (cos θ, sin θ, θ̇), action a torque in [−2, 2] (clipped).
pub struct Pendulum {
    theta: Vec<f32>,
    theta_dot: Vec<f32>,
    steps: Vec<u32>,
    rng: StdRng,
}

fn wrap(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

impl Pendulum {
    /// `n` pendulums started at random angles and speeds.
    pub fn new(n: usize, seed: u64) -> Self {
        let mut p =
            Self { theta: vec![0.0; n], theta_dot: vec![0.0; n], steps: vec![0; n], rng: StdRng::seed_from_u64(seed) };
        for i in 0..n {
            p.reset(i);
        }
        p
    }

    fn reset(&mut self, i: usize) {
        self.theta[i] = self.rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        self.theta_dot[i] = self.rng.random_range(-1.0..1.0);
        self.steps[i] = 0;
    }
}

impl VecEnv for Pendulum {
    fn num_envs(&self) -> usize {
        self.theta.len()
    }
    fn obs_size(&self) -> usize {
        3
    }
    fn action_size(&self) -> usize {
        1
    }
    /// θ → −θ: (cos θ, −sin θ, −θ̇) and the torque's sign flips; the reward is even in θ.
    fn symmetry(&self) -> Option<Symmetry> {
        let map = |source: Vec<usize>, sign: Vec<f32>| SignedPermutation::new(source, sign).expect("an involution");
        Some(Symmetry {
            obs: map(vec![0, 1, 2], vec![1.0, -1.0, -1.0]),
            privileged: map(vec![], vec![]),
            actions: map(vec![0], vec![-1.0]),
        })
    }
    fn observe(&mut self, obs: &mut [f32], _privileged: &mut [f32]) {
        for i in 0..self.theta.len() {
            obs[3 * i] = self.theta[i].cos();
            obs[3 * i + 1] = self.theta[i].sin();
            obs[3 * i + 2] = self.theta_dot[i];
        }
    }
    fn step(&mut self, actions: &[f32], out: &mut Transition) {
        for i in 0..self.theta.len() {
            let u = actions[i].clamp(-MAX_TORQUE, MAX_TORQUE);
            let th = self.theta[i];
            let thd = self.theta_dot[i];
            out.reward[i] = -(wrap(th).powi(2) + 0.1 * thd * thd + 0.001 * u * u);
            // Unit mass and length: θ̈ = 3g/(2l)·sin θ + 3/(m l²)·u.
            let new_thd = (thd + (3.0 * G / 2.0 * th.sin() + 3.0 * u) * DT).clamp(-MAX_SPEED, MAX_SPEED);
            self.theta[i] = th + new_thd * DT;
            self.theta_dot[i] = new_thd;
            self.steps[i] += 1;
            let end = self.steps[i] >= EPISODE_STEPS;
            out.done[i] = end;
            out.timeout[i] = end;
            if end {
                self.reset(i);
            }
        }
    }
}
