//! Task goals: training goals within 2 m (§4.5) and the goal sets of the experiments of §4.

use std::f32::consts::{PI, TAU};

use alam_robot::LegKinematics;
use nalgebra::Vector3;
use rand::{Rng, RngExt, SeedableRng, rngs::StdRng};
use serde::{Deserialize, Serialize};

/// Where training goals are drawn, relative to the robot's position at the draw.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalSampling {
    /// Largest horizontal distance from the trunk, m (the paper trains within 2 m).
    pub max_distance: f32,
    /// Height range above the ground, m.
    pub height: [f32; 2],
    /// A new goal every this many seconds (sooner for a touch-and-go goal).
    pub resample_seconds: f32,
    /// Share of the goals that are touch-and-go: replaced as soon as the manipulation foot
    /// comes within `touch_distance` of them, as the shuttle run's (§4.4.1) are (ours; 0: every
    /// goal stays its `resample_seconds`, the paper's reading).
    pub touch_and_go: f32,
    /// How near (m) the foot must come to touch a touch-and-go goal (§4.4's 0.05 m).
    pub touch_distance: f32,
    /// Share of the goals that move, as §4.2's stand's goal does (ours; 0: every goal stays
    /// where it was drawn, the paper's reading): drawn within `moving_max_distance` of the
    /// trunk, then swept along each axis by a sinusoid (see [`GoalMotion`]).
    pub moving: f32,
    /// Largest horizontal distance of a moving goal's centre from the trunk, m.
    pub moving_max_distance: f32,
    /// Largest sweep of a moving goal about its centre along x and y, m (half of it along z).
    pub moving_amplitude: f32,
    /// Range of a moving goal's angular frequencies, rad/s.
    pub moving_frequency: [f32; 2],
    /// Share of the moving goals during which the base command is held at zero whatever a_cmd
    /// asks, §4.2's stand (ours; 0: a_cmd always commands the base, the paper's reading).
    pub moving_stand: f32,
    /// Share of the held goals drawn beyond the disc, uniform over the ring from
    /// `max_distance` to `far_max_distance` (ours; 0: every goal within `max_distance`, the
    /// paper's reading). With `observed_goal_max_distance` at the disc's radius the policy
    /// trains the long walk toward a goal that reads as the disc's edge, as §4.5's far goals
    /// are deployed.
    pub far: f32,
    /// Largest horizontal distance of a `far` goal from the trunk, m.
    pub far_max_distance: f32,
}

impl Default for GoalSampling {
    fn default() -> Self {
        Self {
            max_distance: 2.0,
            height: [0.05, 0.5],
            resample_seconds: 5.0,
            touch_and_go: 0.0,
            touch_distance: 0.05,
            moving: 0.0,
            moving_max_distance: 0.5,
            moving_amplitude: 0.15,
            moving_frequency: [0.2, 0.6],
            moving_stand: 0.0,
            far: 0.0,
            far_max_distance: 6.0,
        }
    }
}

/// A moving training goal: `centre + a ⊙ sin(ω t + φ)` per axis, its height kept in the range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoalMotion {
    /// The base command is held at zero while this goal lasts (`moving_stand`).
    pub stand: bool,
    centre: Vector3<f32>,
    amplitude: Vector3<f32>,
    frequency: Vector3<f32>,
    phase: Vector3<f32>,
}

impl GoalMotion {
    /// The goal (world frame) `t` s after the draw, its height clamped to `height`.
    pub fn at(&self, t: f32, height: [f32; 2]) -> Vector3<f32> {
        let s = Vector3::from_fn(|k, _| self.amplitude[k] * (self.frequency[k] * t + self.phase[k]).sin());
        let g = self.centre + s;
        Vector3::new(g.x, g.y, g.z.clamp(height[0], height[1]))
    }
}

impl GoalSampling {
    /// A goal (world frame) around `base_xy`, uniform over the disc's area and the height
    /// range, or with `far` over the ring beyond it; no extra draw while `far` is 0.
    pub fn sample(&self, rng: &mut impl Rng, base_xy: [f32; 2]) -> Vector3<f32> {
        if self.far > 0.0 && rng.random::<f32>() < self.far {
            return self.sample_ring(rng, base_xy, self.max_distance, self.far_max_distance);
        }
        self.sample_within(rng, base_xy, self.max_distance)
    }

    /// A goal uniform over the disc of radius `max_distance` about `base_xy` and the heights.
    fn sample_within(&self, rng: &mut impl Rng, base_xy: [f32; 2], max_distance: f32) -> Vector3<f32> {
        let r = max_distance * rng.random::<f32>().sqrt();
        self.at_radius(rng, base_xy, r)
    }

    /// A goal uniform over the ring's area between radii `inner` and `outer` about `base_xy`.
    fn sample_ring(&self, rng: &mut impl Rng, base_xy: [f32; 2], inner: f32, outer: f32) -> Vector3<f32> {
        let r = (inner * inner + (outer * outer - inner * inner) * rng.random::<f32>()).sqrt();
        self.at_radius(rng, base_xy, r)
    }

    /// A goal `r` from `base_xy` at a uniform bearing and height.
    fn at_radius(&self, rng: &mut impl Rng, base_xy: [f32; 2], r: f32) -> Vector3<f32> {
        let a = rng.random_range(0.0..TAU);
        let z = if self.height[0] < self.height[1] {
            rng.random_range(self.height[0]..self.height[1])
        } else {
            self.height[0]
        };
        Vector3::new(base_xy[0] + r * a.cos(), base_xy[1] + r * a.sin(), z)
    }

    /// A moving goal about `base_xy`, or None without a draw while `moving` is 0.
    pub fn draw_motion(&self, rng: &mut impl Rng, base_xy: [f32; 2]) -> Option<GoalMotion> {
        if self.moving <= 0.0 || rng.random::<f32>() >= self.moving {
            return None;
        }
        let centre = self.sample_within(rng, base_xy, self.moving_max_distance);
        let [lo, hi] = self.moving_frequency;
        let a = self.moving_amplitude;
        let mut draw = |scale: f32| {
            let f = if lo < hi { rng.random_range(lo..hi) } else { lo };
            (scale * a * rng.random::<f32>(), f, rng.random_range(0.0..TAU))
        };
        let (x, y, z) = (draw(1.0), draw(1.0), draw(0.5));
        let stand = self.moving_stand > 0.0 && rng.random::<f32>() < self.moving_stand;
        Some(GoalMotion {
            stand,
            centre,
            amplitude: Vector3::new(x.0, y.0, z.0),
            frequency: Vector3::new(x.1, y.1, z.1),
            phase: Vector3::new(x.2, y.2, z.2),
        })
    }

    /// Whether a newly drawn goal is touch-and-go; draws nothing while `touch_and_go` is 0.
    pub fn draw_touch_and_go(&self, rng: &mut impl Rng) -> bool {
        self.touch_and_go > 0.0 && rng.random::<f32>() < self.touch_and_go
    }
}

/// Goal sets of the paper's experiments (§4), world frame, robot starting at the origin facing +x.
pub mod protocols {
    use super::*;

    /// §4.3: `n` goals with x, y ∈ [−5, 5] m and z ∈ [0.2, 0.5] m (the paper: n = 2,000).
    pub fn tracking(n: usize, seed: u64) -> Vec<Vector3<f32>> {
        let mut rng = StdRng::seed_from_u64(seed);
        (0..n)
            .map(|_| Vector3::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), rng.random_range(0.2..0.5)))
            .collect()
    }

    /// §4.4.1: goals `distance` ahead and behind, alternately, `touches` in all (the paper:
    /// 10 touches, 2 m).
    pub fn shuttle(touches: usize, distance: f32, height: f32) -> Vec<Vector3<f32>> {
        (0..touches).map(|i| Vector3::new(if i % 2 == 0 { distance } else { -distance }, 0.0, height)).collect()
    }

    /// §4.4.2: goals at 1–5 m every 1 m and every 30°.
    pub fn radial(height: f32) -> Vec<Vector3<f32>> {
        let mut goals = Vec::new();
        for d in 1..=5 {
            for k in 0..12 {
                let a = k as f32 * PI / 6.0;
                goals.push(Vector3::new(d as f32 * a.cos(), d as f32 * a.sin(), height));
            }
        }
        goals
    }

    /// §4.5: for each distance 0.5, 1.0, …, 10 m, `trials` goals in random directions.
    pub fn far(trials: usize, height: [f32; 2], seed: u64) -> Vec<(f32, Vec<Vector3<f32>>)> {
        let mut rng = StdRng::seed_from_u64(seed);
        (1..=20)
            .map(|k| {
                let d = 0.5 * k as f32;
                let goals = (0..trials)
                    .map(|_| {
                        let a = rng.random_range(0.0..TAU);
                        let z = if height[0] < height[1] { rng.random_range(height[0]..height[1]) } else { height[0] };
                        Vector3::new(d * a.cos(), d * a.sin(), z)
                    })
                    .collect();
                (d, goals)
            })
            .collect()
    }

    /// §4.2's path's elevation range about the hip, rad, "within the reachable region": at
    /// 70 % of the reach every point of it is inside every leg's soft joint limits.
    pub const STAND_ELEVATION_REACHABLE: [f32; 2] = [-0.9, -0.45];

    /// The elevation range of alam's stand until 2026-12-24, rad: above −0.4 much of it lies
    /// beyond the joint limits (a third to half of the path, by leg).
    pub const STAND_ELEVATION_DRAWN: [f32; 2] = [-0.8, 0.2];

    /// §4.2: a goal moving continuously about a leg whose hip is at `hip` (world), radius
    /// `reach`: a slow Lissajous path at 70 % of the reach over the leg's own side (`forward`
    /// +1 front / −1 rear, `side` +1 left / −1 right), azimuth 0–0.9 rad outward, elevation
    /// over `elevation`, `t` seconds in.
    pub fn stand_path(
        hip: Vector3<f32>,
        reach: f32,
        forward: f32,
        side: f32,
        elevation: [f32; 2],
        t: f32,
    ) -> Vector3<f32> {
        let r = 0.7 * reach;
        let (mid, half) = (0.5 * (elevation[0] + elevation[1]), 0.5 * (elevation[1] - elevation[0]));
        let (az, el) = (0.45 * (1.0 + (0.5 * t).sin()), mid + half * (0.37 * t).sin());
        hip + Vector3::new(forward * r * el.cos() * az.cos(), side * r * el.cos() * az.sin(), r * el.sin())
    }

    /// §4.2's goal of leg `kin` in the trunk frame, `t` seconds in: [`stand_path`] about its
    /// hip over [`STAND_ELEVATION_REACHABLE`] where `reachable`, else [`STAND_ELEVATION_DRAWN`].
    pub fn stand_goal(kin: &LegKinematics, reachable: bool, t: f32) -> Vector3<f32> {
        let hip = kin.hip_position();
        let elevation = if reachable { STAND_ELEVATION_REACHABLE } else { STAND_ELEVATION_DRAWN };
        stand_path(hip, kin.max_reach(), hip.x.signum(), hip.y.signum(), elevation, t)
    }
}
