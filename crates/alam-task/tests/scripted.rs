//! The scripted manipulation leg of locomotion training and the curriculum that grows its reach.

use alam_robot::{LegKinematics, RobotModel};
use alam_task::curriculum::Curriculum;
use alam_task::scripted::{ScriptedLeg, ScriptedLegConfig, ScriptedLegModel};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

#[test]
fn scripted_targets_stay_inside_the_soft_limits_and_change_by_a_bounded_step() {
    let model = RobotModel::go1();
    let cfg = ScriptedLegConfig::default();
    let dt = 0.02;
    let mut rng = StdRng::seed_from_u64(7);
    for leg in 0..4 {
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
            let mut script = ScriptedLeg::new(q, foot, &model, &cfg, &mut rng);
            let mut prev: Option<[f32; 3]> = None;
            for step in 0..400 {
                let t = script.step(dt, &model, &cfg, scale, &mut rng);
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
fn the_curriculum_ramps_the_reach_with_progress() {
    let c = Curriculum { reach_ramp: [0.2, 0.6], reach_start: 0.1 };
    assert_eq!(c.reach_scale(0.0), 0.1);
    assert_eq!(c.reach_scale(0.2), 0.1);
    assert!((c.reach_scale(0.4) - 0.55).abs() < 1e-6);
    assert_eq!(c.reach_scale(0.6), 1.0);
    assert_eq!(c.reach_scale(1.0), 1.0);
    let none = Curriculum { reach_ramp: [0.0, 0.0], reach_start: 0.1 };
    assert_eq!(none.reach_scale(0.0), 1.0, "an empty ramp is full reach from the start");
    assert!(
        Curriculum { reach_ramp: [0.6, 0.2], reach_start: 0.1 }
            .validate()
            .unwrap_err()
            .contains("curriculum.reach_ramp")
    );
    assert!(
        Curriculum { reach_ramp: [0.0, 0.5], reach_start: 1.5 }
            .validate()
            .unwrap_err()
            .contains("curriculum.reach_start")
    );
}
