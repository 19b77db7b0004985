//! Many envs stepped in parallel with rayon. Each env has its own random stream and a fixed
//! seat in a fixed world, so the result is bit-identical whatever the thread count.

use std::sync::Arc;

use alam_robot::{NUM_JOINTS, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::SimConfig;
use crate::snapshot::EnvRng;
use crate::state::RobotState;
use crate::world::{DomainParams, Go1World, NUM_BODIES, WorldSnapshot, uniform};

/// How the last policy step ended for one env.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Outcome {
    /// The episode goes on.
    #[default]
    Running,
    /// The episode reached its time limit (PPO bootstraps the value here).
    TimeOut,
    /// The robot fell: trunk or thigh on the ground, or tilt beyond the limit.
    Fall,
    /// The physics produced a non-finite state; the env is reset, nothing reached a policy.
    Fault,
}

impl Outcome {
    /// Whether the episode ended (and the env must be reset).
    pub fn is_done(self) -> bool {
        self != Outcome::Running
    }
}

/// One env's random stream and episode clock (its state read-out is [`BatchSim::state`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Env {
    /// This env's random stream (resets, randomisation; tasks may draw from it too).
    pub rng: EnvRng,
    /// Policy steps since the episode began.
    pub step: u32,
    /// How the last step ended.
    pub outcome: Outcome,
}

/// A world and the envs seated in it.
struct Group {
    world: Go1World,
    /// Read-out after the last policy step (or reset), one per robot.
    states: Vec<RobotState>,
    envs: Vec<Env>,
}

/// A whole batch's state (see [`BatchSim::snapshot`]).
#[derive(Serialize, Deserialize)]
pub struct BatchSnapshot {
    groups: Vec<GroupSnapshot>,
    faults: u64,
}

#[derive(Serialize, Deserialize)]
struct GroupSnapshot {
    world: WorldSnapshot,
    states: Vec<RobotState>,
    envs: Vec<Env>,
}

/// Errors building a batch.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The configuration is out of range.
    #[error("invalid config: {0}")]
    Config(String),
    /// The thread pool could not be built.
    #[error("cannot start {threads} worker threads: {source}")]
    Threads {
        /// Requested thread count.
        threads: usize,
        /// The underlying error.
        source: rayon::ThreadPoolBuildError,
    },
}

/// A batch of independent Go1 envs.
pub struct BatchSim {
    groups: Vec<Group>,
    cfg: SimConfig,
    num_envs: usize,
    /// Its own pool, or None to run on the caller's (see [`BatchSim::install`]).
    pool: Option<rayon::ThreadPool>,
    faults: u64,
}

/// The random stream of env `index` under `seed` (splitmix64 of both, so streams do not overlap).
fn env_rng(seed: u64, index: usize) -> EnvRng {
    let mut z = seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    EnvRng::seed_from_u64(z ^ (z >> 31))
}

/// A rayon pool of `threads` workers (None: one per core).
pub fn worker_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, SimError> {
    let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|source| SimError::Threads { threads, source })
}

/// Runs `f` on `pool`, or on the caller's pool where there is none.
fn on_pool<R: Send>(pool: &Option<rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

impl BatchSim {
    /// Builds `num_envs` envs, each reset with its own draw; stepped on a pool of its own of
    /// `threads` workers, or with `threads` = None on the caller's rayon pool (the global one,
    /// all cores, unless called inside `ThreadPool::install`), so a trainer that runs its
    /// learner and its envs on one pool keeps one worker per core.
    pub fn new(
        model: Arc<RobotModel>,
        cfg: SimConfig,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
    ) -> Result<Self, SimError> {
        cfg.validate().map_err(SimError::Config)?;
        if num_envs == 0 {
            return Err(SimError::Config("the number of envs must be ≥ 1".into()));
        }
        let pool = threads.map(|n| worker_pool(Some(n))).transpose()?;
        let per = cfg.robots_per_world;
        let build = || {
            (0..num_envs.div_ceil(per))
                .into_par_iter()
                .map(|g| {
                    let first = g * per;
                    let n = per.min(num_envs - first);
                    let mut group = Group {
                        world: Go1World::new(&model, &cfg, n),
                        states: vec![RobotState::default(); n],
                        envs: (0..n)
                            .map(|r| Env { rng: env_rng(seed, first + r), step: 0, outcome: Outcome::Running })
                            .collect(),
                    };
                    group.reset(&cfg, |_| true);
                    group
                })
                .collect()
        };
        let groups = on_pool(&pool, build);
        Ok(Self { groups, cfg, num_envs, pool, faults: 0 })
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// The settings in force.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    fn seat(&self, i: usize) -> (usize, usize) {
        (i / self.cfg.robots_per_world, i % self.cfg.robots_per_world)
    }

    /// Env `i`.
    pub fn env(&self, i: usize) -> &Env {
        let (g, r) = self.seat(i);
        &self.groups[g].envs[r]
    }

    /// Sets env `i`'s episode clock (policy steps since its episode began), e.g. to start
    /// the envs at random points of their episodes (rsl_rl's `init_at_random_ep_len`).
    pub fn set_episode_step(&mut self, i: usize, step: u32) {
        let (g, r) = self.seat(i);
        self.groups[g].envs[r].step = step;
    }

    /// All envs in index order.
    pub fn envs(&self) -> impl Iterator<Item = &Env> {
        self.groups.iter().flat_map(|g| g.envs.iter())
    }

    /// Env `i`'s state read-out after the last step (or reset).
    pub fn state(&self, i: usize) -> &RobotState {
        let (g, r) = self.seat(i);
        &self.groups[g].states[r]
    }

    /// All state read-outs in env order.
    pub fn states(&self) -> impl Iterator<Item = &RobotState> {
        self.groups.iter().flat_map(|g| g.states.iter())
    }

    /// The world env `i` lives in and its robot index there.
    pub fn world_of(&self, i: usize) -> (&Go1World, usize) {
        let (g, r) = self.seat(i);
        (&self.groups[g].world, r)
    }

    /// Poses of env `i`'s bodies relative to its origin (see [`Go1World::body_poses`]).
    pub fn body_poses(&self, i: usize) -> [Isometry3<f32>; NUM_BODIES] {
        let (w, r) = self.world_of(i);
        w.body_poses(r)
    }

    /// Runs `f` on the pool the batch steps on (its own, or the caller's).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        on_pool(&self.pool, f)
    }

    /// Env faults (non-finite physics) since the batch was built.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// One policy step for every env: sets PD targets, runs `decimation` physics steps, reads
    /// the states and decides each env's [`Outcome`]. Finished envs keep their final state until
    /// [`Self::reset_done`].
    pub fn step(&mut self, targets: &[[f32; NUM_JOINTS]]) {
        assert_eq!(targets.len(), self.num_envs, "one target vector per env");
        let cfg = &self.cfg;
        let per = cfg.robots_per_world;
        on_pool(&self.pool, || {
            self.groups.par_iter_mut().zip(targets.par_chunks(per)).for_each(|(group, targets)| {
                for (r, t) in targets.iter().enumerate() {
                    group.world.set_targets(r, t);
                }
                group.step(cfg);
            })
        });
        self.faults += self.envs().filter(|e| e.outcome == Outcome::Fault).count() as u64;
    }

    /// Resets, in place, every env whose episode ended; returns how many were reset.
    pub fn reset_done(&mut self) -> usize {
        let cfg = &self.cfg;
        on_pool(&self.pool, || {
            self.groups.par_iter_mut().map(|group| group.reset(cfg, |env| env.outcome.is_done())).sum()
        })
    }

    /// A copy of every env's state: physics, controllers, read-outs, random streams, clocks.
    pub fn snapshot(&self) -> BatchSnapshot {
        let groups = self
            .groups
            .iter()
            .map(|g| GroupSnapshot { world: g.world.snapshot(), states: g.states.clone(), envs: g.envs.clone() })
            .collect();
        BatchSnapshot { groups, faults: self.faults }
    }

    /// Puts every env back in the state of `snapshot`, taken from a batch built alike (same
    /// model, config and number of envs): the batch goes on exactly as the snapshot's would have.
    pub fn restore(&mut self, snapshot: BatchSnapshot) -> Result<(), SimError> {
        let bad = |why: String| SimError::Config(format!("cannot restore the envs: {why}"));
        if snapshot.groups.len() != self.groups.len() {
            return Err(bad(format!("{} worlds saved, {} built", snapshot.groups.len(), self.groups.len())));
        }
        for (g, s) in self.groups.iter_mut().zip(snapshot.groups) {
            if s.envs.len() != g.envs.len() || s.states.len() != g.states.len() {
                return Err(bad(format!("{} envs in a saved world, {} built", s.envs.len(), g.envs.len())));
            }
            g.world.restore(s.world).map_err(bad)?;
            (g.states, g.envs) = (s.states, s.envs);
        }
        self.faults = snapshot.faults;
        Ok(())
    }

    /// Resets every env (a new episode for all).
    pub fn reset_all(&mut self) {
        let cfg = &self.cfg;
        on_pool(&self.pool, || {
            self.groups.par_iter_mut().for_each(|group| {
                group.reset(cfg, |_| true);
            })
        });
    }
}

impl Group {
    /// One policy step of every robot in the world; classifies each env.
    fn step(&mut self, cfg: &SimConfig) {
        for _ in 0..cfg.decimation {
            self.world.step_physics();
        }
        self.world.read_states(&mut self.states);
        for (r, env) in self.envs.iter_mut().enumerate() {
            env.step += 1;
            env.outcome = if self.world.faulted(r) { Outcome::Fault } else { classify(&self.states[r], env.step, cfg) };
        }
    }

    /// Resets the envs for which `pick` holds; returns how many.
    fn reset(&mut self, cfg: &SimConfig, pick: impl Fn(&Env) -> bool) -> usize {
        let mut n = 0;
        for r in 0..self.envs.len() {
            if pick(&self.envs[r]) {
                reset_env(&mut self.world, r, &mut self.envs[r], &mut self.states[r], cfg);
                n += 1;
            }
        }
        n
    }
}

/// Decides whether an episode goes on, timed out, fell or faulted.
pub fn classify(s: &RobotState, step: u32, cfg: &SimConfig) -> Outcome {
    if !s.is_finite() {
        return Outcome::Fault;
    }
    let (roll, pitch) = s.roll_pitch();
    let fell = roll.abs() > cfg.fall_tilt
        || pitch.abs() > cfg.fall_tilt
        || (cfg.fall_on_trunk_contact && s.body_contact.trunk)
        || (cfg.fall_on_thigh_contact && s.body_contact.thigh.iter().any(|&c| c));
    if fell {
        Outcome::Fall
    } else if step >= cfg.episode_steps() {
        Outcome::TimeOut
    } else {
        Outcome::Running
    }
}

/// Starts a new episode for robot `r` of `world`: new domain parameters, a random pose near
/// the default, at rest.
pub fn reset_env(world: &mut Go1World, r: usize, env: &mut Env, state: &mut RobotState, cfg: &SimConfig) {
    let rc = &cfg.reset;
    let params = DomainParams::sample(&cfg.randomization, &mut env.rng);
    let mut q = alam_robot::default_joint_pose();
    for qj in &mut q {
        *qj *= uniform(&mut env.rng, rc.joint_scale[0], rc.joint_scale[1]);
    }
    world.clamp_to_limits(&mut q);
    let yaw = uniform(&mut env.rng, -rc.yaw, rc.yaw);
    let x = uniform(&mut env.rng, -rc.xy, rc.xy);
    let y = uniform(&mut env.rng, -rc.xy, rc.xy);
    let z = world.standing_height(&q, rc.drop_height);
    let base = Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw));
    world.set_params(r, params);
    world.set_pose(r, &base, &q);
    // Contacts of the previous episode are stale after the teleport: the read-out reports none.
    world.read_state_without_contacts(r, state);
    env.step = 0;
    env.outcome = Outcome::Running;
}
