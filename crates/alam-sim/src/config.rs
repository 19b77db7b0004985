//! Simulator settings: time step, PD gains, solver, resets, falls and domain randomisation.

use serde::{Deserialize, Serialize};

/// Physics and control settings of one env (paper §3.1.1, §4.1; legged_gym defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics time step, s.
    pub dt: f32,
    /// Physics steps per policy step (policy rate = 1 / (dt · decimation)).
    pub decimation: usize,
    /// PD position gain κP, N·m/rad.
    pub kp: f32,
    /// PD damping gain κD, N·m·s/rad.
    pub kd: f32,
    /// rapier solver iterations (substeps) per physics step: the main cost knob.
    pub solver_iterations: usize,
    /// Gauss–Seidel sweeps inside each solver iteration (cheaper than more iterations).
    pub pgs_iterations: usize,
    /// rapier's unbiased stabilisation sweeps per iteration. 0 (measured: 3–10 % faster, the
    /// same joint drift and contact forces on the stand and swing checks) skips that pass.
    pub stabilization_iterations: usize,
    /// Warm-start joint impulses across steps (fewer iterations for the same joint stiffness).
    pub warmstart_joints: bool,
    /// Robots (envs) sharing one rapier world, so the solver can batch their joints in SIMD
    /// lanes; they never touch. Env i's result depends on the seed, the config and this
    /// number, never on the thread count.
    pub robots_per_world: usize,
    /// Episode length, s; reaching it is a time-out, not a fall.
    pub episode_seconds: f32,
    /// A fall: |roll| or |pitch| beyond this, rad.
    pub fall_tilt: f32,
    /// A fall: the trunk touches the ground.
    pub fall_on_trunk_contact: bool,
    /// A fall: a thigh touches the ground.
    pub fall_on_thigh_contact: bool,
    /// Joints count as limit-violating beyond this fraction of their URDF range (legged_gym's soft limit).
    pub soft_joint_limit: f32,
    /// Reset pose randomisation.
    pub reset: ResetConfig,
    /// Per-episode domain randomisation (the privileged vector R).
    pub randomization: RandomizationConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 0.005,
            decimation: 4,
            kp: 28.0,
            kd: 0.7,
            solver_iterations: 2,
            pgs_iterations: 2,
            stabilization_iterations: 0,
            warmstart_joints: false,
            robots_per_world: 64,
            episode_seconds: 20.0,
            fall_tilt: 1.0,
            fall_on_trunk_contact: true,
            fall_on_thigh_contact: true,
            soft_joint_limit: 0.95,
            reset: ResetConfig::default(),
            randomization: RandomizationConfig::default(),
        }
    }
}

impl SimConfig {
    /// Settings with no randomisation at all: nominal parameters, default pose, zero yaw.
    pub fn nominal() -> Self {
        Self { reset: ResetConfig::none(), randomization: RandomizationConfig::none(), ..Self::default() }
    }

    /// Policy steps in one episode.
    pub fn episode_steps(&self) -> u32 {
        (self.episode_seconds / (self.dt * self.decimation as f32)).round() as u32
    }

    /// Checks every field; the error names the field and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("sim.{name} must be a number > 0, got {v}")) }
        };
        pos("dt", self.dt)?;
        pos("episode_seconds", self.episode_seconds)?;
        pos("fall_tilt", self.fall_tilt)?;
        if !(self.kp.is_finite() && self.kp >= 0.0) {
            return Err(format!("sim.kp must be ≥ 0, got {}", self.kp));
        }
        if !(self.kd.is_finite() && self.kd >= 0.0) {
            return Err(format!("sim.kd must be ≥ 0, got {}", self.kd));
        }
        if self.decimation == 0 {
            return Err("sim.decimation must be ≥ 1, got 0".into());
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(format!("sim.solver_iterations must be in 1..=64, got {}", self.solver_iterations));
        }
        if !(1..=16).contains(&self.pgs_iterations) {
            return Err(format!("sim.pgs_iterations must be in 1..=16, got {}", self.pgs_iterations));
        }
        if self.stabilization_iterations > 8 {
            return Err(format!(
                "sim.stabilization_iterations must be in 0..=8, got {}",
                self.stabilization_iterations
            ));
        }
        if !(1..=256).contains(&self.robots_per_world) {
            return Err(format!("sim.robots_per_world must be in 1..=256, got {}", self.robots_per_world));
        }
        if !(self.soft_joint_limit > 0.0 && self.soft_joint_limit <= 1.0) {
            return Err(format!("sim.soft_joint_limit must be in (0, 1], got {}", self.soft_joint_limit));
        }
        self.reset.validate()?;
        self.randomization.validate()
    }
}

/// How a reset pose is drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResetConfig {
    /// Joint angles are q_init scaled per joint by U(lo, hi) (legged_gym: 0.5..1.5), then clamped to limits.
    pub joint_scale: [f32; 2],
    /// Base yaw drawn from U(−yaw, yaw), rad.
    pub yaw: f32,
    /// Base xy offset drawn from U(−xy, xy) per axis, m.
    pub xy: f32,
    /// Clearance between the lowest foot and the ground at reset, m.
    pub drop_height: f32,
}

impl Default for ResetConfig {
    fn default() -> Self {
        Self { joint_scale: [0.5, 1.5], yaw: std::f32::consts::PI, xy: 0.0, drop_height: 0.005 }
    }
}

impl ResetConfig {
    /// The default pose exactly, facing +x.
    pub fn none() -> Self {
        Self { joint_scale: [1.0, 1.0], yaw: 0.0, xy: 0.0, drop_height: 0.0 }
    }

    fn validate(&self) -> Result<(), String> {
        range("sim.reset.joint_scale", self.joint_scale, 0.0, 3.0)?;
        for (k, v) in [("yaw", self.yaw), ("xy", self.xy), ("drop_height", self.drop_height)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("sim.reset.{k} must be a number ≥ 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Ranges of the 14 randomised parameters R (payload, friction, 12 motor strengths).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizationConfig {
    /// Extra trunk mass, kg.
    pub payload: [f32; 2],
    /// Foot–ground friction coefficient.
    pub friction: [f32; 2],
    /// Motor strength factor, per joint.
    pub motor_strength: [f32; 2],
}

impl Default for RandomizationConfig {
    fn default() -> Self {
        Self { payload: [-1.0, 2.0], friction: [0.5, 1.25], motor_strength: [0.9, 1.1] }
    }
}

impl RandomizationConfig {
    /// Nominal values only: no payload, friction 0.8, full strength.
    pub fn none() -> Self {
        Self { payload: [0.0, 0.0], friction: [NOMINAL_FRICTION, NOMINAL_FRICTION], motor_strength: [1.0, 1.0] }
    }

    fn validate(&self) -> Result<(), String> {
        range("sim.randomization.payload", self.payload, -3.0, 10.0)?;
        range("sim.randomization.friction", self.friction, 0.0, 5.0)?;
        range("sim.randomization.motor_strength", self.motor_strength, 0.0, 2.0)
    }
}

/// Friction coefficient used when friction is not randomised (REFERENCE.md §1).
pub const NOMINAL_FRICTION: f32 = 0.8;

fn range(name: &str, r: [f32; 2], min: f32, max: f32) -> Result<(), String> {
    if r.iter().all(|v| v.is_finite()) && r[0] <= r[1] && r[0] >= min && r[1] <= max {
        Ok(())
    } else {
        Err(format!("{name} must be [lo, hi] with {min} ≤ lo ≤ hi ≤ {max}, got [{}, {}]", r[0], r[1]))
    }
}
