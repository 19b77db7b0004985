//! The manipulation leg's motion while the locomotion policy trains (issue: the balance it
//! learns must hold while that leg moves): random goals inside the leg's reachability sphere,
//! reached along a smooth (minimum-jerk) path, turned into joint targets by analytic IK.

use alam_robot::LegKinematics;
use nalgebra::Vector3;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Timing and reach of the scripted leg.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScriptedLegConfig {
    /// Seconds to move to each new foot goal, drawn uniformly.
    pub move_seconds: [f32; 2],
    /// Goals are drawn within this fraction of the leg's reach.
    pub reach_fraction: f32,
    /// Lowest goal, in the base frame (keeps the foot off the ground), m.
    pub min_z: f32,
}

impl Default for ScriptedLegConfig {
    fn default() -> Self {
        Self { move_seconds: [0.8, 2.5], reach_fraction: 0.9, min_z: -0.2 }
    }
}

/// One env's scripted leg: moving from `from` to `to` (base frame) over `duration`.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedLeg {
    from: Vector3<f32>,
    to: Vector3<f32>,
    elapsed: f32,
    duration: f32,
}

impl ScriptedLeg {
    /// Starts at the foot's current position.
    pub fn new(foot: Vector3<f32>) -> Self {
        Self { from: foot, to: foot, elapsed: 0.0, duration: 0.0 }
    }

    /// Advances by `dt` and returns the leg's joint targets for the foot's path.
    pub fn step(&mut self, dt: f32, kin: &LegKinematics, cfg: &ScriptedLegConfig, rng: &mut impl Rng) -> [f32; 3] {
        self.elapsed += dt;
        if self.elapsed >= self.duration {
            self.from = self.to;
            self.to = random_foot_goal(kin, cfg, rng);
            self.elapsed = 0.0;
            let [lo, hi] = cfg.move_seconds;
            self.duration = if lo < hi { rng.random_range(lo..hi) } else { lo };
        }
        let s = (self.elapsed / self.duration.max(1e-6)).clamp(0.0, 1.0);
        let blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s); // minimum jerk
        kin.inverse_kinematics(self.from + (self.to - self.from) * blend)
    }
}

/// A foot goal (base frame) uniform in the leg's reach sphere, above `min_z`.
pub fn random_foot_goal(kin: &LegKinematics, cfg: &ScriptedLegConfig, rng: &mut impl Rng) -> Vector3<f32> {
    let r = kin.max_reach() * cfg.reach_fraction;
    let hip = kin.hip_position();
    loop {
        let p = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let goal = hip + p * r;
        if p.norm() <= 1.0 && goal.z >= cfg.min_z {
            return goal;
        }
    }
}
