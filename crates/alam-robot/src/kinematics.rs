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

    /// Hip (abduction) joint position in the trunk frame.
    pub fn hip_position(&self) -> Vector3<f32> {
        self.joints[0].origin.translation.vector
    }
}
