//! What both batched MDPs share on top of [`BatchSim`]: the step's output, the reward history,
//! the scoring pass and the build. The tasks themselves are one file each:
//! [`crate::locomotion`] (stages 1–2) and [`crate::manipulation`] (stage 3).
//!
//! Per step: actions → PD targets → physics → rewards (on the pre-reset state) → resets of
//! finished envs → observations. Per-env work runs on the simulator's rayon pool; every env
//! has its own random stream, so results do not depend on the thread count.

use std::sync::Arc;

use alam_robot::{LegKinematics, NUM_JOINTS, NUM_LEGS, RobotModel, default_joint_pose};
use alam_sim::{BatchSim, BatchSnapshot, EnvRng, Outcome, RobotState};
use nalgebra::Vector3;
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::TaskConfig;
use crate::geometry::{LegStates, cof_velocity};
use crate::rewards::{self, GoalInput, RewardInput, RewardSet};

/// Errors building a task.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// A setting is out of range or names an unknown term.
    #[error("invalid config: {0}")]
    Config(String),
    /// The simulator refused.
    #[error(transparent)]
    Sim(#[from] alam_sim::SimError),
}

/// What one batched step produced, per env.
#[derive(Clone, Debug, Default)]
pub struct StepOutput {
    /// Summed reward.
    pub reward: Vec<f32>,
    /// The episode ended (fall, time-out or fault); the env has been reset.
    pub done: Vec<bool>,
    /// The end was a time-out or an env fault (PPO bootstraps the value there).
    pub timeout: Vec<bool>,
    /// The end was a fall.
    pub fell: Vec<bool>,
    /// Weighted value of each term, env-major (`num_envs × num_terms`).
    pub terms: Vec<f32>,
    /// The step's episode's manipulation leg (None: it walked on all four legs, ℓ all ones).
    pub manipulation_leg: Vec<Option<usize>>,
    /// Policy steps of the step's episode so far (its length where it ended).
    pub episode_steps: Vec<u32>,
    /// The plain sum of the weighted terms was negative (what a clip at zero removes).
    pub negative_sum: Vec<bool>,
    /// The manipulation foot's distance to the goal after the step, m (NaN without a goal:
    /// the locomotion task, a faulted env).
    pub goal_distance: Vec<f32>,
}

impl StepOutput {
    pub(crate) fn new(n: usize, terms: usize) -> Self {
        Self {
            reward: vec![0.0; n],
            done: vec![false; n],
            timeout: vec![false; n],
            fell: vec![false; n],
            terms: vec![0.0; n * terms],
            manipulation_leg: vec![None; n],
            episode_steps: vec![0; n],
            negative_sum: vec![false; n],
            goal_distance: vec![f32::NAN; n],
        }
    }
}

/// The motion history every reward term may need.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct History<const A: usize> {
    /// The policy's (masked) action now, one and two steps back.
    #[serde(with = "alam_sim::array_rows")]
    pub(crate) actions: [[f32; A]; 3],
    pub(crate) prev_qd: [f32; NUM_JOINTS],
    pub(crate) prev_base_vel: (Vector3<f32>, Vector3<f32>),
    pub(crate) prev_vhip: [f32; 2],
    pub(crate) feet_air_time: [f32; NUM_LEGS],
    pub(crate) prev_contact: [bool; NUM_LEGS],
}

impl<const A: usize> History<A> {
    pub(crate) fn new(s: &RobotState) -> Self {
        let vhip = rewards::vhip_angle_of(s);
        Self {
            actions: [[0.0; A]; 3],
            prev_qd: s.qd,
            prev_base_vel: (s.base_lin_vel, s.base_ang_vel),
            prev_vhip: [vhip; 2],
            feet_air_time: [0.0; NUM_LEGS],
            prev_contact: s.foot_contact,
        }
    }

    pub(crate) fn push_action(&mut self, a: [f32; A]) {
        self.actions = [a, self.actions[0], self.actions[1]];
    }

    /// Feet air time bookkeeping (legged_gym): returns the feet that touched down this step.
    fn touchdowns(&mut self, s: &RobotState, dt: f32) -> [bool; NUM_LEGS] {
        let mut first = [false; NUM_LEGS];
        for l in 0..NUM_LEGS {
            self.feet_air_time[l] += dt;
            first[l] = s.foot_contact[l] && !self.prev_contact[l];
        }
        first
    }

    /// After the reward: remember this step's state for the next one.
    fn advance(&mut self, s: &RobotState) {
        self.prev_qd = s.qd;
        self.prev_base_vel = (s.base_lin_vel, s.base_ang_vel);
        self.prev_vhip = [rewards::vhip_angle_of(s), self.prev_vhip[0]];
        for l in 0..NUM_LEGS {
            if s.foot_contact[l] {
                self.feet_air_time[l] = 0.0;
            }
        }
        self.prev_contact = s.foot_contact;
    }
}

/// The reward terms of a task and where their weights come from.
pub(crate) struct RewardSpec<'a> {
    /// The task's terms.
    pub(crate) terms: Vec<rewards::Term>,
    /// The weights in force.
    pub(crate) weights: &'a rewards::RewardWeights,
    /// How the weighted terms combine into the step's reward.
    pub(crate) combine: rewards::Combine,
    /// The config table the weights come from (for error messages).
    pub(crate) key: &'static str,
}

/// What both tasks are built on: the batch, each env's task state `E`, the config, the reward
/// set, the legs' kinematics, the default pose, the PD targets and the step's output.
pub(crate) struct Core<E> {
    pub(crate) sim: BatchSim,
    pub(crate) envs: Vec<E>,
    pub(crate) cfg: TaskConfig,
    pub(crate) rewards: RewardSet,
    pub(crate) kinematics: [LegKinematics; NUM_LEGS],
    pub(crate) q_init: [f32; NUM_JOINTS],
    pub(crate) targets: Vec<[f32; NUM_JOINTS]>,
    pub(crate) out: StepOutput,
}

/// What the core reads of an env's task state.
pub(crate) trait EnvState: Clone {
    /// The env's own random stream.
    fn rng(&mut self) -> &mut EnvRng;
    /// Its leg states ℓ.
    fn legs(&self) -> &LegStates;
}

impl<E: EnvState> Core<E> {
    /// Validates `cfg`, builds the reward set and `num_envs` envs (`env(i, state)`: env `i`'s
    /// task state before its first episode), each at a random point of its first episode where
    /// the config asks for it.
    pub(crate) fn new(
        model: Arc<RobotModel>,
        cfg: TaskConfig,
        spec: RewardSpec,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
        env: impl Fn(usize, &RobotState) -> E,
    ) -> Result<Self, TaskError> {
        cfg.validate().map_err(TaskError::Config)?;
        let scale = cfg.scale_rewards_by_dt.then(|| cfg.policy_dt());
        let rewards = RewardSet::new(spec.terms, &spec.weights.weights, scale, spec.combine, spec.key)
            .map_err(TaskError::Config)?;
        let kinematics = std::array::from_fn(|l| LegKinematics::new(&model, l));
        let mut sim = BatchSim::new(model, cfg.sim.clone(), num_envs, seed, threads)?;
        let mut envs: Vec<E> = (0..num_envs).map(|i| env(i, sim.state(i))).collect();
        if cfg.random_initial_episode_length {
            for (i, e) in envs.iter_mut().enumerate() {
                sim.set_episode_step(i, e.rng().random_range(0..cfg.sim.episode_steps().max(1)));
            }
        }
        let out = StepOutput::new(num_envs, rewards.len());
        let q_init = default_joint_pose();
        Ok(Self { sim, envs, cfg, rewards, kinematics, q_init, targets: vec![q_init; num_envs], out })
    }

    /// The physics and every env's task state, for a snapshot.
    pub(crate) fn snapshot(&self) -> (BatchSnapshot, Vec<E>) {
        (self.sim.snapshot(), self.envs.clone())
    }

    /// Puts the physics and every env's task state back (from a core built alike).
    pub(crate) fn restore(&mut self, sim: BatchSnapshot, envs: Vec<E>) -> Result<(), TaskError> {
        if envs.len() != self.envs.len() {
            let (saved, built) = (envs.len(), self.envs.len());
            return Err(TaskError::Config(format!("cannot restore {saved} saved envs into {built}")));
        }
        self.sim.restore(sim)?;
        self.envs = envs;
        Ok(())
    }

    /// Reward term names, in the order of [`StepOutput::terms`].
    pub(crate) fn term_names(&self) -> Vec<&'static str> {
        self.rewards.names().collect()
    }

    /// Per-env locomotion-joint masks (1 for the locomotion legs' joints), env-major `num_envs × 12`.
    pub(crate) fn joint_masks(&self, out: &mut [f32]) {
        for (chunk, e) in out.chunks_mut(NUM_JOINTS).zip(&self.envs) {
            chunk.copy_from_slice(&crate::actions::joint_mask(e.legs()));
        }
    }
}

/// Env `i`'s task stream seed.
pub(crate) fn env_seed(seed: u64, i: usize) -> u64 {
    // Distinct from the simulator's streams (which use the same seed).
    seed.wrapping_mul(0xD134_2543_DE82_EF95).wrapping_add(0xA076_1D64_78BD_642F ^ i as u64)
}

/// Per-env state a task scores with: its history and what its reward terms read.
pub(crate) trait Scored<const A: usize>: Send {
    /// The motion history, the base command, ℓ and (manipulation) the goal quantities.
    fn parts(
        &mut self,
        s: &RobotState,
        kin: &[LegKinematics; NUM_LEGS],
        cfg: &TaskConfig,
    ) -> (&mut History<A>, [f32; 3], LegStates, Option<GoalInput>);
    /// Task bookkeeping after a scored step (command and goal timers, leg selection).
    fn after_step(&mut self, s: &RobotState, cfg: &TaskConfig, kin: &[LegKinematics; NUM_LEGS], dt: f32);
    /// The scripted manipulation leg has left its stance (stage 1; see [`RewardInput`]).
    fn manipulation_foot_lifted(&self) -> bool {
        false
    }
}

/// Scores every env on its pre-reset state and fills `out` (rewards, terms, done flags).
pub(crate) fn score_envs<const A: usize, E: Scored<A>>(
    sim: &BatchSim,
    envs: &mut [E],
    kin: &[LegKinematics; NUM_LEGS],
    rewards: &RewardSet,
    shaping: f32,
    cfg: &TaskConfig,
    out: &mut StepOutput,
) {
    let dt = cfg.policy_dt();
    let n_terms = rewards.len();
    let StepOutput { reward, done, timeout, fell, terms, manipulation_leg, episode_steps, negative_sum, goal_distance } =
        out;
    sim.install(|| {
        envs.par_iter_mut()
            .zip(reward.par_iter_mut())
            .zip(terms.par_chunks_mut(n_terms))
            .zip(done.par_iter_mut().zip(timeout.par_iter_mut()).zip(fell.par_iter_mut()))
            .zip(manipulation_leg.par_iter_mut().zip(episode_steps.par_iter_mut()))
            .zip(negative_sum.par_iter_mut().zip(goal_distance.par_iter_mut()))
            .enumerate()
            .for_each(|(i, (((((e, r), term_out), ((d, to), f)), (manip, len)), (neg, dist)))| {
                let s = sim.state(i);
                let outcome = sim.env(i).outcome;
                *d = outcome.is_done();
                *to = matches!(outcome, Outcome::TimeOut | Outcome::Fault);
                *f = outcome == Outcome::Fall;
                *len = sim.env(i).step;
                *neg = false;
                *dist = f32::NAN;
                if outcome == Outcome::Fault {
                    // Nothing of a faulted state reaches a reward or a policy.
                    *r = 0.0;
                    term_out.fill(0.0);
                    return;
                }
                let manipulation_foot_lifted = e.manipulation_foot_lifted();
                let (history, command, legs, goal) = e.parts(s, kin, cfg);
                *manip = legs.iter().position(|&l| !l);
                if let Some(g) = &goal {
                    *dist = (g.goal - g.foot).norm();
                }
                let first_contact = history.touchdowns(s, dt);
                let input = RewardInput {
                    state: s,
                    prev_qd: &history.prev_qd,
                    prev_base_vel: history.prev_base_vel,
                    actions: [&history.actions[0], &history.actions[1], &history.actions[2]],
                    command,
                    legs,
                    cof_velocity: cof_velocity(&s.foot_vel_world, &s.base_orientation, &legs),
                    goal,
                    prev_vhip_angle: history.prev_vhip,
                    feet_air_time: history.feet_air_time,
                    first_contact,
                    manipulation_foot_lifted,
                    dt,
                    k: &cfg.reward_constants,
                };
                let step = rewards.evaluate_shaped(&input, shaping, term_out);
                *r = step.total + if *f { cfg.termination_penalty } else { 0.0 };
                *neg = step.negative_sum;
                history.advance(s);
                e.after_step(s, cfg, kin, dt);
            })
    });
}
