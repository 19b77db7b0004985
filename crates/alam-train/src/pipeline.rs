//! The three training stages in sequence, each resumable from its checkpoints.
//!
//! Resume is exact: a checkpoint holds the learner (weights, optimiser, normalisers, learning
//! rate, random stream) and the envs' whole state (physics, random streams, clocks, scripted
//! legs, commands, histories; `envs.msgpack`), so a run resumed from one, periodic or written
//! on Ctrl-C, continues exactly as the uninterrupted run does. The envs are never rebuilt
//! mid-stage: their episodes stay spread over the episode length (a rebuild would restart
//! them all at once). A checkpoint without env state (older runs) restarts the envs.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use alam_log::McapLog;
use alam_ppo::adaptation::{AdaptationTrainer, ObsHistory};
use alam_ppo::student::Student;
use alam_ppo::{CheckpointError, RolloutState, Runner, Transition, VecEnv};
use alam_robot::RobotModel;
use alam_task::curriculum::Schedule;
use alam_task::{LocomotionTask, ManipulationTask, TaskError};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::config::{PpoStageConfig, TrainConfig};
use crate::envs::{BalanceWindows, EpisodeStats, LocomotionEnv, ManipulationEnv, Resumable};
use crate::metrics;
use crate::run::{RunDir, read_env_state, write_env_state};

/// A training stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Stage 1: locomotion policy with the privileged encoder.
    Locomotion,
    /// Stage 2: history adaptation module.
    Adaptation,
    /// Stage 3: manipulation & base-command policy.
    Manipulation,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 3] = [Stage::Locomotion, Stage::Adaptation, Stage::Manipulation];

    /// The stage's name (also its folder in the run).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Locomotion => "locomotion",
            Stage::Adaptation => "adaptation",
            Stage::Manipulation => "manipulation",
        }
    }

    /// Parses a stage name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The stages whose final checkpoints this one builds on.
    pub fn earlier(self) -> &'static [Stage] {
        &Self::ALL[..self as usize]
    }

    fn index(self) -> u64 {
        self as u64
    }
}

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Building a task failed.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The log could not be written.
    #[error(transparent)]
    Log(#[from] alam_log::LogError),
    /// An earlier stage's result is missing.
    #[error("{0}")]
    Missing(String),
    /// The config asks for something this machine cannot do.
    #[error("{0}")]
    Unsupported(String),
}

/// How to run.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The run folder (prepared: it holds the resolved config).
    pub run: RunDir,
    /// Worker threads of the one pool that steps the envs and runs the learner (None: all cores).
    pub threads: Option<usize>,
    /// Run only this stage, with the earlier stages' final checkpoints from this run folder.
    pub only: Option<(Stage, PathBuf)>,
    /// Set (by Ctrl-C) to stop after the current iteration with a checkpoint.
    pub stop: Arc<AtomicBool>,
}

/// How a call to [`train`] ended.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainOutcome {
    /// Every stage asked for is finished.
    Finished,
    /// Stopped on request after `iteration` of `stage`, with a checkpoint there.
    Interrupted {
        /// The stage.
        stage: Stage,
        /// Its last completed iteration.
        iteration: u64,
    },
}

/// One finished iteration, for the console.
pub struct IterationReport<'a> {
    /// The stage.
    pub stage: Stage,
    /// Iterations done.
    pub iteration: u64,
    /// Iterations in the stage.
    pub total: u64,
    /// The one-line summary.
    pub line: String,
    /// The full record (as logged).
    pub record: &'a Value,
}

/// Where the pipeline reports progress (the CLI draws bars; tests may stop the run).
pub trait Progress {
    /// A stage starts (or resumes) at `done` of `total` iterations.
    fn stage_begin(&mut self, _stage: Stage, _done: u64, _total: u64) {}
    /// An iteration finished.
    fn iteration(&mut self, _report: &IterationReport) {}
    /// A stage finished.
    fn stage_end(&mut self, _stage: Stage) {}
    /// A line for the user.
    fn message(&mut self, _text: &str) {}
    /// A PPO stage saved a checkpoint (periodic or final, not on Ctrl-C): an evaluation of it
    /// returned here (a JSON object) is logged to train.mcap as `/train/{stage}/checkpoint_eval`
    /// with the iteration and env-steps added (the CLI's stage-3 tracking curve, issue 18).
    fn checkpoint(&mut self, _saved: &SavedCheckpoint) -> Option<Value> {
        None
    }
}

/// A checkpoint a PPO stage just wrote, for [`Progress::checkpoint`].
pub struct SavedCheckpoint<'a> {
    /// The stage.
    pub stage: Stage,
    /// Iterations done.
    pub iteration: u64,
    /// Env-steps trained so far.
    pub env_steps: u64,
    /// The checkpoint folder.
    pub dir: &'a Path,
    /// Stage 3: the final checkpoints of the locomotion policy and adaptation module it runs on.
    pub runs_on: Option<(&'a Path, &'a Path)>,
}

fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The seed of a stage's envs from `iteration` on (and, with `u64::MAX`, of its learner).
fn stage_seed(seed: u64, stage: Stage, iteration: u64) -> u64 {
    let mut z = seed ^ (stage.index() + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ iteration.rotate_left(17);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn learner_seed(seed: u64, stage: Stage) -> u64 {
    stage_seed(seed, stage, u64::MAX)
}

fn scene_seed(seed: u64) -> u64 {
    stage_seed(seed, Stage::Locomotion, u64::MAX - 1)
}

fn format_seconds(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 3600 { format!("{}h{:02}m", s / 3600, (s % 3600) / 60) } else { format!("{}m{:02}s", s / 60, s % 60) }
}

/// An env whose step statistics can be taken.
trait Stats {
    fn take_stats(&mut self) -> EpisodeStats;
    /// Tells the task the stage's training progress (its curriculum); returns the schedule
    /// where the task has one.
    fn set_progress(&mut self, _progress: f32) -> Option<Schedule> {
        None
    }
    /// Logs each of the first envs' body poses at `t`.
    fn log_scene(&self, log: &McapLog, names: &[String], t: f64);
}

impl Stats for LocomotionEnv {
    fn take_stats(&mut self) -> EpisodeStats {
        self.stats.take()
    }
    fn set_progress(&mut self, progress: f32) -> Option<Schedule> {
        Some(self.task.set_progress(progress))
    }
    fn log_scene(&self, log: &McapLog, names: &[String], t: f64) {
        for i in 0..self.task.num_envs() {
            log.log_poses(i, names, &self.task.sim().body_poses(i), t);
        }
    }
}

impl Stats for ManipulationEnv {
    fn take_stats(&mut self) -> EpisodeStats {
        self.stats.take()
    }
    fn log_scene(&self, log: &McapLog, names: &[String], t: f64) {
        for i in 0..self.task.num_envs() {
            log.log_poses(i, names, &self.task.sim().body_poses(i), t);
            log.log_goal(i, self.task.goal_world(i), t);
        }
    }
}

/// What every stage shares.
struct Context<'a> {
    model: Arc<RobotModel>,
    cfg: &'a TrainConfig,
    opts: &'a TrainOptions,
    log: McapLog,
    progress: &'a mut (dyn Progress + Send),
    names: Vec<String>,
}

impl Context<'_> {
    fn say(&mut self, text: &str) {
        self.log.log_text(text, false, now());
        self.progress.message(text);
    }

    /// Logs what [`Progress::checkpoint`] makes of a checkpoint just saved.
    fn checkpoint_eval(&mut self, saved: SavedCheckpoint) -> Result<(), TrainError> {
        let Some(Value::Object(mut record)) = self.progress.checkpoint(&saved) else { return Ok(()) };
        record.insert("iteration".into(), saved.iteration.into());
        record.insert("env_steps".into(), saved.env_steps.into());
        let topic = format!("/train/{}/checkpoint_eval", saved.stage.name());
        self.log.log_json(&topic, &metrics::checkpoint_eval_schema(saved.stage.name()), &Value::Object(record), now());
        self.log.flush()?;
        Ok(())
    }

    /// A short deterministic rollout of `env` under `runner`, logged as a scene.
    fn scene<E: VecEnv + Stats>(&self, runner: &Runner, mut env: E) {
        let policy_dt = self.cfg.task.policy_dt() as f64;
        let steps = (self.cfg.log.scene_seconds as f64 / policy_dt).round().max(1.0) as usize;
        let n = env.num_envs();
        let mut actions = vec![0.0; n * env.action_size()];
        let mut transition = Transition::new(n);
        let t0 = now();
        env.log_scene(&self.log, &self.names, t0);
        for k in 0..steps {
            runner.act_deterministic(&mut env, &mut actions);
            env.step(&actions, &mut transition);
            env.log_scene(&self.log, &self.names, t0 + (k + 1) as f64 * policy_dt);
        }
    }
}

/// Runs the stages of `cfg` into the prepared run folder of `opts`.
///
/// Envs and learner share one pool of `opts.threads` workers: two pools (one stepping the envs,
/// rayon's global one for burn's kernels) would put four busy-waiting threads on two cores.
pub fn train(
    model: Arc<RobotModel>,
    cfg: &TrainConfig,
    opts: &TrainOptions,
    progress: &mut (dyn Progress + Send),
) -> Result<TrainOutcome, TrainError> {
    cfg.check_machine().map_err(TrainError::Unsupported)?;
    if let Some((stage, from)) = &opts.only {
        RunDir::new(from.clone()).require_earlier(*stage).map_err(TrainError::Missing)?;
    }
    let pool = alam_sim::worker_pool(opts.threads).map_err(TaskError::from)?;
    pool.install(|| train_on_current_pool(model, cfg, opts, progress))
}

fn train_on_current_pool(
    model: Arc<RobotModel>,
    cfg: &TrainConfig,
    opts: &TrainOptions,
    progress: &mut (dyn Progress + Send),
) -> Result<TrainOutcome, TrainError> {
    let run = &opts.run;
    let stages: Vec<Stage> = match &opts.only {
        Some((stage, _)) => vec![*stage],
        None => Stage::ALL.to_vec(),
    };
    recover_killed_logs(run, &stages, progress)?;
    let log = McapLog::create(&run.next_log_path())?;
    log.metadata("config", [("toml".to_string(), cfg.to_toml())].into())?;
    let scene_envs = cfg.log.scene_envs.max(1);
    log.log_env_origins(scene_envs, 1.0, now());
    log.log_robot(&model, scene_envs, now());
    let names = alam_log::body_names(&model);
    let mut ctx = Context { model, cfg, opts, log, progress, names };
    let mut outcome = TrainOutcome::Finished;
    for stage in stages {
        if run.stage_finished(stage) {
            ctx.say(&format!("{}: finished earlier, skipped", stage.name()));
            continue;
        }
        let stopped = match stage {
            Stage::Locomotion => locomotion_stage(&mut ctx)?,
            Stage::Adaptation => adaptation_stage(&mut ctx)?,
            Stage::Manipulation => manipulation_stage(&mut ctx)?,
        };
        if let Some(iteration) = stopped {
            outcome = TrainOutcome::Interrupted { stage, iteration };
            break;
        }
        ctx.progress.stage_end(stage);
    }
    let text = match &outcome {
        TrainOutcome::Finished => "training finished".to_string(),
        TrainOutcome::Interrupted { stage, iteration } => {
            format!("stopped after {} iteration {iteration}; checkpoint written", stage.name())
        }
    };
    ctx.log.log_text(&text, false, now());
    ctx.log.finish()?;
    Ok(outcome)
}

/// Finishes the logs a killed process left as `.partial` files into valid MCAPs, up to the
/// iteration this run goes on from (the first unfinished stage's newest checkpoint), so that
/// the run's logs hold every iteration once; this process then logs into the next free name.
fn recover_killed_logs(run: &RunDir, stages: &[Stage], progress: &mut (dyn Progress + Send)) -> Result<(), TrainError> {
    let Some(&resumed) = stages.iter().find(|&&s| !run.stage_finished(s)) else { return Ok(()) };
    let from = run.latest_checkpoint(resumed).map_or(0, |(it, _)| it);
    let topic = format!("/train/{}", resumed.name());
    for partial in run.log_files().into_iter().filter(|p| p.extension().is_some_and(|e| e == "partial")) {
        let path = partial.with_extension("");
        let after_checkpoint = |t: &str, data: &[u8]| {
            t == topic
                && serde_json::from_slice::<serde_json::Value>(data)
                    .is_ok_and(|r| r["iteration"].as_u64().is_some_and(|it| it > from))
        };
        let kept = alam_log::recover_partial(&path, after_checkpoint)?;
        progress.message(&format!(
            "{}: the log of a killed run, finished as {} ({kept} messages, up to {} iteration {from})",
            partial.display(),
            path.display(),
            resumed.name()
        ));
    }
    Ok(())
}

/// Where the earlier stages' final checkpoints are read from.
fn source_run(ctx: &Context) -> RunDir {
    match &ctx.opts.only {
        Some((_, from)) => RunDir::new(from.clone()),
        None => ctx.opts.run.clone(),
    }
}

/// Ended episodes per kind (three-leg, four-leg) over which the logs' fall rates are taken.
const BALANCE_WINDOW: usize = 256;

fn percent(x: Option<f64>) -> String {
    x.map_or("–".into(), |f| format!("{:.0}%", 100.0 * f))
}

/// The envs' thread count: none of their own, they step on the pool [`train`] installed.
const POOL: Option<usize> = None;

fn locomotion_stage(ctx: &mut Context) -> Result<Option<u64>, TrainError> {
    let (model, cfg) = (ctx.model.clone(), ctx.cfg);
    let s = &cfg.locomotion;
    let make = |seed: u64, progress: f32| -> Result<LocomotionEnv, TrainError> {
        let task = LocomotionTask::new(model.clone(), cfg.task.clone(), s.envs, seed, POOL)?;
        Ok(LocomotionEnv::new(task.restarted_at(progress)))
    };
    let scene = |ctx: &Context, runner: &Runner| -> Result<(), TrainError> {
        let task_cfg = cfg.task.watched();
        let task = LocomotionTask::new(model.clone(), task_cfg, cfg.log.scene_envs, scene_seed(cfg.seed), Some(1))?;
        ctx.scene(runner, LocomotionEnv::new(task));
        Ok(())
    };
    let names = LocomotionTask::new(ctx.model.clone(), cfg.task.clone(), 1, 0, Some(1))?.term_names();
    ppo_stage(ctx, Stage::Locomotion, s, make, &names, scene, None)
}

fn manipulation_stage(ctx: &mut Context) -> Result<Option<u64>, TrainError> {
    let src = source_run(ctx);
    let loco = src.require_final(Stage::Locomotion).map_err(TrainError::Missing)?;
    let adapt = src.require_final(Stage::Adaptation).map_err(TrainError::Missing)?;
    let (model, cfg) = (ctx.model.clone(), ctx.cfg);
    let s = &cfg.manipulation;
    let make = |seed: u64, _progress: f32| -> Result<ManipulationEnv, TrainError> {
        let task = ManipulationTask::new(model.clone(), cfg.task.clone(), s.envs, seed, POOL)?;
        Ok(ManipulationEnv::new(task, Student::from_checkpoints(&loco, &adapt, s.envs)?))
    };
    let scene = |ctx: &Context, runner: &Runner| -> Result<(), TrainError> {
        let task_cfg = cfg.task.watched();
        let k = cfg.log.scene_envs;
        let task = ManipulationTask::new(model.clone(), task_cfg, k, scene_seed(cfg.seed), Some(1))?;
        ctx.scene(runner, ManipulationEnv::new(task, Student::from_checkpoints(&loco, &adapt, k)?));
        Ok(())
    };
    let names = ManipulationTask::new(ctx.model.clone(), cfg.task.clone(), 1, 0, Some(1))?.term_names();
    ppo_stage(ctx, Stage::Manipulation, s, make, &names, scene, Some((&loco, &adapt)))
}

/// What a PPO stage's checkpoint holds besides the learner.
#[derive(Serialize, Deserialize)]
struct PpoEnvState<S> {
    envs: S,
    rollout: RolloutState,
    windows: BalanceWindows,
}

/// What an adaptation checkpoint holds besides φ and its optimiser.
#[derive(Serialize, Deserialize)]
struct AdaptationEnvState<S> {
    envs: S,
    history: ObsHistory,
    fresh: Vec<bool>,
}

/// A PPO stage: iterate, log, checkpoint (with the envs' state), stop on request.
/// Returns the iteration it stopped at, if stopped early.
fn ppo_stage<E: VecEnv + Stats + Resumable>(
    ctx: &mut Context,
    stage: Stage,
    s: &PpoStageConfig,
    // Builds the envs for a seed, their first episodes under the curriculum at a progress.
    // Called once; again only to resume from a checkpoint without env state.
    make_env: impl Fn(u64, f32) -> Result<E, TrainError>,
    term_names: &[&str],
    scene: impl Fn(&Context, &Runner) -> Result<(), TrainError>,
    // Stage 3: the locomotion and adaptation checkpoints it runs on (for checkpoint evals).
    runs_on: Option<(&Path, &Path)>,
) -> Result<Option<u64>, TrainError> {
    let run = ctx.opts.run.clone();
    let seed = ctx.cfg.seed;
    let mut env = make_env(stage_seed(seed, stage, 0), 0.0)?;
    let mut runner = Runner::new(
        &env,
        s.ppo.clone(),
        s.normalize_observations,
        learner_seed(seed, stage),
        Device::flex().autodiff(),
    );
    let total = s.iterations;
    let progress = |it: u64| it as f32 / total as f32;
    let mut windows = BalanceWindows::new(BALANCE_WINDOW);
    if let Some((it, path)) = run.latest_checkpoint(stage) {
        runner.load(&path)?;
        let invalid = |why: String| CheckpointError::Invalid { path: path.clone(), why };
        match read_env_state::<PpoEnvState<E::Snapshot>>(&path)? {
            Some(saved) => {
                env.restore(saved.envs).map_err(invalid)?;
                runner.restore_rollout_state(saved.rollout).map_err(invalid)?;
                windows = saved.windows;
                ctx.say(&format!("{}: resumed from {}", stage.name(), path.display()));
            }
            None => {
                env = make_env(stage_seed(seed, stage, it), progress(it))?;
                runner.reset_episodes();
                ctx.say(&format!("{}: resumed from {} (no env state: the envs restart)", stage.name(), path.display()));
            }
        }
    }
    let (topic, schema) = (format!("/train/{}", stage.name()), metrics::ppo_schema(stage.name(), term_names));
    let start = runner.iteration;
    let batch = (s.envs * s.ppo.steps_per_env) as u64;
    ctx.progress.stage_begin(stage, start, total);
    let started = Instant::now();
    let policy_dt = ctx.cfg.task.policy_dt() as f64;
    while runner.iteration < total {
        let schedule = env.set_progress(progress(runner.iteration));
        if let Some(ceiling) = s.std_ceiling(progress(runner.iteration)) {
            runner.ppo.cap_action_std(ceiling);
        }
        let st = runner.iterate(&mut env);
        let ep = env.take_stats();
        windows.add(&ep.ended);
        let it = runner.iteration;
        let record = metrics::ppo_record(stage.name(), &st, &ep, &windows, term_names, it * batch, policy_dt, schedule);
        ctx.log.log_json(&topic, &schema, &record, now());
        let eta = started.elapsed().as_secs_f64() / (it - start) as f64 * (total - it) as f64;
        let busy = st.rollout_seconds + st.update_seconds;
        let line = format!(
            "{} {it}/{total} · reward/step {:+.3e} · ep len {}{} · falls 3-leg {} [{}] 4-leg {} · <0 {:.0}% · {:.0} steps/s (sim {:.0}% · act {:.0}% · update {:.0}%) · ETA {}",
            stage.name(),
            st.mean_step_reward,
            st.mean_episode_length.map_or("–".into(), |l| format!("{l:.0}")),
            ep.mean_goal_distance().map_or(String::new(), |d| format!(" · foot–goal {d:.2} m")),
            percent(windows.three_leg.fall_rate()),
            windows.by_leg.iter().map(|w| percent(w.fall_rate())).collect::<Vec<_>>().join(" "),
            percent(windows.four_leg.fall_rate()),
            100.0 * ep.negative_sum_share(),
            st.steps_per_second,
            100.0 * (st.rollout_seconds - st.inference_seconds) / busy,
            100.0 * st.inference_seconds / busy,
            100.0 * st.update_seconds / busy,
            format_seconds(eta),
        );
        ctx.log.log_text(&line, false, now());
        ctx.progress.iteration(&IterationReport { stage, iteration: it, total, line, record: &record });
        ctx.log.flush()?;
        if ctx.cfg.log.scene_every > 0 && it.is_multiple_of(ctx.cfg.log.scene_every) {
            scene(ctx, &runner)?;
        }
        let stopping = ctx.opts.stop.load(Ordering::SeqCst);
        if it < total && (it.is_multiple_of(s.save_every) || stopping) {
            let dir = run.checkpoint(stage, it);
            let saved = PpoEnvState { envs: env.snapshot(), rollout: runner.rollout_state(), windows: windows.clone() };
            runner.save_with(&dir, |partial| write_env_state(partial, &saved))?;
            run.keep_env_state_only_in(stage, &dir);
            if stopping {
                return Ok(Some(it));
            }
            ctx.checkpoint_eval(SavedCheckpoint { stage, iteration: it, env_steps: it * batch, dir: &dir, runs_on })?;
        }
    }
    let dir = run.final_checkpoint(stage);
    runner.save(&dir)?;
    ctx.checkpoint_eval(SavedCheckpoint { stage, iteration: total, env_steps: total * batch, dir: &dir, runs_on })?;
    Ok(None)
}

fn adaptation_stage(ctx: &mut Context) -> Result<Option<u64>, TrainError> {
    let stage = Stage::Adaptation;
    let src = source_run(ctx);
    let teacher_dir = src.require_final(Stage::Locomotion).map_err(TrainError::Missing)?;
    let (model, cfg, run) = (ctx.model.clone(), ctx.cfg, ctx.opts.run.clone());
    let a = &cfg.adaptation;
    let make = |seed: u64| -> Result<LocomotionEnv, TrainError> {
        Ok(LocomotionEnv::new(LocomotionTask::new(model.clone(), cfg.task.clone(), a.envs, seed, POOL)?))
    };
    let device = Device::flex().autodiff();
    let mut teacher = Runner::from_checkpoint(&teacher_dir, a.envs, device.clone())?;
    let latent = teacher.ppo.model().encoder.as_ref().map_or(0, |_| cfg.locomotion.ppo.network.latent);
    if latent == 0 {
        return Err(TrainError::Missing(format!(
            "{}: the locomotion policy has no privileged encoder",
            teacher_dir.display()
        )));
    }
    let obs_size = teacher.sizes()[0];
    let mut trainer =
        AdaptationTrainer::new(a.module.clone(), a.envs, obs_size, latent, learner_seed(cfg.seed, stage), device);
    let mut env = make(stage_seed(cfg.seed, stage, 0))?;
    if let Some((it, path)) = run.latest_checkpoint(stage) {
        trainer.load(&path)?;
        let invalid = |why: String| CheckpointError::Invalid { path: path.clone(), why };
        match read_env_state::<AdaptationEnvState<<LocomotionEnv as Resumable>::Snapshot>>(&path)? {
            Some(saved) => {
                env.restore(saved.envs).map_err(invalid)?;
                trainer.restore_histories(saved.history, saved.fresh).map_err(invalid)?;
                ctx.say(&format!("{}: resumed from {}", stage.name(), path.display()));
            }
            None => {
                env = make(stage_seed(cfg.seed, stage, it))?;
                ctx.say(&format!("{}: resumed from {} (no env state: the envs restart)", stage.name(), path.display()));
            }
        }
    }
    let (topic, schema) = ("/train/adaptation", metrics::adaptation_schema());
    let total = a.iterations;
    let start = trainer.iteration;
    let batch = (a.envs * a.steps_per_iteration) as u64;
    ctx.progress.stage_begin(stage, start, total);
    let started = Instant::now();
    while trainer.iteration < total {
        let t = Instant::now();
        let loss = teacher.adapt(&mut env, &mut trainer, a.steps_per_iteration);
        let sps = batch as f64 / t.elapsed().as_secs_f64();
        trainer.iteration += 1;
        let it = trainer.iteration;
        let ep = env.take_stats();
        let record = metrics::adaptation_record(it, loss, &ep, sps, it * batch);
        ctx.log.log_json(topic, &schema, &record, now());
        let eta = started.elapsed().as_secs_f64() / (it - start) as f64 * (total - it) as f64;
        let line = format!(
            "adaptation {it}/{total} · ‖ẑ − z‖² {loss:.5} · falls {} · {sps:.0} steps/s · ETA {}",
            percent(ep.fall_rate()),
            format_seconds(eta)
        );
        ctx.log.log_text(&line, false, now());
        ctx.progress.iteration(&IterationReport { stage, iteration: it, total, line, record: &record });
        ctx.log.flush()?;
        let stopping = ctx.opts.stop.load(Ordering::SeqCst);
        if it < total && (it.is_multiple_of(a.save_every) || stopping) {
            let dir = run.checkpoint(stage, it);
            let (history, fresh) = trainer.histories();
            let saved = AdaptationEnvState { envs: env.snapshot(), history, fresh };
            trainer.save_with(&dir, |partial| write_env_state(partial, &saved))?;
            run.keep_env_state_only_in(stage, &dir);
            if stopping {
                return Ok(Some(it));
            }
        }
    }
    trainer.save(&run.final_checkpoint(stage))?;
    Ok(None)
}
