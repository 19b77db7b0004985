//! `alam play`: roll out envs under a policy and summarise the motion; optionally an MCAP scene.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use alam_log::McapLog;
use alam_robot::RobotModel;
use alam_sim::{BatchSim, Outcome, SimConfig};
use anyhow::Context as _;
use clap::{Args, ValueEnum};
use serde::Serialize;

/// Which policy drives the joints.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PolicyKind {
    /// Zero action: PD targets hold the default pose q_init.
    Zero,
}

#[derive(Args, Debug)]
pub struct PlayArgs {
    /// The policy to roll out.
    #[arg(long, value_enum, default_value = "zero")]
    policy: PolicyKind,
    /// Simulated seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f32,
    /// Number of envs.
    #[arg(long, default_value_t = 1)]
    envs: usize,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Write an MCAP file with every link's pose per policy step (Foxglove 3-D panel).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Roll out a trained run's policies (locomotion on ẑ + manipulation & base command).
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    /// With --run: one fixed goal for every env, x,y,z in m from its start (default: the
    /// training goal sampling).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_goal, requires = "run")]
    goal: Option<[f32; 3]>,
}

fn parse_goal(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> =
        s.split(',').map(|x| x.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([x, y, z]),
        _ => Err(format!("expected three numbers x,y,z, got {s:?}")),
    }
}

/// What the robot did during a rollout.
#[derive(Serialize, Debug)]
pub struct PlaySummary {
    pub policy: String,
    pub envs: usize,
    pub seconds: f32,
    pub trunk_height_min: f32,
    pub trunk_height_mean: f32,
    pub trunk_height_max: f32,
    pub max_abs_roll: f32,
    pub max_abs_pitch: f32,
    pub falls: u32,
    pub timeouts: u32,
    pub env_faults: u64,
    pub mean_feet_in_contact: f32,
    pub max_joint_drift_m: f32,
    /// With --run: distance from the manipulation foot to the goal at the end, mean over envs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_goal_distance_m: Option<f32>,
    /// With --run: the smallest foot–goal distance reached, mean over envs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_goal_distance_m: Option<f32>,
    /// With --run: how many env-steps each leg (FR, FL, RR, RL) was the manipulation leg.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manipulation_leg_steps: Option<[u64; 4]>,
}

/// Motion statistics over every (env, step) of a rollout.
struct MotionStats {
    height: (f32, f32, f64),
    samples: u64,
    roll: f32,
    pitch: f32,
    feet: u64,
    drift: f32,
    falls: u32,
    timeouts: u32,
}

impl MotionStats {
    fn new() -> Self {
        Self {
            height: (f32::INFINITY, f32::NEG_INFINITY, 0.0),
            samples: 0,
            roll: 0.0,
            pitch: 0.0,
            feet: 0,
            drift: 0.0,
            falls: 0,
            timeouts: 0,
        }
    }

    /// Adds env `i`'s state after a step.
    fn add(&mut self, sim: &BatchSim, i: usize) {
        let s = sim.state(i);
        let h = s.base_position.z;
        self.height = (self.height.0.min(h), self.height.1.max(h), self.height.2 + h as f64);
        self.samples += 1;
        let (r, p) = s.roll_pitch();
        self.roll = self.roll.max(r.abs());
        self.pitch = self.pitch.max(p.abs());
        self.feet += s.foot_contact.iter().filter(|&&c| c).count() as u64;
        let (world, r) = sim.world_of(i);
        self.drift = self.drift.max(world.max_joint_drift(r));
    }

    fn summary(&self, policy: String, a: &PlayArgs, faults: u64) -> PlaySummary {
        let n = self.samples.max(1);
        PlaySummary {
            policy,
            envs: a.envs,
            seconds: a.seconds,
            trunk_height_min: self.height.0,
            trunk_height_mean: (self.height.2 / n as f64) as f32,
            trunk_height_max: self.height.1,
            max_abs_roll: self.roll,
            max_abs_pitch: self.pitch,
            falls: self.falls,
            timeouts: self.timeouts,
            env_faults: faults,
            mean_feet_in_contact: self.feet as f32 / n as f32,
            max_joint_drift_m: self.drift,
            final_goal_distance_m: None,
            min_goal_distance_m: None,
            manipulation_leg_steps: None,
        }
    }
}

/// The `--out` scene log with the robots of the first envs drawn, the body names and how
/// many envs are drawn.
fn open_scene(a: &PlayArgs, model: &RobotModel) -> anyhow::Result<(Option<McapLog>, Vec<String>, usize)> {
    let logged = a.envs.min(MAX_LOGGED_ENVS);
    let log = match &a.out {
        Some(path) => {
            let log = McapLog::create(path).with_context(|| format!("--out {}", path.display()))?;
            log.log_env_origins(logged, 1.0, 0.0);
            log.log_robot(model, logged, 0.0);
            Some(log)
        }
        None => None,
    };
    Ok((log, alam_log::body_names(model), logged))
}

/// Envs drawn in the MCAP scene at most (the rest are simulated and summarised only).
const MAX_LOGGED_ENVS: usize = 16;

pub fn run(a: PlayArgs, model: RobotModel) -> anyhow::Result<()> {
    anyhow::ensure!(a.envs >= 1, "--envs must be ≥ 1, got {}", a.envs);
    anyhow::ensure!(a.seconds > 0.0 && a.seconds.is_finite(), "--seconds must be > 0, got {}", a.seconds);
    crate::use_threads(a.threads)?;
    if let Some(run) = &a.run {
        return play_run(&a, run, model);
    }
    let cfg = SimConfig::nominal();
    let model = Arc::new(model);
    let mut sim =
        BatchSim::new(model.clone(), cfg.clone(), a.envs, a.seed, None).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (log, names, logged) = open_scene(&a, &model)?;
    let policy_dt = (cfg.dt * cfg.decimation as f32) as f64;
    let steps = (a.seconds as f64 / policy_dt).round().max(1.0) as usize;
    let targets = vec![alam_robot::default_joint_pose(); a.envs];
    let mut stats = MotionStats::new();
    let stop = crate::stop_on_ctrl_c("stopping; the log so far is written")?;
    let mut done = 0;
    for step in 0..steps {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        done = step + 1;
        sim.step(&targets);
        let t = (step + 1) as f64 * policy_dt;
        for i in 0..a.envs {
            match sim.env(i).outcome {
                Outcome::Fall => stats.falls += 1,
                Outcome::TimeOut => stats.timeouts += 1,
                Outcome::Fault => continue,
                Outcome::Running => {}
            }
            stats.add(&sim, i);
            if let Some(log) = &log
                && i < logged
            {
                log.log_poses(i, &names, &sim.body_poses(i), t);
            }
        }
        sim.reset_done();
    }
    let summary = stats.summary(format!("{:?}", a.policy).to_lowercase(), &a, sim.faults());
    finish(&a, summary, log, done as f64 * policy_dt)?;
    interrupted(done, steps, policy_dt)
}

/// Err (a non-zero exit) where Ctrl-C stopped the rollout after `done` of its `steps` steps.
fn interrupted(done: usize, steps: usize, policy_dt: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        done == steps,
        "interrupted (Ctrl-C) after {:.2} s of {:.2} s: the summary and log above cover that part only",
        done as f64 * policy_dt,
        steps as f64 * policy_dt
    );
    Ok(())
}

/// Writes the summary into the log, closes it and prints the summary.
fn finish(a: &PlayArgs, summary: PlaySummary, mut log: Option<McapLog>, t_end: f64) -> anyhow::Result<()> {
    let value = serde_json::to_value(&summary)?;
    if let Some(mut log) = log.take() {
        log.log_json("/summary", &summary_schema(), &value, t_end);
        let path = log.finish()?;
        eprintln!("wrote {}", path.display());
    }
    if a.json {
        println!("{value}");
    } else {
        println!("policy {} · {} env(s) · {} s", summary.policy, summary.envs, summary.seconds);
        println!(
            "trunk height min/mean/max {:.3}/{:.3}/{:.3} m · max |roll| {:.4} rad · max |pitch| {:.4} rad",
            summary.trunk_height_min,
            summary.trunk_height_mean,
            summary.trunk_height_max,
            summary.max_abs_roll,
            summary.max_abs_pitch
        );
        println!(
            "falls {} · time-outs {} · env faults {} · mean feet in contact {:.2} · max joint drift {:.2e} m",
            summary.falls,
            summary.timeouts,
            summary.env_faults,
            summary.mean_feet_in_contact,
            summary.max_joint_drift_m
        );
        if let (Some(f), Some(m), Some(legs)) =
            (summary.final_goal_distance_m, summary.min_goal_distance_m, summary.manipulation_leg_steps)
        {
            println!(
                "foot–goal distance final {f:.3} m · closest {m:.3} m · manipulation leg steps FR/FL/RR/RL {legs:?}"
            );
        }
    }
    Ok(())
}

/// `alam play --run`: the trained policies with leg selection, on nominal domain parameters.
fn play_run(a: &PlayArgs, run: &std::path::Path, model: RobotModel) -> anyhow::Result<()> {
    use alam_ppo::VecEnv;
    let dir = alam_train::RunDir::new(run.to_path_buf());
    anyhow::ensure!(dir.exists(), "--run {}: not a run folder (no config.toml)", run.display());
    let alam_train::trained::TrainedPolicies { locomotion, manipulation, config } =
        alam_train::trained::TrainedPolicies::load(&dir, a.envs)?;
    let mut task_cfg = config.deployed_task().watched();
    task_cfg.sim.randomization = alam_sim::RandomizationConfig::none();
    let model = Arc::new(model);
    let mut task = alam_task::ManipulationTask::new(model.clone(), task_cfg.clone(), a.envs, a.seed, None)?;
    if let Some([x, y, z]) = a.goal {
        for i in 0..a.envs {
            let start = task.sim().state(i).base_position;
            task.set_goal(i, nalgebra::Vector3::new(start.x + x, start.y + y, z));
        }
    }
    let mut env = alam_train::envs::ManipulationEnv::new(task, locomotion);
    let (log, names, logged) = open_scene(a, &model)?;
    let policy_dt = task_cfg.policy_dt() as f64;
    let steps = (a.seconds as f64 / policy_dt).round().max(1.0) as usize;
    let n = a.envs;
    let (mut obs, mut none) = (vec![0.0; n * env.obs_size()], Vec::new());
    let mut actions = vec![0.0; n * alam_task::MANIPULATION_ACTIONS];
    let mut transition = alam_ppo::Transition::new(n);
    let mut stats = MotionStats::new();
    let mut closest = vec![f32::INFINITY; n];
    let mut last_distance = vec![0.0f32; n];
    let mut leg_steps = [0u64; 4];
    let stop = crate::stop_on_ctrl_c("stopping; the log so far is written")?;
    let mut done = 0;
    for step in 0..steps {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        done = step + 1;
        env.observe(&mut obs, &mut none);
        alam_train::trained::mean_actions(&manipulation, &obs, &mut actions);
        // Measured after the step; an env whose episode ended has already restarted.
        env.step(&actions, &mut transition);
        let t = (step + 1) as f64 * policy_dt;
        for i in 0..n {
            let s = env.task.sim().state(i);
            let leg = env.task.manipulation_leg(i);
            leg_steps[leg] += 1;
            let d = (s.foot_pos_world[leg] - env.task.goal_world(i)).norm();
            closest[i] = closest[i].min(d);
            last_distance[i] = d;
            if transition.done[i] {
                if transition.timeout[i] { stats.timeouts += 1 } else { stats.falls += 1 }
            }
            stats.add(env.task.sim(), i);
            if let Some(log) = &log
                && i < logged
            {
                log.log_poses(i, &names, &env.task.sim().body_poses(i), t);
                log.log_goal(i, env.task.goal_world(i), t);
            }
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let summary = PlaySummary {
        final_goal_distance_m: Some(mean(&last_distance)),
        min_goal_distance_m: Some(mean(&closest)),
        manipulation_leg_steps: Some(leg_steps),
        ..stats.summary(format!("run {}", run.display()), a, env.task.sim().faults())
    };
    finish(a, summary, log, done as f64 * policy_dt)?;
    interrupted(done, steps, policy_dt)
}

fn summary_schema() -> serde_json::Value {
    let num = serde_json::json!({ "type": "number" });
    let fields = [
        "envs",
        "seconds",
        "trunk_height_min",
        "trunk_height_mean",
        "trunk_height_max",
        "max_abs_roll",
        "max_abs_pitch",
        "falls",
        "timeouts",
        "env_faults",
        "mean_feet_in_contact",
        "max_joint_drift_m",
    ];
    let mut props: serde_json::Map<String, serde_json::Value> =
        fields.iter().map(|f| (f.to_string(), num.clone())).collect();
    props.insert("policy".into(), serde_json::json!({ "type": "string" }));
    serde_json::json!({ "title": "alam.PlaySummary", "type": "object", "properties": props })
}
