//! Reward terms of Tables 2 and 3 (and the baselines'), each a small named function of a
//! [`RewardInput`]. Each term's default weight (the paper's) is in the term tables at the end
//! of this file; a config overrides it by name (`[task.locomotion_rewards.weights]`). Adding a
//! term is one function and one line in a term table.
//!
//! Every term returns its unweighted value; a [`RewardSet`] multiplies by the weight (and by
//! the policy step dt when `scale_by_dt` is set, as legged_gym does) and sums.

use std::collections::BTreeMap;

use alam_robot::{NUM_JOINTS, NUM_LEGS};
use alam_sim::RobotState;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::{self, LegStates};

/// Which balance reward the locomotion policy trains with (the paper's comparisons, §4.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Balance {
    /// ALaM: gravitational moment about the centroid of locomotion feet, plus feet area.
    #[default]
    Cof,
    /// ALaM_cop: the same rewards with the centre of pressure as the pivot.
    Cop,
    /// FT-net (Luo et al.): VHIP angle and its acceleration, support-polygon edge distance.
    Vhip,
    /// Naive: legged_gym's standard locomotion reward set.
    None,
}

/// Constants the terms use (Table 2's σ's, slip thresholds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConstants {
    /// σ1 of the tracking terms.
    pub sigma1: f32,
    /// σ2 of the orientation term.
    pub sigma2: f32,
    /// σ_g of the gravitational moment, N·m.
    pub sigma_g: f32,
    /// σ_a of the feet area, m².
    pub sigma_a: f32,
    /// Feet slip: foot speed threshold v_f^th, m/s.
    pub slip_lin_vel: f32,
    /// Feet slip: foot angular speed threshold θ̇_f^th, rad/s.
    pub slip_ang_vel: f32,
    /// legged_gym's tracking σ (squared-error form) for the Naive baseline.
    pub naive_tracking_sigma: f32,
    /// legged_gym's feet air-time target, s.
    pub naive_air_time: f32,
    /// Trunk height below which the `base_height` term (ours) counts, m.
    pub base_height_target: f32,
    /// Kernel of Table 2's three tracking terms: "abs", exp(−|e|/σ1) as the paper writes them,
    /// or "squared", legged_gym's exp(−e²/σ1), whose pull is stronger far from the command.
    pub tracking_kernel: TrackingKernel,
    /// Table 2's per-joint and per-foot penalties (q̈, τ, joint power, soft contact, feet
    /// slip, joint limits) count the locomotion legs only: the scripted manipulation leg is
    /// not the locomotion policy's doing (§3.2.3). `false` is the paper's text (every joint
    /// and foot).
    pub locomotion_legs_only: bool,
    /// Table 3's per-joint penalties (‖q̇‖, ‖q̈‖, joint limits) count the manipulation leg's
    /// joints only, the ones a_man drives: the locomotion legs' motion is the frozen locomotion
    /// policy's answer to the base command, and counting it charges every step walked toward a
    /// goal to the manipulation policy. `false` is the paper's text (all 12).
    pub manipulation_leg_only: bool,
}

impl RewardConstants {
    /// The numeric constants by key.
    pub fn numbers(&self) -> [(&'static str, f32); 9] {
        [
            ("sigma1", self.sigma1),
            ("sigma2", self.sigma2),
            ("sigma_g", self.sigma_g),
            ("sigma_a", self.sigma_a),
            ("slip_lin_vel", self.slip_lin_vel),
            ("slip_ang_vel", self.slip_ang_vel),
            ("naive_tracking_sigma", self.naive_tracking_sigma),
            ("naive_air_time", self.naive_air_time),
            ("base_height_target", self.base_height_target),
        ]
    }

    /// The numeric constant `key`.
    pub fn value(&self, key: &str) -> Option<f32> {
        self.numbers().into_iter().find(|(k, _)| *k == key).map(|(_, v)| v)
    }
}

impl Default for RewardConstants {
    fn default() -> Self {
        Self {
            sigma1: 0.25,
            sigma2: 0.02,
            sigma_g: 10.0,
            sigma_a: 0.05,
            slip_lin_vel: 0.1,
            slip_ang_vel: 3.0,
            naive_tracking_sigma: 0.25,
            naive_air_time: 0.5,
            base_height_target: 0.28,
            tracking_kernel: TrackingKernel::Abs,
            locomotion_legs_only: true,
            manipulation_leg_only: false,
        }
    }
}

/// The kernel of a velocity-tracking term (see [`RewardConstants::tracking_kernel`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackingKernel {
    /// exp(−|e|/σ1), Table 2.
    #[default]
    Abs,
    /// exp(−e²/σ1), legged_gym.
    Squared,
}

impl TrackingKernel {
    fn of(self, error: f32, sigma: f32) -> f32 {
        match self {
            Self::Abs => (-error.abs() / sigma).exp(),
            Self::Squared => (-error * error / sigma).exp(),
        }
    }
}

/// Everything a reward term may read for one env at one policy step. No rapier types.
#[derive(Clone, Debug)]
pub struct RewardInput<'a> {
    /// State read-out after the step.
    pub state: &'a RobotState,
    /// Joint velocities one policy step earlier.
    pub prev_qd: &'a [f32; NUM_JOINTS],
    /// Base linear and angular velocity (base frame) one step earlier.
    pub prev_base_vel: (Vector3<f32>, Vector3<f32>),
    /// The policy's action now, one and two steps earlier (already masked by ℓ).
    pub actions: [&'a [f32]; 3],
    /// Base command c = (v_x, v_y, θ̇_yaw) in the base frame.
    pub command: [f32; 3],
    /// Leg states ℓ.
    pub legs: LegStates,
    /// Velocity of the centroid of locomotion feet, base frame (Table 1's v_cof).
    pub cof_velocity: Vector3<f32>,
    /// Goal G_B and projected goal Ĝ_B in the base frame, and the manipulation foot r̂_B.
    pub goal: Option<GoalInput>,
    /// VHIP angle (rad) one and two steps earlier, for its acceleration.
    pub prev_vhip_angle: [f32; 2],
    /// Per-foot time in the air, s, and whether the foot touched down this step (Naive).
    pub feet_air_time: [f32; NUM_LEGS],
    /// Feet that touched down this step.
    pub first_contact: [bool; NUM_LEGS],
    /// Stage 1: the scripted manipulation leg has left its stance, so its foot belongs in the
    /// air (false while it holds the stance, on four legs, and in the manipulation task).
    pub manipulation_foot_lifted: bool,
    /// Policy step, s.
    pub dt: f32,
    /// The σ's and thresholds.
    pub k: &'a RewardConstants,
}

/// Goal quantities of the manipulation task, base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalInput {
    /// Task goal G_B.
    pub goal: Vector3<f32>,
    /// Projected goal Ĝ_B.
    pub projected: Vector3<f32>,
    /// Manipulation foot r̂_B.
    pub foot: Vector3<f32>,
    /// ‖G_B − r̂_B‖ one policy step earlier (the current distance on the first step of a goal
    /// or a leg), m.
    pub prev_distance: f32,
}

/// A term: unweighted value of one env's step.
pub type TermFn = fn(&RewardInput) -> f32;

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// Whether joint `j` counts in a Table 2 penalty: a locomotion leg's joint, or any joint
/// when `locomotion_legs_only` is off.
fn locomotion_joint(r: &RewardInput, j: usize) -> bool {
    locomotion_foot(r, j / 3)
}

/// Whether foot `l` counts in a Table 2 penalty (as [`locomotion_joint`]).
fn locomotion_foot(r: &RewardInput, l: usize) -> bool {
    r.legs[l] || !r.k.locomotion_legs_only
}

/// Whether joint `j` counts in a Table 3 per-joint penalty: the manipulation leg's joint, or
/// any joint when `manipulation_leg_only` is off.
fn manipulation_joint(r: &RewardInput, j: usize) -> bool {
    !r.legs[j / 3] || !r.k.manipulation_leg_only
}

/// Joint acceleration q̈ = (q̇ − q̇_prev) / dt.
fn joint_acc(r: &RewardInput, j: usize) -> f32 {
    (r.state.qd[j] - r.prev_qd[j]) / r.dt
}

// ---- Table 2: locomotion ----

/// v_xy tracking: exp(−‖v_xy^des − v_xy‖/σ1) (or the squared kernel).
pub fn lin_vel_xy_tracking(r: &RewardInput) -> f32 {
    let e = Vector2::new(r.command[0], r.command[1]) - r.state.base_lin_vel.xy();
    r.k.tracking_kernel.of(e.norm(), r.k.sigma1)
}

/// θ̇_yaw tracking: exp(−|θ̇_yaw^des − θ̇_yaw|/σ1) (or the squared kernel).
pub fn yaw_rate_tracking(r: &RewardInput) -> f32 {
    r.k.tracking_kernel.of(r.command[2] - r.state.base_ang_vel.z, r.k.sigma1)
}

/// v_cof tracking: exp(−‖v_xy^des − v_cof‖/σ1) (or the squared kernel).
pub fn cof_vel_tracking(r: &RewardInput) -> f32 {
    let e = Vector2::new(r.command[0], r.command[1]) - r.cof_velocity.xy();
    r.k.tracking_kernel.of(e.norm(), r.k.sigma1)
}

/// Gravitational moment about the CoF (§3.2.1): exp(−|M_g|/σ_g), F_g = m·g.
pub fn gravitational_moment(r: &RewardInput) -> f32 {
    match geometry::centroid_of_feet(&r.state.foot_pos_world, &r.legs) {
        Some(cof) => moment_reward(r, cof),
        None => 0.0,
    }
}

/// ALaM_cop: the gravitational moment reward with the centre of pressure as pivot (0 airborne).
pub fn gravitational_moment_cop(r: &RewardInput) -> f32 {
    match r.state.center_of_pressure {
        Some(cop) => moment_reward(r, cop.xy()),
        None => 0.0,
    }
}

fn moment_reward(r: &RewardInput, pivot: Vector2<f32>) -> f32 {
    let m = geometry::gravitational_moment(pivot, r.state.com_world, r.state.total_mass, GRAVITY);
    (-m.norm() / r.k.sigma_g).exp()
}

/// Standard gravity, m/s².
pub const GRAVITY: f32 = 9.81;

/// Locomotion feet area (§3.2.2): min(exp(A/σ_a) − 1, 1) for the smallest-height triangle.
pub fn feet_area(r: &RewardInput) -> f32 {
    match geometry::smallest_height_triangle(&r.state.foot_pos_world, &r.legs) {
        Some(t) => ((t.area / r.k.sigma_a).exp() - 1.0).min(1.0),
        None => 0.0,
    }
}

/// Orientation: exp(−‖θ_pitch,roll‖/σ2).
pub fn orientation(r: &RewardInput) -> f32 {
    let (roll, pitch) = r.state.roll_pitch();
    (-(roll * roll + pitch * pitch).sqrt() / r.k.sigma2).exp()
}

/// Vertical base velocity v_z² (a penalty).
pub fn lin_vel_z(r: &RewardInput) -> f32 {
    r.state.base_lin_vel.z.powi(2)
}

/// How far the trunk is below `base_height_target`, m, 0 above it (a penalty; ours, a
/// one-sided form of legged_gym's `base_height`): the stage-1 policies that fall most stand
/// lowest, a thigh's touch away from the ground (`experiments/stage1/default-seeds`).
pub fn base_height(r: &RewardInput) -> f32 {
    (r.k.base_height_target - r.state.base_position.z).max(0.0)
}

/// Roll and pitch rates ‖θ̇_roll,pitch‖² (a penalty).
pub fn ang_vel_xy(r: &RewardInput) -> f32 {
    r.state.base_ang_vel.xy().norm_squared()
}

/// ‖q̈‖ of the locomotion legs' joints (the manipulation leg is not the policy's doing).
pub fn locomotion_joint_acc(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| locomotion_joint(r, j)).map(|j| joint_acc(r, j).powi(2)).sum::<f32>().sqrt()
}

/// ‖τ‖ of the locomotion legs' joints.
pub fn torques(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| locomotion_joint(r, j)).map(|j| r.state.torques[j].powi(2)).sum::<f32>().sqrt()
}

/// Joint power |q̇ᵀ·τ| of the locomotion legs.
pub fn joint_power(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| locomotion_joint(r, j)).map(|j| r.state.qd[j] * r.state.torques[j]).sum::<f32>().abs()
}

/// Action rate ‖a_t − a_{t−1}‖.
pub fn action_rate(r: &RewardInput) -> f32 {
    let [a, a1, _] = r.actions;
    a.iter().zip(a1).map(|(x, y)| (x - y).powi(2)).sum::<f32>().sqrt()
}

/// Action smoothness ‖a_t − 2a_{t−1} + a_{t−2}‖.
pub fn action_smoothness(r: &RewardInput) -> f32 {
    let [a, a1, a2] = r.actions;
    (0..a.len()).map(|i| (a[i] - 2.0 * a1[i] + a2[i]).powi(2)).sum::<f32>().sqrt()
}

/// Soft contact Σ b_i ‖F_i‖ of the locomotion feet (a penalty on hard landings).
pub fn soft_contact(r: &RewardInput) -> f32 {
    (0..NUM_LEGS)
        .filter(|&l| r.state.foot_contact[l] && locomotion_foot(r, l))
        .map(|l| r.state.foot_force[l].norm())
        .sum()
}

/// Feet slip: number of locomotion feet in contact moving faster than the thresholds.
pub fn feet_slip(r: &RewardInput) -> f32 {
    (0..NUM_LEGS)
        .filter(|&l| {
            r.state.foot_contact[l]
                && locomotion_foot(r, l)
                && (r.state.foot_vel_world[l].norm() > r.k.slip_lin_vel
                    || r.state.foot_ang_vel_world[l].norm() > r.k.slip_ang_vel)
        })
        .count() as f32
}

/// Collision: number of trunk, thigh and calf contacts with the ground.
pub fn collision(r: &RewardInput) -> f32 {
    r.state.body_contact.count() as f32
}

/// The lifted manipulation foot on the ground (1 or 0): the locomotion legs let the trunk sink
/// or tilt onto the leg that should be free (ours, not in Table 2; half the default's stage-1
/// falls are such collapses: `experiments/stage1/manipulation-foot-contact`).
pub fn manipulation_foot_contact(r: &RewardInput) -> f32 {
    let touching = (0..NUM_LEGS).any(|l| !r.legs[l] && r.state.foot_contact[l]);
    if r.manipulation_foot_lifted && touching { 1.0 } else { 0.0 }
}

/// Number of joints beyond their soft limits (Table 3; see [`RewardConstants::manipulation_leg_only`]).
pub fn joint_limits(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| r.state.joint_beyond_soft_limit[j] && manipulation_joint(r, j)).count() as f32
}

/// Number of the locomotion legs' joints beyond their soft limits (Table 2).
pub fn locomotion_joint_limits(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| r.state.joint_beyond_soft_limit[j] && locomotion_joint(r, j)).count() as f32
}

// ---- FT-net baseline (Luo et al.): VHIP ----

/// VHIP angle: between world z and the CoP→CoM vector, rad (0 without contact).
pub fn vhip_angle_of(state: &RobotState) -> f32 {
    match state.center_of_pressure {
        Some(cop) => {
            let v = state.com_world - cop;
            (v.xy().norm()).atan2(v.z.max(1e-6))
        }
        None => 0.0,
    }
}

/// VHIP angle, rad (a penalty).
pub fn vhip_angle(r: &RewardInput) -> f32 {
    vhip_angle_of(r.state)
}

/// Squared angular acceleration of the VHIP angle, (rad/s²)² (a penalty).
pub fn vhip_angle_acc(r: &RewardInput) -> f32 {
    let a = vhip_angle_of(r.state);
    let [a1, a2] = r.prev_vhip_angle;
    ((a - 2.0 * a1 + a2) / (r.dt * r.dt)).powi(2)
}

/// Luo et al.'s support-polygon penalty: the largest distance from the projected CoM to an
/// edge of the polygon of the feet in contact (0 with fewer than three contacts).
pub fn support_edge_distance(r: &RewardInput) -> f32 {
    let mut pts = [Vector2::zeros(); NUM_LEGS];
    let mut n = 0;
    for l in 0..NUM_LEGS {
        if r.state.foot_contact[l] {
            pts[n] = r.state.foot_pos_world[l].xy();
            n += 1;
        }
    }
    let mut hull = [Vector2::zeros(); NUM_LEGS];
    let m = geometry::convex_hull(&pts[..n], &mut hull);
    if m < 3 {
        return 0.0;
    }
    let mut d = [0.0; NUM_LEGS];
    geometry::edge_distances(&hull[..m], r.state.com_world.xy(), &mut d);
    d[..m].iter().map(|x| x.abs()).fold(0.0, f32::max)
}

// ---- Naive baseline: legged_gym's standard set ----

/// legged_gym tracking_lin_vel: exp(−‖c_xy − v_xy‖²/σ).
pub fn naive_lin_vel_tracking(r: &RewardInput) -> f32 {
    let e = Vector2::new(r.command[0], r.command[1]) - r.state.base_lin_vel.xy();
    (-e.norm_squared() / r.k.naive_tracking_sigma).exp()
}

/// legged_gym tracking_ang_vel: exp(−(c_yaw − ω_z)²/σ).
pub fn naive_ang_vel_tracking(r: &RewardInput) -> f32 {
    (-(r.command[2] - r.state.base_ang_vel.z).powi(2) / r.k.naive_tracking_sigma).exp()
}

/// legged_gym torques: Σ τ².
pub fn naive_torques(r: &RewardInput) -> f32 {
    r.state.torques.iter().map(|t| t * t).sum()
}

/// legged_gym dof_acc: Σ q̈².
pub fn naive_dof_acc(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).map(|j| joint_acc(r, j).powi(2)).sum()
}

/// legged_gym action_rate: Σ (a_t − a_{t−1})².
pub fn naive_action_rate(r: &RewardInput) -> f32 {
    action_rate(r).powi(2)
}

/// legged_gym feet_air_time: Σ (t_air − 0.5)·first_contact, only while commanded to move.
pub fn naive_feet_air_time(r: &RewardInput) -> f32 {
    if Vector2::new(r.command[0], r.command[1]).norm() <= 0.1 {
        return 0.0;
    }
    (0..NUM_LEGS)
        .filter(|&l| r.first_contact[l] && locomotion_foot(r, l))
        .map(|l| r.feet_air_time[l] - r.k.naive_air_time)
        .sum()
}

/// Ours, not in Table 2: while the base command is zero (a zero draw of
/// `commands.zero_probability`, or §4.2's stand), Σ of the locomotion feet's horizontal speeds.
/// Stepping in place is what walks the base away in §4.2's stand; legged_gym's `stand_still`
/// charges the joints' distance from the default pose instead, which a three-leg stance
/// cannot keep. Exactly zero, not legged_gym's ‖c‖ < 0.1: the training ranges' own draws
/// never give it, so the term is off wherever no zero is drawn.
pub fn stand_feet_motion(r: &RewardInput) -> f32 {
    if r.command != [0.0; 3] {
        return 0.0;
    }
    (0..NUM_LEGS).filter(|&l| locomotion_foot(r, l)).map(|l| r.state.foot_vel_world[l].xy().norm()).sum()
}

// ---- Table 3: manipulation & base command ----

/// Goal position tracking: exp(−‖G_B − r̂_B‖/σ1), the manipulation foot's distance to the goal.
pub fn goal_tracking(r: &RewardInput) -> f32 {
    r.goal.map_or(0.0, |g| (-(g.goal - g.foot).norm() / r.k.sigma1).exp())
}

/// Projected goal tracking (§3.3): exp(−‖Ĝ_B − r̂_B‖/σ1).
pub fn projected_goal_tracking(r: &RewardInput) -> f32 {
    r.goal.map_or(0.0, |g| (-(g.projected - g.foot).norm() / r.k.sigma1).exp())
}

/// ‖a_mc‖.
pub fn action_magnitude(r: &RewardInput) -> f32 {
    norm(r.actions[0])
}

/// Base linear acceleration Σ v̇_B².
pub fn base_lin_acc(r: &RewardInput) -> f32 {
    ((r.state.base_lin_vel - r.prev_base_vel.0) / r.dt).norm_squared()
}

/// Base angular acceleration Σ θ̈_B².
pub fn base_ang_acc(r: &RewardInput) -> f32 {
    ((r.state.base_ang_vel - r.prev_base_vel.1) / r.dt).norm_squared()
}

/// ‖q̇‖ (Table 3; see [`RewardConstants::manipulation_leg_only`]).
pub fn joint_vel(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| manipulation_joint(r, j)).map(|j| r.state.qd[j].powi(2)).sum::<f32>().sqrt()
}

/// ‖q̈‖ (Table 3; see [`RewardConstants::manipulation_leg_only`]).
pub fn joint_acc_norm(r: &RewardInput) -> f32 {
    (0..NUM_JOINTS).filter(|&j| manipulation_joint(r, j)).map(|j| joint_acc(r, j).powi(2)).sum::<f32>().sqrt()
}

/// The manipulation foot's approach to the goal, m/s: (d_prev − d)/dt with d = ‖G_B − r̂_B‖
/// (ours, not in Table 3). A potential-based shaping term: over an episode it sums to the
/// distance closed, so it cannot be farmed, and it pays for walking toward a goal at any
/// distance, where exp(−d/σ1) is flat (3e-4 at 2 m).
pub fn goal_progress(r: &RewardInput) -> f32 {
    r.goal.map_or(0.0, |g| (g.prev_distance - (g.goal - g.foot).norm()) / r.dt)
}

/// The trunk's yaw rate |θ̇_yaw|, rad/s (ours, not in Table 3): turning, which nearest-hip
/// selection never needs (every leg can take a goal on its side, and the command ranges are as
/// fast backward as forward); weighted, a cost on a heading swung toward each goal and back.
pub fn base_yaw_rate(r: &RewardInput) -> f32 {
    r.state.base_ang_vel.z.abs()
}

/// A named term with its default weight.
#[derive(Clone, Copy, Debug)]
pub struct Term {
    /// Config key and log name.
    pub name: &'static str,
    /// Default weight (the paper's, where it gives one).
    pub weight: f32,
    /// The term.
    pub f: TermFn,
    /// A task term (command or goal tracking), which the curriculum's shaping scale leaves alone.
    pub task: bool,
    /// Where the default weight comes from (`alam rewards` shows it).
    pub source: &'static str,
    /// The [`RewardConstants`] key of the σ or threshold the term uses, if any.
    pub constant: Option<&'static str>,
}

/// Sources of the default weights.
const TABLE2: &str = "Table 2";
const TABLE3: &str = "Table 3";
const OURS: &str = "ours (not in the paper)";
const SECTION_321: &str = "§3.2.1";
const SECTION_322: &str = "§3.2.2";
const FT_NET: &str = "FT-net's terms, weight ours";
const LEGGED_GYM: &str = "legged_gym";
const W25: &str = "Table 2's −8e-4 (Table 3 prints −1)";

const fn t(name: &'static str, weight: f32, f: TermFn) -> Term {
    Term { name, weight, f, task: false, source: TABLE2, constant: None }
}

/// A task term (see [`Term::task`]).
const fn task(name: &'static str, weight: f32, f: TermFn) -> Term {
    Term { name, weight, f, task: true, source: TABLE2, constant: None }
}

impl Term {
    /// The same term with its default weight from `source`.
    const fn from(self, source: &'static str) -> Self {
        Self { source, ..self }
    }

    /// The same term, using the constant `key` of [`RewardConstants`].
    const fn with(self, key: &'static str) -> Self {
        Self { constant: Some(key), ..self }
    }
}

/// Table 2's task and auxiliary rows, shared by the CoF, CoP and VHIP variants.
const LOCOMOTION_COMMON: &[Term] = &[
    task("lin_vel_xy_tracking", 1.0, lin_vel_xy_tracking).with("sigma1"),
    task("yaw_rate_tracking", 1.0, yaw_rate_tracking).with("sigma1"),
    task("cof_vel_tracking", 1.0, cof_vel_tracking).with("sigma1"),
    t("orientation", 1.0, orientation).with("sigma2"),
    t("lin_vel_z", -1.0, lin_vel_z),
    t("ang_vel_xy", -0.05, ang_vel_xy),
    t("joint_acc", -8e-4, locomotion_joint_acc),
    t("torques", -5e-4, torques),
    t("joint_power", -8e-3, joint_power),
    t("action_rate", -0.04, action_rate),
    t("action_smoothness", -0.04, action_smoothness),
    t("soft_contact", -2e-3, soft_contact),
    t("feet_slip", -0.12, feet_slip).with("slip_lin_vel"),
    t("collision", -1.0, collision),
    t("joint_limits", -1.0, locomotion_joint_limits),
    // Not in Table 2 (weight 0: the paper's set); legged_gym's stepping reward, on request.
    t("feet_air_time", 0.0, naive_feet_air_time).from(LEGGED_GYM).with("naive_air_time"),
    // Not in Table 2 (weight 0: the paper's set); configs/default.toml sets −1.
    t("manipulation_foot_contact", 0.0, manipulation_foot_contact).from(OURS),
    // Not in Table 2 (weight 0: the paper's set).
    t("base_height", 0.0, base_height).from(OURS).with("base_height_target"),
    // Not in Table 2 (weight 0: the paper's set).
    t("stand_feet_motion", 0.0, stand_feet_motion).from(OURS),
];

/// The paper's balance rewards (w_Mg 0.5, w_A 0.2).
const BALANCE_COF: &[Term] = &[
    t("gravitational_moment", 0.5, gravitational_moment).from(SECTION_321).with("sigma_g"),
    t("feet_area", 0.2, feet_area).from(SECTION_322).with("sigma_a"),
];
/// ALaM_cop: CoP as pivot.
const BALANCE_COP: &[Term] = &[
    t("gravitational_moment", 0.5, gravitational_moment_cop).from(SECTION_321).with("sigma_g"),
    t("feet_area", 0.2, feet_area).from(SECTION_322).with("sigma_a"),
];
/// FT-net's balance terms; weights are ours (the paper gives none).
const BALANCE_VHIP: &[Term] = &[
    t("vhip_angle", -1.0, vhip_angle).from(FT_NET),
    t("vhip_angle_acc", -1e-4, vhip_angle_acc).from(FT_NET),
    t("support_edge_distance", -1.0, support_edge_distance).from(FT_NET),
];
/// legged_gym's default Go1/A1 locomotion rewards.
const NAIVE: &[Term] = &[
    task("tracking_lin_vel", 1.0, naive_lin_vel_tracking).from(LEGGED_GYM).with("naive_tracking_sigma"),
    task("tracking_ang_vel", 0.5, naive_ang_vel_tracking).from(LEGGED_GYM).with("naive_tracking_sigma"),
    t("lin_vel_z", -2.0, lin_vel_z).from(LEGGED_GYM),
    t("ang_vel_xy", -0.05, ang_vel_xy).from(LEGGED_GYM),
    t("torques", -1e-5, naive_torques).from(LEGGED_GYM),
    t("dof_acc", -2.5e-7, naive_dof_acc).from(LEGGED_GYM),
    t("feet_air_time", 1.0, naive_feet_air_time).from(LEGGED_GYM).with("naive_air_time"),
    t("collision", -1.0, collision).from(LEGGED_GYM),
    t("action_rate", -0.01, naive_action_rate).from(LEGGED_GYM),
];

/// Table 3 (w16..w25, w_Ĝ = 5), except w25.
///
/// w25 is −8e-4, Table 2's weight on the same joint accelerations, not the −1 printed in
/// Table 3: ‖q̈‖ of a Go1 on three legs is ≈ 370 rad/s², so at −1 that one term was ≈ 500× the
/// goal terms, the summed reward clipped to zero on every step and stage 3 learned nothing
/// (150 iterations at reward 0). The printed value is one config line away:
/// `[task.manipulation_rewards.weights] joint_acc = -1.0`.
const MANIPULATION: &[Term] = &[
    task("goal_tracking", 1.0, goal_tracking).from(TABLE3).with("sigma1"),
    task("projected_goal_tracking", 5.0, projected_goal_tracking).from(TABLE3).with("sigma1"),
    t("action", -0.04, action_magnitude).from(TABLE3),
    t("action_rate", -0.04, action_rate).from(TABLE3),
    t("action_smoothness", -0.04, action_smoothness).from(TABLE3),
    t("base_lin_acc", -0.01, base_lin_acc).from(TABLE3),
    t("base_ang_acc", -5e-6, base_ang_acc).from(TABLE3),
    t("collision", -1.0, collision).from(TABLE3),
    t("joint_limits", -8e-4, joint_limits).from(TABLE3),
    t("joint_vel", -8e-2, joint_vel).from(TABLE3),
    t("joint_acc", -8e-4, joint_acc_norm).from(W25),
    task("goal_progress", 0.0, goal_progress).from(OURS),
    t("base_yaw_rate", 0.0, base_yaw_rate).from(OURS),
];

/// The locomotion terms for a balance variant.
pub fn locomotion_terms(balance: Balance) -> Vec<Term> {
    match balance {
        Balance::Cof => [LOCOMOTION_COMMON, BALANCE_COF].concat(),
        Balance::Cop => [LOCOMOTION_COMMON, BALANCE_COP].concat(),
        Balance::Vhip => [LOCOMOTION_COMMON, BALANCE_VHIP].concat(),
        Balance::None => NAIVE.to_vec(),
    }
}

/// The manipulation & base-command terms.
pub fn manipulation_terms() -> Vec<Term> {
    MANIPULATION.to_vec()
}

/// Weight overrides of one policy's terms, by term name (`[task.*_rewards.weights]`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardWeights {
    /// Weight overrides by term name; terms not named keep their default.
    pub weights: BTreeMap<String, f32>,
}

/// One term of a policy's reward with the weight and constant a config puts in force
/// (`alam rewards`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TermInForce {
    /// Config key and log name.
    pub name: &'static str,
    /// The weight in force.
    pub weight: f32,
    /// The term's default weight.
    pub default_weight: f32,
    /// Where the default weight comes from.
    pub source: &'static str,
    /// A task term, which the curriculum's shaping scale leaves alone.
    pub task: bool,
    /// The σ or threshold the term uses: its `reward_constants` key and value in force.
    pub constant: Option<(&'static str, f32)>,
}

/// `terms` with `overrides` applied (names not among them are ignored here; building the
/// task refuses them) and the constants of `k`.
pub fn in_force(terms: Vec<Term>, overrides: &BTreeMap<String, f32>, k: &RewardConstants) -> Vec<TermInForce> {
    terms
        .into_iter()
        .map(|t| TermInForce {
            name: t.name,
            weight: overrides.get(t.name).copied().unwrap_or(t.weight),
            default_weight: t.weight,
            source: t.source,
            task: t.task,
            constant: t.constant.map(|key| (key, k.value(key).expect("a term's constant is a RewardConstants key"))),
        })
        .collect()
}

/// How the weighted terms combine into the step's reward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Combine {
    /// Their sum, as the paper writes it.
    Sum,
    /// Their sum clipped at zero from below (legged_gym's `only_positive_rewards`).
    ClipAtZero,
    /// walk-these-ways: r_pos · exp(r_neg / σ), r_pos and r_neg the sums of the positive and
    /// negative weighted values: never negative, so staying alive always pays, while every
    /// penalty still scales the reward down.
    Multiplicative {
        /// σ of r_neg (after the dt scale).
        sigma: f32,
    },
}

/// One env step's reward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReward {
    /// The reward the learner gets.
    pub total: f32,
    /// The plain sum of the weighted terms was negative (what a clip at zero removes).
    pub negative_sum: bool,
}

/// Terms with their weights in force, ready to evaluate.
#[derive(Clone, Debug)]
pub struct RewardSet {
    terms: Vec<Term>,
    scale: f32,
    combine: Combine,
}

impl RewardSet {
    /// Applies `overrides` to `terms`; an unknown name is an error naming it and the known ones.
    pub fn new(
        mut terms: Vec<Term>,
        overrides: &BTreeMap<String, f32>,
        scale_by_dt: Option<f32>,
        combine: Combine,
        key: &str,
    ) -> Result<Self, String> {
        for (name, w) in overrides {
            let Some(term) = terms.iter_mut().find(|t| t.name == name) else {
                let known: Vec<_> = terms.iter().map(|t| t.name).collect();
                return Err(format!("{key}.{name}: no such reward term here; known: {}", known.join(", ")));
            };
            if !w.is_finite() {
                return Err(format!("{key}.{name} must be a finite number, got {w}"));
            }
            term.weight = *w;
        }
        Ok(Self { terms, scale: scale_by_dt.unwrap_or(1.0), combine })
    }

    /// Term names in evaluation order.
    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.terms.iter().map(|t| t.name)
    }

    /// Number of terms.
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// Weights in force, in order.
    pub fn weights(&self) -> impl Iterator<Item = f32> + '_ {
        self.terms.iter().map(|t| t.weight)
    }

    /// Writes each term's weighted (and dt-scaled) value into `out` and combines them.
    pub fn evaluate(&self, input: &RewardInput, out: &mut [f32]) -> StepReward {
        self.evaluate_shaped(input, 1.0, out)
    }

    /// As [`Self::evaluate`], with every non-task term's weight times `shaping` (the
    /// curriculum's scale).
    pub fn evaluate_shaped(&self, input: &RewardInput, shaping: f32, out: &mut [f32]) -> StepReward {
        let (mut pos, mut neg) = (0.0, 0.0);
        for (t, o) in self.terms.iter().zip(out.iter_mut()) {
            let w = if t.task { t.weight } else { t.weight * shaping };
            *o = w * (t.f)(input) * self.scale;
            if *o >= 0.0 {
                pos += *o;
            } else {
                neg += *o;
            }
        }
        let sum = pos + neg;
        let total = match self.combine {
            Combine::Sum => sum,
            Combine::ClipAtZero => sum.max(0.0),
            Combine::Multiplicative { sigma } => pos * (neg / sigma).exp(),
        };
        StepReward { total, negative_sum: sum < 0.0 }
    }
}
