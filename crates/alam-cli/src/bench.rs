//! `alam bench sim`: physics and env steps per second of the batched simulator.

use std::sync::Arc;
use std::time::Instant;

use alam_ppo::Matmul;
use alam_robot::RobotModel;
use alam_sim::{BatchSim, SimConfig};
use clap::{Args, Subcommand};
use serde::Serialize;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// The Go1 standing under PD with zero action, stepped in parallel.
    Sim(SimBenchArgs),
    /// PPO update samples/s and actor inference time for the paper's network or `--hidden` (CPU backend).
    Learner(LearnerBenchArgs),
}

#[derive(Args, Debug)]
pub struct LearnerBenchArgs {
    /// Timed repeats; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Mini-batch sizes to measure.
    #[arg(long, value_delimiter = ',', default_value = "24576,4096")]
    mini_batch: Vec<usize>,
    /// Hidden sizes of actor and critic (default: the paper's network, `NetworkConfig`'s
    /// default; the default config's are 256,128,64).
    #[arg(long, value_delimiter = ',')]
    hidden: Option<Vec<usize>>,
    /// The update's matrix products: f32, bf16 (Intel AMX) or auto.
    #[arg(long, value_enum, default_value_t = MatmulArg::F32)]
    matmul: MatmulArg,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// `--matmul`'s values: [`alam_ppo::Matmul`]'s.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum MatmulArg {
    /// f32 operands and sums.
    F32,
    /// bf16 operands, f32 sums, on AMX.
    Bf16,
    /// bf16 where the CPU has AMX-BF16.
    Auto,
}

fn run_learner(a: LearnerBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.repeats >= 1, "--repeats must be ≥ 1, got {}", a.repeats);
    anyhow::ensure!(a.mini_batch.iter().all(|&m| m >= 1), "--mini-batch sizes must be ≥ 1, got {:?}", a.mini_batch);
    let obs = alam_task::ObsLayout::locomotion().size();
    let mut cfg = alam_ppo::PpoConfig::default();
    if let Some(hidden) = a.hidden {
        anyhow::ensure!(hidden.iter().all(|&h| h >= 1), "--hidden sizes must be ≥ 1, got {hidden:?}");
        cfg.network.actor_hidden = hidden.clone();
        cfg.network.critic_hidden = hidden;
    }
    cfg.matmul = match a.matmul {
        MatmulArg::F32 => Matmul::F32,
        MatmulArg::Bf16 => Matmul::Bf16,
        MatmulArg::Auto => Matmul::Auto,
    };
    cfg.matmul.check("--matmul").map_err(|e| anyhow::anyhow!(e))?;
    let device = burn::tensor::Device::flex().autodiff();
    let r = alam_ppo::bench::bench_learner(&cfg, obs, alam_robot::NUM_JOINTS, &a.mini_batch, 4096, a.repeats, device);
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        let products = if cfg.matmul.products().on_amx() { "bf16 products on AMX" } else { "f32 products" };
        println!("learner: PPO update on the Flex CPU backend ({}, {products}), median of {}", r.network, a.repeats);
        println!("{:>10} {:>12} {:>8} {:>9} {:>10}", "mini-batch", "samples/s", "forward", "backward", "optimizer");
        for u in &r.updates {
            println!(
                "{:>10} {:>12.0} {:>7.0}% {:>8.0}% {:>9.0}%",
                u.mini_batch,
                u.samples_per_second,
                100.0 * u.forward_share,
                100.0 * u.backward_share,
                100.0 * u.optimizer_share
            );
        }
        println!("actor inference at batch {}: {:.1} ms", r.inference_batch, r.inference_ms);
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct SimBenchArgs {
    /// Number of envs.
    #[arg(long, default_value_t = 256)]
    envs: usize,
    /// Simulated seconds per env in each repeat.
    #[arg(long, default_value_t = 2.0)]
    seconds: f32,
    /// Worker threads; a comma list (e.g. 1,2) measures each and the scaling between them.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    threads: Vec<usize>,
    /// Timed repeats per thread count; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// rapier solver iterations per physics step (default: the simulator's).
    #[arg(long)]
    solver_iterations: Option<usize>,
    /// Robots sharing one rapier world (default: the simulator's).
    #[arg(long)]
    robots_per_world: Option<usize>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct SimBenchRow {
    threads: usize,
    envs: usize,
    physics_steps_per_s: f64,
    physics_steps_per_s_per_core: f64,
    env_steps_per_s: f64,
    env_steps_per_s_per_core: f64,
    repeats_s: Vec<f64>,
}

#[derive(Serialize)]
struct SimBenchReport {
    benchmark: &'static str,
    dt: f32,
    decimation: usize,
    solver_iterations: usize,
    robots_per_world: usize,
    seconds_per_env: f32,
    rows: Vec<SimBenchRow>,
    /// Total physics steps/s at the last thread count over the first.
    scaling: Option<f64>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

pub fn run(cmd: BenchCommand, model: RobotModel) -> anyhow::Result<()> {
    let a = match cmd {
        BenchCommand::Sim(a) => a,
        BenchCommand::Learner(a) => return run_learner(a),
    };
    anyhow::ensure!(a.envs >= 1, "--envs must be ≥ 1, got {}", a.envs);
    anyhow::ensure!(a.seconds > 0.0, "--seconds must be > 0, got {}", a.seconds);
    anyhow::ensure!(a.repeats >= 1, "--repeats must be ≥ 1, got {}", a.repeats);
    anyhow::ensure!(a.threads.iter().all(|&t| t >= 1), "--threads must list counts ≥ 1, got {:?}", a.threads);
    let mut cfg = SimConfig::nominal();
    if let Some(it) = a.solver_iterations {
        cfg.solver_iterations = it;
    }
    if let Some(k) = a.robots_per_world {
        cfg.robots_per_world = k;
    }
    cfg.episode_seconds = 1e6; // no time-outs inside the measurement
    let model = Arc::new(model);
    let steps = (a.seconds / (cfg.dt * cfg.decimation as f32)).round().max(1.0) as usize;
    let mut rows = Vec::new();
    for &threads in &a.threads {
        let mut times = Vec::with_capacity(a.repeats);
        for rep in 0..a.repeats {
            let mut sim = BatchSim::new(model.clone(), cfg.clone(), a.envs, rep as u64, Some(threads))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let targets = vec![alam_robot::default_joint_pose(); a.envs];
            let t0 = Instant::now();
            for _ in 0..steps {
                sim.step(&targets);
                sim.reset_done();
            }
            times.push(t0.elapsed().as_secs_f64());
        }
        let t = median(&mut times.clone());
        let env_steps = (steps * a.envs) as f64;
        let physics = env_steps * cfg.decimation as f64;
        rows.push(SimBenchRow {
            threads,
            envs: a.envs,
            physics_steps_per_s: physics / t,
            physics_steps_per_s_per_core: physics / t / threads as f64,
            env_steps_per_s: env_steps / t,
            env_steps_per_s_per_core: env_steps / t / threads as f64,
            repeats_s: times,
        });
    }
    let scaling = (rows.len() > 1).then(|| rows[rows.len() - 1].physics_steps_per_s / rows[0].physics_steps_per_s);
    let report = SimBenchReport {
        benchmark: "sim: Go1 standing, zero action, PD every physics step",
        dt: cfg.dt,
        decimation: cfg.decimation,
        solver_iterations: cfg.solver_iterations,
        robots_per_world: cfg.robots_per_world,
        seconds_per_env: a.seconds,
        rows,
        scaling,
    };
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} (dt {} s, decimation {}, {} solver iterations, {} robots per world, {} s per env, median of {})",
            report.benchmark,
            report.dt,
            report.decimation,
            report.solver_iterations,
            report.robots_per_world,
            a.seconds,
            a.repeats
        );
        println!(
            "{:>7} {:>6} {:>14} {:>14} {:>12} {:>12}",
            "threads", "envs", "physics/s", "physics/s/core", "env/s", "env/s/core"
        );
        for r in &report.rows {
            println!(
                "{:>7} {:>6} {:>14.0} {:>14.0} {:>12.0} {:>12.0}",
                r.threads,
                r.envs,
                r.physics_steps_per_s,
                r.physics_steps_per_s_per_core,
                r.env_steps_per_s,
                r.env_steps_per_s_per_core
            );
        }
        if let Some(s) = report.scaling {
            println!("scaling {} → {} threads: {s:.2}×", a.threads[0], a.threads[a.threads.len() - 1]);
        }
    }
    Ok(())
}
