//! `alam`: the command-line tool. Thin: parsing, files and printing; the work is in the libraries.

mod bench;
mod block_cache;
mod eval;
mod export;
mod play;
mod rewards;
mod train;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// mimalloc for the many small allocations, with the large tensor buffers that the PPO update
/// frees and reallocates every mini-batch kept for reuse instead of going back to the kernel
/// (`alam bench learner` measures it).
#[global_allocator]
static ALLOCATOR: block_cache::BlockCache<mimalloc::MiMalloc> = block_cache::BlockCache::new(mimalloc::MiMalloc);
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};

/// alam: train a Go1 to pedipulate, on a CPU.
#[derive(Parser, Debug)]
#[command(name = "alam", version, about)]
struct Cli {
    /// Robot URDF to use instead of the embedded Go1 (assets/go1.urdf).
    #[arg(long, global = true, value_name = "PATH")]
    urdf: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Speed benchmarks.
    Bench {
        #[command(subcommand)]
        what: bench::BenchCommand,
    },
    /// Train the locomotion policy, its adaptation module, then the manipulation & base-command policy.
    Train(train::TrainArgs),
    /// Run the paper's experiments (§4) on a trained run, or compare several evals.
    Eval(eval::EvalArgs),
    /// Export a run's policies (ONNX, safetensors) with the metadata a robot needs (policy.json).
    ExportWeights(export::ExportArgs),
    /// Training curves of a run from its train.mcap files (stage 1's fall rate by leg state,
    /// stage 3's tracking error against env-steps).
    Report {
        /// The run folder.
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
        /// Where to write the figure and CSV (default: RUN/report).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Stage 3's checkpoint evals again under the run's config as it reads now (its [deploy]
    /// section, e.g. after a change there), and keep_best's choice of `final` from them.
    KeepBest {
        /// The run folder (its stage 3 finished, with manipulation.keep_best on).
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
    },
    /// Roll out a policy and summarise what the robot did.
    Play(play::PlayArgs),
    /// Print every reward term of both policies with the weight and σ in force and where each comes from.
    Rewards(rewards::RewardsArgs),
    /// Print the observation layouts (term, offset, size, scale, noise) of every policy input.
    ObsLayout {
        /// Print JSON instead of tables.
        #[arg(long)]
        json: bool,
    },
}

/// `alam report`: stage 1's fall-rate curve and stage 3's tracking curve from the run's logs.
fn report(run: &std::path::Path, out: Option<PathBuf>) -> anyhow::Result<()> {
    let dir = alam_train::RunDir::new(run.to_path_buf());
    anyhow::ensure!(dir.exists(), "--run {}: not a run folder (no config.toml)", run.display());
    let falls = alam_eval::curves::locomotion_falls(&dir)?;
    let tracking = alam_eval::curves::tracking_curve(&dir)?;
    anyhow::ensure!(
        !falls.is_empty() || !tracking.is_empty(),
        "--run {}: no /train/locomotion or /train/manipulation/checkpoint_eval records in its train.mcap files",
        run.display()
    );
    let out = out.unwrap_or_else(|| run.join("report"));
    std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("--out {}: {e}", out.display()))?;
    let mut files = Vec::new();
    if let Some(last) = falls.last() {
        let pct = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
        println!(
            "stage 1, iteration {} ({:.1}M env-steps): falls, last 256 episodes: three legs {}, four legs {}",
            last.iteration,
            last.env_steps as f64 / 1e6,
            pct(last.three_leg),
            pct(last.four_leg)
        );
        files.extend(alam_eval::curves::write_report(&falls, &out)?);
    }
    for p in &tracking {
        let cm = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:.2} cm", 100.0 * v));
        let shuttle = p.shuttle_completed.map_or(String::new(), |n| format!(", validation shuttles completed {n}"));
        println!(
            "stage 3, iteration {} ({:.1}M env-steps): tracking error over {} goals: mean {}, median {}, falls {}{shuttle}",
            p.iteration,
            p.env_steps as f64 / 1e6,
            p.goals,
            cm(p.mean_error_m),
            cm(p.median_error_m),
            p.falls
        );
    }
    if !tracking.is_empty() {
        files.extend(alam_eval::curves::write_tracking_report(&tracking, &out)?);
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Loads the robot model from `--urdf` or the embedded Go1.
fn load_model(urdf: Option<&PathBuf>) -> anyhow::Result<alam_robot::RobotModel> {
    match urdf {
        None => Ok(alam_robot::RobotModel::go1()),
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("--urdf {}", path.display()))?;
            alam_robot::RobotModel::from_urdf_str(&text).with_context(|| format!("--urdf {}", path.display()))
        }
    }
}

/// Sizes rayon's global pool to `--threads`, so the envs (built with no pool of their own) and
/// the policies' kernels share one worker per core.
fn use_threads(threads: Option<usize>) -> anyhow::Result<()> {
    let Some(n) = threads else { return Ok(()) };
    anyhow::ensure!(n >= 1, "--threads must be ≥ 1, got 0");
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .with_context(|| format!("--threads {n}: cannot start the worker threads"))
}

/// A flag raised by the first Ctrl-C (`what`: what the command does then); a second exits at once.
fn stop_on_ctrl_c(what: &'static str) -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("\nsecond Ctrl-C: exiting at once");
            std::process::exit(130);
        }
        eprintln!("\nCtrl-C: {what} (Ctrl-C again to quit at once)");
    })
    .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

/// `alam obs-layout`: the one declared layout of each policy input.
fn print_obs_layouts(json: bool) -> anyhow::Result<()> {
    use alam_task::ObsLayout;
    let layouts =
        [ObsLayout::locomotion(), ObsLayout::privileged(false), ObsLayout::privileged(true), ObsLayout::manipulation()];
    if json {
        println!("{}", serde_json::to_string_pretty(&layouts)?);
    } else {
        for l in &layouts {
            println!("{l}");
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = load_model(cli.urdf.as_ref()).and_then(|model| match cli.command {
        Command::Bench { what } => bench::run(what, model),
        Command::Play(args) => play::run(args, model),
        Command::Train(args) => train::run(args, model),
        Command::Eval(args) => eval::run(args, model, cli.urdf.as_ref()),
        Command::ExportWeights(args) => export::run(args, model),
        Command::Report { run, out } => report(&run, out),
        Command::KeepBest { run } => train::keep_best(run, model),
        Command::Rewards(args) => rewards::run(args),
        Command::ObsLayout { json } => print_obs_layouts(json),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
