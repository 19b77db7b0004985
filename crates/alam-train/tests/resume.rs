//! A run stopped at checkpoints and resumed ends bit-identical to an uninterrupted run that
//! never checkpoints (so checkpoints neither rebuild nor disturb the envs), and a run's result
//! does not depend on its thread count.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use burn::tensor::{Device, Tensor, TensorData};

use alam_ppo::Runner;
use alam_task::ObsLayout;
use alam_train::config::StdAnneal;
use alam_train::run::ENV_STATE;
use alam_train::{IterationReport, Progress, RunDir, Stage, TrainConfig, TrainOptions, TrainOutcome, train};

/// Raises the stop flag after `at` iterations of `stage`, as Ctrl-C does.
struct StopAt {
    stage: Stage,
    at: u64,
    flag: Arc<AtomicBool>,
}

impl Progress for StopAt {
    fn iteration(&mut self, r: &IterationReport) {
        if r.stage == self.stage && r.iteration == self.at {
            self.flag.store(true, Ordering::SeqCst);
        }
    }
}

fn smoke() -> TrainConfig {
    TrainConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/smoke.toml")).unwrap()
}

fn run_dir(name: &str) -> RunDir {
    let path = std::env::temp_dir().join(format!("alam-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&path);
    RunDir::new(path)
}

fn options(run: &RunDir, stop: Arc<AtomicBool>) -> TrainOptions {
    TrainOptions { run: run.clone(), threads: Some(2), only: None, stop }
}

struct Quiet;
impl Progress for Quiet {}

fn text(run: &RunDir, stage: Stage, file: &str) -> String {
    std::fs::read_to_string(run.final_checkpoint(stage).join(file)).unwrap()
}

/// A fingerprint of a stage's final weights: its network's outputs on fixed inputs (the
/// weight files themselves hold random parameter ids).
fn outputs(run: &RunDir, stage: Stage) -> Vec<f32> {
    let dir = run.final_checkpoint(stage);
    let input = |n: usize| -> Vec<f32> { (0..n).map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0).collect() };
    if stage == Stage::Adaptation {
        let device = Device::flex();
        let (module, cfg) = alam_ppo::adaptation::load_module(&dir, &device).unwrap();
        let step = ObsLayout::locomotion().size();
        let x = Tensor::<3>::from_data(TensorData::new(input(2 * cfg.history * step), [2, cfg.history, step]), &device);
        return module.forward(x).into_data().try_to_vec::<f32>().unwrap();
    }
    let runner = Runner::from_checkpoint(&dir, 2, Device::flex().autodiff()).unwrap();
    let [d, p, a] = runner.sizes();
    let mut actions = vec![0.0; 2 * a];
    runner.ppo.act_mean(&input(2 * d), &input(2 * p), &vec![1.0; 2 * a], &mut actions);
    actions.extend(runner.ppo.values(&input(2 * d), &input(2 * p)));
    actions
}

#[test]
fn resume_from_a_checkpoint_equals_the_uninterrupted_run_that_never_checkpoints() {
    let mut cfg = smoke();
    // The std ceiling in force from the locomotion stage's checkpoint on.
    cfg.locomotion.std_anneal = Some(StdAnneal { ramp: [0.3, 0.7], final_std: 0.2 });
    let model = Arc::new(alam_robot::RobotModel::go1());

    // No periodic checkpoint at all: checkpoints must neither rebuild nor disturb the envs.
    let mut uninterrupted = cfg.clone();
    uninterrupted.locomotion.save_every = 1000;
    uninterrupted.adaptation.save_every = 1000;
    uninterrupted.manipulation.save_every = 1000;
    let straight = run_dir("straight");
    straight.prepare_fresh(&uninterrupted, false).unwrap();
    let flag = Arc::new(AtomicBool::new(false));
    let mut never = StopAt { stage: Stage::Locomotion, at: u64::MAX, flag: flag.clone() };
    assert_eq!(
        train(model.clone(), &uninterrupted, &options(&straight, flag), &mut never).unwrap(),
        TrainOutcome::Finished
    );
    assert!(straight.latest_checkpoint(Stage::Locomotion).is_none());

    // Stopped in every stage: at locomotion's periodic checkpoint (iteration 3 of 6), at
    // iteration 4 (between checkpoints, as on Ctrl-C), at adaptation's 2 of 4, manipulation's 3 of 4.
    let resumed = run_dir("resumed");
    resumed.prepare_fresh(&cfg, false).unwrap();
    let stops = [(Stage::Locomotion, 3), (Stage::Locomotion, 4), (Stage::Adaptation, 2), (Stage::Manipulation, 3)];
    for (stage, at) in stops {
        let flag = Arc::new(AtomicBool::new(false));
        let mut stop = StopAt { stage, at, flag: flag.clone() };
        let outcome = train(model.clone(), &cfg, &options(&resumed, flag), &mut stop).unwrap();
        assert_eq!(outcome, TrainOutcome::Interrupted { stage, iteration: at });
        assert!(resumed.checkpoint(stage, at).join(ENV_STATE).is_file(), "{stage:?} {at}: the envs are saved");
        assert!(!resumed.stage_finished(stage));
    }
    assert!(
        !resumed.checkpoint(Stage::Locomotion, 3).join(ENV_STATE).exists(),
        "only the newest checkpoint keeps the envs' state"
    );
    let flag = Arc::new(AtomicBool::new(false));
    let mut never = StopAt { stage: Stage::Locomotion, at: u64::MAX, flag: flag.clone() };
    assert_eq!(train(model, &cfg, &options(&resumed, flag), &mut never).unwrap(), TrainOutcome::Finished);

    for stage in Stage::ALL {
        assert_eq!(outputs(&straight, stage), outputs(&resumed, stage), "{stage:?} weights");
        assert_eq!(text(&straight, stage, "state.json"), text(&resumed, stage, "state.json"), "{stage:?} state");
    }
    // Each invocation wrote its own log part.
    assert!(resumed.path.join("train.mcap").is_file() && resumed.path.join("train.5.mcap").is_file());
}

#[test]
fn locomotion_on_one_thread_equals_locomotion_on_two() {
    let cfg = smoke();
    let model = Arc::new(alam_robot::RobotModel::go1());
    let runs = [1, 2].map(|threads| {
        let run = run_dir(&format!("threads-{threads}"));
        run.prepare_fresh(&cfg, false).unwrap();
        let only = Some((Stage::Locomotion, run.path.clone()));
        let opts = TrainOptions { run: run.clone(), threads: Some(threads), only, stop: Arc::default() };
        assert_eq!(train(model.clone(), &cfg, &opts, &mut Quiet).unwrap(), TrainOutcome::Finished);
        run
    });
    let stage = Stage::Locomotion;
    assert_eq!(outputs(&runs[0], stage), outputs(&runs[1], stage), "weights");
    assert_eq!(text(&runs[0], stage, "state.json"), text(&runs[1], stage, "state.json"), "state");
}

/// Records each locomotion iteration's zero-command share.
struct ZeroShares(Vec<(u64, f64)>);
impl Progress for ZeroShares {
    fn iteration(&mut self, r: &IterationReport) {
        if r.stage == Stage::Locomotion {
            self.0.push((r.iteration, r.record["zero_command_scale"].as_f64().unwrap()));
        }
    }
}

#[test]
fn extra_iterations_run_after_the_curriculum_with_its_end_ramps_on() {
    let mut cfg = smoke();
    cfg.locomotion.extra_iterations = 3;
    cfg.task.commands.zero_probability = 0.5;
    cfg.task.curriculum.zero_command_ramp = [1.0, 1.0];
    let run = run_dir("extra");
    run.prepare_fresh(&cfg, false).unwrap();
    let opts = TrainOptions { only: Some((Stage::Locomotion, run.path.clone())), ..options(&run, Arc::default()) };
    let mut shares = ZeroShares(Vec::new());
    let model = Arc::new(alam_robot::RobotModel::go1());
    assert_eq!(train(model, &cfg, &opts, &mut shares).unwrap(), TrainOutcome::Finished);
    let n = cfg.locomotion.iterations;
    // Iteration k (1-based) trains at progress (k − 1) / iterations: the ramp [1, 1] is on
    // from the first extra iteration.
    let expected: Vec<(u64, f64)> = (1..=n + 3).map(|k| (k, if k > n { 1.0 } else { 0.0 })).collect();
    assert_eq!(shares.0, expected);
    assert!(run.stage_finished(Stage::Locomotion));
}

#[test]
fn the_std_ceiling_brings_the_action_std_down_to_its_final_value() {
    let model = Arc::new(alam_robot::RobotModel::go1());
    let final_std = |anneal: Option<StdAnneal>| {
        let mut cfg = smoke();
        cfg.locomotion.std_anneal = anneal;
        let run = run_dir(&format!("anneal-{}", cfg.locomotion.std_anneal.is_some()));
        run.prepare_fresh(&cfg, false).unwrap();
        let opts = TrainOptions {
            run: run.clone(),
            threads: Some(2),
            only: Some((Stage::Locomotion, run.path.clone())),
            stop: Arc::default(),
        };
        assert_eq!(train(model.clone(), &cfg, &opts, &mut Quiet).unwrap(), TrainOutcome::Finished);
        let runner =
            Runner::from_checkpoint(&run.final_checkpoint(Stage::Locomotion), 1, Device::flex().autodiff()).unwrap();
        runner.ppo.action_std()
    };
    let free = final_std(None);
    let capped = final_std(Some(StdAnneal { ramp: [0.0, 0.5], final_std: 0.05 }));
    // The last update may move the std a little past the ceiling set before it.
    assert!(capped.iter().all(|&s| s <= 0.05 * 1.1), "{capped:?}");
    assert!(free.iter().all(|&s| s > 0.2), "without the ceiling the std stays near its initial value: {free:?}");
}
