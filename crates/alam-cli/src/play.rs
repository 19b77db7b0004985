//! `alam play`: roll out envs under a policy and summarise the motion; optionally an MCAP scene.

use std::path::PathBuf;
use std::sync::Arc;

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
}

/// Envs drawn in the MCAP scene at most (the rest are simulated and summarised only).
const MAX_LOGGED_ENVS: usize = 16;

pub fn run(a: PlayArgs, model: RobotModel) -> anyhow::Result<()> {
    anyhow::ensure!(a.envs >= 1, "--envs must be ≥ 1, got {}", a.envs);
    anyhow::ensure!(a.seconds > 0.0 && a.seconds.is_finite(), "--seconds must be > 0, got {}", a.seconds);
    let cfg = SimConfig::nominal();
    let model = Arc::new(model);
    let mut sim =
        BatchSim::new(model.clone(), cfg.clone(), a.envs, a.seed, a.threads).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut log = match &a.out {
        Some(path) => Some(McapLog::create(path).with_context(|| format!("--out {}", path.display()))?),
        None => None,
    };
    let names = alam_log::body_names(&model);
    let logged = a.envs.min(MAX_LOGGED_ENVS);
    if let Some(log) = &log {
        log.log_env_origins(logged, 1.0, 0.0);
        log.log_robot(&model, logged, 0.0);
    }
    let policy_dt = (cfg.dt * cfg.decimation as f32) as f64;
    let steps = (a.seconds as f64 / policy_dt).round().max(1.0) as usize;
    let targets = vec![alam_robot::default_joint_pose(); a.envs];
    let (mut hmin, mut hmax, mut hsum, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f64, 0u64);
    let (mut roll, mut pitch, mut drift, mut feet) = (0.0f32, 0.0f32, 0.0f32, 0u64);
    let (mut falls, mut timeouts) = (0, 0);
    for step in 0..steps {
        sim.step(&targets);
        let t = (step + 1) as f64 * policy_dt;
        for (i, env) in sim.envs().enumerate() {
            let s = sim.state(i);
            match env.outcome {
                Outcome::Fall => falls += 1,
                Outcome::TimeOut => timeouts += 1,
                _ => {}
            }
            if env.outcome == Outcome::Fault {
                continue;
            }
            let h = s.base_position.z;
            hmin = hmin.min(h);
            hmax = hmax.max(h);
            hsum += h as f64;
            n += 1;
            let (r, p) = s.roll_pitch();
            roll = roll.max(r.abs());
            pitch = pitch.max(p.abs());
            feet += s.foot_contact.iter().filter(|&&c| c).count() as u64;
            let (world, r) = sim.world_of(i);
            drift = drift.max(world.max_joint_drift(r));
            if let Some(log) = &log
                && i < logged
            {
                log.log_poses(i, &names, &sim.body_poses(i), t);
            }
        }
        sim.reset_done();
    }
    let summary = PlaySummary {
        policy: format!("{:?}", a.policy).to_lowercase(),
        envs: a.envs,
        seconds: a.seconds,
        trunk_height_min: hmin,
        trunk_height_mean: (hsum / n.max(1) as f64) as f32,
        trunk_height_max: hmax,
        max_abs_roll: roll,
        max_abs_pitch: pitch,
        falls,
        timeouts,
        env_faults: sim.faults(),
        mean_feet_in_contact: feet as f32 / n.max(1) as f32,
        max_joint_drift_m: drift,
    };
    let value = serde_json::to_value(&summary)?;
    if let Some(mut log) = log.take() {
        log.log_json("/summary", &summary_schema(), &value, steps as f64 * policy_dt);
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
    }
    Ok(())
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
