//! The state read-out shared by rewards and observations: plain nalgebra values, no rapier types.

use alam_robot::{NUM_JOINTS, NUM_LEGS};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Everything rewards and observations read from one env after a policy step (world z up).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Trunk frame origin in the world, m.
    pub base_position: Vector3<f32>,
    /// Trunk orientation (base → world).
    pub base_orientation: UnitQuaternion<f32>,
    /// Gravity direction (unit) in the base frame: (0, 0, −1) when level.
    pub projected_gravity: Vector3<f32>,
    /// Linear velocity of the trunk frame origin, base frame, m/s.
    pub base_lin_vel: Vector3<f32>,
    /// Angular velocity of the trunk, base frame, rad/s.
    pub base_ang_vel: Vector3<f32>,
    /// Linear velocity of the trunk frame origin, world frame, m/s.
    pub base_lin_vel_world: Vector3<f32>,
    /// Joint positions q, rad, leg order FR, FL, RR, RL × hip, thigh, calf.
    pub q: [f32; NUM_JOINTS],
    /// Joint velocities q̇, rad/s.
    pub qd: [f32; NUM_JOINTS],
    /// Torques applied in the last physics step, N·m.
    pub torques: [f32; NUM_JOINTS],
    /// PD targets of the last step, rad.
    pub q_target: [f32; NUM_JOINTS],
    /// Foot-sphere centres, world frame, m.
    pub foot_pos_world: [Vector3<f32>; NUM_LEGS],
    /// Foot-sphere centres, base frame, m (r_B of Table 1).
    pub foot_pos_base: [Vector3<f32>; NUM_LEGS],
    /// Foot linear velocities, world frame, m/s.
    pub foot_vel_world: [Vector3<f32>; NUM_LEGS],
    /// Foot (calf) angular velocities, world frame, rad/s.
    pub foot_ang_vel_world: [Vector3<f32>; NUM_LEGS],
    /// Foot contact indicator b (Table 1): the foot touches the ground.
    pub foot_contact: [bool; NUM_LEGS],
    /// Ground reaction force on each foot, world frame, N (zero without contact).
    pub foot_force: [Vector3<f32>; NUM_LEGS],
    /// Whole-body centre of mass, world frame, m.
    pub com_world: Vector3<f32>,
    /// Whole-body centre of mass, base frame, m (p_com,B of Table 1).
    pub com_base: Vector3<f32>,
    /// Whole-body mass including payload, kg.
    pub total_mass: f32,
    /// Centre of pressure of the foot contacts on the ground, world frame; None without contact.
    pub center_of_pressure: Option<Vector3<f32>>,
    /// Ground contact of the trunk and each thigh and calf.
    pub body_contact: BodyContacts,
    /// Joints beyond their soft limits.
    pub joint_beyond_soft_limit: [bool; NUM_JOINTS],
}

/// Which non-foot bodies touch the ground.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BodyContacts {
    /// The trunk box.
    pub trunk: bool,
    /// Thigh capsules, leg order.
    pub thigh: [bool; NUM_LEGS],
    /// Calf capsules, leg order.
    pub calf: [bool; NUM_LEGS],
}

impl BodyContacts {
    /// Number of bodies other than feet that touch the ground (the collision penalty's count).
    pub fn count(&self) -> u32 {
        self.trunk as u32
            + self.thigh.iter().filter(|&&c| c).count() as u32
            + self.calf.iter().filter(|&&c| c).count() as u32
    }
}

/// Centre of pressure of the feet in contact: the normal-force-weighted mean of their ground
/// contact points; None without contact.
pub fn center_of_pressure(
    contact_points: &[Vector3<f32>; NUM_LEGS],
    forces: &[Vector3<f32>; NUM_LEGS],
    contact: &[bool; NUM_LEGS],
) -> Option<Vector3<f32>> {
    let mut cop = Vector3::zeros();
    let mut fz = 0.0;
    for l in 0..NUM_LEGS {
        if contact[l] {
            cop += contact_points[l] * forces[l].z;
            fz += forces[l].z;
        }
    }
    (fz > 0.0).then(|| cop / fz)
}

impl RobotState {
    /// Roll and pitch of the trunk, rad.
    pub fn roll_pitch(&self) -> (f32, f32) {
        let (roll, pitch, _) = self.base_orientation.euler_angles();
        (roll, pitch)
    }

    /// Heading (yaw) of the trunk, rad.
    pub fn yaw(&self) -> f32 {
        self.base_orientation.euler_angles().2
    }

    /// Whether every number in the read-out is finite (a NaN means the physics blew up).
    pub fn is_finite(&self) -> bool {
        let v = |x: &Vector3<f32>| x.iter().all(|c| c.is_finite());
        v(&self.base_position)
            && self.base_orientation.coords.iter().all(|c| c.is_finite())
            && v(&self.base_lin_vel)
            && v(&self.base_ang_vel)
            && self.q.iter().chain(&self.qd).all(|c| c.is_finite())
            && self.foot_force.iter().all(v)
            && self.foot_vel_world.iter().all(v)
            && v(&self.com_world)
    }
}

impl Default for RobotState {
    fn default() -> Self {
        let z = Vector3::zeros();
        Self {
            base_position: z,
            base_orientation: UnitQuaternion::identity(),
            projected_gravity: -Vector3::z(),
            base_lin_vel: z,
            base_ang_vel: z,
            base_lin_vel_world: z,
            q: [0.0; NUM_JOINTS],
            qd: [0.0; NUM_JOINTS],
            torques: [0.0; NUM_JOINTS],
            q_target: [0.0; NUM_JOINTS],
            foot_pos_world: [z; NUM_LEGS],
            foot_pos_base: [z; NUM_LEGS],
            foot_vel_world: [z; NUM_LEGS],
            foot_ang_vel_world: [z; NUM_LEGS],
            foot_contact: [false; NUM_LEGS],
            foot_force: [z; NUM_LEGS],
            com_world: z,
            com_base: z,
            total_mass: 0.0,
            center_of_pressure: None,
            body_contact: BodyContacts::default(),
            joint_beyond_soft_limit: [false; NUM_JOINTS],
        }
    }
}
