//! The two batched MDPs on top of [`BatchSim`]: [`LocomotionTask`] (stage 1–2: the locomotion
//! policy walks on the legs ℓ marks while a scripted leg moves) and [`ManipulationTask`]
//! (stage 3: the manipulation & base-command policy drives the manipulation leg and commands
//! a locomotion policy given by the caller).
//!
//! Per step: actions → PD targets → physics → rewards (on the pre-reset state) → resets of
//! finished envs → observations. Per-env work runs on the simulator's rayon pool; every env
//! has its own random stream, so results do not depend on the thread count.

use std::sync::Arc;

use alam_robot::{LegKinematics, NUM_JOINTS, NUM_LEGS, RobotModel, default_joint_pose};
use alam_sim::{BatchSim, BatchSnapshot, EnvRng, Outcome, RobotState};
use nalgebra::{Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::actions::{compose_targets, manipulation_targets, select_locomotion_action};
use crate::config::TaskConfig;
use crate::curriculum::Schedule;
use crate::geometry::{LegStates, ReachSphere};
use crate::legs::{LegSelector, leg_states, sample_manipulation_leg};
use crate::obs::{ObsLayout, ObsWriter};
use crate::rewards::{self, GoalInput, RewardInput, RewardSet};
use crate::scripted::{ScriptedLeg, ScriptedLegModel};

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
    fn new(n: usize, terms: usize) -> Self {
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
struct History<const A: usize> {
    /// The policy's (masked) action now, one and two steps back.
    #[serde(with = "alam_sim::array_rows")]
    actions: [[f32; A]; 3],
    prev_qd: [f32; NUM_JOINTS],
    prev_base_vel: (Vector3<f32>, Vector3<f32>),
    prev_vhip: [f32; 2],
    feet_air_time: [f32; NUM_LEGS],
    prev_contact: [bool; NUM_LEGS],
}

impl<const A: usize> History<A> {
    fn new(s: &RobotState) -> Self {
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

    fn push_action(&mut self, a: [f32; A]) {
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

/// Writes each env's locomotion-joint mask (1 for the locomotion legs' joints), env-major.
fn write_joint_masks<'a>(legs: impl Iterator<Item = &'a LegStates>, out: &mut [f32]) {
    for (chunk, l) in out.chunks_mut(NUM_JOINTS).zip(legs) {
        chunk.copy_from_slice(&crate::actions::joint_mask(l));
    }
}

/// Velocity of the centroid of locomotion feet in the base frame (Table 1's v_cof).
pub fn cof_velocity(s: &RobotState, legs: &LegStates) -> Vector3<f32> {
    let n = legs.iter().filter(|&&l| l).count().max(1) as f32;
    let v: Vector3<f32> = (0..NUM_LEGS).filter(|&l| legs[l]).map(|l| s.foot_vel_world[l]).sum::<Vector3<f32>>() / n;
    s.base_orientation.inverse() * v
}

fn uniform_pm1(rng: &mut EnvRng) -> f32 {
    rng.random_range(-1.0..1.0)
}

/// Writes the proprioceptive blocks (Table 1) through `w`.
fn write_proprioception(w: &mut ObsWriter, s: &RobotState, q_init: &[f32; NUM_JOINTS], rng: &mut EnvRng) {
    let mut u = || uniform_pm1(rng);
    w.put("projected_gravity", s.projected_gravity.as_slice(), &mut u);
    w.put("base_ang_vel", s.base_ang_vel.as_slice(), &mut u);
    let q: [f32; NUM_JOINTS] = std::array::from_fn(|j| s.q[j] - q_init[j]);
    w.put("joint_pos", &q, &mut u);
    w.put("joint_vel", &s.qd, &mut u);
    let b: [f32; NUM_LEGS] = std::array::from_fn(|l| if s.foot_contact[l] { 1.0 } else { 0.0 });
    w.put("foot_contact", &b, &mut u);
    let r: [f32; 12] = std::array::from_fn(|k| s.foot_pos_base[k / 3][k % 3]);
    w.put("foot_pos_base", &r, &mut u);
}

fn leg_state_values(legs: &LegStates) -> [f32; NUM_LEGS] {
    std::array::from_fn(|l| if legs[l] { 1.0 } else { 0.0 })
}

/// Writes the privileged blocks: v_cof, p_com,B, R.
fn write_privileged(out: &mut [f32], layout: &ObsLayout, s: &RobotState, legs: &LegStates, r: [f32; 14]) {
    let mut w = ObsWriter::new(layout, out, 0.0);
    let mut none = || 0.0;
    w.put("cof_velocity", cof_velocity(s, legs).as_slice(), &mut none);
    if layout.find("base_lin_vel").is_some() {
        w.put("base_lin_vel", s.base_lin_vel.as_slice(), &mut none);
    }
    w.put("com_base", s.com_base.as_slice(), &mut none);
    w.put("payload", &r[0..1], &mut none);
    w.put("friction", &r[1..2], &mut none);
    w.put("motor_strength", &r[2..14], &mut none);
    w.finish();
}

/// What both tasks build first: the validated reward set, the legs' kinematics, the batch.
#[allow(clippy::too_many_arguments)]
fn build(
    model: Arc<RobotModel>,
    cfg: &TaskConfig,
    terms: Vec<rewards::Term>,
    weights: &crate::rewards::RewardWeights,
    combine: rewards::Combine,
    key: &str,
    num_envs: usize,
    seed: u64,
    threads: Option<usize>,
) -> Result<(RewardSet, [LegKinematics; NUM_LEGS], BatchSim), TaskError> {
    cfg.validate().map_err(TaskError::Config)?;
    let scale = cfg.scale_rewards_by_dt.then(|| cfg.policy_dt());
    let rewards = RewardSet::new(terms, &weights.weights, scale, combine, key).map_err(TaskError::Config)?;
    let kinematics = std::array::from_fn(|l| LegKinematics::new(&model, l));
    let sim = BatchSim::new(model, cfg.sim.clone(), num_envs, seed, threads)?;
    Ok((rewards, kinematics, sim))
}

/// Starts env `i` at a random point of its first episode where the config asks for it.
fn randomize_episode_clock(sim: &mut BatchSim, i: usize, cfg: &TaskConfig, rng: &mut EnvRng) {
    if cfg.random_initial_episode_length {
        sim.set_episode_step(i, rng.random_range(0..cfg.sim.episode_steps().max(1)));
    }
}

fn env_seed(seed: u64, i: usize) -> u64 {
    // Distinct from the simulator's streams (which use the same seed).
    seed.wrapping_mul(0xD134_2543_DE82_EF95).wrapping_add(0xA076_1D64_78BD_642F ^ i as u64)
}

/// Per-env state a task scores with: its history and what its reward terms read.
trait Scored<const A: usize>: Send {
    /// The motion history, the base command, ℓ and (manipulation) the goal quantities.
    fn parts(
        &mut self,
        s: &RobotState,
        kin: &[LegKinematics; NUM_LEGS],
    ) -> (&mut History<A>, [f32; 3], LegStates, Option<GoalInput>);
    /// Task bookkeeping after a scored step (command and goal timers, leg selection).
    fn after_step(&mut self, s: &RobotState, cfg: &TaskConfig, kin: &[LegKinematics; NUM_LEGS], dt: f32);
    /// The scripted manipulation leg has left its stance (stage 1; see [`RewardInput`]).
    fn manipulation_foot_lifted(&self) -> bool {
        false
    }
}

/// Scores every env on its pre-reset state and fills `out` (rewards, terms, done flags).
fn score_envs<const A: usize, E: Scored<A>>(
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
                let (history, command, legs, goal) = e.parts(s, kin);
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
                    cof_velocity: cof_velocity(s, &legs),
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

// ======================= Locomotion =======================

/// One env of the locomotion task.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct LocoEnv {
    rng: EnvRng,
    manipulation_leg: Option<usize>,
    legs: LegStates,
    /// The base command in force (what the policy sees and is scored on).
    command: [f32; 3],
    /// Seconds since the last draw.
    command_timer: f32,
    /// Where the ramp of `command_ramp_seconds` starts and ends (unused without one; a
    /// checkpoint from before the key has neither).
    #[serde(default)]
    command_from: [f32; 3],
    #[serde(default)]
    command_target: [f32; 3],
    scripted: Option<ScriptedLeg>,
    history: History<NUM_JOINTS>,
    /// Fixed by [`LocomotionTask::fix_episodes`]: every episode's manipulation leg (None: four
    /// legs) and whether its base command is zero.
    fixed: Option<(Option<usize>, bool)>,
    /// The curriculum's scale of `commands.zero_probability` when the episode began (a
    /// checkpoint from before the key has none: the full share).
    #[serde(default = "full_share")]
    zero_share: f32,
    /// Seconds to the next hand-over of the manipulation leg (`scripted_leg.switch_seconds`);
    /// 0: none this episode.
    #[serde(default)]
    switch_in: f32,
}

fn full_share() -> f32 {
    1.0
}

/// Every env's state of a [`LocomotionTask`]: physics, random streams, clocks, commands, the
/// scripted leg and the reward history (training checkpoints go on from it exactly).
#[derive(Serialize, Deserialize)]
pub struct LocomotionSnapshot {
    sim: BatchSnapshot,
    envs: Vec<LocoEnv>,
}

/// The locomotion MDP (§3.2): observations of [`ObsLayout::locomotion`], privileged
/// observations of [`ObsLayout::privileged`], 12 actions, Table 2's rewards.
pub struct LocomotionTask {
    sim: BatchSim,
    envs: Vec<LocoEnv>,
    cfg: TaskConfig,
    layout: ObsLayout,
    privileged: ObsLayout,
    rewards: RewardSet,
    kinematics: [LegKinematics; NUM_LEGS],
    /// Soft joint limits of each leg, for the scripted leg.
    soft_limits: [[[f32; 2]; 3]; NUM_LEGS],
    /// What the curriculum sets now (the scripted leg's reach, the shaping scale).
    schedule: Schedule,
    q_init: [f32; NUM_JOINTS],
    targets: Vec<[f32; NUM_JOINTS]>,
    out: StepOutput,
}

impl LocomotionTask {
    /// Builds `num_envs` envs, stepped as [`BatchSim::new`] says for `threads`.
    pub fn new(
        model: Arc<RobotModel>,
        cfg: TaskConfig,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
    ) -> Result<Self, TaskError> {
        let terms = rewards::locomotion_terms(cfg.balance);
        let (rewards, kinematics, sim) = build(
            model,
            &cfg,
            terms,
            &cfg.locomotion_rewards,
            cfg.locomotion_combine(),
            "locomotion_rewards.weights",
            num_envs,
            seed,
            threads,
        )?;
        let envs = (0..num_envs)
            .map(|i| LocoEnv {
                rng: EnvRng::seed_from_u64(env_seed(seed, i)),
                manipulation_leg: None,
                legs: [true; NUM_LEGS],
                command: [0.0; 3],
                command_timer: 0.0,
                command_from: [0.0; 3],
                command_target: [0.0; 3],
                scripted: None,
                history: History::new(sim.state(i)),
                fixed: None,
                zero_share: 1.0,
                switch_in: 0.0,
            })
            .collect();
        let n_terms = rewards.len();
        let soft_limits = std::array::from_fn(|l| kinematics[l].soft_limits(cfg.sim.soft_joint_limit));
        let mut task = Self {
            sim,
            envs,
            layout: ObsLayout::locomotion(),
            privileged: ObsLayout::privileged(cfg.privileged_base_velocity),
            rewards,
            kinematics,
            soft_limits,
            schedule: Schedule::FULL,
            q_init: default_joint_pose(),
            targets: vec![default_joint_pose(); num_envs],
            out: StepOutput::new(num_envs, n_terms),
            cfg,
        };
        let Self { sim, envs, cfg, kinematics, soft_limits, .. } = &mut task;
        for (i, e) in envs.iter_mut().enumerate() {
            randomize_episode_clock(sim, i, cfg, &mut e.rng);
            begin_loco_episode(e, sim.state(i), cfg, kinematics, soft_limits, Schedule::FULL);
        }
        Ok(task)
    }

    /// Sets the stage's training progress (iterations done / total, in [0, 1]): the
    /// curriculum's schedule follows it. A new task starts at [`Schedule::FULL`], as eval and
    /// the adaptation stage use it.
    pub fn set_progress(&mut self, progress: f32) -> Schedule {
        self.schedule = self.cfg.curriculum.at(progress);
        self.schedule
    }

    /// The same envs with every episode begun anew under the curriculum at `progress`: envs
    /// rebuilt mid-stage (a resume from a checkpoint without env state) start where the stage
    /// is, not at [`Schedule::FULL`] (which would put the four-legs-first phase's envs on three legs).
    pub fn restarted_at(mut self, progress: f32) -> Self {
        let schedule = self.set_progress(progress);
        let Self { sim, envs, cfg, kinematics, soft_limits, .. } = &mut self;
        for (i, e) in envs.iter_mut().enumerate() {
            begin_loco_episode(e, sim.state(i), cfg, kinematics, soft_limits, schedule);
        }
        self
    }

    /// A copy of every env's state (see [`LocomotionSnapshot`]).
    pub fn snapshot(&self) -> LocomotionSnapshot {
        LocomotionSnapshot { sim: self.sim.snapshot(), envs: self.envs.clone() }
    }

    /// Puts every env back in the state of `snapshot`, taken from a task built alike (same
    /// model, config and number of envs).
    pub fn restore(&mut self, snapshot: LocomotionSnapshot) -> Result<(), TaskError> {
        if snapshot.envs.len() != self.envs.len() {
            let (saved, built) = (snapshot.envs.len(), self.envs.len());
            return Err(TaskError::Config(format!("cannot restore {saved} saved envs into {built}")));
        }
        self.sim.restore(snapshot.sim)?;
        self.envs = snapshot.envs;
        Ok(())
    }

    /// Fixes env `i`'s episodes, from a new one begun now: the manipulation leg `leg` (None:
    /// four legs) and, with `zero_command`, a base command of zero throughout (eval).
    pub fn fix_episodes(&mut self, i: usize, leg: Option<usize>, zero_command: bool) {
        self.envs[i].fixed = Some((leg, zero_command));
        let Self { sim, envs, cfg, kinematics, soft_limits, schedule, .. } = self;
        begin_loco_episode(&mut envs[i], sim.state(i), cfg, kinematics, soft_limits, *schedule);
    }

    /// Env `i`'s base command c = (v_x, v_y, θ̇_yaw), base frame.
    pub fn command(&self, i: usize) -> [f32; 3] {
        self.envs[i].command
    }

    /// The curriculum's schedule in force.
    pub fn schedule(&self) -> Schedule {
        self.schedule
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// The privileged observation layout.
    pub fn privileged_layout(&self) -> &ObsLayout {
        &self.privileged
    }

    /// Reward term names, in the order of [`StepOutput::terms`].
    pub fn term_names(&self) -> Vec<&'static str> {
        self.rewards.names().collect()
    }

    /// The simulator underneath (read-only).
    pub fn sim(&self) -> &BatchSim {
        &self.sim
    }

    /// Leg states ℓ of env `i`.
    pub fn leg_states(&self, i: usize) -> LegStates {
        self.envs[i].legs
    }

    /// Per-env action masks (1 for the locomotion legs' joints), env-major `num_envs × 12`.
    pub fn action_masks(&self, out: &mut [f32]) {
        write_joint_masks(self.envs.iter().map(|e| &e.legs), out);
    }

    /// Writes every env's observation (`num_envs × layout.size()`) and privileged observation.
    pub fn observe(&mut self, obs: &mut [f32], privileged: &mut [f32]) {
        let (n, d, p) = (self.envs.len(), self.layout.size(), self.privileged.size());
        assert_eq!(obs.len(), n * d, "observation buffer");
        assert_eq!(privileged.len(), n * p, "privileged buffer");
        let Self { sim, envs, layout, privileged: priv_layout, cfg, q_init, .. } = self;
        let sim = &*sim;
        sim.install(|| {
            envs.par_iter_mut().zip(obs.par_chunks_mut(d)).zip(privileged.par_chunks_mut(p)).enumerate().for_each(
                |(i, ((e, o), po))| {
                    let s = sim.state(i);
                    let mut w = ObsWriter::new(layout, o, cfg.obs_noise);
                    write_proprioception(&mut w, s, q_init, &mut e.rng);
                    let mut none = || 0.0;
                    w.put("leg_state", &leg_state_values(&e.legs), &mut none);
                    w.put("base_command", &e.command, &mut none);
                    w.put("last_action", &e.history.actions[0], &mut none);
                    w.finish();
                    let (world, r) = sim.world_of(i);
                    write_privileged(po, priv_layout, s, &e.legs, world.params(r).as_vector());
                },
            )
        });
    }

    /// Applies the locomotion actions (`num_envs × 12`), steps, scores and resets.
    pub fn step(&mut self, actions: &[f32]) -> &StepOutput {
        let n = self.envs.len();
        assert_eq!(actions.len(), n * NUM_JOINTS, "one 12-vector of actions per env");
        let Self { sim, envs, cfg, kinematics, soft_limits, schedule, q_init, targets, rewards, out, .. } = self;
        let (dt, reach_scale) = (cfg.policy_dt(), schedule.reach);
        // 1. Actions → targets (the manipulation leg follows its script).
        sim.install(|| {
            envs.par_iter_mut().zip(targets.par_iter_mut()).zip(actions.par_chunks(NUM_JOINTS)).for_each(
                |((e, t), a)| {
                    let masked = select_locomotion_action(a, &e.legs);
                    e.history.push_action(masked);
                    let manip = match (e.manipulation_leg, e.scripted.as_mut()) {
                        (Some(l), Some(script)) => {
                            let leg = ScriptedLegModel { kin: &kinematics[l], limits: soft_limits[l] };
                            Some((l, script.step(dt, &leg, &cfg.scripted_leg, reach_scale, &mut e.rng)))
                        }
                        _ => None,
                    };
                    *t = compose_targets(a, &e.legs, cfg.action_scale, q_init, manip);
                },
            )
        });
        // 2. Physics.
        sim.step(targets);
        // 3. Rewards on the pre-reset state.
        score_envs(sim, envs, kinematics, rewards, schedule.shaping, cfg, out);
        // 4. Hand-overs of the manipulation leg, then resets.
        if cfg.scripted_leg.switch_seconds[1] > 0.0 {
            for (i, e) in envs.iter_mut().enumerate() {
                if !out.done[i] && e.switch_in > 0.0 {
                    e.switch_in -= dt;
                    if e.switch_in <= 0.0 {
                        hand_over_manipulation_leg(e, sim.state(i), cfg, kinematics, soft_limits);
                    }
                }
            }
        }
        if sim.reset_done() > 0 {
            for i in 0..n {
                if out.done[i] {
                    begin_loco_episode(&mut envs[i], sim.state(i), cfg, kinematics, soft_limits, *schedule);
                }
            }
        }
        out
    }
}

impl Scored<NUM_JOINTS> for LocoEnv {
    fn parts(
        &mut self,
        _: &RobotState,
        _: &[LegKinematics; NUM_LEGS],
    ) -> (&mut History<NUM_JOINTS>, [f32; 3], LegStates, Option<GoalInput>) {
        (&mut self.history, self.command, self.legs, None)
    }

    fn manipulation_foot_lifted(&self) -> bool {
        self.scripted.as_ref().is_some_and(ScriptedLeg::lifted)
    }

    fn after_step(&mut self, _: &RobotState, cfg: &TaskConfig, _: &[LegKinematics; NUM_LEGS], dt: f32) {
        self.command_timer += dt;
        if self.command_timer >= cfg.command_resample_seconds {
            draw_command(self, cfg, self.command);
        } else if cfg.command_ramp_seconds > 0.0 {
            let u = (self.command_timer / cfg.command_ramp_seconds).min(1.0);
            let (from, to) = (self.command_from, self.command_target);
            self.command = std::array::from_fn(|k| from[k] + (to[k] - from[k]) * u);
        }
    }
}

/// Draws env `e`'s next base command; with `command_ramp_seconds` > 0 the command in force
/// starts at `from` and reaches the new one after that many seconds (0: the paper's step
/// change; `experiments/stage1/command-ramp`).
fn draw_command(e: &mut LocoEnv, cfg: &TaskConfig, from: [f32; 3]) {
    e.command_target = loco_command(e, cfg);
    e.command_from = from;
    e.command_timer = 0.0;
    e.command = if cfg.command_ramp_seconds > 0.0 { from } else { e.command_target };
}

/// A command from the training ranges; zero with `commands.zero_probability` × `zero_share`.
fn sample_command(rng: &mut EnvRng, cfg: &TaskConfig, zero_share: f32) -> [f32; 3] {
    let c = &cfg.commands;
    // No extra draw at the paper's 0, so its random streams stay as they were.
    if c.zero_probability > 0.0 && rng.random::<f32>() < c.zero_probability * zero_share {
        return [0.0; 3];
    }
    let mut u = |r: [f32; 2]| if r[0] < r[1] { rng.random_range(r[0]..r[1]) } else { r[0] };
    [u(c.lin_vel_x), u(c.lin_vel_y), u(c.yaw_rate)]
}

/// A new base command: drawn from the training ranges, or zero where the episodes are fixed so.
fn loco_command(e: &mut LocoEnv, cfg: &TaskConfig) -> [f32; 3] {
    match e.fixed {
        Some((_, true)) => [0.0; 3],
        // An eval's moving episodes move.
        Some((_, false)) => sample_command(&mut e.rng, cfg, 0.0),
        None => sample_command(&mut e.rng, cfg, e.zero_share),
    }
}

fn begin_loco_episode(
    e: &mut LocoEnv,
    s: &RobotState,
    cfg: &TaskConfig,
    kin: &[LegKinematics; NUM_LEGS],
    soft_limits: &[[[f32; 2]; 3]; NUM_LEGS],
    schedule: Schedule,
) {
    e.manipulation_leg = match e.fixed {
        Some((leg, _)) => leg,
        None => sample_manipulation_leg(&mut e.rng, schedule.p_all_locomotion(cfg.p_all_locomotion)),
    };
    e.legs = leg_states(e.manipulation_leg);
    e.zero_share = schedule.zero_command;
    draw_command(e, cfg, [0.0; 3]);
    e.scripted = e.manipulation_leg.map(|l| scripted_leg(&mut e.rng, s, cfg, kin, soft_limits, l));
    e.switch_in = if e.manipulation_leg.is_some() { cfg.scripted_leg.next_switch(&mut e.rng) } else { 0.0 };
    e.history = History::new(s);
}

/// Leg `l`'s script, starting from where it stands.
fn scripted_leg(
    rng: &mut EnvRng,
    s: &RobotState,
    cfg: &TaskConfig,
    kin: &[LegKinematics; NUM_LEGS],
    soft_limits: &[[[f32; 2]; 3]; NUM_LEGS],
    l: usize,
) -> ScriptedLeg {
    let leg = ScriptedLegModel { kin: &kin[l], limits: soft_limits[l] };
    let q = [s.q[3 * l], s.q[3 * l + 1], s.q[3 * l + 2]];
    ScriptedLeg::new(q, s.foot_pos_base[l], &leg, &cfg.scripted_leg, rng)
}

/// `scripted_leg.switch_seconds`: the lifted leg goes back to the policy where it is, one of
/// the other three takes over the script (as stage 3's leg selection does mid-episode).
fn hand_over_manipulation_leg(
    e: &mut LocoEnv,
    s: &RobotState,
    cfg: &TaskConfig,
    kin: &[LegKinematics; NUM_LEGS],
    soft_limits: &[[[f32; 2]; 3]; NUM_LEGS],
) {
    let Some(old) = e.manipulation_leg else { return };
    let l = (old + e.rng.random_range(1..NUM_LEGS)) % NUM_LEGS;
    e.manipulation_leg = Some(l);
    e.legs = leg_states(e.manipulation_leg);
    e.scripted = Some(scripted_leg(&mut e.rng, s, cfg, kin, soft_limits, l));
    e.switch_in = cfg.scripted_leg.next_switch(&mut e.rng);
}

// ======================= Manipulation & base command =======================

/// One env of the manipulation task.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct ManipEnv {
    rng: EnvRng,
    /// Goal in the world frame (relative to the env's origin).
    goal_world: Vector3<f32>,
    goal_timer: f32,
    /// The goal was set by [`ManipulationTask::set_goal`]: never resampled.
    fixed_goal: bool,
    selector: LegSelector,
    manipulation_leg: usize,
    legs: LegStates,
    command: [f32; 3],
    /// Manipulation leg joint targets chosen by the last action.
    manip_target: [f32; 3],
    /// The locomotion policy's last action (masked), for its observation.
    loco_action: [f32; NUM_JOINTS],
    history: History<MANIPULATION_ACTIONS>,
    /// The manipulation foot's distance to the goal after the last step, m (`goal_progress`).
    goal_distance: f32,
}

/// Every env's state of a [`ManipulationTask`] (see [`LocomotionSnapshot`]).
#[derive(Serialize, Deserialize)]
pub struct ManipulationSnapshot {
    sim: BatchSnapshot,
    envs: Vec<ManipEnv>,
}

/// Number of actions of the manipulation & base-command policy: a_man (3) and a_cmd (3).
pub const MANIPULATION_ACTIONS: usize = 6;

/// The manipulation & base-command MDP (§3.3): observations of [`ObsLayout::manipulation`],
/// 6 actions (a_man, a_cmd), Table 3's rewards. The locomotion policy is the caller's: each
/// step is [`Self::command`] (apply a_mc, get the locomotion policy's observations) then
/// [`Self::step`] (apply the locomotion policy's actions).
pub struct ManipulationTask {
    sim: BatchSim,
    envs: Vec<ManipEnv>,
    cfg: TaskConfig,
    layout: ObsLayout,
    loco_layout: ObsLayout,
    rewards: RewardSet,
    kinematics: [LegKinematics; NUM_LEGS],
    q_init: [f32; NUM_JOINTS],
    targets: Vec<[f32; NUM_JOINTS]>,
    out: StepOutput,
    zero_base_command: bool,
}

impl ManipulationTask {
    /// Builds `num_envs` envs, each with a first goal, stepped as [`BatchSim::new`] says for `threads`.
    pub fn new(
        model: Arc<RobotModel>,
        cfg: TaskConfig,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
    ) -> Result<Self, TaskError> {
        let terms = rewards::manipulation_terms();
        let (rewards, kinematics, sim) = build(
            model,
            &cfg,
            terms,
            &cfg.manipulation_rewards,
            cfg.manipulation_combine(),
            "manipulation_rewards.weights",
            num_envs,
            seed,
            threads,
        )?;
        let envs = (0..num_envs)
            .map(|i| ManipEnv {
                rng: EnvRng::seed_from_u64(env_seed(seed, i) ^ 0x5555),
                goal_world: Vector3::zeros(),
                goal_timer: 0.0,
                fixed_goal: false,
                selector: LegSelector::new(cfg.leg_selection, cfg.leg_hysteresis),
                manipulation_leg: 0,
                legs: [true; NUM_LEGS],
                command: [0.0; 3],
                manip_target: [0.0; 3],
                loco_action: [0.0; NUM_JOINTS],
                history: History::new(sim.state(i)),
                goal_distance: 0.0,
            })
            .collect();
        let n_terms = rewards.len();
        let mut task = Self {
            sim,
            envs,
            layout: ObsLayout::manipulation(),
            loco_layout: ObsLayout::locomotion(),
            rewards,
            kinematics,
            q_init: default_joint_pose(),
            targets: vec![default_joint_pose(); num_envs],
            out: StepOutput::new(num_envs, n_terms),
            cfg,
            zero_base_command: false,
        };
        for i in 0..num_envs {
            randomize_episode_clock(&mut task.sim, i, &task.cfg, &mut task.envs[i].rng);
            let s = task.sim.state(i).clone();
            begin_manip_episode(&mut task.envs[i], &s, &task.cfg, &task.kinematics);
        }
        Ok(task)
    }

    /// A copy of every env's state (see [`ManipulationSnapshot`]).
    pub fn snapshot(&self) -> ManipulationSnapshot {
        ManipulationSnapshot { sim: self.sim.snapshot(), envs: self.envs.clone() }
    }

    /// Puts every env back in the state of `snapshot`, taken from a task built alike.
    pub fn restore(&mut self, snapshot: ManipulationSnapshot) -> Result<(), TaskError> {
        if snapshot.envs.len() != self.envs.len() {
            let (saved, built) = (snapshot.envs.len(), self.envs.len());
            return Err(TaskError::Config(format!("cannot restore {saved} saved envs into {built}")));
        }
        self.sim.restore(snapshot.sim)?;
        self.envs = snapshot.envs;
        Ok(())
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// Reward term names, in the order of [`StepOutput::terms`].
    pub fn term_names(&self) -> Vec<&'static str> {
        self.rewards.names().collect()
    }

    /// The simulator underneath (read-only).
    pub fn sim(&self) -> &BatchSim {
        &self.sim
    }

    /// The task settings.
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    /// Sets env `i`'s goal (world frame, relative to its origin); eval protocols use this.
    pub fn set_goal(&mut self, i: usize, goal: Vector3<f32>) {
        let e = &mut self.envs[i];
        e.goal_world = goal;
        e.fixed_goal = true;
        // A new goal picks its leg afresh; hysteresis only steadies the choice for one goal.
        e.selector.reset();
        let s = self.sim.state(i);
        update_leg(e, s, &self.kinematics);
        e.goal_distance = goal_distance(e, s);
    }

    /// Moves env `i`'s goal (world frame) without restarting the leg choice: a goal moving
    /// continuously keeps the hysteresis of the leg selector.
    pub fn move_goal(&mut self, i: usize, goal: Vector3<f32>) {
        let e = &mut self.envs[i];
        e.goal_world = goal;
        e.fixed_goal = true;
        let s = self.sim.state(i);
        update_leg(e, s, &self.kinematics);
        e.goal_distance = goal_distance(e, s);
    }

    /// With `on`, every env's base command is zero whatever a_cmd asks (§4.2: standing).
    pub fn set_zero_base_command(&mut self, on: bool) {
        self.zero_base_command = on;
    }

    /// Leg states ℓ of env `i`.
    pub fn leg_states(&self, i: usize) -> LegStates {
        self.envs[i].legs
    }

    /// The locomotion policy's action masks (1 for the locomotion legs' joints), `num_envs × 12`.
    pub fn locomotion_masks(&self, out: &mut [f32]) {
        write_joint_masks(self.envs.iter().map(|e| &e.legs), out);
    }

    /// Env `i`'s goal in the world frame (relative to its origin).
    pub fn goal_world(&self, i: usize) -> Vector3<f32> {
        self.envs[i].goal_world
    }

    /// Env `i`'s manipulation leg.
    pub fn manipulation_leg(&self, i: usize) -> usize {
        self.envs[i].manipulation_leg
    }

    /// Env `i`'s goal in its base frame G_B and the projected goal Ĝ_B.
    pub fn goal_base(&self, i: usize) -> (Vector3<f32>, Vector3<f32>) {
        goal_in_base(&self.envs[i], self.sim.state(i), &self.kinematics)
    }

    /// Writes every env's observation (`num_envs × layout.size()`).
    pub fn observe(&mut self, obs: &mut [f32]) {
        let d = self.layout.size();
        assert_eq!(obs.len(), self.envs.len() * d, "observation buffer");
        let Self { sim, envs, layout, cfg, q_init, kinematics, .. } = self;
        let sim = &*sim;
        sim.install(|| {
            envs.par_iter_mut().zip(obs.par_chunks_mut(d)).enumerate().for_each(|(i, (e, o))| {
                let s = sim.state(i);
                let (g, gp) = goal_in_base(e, s, kinematics);
                let mut w = ObsWriter::new(layout, o, cfg.obs_noise);
                write_proprioception(&mut w, s, q_init, &mut e.rng);
                let mut none = || 0.0;
                w.put("goal_base", g.as_slice(), &mut none);
                w.put("projected_goal_base", gp.as_slice(), &mut none);
                w.put("leg_state", &leg_state_values(&e.legs), &mut none);
                let foot = s.foot_pos_base[e.manipulation_leg];
                let mut u = || uniform_pm1(&mut e.rng);
                w.put("manipulation_foot_base", foot.as_slice(), &mut u);
                w.put("last_action", &e.history.actions[0], &mut none);
                w.finish();
            })
        });
    }

    /// Applies a_mc (`num_envs × 6`): the base command c for the locomotion policy and the
    /// manipulation leg's targets; writes the locomotion policy's observations (with c) into
    /// `loco_obs` (`num_envs × ObsLayout::locomotion().size()`).
    pub fn command(&mut self, a_mc: &[f32], loco_obs: &mut [f32]) {
        let (n, d) = (self.envs.len(), self.loco_layout.size());
        assert_eq!(a_mc.len(), n * MANIPULATION_ACTIONS, "one 6-vector of actions per env");
        assert_eq!(loco_obs.len(), n * d, "locomotion observation buffer");
        let Self { sim, envs, loco_layout, cfg, q_init, zero_base_command, .. } = self;
        let (sim, zero_base_command) = (&*sim, *zero_base_command);
        sim.install(|| {
            envs.par_iter_mut()
                .zip(a_mc.par_chunks(MANIPULATION_ACTIONS))
                .zip(loco_obs.par_chunks_mut(d))
                .enumerate()
                .for_each(|(i, ((e, a), o))| {
                    let s = sim.state(i);
                    let mut act = [0.0; MANIPULATION_ACTIONS];
                    act.copy_from_slice(a);
                    e.history.push_action(act);
                    e.command = if zero_base_command { [0.0; 3] } else { cfg.commands.command_from_action(&a[3..6]) };
                    let l = e.manipulation_leg;
                    let q_man = [s.q[3 * l], s.q[3 * l + 1], s.q[3 * l + 2]];
                    e.manip_target = manipulation_targets(&a[0..3], q_man, cfg.action_scale);
                    let mut w = ObsWriter::new(loco_layout, o, cfg.obs_noise);
                    write_proprioception(&mut w, s, q_init, &mut e.rng);
                    let mut none = || 0.0;
                    w.put("leg_state", &leg_state_values(&e.legs), &mut none);
                    w.put("base_command", &e.command, &mut none);
                    w.put("last_action", &e.loco_action, &mut none);
                    w.finish();
                })
        });
    }

    /// Applies the locomotion policy's actions (`num_envs × 12`) with the targets of the last
    /// [`Self::command`], steps, scores and resets.
    pub fn step(&mut self, a_loc: &[f32]) -> &StepOutput {
        let n = self.envs.len();
        assert_eq!(a_loc.len(), n * NUM_JOINTS, "one 12-vector of locomotion actions per env");
        let Self { sim, envs, cfg, kinematics, q_init, targets, rewards, out, .. } = self;
        for (i, e) in envs.iter_mut().enumerate() {
            let a = &a_loc[i * NUM_JOINTS..(i + 1) * NUM_JOINTS];
            e.loco_action = select_locomotion_action(a, &e.legs);
            targets[i] =
                compose_targets(a, &e.legs, cfg.action_scale, q_init, Some((e.manipulation_leg, e.manip_target)));
        }
        sim.step(targets);
        score_envs(sim, envs, kinematics, rewards, 1.0, cfg, out);
        if sim.reset_done() > 0 {
            for i in 0..n {
                if out.done[i] {
                    let s = sim.state(i).clone();
                    begin_manip_episode(&mut envs[i], &s, cfg, kinematics);
                }
            }
        }
        out
    }
}

impl Scored<MANIPULATION_ACTIONS> for ManipEnv {
    fn parts(
        &mut self,
        s: &RobotState,
        kin: &[LegKinematics; NUM_LEGS],
    ) -> (&mut History<MANIPULATION_ACTIONS>, [f32; 3], LegStates, Option<GoalInput>) {
        let (goal, projected) = goal_in_base(self, s, kin);
        let foot = s.foot_pos_base[self.manipulation_leg];
        let prev_distance = self.goal_distance;
        (&mut self.history, self.command, self.legs, Some(GoalInput { goal, projected, foot, prev_distance }))
    }

    fn after_step(&mut self, s: &RobotState, cfg: &TaskConfig, kin: &[LegKinematics; NUM_LEGS], dt: f32) {
        self.goal_timer += dt;
        if !self.fixed_goal && self.goal_timer >= cfg.goals.resample_seconds {
            self.goal_world = cfg.goals.sample(&mut self.rng, [s.base_position.x, s.base_position.y]);
            self.goal_timer = 0.0;
        }
        update_leg(self, s, kin);
        self.goal_distance = goal_distance(self, s);
    }
}

/// The manipulation foot's distance to the goal, m.
fn goal_distance(e: &ManipEnv, s: &RobotState) -> f32 {
    (s.foot_pos_world[e.manipulation_leg] - e.goal_world).norm()
}

fn goal_in_base(e: &ManipEnv, s: &RobotState, kin: &[LegKinematics; NUM_LEGS]) -> (Vector3<f32>, Vector3<f32>) {
    let g = s.base_orientation.inverse() * (e.goal_world - s.base_position);
    let k = &kin[e.manipulation_leg];
    let sphere = ReachSphere { center: k.hip_position(), radius: k.max_reach() };
    (g, sphere.projected_goal(g))
}

fn update_leg(e: &mut ManipEnv, s: &RobotState, kin: &[LegKinematics; NUM_LEGS]) {
    let g = s.base_orientation.inverse() * (e.goal_world - s.base_position);
    let hips: [Vector3<f32>; NUM_LEGS] = std::array::from_fn(|l| kin[l].hip_position());
    let leg = e.selector.select(&hips, g);
    if leg != e.manipulation_leg {
        e.manipulation_leg = leg;
        e.legs = leg_states(Some(leg));
        // The new manipulation leg holds where it is until the policy moves it.
        e.manip_target = [s.q[3 * leg], s.q[3 * leg + 1], s.q[3 * leg + 2]];
    }
}

fn begin_manip_episode(e: &mut ManipEnv, s: &RobotState, cfg: &TaskConfig, kin: &[LegKinematics; NUM_LEGS]) {
    e.selector.reset();
    if !e.fixed_goal {
        e.goal_world = cfg.goals.sample(&mut e.rng, [s.base_position.x, s.base_position.y]);
        e.goal_timer = 0.0;
    }
    e.loco_action = [0.0; NUM_JOINTS];
    e.manipulation_leg = usize::MAX;
    update_leg(e, s, kin);
    e.command = [0.0; 3];
    e.history = History::new(s);
    e.goal_distance = goal_distance(e, s);
}

/// The CoF's xy in the world frame (for eval and logs).
pub fn centroid_of_locomotion_feet(s: &RobotState, legs: &LegStates) -> Option<Vector2<f32>> {
    crate::geometry::centroid_of_feet(&s.foot_pos_world, legs)
}
