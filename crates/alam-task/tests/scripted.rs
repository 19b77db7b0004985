//! The scripted manipulation leg of locomotion training and the curriculum that grows its reach.

use alam_robot::{LegKinematics, RobotModel};
use alam_task::curriculum::{Curriculum, Schedule};
use alam_task::scripted::{GoalSpread, ScriptedLeg, ScriptedLegConfig, ScriptedLegModel, random_foot_goal};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

#[test]
fn scripted_targets_stay_inside_the_soft_limits_and_change_by_a_bounded_step() {
    let model = RobotModel::go1();
    let spread = ScriptedLegConfig {
        reach_fraction: 1.0,
        uniform_in: GoalSpread::Radius,
        dwell_seconds: [0.0, 3.0],
        ..ScriptedLegConfig::default()
    };
    let dt = 0.02;
    let mut rng = StdRng::seed_from_u64(7);
    for (cfg, leg) in [ScriptedLegConfig::default(), spread].iter().flat_map(|c| (0..4).map(move |l| (c, l))) {
        let kin = LegKinematics::new(&model, leg);
        let limits = kin.soft_limits(0.9);
        let model = ScriptedLegModel { kin: &kin, limits };
        // Minimum jerk moves at most 1.875 × (distance / duration) per second.
        let bound: [f32; 3] =
            std::array::from_fn(|k| 1.875 * (limits[k][1] - limits[k][0]) * dt / cfg.move_seconds[0] + 1e-5);
        for trial in 0..200 {
            // Start anywhere, even outside the limits (a reset pose may be): the first target is clamped.
            let q: [f32; 3] = std::array::from_fn(|k| rng.random_range(limits[k][0] - 0.3..limits[k][1] + 0.3));
            let foot = kin.foot_position(q);
            let scale = [0.0, 0.1, 0.5, 1.0][trial % 4];
            let mut script = ScriptedLeg::new(q, foot, &model, cfg, &mut rng);
            let mut prev: Option<[f32; 3]> = None;
            for step in 0..400 {
                let t = script.step(dt, &model, cfg, scale, &mut rng);
                for k in 0..3 {
                    assert!(
                        t[k] >= limits[k][0] && t[k] <= limits[k][1],
                        "leg {leg} trial {trial} step {step}: joint {k} target {} outside {:?}",
                        t[k],
                        limits[k]
                    );
                    if let Some(p) = prev {
                        let d = (t[k] - p[k]).abs();
                        assert!(
                            d <= bound[k],
                            "leg {leg} trial {trial} step {step}: joint {k} moved {d} > {}",
                            bound[k]
                        );
                    }
                }
                prev = Some(t);
            }
        }
    }
}

#[test]
fn the_foot_holds_its_stance_before_it_moves_and_a_zero_reach_keeps_it_there() {
    let model = RobotModel::go1();
    let kin = LegKinematics::new(&model, 0);
    let leg = ScriptedLegModel { kin: &kin, limits: kin.soft_limits(0.9) };
    let cfg = ScriptedLegConfig { hold_seconds: [1.0, 1.0], ..ScriptedLegConfig::default() };
    let q = [0.0, 0.8, -1.5];
    let mut rng = StdRng::seed_from_u64(1);
    let mut script = ScriptedLeg::new(q, kin.foot_position(q), &leg, &cfg, &mut rng);
    for _ in 0..49 {
        assert_eq!(script.step(0.02, &leg, &cfg, 1.0, &mut rng), q, "held for 1 s");
    }
    let mut moved = 0.0f32;
    for _ in 0..100 {
        let t = script.step(0.02, &leg, &cfg, 1.0, &mut rng);
        moved = moved.max((0..3).map(|k| (t[k] - q[k]).abs()).fold(0.0, f32::max));
    }
    assert!(moved > 0.05, "then moves: {moved}");
    // At reach scale 0 every goal is the stance foot: the targets stay (within IK round-off) at q.
    let mut still = ScriptedLeg::new(q, kin.foot_position(q), &leg, &cfg, &mut rng);
    for _ in 0..300 {
        let t = still.step(0.02, &leg, &cfg, 0.0, &mut rng);
        assert!((0..3).all(|k| (t[k] - q[k]).abs() < 1e-3), "{t:?} vs {q:?}");
    }
}

#[test]
fn the_foot_dwells_at_each_goal_for_dwell_seconds() {
    let model = RobotModel::go1();
    let kin = LegKinematics::new(&model, 2);
    let leg = ScriptedLegModel { kin: &kin, limits: kin.soft_limits(0.9) };
    let cfg = ScriptedLegConfig {
        hold_seconds: [0.0, 0.0],
        move_seconds: [0.5, 0.5],
        dwell_seconds: [1.0, 1.0],
        ..ScriptedLegConfig::default()
    };
    let q = [0.0, 0.8, -1.5];
    let mut rng = StdRng::seed_from_u64(4);
    let mut script = ScriptedLeg::new(q, kin.foot_position(q), &leg, &cfg, &mut rng);
    // Step k (from 1) has run (k − 1) × 20 ms of its move: 0.5 s to the goal by step 26, then
    // held for 1 s, a new goal at step 76.
    let targets: Vec<[f32; 3]> = (0..110).map(|_| script.step(0.02, &leg, &cfg, 1.0, &mut rng)).collect();
    let goal = targets[26];
    assert!((0..3).any(|k| (goal[k] - q[k]).abs() > 0.05), "it moved to a goal: {goal:?}");
    for (k, t) in targets.iter().enumerate().take(75).skip(26) {
        assert_eq!(*t, goal, "step {}: held at the goal", k + 1);
    }
    let later = targets[109];
    assert!((0..3).any(|k| (later[k] - goal[k]).abs() > 0.01), "then on to the next: {later:?}");
    let bad = ScriptedLegConfig { dwell_seconds: [2.0, 1.0], ..cfg };
    assert!(bad.validate().unwrap_err().contains("scripted_leg.dwell_seconds"));
}

#[test]
fn a_radius_spread_folds_the_leg_beside_the_hip_as_often_as_it_stretches_it() {
    let model = RobotModel::go1();
    let mut rng = StdRng::seed_from_u64(5);
    for leg in 0..4 {
        let kin = LegKinematics::new(&model, leg);
        let (hip, reach) = (kin.hip_position(), kin.max_reach());
        let share_near = |cfg: &ScriptedLegConfig, rng: &mut StdRng| {
            let n = 4000;
            let near = (0..n).filter(|_| (random_foot_goal(&kin, cfg, rng) - hip).norm() < 0.25 * reach).count();
            near as f32 / n as f32
        };
        let full = ScriptedLegConfig { reach_fraction: 1.0, own_quadrant: true, ..ScriptedLegConfig::default() };
        let volume = share_near(&full, &mut rng);
        let radius = share_near(&ScriptedLegConfig { uniform_in: GoalSpread::Radius, ..full }, &mut rng);
        // Uniform in the ball: 0.25³ ≈ 1.6 % within a quarter of the reach; in radius 25 %,
        // more once min_z and the quadrant have turned away goals, most of them far ones.
        assert!(volume < 0.05, "leg {leg}: volume {volume}");
        assert!((0.25..0.5).contains(&radius), "leg {leg}: radius {radius}");
    }
}

#[test]
fn the_curriculum_ramps_the_reach_and_the_shaping_with_progress() {
    let c = Curriculum {
        reach_ramp: [0.2, 0.6],
        reach_start: 0.1,
        shaping_ramp: [0.0, 0.5],
        shaping_start: 0.2,
        shaping_end: 1.0,
        four_leg_ramp: [0.1, 0.3],
        zero_command_ramp: [0.5, 0.7],
        speed_ramp: [0.1, 0.5],
        speed_start: 0.3,
        hand_over_ramp: [0.6, 0.8],
    };
    let reach = |p: f32| c.at(p).reach;
    assert_eq!(reach(0.0), 0.1);
    assert_eq!(reach(0.2), 0.1);
    assert!((reach(0.4) - 0.55).abs() < 1e-6);
    assert_eq!(reach(0.6), 1.0);
    assert_eq!(reach(1.0), 1.0);
    let shaping = |p: f32| c.at(p).shaping;
    assert_eq!(shaping(0.0), 0.2);
    assert!((shaping(0.25) - 0.6).abs() < 1e-6);
    assert_eq!(shaping(0.5), 1.0);
    assert_eq!(shaping(0.9), 1.0);
    let lighter = Curriculum { shaping_end: 0.4, ..c.clone() };
    assert!((lighter.at(0.25).shaping - 0.3).abs() < 1e-6);
    assert_eq!(lighter.at(0.9).shaping, 0.4);
    // Every episode on four legs up to 0.1, none extra from 0.3 on.
    let p_all = |p: f32| c.at(p).p_all_locomotion(0.2);
    assert_eq!(p_all(0.05), 1.0);
    assert!((p_all(0.2) - 0.6).abs() < 1e-6);
    assert_eq!(p_all(0.3), 0.2);
    assert_eq!(Schedule::FULL.p_all_locomotion(0.2), 0.2);
    // No zero commands before 0.5, their full share from 0.7 on.
    let zero = |p: f32| c.at(p).zero_command;
    assert_eq!(zero(0.4), 0.0);
    assert!((zero(0.6) - 0.5).abs() < 1e-6);
    assert_eq!(zero(0.8), 1.0);
    assert_eq!(Curriculum::default().at(0.0).zero_command, 1.0, "no zero-command ramp by default");
    // Command ranges at 0.3 × up to 0.1, full from 0.5 on.
    let speed = |p: f32| c.at(p).speed;
    assert_eq!(speed(0.05), 0.3);
    assert!((speed(0.3) - 0.65).abs() < 1e-6);
    assert_eq!(speed(0.5), 1.0);
    assert_eq!(Curriculum::default().at(0.0).speed, 1.0, "no speed ramp by default: the paper's ranges");
    let none = Curriculum { reach_ramp: [0.0, 0.0], ..c.clone() };
    assert_eq!(none.at(0.0).reach, 1.0, "an empty ramp is full reach from the start");
    assert_eq!(Curriculum::default().at(0.0).shaping, 1.0, "no shaping ramp by default: the paper's weights");
    // Hand-overs in no episode before 0.6, in every one from 0.8 on.
    let hand_over = |p: f32| c.at(p).hand_over;
    assert_eq!(hand_over(0.5), 0.0);
    assert!((hand_over(0.7) - 0.5).abs() < 1e-6);
    assert_eq!(hand_over(0.8), 1.0);
    assert_eq!(Curriculum::default().at(0.0).hand_over, 1.0, "no hand-over ramp by default");
    let bad = |c: Curriculum| c.validate().unwrap_err();
    assert!(bad(Curriculum { reach_ramp: [0.6, 0.2], ..c.clone() }).contains("curriculum.reach_ramp"));
    assert!(bad(Curriculum { reach_start: 1.5, ..c.clone() }).contains("curriculum.reach_start"));
    assert!(bad(Curriculum { shaping_ramp: [0.5, 0.1], ..c.clone() }).contains("curriculum.shaping_ramp"));
    assert!(bad(Curriculum { shaping_start: -0.1, ..c.clone() }).contains("curriculum.shaping_start"));
    assert!(bad(Curriculum { shaping_end: 0.0, ..c.clone() }).contains("curriculum.shaping_end"));
    assert!(bad(Curriculum { four_leg_ramp: [0.4, 0.2], ..c.clone() }).contains("curriculum.four_leg_ramp"));
    assert!(bad(Curriculum { zero_command_ramp: [0.4, 1.2], ..c.clone() }).contains("curriculum.zero_command_ramp"));
    assert!(bad(Curriculum { speed_ramp: [0.5, 0.1], ..c.clone() }).contains("curriculum.speed_ramp"));
    assert!(bad(Curriculum { hand_over_ramp: [0.8, 0.6], ..c.clone() }).contains("curriculum.hand_over_ramp"));
    assert!(bad(Curriculum { speed_start: 1.2, ..c }).contains("curriculum.speed_start"));
}

#[test]
fn own_quadrant_goals_stay_on_the_legs_side_of_the_trunk() {
    let model = RobotModel::go1();
    let mut rng = StdRng::seed_from_u64(3);
    let own = ScriptedLegConfig { own_quadrant: true, ..ScriptedLegConfig::default() };
    for leg in 0..4 {
        let kin = LegKinematics::new(&model, leg);
        let hip = kin.hip_position();
        let inside = |g: nalgebra::Vector3<f32>| g.x * hip.x >= 0.0 && g.y * hip.y >= 0.0;
        let draws = |cfg: &ScriptedLegConfig, rng: &mut StdRng| {
            (0..2000).filter(|_| inside(alam_task::scripted::random_foot_goal(&kin, cfg, rng))).count()
        };
        assert_eq!(draws(&own, &mut rng), 2000, "leg {leg}");
        let anywhere = draws(&ScriptedLegConfig::default(), &mut rng);
        assert!(anywhere < 1600, "leg {leg}: the whole sphere reaches across the trunk ({anywhere}/2000 inside)");
    }
}
