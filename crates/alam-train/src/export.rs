//! `export-weights`: a trained run's two deterministic policies as ONNX and safetensors, with
//! `policy.json`: everything a robot needs to run them (observation layouts and scales,
//! action scale, default joint positions, PD gains, joint and leg order, control rate,
//! history length) and one test vector per network.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::onnx::{Dim, Graph};
use alam_ppo::student::Student;
use alam_ppo::{CheckpointError, Runner, Transition, VecEnv};
use alam_robot::{LEG_NAMES, LegKinematics, NUM_JOINTS, RobotModel, default_joint_pose, joint_name};
use alam_task::geometry::ReachSphere;
use alam_task::{LocomotionTask, MANIPULATION_ACTIONS, ObsLayout};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;
use serde_json::{Value, json};

use crate::config::TrainConfig;
use crate::envs::LocomotionEnv;
use crate::run::{RunDir, write_atomically};
use crate::trained::{LoadError, TrainedPolicies, mean_actions};

/// Errors of an export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The run lacks a stage or its config.
    #[error("{0}")]
    Run(String),
    /// A checkpoint could not be read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The trained run could not be loaded.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// Writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// Which files to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Formats {
    /// ONNX graphs.
    pub onnx: bool,
    /// safetensors weights.
    pub safetensors: bool,
}

/// The locomotion graph: `obs` [N, 65] raw and `history` [N, H, 65] (normalised, zeros at an
/// episode's start) → `actions` [N, 12] and `next_history` [N, H, 65] (feed it back).
pub fn locomotion_graph(student: &Student) -> Graph {
    let (d, h) = (student.obs_size(), student.history_len());
    let mut g = Graph::default();
    let obs = g.input("obs", &[Dim::Named("batch"), Dim::Fixed(d)]);
    let history = g.input("history", &[Dim::Named("batch"), Dim::Fixed(h), Dim::Fixed(d)]);
    let n = g.normalize(&obs, student.normalizer());
    let newest = g.unsqueeze(&n, 1);
    let tail = g.slice_axis1_from(&history, 1);
    let next = g.concat(&[&tail, &newest], 1);
    let z_hat = g.adaptation(&next, student.adaptation());
    let x = g.concat(&[&n, &z_hat], 1);
    let a = g.mlp(&x, &student.actor_critic().actor);
    g.output(&a, "actions", &[Dim::Named("batch"), Dim::Fixed(NUM_JOINTS)]);
    g.output(&next, "next_history", &[Dim::Named("batch"), Dim::Fixed(h), Dim::Fixed(d)]);
    g
}

/// The manipulation graph: `obs` [N, 65] raw → `actions` [N, 6] (a_man, a_cmd).
pub fn manipulation_graph(runner: &Runner) -> Graph {
    let d = runner.sizes()[0];
    let mut g = Graph::default();
    let obs = g.input("obs", &[Dim::Named("batch"), Dim::Fixed(d)]);
    let n = g.normalize(&obs, runner.obs_normalizer.as_ref());
    let a = g.mlp(&n, &runner.ppo.model().actor);
    g.output(&a, "actions", &[Dim::Named("batch"), Dim::Fixed(MANIPULATION_ACTIONS)]);
    g
}

/// Collects every float parameter of a module with its path.
struct Collect {
    prefix: String,
    path: Vec<String>,
    out: Vec<(String, Vec<usize>, Vec<f32>)>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let dims = t.dims().to_vec();
        let data = t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32");
        let name = std::iter::once(self.prefix.clone()).chain(self.path.iter().cloned()).collect::<Vec<_>>().join(".");
        self.out.push((name, dims, data));
    }
}

fn collect<M: Module>(prefix: &str, m: &M, out: &mut Vec<(String, Vec<usize>, Vec<f32>)>) {
    let mut c = Collect { prefix: prefix.to_string(), path: Vec::new(), out: Vec::new() };
    m.visit(&mut c);
    out.extend(c.out);
}

fn safetensors_bytes(tensors: &[(String, Vec<usize>, Vec<f32>)], meta: HashMap<String, String>) -> Vec<u8> {
    let raw: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, d, v)| (n.clone(), d.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = raw
        .iter()
        .map(|(n, d, b)| {
            let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, d.clone(), b).expect("consistent");
            (n.clone(), view)
        })
        .collect();
    safetensors::serialize(views, Some(meta)).expect("serialises")
}

fn normalizer_tensors(
    prefix: &str,
    nz: Option<&alam_ppo::normalizer::Normalizer>,
) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let Some(nz) = nz else { return Vec::new() };
    let mean: Vec<f32> = nz.mean.iter().map(|&m| m as f32).collect();
    let std: Vec<f32> = nz.var.iter().map(|&v| (v.sqrt() + nz.eps) as f32).collect();
    vec![(format!("{prefix}.obs_mean"), vec![mean.len()], mean), (format!("{prefix}.obs_std"), vec![std.len()], std)]
}

/// A deterministic test input: values in [−1, 1).
pub fn test_input(n: usize, salt: u64) -> Vec<f32> {
    let mut s = 0x2545_F491_4F6C_DD1D ^ salt;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// The locomotion test vector with a real history: one nominal env walked by the student for
/// H + 5 steps from the default pose, with the run's task (its leg mix and commands).
struct RecordedStep {
    /// The raw observation of the last step.
    obs: Vec<f32>,
    /// The normalised history before it, H × obs, oldest first (the graph's `history` input).
    history: Vec<f32>,
    /// The unmasked mean actions for it.
    actions: Vec<f32>,
}

fn recorded_step(
    student: &mut Student,
    model: &Arc<RobotModel>,
    cfg: &TrainConfig,
) -> Result<RecordedStep, ExportError> {
    let task = LocomotionTask::new(model.clone(), cfg.task.nominal(), 1, 0, Some(1))
        .map_err(|e| ExportError::Run(format!("the test vector's env: {e}")))?;
    let mut env = LocomotionEnv::new(task);
    let d = env.obs_size();
    let (mut obs, mut privileged) = (vec![0.0; d], vec![0.0; env.privileged_size()]);
    let (mut mask, mut actions) = (vec![0.0; NUM_JOINTS], vec![0.0; NUM_JOINTS]);
    let mut transition = Transition::new(1);
    student.clear();
    let mut fresh = true;
    for _ in 0..student.history_len() + 5 {
        env.observe(&mut obs, &mut privileged);
        env.action_mask(&mut mask);
        student.act(&obs, &[fresh], &mask, &mut actions);
        env.step(&actions, &mut transition);
        fresh = transition.done[0];
    }
    env.observe(&mut obs, &mut privileged);
    let history = student.history().values().to_vec();
    student.act(&obs, &[fresh], &[1.0; NUM_JOINTS], &mut actions);
    if fresh {
        return Err(ExportError::Run("the test vector's episode ended within H + 5 steps".into()));
    }
    Ok(RecordedStep { obs, history, actions })
}

/// Writes the exports of `run` into `out`; returns the files written.
pub fn export_run(
    run: &RunDir,
    model: &Arc<RobotModel>,
    out: &Path,
    formats: Formats,
) -> Result<Vec<PathBuf>, ExportError> {
    let mut p = TrainedPolicies::load(run, 1)?;
    std::fs::create_dir_all(out).map_err(|source| ExportError::Io { path: out.to_path_buf(), source })?;
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> Result<(), ExportError> {
        let path = out.join(name);
        write_atomically(&path, bytes).map_err(|source| ExportError::Io { path: path.clone(), source })?;
        written.push(path);
        Ok(())
    };
    let producer = concat!("alam ", env!("CARGO_PKG_VERSION"));
    if formats.onnx {
        put("locomotion.onnx", &locomotion_graph(&p.locomotion).to_model_bytes("alam_locomotion", producer))?;
        put("manipulation.onnx", &manipulation_graph(&p.manipulation).to_model_bytes("alam_manipulation", producer))?;
    }
    if formats.safetensors {
        let meta = |what: &str| HashMap::from([("alam".to_string(), what.to_string())]);
        let mut loco = Vec::new();
        collect("actor", &p.locomotion.actor_critic().actor, &mut loco);
        collect("adaptation", p.locomotion.adaptation(), &mut loco);
        loco.extend(normalizer_tensors("normalizer", p.locomotion.normalizer()));
        put("locomotion.safetensors", &safetensors_bytes(&loco, meta("locomotion policy on ẑ; see policy.json")))?;
        let mut manip = Vec::new();
        collect("actor", &p.manipulation.ppo.model().actor, &mut manip);
        manip.extend(normalizer_tensors("normalizer", p.manipulation.obs_normalizer.as_ref()));
        put("manipulation.safetensors", &safetensors_bytes(&manip, meta("manipulation & base-command policy")))?;
    }
    // Test vectors: what alam computes for one input, the locomotion policy's once from an
    // empty history and once from a recorded one.
    let (dl, h) = (p.locomotion.obs_size(), p.locomotion.history_len());
    let loco_obs = test_input(dl, 1);
    let mut loco_actions = vec![0.0; NUM_JOINTS];
    p.locomotion.clear();
    p.locomotion.act(&loco_obs, &[true], &[1.0; NUM_JOINTS], &mut loco_actions);
    let recorded = recorded_step(&mut p.locomotion, model, &p.config)?;
    let dm = p.manipulation.sizes()[0];
    let manip_obs = test_input(dm, 2);
    let mut manip_actions = vec![0.0; MANIPULATION_ACTIONS];
    mean_actions(&p.manipulation, &manip_obs, &mut manip_actions);
    let task = &p.config.deployed_task();
    let mut json = json!({
        "format": "alam-policy-1",
        "control_rate_hz": 1.0 / task.policy_dt(),
        "sim_dt": task.sim.dt,
        "decimation": task.sim.decimation,
        "action_scale": task.action_scale,
        "pd_gains": { "kp": task.sim.kp, "kd": task.sim.kd },
        "joint_names": (0..NUM_JOINTS).map(joint_name).collect::<Vec<_>>(),
        "leg_order": LEG_NAMES,
        "hip_positions_base_m": (0..4).map(|l| { let h = LegKinematics::new(model, l).hip_position(); [h.x, h.y, h.z] }).collect::<Vec<_>>(),
        "max_reach_m": (0..4).map(|l| LegKinematics::new(model, l).max_reach()).collect::<Vec<_>>(),
        "default_joint_positions": default_joint_pose(),
        "joint_targets": "q_target = default_joint_positions + action_scale × actions for the locomotion legs (leg_state 1); the manipulation leg's three joints: action_scale × a_man + q_man, q_man its joint positions when the manipulation policy observed them (§3.1.1); PD torques kp·(q_target − q) − kd·q̇, clipped to each joint's effort limit (URDF), every sim_dt, targets held for decimation sim steps",
        "fall": format!("an episode ends as a fall when |roll| or |pitch| of the trunk exceeds {} rad{}{}", task.sim.fall_tilt, if task.sim.fall_on_trunk_contact { ", or the trunk touches the ground" } else { "" }, if task.sim.fall_on_thigh_contact { ", or a thigh does" } else { "" }),
        "leg_selection": task.leg_selection,
        "leg_hysteresis_m": task.leg_hysteresis,
        "leg_selection_rule": "nearest: when a goal is set and after every policy step, the leg whose hip (hip_positions_base_m) is nearest the goal in the trunk frame; the leg in the role keeps it unless another hip is nearer by more than leg_hysteresis_m; a new goal forgets the leg in the role (the nearest hip wins). { fixed = LEG }: always that leg",
        "step_order": "each policy step: the manipulation observation, the manipulation policy (a_man, a_cmd), the base command from a_cmd and the manipulation leg's targets from the joint positions just observed, the locomotion observation with that command, the locomotion policy, the PD targets held for decimation sim steps, then the leg selection on the new state",
        "manipulation_hold_seconds": task.manipulation_hold_seconds,
        "manipulation_return_seconds": task.manipulation_return_seconds,
        "leg_hand_over": "when the selection picks another leg, the old leg keeps the role for manipulation_return_seconds while its joint targets go back to default_joint_positions along a smoothstep path (a_man ignored); the new leg then keeps the joint targets it had when it took the role for manipulation_hold_seconds (a_man ignored) before a_man drives it",
        "observed_goal_max_distance_m": task.observed_goal_max_distance,
        "command_slew_seconds": task.command_slew_seconds,
        "manipulation_command_limit": task.manipulation_command_limit,
        "base_command_from_action": "a_cmd's (a_x, a_y) scaled down to norm manipulation_command_limit where it is longer and that is > 0; then c_k = a_k · (hi_k − lo_k)/2, clamped to command_ranges",
        "command_ranges": task.commands,
        "locomotion": {
            "onnx": "locomotion.onnx",
            "safetensors": "locomotion.safetensors",
            "inputs": { "obs": [Value::from("batch"), Value::from(dl)], "history": [Value::from("batch"), Value::from(h), Value::from(dl)] },
            "outputs": { "actions": [Value::from("batch"), Value::from(NUM_JOINTS)], "next_history": [Value::from("batch"), Value::from(h), Value::from(dl)] },
            "history_length": h,
            "history": "normalised observations, oldest first; zeros at an episode's start; feed next_history back as history",
            "normalization": "inside the graph: (obs − obs_mean) / obs_std",
            "observation": ObsLayout::locomotion(),
            "actions_masked": "multiply the manipulation leg's three joints by 0 (leg_state = 0)",
            "test_vector": { "obs": loco_obs, "history": "zeros", "actions": loco_actions },
            "test_vector_recorded": {
                "about": format!("step {} of a nominal episode from the default pose; history: the {h} normalised observations before it, oldest first, flattened", h + 6),
                "obs": recorded.obs,
                "history": recorded.history,
                "actions": recorded.actions,
            },
        },
        "manipulation": {
            "onnx": "manipulation.onnx",
            "safetensors": "manipulation.safetensors",
            "inputs": { "obs": [Value::from("batch"), Value::from(dm)] },
            "outputs": { "actions": [Value::from("batch"), Value::from(MANIPULATION_ACTIONS)] },
            "actions": ["a_man (3): manipulation leg joint deltas × action_scale", "a_cmd (3): base command (v_x, v_y, yaw rate) scaled to command_ranges"],
            "normalization": "inside the graph: (obs − obs_mean) / obs_std",
            "observation": ObsLayout::manipulation(),
            "test_vector": { "obs": manip_obs, "actions": manip_actions },
        },
    });
    // Outside json! (its recursion limit): the sphere of the projected goal (§3.3).
    let sphere = |l| ReachSphere::of_leg(&LegKinematics::new(model, l), task.reach_sphere_fraction).radius;
    json["reach_sphere_radius_m"] = json!((0..4).map(sphere).collect::<Vec<_>>());
    put("policy.json", serde_json::to_string_pretty(&json).expect("serialises").as_bytes())?;
    Ok(written)
}
