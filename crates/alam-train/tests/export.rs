//! Exported ONNX graphs load in an ONNX runtime (tract) and compute what alam computes.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use alam_robot::NUM_JOINTS;
use alam_task::MANIPULATION_ACTIONS;
use alam_train::export::{Formats, export_run, test_input};
use alam_train::trained::{TrainedPolicies, mean_actions};
use alam_train::{Progress, RunDir, TrainConfig, TrainOptions, train};
use tract_onnx::prelude::*;

struct Quiet;
impl Progress for Quiet {}

fn trained(name: &str, edit: impl Fn(&mut TrainConfig)) -> RunDir {
    let mut cfg = TrainConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/smoke.toml")).unwrap();
    edit(&mut cfg);
    let run = RunDir::new(std::env::temp_dir().join(format!("alam-export-{}-{name}", std::process::id())));
    let _ = std::fs::remove_dir_all(&run.path);
    run.prepare_fresh(&cfg, false).unwrap();
    let opts = TrainOptions { run: run.clone(), threads: Some(1), only: None, stop: Arc::new(AtomicBool::new(false)) };
    train(Arc::new(alam_robot::RobotModel::go1()), &cfg, &opts, &mut Quiet).unwrap();
    run
}

fn load(path: &Path, shapes: &[&[usize]]) -> TypedRunnableModel<TypedModel> {
    let mut model = tract_onnx::onnx().model_for_path(path).unwrap();
    for (k, s) in shapes.iter().enumerate() {
        model = model.with_input_fact(k, f32::fact(s.to_vec()).into()).unwrap();
    }
    model.into_optimized().unwrap().into_runnable().unwrap()
}

fn tensor(shape: &[usize], data: &[f32]) -> TValue {
    tract_ndarray::ArrayD::from_shape_vec(shape.to_vec(), data.to_vec()).unwrap().into_tensor().into()
}

fn values(t: &TValue) -> Vec<f32> {
    t.to_array_view::<f32>().unwrap().iter().copied().collect()
}

fn assert_close(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}");
    let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst <= 1e-5, "{what}: max |onnx − alam| = {worst}");
}

fn check(run: &RunDir) {
    let out = run.path.join("export");
    let model = Arc::new(alam_robot::RobotModel::go1());
    let files = export_run(run, &model, &out, Formats { onnx: true, safetensors: true }).unwrap();
    assert_eq!(files.len(), 5, "{files:?}");
    let batch = 3;
    let mut p = TrainedPolicies::load(run, batch).unwrap();
    let (d, h) = (p.locomotion.obs_size(), p.locomotion.history_len());

    // Locomotion: two steps, the graph's next_history fed back, against the student.
    let loco = load(&out.join("locomotion.onnx"), &[&[batch, d], &[batch, h, d]]);
    let mut history = vec![0.0; batch * h * d];
    let mut reset = vec![true; batch];
    for step in 0..2 {
        let obs = test_input(batch * d, 10 + step);
        let mut expected = vec![0.0; batch * NUM_JOINTS];
        p.locomotion.act(&obs, &reset, &vec![1.0; batch * NUM_JOINTS], &mut expected);
        reset.fill(false);
        let result = loco.run(tvec!(tensor(&[batch, d], &obs), tensor(&[batch, h, d], &history))).unwrap();
        assert_close(&values(&result[0]), &expected, &format!("locomotion actions, step {step}"));
        history = values(&result[1]);
    }

    // Manipulation & base command.
    let dm = p.manipulation.sizes()[0];
    let manip = load(&out.join("manipulation.onnx"), &[&[batch, dm]]);
    let obs = test_input(batch * dm, 20);
    let mut expected = vec![0.0; batch * MANIPULATION_ACTIONS];
    mean_actions(&p.manipulation, &obs, &mut expected);
    let result = manip.run(tvec!(tensor(&[batch, dm], &obs))).unwrap();
    assert_close(&values(&result[0]), &expected, "manipulation actions");

    // policy.json's test vectors are what alam computes.
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("policy.json")).unwrap()).unwrap();
    assert_eq!(meta["locomotion"]["history_length"], h);
    assert_eq!(meta["joint_names"].as_array().unwrap().len(), 12);
    // Every input term says what it is, and the constants its definitions name are there.
    for policy in ["locomotion", "manipulation"] {
        let terms = meta[policy]["observation"]["terms"].as_array().expect("the observation's terms");
        for t in terms {
            let d = t["definition"].as_str().unwrap_or_default();
            assert!(d.len() > 30, "{policy}.{}: no definition", t["name"]);
        }
    }
    assert_eq!(meta["hip_positions_base_m"].as_array().map(|a| a.len()), Some(4));
    assert_eq!(meta["max_reach_m"].as_array().map(|a| a.len()), Some(4));
    assert_eq!(meta["reach_sphere_radius_m"], meta["max_reach_m"], "the paper's sphere by default");
    // The rules a loop needs beyond the terms (scripts/sim2sim_mujoco.py is written from them).
    for rule in
        ["joint_targets", "fall", "leg_selection_rule", "leg_hand_over", "step_order", "base_command_from_action"]
    {
        assert!(meta[rule].as_str().is_some_and(|s| s.len() > 30), "{rule}: no sentence");
    }
    // What a deployer needs to hand the manipulation role from leg to leg, as deployed.
    let deployed = p.config.deployed_task();
    assert_eq!(meta["manipulation_hold_seconds"].as_f64(), Some(deployed.manipulation_hold_seconds as f64));
    assert_eq!(meta["manipulation_return_seconds"].as_f64(), Some(deployed.manipulation_return_seconds as f64));
    assert_eq!(meta["manipulation_command_limit"].as_f64(), Some(deployed.manipulation_command_limit as f64));
    assert_eq!(meta["observed_goal_max_distance_m"].as_f64(), Some(deployed.observed_goal_max_distance as f64));
    if let Some(t) = p.config.deploy.manipulation_return_seconds {
        assert_eq!(deployed.manipulation_return_seconds, t, "the deploy section wins over the task's");
    }
    // The recorded-history vector: a runtime that mis-orders the history input fails it.
    let tv = &meta["locomotion"]["test_vector_recorded"];
    let obs: Vec<f32> = serde_json::from_value(tv["obs"].clone()).unwrap();
    let history: Vec<f32> = serde_json::from_value(tv["history"].clone()).unwrap();
    let want: Vec<f32> = serde_json::from_value(tv["actions"].clone()).unwrap();
    assert_eq!(history.len(), h * d);
    assert!(history[..d].iter().any(|v| *v != 0.0), "the oldest row is a real observation, not padding");
    let one = load(&out.join("locomotion.onnx"), &[&[1, d], &[1, h, d]]);
    let run = |hist: &[f32]| values(&one.run(tvec!(tensor(&[1, d], &obs), tensor(&[1, h, d], hist))).unwrap()[0]);
    assert_close(&run(&history), &want, "locomotion recorded-history test vector");
    let mut reversed: Vec<f32> = history.chunks(d).rev().flatten().copied().collect();
    let worst = run(&reversed).iter().zip(&want).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst > 1e-4, "the vector tells a reversed history apart (10× the tolerance): max |Δ| = {worst}");
    reversed.fill(0.0);
    let worst = run(&reversed).iter().zip(&want).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(worst > 1e-4, "the vector tells a zero history apart (10× the tolerance): max |Δ| = {worst}");
    let tv = &meta["manipulation"]["test_vector"];
    let obs: Vec<f32> = serde_json::from_value(tv["obs"].clone()).unwrap();
    let want: Vec<f32> = serde_json::from_value(tv["actions"].clone()).unwrap();
    let result = load(&out.join("manipulation.onnx"), &[&[1, dm]]).run(tvec!(tensor(&[1, dm], &obs))).unwrap();
    assert_close(&values(&result[0]), &want, "manipulation test vector");
    let st = safetensors::SafeTensors::deserialize(&std::fs::read(out.join("locomotion.safetensors")).unwrap())
        .unwrap()
        .names()
        .len();
    assert!(st >= 6, "actor, adaptation and normaliser tensors: {st}");
}

#[test]
fn onnx_exports_match_alam_with_the_mlp_adaptation_module() {
    check(&trained("mlp", |c| {
        c.deploy.manipulation_return_seconds = Some(0.25);
        c.deploy.manipulation_command_limit = Some(1.25);
        c.deploy.observed_goal_max_distance = Some(2.0);
    }));
}

#[test]
fn onnx_exports_match_alam_with_the_conv_adaptation_module() {
    check(&trained("conv", |c| {
        c.adaptation.module.history = 40;
        c.adaptation.module.arch = alam_ppo::adaptation::AdaptationArch::Conv { channels: 8 };
    }));
}
