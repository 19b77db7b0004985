//! Hand-computed values of the balance geometry, the projection, every reward term of Tables
//! 2 and 3, the action composition and leg selection.

use alam_robot::{LegKinematics, RobotModel, default_joint_pose};
use alam_sim::{RobotState, center_of_pressure};
use alam_task::actions::{CommandRanges, compose_targets, select_locomotion_action};
use alam_task::geometry::{ReachSphere, centroid_of_feet, gravitational_moment, smallest_height_triangle};
use alam_task::legs::{LegName, LegSelection, LegSelector, leg_states};
use alam_task::rewards::{self, Balance, Combine, GoalInput, RewardConstants, RewardInput, RewardSet, TrackingKernel};
use nalgebra::{UnitQuaternion, Vector2, Vector3};

fn v(x: f32, y: f32, z: f32) -> Vector3<f32> {
    Vector3::new(x, y, z)
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

macro_rules! assert_close {
    ($a:expr, $b:expr) => {
        assert!(close($a, $b, 1e-5), "{} = {} ≠ {}", stringify!($a), $a, $b)
    };
}

/// Feet of a standing Go1 (FR, FL, RR, RL), world frame.
fn feet() -> [Vector3<f32>; 4] {
    [v(0.2, -0.1, 0.02), v(0.2, 0.1, 0.02), v(-0.2, -0.1, 0.02), v(-0.2, 0.1, 0.02)]
}

#[test]
fn centroid_of_three_locomotion_feet() {
    let cof = centroid_of_feet(&feet(), &leg_states(Some(0))).unwrap();
    assert_close!(cof.x, (0.2 - 0.2 - 0.2) / 3.0);
    assert_close!(cof.y, (0.1 - 0.1 + 0.1) / 3.0);
    let all = centroid_of_feet(&feet(), &leg_states(None)).unwrap();
    assert!(all.norm() < 1e-6);
}

#[test]
fn gravitational_moment_vanishes_above_the_pivot_and_grows_with_offset() {
    let (m, g) = (12.0, 9.81);
    let pivot = Vector2::new(0.1, -0.05);
    let above = gravitational_moment(pivot, v(0.1, -0.05, 0.3), m, g);
    assert!(above.norm() < 1e-5, "{above:?}");
    // CoM 2 cm ahead: r = (0.02, 0, h), F = (0, 0, −mg) ⇒ M = (0, +0.02·m·g, 0).
    let ahead = gravitational_moment(pivot, v(0.12, -0.05, 0.3), m, g);
    assert_close!(ahead.y, 0.02 * m * g);
    assert!(ahead.x.abs() < 1e-5 && ahead.z.abs() < 1e-5);
    // CoM 3 cm to the left: r = (0, 0.03, h) ⇒ M = (−0.03·m·g, 0, 0).
    let left = gravitational_moment(pivot, v(0.1, -0.02, 0.3), m, g);
    assert_close!(left.x, -0.03 * m * g);
    assert!(left.y.abs() < 1e-5);
    // Height does not matter for a vertical force.
    let high = gravitational_moment(pivot, v(0.12, -0.05, 0.9), m, g);
    assert_close!(high.norm(), ahead.norm());
}

#[test]
fn centre_of_pressure_moves_toward_the_loaded_foot_and_differs_from_the_cof() {
    let f = feet();
    let even = [v(0.0, 0.0, 30.0); 4];
    let uneven = [v(0.0, 0.0, 90.0), v(0.0, 0.0, 10.0), v(0.0, 0.0, 10.0), v(0.0, 0.0, 10.0)];
    let cop_even = center_of_pressure(&f, &even, &[true; 4]).unwrap();
    assert!(cop_even.xy().norm() < 1e-6);
    let cop = center_of_pressure(&f, &uneven, &[true; 4]).unwrap();
    // (90·(0.2, −0.1) + 10·(0.2, 0.1) + 10·(−0.2, −0.1) + 10·(−0.2, 0.1)) / 120
    assert_close!(cop.x, (18.0 + 2.0 - 2.0 - 2.0) / 120.0);
    assert_close!(cop.y, (-9.0 + 1.0 - 1.0 + 1.0) / 120.0);
    let cof = centroid_of_feet(&f, &leg_states(None)).unwrap();
    assert!((cop.xy() - cof).norm() > 0.1);
    assert!(center_of_pressure(&f, &uneven, &[false; 4]).is_none());
}

/// Distance from p to the line through a and b.
fn line_distance(p: Vector2<f32>, a: Vector2<f32>, b: Vector2<f32>) -> f32 {
    ((b - a).perp(&(p - a)) / (b - a).norm()).abs()
}

#[test]
fn feet_area_picks_the_smallest_height_triangle_of_an_asymmetric_triangle() {
    // FR lifted; FL, RR, RL form an asymmetric triangle.
    let f = [v(0.3, -0.2, 0.1), v(0.3, 0.1, 0.02), v(-0.2, -0.15, 0.02), v(-0.1, 0.2, 0.02)];
    let legs = leg_states(Some(0));
    let t = smallest_height_triangle(&f, &legs).unwrap();
    let (a, b, c) = (f[1].xy(), f[2].xy(), f[3].xy());
    let cof = (a + b + c) / 3.0;
    let edges = [(a, b), (b, c), (c, a)];
    let heights: Vec<f32> = edges.iter().map(|(p, q)| line_distance(cof, *p, *q)).collect();
    let (k, h) = heights.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1)).unwrap();
    assert_close!(t.height, *h);
    let (p, q) = edges[k];
    assert_close!(t.area, 0.5 * (q - p).norm() * h);
    // The centroid splits a triangle into three of equal area: each a third of the whole.
    let whole = 0.5 * (b - a).perp(&(c - a)).abs();
    assert_close!(t.area, whole / 3.0);
    // Reward below saturation: w_A · (exp(A/σ_a) − 1).
    let state = RobotState { foot_pos_world: f, ..RobotState::default() };
    let r = term_value(&state, legs, rewards::feet_area);
    assert_close!(r, (t.area / 0.05).exp() - 1.0);
}

#[test]
fn feet_area_of_a_quadrilateral_uses_the_nearest_edge_and_saturates() {
    let t = smallest_height_triangle(&feet(), &leg_states(None)).unwrap();
    // 0.4 × 0.2 rectangle, CoF at the centre: nearest edges are the long sides, 0.1 away.
    assert_close!(t.height, 0.1);
    assert_close!(t.area, 0.5 * 0.4 * 0.1);
    let wide = [v(1.0, -1.0, 0.0), v(1.0, 1.0, 0.0), v(-1.0, -1.0, 0.0), v(-1.0, 1.0, 0.0)];
    let state = RobotState { foot_pos_world: wide, ..RobotState::default() };
    assert_eq!(term_value(&state, leg_states(None), rewards::feet_area), 1.0);
    let set = RewardSet::new(
        rewards::locomotion_terms(rewards::Balance::Cof).into_iter().filter(|t| t.name == "feet_area").collect(),
        &Default::default(),
        None,
        Combine::Sum,
        "x",
    )
    .unwrap();
    let mut out = [0.0];
    let consts = RewardConstants::default();
    assert_close!(set.evaluate(&input(&state, leg_states(None), &consts), &mut out).total, 0.2);
}

#[test]
fn projection_keeps_inside_goals_and_puts_outside_ones_on_the_ray() {
    let s = ReachSphere { center: v(0.19, -0.13, 0.0), radius: 0.43 };
    let inside = v(0.3, -0.2, -0.2);
    assert_eq!(s.projected_goal(inside), inside);
    let outside = v(2.0, 1.0, 0.4);
    let p = s.projected_goal(outside);
    assert_close!((p - s.center).norm(), 0.43);
    let (d_goal, d_proj) = ((outside - s.center).normalize(), (p - s.center).normalize());
    assert!((d_goal - d_proj).norm() < 1e-6, "on the hip→goal ray");
}

fn input<'a>(s: &'a RobotState, legs: [bool; 4], k: &'a RewardConstants) -> RewardInput<'a> {
    static ZERO_QD: [f32; 12] = [0.0; 12];
    static A0: [f32; 12] = [0.0; 12];
    RewardInput {
        state: s,
        prev_qd: &ZERO_QD,
        prev_base_vel: (Vector3::zeros(), Vector3::zeros()),
        actions: [&A0, &A0, &A0],
        command: [0.0; 3],
        legs,
        cof_velocity: Vector3::zeros(),
        goal: None,
        prev_vhip_angle: [0.0; 2],
        feet_air_time: [0.0; 4],
        first_contact: [false; 4],
        manipulation_foot_lifted: false,
        dt: 0.02,
        k,
    }
}

fn term_value(s: &RobotState, legs: [bool; 4], f: rewards::TermFn) -> f32 {
    let k = RewardConstants::default();
    f(&input(s, legs, &k))
}

/// A state with every field set to something known.
fn known_state() -> RobotState {
    let mut s = RobotState {
        base_position: v(0.0, 0.0, 0.3),
        base_orientation: UnitQuaternion::from_euler_angles(0.01, -0.02, 0.3),
        base_lin_vel: v(0.5, -0.1, 0.05),
        base_ang_vel: v(0.2, -0.1, 0.4),
        foot_pos_world: feet(),
        com_world: v(0.03, 0.0, 0.25),
        total_mass: 12.0,
        ..RobotState::default()
    };
    for j in 0..12 {
        s.qd[j] = 0.1 * j as f32;
        s.torques[j] = 1.0 + j as f32;
    }
    s.foot_contact = [true, true, false, true];
    s.foot_force = [v(3.0, 4.0, 12.0), v(0.0, 0.0, 20.0), v(0.0, 0.0, 0.0), v(0.0, 0.0, 30.0)];
    s.foot_vel_world = [v(0.2, 0.0, 0.0), v(0.01, 0.0, 0.0), v(0.5, 0.0, 0.0), v(0.0, 0.05, 0.0)];
    s.foot_ang_vel_world = [Vector3::zeros(), v(0.0, 4.0, 0.0), Vector3::zeros(), Vector3::zeros()];
    s.body_contact.thigh[2] = true;
    s.body_contact.calf[0] = true;
    s.joint_beyond_soft_limit[0] = true;
    s.joint_beyond_soft_limit[4] = true;
    s.center_of_pressure = center_of_pressure(&s.foot_pos_world, &s.foot_force, &s.foot_contact);
    s
}

#[test]
fn every_locomotion_term_at_a_known_input() {
    let s = known_state();
    let k = RewardConstants::default();
    let legs = leg_states(Some(2)); // RR is the manipulation leg
    let prev_qd: [f32; 12] = std::array::from_fn(|j| 0.1 * j as f32 - 0.02);
    let a: [f32; 12] = std::array::from_fn(|j| 0.1 * j as f32);
    let a1 = [0.05; 12];
    let a2 = [0.0; 12];
    let r = RewardInput {
        prev_qd: &prev_qd,
        actions: [&a, &a1, &a2],
        command: [0.6, 0.0, 0.2],
        cof_velocity: v(0.4, 0.1, 0.0),
        ..input(&s, legs, &k)
    };
    let e = |x: f32| x.exp();
    assert_close!(rewards::lin_vel_xy_tracking(&r), e(-(0.1f32 * 0.1 + 0.1 * 0.1).sqrt() / 0.25));
    assert_close!(rewards::yaw_rate_tracking(&r), e(-0.2 / 0.25));
    assert_close!(rewards::cof_vel_tracking(&r), e(-(0.2f32 * 0.2 + 0.1 * 0.1).sqrt() / 0.25));
    let (roll, pitch) = s.roll_pitch();
    assert_close!(rewards::orientation(&r), e(-(roll * roll + pitch * pitch).sqrt() / 0.02));
    assert_close!(rewards::lin_vel_z(&r), 0.05 * 0.05);
    assert_close!(rewards::ang_vel_xy(&r), 0.2 * 0.2 + 0.1 * 0.1);
    // q̈ = 0.02 / 0.02 = 1 rad/s² on each of the 9 locomotion joints.
    assert_close!(rewards::locomotion_joint_acc(&r), 3.0);
    let loco: Vec<usize> = (0..12).filter(|j| j / 3 != 2).collect();
    assert_close!(rewards::torques(&r), loco.iter().map(|&j| s.torques[j].powi(2)).sum::<f32>().sqrt());
    assert_close!(rewards::joint_power(&r), loco.iter().map(|&j| s.qd[j] * s.torques[j]).sum::<f32>().abs());
    assert_close!(rewards::action_rate(&r), (0..12).map(|j| (a[j] - 0.05).powi(2)).sum::<f32>().sqrt());
    assert_close!(rewards::action_smoothness(&r), (0..12).map(|j| (a[j] - 0.1).powi(2)).sum::<f32>().sqrt());
    assert_close!(rewards::soft_contact(&r), 13.0 + 20.0 + 30.0);
    // FR slides at 0.2 m/s, FL spins at 4 rad/s, RR slides but is in the air, RL is still.
    assert_eq!(rewards::feet_slip(&r), 2.0);
    assert_eq!(rewards::collision(&r), 2.0);
    assert_eq!(rewards::joint_limits(&r), 2.0);
    // The trunk at 0.3 m is above the 0.28 m target; at 0.2 m it is 8 cm below.
    assert_eq!(rewards::base_height(&r), 0.0);
    let low = RobotState { base_position: v(0.0, 0.0, 0.2), ..s.clone() };
    assert_close!(rewards::base_height(&input(&low, legs, &k)), 0.08);
    // Balance: CoF of FR, FL, RL; M_g = m·g·‖CoM_xy − CoF‖.
    let cof = centroid_of_feet(&s.foot_pos_world, &legs).unwrap();
    let d = (s.com_world.xy() - cof).norm();
    assert_close!(rewards::gravitational_moment(&r), e(-12.0 * 9.81 * d / 10.0));
    let cop = s.center_of_pressure.unwrap();
    let d_cop = (s.com_world.xy() - cop.xy()).norm();
    assert_close!(rewards::gravitational_moment_cop(&r), e(-12.0 * 9.81 * d_cop / 10.0));
    assert!((rewards::gravitational_moment(&r) - rewards::gravitational_moment_cop(&r)).abs() > 1e-3);
}

#[test]
fn baseline_terms_at_a_known_input() {
    let s = known_state();
    let k = RewardConstants::default();
    let r = RewardInput { command: [0.6, 0.0, 0.2], prev_vhip_angle: [0.1, 0.05], ..input(&s, leg_states(None), &k) };
    // VHIP angle: between z and CoP→CoM.
    let cop = s.center_of_pressure.unwrap();
    let w = s.com_world - cop;
    let angle = w.xy().norm().atan2(w.z);
    assert_close!(rewards::vhip_angle(&r), angle);
    assert_close!(rewards::vhip_angle_acc(&r), ((angle - 0.2 + 0.05) / (0.02 * 0.02)).powi(2));
    // Support polygon of FR, FL, RL (in contact): the largest CoM distance to an edge.
    let (a, b, c) = (s.foot_pos_world[0].xy(), s.foot_pos_world[1].xy(), s.foot_pos_world[3].xy());
    let p = s.com_world.xy();
    let dmax = [line_distance(p, a, b), line_distance(p, b, c), line_distance(p, c, a)].into_iter().fold(0.0, f32::max);
    assert_close!(rewards::support_edge_distance(&r), dmax);
    // legged_gym squared-error tracking.
    assert_close!(rewards::naive_lin_vel_tracking(&r), (-(0.01f32 + 0.01) / 0.25).exp());
    assert_close!(rewards::naive_ang_vel_tracking(&r), (-(0.04f32) / 0.25).exp());
    assert_close!(rewards::naive_torques(&r), (1..=12).map(|t| (t * t) as f32).sum::<f32>());
    let air =
        RewardInput { feet_air_time: [0.7, 0.2, 0.0, 0.0], first_contact: [true, true, false, false], ..r.clone() };
    assert_close!(rewards::naive_feet_air_time(&air), 0.2 - 0.3);
}

#[test]
fn every_manipulation_term_at_a_known_input() {
    let s = known_state();
    let k = RewardConstants::default();
    let a = [0.1, -0.2, 0.3, 0.5, 0.0, -0.1];
    let a1 = [0.0; 6];
    let a2 = [0.1; 6];
    let prev_qd = [0.0; 12];
    let goal =
        GoalInput { goal: v(1.0, 0.5, 0.0), projected: v(0.4, 0.1, 0.0), foot: v(0.3, 0.1, -0.1), prev_distance: 0.9 };
    let r = RewardInput {
        prev_qd: &prev_qd,
        prev_base_vel: (v(0.4, -0.1, 0.05), v(0.2, -0.1, 0.3)),
        actions: [&a, &a1, &a2],
        goal: Some(goal),
        ..input(&s, leg_states(Some(0)), &k)
    };
    assert_close!(rewards::goal_tracking(&r), (-(goal.goal - goal.foot).norm() / 0.25).exp());
    assert_close!(rewards::projected_goal_tracking(&r), (-(goal.projected - goal.foot).norm() / 0.25).exp());
    assert_close!(rewards::action_magnitude(&r), a.iter().map(|x| x * x).sum::<f32>().sqrt());
    assert_close!(rewards::action_rate(&r), a.iter().map(|x| x * x).sum::<f32>().sqrt());
    assert_close!(rewards::action_smoothness(&r), a.iter().map(|x| (x + 0.1f32).powi(2)).sum::<f32>().sqrt());
    // v̇ = (0.1, 0, 0) / 0.02 = (5, 0, 0); θ̈ = (0, 0, 0.1) / 0.02 = (0, 0, 5).
    assert_close!(rewards::base_lin_acc(&r), 25.0);
    assert_close!(rewards::base_ang_acc(&r), 25.0);
    assert_eq!(rewards::collision(&r), 2.0);
    assert_eq!(rewards::joint_limits(&r), 2.0);
    assert_close!(rewards::joint_vel(&r), (0..12).map(|j| (0.1 * j as f32).powi(2)).sum::<f32>().sqrt());
    assert_close!(rewards::joint_acc_norm(&r), (0..12).map(|j| (0.1 * j as f32 / 0.02).powi(2)).sum::<f32>().sqrt());
    // ‖G_B − r̂_B‖ = ‖(0.7, 0.4, 0.1)‖ = 0.8124: 0.0876 m closer than a step ago, 0.02 s.
    assert_close!(rewards::goal_progress(&r), (0.9 - (goal.goal - goal.foot).norm()) / 0.02);
    // The whole set: weighted, dt-scaled, summed, one value per term.
    let set =
        RewardSet::new(rewards::manipulation_terms(), &Default::default(), Some(0.02), Combine::Sum, "x").unwrap();
    let mut out = vec![0.0; set.len()];
    let total = set.evaluate(&r, &mut out).total;
    assert_close!(total, out.iter().sum::<f32>());
    let names: Vec<_> = set.names().collect();
    let i = names.iter().position(|n| *n == "projected_goal_tracking").unwrap();
    assert_close!(out[i], 5.0 * 0.02 * rewards::projected_goal_tracking(&r));
}

#[test]
fn unknown_reward_weights_are_named() {
    let mut w = std::collections::BTreeMap::new();
    w.insert("gravity_moment".to_string(), 1.0);
    let err = RewardSet::new(
        rewards::locomotion_terms(rewards::Balance::Cof),
        &w,
        None,
        Combine::Sum,
        "locomotion_rewards.weights",
    )
    .unwrap_err();
    assert!(err.contains("locomotion_rewards.weights.gravity_moment") && err.contains("gravitational_moment"), "{err}");
}

#[test]
fn the_manipulation_legs_locomotion_action_never_reaches_its_targets() {
    let q0 = default_joint_pose();
    let legs = leg_states(Some(1));
    let manip = [0.1, 0.9, -1.9];
    let mut a = [0.3; 12];
    let t1 = compose_targets(&a, &legs, 0.25, &q0, Some((1, manip)));
    a[3..6].copy_from_slice(&[100.0, -100.0, 55.0]);
    let t2 = compose_targets(&a, &legs, 0.25, &q0, Some((1, manip)));
    assert_eq!(t1, t2);
    assert_eq!(&t1[3..6], &manip);
    for j in (0..12).filter(|j| j / 3 != 1) {
        assert_close!(t1[j], 0.25 * 0.3 + q0[j]);
    }
    let masked = select_locomotion_action(&a, &legs);
    assert_eq!(&masked[3..6], &[0.0; 3]);
    assert_eq!(masked[0], 0.3);
}

#[test]
fn base_commands_scale_and_clamp_to_their_ranges() {
    let c = CommandRanges::default();
    assert_eq!(c.command_from_action(&[1.0, -1.0, 0.5], 0.0), [1.0, -0.6, 0.5]);
    assert_eq!(c.command_from_action(&[7.0, 0.0, -9.0], 0.0), [1.0, 0.0, -1.0]);
}

#[test]
fn the_planar_command_limit_cuts_the_box_corners_only() {
    let c = CommandRanges::default();
    // Inside the limit: as without it.
    assert_eq!(c.command_from_action(&[0.6, -0.7, 0.5], 1.0), c.command_from_action(&[0.6, -0.7, 0.5], 0.0));
    // On an axis the full range stays reachable; yaw is never capped.
    assert_eq!(c.command_from_action(&[3.0, 0.0, -9.0], 1.0), [1.0, 0.0, -1.0]);
    // A saturated corner (-1, -0.6) comes back onto the inscribed ellipse, direction kept.
    let [vx, vy, _] = c.command_from_action(&[-5.0, -5.0, 0.0], 1.0);
    assert_close!(vx, -std::f32::consts::FRAC_1_SQRT_2);
    assert_close!(vy, -0.6 * std::f32::consts::FRAC_1_SQRT_2);
    assert_close!((vx / 1.0).hypot(vy / 0.6), 1.0);
}

#[test]
fn leg_selection_picks_the_nearest_hip_and_holds_inside_the_hysteresis_band() {
    let model = RobotModel::go1();
    let hips: [Vector3<f32>; 4] = std::array::from_fn(|l| LegKinematics::new(&model, l).hip_position());
    let mut sel = LegSelector::new(LegSelection::Nearest, 0.05);
    assert_eq!(sel.select(&hips, v(1.0, -0.5, 0.0)), 0, "front right");
    assert_eq!(sel.select(&hips, v(-1.0, 0.6, 0.0)), 3, "rear left");
    // On the x axis ahead: FR and FL hips are equidistant; a goal slightly to the right of
    // centre stays with the current leg (FL after this) until it is 5 cm nearer to FR.
    assert_eq!(sel.select(&hips, v(0.8, 0.3, 0.0)), 1);
    assert_eq!(sel.select(&hips, v(0.8, -0.02, 0.0)), 1, "inside the band: no flip");
    assert_eq!(sel.select(&hips, v(0.8, -0.3, 0.0)), 1, "4 cm nearer FR: still inside the band");
    assert_eq!(sel.select(&hips, v(0.8, -0.6, 0.0)), 0, "6.5 cm nearer FR: beyond the band, flips");
    let mut fixed = LegSelector::new(LegSelection::Fixed(LegName(0)), 0.05);
    assert_eq!(fixed.select(&hips, v(-2.0, 1.0, 0.0)), 0);
}

#[test]
fn the_three_ways_to_combine_terms() {
    // Two terms: +0.3 (a task term) and −0.5 (penalty-like), weighted.
    let terms = vec![
        rewards::Term { name: "p", weight: 0.3, f: |_| 1.0, task: true, source: "test", constant: None },
        rewards::Term { name: "n", weight: -0.5, f: |_| 1.0, task: false, source: "test", constant: None },
    ];
    let s = known_state();
    let k = RewardConstants::default();
    let r = input(&s, leg_states(None), &k);
    let mut out = [0.0; 2];
    let eval =
        |c| RewardSet::new(terms.clone(), &Default::default(), None, c, "x").unwrap().evaluate(&r, &mut [0.0; 2]);
    assert_close!(eval(Combine::Sum).total, -0.2);
    assert_eq!(eval(Combine::ClipAtZero).total, 0.0);
    assert_close!(eval(Combine::Multiplicative { sigma: 0.25 }).total, 0.3 * (-2.0f32).exp());
    assert!(eval(Combine::Sum).negative_sum && eval(Combine::Multiplicative { sigma: 0.25 }).negative_sum);
    // The logged values are the weighted terms whatever the combination.
    RewardSet::new(terms.clone(), &Default::default(), None, Combine::ClipAtZero, "x").unwrap().evaluate(&r, &mut out);
    assert_eq!(out, [0.3, -0.5]);
    // The curriculum's shaping scale weighs the non-task terms only.
    let shaped =
        RewardSet::new(terms, &Default::default(), None, Combine::Sum, "x").unwrap().evaluate_shaped(&r, 0.1, &mut out);
    assert_close!(out[1], -0.05);
    assert_eq!(out[0], 0.3);
    assert_close!(shaped.total, 0.25);
}

#[test]
fn manipulation_joint_penalties_count_the_manipulation_leg_only_when_asked() {
    // FR (leg 0) is the manipulation leg; joints 0 and 4 (FR hip, FL thigh) beyond their limits.
    let s = known_state();
    let legs = leg_states(Some(0));
    let all = RewardConstants::default();
    let only = RewardConstants { manipulation_leg_only: true, ..RewardConstants::default() };
    let prev_qd = [0.0; 12];
    let (r_all, r_only) = (
        RewardInput { prev_qd: &prev_qd, ..input(&s, legs, &all) },
        RewardInput { prev_qd: &prev_qd, ..input(&s, legs, &only) },
    );
    let fr = |f: fn(usize) -> f32| (0..3).map(|j| f(j).powi(2)).sum::<f32>().sqrt();
    assert_close!(rewards::joint_vel(&r_only), fr(|j| 0.1 * j as f32));
    assert_close!(rewards::joint_acc_norm(&r_only), fr(|j| 0.1 * j as f32 / 0.02));
    assert_eq!(rewards::joint_limits(&r_only), 1.0);
    assert_eq!(rewards::joint_limits(&r_all), 2.0, "the paper's reading counts every joint");
    assert!(rewards::joint_vel(&r_all) > rewards::joint_vel(&r_only));
}

#[test]
fn locomotion_penalties_skip_the_manipulation_leg_unless_asked() {
    let mut s = known_state();
    // RR (leg 2) is the manipulation leg: in contact, slipping, its knee beyond its limit.
    s.foot_contact[2] = true;
    s.foot_force[2] = v(0.0, 0.0, 40.0);
    s.foot_vel_world[2] = v(1.0, 0.0, 0.0);
    s.joint_beyond_soft_limit[8] = true;
    let legs = leg_states(Some(2));
    let only = RewardConstants::default();
    let all = RewardConstants { locomotion_legs_only: false, ..RewardConstants::default() };
    let (r_only, r_all) = (input(&s, legs, &only), input(&s, legs, &all));
    assert_close!(rewards::soft_contact(&r_all) - rewards::soft_contact(&r_only), 40.0);
    assert_eq!(rewards::feet_slip(&r_all) - rewards::feet_slip(&r_only), 1.0);
    assert_eq!(rewards::locomotion_joint_limits(&r_all) - rewards::locomotion_joint_limits(&r_only), 1.0);
    assert_eq!(rewards::joint_limits(&r_only), 3.0, "Table 3's count is every joint's");
    assert!(rewards::torques(&r_all) > rewards::torques(&r_only));
}

#[test]
fn the_squared_tracking_kernel_is_legged_gyms_and_air_time_counts_locomotion_feet_only() {
    let s = known_state();
    let k = RewardConstants { tracking_kernel: TrackingKernel::Squared, ..RewardConstants::default() };
    let legs = leg_states(Some(2));
    let r = RewardInput { command: [0.6, 0.0, 0.2], cof_velocity: v(0.4, 0.1, 0.0), ..input(&s, legs, &k) };
    let e = |x: f32| x.exp();
    assert_close!(rewards::lin_vel_xy_tracking(&r), e(-(0.1f32 * 0.1 + 0.1 * 0.1) / 0.25));
    assert_close!(rewards::yaw_rate_tracking(&r), e(-0.2 * 0.2 / 0.25));
    assert_close!(rewards::cof_vel_tracking(&r), e(-(0.2f32 * 0.2 + 0.1 * 0.1) / 0.25));
    // FR lands after 0.7 s, the manipulation foot RR after 0.9 s: only FR counts.
    let r = RewardInput { feet_air_time: [0.7, 0.0, 0.9, 0.0], first_contact: [true, false, true, false], ..r };
    assert_close!(rewards::naive_feet_air_time(&r), 0.2);
    // Table 2's set carries the term at weight 0 (the paper's reading).
    let term = rewards::locomotion_terms(Balance::Cof).into_iter().find(|t| t.name == "feet_air_time").unwrap();
    assert_eq!(term.weight, 0.0);
}

#[test]
fn the_manipulation_foot_counts_on_the_ground_only_once_lifted() {
    let s = known_state(); // feet FR, FL and RL on the ground, RR in the air
    let k = RewardConstants::default();
    let at = |leg: usize, lifted: bool| {
        rewards::manipulation_foot_contact(&RewardInput {
            manipulation_foot_lifted: lifted,
            ..input(&s, leg_states(Some(leg)), &k)
        })
    };
    assert_eq!(at(0, true), 1.0, "FR lifted, yet on the ground");
    assert_eq!(at(0, false), 0.0, "FR still holds its stance");
    assert_eq!(at(2, true), 0.0, "RR is in the air");
    assert_eq!(rewards::manipulation_foot_contact(&input(&s, leg_states(None), &k)), 0.0, "four legs");
}

#[test]
fn stand_feet_motion_counts_the_locomotion_feet_at_zero_command_only() {
    let s = known_state(); // horizontal foot speeds FR 0.2, FL 0.01, RR 0.5, RL 0.05 m/s
    let k = RewardConstants::default();
    let at = |legs, command| rewards::stand_feet_motion(&RewardInput { command, ..input(&s, legs, &k) });
    assert_close!(at(leg_states(None), [0.0; 3]), 0.76);
    // RR is the manipulation leg: FR, FL and RL count.
    assert_close!(at(leg_states(Some(2)), [0.0; 3]), 0.26);
    assert_eq!(at(leg_states(None), [0.05, 0.0, 0.05]), 0.0, "a drawn command near zero is not a zero command");
    assert_eq!(at(leg_states(None), [0.5, 0.0, 0.0]), 0.0);
    let term = rewards::locomotion_terms(Balance::Cof).into_iter().find(|t| t.name == "stand_feet_motion").unwrap();
    assert_eq!(term.weight, 0.0, "the paper's set has no such term");
}
