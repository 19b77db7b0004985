//! `alam eval`: the paper's experiments on a trained run, or `--compare` of several evals.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use alam_eval::report::{self, CONFIG_FILE};
use alam_eval::{EvalConfig, EvalSetup, Experiment, TrainedPolicy};
use alam_robot::RobotModel;
use anyhow::Context as _;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

/// `--experiment` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// Every experiment.
    All,
    /// Stage 1's locomotion policy alone: falls and command tracking on three legs and four.
    Locomotion,
    /// §4.2 standing with a moving leg.
    Stand,
    /// §4.3 goal-tracking error.
    Tracking,
    /// §4.4.1 shuttle run.
    Shuttle,
    /// §4.4.2 radial reach.
    Radial,
    /// §4.5 far goals.
    Far,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A finished training run.
    #[arg(long, value_name = "DIR", required_unless_present = "compare")]
    run: Option<PathBuf>,
    /// Experiments to run (comma-separated or repeated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "all")]
    experiment: Vec<Which>,
    /// Where to write results, figures and MCAPs (default: RUN/eval).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Eval settings (thresholds, time-outs, trial counts, seeds); default: built in.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Trials of every experiment: stand trials, tracking goals, shuttle trials, radial trials
    /// per goal, far trials per distance.
    #[arg(long, value_name = "N")]
    episodes: Option<usize>,
    /// Seed of every experiment.
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: all cores; results do not depend on it).
    #[arg(long)]
    threads: Option<usize>,
    /// Print one side-by-side table of these evals (eval folders or run folders).
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with_all = ["run", "out", "config", "episodes", "seed"])]
    compare: Vec<PathBuf>,
}

impl Which {
    /// The experiment it names (None: all of them).
    fn experiment(self) -> Option<Experiment> {
        match self {
            Which::All => None,
            Which::Locomotion => Some(Experiment::Locomotion),
            Which::Stand => Some(Experiment::Stand),
            Which::Tracking => Some(Experiment::Tracking),
            Which::Shuttle => Some(Experiment::Shuttle),
            Which::Radial => Some(Experiment::Radial),
            Which::Far => Some(Experiment::Far),
        }
    }
}

/// The experiments named, in the paper's order.
fn experiments(which: &[Which]) -> Vec<Experiment> {
    let named: Vec<Option<Experiment>> = which.iter().map(|w| w.experiment()).collect();
    Experiment::ALL.into_iter().filter(|e| named.contains(&None) || named.contains(&Some(*e))).collect()
}

pub fn run(a: EvalArgs, model: RobotModel, urdf: Option<&PathBuf>) -> anyhow::Result<()> {
    if !a.compare.is_empty() {
        print!("{}", report::compare(&a.compare)?);
        return Ok(());
    }
    let run = a.run.clone().expect("clap requires --run without --compare");
    let mut cfg = match &a.config {
        Some(path) => EvalConfig::load(path)?,
        None => EvalConfig::default(),
    };
    if let Some(n) = a.episodes {
        anyhow::ensure!(n >= 1, "--episodes must be ≥ 1, got {n}");
        cfg.set_episodes(n);
    }
    if let Some(s) = a.seed {
        cfg.set_seed(s);
    }
    cfg.validate().map_err(|e| anyhow::anyhow!("eval settings: {e}"))?;
    let exps = experiments(&a.experiment);
    let policy = TrainedPolicy::new(&run, exps.iter().any(|&e| e != Experiment::Locomotion))?;
    crate::use_threads(a.threads)?;
    let stop = crate::stop_on_ctrl_c("stopping the eval; the experiments finished so far are written")?;
    let setup = EvalSetup::nominal(Arc::new(model), policy.task_config()?, None).with_stop(stop);
    let out = a.out.clone().unwrap_or_else(|| run.join("eval"));
    std::fs::create_dir_all(&out).with_context(|| format!("--out {}", out.display()))?;
    let names: Vec<&str> = exps.iter().map(|e| e.name()).collect();
    let urdf = urdf.map(|p| format!(" --urdf {}", p.display())).unwrap_or_default();
    let command = format!(
        "alam{urdf} eval --run {} --experiment {} --config {} --out {}",
        run.display(),
        names.join(","),
        out.join(CONFIG_FILE).display(),
        out.display()
    );

    // A spinner per experiment, fed from the setup's env-step counter.
    let counter = setup.env_steps();
    let bar = ProgressBar::new_spinner().with_style(
        ProgressStyle::with_template("{spinner} {prefix:>9} {elapsed_precise} {human_pos} env-steps ({per_sec})")
            .expect("a valid template"),
    );
    let done = Arc::new(AtomicBool::new(false));
    let ticker = {
        let (bar, done, counter) = (bar.clone(), done.clone(), counter.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                bar.set_position(counter.load(Ordering::Relaxed));
                bar.tick();
                std::thread::sleep(Duration::from_millis(200));
            }
        })
    };
    let started = std::time::Instant::now();
    let mut on_start = |e: Experiment| {
        bar.set_prefix(e.name());
        // Where stderr is no terminal the bar is hidden and prints nothing: plain lines then.
        if bar.is_hidden() {
            eprintln!("{}: running", e.name());
        } else {
            bar.println(format!("{}: running", e.name()));
        }
    };
    let result = alam_eval::evaluate(&setup, &policy, &cfg, &exps, &out, &mut on_start);
    done.store(true, Ordering::Relaxed);
    let _ = ticker.join();
    bar.finish_and_clear();
    let mut results = result?;
    results.command = command;
    if let Some(e) = results.interrupted {
        let finished: Vec<&str> = exps.iter().take_while(|&&x| x != e).map(|x| x.name()).collect();
        anyhow::ensure!(!finished.is_empty(), "interrupted (Ctrl-C) during {}: nothing written", e.name());
        report::write_report(&results, &out)?;
        anyhow::bail!(
            "interrupted (Ctrl-C) during {}: {} holds {} only (\"interrupted\": \"{}\")",
            e.name(),
            out.join(report::RESULTS_FILE).display(),
            finished.join(", "),
            e.name()
        );
    }
    let files = report::write_report(&results, &out)?;
    let steps = counter.load(Ordering::Relaxed);
    let secs = started.elapsed().as_secs_f64();
    println!("{} env-steps in {secs:.1} s ({:.0} env-steps/s)", steps, steps as f64 / secs.max(1e-9));
    for (m, v, p) in report::headlines(&results) {
        println!("{m}: {v}   (paper: {p})");
    }
    for e in &exps {
        let mcap = out.join(format!("{}.mcap", e.name()));
        if mcap.is_file() {
            println!("wrote {}", mcap.display());
        }
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
