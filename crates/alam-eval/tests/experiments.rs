//! The experiments measured against a reference policy whose answers are known in advance
//! (it holds every foot still), and the files an eval writes.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use alam_eval::config::LocomotionConfig;
use alam_eval::config::TrackingConfig;
use alam_eval::figures::FIGURE_SIZE;
use alam_eval::locomotion::{self, LocomotionActor};
use alam_eval::{EvalConfig, EvalError, EvalSetup, Experiment, HoldStill, Policy, report, stand, touch, tracking};
use alam_robot::RobotModel;
use alam_sim::SimConfig;
use alam_task::TaskConfig;
use alam_train::envs::LocomotionEnv;
use nalgebra::Vector3;

fn setup() -> EvalSetup {
    let task = TaskConfig { sim: SimConfig { robots_per_world: 4, ..SimConfig::default() }, ..TaskConfig::default() };
    EvalSetup::nominal(Arc::new(RobotModel::go1()), task, Some(1))
}

/// The FR foot where every env starts (nominal reset: the default pose, facing +x).
fn fr_foot(s: &EvalSetup) -> Vector3<f32> {
    s.task(1, 0, 1.0).unwrap().sim().state(0).foot_pos_world[0]
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("alam-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_tracking_error_of_a_still_foot_is_its_known_distance_to_the_goal() {
    let s = setup();
    let foot = fr_foot(&s);
    let offsets = [Vector3::new(0.0, -0.25, 0.1), Vector3::new(0.15, -0.1, 0.2), Vector3::new(0.3, -0.2, 0.05)];
    let goals: Vec<Vector3<f32>> = offsets.iter().map(|d| foot + d).collect();
    let cfg = TrackingConfig { seed: 0, goals: 3, settle_seconds: 1.0, window_seconds: 0.5 };
    // Batches of two: the third goal runs in a second batch.
    let r = tracking::run(&s, &HoldStill, &cfg, &goals, 2, None).unwrap();
    assert_eq!(r.falls, 0);
    for (t, d) in r.trials.iter().zip(&offsets) {
        assert_eq!(t.leg, "FR", "the goal is nearest the FR hip");
        let e = t.error_m.expect("no fall");
        assert!(t.fall.is_none() && t.leg_switches == 0, "{t:?}");
        assert!((e - d.norm()).abs() < 0.004, "error {e} m, the goal is {} m from the foot", d.norm());
    }
    let expected = offsets.iter().map(|d| d.norm()).sum::<f32>() / 3.0;
    assert!((r.mean_error_m.unwrap() - expected).abs() < 0.004);
    assert_eq!(r.by_height.iter().map(|b| b.goals).sum::<usize>(), 3);
}

#[test]
fn a_goal_at_the_foot_is_touched_at_once_and_a_far_one_never() {
    let s = setup();
    let foot = fr_foot(&s);
    let (near, far) = (foot + Vector3::new(0.0, 0.0, 0.02), foot + Vector3::new(0.3, -0.4, 0.0));
    let sequences = vec![vec![near], vec![far], vec![near, far]];
    let rules = touch::TouchRules { experiment: "test", threshold: 0.05, timeout_seconds: 1.0, seed: 0, batch: 8 };
    let trials = touch::run(&s, &HoldStill, &sequences, &rules, &|k| k == 2, None).unwrap();
    let dt = s.policy_dt();
    assert!(trials[0].completed() && !trials[0].fell);
    assert_eq!(trials[0].touches.len(), 1);
    assert!((trials[0].touches[0].seconds - dt).abs() < 1e-6, "touched on the first step");
    assert_eq!(trials[0].touches[0].leg, "FR");
    assert!(!trials[1].completed() && trials[1].touches.is_empty());
    let closest = trials[1].closest_untouched_m.unwrap();
    assert!((closest - 0.5).abs() < 0.004, "closest {closest} m, the goal is 0.5 m from the foot");
    assert_eq!(trials[2].touches.len(), 1, "the first goal of the sequence only");
    assert!(trials[2].completion_seconds().is_none());
    assert!(!trials[2].path.is_empty() && trials[0].path.is_empty(), "paths only where asked");
}

#[test]
fn standing_trials_move_each_leg_in_turn_and_classify_the_base_by_the_radius() {
    let s = setup();
    let run = |radius, phase_seconds| {
        let cfg = alam_eval::config::StandConfig {
            seed: 0,
            trials: 4,
            seconds: 2.0,
            stay_put_radius: radius,
            settle_seconds: 1.0,
            phase_seconds,
            ..Default::default()
        };
        stand::run(&s, &HoldStill, &cfg, 4, None).unwrap()
    };
    let r = run(0.15, 0.0);
    // Training's validation stand starts the same figure elsewhere: other goals, the same feet.
    let shifted = run(0.15, 10.0);
    for (a, b) in r.trials.iter().zip(&shifted.trials) {
        let (a, b) = (a.mean_goal_distance_m.unwrap(), b.mean_goal_distance_m.unwrap());
        assert!((a - b).abs() > 1e-3, "phase 10 s: {b} m against {a} m");
    }
    assert_eq!(r.falls, 0);
    let legs: Vec<&str> = r.trials.iter().map(|t| t.leg.as_str()).collect();
    assert_eq!(legs, ["FR", "FL", "RR", "RL"]);
    // Standing on its default pose (no policy), the trunk sways on the PD-sprung legs
    // (measured: ~8.6 cm fore–aft in the first 2 s) while the feet stay put.
    let moved: Vec<f32> = r.trials.iter().map(|t| t.base_max_displacement_m).collect();
    assert!(moved.iter().all(|&m| m > 0.01 && m < 0.15), "base moved {moved:?} m");
    assert_eq!(r.stayed_put, 4);
    assert_eq!(run(0.005, 0.0).stayed_put, 0, "the same motion is not 'put' within 5 mm");
    assert!(r.com_max_distance_m < 0.15 && r.com_mean_distance_m <= r.com_max_distance_m);
    for t in &r.trials {
        assert_eq!(t.com_path.len(), s.steps(2.0));
        let max = t.com_path.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f32::max);
        assert_eq!(max, t.com_max_distance_m);
        // The goal moves on 70 % of the reach sphere around the hip while the foot stands.
        let (d, whole) = (t.mean_goal_distance_m.unwrap(), t.mean_goal_distance_whole_m.unwrap());
        assert!(d > 0.05 && d < 0.6, "{d}");
        // The settled mean is the second half's: with the whole's it gives the first half's.
        assert!(d != whole && (2.0 * whole - d) > 0.05, "{whole} over 2 s, {d} over the last 1 s");
    }
}

fn check_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}: PNG signature", path.display());
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!((info.width, info.height), FIGURE_SIZE, "{}", path.display());
    assert!(buf.iter().any(|&b| b != 255), "{}: not blank", path.display());
}

#[test]
fn an_eval_writes_results_figures_and_trajectories_that_read_back() {
    let s = setup();
    let cfg = EvalConfig::from_toml(include_str!("../../../configs/eval_smoke.toml"), "eval_smoke.toml").unwrap();
    let out = temp_dir("report");
    let mut started = Vec::new();
    let mut results =
        alam_eval::evaluate(&s, &HoldStill, &cfg, &Experiment::ALL, &out, &mut |e| started.push(e)).unwrap();
    assert_eq!(started, Experiment::ALL);
    results.command = "alam eval --run R --config C".into();
    let files = report::write_report(&results, &out).unwrap();
    let pngs: Vec<&PathBuf> = files.iter().filter(|f| f.extension().is_some_and(|e| e == "png")).collect();
    assert_eq!(pngs.len(), 9, "{files:?}");
    for p in pngs {
        check_png(p);
    }
    for e in Experiment::ALL.into_iter().filter(|&e| e != Experiment::Locomotion) {
        let mcap = out.join(format!("{}.mcap", e.name()));
        assert!(std::fs::metadata(&mcap).unwrap().len() > 1000, "{}", mcap.display());
    }
    let back = report::read_results(&out).unwrap();
    let loco = back.locomotion.as_ref().unwrap();
    assert_eq!((loco.three_leg.episodes, loco.four_leg.episodes), (8, 4));
    assert_eq!(loco.three_leg.by_leg.as_ref().unwrap().len(), 4);
    assert_eq!(loco.hand_over.as_ref().map(|h| h.episodes), Some(4));
    let episodes = std::fs::read_to_string(out.join("locomotion_episodes.csv")).unwrap();
    assert_eq!(episodes.lines().count(), 1 + 12 + 4, "a header and one row per episode");
    assert_eq!(back.tracking.as_ref().unwrap().trials.len(), cfg.tracking.goals);
    assert_eq!(back.radial.as_ref().unwrap().trials.len(), 60 * cfg.radial.trials);
    assert_eq!(back.far.as_ref().unwrap().rows.len(), 20);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("alam eval --run R --config C"), "the command is printed");
    assert!(md.contains("timeout_seconds"), "the settings are printed");
    let again = EvalConfig::load(&out.join(report::CONFIG_FILE)).unwrap();
    assert_eq!(again, cfg, "eval.toml reproduces the settings");
    let table = report::compare(&[out.clone(), out.clone()]).unwrap();
    assert!(table.lines().any(|l| l.starts_with("| tracking: mean error, cm |")), "{table}");
    assert_eq!(table.lines().next().unwrap().matches('|').count(), 5, "metric, two evals, paper");
    // A results file of another simulator (scripts/sim2sim_mujoco.py writes the same keys).
    let mut other: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    other["simulator"] = "mujoco 4.2.0, urdf: go1.urdf".into();
    let file = out.join("other.json");
    std::fs::write(&file, other.to_string()).unwrap();
    let table = report::compare(&[out.clone(), file]).unwrap();
    let header = table.lines().next().unwrap();
    assert!(header.contains("(rapier)") && header.contains("other.json` (mujoco 4.2.0, urdf: go1.urdf)"), "{header}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_eval_settings_name_the_key() {
    let e = EvalConfig::from_toml("[tracking]\ngoalz = 3\n", "x.toml").unwrap_err().to_string();
    assert!(e.contains("x.toml") && e.contains("tracking") && e.contains("goalz"), "{e}");
    let e = EvalConfig::from_toml("[far]\nsuccess_threshold = -1.0\n", "x.toml").unwrap_err().to_string();
    assert!(e.contains("far.success_threshold") && e.contains("> 0"), "{e}");
    let e = EvalConfig::from_toml("[stand]\ntrials = 0\n", "x.toml").unwrap_err().to_string();
    assert!(e.contains("stand.trials"), "{e}");
}

/// A locomotion policy that folds every leg: the trunk lands on the ground, a fall every time.
struct Collapse;

impl LocomotionActor for Collapse {
    fn name(&self) -> String {
        "collapse".into()
    }
    fn act(&mut self, _: &mut LocomotionEnv, _: &[bool], actions: &mut [f32]) {
        for (j, a) in actions.iter_mut().enumerate() {
            // Thighs forward and calves folded to their limits (α = 0.25: 40 × 0.25 = 10 rad).
            *a = if j % 3 == 0 {
                0.0
            } else if j % 3 == 1 {
                40.0
            } else {
                -40.0
            };
        }
    }
}

struct CollapsePolicy;

/// [`Collapse`] under the manipulation task: a zero a_mc, every leg folded.
struct CollapseAgent {
    task: alam_task::ManipulationTask,
    a_mc: Vec<f32>,
    loco_obs: Vec<f32>,
    a_loc: Vec<f32>,
}

impl alam_eval::harness::Agent for CollapseAgent {
    fn task(&self) -> &alam_task::ManipulationTask {
        &self.task
    }
    fn task_mut(&mut self) -> &mut alam_task::ManipulationTask {
        &mut self.task
    }
    fn step(&mut self, ended: &mut [bool]) {
        self.task.command(&self.a_mc, &mut self.loco_obs);
        for (j, a) in self.a_loc.iter_mut().enumerate() {
            *a = [0.0, 40.0, -40.0][j % 3];
        }
        ended.copy_from_slice(&self.task.step(&self.a_loc).done);
    }
}

impl Policy for CollapsePolicy {
    fn name(&self) -> String {
        "collapse".into()
    }
    fn attach(&self, task: alam_task::ManipulationTask) -> Result<Box<dyn alam_eval::harness::Agent>, EvalError> {
        let n = task.num_envs();
        let (a_mc, a_loc) = (vec![0.0; n * alam_task::MANIPULATION_ACTIONS], vec![0.0; n * 12]);
        Ok(Box::new(CollapseAgent {
            a_mc,
            loco_obs: vec![0.0; n * alam_task::ObsLayout::locomotion().size()],
            a_loc,
            task,
        }))
    }
    fn locomotion(&self, _: usize) -> Result<Box<dyn LocomotionActor>, EvalError> {
        Ok(Box::new(Collapse))
    }
}

#[test]
fn the_locomotion_eval_of_known_policies() {
    let s = setup();
    let cfg = LocomotionConfig {
        episodes: 8,
        four_leg_episodes: 4,
        seconds: 3.0,
        settle_seconds: 0.5,
        seed: 3,
        hand_over_episodes: 4,
        hand_over_seconds: [0.5, 1.0],
    };
    // Standing still on four legs: no fall, and the CoM stays within the few centimetres the
    // default pose settles by (measured: 4.8 cm mean over 3 s); the three-leg set is split
    // evenly over the legs.
    let still = locomotion::run(&s, &HoldStill, &cfg, 64).unwrap();
    assert_eq!(still.four_leg.episodes, 4);
    assert_eq!(still.four_leg.fall_rate, 0.0, "{still:?}");
    assert!((still.four_leg.mean_survival_s - 3.0).abs() < 0.03, "{still:?}");
    assert!(still.four_leg.com_drift_m.unwrap() < 0.1, "{still:?}");
    let by_leg = still.three_leg.by_leg.as_ref().unwrap();
    assert!(by_leg.values().all(|l| l.episodes == 2), "{by_leg:?}");
    // Standing still, the error by heading is about the commanded speed (≥ 0.3 m/s), and the
    // worst (leg, heading) pair is one of them.
    let headings =
        |l: &locomotion::LegSetResult| (0..3).filter_map(|k| l.lin_vel_error_by_heading.get(k)).collect::<Vec<_>>();
    let all: Vec<f32> = by_leg.values().flat_map(headings).chain(headings(&still.four_leg)).collect();
    assert!(!all.is_empty() && all.iter().all(|&e| e >= 0.25), "{all:?}");
    let (leg, _, worst) = still.worst_heading().unwrap();
    assert!(by_leg.contains_key(leg) && headings(&by_leg[leg]).contains(&worst), "{leg} {worst}");
    // The hand-over set: one episode per first leg, apart from the three-leg set.
    let hand_over = still.hand_over.as_ref().unwrap();
    assert_eq!(hand_over.episodes, 4);
    assert!(hand_over.by_leg.as_ref().unwrap().values().all(|l| l.episodes == 1), "{hand_over:?}");
    assert_eq!(still.three_leg.episodes, 8);
    // Every episode is recorded in trial order: four-leg ones hold no manipulation foot; a
    // three-leg one had its manipulation foot on the ground while the leg held its stance.
    assert_eq!(still.episodes.len(), 16);
    for (k, e) in still.episodes.iter().enumerate() {
        assert_eq!(e.leg, (!(8..12).contains(&k)).then_some(k % 4), "{e:?}");
        assert_eq!(e.hand_over, k >= 12, "{e:?}");
        // Every 0.5–1 s over 3 s: 2–6 hand-overs (the first counts from the episode's start).
        assert!(if e.hand_over { (2..=6).contains(&e.hand_overs) } else { e.hand_overs == 0 }, "{e:?}");
        assert_eq!(e.fell, e.seconds < 2.99, "{e:?}");
        match e.leg {
            None => assert_eq!((e.manipulation_foot, e.manipulation_foot_contact), ([0.0; 3], 0.0), "{e:?}"),
            Some(_) => assert!(e.manipulation_foot_contact > 0.0, "{e:?}"),
        }
        assert_eq!(e.csv_row().split(',').count(), locomotion::EpisodeRecord::CSV_HEADER.split(',').count());
    }
    // Folding every leg: every episode falls, on three legs and on four.
    let fall = locomotion::run(&s, &CollapsePolicy, &cfg, 64).unwrap();
    assert_eq!(fall.three_leg.fall_rate, 1.0, "{fall:?}");
    assert_eq!(fall.four_leg.fall_rate, 1.0, "{fall:?}");
    assert!(fall.four_leg.mean_survival_s < 3.0);
    assert!(fall.episodes.iter().all(|e| e.fell && e.seconds < 3.0), "{:?}", fall.episodes);
}

#[test]
fn a_tracking_trial_that_falls_says_when_and_how() {
    let s = setup();
    let foot = fr_foot(&s);
    let goals = vec![foot + Vector3::new(0.1, -0.1, 0.1); 2];
    let cfg = TrackingConfig { seed: 0, goals: 2, settle_seconds: 2.0, window_seconds: 0.5 };
    let r = tracking::run(&s, &CollapsePolicy, &cfg, &goals, 2, None).unwrap();
    assert_eq!(r.falls, 2);
    for t in &r.trials {
        assert!(t.error_m.is_none(), "{t:?}");
        let f = t.fall.as_ref().expect("a fall has its context");
        assert!(f.time_s > 0.0 && f.time_s < 2.0, "{f:?}");
        assert_eq!(f.leg, "FR");
        assert_eq!(f.command, [0.0; 3], "a zero a_cmd asks for no motion");
        assert!(f.since_leg_switch_s.is_none() && t.leg_switches == 0, "{t:?}");
    }
}
