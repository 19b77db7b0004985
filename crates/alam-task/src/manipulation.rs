//! The manipulation & base-command MDP (§3.3, stage 3): the policy drives the manipulation leg
//! and commands a locomotion policy given by the caller; Table 3's rewards, goals and the
//! nearest-hip leg selection.

use std::sync::Arc;

use alam_robot::{LegKinematics, NUM_JOINTS, NUM_LEGS, RobotModel, leg_joints};
use alam_sim::{BatchSim, BatchSnapshot, EnvRng, RobotState};
use nalgebra::Vector3;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::actions::{compose_targets, manipulation_targets, select_locomotion_action};
use crate::config::TaskConfig;
use crate::geometry::{LegStates, ReachSphere};
use crate::goals::GoalMotion;
use crate::legs::{LegSelector, leg_states};
use crate::obs::{ObsLayout, ObsWriter, leg_state_values, uniform_pm1, write_proprioception};
use crate::rewards::{self, GoalInput};
use crate::task::{Core, EnvState, History, RewardSpec, Scored, StepOutput, TaskError, env_seed, score_envs};

/// One env's state in the manipulation task: its random stream, goal, leg selection and history.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct ManipulationEpisode {
    rng: EnvRng,
    /// Goal in the world frame (relative to the env's origin).
    goal_world: Vector3<f32>,
    goal_timer: f32,
    /// The goal was set by [`ManipulationTask::set_goal`]: never resampled.
    fixed_goal: bool,
    /// The goal is replaced once the foot touches it (`goals.touch_and_go`).
    #[serde(default)]
    touch_and_go: bool,
    /// The goal moves along this path (`goals.moving`); None: it stays where it was drawn.
    #[serde(default)]
    motion: Option<GoalMotion>,
    selector: LegSelector,
    manipulation_leg: usize,
    legs: LegStates,
    command: [f32; 3],
    /// Manipulation leg joint targets chosen by the last action.
    manip_target: [f32; 3],
    /// Seconds since the manipulation leg took its role (`manipulation_hold_seconds`).
    #[serde(default)]
    role_seconds: f32,
    /// The manipulation leg on its way back to its stance before another takes the role
    /// (`manipulation_return_seconds`).
    #[serde(default)]
    returning: Option<Return>,
    /// The locomotion policy's last action (masked), for its observation.
    loco_action: [f32; NUM_JOINTS],
    history: History<MANIPULATION_ACTIONS>,
    /// The manipulation foot's distance to the goal after the last step, m (`goal_progress`).
    goal_distance: f32,
}

/// A leg that lost the manipulation role going back to its stance (`manipulation_return_seconds`).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
struct Return {
    /// The leg's joint targets when it started back.
    from: [f32; 3],
    /// Seconds since it started back.
    seconds: f32,
}

/// Every env's state of a [`ManipulationTask`] (see [`LocomotionSnapshot`]).
#[derive(Serialize, Deserialize)]
pub struct ManipulationSnapshot {
    sim: BatchSnapshot,
    envs: Vec<ManipulationEpisode>,
}

/// Number of actions of the manipulation & base-command policy: a_man (3) and a_cmd (3).
pub const MANIPULATION_ACTIONS: usize = 6;

/// The manipulation & base-command MDP (§3.3): observations of [`ObsLayout::manipulation`],
/// 6 actions (a_man, a_cmd), Table 3's rewards. The locomotion policy is the caller's: each
/// step is [`Self::command`] (apply a_mc, get the locomotion policy's observations) then
/// [`Self::step`] (apply the locomotion policy's actions).
pub struct ManipulationTask {
    core: Core<ManipulationEpisode>,
    layout: ObsLayout,
    loco_layout: ObsLayout,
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
        let spec = RewardSpec {
            terms: rewards::manipulation_terms(),
            weights: &cfg.manipulation_rewards,
            combine: cfg.manipulation_combine(),
            key: "manipulation_rewards.weights",
        };
        let selector = LegSelector::new(cfg.leg_selection, cfg.leg_hysteresis);
        let mut core = Core::new(model, cfg.clone(), spec, num_envs, seed, threads, |i, s| ManipulationEpisode {
            rng: EnvRng::seed_from_u64(env_seed(seed, i) ^ 0x5555),
            goal_world: Vector3::zeros(),
            goal_timer: 0.0,
            fixed_goal: false,
            touch_and_go: false,
            motion: None,
            selector: selector.clone(),
            manipulation_leg: 0,
            legs: [true; NUM_LEGS],
            command: [0.0; 3],
            manip_target: [0.0; 3],
            role_seconds: 0.0,
            returning: None,
            loco_action: [0.0; NUM_JOINTS],
            history: History::new(s),
            goal_distance: 0.0,
        })?;
        let Core { sim, envs, cfg, kinematics, .. } = &mut core;
        for (i, e) in envs.iter_mut().enumerate() {
            begin_manip_episode(e, sim.state(i), cfg, kinematics);
        }
        let (layout, loco_layout) = (ObsLayout::manipulation(), ObsLayout::locomotion());
        Ok(Self { core, layout, loco_layout, zero_base_command: false })
    }

    /// A copy of every env's state (see [`ManipulationSnapshot`]).
    pub fn snapshot(&self) -> ManipulationSnapshot {
        let (sim, envs) = self.core.snapshot();
        ManipulationSnapshot { sim, envs }
    }

    /// Puts every env back in the state of `snapshot`, taken from a task built alike.
    pub fn restore(&mut self, snapshot: ManipulationSnapshot) -> Result<(), TaskError> {
        self.core.restore(snapshot.sim, snapshot.envs)
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.core.envs.len()
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// Reward term names, in the order of [`StepOutput::terms`].
    pub fn term_names(&self) -> Vec<&'static str> {
        self.core.term_names()
    }

    /// The simulator underneath (read-only).
    pub fn sim(&self) -> &BatchSim {
        &self.core.sim
    }

    /// The task settings.
    pub fn config(&self) -> &TaskConfig {
        &self.core.cfg
    }

    /// Sets env `i`'s goal (world frame, relative to its origin); eval protocols use this.
    pub fn set_goal(&mut self, i: usize, goal: Vector3<f32>) {
        let Core { sim, envs, kinematics, cfg, .. } = &mut self.core;
        let (e, s) = (&mut envs[i], sim.state(i));
        e.goal_world = goal;
        e.fixed_goal = true;
        e.motion = None;
        // A new goal picks its leg afresh; hysteresis only steadies the choice for one goal.
        e.selector.reset();
        update_leg(e, s, kinematics, cfg, 0.0);
        e.goal_distance = goal_distance(e, s);
    }

    /// Moves env `i`'s goal (world frame) without restarting the leg choice: a goal moving
    /// continuously keeps the hysteresis of the leg selector.
    pub fn move_goal(&mut self, i: usize, goal: Vector3<f32>) {
        let Core { sim, envs, kinematics, cfg, .. } = &mut self.core;
        let (e, s) = (&mut envs[i], sim.state(i));
        e.goal_world = goal;
        e.fixed_goal = true;
        e.motion = None;
        update_leg(e, s, kinematics, cfg, 0.0);
        e.goal_distance = goal_distance(e, s);
    }

    /// With `on`, every env's base command is zero whatever a_cmd asks (§4.2: standing).
    pub fn set_zero_base_command(&mut self, on: bool) {
        self.zero_base_command = on;
    }

    /// Leg states ℓ of env `i`.
    pub fn leg_states(&self, i: usize) -> LegStates {
        self.core.envs[i].legs
    }

    /// The locomotion policy's action masks (1 for the locomotion legs' joints), `num_envs × 12`.
    pub fn locomotion_masks(&self, out: &mut [f32]) {
        self.core.joint_masks(out);
    }

    /// Env `i`'s goal in the world frame (relative to its origin).
    pub fn goal_world(&self, i: usize) -> Vector3<f32> {
        self.core.envs[i].goal_world
    }

    /// Env `i`'s base command c in force (what a_cmd asked, or zero while
    /// [`Self::set_zero_base_command`] holds or a `goals.moving_stand` goal lasts), base frame.
    pub fn base_command(&self, i: usize) -> [f32; 3] {
        self.core.envs[i].command
    }

    /// Env `i`'s manipulation leg.
    pub fn manipulation_leg(&self, i: usize) -> usize {
        self.core.envs[i].manipulation_leg
    }

    /// Env `i`'s goal in its base frame G_B and the projected goal Ĝ_B.
    pub fn goal_base(&self, i: usize) -> (Vector3<f32>, Vector3<f32>) {
        let c = &self.core;
        goal_in_base(&c.envs[i], c.sim.state(i), &c.kinematics, c.cfg.reach_sphere_fraction)
    }

    /// Writes every env's observation (`num_envs × layout.size()`).
    pub fn observe(&mut self, obs: &mut [f32]) {
        let d = self.layout.size();
        assert_eq!(obs.len(), self.num_envs() * d, "observation buffer");
        let Self { core: Core { sim, envs, cfg, q_init, kinematics, .. }, layout, .. } = self;
        let sim = &*sim;
        sim.install(|| {
            envs.par_iter_mut().zip(obs.par_chunks_mut(d)).enumerate().for_each(|(i, (e, o))| {
                let s = sim.state(i);
                let (g, gp) = goal_in_base(e, s, kinematics, cfg.reach_sphere_fraction);
                let mut w = ObsWriter::new(layout, o, cfg.obs_noise);
                write_proprioception(&mut w, s, q_init, &mut e.rng);
                let mut none = || 0.0;
                let g = observed_goal(g, cfg.observed_goal_max_distance);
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
        let (n, d) = (self.num_envs(), self.loco_layout.size());
        assert_eq!(a_mc.len(), n * MANIPULATION_ACTIONS, "one 6-vector of actions per env");
        assert_eq!(loco_obs.len(), n * d, "locomotion observation buffer");
        let Self { core: Core { sim, envs, cfg, q_init, .. }, loco_layout, zero_base_command, .. } = self;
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
                    let stand = e.motion.is_some_and(|m| m.stand);
                    let asked = if zero_base_command || stand {
                        [0.0; 3]
                    } else {
                        cfg.commands.command_from_action(&a[3..6], cfg.manipulation_command_limit)
                    };
                    e.command = cfg.commands.slew(e.command, asked, cfg.command_slew_seconds, cfg.policy_dt());
                    let l = e.manipulation_leg;
                    let q_man = leg_joints(&s.q, l);
                    if let Some(r) = &e.returning {
                        // On its way back to its stance: a_man no longer moves it.
                        let stance = leg_joints(q_init, l);
                        let u = smoothstep(r.seconds / cfg.manipulation_return_seconds);
                        e.manip_target = std::array::from_fn(|k| r.from[k] + (stance[k] - r.from[k]) * u);
                    } else if e.role_seconds >= cfg.manipulation_hold_seconds {
                        // Until its stance hold is over the leg stays where it took the role.
                        e.manip_target = manipulation_targets(&a[0..3], q_man, cfg.action_scale);
                    }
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
        let n = self.num_envs();
        assert_eq!(a_loc.len(), n * NUM_JOINTS, "one 12-vector of locomotion actions per env");
        let Core { sim, envs, cfg, rewards, kinematics, q_init, targets, out } = &mut self.core;
        for (i, e) in envs.iter_mut().enumerate() {
            let a = &a_loc[i * NUM_JOINTS..(i + 1) * NUM_JOINTS];
            e.loco_action = select_locomotion_action(a, &e.legs);
            e.role_seconds += cfg.policy_dt();
            targets[i] =
                compose_targets(a, &e.legs, cfg.action_scale, q_init, Some((e.manipulation_leg, e.manip_target)));
        }
        sim.step(targets);
        score_envs(sim, envs, kinematics, rewards, 1.0, cfg, out);
        if sim.reset_done() > 0 {
            for i in 0..n {
                if out.done[i] {
                    begin_manip_episode(&mut envs[i], sim.state(i), cfg, kinematics);
                }
            }
        }
        out
    }
}

impl EnvState for ManipulationEpisode {
    fn rng(&mut self) -> &mut EnvRng {
        &mut self.rng
    }

    fn legs(&self) -> &LegStates {
        &self.legs
    }
}

impl Scored<MANIPULATION_ACTIONS> for ManipulationEpisode {
    fn parts(
        &mut self,
        s: &RobotState,
        kin: &[LegKinematics; NUM_LEGS],
        cfg: &TaskConfig,
    ) -> (&mut History<MANIPULATION_ACTIONS>, [f32; 3], LegStates, Option<GoalInput>) {
        let (goal, projected) = goal_in_base(self, s, kin, cfg.reach_sphere_fraction);
        let foot = s.foot_pos_base[self.manipulation_leg];
        let prev_distance = self.goal_distance;
        (&mut self.history, self.command, self.legs, Some(GoalInput { goal, projected, foot, prev_distance }))
    }

    fn after_step(&mut self, s: &RobotState, cfg: &TaskConfig, kin: &[LegKinematics; NUM_LEGS], dt: f32) {
        self.goal_timer += dt;
        let touched = self.touch_and_go && goal_distance(self, s) < cfg.goals.touch_distance;
        if !self.fixed_goal && (self.goal_timer >= cfg.goals.resample_seconds || touched) {
            draw_goal(self, s, cfg);
        } else if let Some(m) = &self.motion {
            self.goal_world = m.at(self.goal_timer, cfg.goals.height);
        }
        update_leg(self, s, kin, cfg, dt);
        self.goal_distance = goal_distance(self, s);
    }
}

/// A training goal about the robot where it stands, its timer restarted.
fn draw_goal(e: &mut ManipulationEpisode, s: &RobotState, cfg: &TaskConfig) {
    let base_xy = [s.base_position.x, s.base_position.y];
    e.motion = cfg.goals.draw_motion(&mut e.rng, base_xy);
    match &e.motion {
        Some(m) => {
            e.goal_world = m.at(0.0, cfg.goals.height);
            e.touch_and_go = false;
        }
        None => {
            e.goal_world = cfg.goals.sample(&mut e.rng, base_xy);
            e.touch_and_go = cfg.goals.draw_touch_and_go(&mut e.rng);
        }
    }
    e.goal_timer = 0.0;
}

/// The manipulation foot's distance to the goal, m.
fn goal_distance(e: &ManipulationEpisode, s: &RobotState) -> f32 {
    (s.foot_pos_world[e.manipulation_leg] - e.goal_world).norm()
}

fn goal_in_base(
    e: &ManipulationEpisode,
    s: &RobotState,
    kin: &[LegKinematics; NUM_LEGS],
    reach_sphere_fraction: f32,
) -> (Vector3<f32>, Vector3<f32>) {
    let g = s.base_orientation.inverse() * (e.goal_world - s.base_position);
    (g, ReachSphere::of_leg(&kin[e.manipulation_leg], reach_sphere_fraction).projected_goal(g))
}

/// G_B as the policy observes it: its horizontal part capped at `max_distance` m (0: as it is).
pub fn observed_goal(g: Vector3<f32>, max_distance: f32) -> Vector3<f32> {
    let horizontal = g.xy().norm();
    if max_distance <= 0.0 || horizontal <= max_distance {
        return g;
    }
    let k = max_distance / horizontal;
    Vector3::new(g.x * k, g.y * k, g.z)
}

/// Nearest-hip leg selection after a step of `dt` s; with `manipulation_return_seconds` > 0 a
/// leg that a_man has moved first goes back to its stance when it loses the role (see [`Return`]).
fn update_leg(e: &mut ManipulationEpisode, s: &RobotState, kin: &[LegKinematics; NUM_LEGS], cfg: &TaskConfig, dt: f32) {
    let return_seconds = cfg.manipulation_return_seconds;
    let g = s.base_orientation.inverse() * (e.goal_world - s.base_position);
    let hips: [Vector3<f32>; NUM_LEGS] = std::array::from_fn(|l| kin[l].hip_position());
    let leg = e.selector.select(&hips, g);
    match &mut e.returning {
        // The goal came back to this leg's side before it stood: it keeps the role.
        Some(_) if leg == e.manipulation_leg => e.returning = None,
        Some(r) => {
            r.seconds += dt;
            if r.seconds >= return_seconds {
                take_role(e, s, leg);
            }
        }
        None if leg == e.manipulation_leg => {}
        // A leg still in its stance hold (or an episode's first leg) hands the role on at once.
        None if return_seconds > 0.0
            && e.manipulation_leg < NUM_LEGS
            && e.role_seconds > cfg.manipulation_hold_seconds =>
        {
            e.returning = Some(Return { from: e.manip_target, seconds: 0.0 });
        }
        None => take_role(e, s, leg),
    }
}

/// Leg `leg` becomes the manipulation leg; it holds where it is until the policy moves it.
fn take_role(e: &mut ManipulationEpisode, s: &RobotState, leg: usize) {
    e.manipulation_leg = leg;
    e.legs = leg_states(Some(leg));
    e.role_seconds = 0.0;
    e.returning = None;
    e.manip_target = leg_joints(&s.q, leg);
}

/// 3u² − 2u³ on [0, 1]: a path that starts and ends at rest.
fn smoothstep(u: f32) -> f32 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

fn begin_manip_episode(e: &mut ManipulationEpisode, s: &RobotState, cfg: &TaskConfig, kin: &[LegKinematics; NUM_LEGS]) {
    e.selector.reset();
    if !e.fixed_goal {
        draw_goal(e, s, cfg);
    }
    e.loco_action = [0.0; NUM_JOINTS];
    e.manipulation_leg = usize::MAX;
    e.returning = None;
    update_leg(e, s, kin, cfg, 0.0);
    e.command = [0.0; 3];
    e.history = History::new(s);
    e.goal_distance = goal_distance(e, s);
}
