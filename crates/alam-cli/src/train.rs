//! `alam train`: prepares the run folder, installs Ctrl-C, draws progress.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use alam_eval::{EvalSetup, TrainedPolicy};
use alam_robot::RobotModel;
use alam_task::TaskConfig;
use alam_train::{IterationReport, Progress, RunDir, SavedCheckpoint, Stage, TrainConfig, TrainOptions, TrainOutcome};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training config (TOML); without it, the embedded default (configs/default.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Run folder: config, checkpoints, train.mcap.
    #[arg(long, value_name = "DIR", default_value = "runs/default")]
    out: PathBuf,
    /// Continue the run in --out from its newest checkpoints.
    #[arg(long)]
    resume: bool,
    /// Start over in an --out that already holds a run (deletes it).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Override the config's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Run only this stage (locomotion, adaptation, manipulation); a later stage reads the
    /// earlier stages' final checkpoints from --from.
    #[arg(long, value_name = "STAGE")]
    stage: Option<String>,
    /// The run folder whose earlier stages --stage builds on.
    #[arg(long, value_name = "DIR", requires = "stage")]
    from: Option<PathBuf>,
}

/// indicatif bars: one per stage, summary lines above (plain lines when stderr is no terminal).
struct Bars {
    bar: Option<ProgressBar>,
    curve: Option<Curve>,
}

/// The tracking eval of stage 3's checkpoints.
struct Curve {
    run: PathBuf,
    model: Arc<RobotModel>,
    task: TaskConfig,
    goals: usize,
    /// Validation shuttle trials (0: none).
    shuttles: usize,
    /// Validation stand trials (0: none).
    stands: usize,
}

impl Bars {
    fn println(&self, text: &str) {
        match &self.bar {
            Some(bar) if !bar.is_hidden() => bar.println(text),
            _ => eprintln!("{text}"),
        }
    }
}

impl Progress for Bars {
    fn stage_begin(&mut self, stage: Stage, done: u64, total: u64) {
        let bar = ProgressBar::new(total).with_position(done).with_prefix(stage.name());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>12} [{bar:40}] {pos}/{len} iterations · {elapsed} · ETA {eta}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        self.bar = Some(bar);
    }
    fn iteration(&mut self, r: &IterationReport) {
        self.println(&r.line);
        if let Some(bar) = &self.bar {
            bar.set_position(r.iteration);
        }
    }
    fn stage_end(&mut self, _stage: Stage) {
        if let Some(bar) = self.bar.take() {
            bar.finish();
        }
    }
    fn message(&mut self, text: &str) {
        self.println(text);
    }
    fn checkpoint(&mut self, saved: &SavedCheckpoint) -> Option<Value> {
        let c = self.curve.as_ref()?;
        c.record(saved, &mut |text| self.println(text))
    }
}

impl Curve {
    /// The curve's settings from a run's config; None where `log.tracking_curve_goals` is 0.
    fn new(run: PathBuf, model: Arc<RobotModel>, cfg: &TrainConfig) -> Option<Self> {
        let log = &cfg.log;
        let (goals, shuttles, stands) =
            (log.tracking_curve_goals, log.validation_shuttle_trials, log.validation_stand_trials);
        (goals > 0).then(|| Curve { run, model, task: cfg.deployed_task(), goals, shuttles, stands })
    }

    /// The checkpoint eval record of stage-3 checkpoint `saved`, its summary line said.
    fn record(&self, saved: &SavedCheckpoint, say: &mut dyn FnMut(&str)) -> Option<Value> {
        let (loco, adapt) = saved.runs_on?;
        // On the training pool (threads: None), with nominal envs and the task as deployed
        // (the `[deploy]` section, as `alam eval` runs it): the eval draws nothing from
        // training's random streams, so the run trains the same with or without it.
        let setup = EvalSetup::nominal(self.model.clone(), self.task.clone(), None);
        let policy = TrainedPolicy::at_checkpoints(&self.run, loco, adapt, saved.dir);
        let evals =
            alam_eval::curves::checkpoint_tracking(&setup, &policy, self.goals, self.goals).and_then(|mut record| {
                let fields = record.as_object_mut().expect("checkpoint_tracking returns an object");
                if self.shuttles > 0 {
                    fields.extend(alam_eval::curves::checkpoint_shuttle(&setup, &policy, self.shuttles)?);
                }
                if self.stands > 0 {
                    fields.extend(alam_eval::curves::checkpoint_stand(&setup, &policy, self.stands)?);
                }
                Ok(record)
            });
        match evals {
            Ok(record) => {
                let cm = |k: &str| record[k].as_f64().map_or("–".into(), |v| format!("{:.2} cm", 100.0 * v));
                let shuttle = alam_train::run::validation_summary(&record);
                say(&format!(
                    "{} {}: tracking eval of the checkpoint, {} goals: mean {}, median {}, falls {}{shuttle}",
                    saved.stage.name(),
                    saved.iteration,
                    self.goals,
                    cm("mean_error_m"),
                    cm("median_error_m"),
                    record["falls"]
                ));
                Some(record)
            }
            Err(e) => {
                say(&format!("warning: checkpoint eval of {}: {e}", saved.dir.display()));
                None
            }
        }
    }
}

/// `alam keep-best`: stage 3's checkpoint evals again under the run's config as it reads now
/// (its `[deploy]` section), and keep_best's choice of `final` from them.
pub fn keep_best(run: PathBuf, model: RobotModel) -> anyhow::Result<()> {
    let dir = RunDir::new(run.clone());
    anyhow::ensure!(dir.exists(), "--run {}: not a run folder (no config.toml)", run.display());
    let cfg = dir.config()?;
    let curve = Curve::new(run.clone(), Arc::new(model), &cfg).ok_or_else(|| {
        anyhow::anyhow!(
            "{}: log.tracking_curve_goals is 0, so there is no checkpoint eval to choose by",
            dir.config_path().display()
        )
    })?;
    fn say(text: &str) {
        eprintln!("{text}");
    }
    // Nothing is written before every checkpoint has its record: a Ctrl-C leaves the run as it was.
    let stop = crate::stop_on_ctrl_c("finishing this checkpoint's eval, then stopping; the run stays as it was")?;
    let mut evaluate =
        |saved: &SavedCheckpoint| (!stop.load(Ordering::SeqCst)).then(|| curve.record(saved, &mut say))?;
    match alam_train::keep_best_again(&dir, &mut evaluate, &mut say) {
        Err(_) if stop.load(Ordering::SeqCst) => {
            anyhow::bail!("interrupted (Ctrl-C): nothing in {} changed", run.display())
        }
        chosen => Ok(chosen?),
    }
}

pub fn run(a: TrainArgs, model: RobotModel) -> anyhow::Result<()> {
    anyhow::ensure!(a.threads != Some(0), "--threads must be ≥ 1, got 0");
    let only = match &a.stage {
        Some(name) => {
            let stage = Stage::from_name(name).ok_or_else(|| {
                anyhow::anyhow!("--stage {name}: expected one of locomotion, adaptation, manipulation")
            })?;
            let from = match (&a.from, stage) {
                (Some(from), _) => {
                    let source = RunDir::new(from.clone());
                    anyhow::ensure!(source.exists(), "--from {}: not a run folder (no config.toml)", from.display());
                    source.require_earlier(stage).map_err(|e| anyhow::anyhow!("--from {e}"))?;
                    from.clone()
                }
                (None, Stage::Locomotion) => a.out.clone(),
                (None, _) => {
                    anyhow::bail!("--stage {name} needs --from DIR: the run whose earlier stages it builds on")
                }
            };
            Some((stage, from))
        }
        None => None,
    };
    let given = match &a.config {
        Some(path) => Some(TrainConfig::load(path)?),
        None => None,
    };
    let run = RunDir::new(a.out.clone());
    let mut cfg = if a.resume {
        anyhow::ensure!(run.exists(), "--resume: {} holds no run (no config.toml)", a.out.display());
        let saved = run.config()?;
        if let Some(given) = &given {
            anyhow::ensure!(
                *given == saved,
                "--config {} differs from {}; a resumed run keeps its own config (drop --config)",
                a.config.as_ref().expect("given").display(),
                run.config_path().display()
            );
        }
        saved.check_machine().map_err(anyhow::Error::msg)?;
        // A run trained with --stage S --from DIR holds S's checkpoints and none of stage 1's:
        // resumed as a whole run, it would start stage 1 from scratch in that folder.
        if only.is_none() && !run.stage_dir(Stage::Locomotion).exists() {
            let later = [Stage::Adaptation, Stage::Manipulation].into_iter().find(|&s| run.stage_dir(s).exists());
            if let Some(stage) = later {
                anyhow::bail!(
                    "--resume: {} holds {} checkpoints and no locomotion stage (it was trained with --stage {} --from DIR); resume it with --stage {} --from DIR",
                    a.out.display(),
                    stage.name(),
                    stage.name(),
                    stage.name()
                );
            }
        }
        saved
    } else {
        let mut cfg = given.unwrap_or_else(TrainConfig::embedded_default);
        if let Some(seed) = a.seed {
            cfg.seed = seed;
        }
        // Before the run folder is written: a config this machine cannot run leaves nothing behind.
        cfg.check_machine().map_err(anyhow::Error::msg)?;
        run.prepare_fresh(&cfg, a.force).map_err(|e| anyhow::anyhow!("--out {e}"))?;
        cfg
    };
    if a.resume
        && let Some(seed) = a.seed
    {
        anyhow::ensure!(seed == cfg.seed, "--seed {seed}: the run was trained with seed {}", cfg.seed);
        cfg.seed = seed;
    }
    // The earlier stages' final checkpoints come along, so this folder alone is a whole run
    // (nothing to copy where --from is --out).
    if let Some((stage, from)) = &only {
        run.adopt_earlier(&RunDir::new(from.clone()), *stage).map_err(|e| anyhow::anyhow!("--from {e}"))?;
    }
    let stop = crate::stop_on_ctrl_c("finishing this iteration, then saving a checkpoint")?;
    // How to resume this run: the --stage and --from it was given (a later stage needs --from
    // even where it names --out itself).
    let resume_hint = match (&only, &a.from) {
        (Some((stage, _)), Some(from)) => format!(" --stage {} --from {}", stage.name(), from.display()),
        (Some((stage, _)), None) => format!(" --stage {}", stage.name()),
        (None, _) => String::new(),
    };
    let opts = TrainOptions { run: run.clone(), threads: a.threads, only, stop };
    eprintln!("training into {} (config: {})", a.out.display(), run.config_path().display());
    let model = Arc::new(model);
    let curve = Curve::new(a.out.clone(), model.clone(), &cfg);
    let outcome = alam_train::train(model, &cfg, &opts, &mut Bars { bar: None, curve })?;
    match outcome {
        TrainOutcome::Finished => eprintln!("finished: {}", a.out.display()),
        TrainOutcome::Interrupted { stage, iteration } => eprintln!(
            "interrupted after {} iteration {iteration}; checkpoint saved. Resume with: alam train --out {} --resume{resume_hint}",
            stage.name(),
            a.out.display()
        ),
    }
    Ok(())
}
