//! Many envs stepped in parallel with rayon, each with its own world and random stream, so
//! the result is bit-identical whatever the thread count.

use std::sync::Arc;

use alam_robot::{NUM_JOINTS, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rayon::prelude::*;

use crate::config::SimConfig;
use crate::state::RobotState;
use crate::world::{DomainParams, Go1World, uniform};

/// How the last policy step ended for one env.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Outcome {
    /// The episode goes on.
    #[default]
    Running,
    /// The episode reached its time limit (PPO bootstraps the value here).
    TimeOut,
    /// The robot fell: trunk or thigh on the ground, or tilt beyond the limit.
    Fall,
    /// The physics produced a non-finite state; the env was rebuilt, nothing reached a policy.
    Fault,
}

impl Outcome {
    /// Whether the episode ended (and the env must be reset).
    pub fn is_done(self) -> bool {
        self != Outcome::Running
    }
}

/// One env of a batch: its world, last read-out, random stream and episode clock.
pub struct Env {
    /// The physics world.
    pub world: Go1World,
    /// State read-out after the last policy step (or reset).
    pub state: RobotState,
    /// This env's random stream (resets, randomisation; tasks may draw from it too).
    pub rng: StdRng,
    /// Policy steps since the episode began.
    pub step: u32,
    /// How the last step ended.
    pub outcome: Outcome,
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
    envs: Vec<Env>,
    model: Arc<RobotModel>,
    cfg: SimConfig,
    pool: rayon::ThreadPool,
    faults: u64,
}

/// The random stream of env `index` under `seed` (splitmix64 of both, so streams do not overlap).
fn env_rng(seed: u64, index: usize) -> StdRng {
    let mut z = seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    StdRng::seed_from_u64(z ^ (z >> 31))
}

impl BatchSim {
    /// Builds `num_envs` envs, each reset with its own draw; `threads` = None uses all cores.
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
        let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|source| SimError::Threads { threads, source })?;
        let envs = pool.install(|| {
            (0..num_envs)
                .into_par_iter()
                .map(|i| {
                    let mut env = Env {
                        world: Go1World::new(&model, &cfg),
                        state: RobotState::default(),
                        rng: env_rng(seed, i),
                        step: 0,
                        outcome: Outcome::Running,
                    };
                    reset_env(&mut env, &cfg);
                    env
                })
                .collect()
        });
        Ok(Self { envs, model, cfg, pool, faults: 0 })
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The settings in force.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The envs, for reading.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// The envs, for tasks that set targets or read states themselves.
    pub fn envs_mut(&mut self) -> &mut [Env] {
        &mut self.envs
    }

    /// The worker pool the batch steps on (tasks run their per-env work on it too).
    pub fn pool(&self) -> &rayon::ThreadPool {
        &self.pool
    }

    /// Env faults (non-finite physics) since the batch was built.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// One policy step for every env: sets PD targets, runs `decimation` physics steps, reads
    /// the state and decides each env's [`Outcome`]. Finished envs keep their final state until
    /// [`Self::reset_done`].
    pub fn step(&mut self, targets: &[[f32; NUM_JOINTS]]) {
        assert_eq!(targets.len(), self.envs.len(), "one target vector per env");
        let cfg = &self.cfg;
        let model = &self.model;
        self.pool.install(|| {
            self.envs.par_iter_mut().zip(targets.par_iter()).for_each(|(env, target)| {
                env.world.set_targets(target);
                step_env(env, cfg, model);
            })
        });
        self.faults += self.envs.iter().filter(|e| e.outcome == Outcome::Fault).count() as u64;
    }

    /// Resets, in place, every env whose episode ended; returns how many were reset.
    pub fn reset_done(&mut self) -> usize {
        let cfg = &self.cfg;
        self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .filter(|e| e.outcome.is_done())
                .map(|env| {
                    reset_env(env, cfg);
                    1
                })
                .sum()
        })
    }

    /// Resets every env (a new episode for all).
    pub fn reset_all(&mut self) {
        let cfg = &self.cfg;
        self.pool.install(|| self.envs.par_iter_mut().for_each(|env| reset_env(env, cfg)));
    }
}

/// Steps one env through one policy step and classifies the result.
pub fn step_env(env: &mut Env, cfg: &SimConfig, model: &RobotModel) {
    for _ in 0..cfg.decimation {
        env.world.step_physics();
    }
    env.world.read_state(&mut env.state);
    env.step += 1;
    env.outcome = classify(&env.state, env.step, cfg);
    if env.outcome == Outcome::Fault {
        // The world's state is garbage: rebuild it, keeping the random stream.
        let params = *env.world.params();
        env.world = Go1World::new(model, cfg);
        env.world.set_params(params);
        env.state = RobotState::default();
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

/// Starts a new episode: new domain parameters, a random pose near the default, at rest.
pub fn reset_env(env: &mut Env, cfg: &SimConfig) {
    let r = &cfg.reset;
    let params = DomainParams::sample(&cfg.randomization, &mut env.rng);
    let mut q = alam_robot::default_joint_pose();
    for qj in &mut q {
        *qj *= uniform(&mut env.rng, r.joint_scale[0], r.joint_scale[1]);
    }
    env.world.clamp_to_limits(&mut q);
    let yaw = uniform(&mut env.rng, -r.yaw, r.yaw);
    let x = uniform(&mut env.rng, -r.xy, r.xy);
    let y = uniform(&mut env.rng, -r.xy, r.xy);
    let z = env.world.standing_height(&q, r.drop_height);
    let base = Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw));
    env.world.set_params(params);
    env.world.set_pose(&base, &q);
    env.world.read_state(&mut env.state);
    // Contacts of the previous episode are stale after the teleport: report none.
    env.state.foot_contact = [false; 4];
    env.state.foot_force = [nalgebra::Vector3::zeros(); 4];
    env.state.center_of_pressure = None;
    env.state.body_contact = Default::default();
    env.step = 0;
    env.outcome = Outcome::Running;
}
