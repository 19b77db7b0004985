//! The batched tasks: observation layout vs what the envs write, action selection, faults,
//! determinism, per-term rewards and config parsing.

use std::sync::Arc;

use alam_robot::{LegKinematics, RobotModel, default_joint_pose};
use alam_sim::SimConfig;
use alam_task::legs::{LegName, LegSelection};
use alam_task::rewards::Balance;
use alam_task::{LocomotionTask, MANIPULATION_ACTIONS, ManipulationTask, ObsLayout, TaskConfig};
use nalgebra::Vector3;

fn model() -> Arc<RobotModel> {
    Arc::new(RobotModel::go1())
}

fn quiet_config() -> TaskConfig {
    TaskConfig {
        sim: SimConfig { robots_per_world: 4, ..SimConfig::nominal() },
        obs_noise: 0.0,
        random_initial_episode_length: false,
        ..TaskConfig::default()
    }
}

fn block<'a>(layout: &ObsLayout, obs: &'a [f32], name: &str) -> &'a [f32] {
    let (off, t) = layout.find(name).unwrap_or_else(|| panic!("no term {name}"));
    &obs[off..off + t.size]
}

#[test]
fn the_locomotion_observation_is_the_layout_filled_from_the_state() {
    let cfg = TaskConfig { p_all_locomotion: 0.0, ..quiet_config() };
    let mut task = LocomotionTask::new(model(), cfg, 3, 5, Some(1)).unwrap();
    let n = task.num_envs();
    let actions: Vec<f32> = (0..n * 12).map(|k| 0.01 * (k % 12) as f32).collect();
    task.step(&actions);
    let (d, p) = (task.layout().size(), task.privileged_layout().size());
    assert_eq!(d, 3 + 3 + 12 + 12 + 4 + 12 + 4 + 3 + 12);
    assert_eq!(p, 3 + 3 + 14);
    let mut obs = vec![f32::NAN; n * d];
    let mut privileged = vec![f32::NAN; n * p];
    task.observe(&mut obs, &mut privileged);
    assert!(obs.iter().chain(&privileged).all(|x| x.is_finite()));
    let layout = task.layout().clone();
    let q0 = default_joint_pose();
    for i in 0..n {
        let o = &obs[i * d..(i + 1) * d];
        let s = task.sim().state(i);
        let legs = task.leg_states(i);
        assert_eq!(block(&layout, o, "projected_gravity"), s.projected_gravity.as_slice());
        let w: Vec<f32> = s.base_ang_vel.iter().map(|x| x * 0.25).collect();
        assert_eq!(block(&layout, o, "base_ang_vel"), &w[..]);
        let q: Vec<f32> = (0..12).map(|j| s.q[j] - q0[j]).collect();
        assert_eq!(block(&layout, o, "joint_pos"), &q[..]);
        let qd: Vec<f32> = s.qd.iter().map(|x| x * 0.05).collect();
        assert_eq!(block(&layout, o, "joint_vel"), &qd[..]);
        let b: Vec<f32> = s.foot_contact.iter().map(|&c| c as u8 as f32).collect();
        assert_eq!(block(&layout, o, "foot_contact"), &b[..]);
        assert_eq!(block(&layout, o, "foot_pos_base")[3..6], *s.foot_pos_base[1].as_slice());
        let l: Vec<f32> = legs.iter().map(|&x| x as u8 as f32).collect();
        assert_eq!(block(&layout, o, "leg_state"), &l[..]);
        assert_eq!(l.iter().sum::<f32>(), 3.0, "one manipulation leg");
        let last = block(&layout, o, "last_action");
        for j in 0..12 {
            let expected = if legs[j / 3] { 0.01 * j as f32 } else { 0.0 };
            assert_eq!(last[j], expected, "last action {j} is masked by ℓ");
        }
        let po = &privileged[i * p..(i + 1) * p];
        let pl = task.privileged_layout();
        assert_eq!(block(pl, po, "com_base"), s.com_base.as_slice());
        assert_eq!(block(pl, po, "friction"), &[alam_sim::NOMINAL_FRICTION]);
        assert_eq!(block(pl, po, "motor_strength"), &[1.0; 12]);
    }
}

#[test]
fn with_privileged_base_velocity_the_encoder_also_sees_v_b() {
    let cfg = TaskConfig { privileged_base_velocity: true, ..quiet_config() };
    let mut task = LocomotionTask::new(model(), cfg, 2, 5, Some(1)).unwrap();
    task.step(&[0.1; 2 * 12]);
    let (d, p) = (task.layout().size(), task.privileged_layout().size());
    assert_eq!(p, 3 + 3 + 3 + 14);
    let (mut obs, mut privileged) = (vec![0.0; 2 * d], vec![f32::NAN; 2 * p]);
    task.observe(&mut obs, &mut privileged);
    for i in 0..2 {
        let v: Vec<f32> = task.sim().state(i).base_lin_vel.iter().map(|x| x * 2.0).collect();
        assert_eq!(block(task.privileged_layout(), &privileged[i * p..(i + 1) * p], "base_lin_vel"), &v[..]);
    }
}

#[test]
fn the_manipulation_legs_locomotion_actions_have_no_effect_on_the_robot() {
    let cfg = TaskConfig { p_all_locomotion: 0.0, ..quiet_config() };
    let mut a = LocomotionTask::new(model(), cfg.clone(), 4, 9, Some(1)).unwrap();
    let mut b = LocomotionTask::new(model(), cfg, 4, 9, Some(2)).unwrap();
    for step in 0..30 {
        let base: Vec<f32> = (0..4 * 12).map(|k| 0.2 * ((k + step) as f32).sin()).collect();
        let mut other = base.clone();
        for i in 0..4 {
            let leg = (0..4).find(|&l| !b.leg_states(i)[l]).unwrap();
            for k in 0..3 {
                other[i * 12 + 3 * leg + k] = 50.0 * (step as f32 + k as f32).cos();
            }
        }
        let (ra, rb) = (a.step(&base).reward.clone(), b.step(&other).reward.clone());
        assert_eq!(ra, rb, "step {step}: rewards");
        for i in 0..4 {
            assert_eq!(a.sim().state(i), b.sim().state(i), "step {step}, env {i}");
        }
    }
}

#[test]
fn the_scripted_leg_moves_while_the_policy_holds_still() {
    let cfg = TaskConfig { p_all_locomotion: 0.0, ..quiet_config() };
    let mut task = LocomotionTask::new(model(), cfg, 2, 3, Some(1)).unwrap();
    let leg = (0..4).find(|&l| !task.leg_states(0)[l]).unwrap();
    let start = task.sim().state(0).foot_pos_base[leg];
    let mut moved: f32 = 0.0;
    // It holds its stance for at most 2 s (scripted_leg.hold_seconds), then moves.
    for _ in 0..200 {
        task.step(&[0.0; 24]);
        moved = moved.max((task.sim().state(0).foot_pos_base[leg] - start).norm());
    }
    assert!(moved > 0.05, "manipulation foot moved only {moved} m in 4 s");
}

#[test]
fn with_switch_seconds_the_manipulation_leg_is_handed_over_within_an_episode() {
    // Steps between hand-overs of the same episode, env by env (the policy holds still).
    let ramped = |switch_seconds: [f32; 2], hand_over_ramp: [f32; 2], progress: f32| {
        let mut cfg = TaskConfig { p_all_locomotion: 0.0, ..quiet_config() };
        cfg.scripted_leg.switch_seconds = switch_seconds;
        cfg.curriculum.hand_over_ramp = hand_over_ramp;
        let mut task = LocomotionTask::new(model(), cfg, 4, 3, Some(1)).unwrap().restarted_at(progress);
        let lifted = |task: &LocomotionTask, i: usize| {
            let l: Vec<usize> = (0..4).filter(|&l| !task.leg_states(i)[l]).collect();
            assert_eq!(l.len(), 1, "exactly one manipulation leg");
            l[0]
        };
        let mut leg: Vec<usize> = (0..4).map(|i| lifted(&task, i)).collect();
        let (mut since, mut gaps) = (vec![0usize; 4], Vec::new());
        for _ in 0..250 {
            let done = task.step(&[0.0; 48]).done.clone();
            for i in 0..4 {
                since[i] += 1;
                let now = lifted(&task, i);
                if done[i] {
                    since[i] = 0;
                } else if now != leg[i] {
                    gaps.push(since[i]);
                    since[i] = 0;
                }
                leg[i] = now;
            }
        }
        gaps
    };
    let hand_overs = |switch_seconds: [f32; 2]| ramped(switch_seconds, [0.0, 0.0], 1.0);
    // The paper's reading: one leg per episode.
    assert!(hand_overs([0.0, 0.0]).is_empty());
    // Every 0.5–1 s (25–50 policy steps; the first counts from the episode's start), to
    // another leg.
    let gaps = hand_overs([0.5, 1.0]);
    assert!(gaps.len() >= 8, "{} hand-overs in 4 envs × 5 s", gaps.len());
    assert!(gaps.iter().all(|g| (25..=51).contains(g)), "steps between hand-overs: {gaps:?}");
    // Under the curriculum's hand-over ramp: none before it, every episode after it.
    assert!(ramped([0.5, 1.0], [0.5, 0.7], 0.2).is_empty());
    assert_eq!(ramped([0.5, 1.0], [0.5, 0.7], 0.9), gaps, "after the ramp: the streams of no ramp");
    let mut cfg = quiet_config();
    cfg.scripted_leg.switch_seconds = [0.0, 2.0];
    let err = LocomotionTask::new(model(), cfg, 1, 3, Some(1)).err().expect("refused").to_string();
    assert!(err.contains("scripted_leg.switch_seconds"), "{err}");
}

#[test]
fn a_command_ramp_moves_the_base_command_linearly_to_each_new_draw() {
    let (ramp, resample) = (0.4, 1.0);
    let cfg = TaskConfig {
        p_all_locomotion: 1.0,
        command_ramp_seconds: ramp,
        command_resample_seconds: resample,
        ..quiet_config()
    };
    let dt = cfg.policy_dt();
    let c = &cfg.commands;
    let width = [c.lin_vel_x[1] - c.lin_vel_x[0], c.lin_vel_y[1] - c.lin_vel_y[0], c.yaw_rate[1] - c.yaw_rate[0]];
    let mut task = LocomotionTask::new(model(), cfg, 2, 7, Some(1)).unwrap();
    let mut seen = vec![task.command(0)];
    for _ in 0..(1.5 / dt).round() as usize {
        task.step(&[0.0; 24]);
        seen.push(task.command(0));
    }
    assert_eq!(seen[0], [0.0; 3], "an episode's command starts from rest");
    for (k, w) in seen.windows(2).enumerate() {
        for j in 0..3 {
            let step = (w[1][j] - w[0][j]).abs();
            assert!(step <= width[j] * dt / ramp * 1.001, "step {k}, component {j}: moved {step} in one step");
        }
    }
    let at = |t: f32| seen[(t / dt).round() as usize];
    assert_ne!(at(0.2), at(0.6), "halfway up the ramp");
    assert_eq!(at(0.5), at(0.9), "held once the ramp is done");
    assert_ne!(at(0.9), at(1.5), "a new draw after {resample} s, reached by ramp again");
    assert!(at(0.9).iter().any(|x| x.abs() > 0.05), "the draw is not zero: {:?}", at(0.9));

    let cfg = TaskConfig { p_all_locomotion: 1.0, ..quiet_config() };
    let task = LocomotionTask::new(model(), cfg, 2, 7, Some(1)).unwrap();
    assert_eq!(task.command(0), at(0.9), "without a ramp the same draw is in force at once");
}

#[test]
fn a_share_of_the_command_draws_is_zero_when_asked() {
    let zeros = |p: f32| {
        let mut cfg = TaskConfig { command_resample_seconds: 0.1, ..quiet_config() };
        cfg.commands.zero_probability = p;
        let mut task = LocomotionTask::new(model(), cfg, 8, 3, Some(1)).unwrap();
        let mut zero = 0;
        for step in 0..200 {
            task.step(&[0.0; 96]);
            // One draw per env every 5 steps (0.1 s).
            if step % 5 == 4 {
                zero += (0..8).filter(|&i| task.command(i) == [0.0; 3]).count();
            }
        }
        zero as f32 / (40.0 * 8.0)
    };
    assert_eq!(zeros(0.0), 0.0);
    assert_eq!(zeros(1.0), 1.0);
    let share = zeros(0.3);
    assert!((0.2..0.4).contains(&share), "{share} of 320 draws zero, asked 0.3");
    // Under a zero-command ramp: none before it, the full share after it; a ramp of [1, 1]
    // is on only past the stage's iterations (progress > 1: `extra_iterations`).
    let ramped = |ramp: [f32; 2], progress: f32| {
        let mut cfg = TaskConfig { command_resample_seconds: 0.1, ..quiet_config() };
        cfg.commands.zero_probability = 1.0;
        cfg.curriculum.zero_command_ramp = ramp;
        let mut task = LocomotionTask::new(model(), cfg, 8, 3, Some(1)).unwrap().restarted_at(progress);
        for _ in 0..10 {
            task.step(&[0.0; 96]);
        }
        (0..8).filter(|&i| task.command(i) == [0.0; 3]).count()
    };
    assert_eq!(ramped([0.5, 0.7], 0.2), 0);
    assert_eq!(ramped([0.5, 0.7], 0.9), 8);
    assert_eq!(ramped([1.0, 1.0], 0.99), 0);
    assert_eq!(ramped([1.0, 1.0], 1.05), 8);
    // Under a speed ramp the commands are the ranges' draws scaled: within 0.3 × the ranges
    // before it, the same draws at full scale after it.
    let speeds = |progress: f32| {
        let mut cfg = TaskConfig { command_resample_seconds: 0.1, ..quiet_config() };
        cfg.curriculum.speed_ramp = [0.5, 0.7];
        cfg.curriculum.speed_start = 0.3;
        let mut task = LocomotionTask::new(model(), cfg, 8, 3, Some(1)).unwrap().restarted_at(progress);
        task.step(&[0.0; 96]);
        (0..8).map(|i| task.command(i)).collect::<Vec<_>>()
    };
    let (slow, full) = (speeds(0.2), speeds(0.9));
    for (s, f) in slow.iter().zip(&full) {
        assert!(s[0].abs() <= 0.3 && s[1].abs() <= 0.18 && s[2].abs() <= 0.3, "{s:?}");
        assert!((0..3).all(|k| (s[k] - 0.3 * f[k]).abs() < 1e-6), "{s:?} is 0.3 × {f:?}");
    }
    assert!(full.iter().any(|f| f[0].abs() > 0.3), "{full:?}");
    let mut cfg = quiet_config();
    cfg.commands.zero_probability = 1.5;
    let err = LocomotionTask::new(model(), cfg, 1, 3, Some(1)).err().expect("refused").to_string();
    assert!(err.contains("commands.zero_probability"), "{err}");
}

#[test]
fn a_nan_action_is_an_env_fault_that_never_reaches_the_policy() {
    let mut task = LocomotionTask::new(model(), quiet_config(), 3, 1, Some(1)).unwrap();
    let mut actions = vec![0.0; 36];
    task.step(&actions);
    actions[12 + 4] = f32::NAN; // env 1, a joint of FL
    actions[12 + 1] = f32::NAN; // and of FR: whichever leg walks, one of them is a locomotion joint
    let out = task.step(&actions).clone();
    assert!(out.done[1] && out.timeout[1] && !out.fell[1], "{out:?}");
    assert!(!out.done[0] && !out.done[2]);
    assert_eq!(out.reward[1], 0.0);
    assert_eq!(task.sim().faults(), 1);
    let (d, p) = (task.layout().size(), task.privileged_layout().size());
    let mut obs = vec![0.0; 3 * d];
    let mut privileged = vec![0.0; 3 * p];
    task.observe(&mut obs, &mut privileged);
    assert!(obs.iter().all(|x| x.is_finite()), "a fault's NaN reached the observation");
    for _ in 0..20 {
        let out = task.step(&[0.0; 36]);
        assert!(out.reward.iter().all(|r| r.is_finite()));
    }
}

#[test]
fn terms_sum_to_the_reward_and_are_named() {
    // The paper's sum (negative_reward_sigma = 0), then the default walk-these-ways form.
    let sum_cfg = TaskConfig { negative_reward_sigma: 0.0, ..quiet_config() };
    let mut task = LocomotionTask::new(model(), sum_cfg, 2, 1, Some(1)).unwrap();
    let names = task.term_names();
    assert!(names.contains(&"gravitational_moment") && names.contains(&"feet_area"));
    let out = task.step(&[0.0; 24]).clone();
    let k = names.len();
    for i in 0..2 {
        let sum: f32 = out.terms[i * k..(i + 1) * k].iter().sum();
        assert!((sum - out.reward[i]).abs() < 1e-5);
    }
    let cfg = quiet_config();
    let sigma = cfg.negative_reward_sigma;
    let mut task = LocomotionTask::new(model(), cfg, 2, 1, Some(1)).unwrap();
    let out = task.step(&[0.0; 24]).clone();
    for i in 0..2 {
        let row = &out.terms[i * k..(i + 1) * k];
        let pos: f32 = row.iter().filter(|&&v| v >= 0.0).sum();
        let neg: f32 = row.iter().filter(|&&v| v < 0.0).sum();
        assert!((pos * (neg / sigma).exp() - out.reward[i]).abs() < 1e-6, "{row:?} → {}", out.reward[i]);
    }
}

#[test]
fn tasks_are_deterministic_across_thread_counts() {
    let cfg = TaskConfig { sim: SimConfig { robots_per_world: 3, ..SimConfig::default() }, ..TaskConfig::default() };
    let run = |threads| {
        let mut t = LocomotionTask::new(model(), cfg.clone(), 7, 11, Some(threads)).unwrap();
        let mut rewards = Vec::new();
        for step in 0..20 {
            let a: Vec<f32> = (0..7 * 12).map(|k| 0.3 * ((k * 7 + step) as f32).sin()).collect();
            rewards.extend_from_slice(&t.step(&a).reward);
        }
        let mut obs = vec![0.0; 7 * t.layout().size()];
        let mut privileged = vec![0.0; 7 * t.privileged_layout().size()];
        t.observe(&mut obs, &mut privileged);
        (rewards, obs)
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn the_manipulation_task_selects_the_nearest_leg_and_observes_the_projected_goal() {
    let mut task = ManipulationTask::new(model(), quiet_config(), 2, 4, Some(1)).unwrap();
    let d = task.layout().size();
    assert_eq!(d, 46 + 3 + 3 + 4 + 3 + 6);
    // Goal 2 m behind and to the left of env 0: the rear-left leg, its goal projected onto
    // the reach sphere about the RL hip.
    task.set_goal(0, Vector3::new(-2.0, 0.8, 0.2));
    task.set_goal(1, Vector3::new(0.35, -0.15, 0.1));
    assert_eq!(task.manipulation_leg(0), 3);
    assert_eq!(task.manipulation_leg(1), 0);
    let (g, gp) = task.goal_base(0);
    let kin = LegKinematics::new(&RobotModel::go1(), 3);
    assert!(((gp - kin.hip_position()).norm() - kin.max_reach()).abs() < 1e-4);
    assert!((g - gp).norm() > 1.0);
    // A smaller sphere (reach_sphere_fraction) puts Ĝ_B on its surface, in the same direction.
    let cfg = TaskConfig { reach_sphere_fraction: 0.8, ..quiet_config() };
    let mut small = ManipulationTask::new(model(), cfg, 1, 4, Some(1)).unwrap();
    small.set_goal(0, Vector3::new(-2.0, 0.8, 0.2));
    let (g8, gp8) = small.goal_base(0);
    assert_eq!(g8, g);
    assert!(((gp8 - kin.hip_position()).norm() - 0.8 * kin.max_reach()).abs() < 1e-4);
    assert!((gp8 - kin.hip_position()).normalize().dot(&(gp - kin.hip_position()).normalize()) > 0.9999);
    let bad = TaskConfig { reach_sphere_fraction: 1.5, ..quiet_config() };
    assert!(bad.validate().unwrap_err().contains("reach_sphere_fraction"));
    let mut obs = vec![0.0; 2 * d];
    task.observe(&mut obs);
    let layout = task.layout().clone();
    assert_eq!(block(&layout, &obs[..d], "goal_base"), g.as_slice());
    assert_eq!(block(&layout, &obs[..d], "projected_goal_base"), gp.as_slice());
    assert_eq!(block(&layout, &obs[..d], "leg_state"), &[1.0, 1.0, 1.0, 0.0]);
    // One full step: a_mc → locomotion observation → a_loc.
    let mut loco_obs = vec![0.0; 2 * ObsLayout::locomotion().size()];
    let a_mc = vec![0.0; 2 * MANIPULATION_ACTIONS];
    for _ in 0..10 {
        task.command(&a_mc, &mut loco_obs);
        let out = task.step(&[0.0; 24]);
        assert!(out.reward.iter().all(|r| r.is_finite()));
    }
    let names = task.term_names();
    assert!(names.contains(&"projected_goal_tracking"));
}

#[test]
fn a_capped_goal_observation_keeps_direction_and_height_and_leaves_near_goals_alone() {
    let cfg = TaskConfig { observed_goal_max_distance: 3.0, ..quiet_config() };
    let mut task = ManipulationTask::new(model(), cfg, 2, 4, Some(1)).unwrap();
    let d = task.layout().size();
    task.set_goal(0, Vector3::new(8.0, -6.0, 0.4));
    task.set_goal(1, Vector3::new(1.5, 1.0, 0.3));
    let mut obs = vec![0.0; 2 * d];
    task.observe(&mut obs);
    let layout = task.layout().clone();
    let (far, _) = task.goal_base(0);
    let seen = block(&layout, &obs[..d], "goal_base");
    assert!((seen[0].hypot(seen[1]) - 3.0).abs() < 1e-4, "{seen:?}");
    assert!((seen[0] * far.y - seen[1] * far.x).abs() < 1e-4, "same direction: {seen:?} vs {far:?}");
    assert_eq!(seen[2], far.z);
    let (near, _) = task.goal_base(1);
    assert_eq!(block(&layout, &obs[d..], "goal_base"), near.as_slice());
    // Off (the paper's reading): the far goal as it is.
    assert_eq!(alam_task::manipulation::observed_goal(far, 0.0), far);
}

/// Env 0's goal before and after each of `steps` steps of zero actions, two manipulation envs.
fn goals_under_zero_actions(cfg: TaskConfig, steps: usize) -> Vec<Vector3<f32>> {
    let mut task = ManipulationTask::new(model(), cfg, 2, 4, Some(1)).unwrap();
    let mut loco_obs = vec![0.0; 2 * ObsLayout::locomotion().size()];
    let mut seen = vec![task.goal_world(0)];
    for _ in 0..steps {
        task.command(&[0.0; 2 * MANIPULATION_ACTIONS], &mut loco_obs);
        task.step(&[0.0; 24]);
        seen.push(task.goal_world(0));
    }
    seen
}

#[test]
fn a_touch_and_go_goal_is_replaced_on_touch_and_a_held_one_stays() {
    // Every goal within reach of the "touch" (10 m): touch-and-go goals change every step.
    let goals = |touch_and_go: f32, touch_distance: f32| {
        let mut cfg = quiet_config();
        cfg.goals.touch_and_go = touch_and_go;
        cfg.goals.touch_distance = touch_distance;
        goals_under_zero_actions(cfg, 3)
    };
    let held = goals(0.0, 10.0);
    assert!(held.windows(2).all(|w| w[0] == w[1]), "{held:?}");
    // Off draws nothing: the same goals whatever the touch distance.
    assert_eq!(held, goals(0.0, 0.05));
    let go = goals(1.0, 10.0);
    assert!(go.windows(2).all(|w| w[0] != w[1]), "{go:?}");
}

#[test]
fn a_moving_goal_moves_smoothly_near_the_trunk_and_off_draws_nothing() {
    let goals = |moving: f32, amplitude: f32| {
        let mut cfg = quiet_config();
        cfg.goals.moving = moving;
        cfg.goals.moving_amplitude = amplitude;
        let dt = cfg.policy_dt();
        (goals_under_zero_actions(cfg.clone(), 30), cfg, dt)
    };
    let (held, _, _) = goals(0.0, 0.15);
    assert!(held.windows(2).all(|w| w[0] == w[1]), "{held:?}");
    // Off draws nothing: the same goals whatever the sweep.
    assert_eq!(held, goals(0.0, 0.3).0);
    let (moving, cfg, dt) = goals(1.0, 0.15);
    let g = &cfg.goals;
    // Each axis moves at most a·ω per second (half the sweep along z).
    let step_bound = (2.0 * 0.15f32.powi(2) + 0.075f32.powi(2)).sqrt() * g.moving_frequency[1] * dt * 1.01;
    for w in moving.windows(2) {
        let d = (w[1] - w[0]).norm();
        assert!(d > 0.0 && d <= step_bound, "a step of {d} m (bound {step_bound}): {moving:?}");
    }
    for p in &moving {
        assert!((g.height[0]..=g.height[1]).contains(&p.z), "{p:?}");
        // The robot barely moves under zero actions: the goal stays near where it stood.
        assert!(p.xy().norm() <= g.moving_max_distance + 0.15 * 2f32.sqrt() + 0.2, "{p:?}");
    }
}

#[test]
fn a_moving_stand_goal_holds_the_base_command_at_zero_whatever_a_cmd_asks() {
    let command = |moving_stand: f32| {
        let mut cfg = quiet_config();
        cfg.goals.moving = 1.0;
        cfg.goals.moving_stand = moving_stand;
        let mut task = ManipulationTask::new(model(), cfg, 2, 4, Some(1)).unwrap();
        let mut loco_obs = vec![0.0; 2 * ObsLayout::locomotion().size()];
        let a: Vec<f32> =
            (0..2 * MANIPULATION_ACTIONS).map(|k| if k % MANIPULATION_ACTIONS >= 3 { 0.8 } else { 0.0 }).collect();
        task.command(&a, &mut loco_obs);
        task.base_command(0)
    };
    assert_eq!(command(1.0), [0.0; 3]);
    assert!(command(0.0).iter().all(|&c| c != 0.0), "{:?}", command(0.0));
}

#[test]
fn goal_progress_sums_to_the_distance_the_foot_closed() {
    let mut cfg = quiet_config();
    cfg.manipulation_rewards.weights.insert("goal_progress".into(), 1.0);
    cfg.reward_constants.manipulation_leg_only = true;
    let mut task = ManipulationTask::new(model(), cfg, 1, 4, Some(1)).unwrap();
    let goal = Vector3::new(0.45, -0.2, 0.15);
    task.set_goal(0, goal);
    assert_eq!(task.manipulation_leg(0), 0);
    let foot_distance = |t: &ManipulationTask| (t.sim().state(0).foot_pos_world[0] - goal).norm();
    let d0 = foot_distance(&task);
    let k = task.term_names().iter().position(|n| *n == "goal_progress").unwrap();
    let mut loco_obs = vec![0.0; ObsLayout::locomotion().size()];
    // The FR leg swings forward and up (hip, thigh, calf deltas), the base command stays zero.
    let a_mc = [0.0, -0.6, 0.4, 0.0, 0.0, 0.0];
    let mut sum = 0.0;
    for _ in 0..40 {
        task.command(&a_mc, &mut loco_obs);
        let out = task.step(&[0.0; 12]);
        assert!(!out.done[0]);
        sum += out.terms[k];
    }
    let closed = d0 - foot_distance(&task);
    assert!(closed.abs() > 0.02, "the foot moved: {closed}");
    assert!((sum - closed).abs() < 1e-4, "Σ goal_progress·dt {sum} vs distance closed {closed}");
}

#[test]
fn a_slew_limit_moves_the_base_command_toward_a_cmd_at_its_rate() {
    let mut cfg = quiet_config();
    cfg.command_slew_seconds = 0.5;
    let mut task = ManipulationTask::new(model(), cfg.clone(), 1, 4, Some(1)).unwrap();
    let mut loco_obs = vec![0.0; ObsLayout::locomotion().size()];
    // a_cmd asks for (1, −0.6, 0.5): the full forward and rightward speeds, half the yaw rate.
    let a_mc = [0.0, 0.0, 0.0, 1.0, -1.0, 0.5];
    let dt = cfg.policy_dt();
    // Half of each range per 0.5 s: 1 m/s, 0.6 m/s and 1 rad/s per 0.5 s.
    let rate = [1.0 / 0.5, 0.6 / 0.5, 1.0 / 0.5];
    // 30 steps (0.6 s): each component reaches a_cmd's value by 0.5 s and holds it.
    for k in 1..=30 {
        task.command(&a_mc, &mut loco_obs);
        let t = k as f32 * dt;
        let expected = [(rate[0] * t).min(1.0), -(rate[1] * t).min(0.6), (rate[2] * t).min(0.5)];
        let c = task.base_command(0);
        for j in 0..3 {
            assert!((c[j] - expected[j]).abs() < 1e-4, "step {k}: {c:?}, expected {expected:?}");
        }
        let a_loc = vec![0.0; 12];
        task.step(&a_loc);
    }
    // Without the limit the command is a_cmd's at once.
    let mut at_once = ManipulationTask::new(model(), quiet_config(), 1, 4, Some(1)).unwrap();
    at_once.command(&a_mc, &mut loco_obs);
    assert_eq!(at_once.base_command(0), [1.0, -0.6, 0.5]);
}

#[test]
fn a_forced_zero_base_command_overrides_a_cmd_and_a_moved_goal_keeps_its_leg() {
    let mut task = ManipulationTask::new(model(), quiet_config(), 1, 4, Some(1)).unwrap();
    let loco = ObsLayout::locomotion();
    let mut loco_obs = vec![0.0; loco.size()];
    let a_mc = [0.0, 0.0, 0.0, 1.0, -1.0, 0.5];
    task.command(&a_mc, &mut loco_obs);
    assert!(block(&loco, &loco_obs, "base_command").iter().all(|&c| c != 0.0), "a_cmd reaches the command");
    task.set_zero_base_command(true);
    task.command(&a_mc, &mut loco_obs);
    assert_eq!(block(&loco, &loco_obs, "base_command"), &[0.0; 3]);
    // A goal moving by less than the hysteresis past the hips' midline keeps the FR leg;
    // set_goal chooses afresh and takes the nearer FL leg.
    task.set_goal(0, Vector3::new(0.4, -0.01, 0.1));
    assert_eq!(task.manipulation_leg(0), 0);
    task.move_goal(0, Vector3::new(0.4, 0.01, 0.1));
    assert_eq!(task.manipulation_leg(0), 0, "hysteresis holds the leg");
    assert_eq!(task.goal_world(0), Vector3::new(0.4, 0.01, 0.1));
    task.set_goal(0, Vector3::new(0.4, 0.01, 0.1));
    assert_eq!(task.manipulation_leg(0), 1);
}

#[test]
fn with_a_return_time_a_leg_that_loses_the_role_goes_back_to_its_stance_first() {
    // FR swings its foot forward and up for 0.4 s, then the goal jumps behind the robot, to RL;
    // a_man keeps asking to swing, the locomotion legs hold the default pose.
    let q_init = alam_robot::default_joint_pose();
    let off_default =
        |q: &[f32], l: usize| (0..3).map(|k| (q[3 * l + k] - q_init[3 * l + k]).abs()).fold(0.0f32, f32::max);
    let run = |return_seconds: f32| {
        let mut cfg = quiet_config();
        cfg.manipulation_return_seconds = return_seconds;
        let mut task = ManipulationTask::new(model(), cfg, 1, 4, Some(1)).unwrap();
        let mut loco_obs = vec![0.0; ObsLayout::locomotion().size()];
        task.set_goal(0, Vector3::new(0.45, -0.2, 0.15));
        assert_eq!(task.manipulation_leg(0), 0);
        let a_mc = [0.0, -0.6, 0.4, 0.0, 0.0, 0.0];
        for _ in 0..20 {
            task.command(&a_mc, &mut loco_obs);
            task.step(&[0.0; 12]);
        }
        assert!(off_default(&task.sim().state(0).q, 0) > 0.1, "FR swung");
        task.set_goal(0, Vector3::new(-0.5, 0.2, 0.15));
        let (mut legs, mut fr, mut rl) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..40 {
            legs.push(task.manipulation_leg(0));
            task.command(&a_mc, &mut loco_obs);
            task.step(&[0.0; 12]);
            let q = task.sim().state(0).q;
            fr.push(off_default(&q, 0));
            rl.push(off_default(&q, 3));
        }
        (legs, fr, rl)
    };
    // The paper's reading: RL takes the role at once and a_man moves it from the first step.
    // (On three legs the stance legs sag under the load, so RL is measured by how much its
    // joints change, not by their distance from the default pose.)
    let spread = |d: &[f32]| d.iter().cloned().fold(0.0f32, f32::max) - d.iter().cloned().fold(f32::MAX, f32::min);
    let (legs, _, rl) = run(0.0);
    assert!(legs.iter().all(|&l| l == 3), "{legs:?}");
    assert!(spread(&rl) > 0.5, "a_man moves RL at once: {rl:?}");
    // 0.5 s (25 steps): FR keeps the role while it goes back toward the default pose, a_man
    // (0.15 rad a step on the thigh) no longer moving it, and RL stands; then RL takes over.
    // (The PD gains let the joints lag their smooth path: measured 0.31 rad off at the
    // start, 0.13 at the end.)
    let (legs, fr, rl) = run(0.5);
    let switch = legs.iter().position(|&l| l == 3).expect("RL takes over");
    assert!((25..=26).contains(&switch) && legs[switch..].iter().all(|&l| l == 3), "{legs:?}");
    assert!(legs[..switch].iter().all(|&l| l == 0), "{legs:?}");
    let peak = fr[..switch].iter().cloned().fold(0.0f32, f32::max);
    assert!(peak < 0.4 && fr[switch - 1] < 0.5 * peak, "FR off its default pose, rad, step by step: {fr:?}");
    assert!(spread(&rl[..switch]) < 0.2, "RL stood: {rl:?}");
}

#[test]
fn config_selects_baselines_with_one_line_and_rejects_unknown_keys() {
    let cfg: TaskConfig = toml::from_str("balance = \"vhip\"\nleg_selection = { fixed = \"RL\" }").unwrap();
    assert_eq!(cfg.balance, Balance::Vhip);
    assert_eq!(cfg.leg_selection, LegSelection::Fixed(LegName(3)));
    let cfg: TaskConfig = toml::from_str("balance = \"none\"\nleg_selection = \"nearest\"").unwrap();
    assert_eq!((cfg.balance, cfg.leg_selection), (Balance::None, LegSelection::Nearest));
    let err = toml::from_str::<TaskConfig>("balanse = \"cof\"").unwrap_err().to_string();
    assert!(err.contains("balanse"), "{err}");
    let err = toml::from_str::<TaskConfig>("leg_selection = { fixed = \"XX\" }").unwrap_err().to_string();
    assert!(err.contains("XX") && err.contains("FR"), "{err}");
    let cfg: TaskConfig = toml::from_str("[locomotion_rewards.weights]\nno_such_term = 1.0").unwrap();
    let err = LocomotionTask::new(model(), cfg, 1, 0, Some(1)).err().unwrap().to_string();
    assert!(err.contains("no_such_term"), "{err}");
}

#[test]
fn resolving_the_weights_names_every_term_in_force_and_unknown_names_are_refused() {
    let mut cfg: TaskConfig = toml::from_str("[locomotion_rewards.weights]\nfeet_slip = -0.5").unwrap();
    cfg.resolve_reward_weights();
    let names = |t: Vec<alam_task::rewards::TermInForce>| t.into_iter().map(|t| t.name.to_string()).collect::<Vec<_>>();
    let loco: Vec<String> = cfg.locomotion_rewards.weights.keys().cloned().collect();
    let mut expected = names(cfg.locomotion_terms_in_force());
    expected.sort();
    assert_eq!(loco, expected);
    assert_eq!(cfg.manipulation_rewards.weights.len(), cfg.manipulation_terms_in_force().len());
    assert_eq!(cfg.locomotion_rewards.weights["feet_slip"], -0.5);
    assert_eq!(cfg.locomotion_rewards.weights["orientation"], 1.0);
    let slip = cfg.locomotion_terms_in_force().into_iter().find(|t| t.name == "feet_slip").unwrap();
    assert_eq!((slip.weight, slip.default_weight, slip.source), (-0.5, -0.12, "Table 2"));
    // Resolved, the same task: the same rewards.
    let before: TaskConfig = toml::from_str("[locomotion_rewards.weights]\nfeet_slip = -0.5").unwrap();
    let reward = |c: TaskConfig| {
        let mut task = LocomotionTask::new(model(), TaskConfig { p_all_locomotion: 0.0, ..c }, 2, 3, Some(1)).unwrap();
        task.step(&[0.1; 24]).reward.clone()
    };
    assert_eq!(reward(before), reward(cfg));
    let cfg: TaskConfig = toml::from_str("[manipulation_rewards.weights]\nno_such_term = 1.0").unwrap();
    let err = cfg.validate().unwrap_err();
    assert!(err.contains("manipulation_rewards.weights.no_such_term") && err.contains("goal_tracking"), "{err}");
}

#[test]
fn envs_restarted_mid_stage_begin_under_the_curriculum_there() {
    let mut cfg = quiet_config();
    cfg.curriculum.four_leg_ramp = [0.2, 0.4];
    let four_legs = |task: &LocomotionTask| (0..task.num_envs()).filter(|&i| task.leg_states(i) == [true; 4]).count();
    // Built as eval builds it: the task's mix (p_all_locomotion 0.2), so some envs on three legs.
    let fresh = LocomotionTask::new(model(), cfg.clone(), 32, 4, Some(1)).unwrap();
    assert!(four_legs(&fresh) < 32, "the task's own mix puts some of 32 envs on three legs");
    // Rebuilt at 10 % of the stage: inside the four-legs-first phase, so every env on four legs.
    let early = LocomotionTask::new(model(), cfg.clone(), 32, 4, Some(1)).unwrap().restarted_at(0.1);
    assert_eq!(four_legs(&early), 32);
    assert_eq!(early.schedule(), cfg.curriculum.at(0.1));
}

#[test]
fn a_zero_share_held_at_zero_leaves_a_training_runs_streams_as_without_zeros() {
    // `zero_probability` 0.1 under `zero_command_ramp = [1, 1]` (zeros only after the stage's
    // iterations): built for training before that point, the commands are those of
    // `zero_probability = 0`, so the key does not move a run from scratch before it is on.
    let commands = |p: f32, for_training: bool| {
        let mut cfg = TaskConfig { command_resample_seconds: 0.1, ..quiet_config() };
        cfg.commands.zero_probability = p;
        cfg.curriculum.zero_command_ramp = [1.0, 1.0];
        let mut task = if for_training {
            LocomotionTask::for_training(model(), cfg, 8, 3, Some(1), 0.5).unwrap()
        } else {
            LocomotionTask::new(model(), cfg, 8, 3, Some(1)).unwrap().restarted_at(0.5)
        };
        let mut seen = Vec::new();
        for _ in 0..20 {
            task.step(&[0.0; 96]);
            seen.extend((0..8).map(|i| task.command(i)));
        }
        seen
    };
    let without = commands(0.0, true);
    assert_eq!(commands(0.1, true), without);
    // Built as eval builds it, the first episodes draw at the full share, one number more each.
    assert_ne!(commands(0.1, false), without);
}

#[test]
fn restored_snapshots_of_both_tasks_go_on_bit_identically() {
    // Noise, randomisation, short episodes (resets and new scripted legs after the cut).
    let mut cfg =
        TaskConfig { sim: SimConfig { robots_per_world: 3, ..SimConfig::default() }, ..TaskConfig::default() };
    cfg.sim.episode_seconds = 0.4;
    let n = 5;
    let loco_step = |t: &mut LocomotionTask, step: usize| {
        let a: Vec<f32> = (0..n * 12).map(|k| 0.3 * ((k * 7 + step) as f32).sin()).collect();
        let reward = t.step(&a).reward.clone();
        let mut obs = vec![0.0; n * t.layout().size()];
        let mut privileged = vec![0.0; n * t.privileged_layout().size()];
        t.observe(&mut obs, &mut privileged);
        (reward, obs, privileged)
    };
    let mut through = LocomotionTask::new(model(), cfg.clone(), n, 11, Some(1)).unwrap();
    (0..30).for_each(|s| drop(loco_step(&mut through, s)));
    let bytes = rmp_serde::to_vec(&through.snapshot()).unwrap();
    let mut resumed = LocomotionTask::new(model(), cfg.clone(), n, 12, Some(2)).unwrap();
    resumed.restore(rmp_serde::from_slice(&bytes).unwrap()).unwrap();
    for s in 30..60 {
        assert_eq!(loco_step(&mut through, s), loco_step(&mut resumed, s), "locomotion step {s}");
    }
    let wrong = LocomotionTask::new(model(), cfg.clone(), n + 1, 11, Some(1)).unwrap();
    assert!(resumed.restore(wrong.snapshot()).is_err(), "a snapshot of another size is refused");

    let manip_step = |t: &mut ManipulationTask, step: usize| {
        let a: Vec<f32> = (0..n * MANIPULATION_ACTIONS).map(|k| 0.5 * ((k * 3 + step) as f32).cos()).collect();
        let mut loco_obs = vec![0.0; n * ObsLayout::locomotion().size()];
        t.command(&a, &mut loco_obs);
        let a_loc: Vec<f32> = (0..n * 12).map(|k| 0.2 * ((k + step) as f32).sin()).collect();
        let reward = t.step(&a_loc).reward.clone();
        let mut obs = vec![0.0; n * t.layout().size()];
        t.observe(&mut obs);
        (reward, loco_obs, obs)
    };
    let mut through = ManipulationTask::new(model(), cfg.clone(), n, 11, Some(1)).unwrap();
    (0..30).for_each(|s| drop(manip_step(&mut through, s)));
    let bytes = rmp_serde::to_vec(&through.snapshot()).unwrap();
    let mut resumed = ManipulationTask::new(model(), cfg, n, 12, Some(2)).unwrap();
    resumed.restore(rmp_serde::from_slice(&bytes).unwrap()).unwrap();
    for s in 30..60 {
        assert_eq!(manip_step(&mut through, s), manip_step(&mut resumed, s), "manipulation step {s}");
    }
}

#[test]
fn a_stance_hold_keeps_the_manipulation_leg_still_until_it_is_over() {
    // The manipulation foot's travel in the base frame over `steps` policy steps of a_man = 0.6.
    let travel = |hold: f32, steps: usize| {
        let cfg = TaskConfig { manipulation_hold_seconds: hold, ..quiet_config() };
        let mut task = ManipulationTask::new(model(), cfg, 1, 5, Some(1)).unwrap();
        let mut loco_obs = vec![0.0; ObsLayout::locomotion().size()];
        let leg = task.manipulation_leg(0);
        let start = task.sim().state(0).foot_pos_base[leg];
        for _ in 0..steps {
            task.command(&[0.6, 0.6, -0.6, 0.0, 0.0, 0.0], &mut loco_obs);
            assert!(!task.step(&[0.0; 12]).done[0]);
        }
        assert_eq!(task.manipulation_leg(0), leg, "the goal keeps its leg");
        (task.sim().state(0).foot_pos_base[leg] - start).norm()
    };
    // 0.3 s = 15 policy steps: after 12 the held foot has only settled under the trunk's
    // weight (≈ 4 cm), the free one has gone ≈ 30 cm.
    let (held, free) = (travel(0.3, 12), travel(0.0, 12));
    assert!(held < 0.06, "held foot moved {held} m");
    assert!(free > 0.2, "free foot moved only {free} m");
    // Once the hold is over a_man moves it.
    let after = travel(0.3, 30);
    assert!(after > 0.2, "after the hold the foot moved only {after} m");
}
