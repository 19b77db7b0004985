//! The locomotion MDP (§3.2, stages 1–2): the locomotion policy walks on the legs ℓ marks while
//! a scripted manipulation leg moves; Table 2's rewards, base commands held and resampled.

use std::sync::Arc;

use alam_robot::{LegKinematics, NUM_JOINTS, NUM_LEGS, RobotModel, leg_joints};
use alam_sim::{BatchSim, BatchSnapshot, EnvRng, RobotState};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::actions::{compose_targets, select_locomotion_action};
use crate::config::TaskConfig;
use crate::curriculum::Schedule;
use crate::geometry::LegStates;
use crate::legs::{leg_states, sample_manipulation_leg};
use crate::obs::{ObsLayout, ObsWriter, leg_state_values, write_privileged, write_proprioception};
use crate::rewards::{self, GoalInput};
use crate::scripted::{ScriptedLeg, ScriptedLegModel};
use crate::task::{Core, EnvState, History, RewardSpec, Scored, StepOutput, TaskError, env_seed, score_envs};

/// One env's state in the locomotion task: its random stream, episode (ℓ, command, script) and history.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct LocomotionEpisode {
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
    /// The curriculum's scale of the command ranges when the episode began (likewise).
    #[serde(default = "full_share")]
    speed_scale: f32,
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
    envs: Vec<LocomotionEpisode>,
}

/// The locomotion MDP (§3.2): observations of [`ObsLayout::locomotion`], privileged
/// observations of [`ObsLayout::privileged`], 12 actions, Table 2's rewards.
pub struct LocomotionTask {
    core: Core<LocomotionEpisode>,
    layout: ObsLayout,
    privileged: ObsLayout,
    /// Soft joint limits of each leg, for the scripted leg.
    soft_limits: [[[f32; 2]; 3]; NUM_LEGS],
    /// What the curriculum sets now (the scripted leg's reach, the shaping scale).
    schedule: Schedule,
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
        Self::begun_at(model, cfg, num_envs, seed, threads, Schedule::FULL)
    }

    /// [`Self::new`] with the first episodes begun under `schedule`.
    fn begun_at(
        model: Arc<RobotModel>,
        cfg: TaskConfig,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
        schedule: Schedule,
    ) -> Result<Self, TaskError> {
        let spec = RewardSpec {
            terms: rewards::locomotion_terms(cfg.balance),
            weights: &cfg.locomotion_rewards,
            combine: cfg.locomotion_combine(),
            key: "locomotion_rewards.weights",
        };
        let privileged = ObsLayout::privileged(cfg.privileged_base_velocity);
        let core = Core::new(model, cfg.clone(), spec, num_envs, seed, threads, |i, s| LocomotionEpisode {
            rng: EnvRng::seed_from_u64(env_seed(seed, i)),
            manipulation_leg: None,
            legs: [true; NUM_LEGS],
            command: [0.0; 3],
            command_timer: 0.0,
            command_from: [0.0; 3],
            command_target: [0.0; 3],
            scripted: None,
            history: History::new(s),
            fixed: None,
            zero_share: 1.0,
            speed_scale: 1.0,
            switch_in: 0.0,
        })?;
        let soft_limits = std::array::from_fn(|l| core.kinematics[l].soft_limits(core.cfg.sim.soft_joint_limit));
        let task = Self { core, layout: ObsLayout::locomotion(), privileged, soft_limits, schedule: Schedule::FULL };
        Ok(task.restarted_at_schedule(schedule))
    }

    /// Builds `num_envs` envs for training at `progress` of the stage (see [`Self::restarted_at`]).
    /// The episodes [`Self::new`] begins are replaced at once; here they draw no zero command,
    /// as no episode does while the curriculum holds the zero share at 0, so a key that is off
    /// in the curriculum does not shift the random streams of a run from scratch.
    pub fn for_training(
        model: Arc<RobotModel>,
        cfg: TaskConfig,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
        progress: f32,
    ) -> Result<Self, TaskError> {
        let placeholder = Schedule { zero_command: 0.0, ..Schedule::FULL };
        Ok(Self::begun_at(model, cfg, num_envs, seed, threads, placeholder)?.restarted_at(progress))
    }

    /// Sets the stage's training progress (iterations done / total, in [0, 1]): the
    /// curriculum's schedule follows it. A new task starts at [`Schedule::FULL`], as eval and
    /// the adaptation stage use it.
    pub fn set_progress(&mut self, progress: f32) -> Schedule {
        self.schedule = self.core.cfg.curriculum.at(progress);
        self.schedule
    }

    /// The same envs with every episode begun anew under the curriculum at `progress`: envs
    /// rebuilt mid-stage (a resume from a checkpoint without env state) start where the stage
    /// is, not at [`Schedule::FULL`] (which would put the four-legs-first phase's envs on three legs).
    pub fn restarted_at(mut self, progress: f32) -> Self {
        let schedule = self.set_progress(progress);
        self.restarted_at_schedule(schedule)
    }

    fn restarted_at_schedule(mut self, schedule: Schedule) -> Self {
        let Self { core: Core { sim, envs, cfg, kinematics, .. }, soft_limits, .. } = &mut self;
        let legs = LegModels { kinematics, soft_limits };
        for (i, e) in envs.iter_mut().enumerate() {
            begin_loco_episode(e, sim.state(i), cfg, &legs, schedule);
        }
        self
    }

    /// A copy of every env's state (see [`LocomotionSnapshot`]).
    pub fn snapshot(&self) -> LocomotionSnapshot {
        let (sim, envs) = self.core.snapshot();
        LocomotionSnapshot { sim, envs }
    }

    /// Puts every env back in the state of `snapshot`, taken from a task built alike (same
    /// model, config and number of envs).
    pub fn restore(&mut self, snapshot: LocomotionSnapshot) -> Result<(), TaskError> {
        self.core.restore(snapshot.sim, snapshot.envs)
    }

    /// Fixes env `i`'s episodes, from a new one begun now: the manipulation leg `leg` (None:
    /// four legs) and, with `zero_command`, a base command of zero throughout (eval).
    pub fn fix_episodes(&mut self, i: usize, leg: Option<usize>, zero_command: bool) {
        let Self { core: Core { sim, envs, cfg, kinematics, .. }, soft_limits, schedule, .. } = self;
        let legs = LegModels { kinematics, soft_limits };
        envs[i].fixed = Some((leg, zero_command));
        begin_loco_episode(&mut envs[i], sim.state(i), cfg, &legs, *schedule);
    }

    /// Env `i`'s base command c = (v_x, v_y, θ̇_yaw), base frame.
    pub fn command(&self, i: usize) -> [f32; 3] {
        self.core.envs[i].command
    }

    /// The curriculum's schedule in force.
    pub fn schedule(&self) -> Schedule {
        self.schedule
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.core.envs.len()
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
        self.core.term_names()
    }

    /// The simulator underneath (read-only).
    pub fn sim(&self) -> &BatchSim {
        &self.core.sim
    }

    /// Leg states ℓ of env `i`.
    pub fn leg_states(&self, i: usize) -> LegStates {
        self.core.envs[i].legs
    }

    /// Per-env action masks (1 for the locomotion legs' joints), env-major `num_envs × 12`.
    pub fn action_masks(&self, out: &mut [f32]) {
        self.core.joint_masks(out);
    }

    /// Writes every env's observation (`num_envs × layout.size()`) and privileged observation.
    pub fn observe(&mut self, obs: &mut [f32], privileged: &mut [f32]) {
        let (n, d, p) = (self.num_envs(), self.layout.size(), self.privileged.size());
        assert_eq!(obs.len(), n * d, "observation buffer");
        assert_eq!(privileged.len(), n * p, "privileged buffer");
        let Self { core: Core { sim, envs, cfg, q_init, .. }, layout, privileged: priv_layout, .. } = self;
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
        let n = self.num_envs();
        assert_eq!(actions.len(), n * NUM_JOINTS, "one 12-vector of actions per env");
        let Self {
            core: Core { sim, envs, cfg, rewards, kinematics, q_init, targets, out },
            soft_limits,
            schedule,
            ..
        } = self;
        let legs = LegModels { kinematics, soft_limits };
        let (dt, reach_scale) = (cfg.policy_dt(), schedule.reach);
        // 1. Actions → targets (the manipulation leg follows its script).
        sim.install(|| {
            envs.par_iter_mut().zip(targets.par_iter_mut()).zip(actions.par_chunks(NUM_JOINTS)).for_each(
                |((e, t), a)| {
                    let masked = select_locomotion_action(a, &e.legs);
                    e.history.push_action(masked);
                    let manip = match (e.manipulation_leg, e.scripted.as_mut()) {
                        (Some(l), Some(script)) => {
                            Some((l, script.step(dt, &legs.scripted(l), &cfg.scripted_leg, reach_scale, &mut e.rng)))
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
                        hand_over_manipulation_leg(e, sim.state(i), cfg, &legs);
                    }
                }
            }
        }
        if sim.reset_done() > 0 {
            for i in 0..n {
                if out.done[i] {
                    begin_loco_episode(&mut envs[i], sim.state(i), cfg, &legs, *schedule);
                }
            }
        }
        out
    }
}

impl EnvState for LocomotionEpisode {
    fn rng(&mut self) -> &mut EnvRng {
        &mut self.rng
    }

    fn legs(&self) -> &LegStates {
        &self.legs
    }
}

impl Scored<NUM_JOINTS> for LocomotionEpisode {
    fn parts(
        &mut self,
        _: &RobotState,
        _: &[LegKinematics; NUM_LEGS],
        _: &TaskConfig,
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
fn draw_command(e: &mut LocomotionEpisode, cfg: &TaskConfig, from: [f32; 3]) {
    e.command_target = loco_command(e, cfg);
    e.command_from = from;
    e.command_timer = 0.0;
    e.command = if cfg.command_ramp_seconds > 0.0 { from } else { e.command_target };
}

/// A command from the training ranges scaled by `speed_scale`; zero with
/// `commands.zero_probability` × `zero_share`.
fn sample_command(rng: &mut EnvRng, cfg: &TaskConfig, zero_share: f32, speed_scale: f32) -> [f32; 3] {
    let c = &cfg.commands;
    // No extra draw while the share in force is 0 (the paper's 0, or before the curriculum's
    // zero_command_ramp), so the random streams stay as they were until zeros are drawn.
    let p = c.zero_probability * zero_share;
    if p > 0.0 && rng.random::<f32>() < p {
        return [0.0; 3];
    }
    // Scaled after the draw: the same random streams whatever the scale.
    let mut u = |r: [f32; 2]| speed_scale * if r[0] < r[1] { rng.random_range(r[0]..r[1]) } else { r[0] };
    [u(c.lin_vel_x), u(c.lin_vel_y), u(c.yaw_rate)]
}

/// A new base command: drawn from the training ranges, or zero where the episodes are fixed so.
fn loco_command(e: &mut LocomotionEpisode, cfg: &TaskConfig) -> [f32; 3] {
    match e.fixed {
        Some((_, true)) => [0.0; 3],
        // An eval's moving episodes move.
        Some((_, false)) => sample_command(&mut e.rng, cfg, 0.0, 1.0),
        None => sample_command(&mut e.rng, cfg, e.zero_share, e.speed_scale),
    }
}

fn begin_loco_episode(
    e: &mut LocomotionEpisode,
    s: &RobotState,
    cfg: &TaskConfig,
    legs: &LegModels<'_>,
    schedule: Schedule,
) {
    e.manipulation_leg = match e.fixed {
        Some((leg, _)) => leg,
        None => sample_manipulation_leg(&mut e.rng, schedule.p_all_locomotion(cfg.p_all_locomotion)),
    };
    e.legs = leg_states(e.manipulation_leg);
    e.zero_share = schedule.zero_command;
    e.speed_scale = schedule.speed;
    draw_command(e, cfg, [0.0; 3]);
    e.scripted = e.manipulation_leg.map(|l| legs.script(l, s, cfg, &mut e.rng));
    e.switch_in = if e.manipulation_leg.is_some() && hands_over(&mut e.rng, cfg, schedule.hand_over) {
        cfg.scripted_leg.next_switch(&mut e.rng)
    } else {
        0.0
    };
    e.history = History::new(s);
}

/// Whether a three-leg episode hands its manipulation leg over (`scripted_leg.switch_seconds`),
/// `share` of them under the curriculum's `hand_over_ramp`; no draw where none or every one does,
/// so the random streams stay as they were without the ramp.
fn hands_over(rng: &mut EnvRng, cfg: &TaskConfig, share: f32) -> bool {
    cfg.scripted_leg.switch_seconds[1] > 0.0 && share > 0.0 && (share >= 1.0 || rng.random::<f32>() < share)
}

/// `scripted_leg.switch_seconds`: the lifted leg goes back to the policy where it is, one of
/// the other three takes over the script (as stage 3's leg selection does mid-episode).
fn hand_over_manipulation_leg(e: &mut LocomotionEpisode, s: &RobotState, cfg: &TaskConfig, legs: &LegModels<'_>) {
    let Some(old) = e.manipulation_leg else { return };
    let l = (old + e.rng.random_range(1..NUM_LEGS)) % NUM_LEGS;
    e.manipulation_leg = Some(l);
    e.legs = leg_states(e.manipulation_leg);
    e.scripted = Some(legs.script(l, s, cfg, &mut e.rng));
    e.switch_in = cfg.scripted_leg.next_switch(&mut e.rng);
}

/// What the scripted leg moves with: each leg's kinematics and soft joint limits.
struct LegModels<'a> {
    kinematics: &'a [LegKinematics; NUM_LEGS],
    soft_limits: &'a [[[f32; 2]; 3]; NUM_LEGS],
}

impl LegModels<'_> {
    /// Leg `l`'s model for its script.
    fn scripted(&self, l: usize) -> ScriptedLegModel<'_> {
        ScriptedLegModel { kin: &self.kinematics[l], limits: self.soft_limits[l] }
    }

    /// Leg `l`'s script, starting from where it stands.
    fn script(&self, l: usize, s: &RobotState, cfg: &TaskConfig, rng: &mut EnvRng) -> ScriptedLeg {
        let q = leg_joints(&s.q, l);
        ScriptedLeg::new(q, s.foot_pos_base[l], &self.scripted(l), &cfg.scripted_leg, rng)
    }
}
