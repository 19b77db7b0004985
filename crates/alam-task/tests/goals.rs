//! Goal sampling and the experiment protocols of §4.

use alam_robot::{LegKinematics, RobotModel};
use alam_task::goals::{GoalSampling, protocols};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

#[test]
fn training_goals_lie_within_two_metres_at_the_configured_heights() {
    let g = GoalSampling::default();
    let mut rng = StdRng::seed_from_u64(1);
    let mut far: f32 = 0.0;
    for _ in 0..2000 {
        let goal = g.sample(&mut rng, [3.0, -1.0]);
        let d = ((goal.x - 3.0).powi(2) + (goal.y + 1.0).powi(2)).sqrt();
        assert!(d <= 2.0 + 1e-5, "{goal:?}");
        assert!((0.05..=0.5).contains(&goal.z));
        far = far.max(d);
    }
    assert!(far > 1.9, "the whole disc is used");
}

#[test]
fn a_far_share_draws_that_share_over_the_ring_beyond_the_disc_and_zero_leaves_the_draws_alone() {
    let far = GoalSampling { far: 0.25, far_max_distance: 6.0, ..GoalSampling::default() };
    let mut rng = StdRng::seed_from_u64(3);
    let (n, mut beyond, mut farthest) = (4000, 0, 0.0f32);
    for _ in 0..n {
        let goal = far.sample(&mut rng, [1.0, 2.0]);
        let d = ((goal.x - 1.0).powi(2) + (goal.y - 2.0).powi(2)).sqrt();
        assert!(d <= 6.0 + 1e-4, "{goal:?}");
        assert!((0.05..=0.5).contains(&goal.z));
        if d > 2.0 + 1e-4 {
            beyond += 1;
        }
        farthest = farthest.max(d);
    }
    let share = beyond as f32 / n as f32;
    assert!((0.22..0.28).contains(&share), "share beyond the disc {share}");
    assert!(farthest > 5.9, "the whole ring is used: {farthest}");
    // `far = 0` (the paper's reading) makes no extra draw: radius, bearing, height, as before.
    let (mut a, mut b) = (StdRng::seed_from_u64(4), StdRng::seed_from_u64(4));
    for _ in 0..100 {
        let goal = GoalSampling::default().sample(&mut a, [0.0, 0.0]);
        let r = 2.0 * b.random::<f32>().sqrt();
        let t = b.random_range(0.0..std::f32::consts::TAU);
        let z = b.random_range(0.05..0.5);
        assert_eq!(goal, Vector3::new(r * t.cos(), r * t.sin(), z));
    }
}

#[test]
fn the_tracking_protocol_has_2000_goals_in_its_box_and_is_reproducible() {
    let goals = protocols::tracking(2000, 7);
    assert_eq!(goals.len(), 2000);
    assert!(goals.iter().all(|g| g.x.abs() <= 5.0 && g.y.abs() <= 5.0 && (0.2..=0.5).contains(&g.z)));
    assert_eq!(goals, protocols::tracking(2000, 7));
    assert_ne!(goals, protocols::tracking(2000, 8));
}

#[test]
fn shuttle_radial_and_far_protocols_match_the_paper() {
    let s = protocols::shuttle(10, 2.0, 0.25);
    assert_eq!(s.len(), 10);
    assert_eq!((s[0].x, s[1].x, s[9].x), (2.0, -2.0, -2.0));
    let r = protocols::radial(0.25);
    assert_eq!(r.len(), 5 * 12);
    let d: Vec<f32> = r.iter().map(|g| g.xy().norm()).collect();
    assert!((d[0] - 1.0).abs() < 1e-5 && (d[59] - 5.0).abs() < 1e-5);
    let angle = r[1].y.atan2(r[1].x);
    assert!((angle - std::f32::consts::PI / 6.0).abs() < 1e-5, "every 30°");
    let f = protocols::far(100, [0.2, 0.5], 3);
    assert_eq!(f.len(), 20);
    assert_eq!((f[0].0, f[19].0), (0.5, 10.0));
    for (dist, goals) in &f {
        assert_eq!(goals.len(), 100);
        assert!(goals.iter().all(|g| (g.xy().norm() - dist).abs() < 1e-4));
    }
}

#[test]
fn the_reachable_stand_goal_lies_within_the_soft_joint_limits_and_the_drawn_one_does_not() {
    let model = RobotModel::go1();
    for leg in 0..4 {
        let kin = LegKinematics::new(&model, leg);
        let limits = kin.soft_limits(0.95);
        let inside = |q: [f32; 3]| (0..3).all(|k| q[k] >= limits[k][0] && q[k] <= limits[k][1]);
        let mut beyond = 0;
        for k in 0..1000 {
            let t = k as f32 * 0.02;
            let q = kin.inverse_kinematics(protocols::stand_goal(&kin, true, t));
            assert!(inside(q), "leg {leg}, t {t}: {q:?} outside {limits:?}");
            if !inside(kin.inverse_kinematics(protocols::stand_goal(&kin, false, t))) {
                beyond += 1;
            }
        }
        assert!(beyond > 200, "leg {leg}: the drawn path is beyond the limits in only {beyond} of 1000 steps");
    }
}

#[test]
fn the_stand_path_stays_inside_the_reach_sphere() {
    let kin = LegKinematics::new(&RobotModel::go1(), 0);
    let hip = kin.hip_position() + Vector3::new(0.0, 0.0, 0.3);
    for k in 0..500 {
        let g =
            protocols::stand_path(hip, kin.max_reach(), 1.0, -1.0, protocols::STAND_ELEVATION_DRAWN, k as f32 * 0.02);
        assert!((g - hip).norm() <= kin.max_reach() + 1e-5);
        assert!(g.x >= hip.x - 1e-6 && g.y <= hip.y + 1e-6, "front-right quarter of the sphere");
    }
}
