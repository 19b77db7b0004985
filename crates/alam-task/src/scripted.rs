//! The manipulation leg's motion while the locomotion policy trains (the balance it learns
//! must hold while that leg moves; the paper does not say how it moved the leg): the foot
//! first holds its stance, then goes to random goals inside the leg's reachability sphere,
//! each reached along a minimum-jerk path in joint space between IK solutions clamped to
//! the soft joint limits, so every target is one the leg can hold and the targets change
//! smoothly. The curriculum's reach scale draws goals part of the way from the stance foot.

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
    /// Seconds the foot holds its stance when an episode starts, drawn uniformly: the policy
    /// sees ℓ at once and can shift its weight before the leg lifts ([0, 0]: lifts at once).
    pub hold_seconds: [f32; 2],
    /// Goals only where nearest-hip leg selection (§3.3) would give this leg the goal: its own
    /// quadrant of the base frame (in front of the trunk's centre for a front leg, on its own
    /// side); false: anywhere in the sphere, under and across the trunk too.
    pub own_quadrant: bool,
    /// Seconds between hand-overs of the manipulation leg within an episode, drawn uniformly
    /// ([0, 0]: never, one leg per episode). At a hand-over the lifted leg goes back to the
    /// policy wherever it is and another leg, drawn uniformly, holds its stance then moves:
    /// what stage 3's nearest-hip selection does when its goal changes quadrant (§3.3).
    pub switch_seconds: [f32; 2],
    /// How goals spread over the reach sphere: "volume" (uniform in the ball) or "radius"
    /// (a uniform direction at a distance from the hip uniform in [0, reach]: as many goals
    /// with the leg folded up beside the hip as stretched out, where stage 3 holds it).
    pub uniform_in: GoalSpread,
    /// Seconds the foot holds each goal before it moves to the next, drawn uniformly
    /// ([0, 0]: moves on at once; stage 3 holds its goals for seconds).
    pub dwell_seconds: [f32; 2],
}

/// How the scripted leg's goals spread over its reach sphere.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalSpread {
    /// Uniform in the ball's volume.
    #[default]
    Volume,
    /// Uniform direction, distance from the hip uniform in [0, reach].
    Radius,
}

impl Default for ScriptedLegConfig {
    fn default() -> Self {
        Self {
            move_seconds: [0.8, 2.5],
            reach_fraction: 0.9,
            min_z: -0.2,
            hold_seconds: [0.5, 2.0],
            own_quadrant: false,
            switch_seconds: [0.0, 0.0],
            uniform_in: GoalSpread::Volume,
            dwell_seconds: [0.0, 0.0],
        }
    }
}

impl ScriptedLegConfig {
    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let range = |k: &str, r: [f32; 2], min: f32| {
            if r[1].is_finite() && (min..=r[1]).contains(&r[0]) {
                Ok(())
            } else {
                Err(format!("scripted_leg.{k} must be [lo, hi] with {min} ≤ lo ≤ hi, got {r:?}"))
            }
        };
        range("move_seconds", self.move_seconds, 0.05)?;
        range("hold_seconds", self.hold_seconds, 0.0)?;
        range("dwell_seconds", self.dwell_seconds, 0.0)?;
        let [lo, hi] = self.switch_seconds;
        if [lo, hi] != [0.0, 0.0] && !(hi.is_finite() && (0.1..=hi).contains(&lo)) {
            return Err(format!(
                "scripted_leg.switch_seconds must be [0, 0] (never) or [lo, hi] with 0.1 ≤ lo ≤ hi, got {:?}",
                self.switch_seconds
            ));
        }
        if !(self.reach_fraction > 0.0 && self.reach_fraction <= 1.0) {
            return Err(format!("scripted_leg.reach_fraction must be in (0, 1], got {}", self.reach_fraction));
        }
        if !self.min_z.is_finite() {
            return Err(format!("scripted_leg.min_z must be finite, got {}", self.min_z));
        }
        Ok(())
    }

    /// Seconds to the next hand-over of the manipulation leg; 0: none (and no draw).
    pub fn next_switch(&self, rng: &mut impl Rng) -> f32 {
        if self.switch_seconds[1] > 0.0 { uniform(rng, self.switch_seconds) } else { 0.0 }
    }
}

/// What the scripted leg needs of its leg: kinematics and soft joint limits.
#[derive(Clone, Debug)]
pub struct ScriptedLegModel<'a> {
    /// The leg's kinematics.
    pub kin: &'a LegKinematics,
    /// Soft limits [lower, upper] of its three joints.
    pub limits: [[f32; 2]; 3],
}

impl ScriptedLegModel<'_> {
    /// Joint angles putting the foot at `foot` (base frame), clamped to the soft limits.
    pub fn joint_goal(&self, foot: Vector3<f32>) -> [f32; 3] {
        let q = self.kin.inverse_kinematics(foot);
        std::array::from_fn(|k| q[k].clamp(self.limits[k][0], self.limits[k][1]))
    }
}

/// One env's scripted leg: moving from `from` to `to` (joint angles) over `duration`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScriptedLeg {
    /// The foot at the episode's start, base frame: goals are drawn about it.
    stance: Vector3<f32>,
    from: [f32; 3],
    to: [f32; 3],
    elapsed: f32,
    duration: f32,
    /// The stance hold is over: the leg has gone to its first goal.
    lifted: bool,
    /// Seconds the foot holds `to` once there (`dwell_seconds`).
    #[serde(default)]
    dwell: f32,
}

impl ScriptedLeg {
    /// Holds the leg at `q` (clamped to the soft limits), its foot at `foot`, for a time
    /// drawn from `hold_seconds`, then moves it.
    pub fn new(
        q: [f32; 3],
        foot: Vector3<f32>,
        leg: &ScriptedLegModel,
        cfg: &ScriptedLegConfig,
        rng: &mut impl Rng,
    ) -> Self {
        let q: [f32; 3] = std::array::from_fn(|k| q[k].clamp(leg.limits[k][0], leg.limits[k][1]));
        Self {
            stance: foot,
            from: q,
            to: q,
            elapsed: 0.0,
            duration: uniform(rng, cfg.hold_seconds),
            lifted: false,
            dwell: 0.0,
        }
    }

    /// Whether the stance hold is over (the foot has left for its first goal).
    pub fn lifted(&self) -> bool {
        self.lifted
    }

    /// Advances by `dt` and returns the leg's joint targets. `reach_scale` in [0, 1] (the
    /// curriculum) puts each new goal that fraction of the way from the stance foot to a goal
    /// drawn in the reach sphere.
    pub fn step(
        &mut self,
        dt: f32,
        leg: &ScriptedLegModel,
        cfg: &ScriptedLegConfig,
        reach_scale: f32,
        rng: &mut impl Rng,
    ) -> [f32; 3] {
        self.elapsed += dt;
        if self.elapsed >= self.duration + self.dwell {
            self.from = self.to;
            let goal = random_foot_goal(leg.kin, cfg, rng);
            self.to = leg.joint_goal(self.stance + (goal - self.stance) * reach_scale.clamp(0.0, 1.0));
            self.elapsed = 0.0;
            self.duration = uniform(rng, cfg.move_seconds);
            // `uniform` draws nothing at [0, 0], so the default's random stream is today's.
            self.dwell = uniform(rng, cfg.dwell_seconds);
            self.lifted = true;
        }
        let s = (self.elapsed / self.duration.max(1e-6)).clamp(0.0, 1.0);
        let blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s); // minimum jerk
        // Both ends lie inside the limits; the clamp only removes the blend's round-off.
        std::array::from_fn(|k| {
            (self.from[k] + (self.to[k] - self.from[k]) * blend).clamp(leg.limits[k][0], leg.limits[k][1])
        })
    }
}

fn uniform(rng: &mut impl Rng, [lo, hi]: [f32; 2]) -> f32 {
    if lo < hi { rng.random_range(lo..hi) } else { lo }
}

/// A foot goal (base frame) in the leg's reach sphere, spread as `uniform_in` says, above
/// `min_z` (and in the leg's own quadrant where `own_quadrant`).
pub fn random_foot_goal(kin: &LegKinematics, cfg: &ScriptedLegConfig, rng: &mut impl Rng) -> Vector3<f32> {
    let r = kin.max_reach() * cfg.reach_fraction;
    let hip = kin.hip_position();
    loop {
        let p: Vector3<f32> =
            Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        if p.norm() > 1.0 {
            continue;
        }
        // p is uniform in the unit ball, so its direction is uniform too.
        let p = match cfg.uniform_in {
            GoalSpread::Volume => p,
            GoalSpread::Radius => p * (rng.random_range(0.0..1.0) / p.norm().max(1e-6)),
        };
        let goal = hip + p * r;
        let own = !cfg.own_quadrant || (goal.x * hip.x >= 0.0 && goal.y * hip.y >= 0.0);
        if goal.z >= cfg.min_z && own {
            return goal;
        }
    }
}
