//! Forward kinematics of one leg in the trunk (base) frame.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::model::{JointSpec, RobotModel};

/// Kinematic chain of one leg: trunk → hip → thigh → calf → foot.
#[derive(Clone, Debug)]
pub struct LegKinematics {
    joints: [JointSpec; 3],
    foot_offset: Vector3<f32>,
}

impl LegKinematics {
    /// The chain of leg `leg` (0..4, FR, FL, RR, RL) of `model`.
    pub fn new(model: &RobotModel, leg: usize) -> Self {
        let l = &model.legs[leg];
        Self { joints: l.joints.clone(), foot_offset: l.foot_offset }
    }

    /// Poses of the hip, thigh and calf frames in the trunk frame at joint angles `q`.
    pub fn link_poses(&self, q: [f32; 3]) -> [Isometry3<f32>; 3] {
        let hip = self.joints[0].transform(q[0]);
        let thigh = hip * self.joints[1].transform(q[1]);
        let calf = thigh * self.joints[2].transform(q[2]);
        [hip, thigh, calf]
    }

    /// Foot-sphere centre in the trunk frame at joint angles `q`.
    pub fn foot_position(&self, q: [f32; 3]) -> Vector3<f32> {
        (self.link_poses(q)[2] * Point3::from(self.foot_offset)).coords
    }

    /// Soft position limits [lower, upper] of the hip, thigh and calf joints: the URDF range
    /// shrunk about its middle to `fraction` of its width (as the simulator's soft limits).
    pub fn soft_limits(&self, fraction: f32) -> [[f32; 2]; 3] {
        std::array::from_fn(|k| {
            let (lo, hi) = (self.joints[k].lower, self.joints[k].upper);
            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo) * fraction);
            [mid - half, mid + half]
        })
    }

    /// Hip (abduction) joint position in the trunk frame.
    pub fn hip_position(&self) -> Vector3<f32> {
        self.joints[0].origin.translation.vector
    }

    /// Lateral offset of the thigh joint from the hip joint (+ left, − right), m.
    fn thigh_offset(&self) -> f32 {
        self.joints[1].origin.translation.vector.y
    }

    /// Thigh and calf lengths (knee and foot below their joints), m.
    fn link_lengths(&self) -> (f32, f32) {
        (-self.joints[2].origin.translation.vector.z, -self.foot_offset.z)
    }

    /// Radius of the leg's reachability sphere about the hip joint: the foot's distance from
    /// the hip with the leg straight (paper §3.3).
    pub fn max_reach(&self) -> f32 {
        let (l1, l2) = self.link_lengths();
        (self.thigh_offset().powi(2) + (l1 + l2).powi(2)).sqrt()
    }

    /// Analytic inverse kinematics: joint angles (knee bent backwards, calf < 0) that put the
    /// foot at `foot` (trunk frame), or the nearest reachable point along the same direction.
    ///
    /// Exact for the Go1's chain: hip about x, thigh offset sideways, thigh and calf about y,
    /// hanging straight down at zero angles.
    pub fn inverse_kinematics(&self, foot: Vector3<f32>) -> [f32; 3] {
        let d = self.thigh_offset();
        let (l1, l2) = self.link_lengths();
        let p = foot - self.hip_position();
        // Sideways plane: (y, z) = R_x(q1)·(d, Z) with Z ≤ 0 the leg's length in its own plane.
        let yz2 = p.y * p.y + p.z * p.z;
        let z_leg = -(yz2 - d * d).max(1e-8).sqrt();
        let q1 = p.z.atan2(p.y) - z_leg.atan2(d);
        // Sagittal plane: a two-link arm from the thigh joint to (x, Z).
        let (x, z) = (p.x, z_leg);
        let r = (x * x + z * z).sqrt().clamp(1e-6, l1 + l2 - 1e-6).max((l1 - l2).abs() + 1e-6);
        let cos_knee = ((r * r - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let q3 = -cos_knee.acos();
        let phi = (-x).atan2(-z);
        let q2 = phi - (l2 * q3.sin()).atan2(l1 + l2 * q3.cos());
        [wrap(q1), q2, q3]
    }
}

/// Wraps an angle into (−π, π].
fn wrap(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    a - TAU * ((a + PI) / TAU).floor()
}
