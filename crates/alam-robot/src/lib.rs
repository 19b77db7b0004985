//! The Unitree Go1 as alam sees it: a URDF parsed into a trunk and four three-joint legs,
//! with the leg and joint order of the paper (FR, FL, RR, RL; hip, thigh, calf) and the leg
//! kinematics the simulator and the tasks share.
//!
//! Maths at this crate's boundary is nalgebra `f32`.

mod kinematics;
mod model;

pub use kinematics::LegKinematics;
pub use model::{CollisionShape, Inertial, JointSpec, Leg, LinkBody, ModelError, RobotModel, Shape};

/// The robot's URDF as shipped in `assets/go1.urdf`, embedded so the binary runs anywhere.
pub const GO1_URDF: &str = include_str!("../../../assets/go1.urdf");

/// Number of legs.
pub const NUM_LEGS: usize = 4;
/// Number of actuated joints (3 per leg).
pub const NUM_JOINTS: usize = 12;
/// Leg names in the paper's order (Table 1): front-right, front-left, rear-right, rear-left.
pub const LEG_NAMES: [&str; NUM_LEGS] = ["FR", "FL", "RR", "RL"];
/// Joint names within a leg, proximal to distal.
pub const JOINT_NAMES: [&str; 3] = ["hip", "thigh", "calf"];

/// The default standing joint configuration q_init per leg (hip, thigh, calf), in radians.
pub const DEFAULT_LEG_POSE: [f32; 3] = [0.0, 0.8, -1.5];

/// q_init for all 12 joints in leg order.
pub fn default_joint_pose() -> [f32; NUM_JOINTS] {
    let mut q = [0.0; NUM_JOINTS];
    for leg in 0..NUM_LEGS {
        q[3 * leg..3 * leg + 3].copy_from_slice(&DEFAULT_LEG_POSE);
    }
    q
}

/// Leg `leg`'s three joint values (hip, thigh, calf) out of a 12-joint vector in leg order.
pub fn leg_joints(q: &[f32], leg: usize) -> [f32; 3] {
    [q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]]
}

/// Name of joint `j` (0..12) as `FR_hip` etc.
pub fn joint_name(j: usize) -> String {
    format!("{}_{}", LEG_NAMES[j / 3], JOINT_NAMES[j % 3])
}
