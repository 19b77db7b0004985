//! Physical checks of the simulator: standing, free fall, PD, collapse, drift, faults, determinism.

use std::sync::Arc;

use alam_robot::{NUM_JOINTS, RobotModel, default_joint_pose};
use alam_sim::{BatchSim, Go1World, Outcome, RobotState, SimConfig};
use nalgebra::Vector3;

fn model() -> Arc<RobotModel> {
    Arc::new(RobotModel::go1())
}

fn stand_batch(cfg: SimConfig, envs: usize) -> BatchSim {
    BatchSim::new(model(), cfg, envs, 7, Some(1)).unwrap()
}

#[test]
fn stands_for_ten_seconds_with_zero_action() {
    let cfg = SimConfig::nominal();
    let steps = (10.0 / (cfg.dt * cfg.decimation as f32)) as usize;
    let settle = (1.0 / (cfg.dt * cfg.decimation as f32)) as usize;
    let mut sim = stand_batch(cfg, 1);
    let targets = [default_joint_pose()];
    for step in 0..steps {
        sim.step(&targets);
        let s = sim.state(0);
        assert_eq!(sim.env(0).outcome, Outcome::Running, "step {step}");
        let h = s.base_position.z;
        assert!((0.26..=0.34).contains(&h), "step {step}: trunk height {h}");
        let (roll, pitch) = s.roll_pitch();
        assert!(roll.abs() < 0.1 && pitch.abs() < 0.1, "step {step}: roll {roll} pitch {pitch}");
        if step >= settle {
            assert_eq!(s.foot_contact, [true; 4], "step {step}");
            let fz: f32 = s.foot_force.iter().map(|f| f.z).sum();
            let mg = s.total_mass * 9.81;
            assert!((fz - mg).abs() < 0.05 * mg, "step {step}: Σ normal force {fz} vs m·g {mg}");
            let cop = s.center_of_pressure.expect("feet on the ground");
            let com = s.com_world;
            // Standing still, the CoP is under the CoM.
            assert!((cop.xy() - com.xy()).norm() < 0.02, "CoP {cop:?} vs CoM {com:?}");
            assert!(cop.z.abs() < 0.005, "CoP on the ground, got z {}", cop.z);
        }
    }
}

#[test]
fn total_mass_in_the_read_out_is_the_model_mass() {
    let sim = stand_batch(SimConfig::nominal(), 1);
    assert!((sim.state(0).total_mass - model().total_mass()).abs() < 1e-3);
}

#[test]
fn falls_freely_at_g_without_ground() {
    let cfg = SimConfig::nominal();
    let m = model();
    let mut w = Go1World::new(&m, &cfg, 1);
    w.remove_ground();
    for _ in 0..10 {
        w.step_physics();
    }
    let v0 = w.trunk_com_velocity(0);
    let n = 100;
    for _ in 0..n {
        w.step_physics();
    }
    let a = (w.trunk_com_velocity(0) - v0) / (n as f32 * cfg.dt);
    assert!((a.z + 9.81).abs() < 0.01 * 9.81, "acceleration {a:?}");
    assert!(a.xy().norm() < 0.01 * 9.81, "acceleration {a:?}");
}

#[test]
fn pd_moves_a_joint_toward_its_target_and_never_exceeds_the_torque_limit() {
    // In the air without gravity, so only the PD moves the joints.
    let cfg = SimConfig::nominal();
    let m = model();
    let mut w = Go1World::new(&m, &cfg, 1);
    w.remove_ground();
    w.set_gravity(Vector3::zeros());
    let mut s = RobotState::default();
    w.read_states(std::slice::from_mut(&mut s));
    let start = s.q;
    // Step the front-right calf target by +0.4 rad and the rear-left hip by −0.2 rad.
    let mut target = default_joint_pose();
    target[2] += 0.4;
    target[9] -= 0.2;
    w.set_targets(0, &target);
    for _ in 0..40 {
        w.step_physics();
        w.read_states(std::slice::from_mut(&mut s));
        for j in 0..NUM_JOINTS {
            let limit = m.joint(j).effort;
            assert!(s.torques[j].abs() <= limit, "joint {j}: torque {} > {limit}", s.torques[j]);
        }
    }
    let (e0, e1) = ((target[2] - start[2]).abs(), (target[2] - s.q[2]).abs());
    assert!(e1 < 0.5 * e0, "calf error {e0} → {e1}");
    let (e0, e1) = ((target[9] - start[9]).abs(), (target[9] - s.q[9]).abs());
    assert!(e1 < 0.5 * e0, "hip error {e0} → {e1}");
}

#[test]
fn saturated_pd_is_clamped_to_exactly_the_limit() {
    let mut cfg = SimConfig::nominal();
    cfg.kp = 1000.0;
    let m = model();
    let mut w = Go1World::new(&m, &cfg, 1);
    let mut target = default_joint_pose();
    target[1] += 1.0; // 1000 N·m/rad × 1 rad ≫ 23.7 N·m
    w.set_targets(0, &target);
    w.step_physics();
    let mut s = RobotState::default();
    w.read_states(std::slice::from_mut(&mut s));
    assert_eq!(s.torques[1], m.joint(1).effort);
}

#[test]
fn with_zero_stiffness_the_trunk_collapses_and_a_fall_is_reported() {
    let mut cfg = SimConfig::nominal();
    cfg.kp = 0.0;
    let mut sim = stand_batch(cfg, 1);
    let targets = [default_joint_pose()];
    let mut fell = false;
    for _ in 0..150 {
        sim.step(&targets);
        if sim.env(0).outcome == Outcome::Fall {
            fell = true;
            let s = sim.state(0);
            assert!(s.body_contact.trunk || s.body_contact.thigh.iter().any(|&c| c), "{:?}", s.body_contact);
            assert!(s.base_position.z < 0.15, "trunk at {}", s.base_position.z);
            break;
        }
    }
    assert!(fell, "no fall reported within 3 s");
    // The collapsed robot then lies on the ground, not in it (the trunk box is 9–11 cm thick).
    for _ in 0..50 {
        sim.step(&targets);
    }
    let z = sim.state(0).base_position.z;
    assert!(z > 0.035, "trunk sank to {z}");
}

#[test]
fn an_episode_times_out_distinct_from_a_fall() {
    let mut cfg = SimConfig::nominal();
    cfg.episode_seconds = 0.5;
    let mut sim = stand_batch(cfg.clone(), 2);
    let targets = [default_joint_pose(); 2];
    for step in 1..=cfg.episode_steps() {
        sim.step(&targets);
        let expected = if step == cfg.episode_steps() { Outcome::TimeOut } else { Outcome::Running };
        assert_eq!(sim.env(0).outcome, expected, "step {step}");
    }
    assert_eq!(sim.reset_done(), 2);
    assert_eq!(sim.env(0).step, 0);
    assert_eq!(sim.env(0).outcome, Outcome::Running);
}

/// Sinusoidal joint targets around the default pose: vigorous leg motion.
fn swing_targets(t: f32, n: usize) -> Vec<[f32; NUM_JOINTS]> {
    (0..n)
        .map(|i| {
            let mut q = default_joint_pose();
            for (j, qj) in q.iter_mut().enumerate() {
                *qj += 0.3 * (6.0 * t + j as f32 + 0.1 * i as f32).sin();
            }
            q
        })
        .collect()
}

#[test]
fn impulse_joints_separate_less_than_1mm_standing_and_8mm_swinging() {
    // Measured with the default solver (2 iterations × 2 PGS sweeps): ~0.6 mm standing, ~5 mm
    // swinging every joint ±0.3 rad at 1 Hz; 4 iterations would give ~0.3 mm and ~2.7 mm.
    let cfg = SimConfig::nominal();
    let mut sim = stand_batch(cfg.clone(), 4);
    let dt = cfg.dt * cfg.decimation as f32;
    let mut worst = [0.0f32; 2];
    for step in 0..300 {
        let swinging = step >= 100;
        let targets = if swinging { swing_targets(step as f32 * dt, 4) } else { vec![default_joint_pose(); 4] };
        sim.step(&targets);
        for i in 0..4 {
            let (w, r) = sim.world_of(i);
            worst[swinging as usize] = worst[swinging as usize].max(w.max_joint_drift(r));
        }
    }
    assert!(worst[0] < 1e-3, "max joint separation standing {} m", worst[0]);
    assert!(worst[1] < 8e-3, "max joint separation swinging {} m", worst[1]);
}

#[test]
fn a_non_finite_state_is_a_fault_and_the_env_recovers() {
    let mut sim = stand_batch(SimConfig::nominal(), 3);
    let mut targets = vec![default_joint_pose(); 3];
    sim.step(&targets);
    targets[1][4] = f32::NAN;
    sim.step(&targets);
    assert_eq!(sim.env(1).outcome, Outcome::Fault);
    assert_eq!(sim.env(0).outcome, Outcome::Running, "a fault stays in its env");
    assert_eq!(sim.env(2).outcome, Outcome::Running, "a fault stays in its env");
    assert_eq!(sim.faults(), 1);
    assert_eq!(sim.reset_done(), 1);
    targets[1] = default_joint_pose();
    for _ in 0..100 {
        sim.step(&targets);
    }
    let s = sim.state(1);
    assert!(s.is_finite());
    assert_eq!(sim.env(1).outcome, Outcome::Running);
    assert!((0.26..=0.34).contains(&s.base_position.z), "recovered env stands: {}", s.base_position.z);
}

fn run_batch(threads: usize) -> Vec<RobotState> {
    // Full randomisation, and some resets inside the run.
    let cfg = SimConfig { robots_per_world: 8, episode_seconds: 0.6, ..SimConfig::default() };
    let envs = 21; // three worlds, the last one partial
    let mut sim = BatchSim::new(model(), cfg.clone(), envs, 42, Some(threads)).unwrap();
    let dt = cfg.dt * cfg.decimation as f32;
    for step in 0..50 {
        sim.step(&swing_targets(step as f32 * dt, envs));
        sim.reset_done();
    }
    sim.states().cloned().collect()
}

#[test]
fn the_same_seed_gives_bit_identical_states_on_one_or_two_threads() {
    let one = run_batch(1);
    let two = run_batch(2);
    assert_eq!(one.len(), 21);
    for (i, (a, b)) in one.iter().zip(&two).enumerate() {
        assert_eq!(a, b, "env {i} differs between 1 and 2 threads");
    }
    // And the envs really are different from each other (randomised resets and parameters).
    assert_ne!(one[0].q, one[1].q);
}

#[test]
fn randomised_parameters_are_drawn_per_env_within_their_ranges() {
    let cfg = SimConfig::default();
    let sim = BatchSim::new(model(), cfg.clone(), 40, 3, Some(2)).unwrap();
    let mut payloads = Vec::new();
    for i in 0..40 {
        let (w, r) = sim.world_of(i);
        let p = w.params(r);
        let r_vec = p.as_vector();
        assert!((cfg.randomization.payload[0]..=cfg.randomization.payload[1]).contains(&r_vec[0]));
        assert!((cfg.randomization.friction[0]..=cfg.randomization.friction[1]).contains(&r_vec[1]));
        assert!(r_vec[2..].iter().all(|s| (0.9..=1.1).contains(s)));
        payloads.push(p.payload);
        // The payload is on the trunk: the read-out's mass includes it.
        let s = sim.state(i);
        assert!((s.total_mass - (model().total_mass() + p.payload)).abs() < 1e-3);
    }
    payloads.sort_by(f32::total_cmp);
    payloads.dedup();
    assert_eq!(payloads.len(), 40, "each env draws its own payload");
}

#[test]
fn reading_the_state_of_a_standing_robot_is_self_consistent() {
    let mut sim = stand_batch(SimConfig::nominal(), 1);
    let targets = [default_joint_pose()];
    // The drop onto the ground excites a slow pitch rocking that dies out within ~4 s.
    for _ in 0..250 {
        sim.step(&targets);
    }
    let s = sim.state(0);
    assert!((s.projected_gravity - Vector3::new(0.0, 0.0, -1.0)).norm() < 0.05);
    assert!(s.base_lin_vel.norm() < 0.01 && s.base_ang_vel.norm() < 0.05);
    for l in 0..4 {
        // Feet on the ground: sphere centre one radius up; base-frame and world positions agree.
        assert!((s.foot_pos_world[l].z - 0.02).abs() < 0.005, "foot {l} z {}", s.foot_pos_world[l].z);
        let back = s.base_position + s.base_orientation * s.foot_pos_base[l];
        assert!((back - s.foot_pos_world[l]).norm() < 1e-5);
        assert!(s.foot_vel_world[l].norm() < 0.01);
    }
    assert!(!s.joint_beyond_soft_limit.iter().any(|&v| v));
    assert_eq!(s.body_contact.count(), 0);
    // The whole-body CoM sits between the feet, a little below the trunk origin.
    assert!((s.com_base.x).abs() < 0.05 && s.com_base.z < 0.0 && s.com_base.z > -0.1, "{:?}", s.com_base);
}

#[test]
fn a_restored_snapshot_goes_on_bit_identically() {
    // Randomised resets inside both halves, contacts and warm starts carried across the cut.
    let cfg = SimConfig { robots_per_world: 4, episode_seconds: 0.5, ..SimConfig::default() };
    let envs = 6; // two worlds, the second one partial
    let dt = cfg.dt * cfg.decimation as f32;
    let run = |sim: &mut BatchSim, steps: std::ops::Range<usize>| {
        for step in steps {
            sim.step(&swing_targets(step as f32 * dt, envs));
            sim.reset_done();
        }
    };
    let mut through = BatchSim::new(model(), cfg.clone(), envs, 9, Some(1)).unwrap();
    run(&mut through, 0..40);
    let bytes = rmp_serde::to_vec(&through.snapshot()).unwrap();
    run(&mut through, 40..80);

    // Built from another seed: everything that matters comes from the snapshot.
    let mut resumed = BatchSim::new(model(), cfg.clone(), envs, 10, Some(2)).unwrap();
    resumed.restore(rmp_serde::from_slice(&bytes).unwrap()).unwrap();
    run(&mut resumed, 40..80);
    for i in 0..envs {
        assert_eq!(through.state(i), resumed.state(i), "env {i}");
        assert_eq!(through.env(i).step, resumed.env(i).step, "env {i}'s clock");
    }
    assert!(through.envs().any(|e| e.step < 40), "episodes were reset after the cut");

    let other = BatchSim::new(model(), cfg, envs + 1, 9, Some(1)).unwrap();
    let err = resumed.restore(rmp_serde::from_slice(&rmp_serde::to_vec(&other.snapshot()).unwrap()).unwrap());
    assert!(err.unwrap_err().to_string().contains("restore"), "a snapshot of another batch is refused");
}
