//! Actions → PD targets (§3.1.1): q_target = (α·a_loc + q_init) ⊙ ℓ ⊕ Z(α·a_man + q_man(t−1)).

use alam_robot::NUM_JOINTS;
use serde::{Deserialize, Serialize};

use crate::geometry::LegStates;

/// Per-joint locomotion action selection mask from ℓ (§3.2.3): 1 for locomotion-leg joints.
pub fn joint_mask(legs: &LegStates) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|j| if legs[j / 3] { 1.0 } else { 0.0 })
}

/// a_loc ⊙ mask: the manipulation leg's locomotion actions zeroed (what the reward and the
/// gradient see).
pub fn select_locomotion_action(a_loc: &[f32], legs: &LegStates) -> [f32; NUM_JOINTS] {
    let m = joint_mask(legs);
    std::array::from_fn(|j| a_loc[j] * m[j])
}

/// The PD targets of the paper's composition: locomotion legs at α·a_loc + q_init, the
/// manipulation leg (if any) at `manipulation` (its three joint targets), nothing of the
/// locomotion action on it.
pub fn compose_targets(
    a_loc: &[f32],
    legs: &LegStates,
    alpha: f32,
    q_init: &[f32; NUM_JOINTS],
    manipulation: Option<(usize, [f32; 3])>,
) -> [f32; NUM_JOINTS] {
    let mask = joint_mask(legs);
    let mut q: [f32; NUM_JOINTS] = std::array::from_fn(|j| (alpha * a_loc[j] + q_init[j]) * mask[j]);
    if let Some((leg, target)) = manipulation {
        for k in 0..3 {
            q[3 * leg + k] += target[k];
        }
    }
    q
}

/// Manipulation leg targets α·a_man + q_man(t−1), q_man(t−1) the leg's joint positions when
/// the policy observed them.
pub fn manipulation_targets(a_man: &[f32], q_man_prev: [f32; 3], alpha: f32) -> [f32; 3] {
    std::array::from_fn(|k| alpha * a_man[k] + q_man_prev[k])
}

/// Ranges of the base command c = (v_x, v_y, θ̇_yaw).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandRanges {
    /// Forward velocity, m/s.
    pub lin_vel_x: [f32; 2],
    /// Lateral velocity, m/s.
    pub lin_vel_y: [f32; 2],
    /// Yaw rate, rad/s.
    pub yaw_rate: [f32; 2],
    /// Share of stage 1's command draws that are zero: standing still, the command §4.2's
    /// experiment holds (ours; 0: every command uniform over the ranges, as the paper says).
    pub zero_probability: f32,
}

impl Default for CommandRanges {
    fn default() -> Self {
        Self { lin_vel_x: [-1.0, 1.0], lin_vel_y: [-0.6, 0.6], yaw_rate: [-1.0, 1.0], zero_probability: 0.0 }
    }
}

impl CommandRanges {
    /// The base command a_cmd asks for: its planar part (a_x, a_y) first capped at norm
    /// `planar_limit` where that is > 0, then each component scaled to its range's half-width
    /// and clamped to the range.
    pub fn command_from_action(&self, a_cmd: &[f32], planar_limit: f32) -> [f32; 3] {
        let r = [self.lin_vel_x, self.lin_vel_y, self.yaw_rate];
        let norm = a_cmd[0].hypot(a_cmd[1]);
        let shrink = if planar_limit > 0.0 && norm > planar_limit { planar_limit / norm } else { 1.0 };
        std::array::from_fn(|k| {
            let half = 0.5 * (r[k][1] - r[k][0]).abs().max(f32::EPSILON);
            let a = if k < 2 { a_cmd[k] * shrink } else { a_cmd[k] };
            (a * half).clamp(r[k][0], r[k][1])
        })
    }

    /// The command in force after one policy step of `dt` s from `current` toward `target`,
    /// each component moving at most half its range per `slew_seconds` (0: `target` at once).
    pub fn slew(&self, current: [f32; 3], target: [f32; 3], slew_seconds: f32, dt: f32) -> [f32; 3] {
        if slew_seconds <= 0.0 {
            return target;
        }
        let r = [self.lin_vel_x, self.lin_vel_y, self.yaw_rate];
        std::array::from_fn(|k| {
            let step = 0.5 * (r[k][1] - r[k][0]).abs() * dt / slew_seconds;
            current[k] + (target[k] - current[k]).clamp(-step, step)
        })
    }
}
