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
use alam_ppo::checkpoint::write_json;
use alam_ppo::student::Student;
use alam_ppo::{CheckpointError, RolloutState, Runner, Transition, VecEnv};
use alam_robot::RobotModel;
use alam_task::curriculum::Schedule;
use alam_task::{LocomotionTask, ManipulationTask, TaskError};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::config::{AdaptationStageConfig, PpoStageConfig, TrainConfig};
use crate::envs::{BalanceWindows, EpisodeStats, LocomotionEnv, ManipulationEnv, Resumable};
use crate::metrics;
use crate::run::{CHECKPOINT_EVAL, KeepBestRule, RunDir, Stage, read_env_state, validation_summary, write_env_state};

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
    /// The run folder cannot do what was asked of it (`keep_best_again`).
    #[error("{0}")]
    Refused(String),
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

    /// Logs what [`Progress::checkpoint`] makes of a checkpoint just saved, and writes it into
    /// the checkpoint folder as its [`CHECKPOINT_EVAL`] (what `keep_best` chooses by).
    fn checkpoint_eval(&mut self, saved: SavedCheckpoint) -> Result<(), TrainError> {
        let Some(Value::Object(mut record)) = self.progress.checkpoint(&saved) else { return Ok(()) };
        record.insert("iteration".into(), saved.iteration.into());
        record.insert("env_steps".into(), saved.env_steps.into());
        let record = Value::Object(record);
        write_json(&saved.dir.join(CHECKPOINT_EVAL), &record)?;
        let topic = format!("/train/{}/checkpoint_eval", saved.stage.name());
        self.log.log_json(&topic, &metrics::checkpoint_eval_schema(saved.stage.name()), &record, now());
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
            finish_killed_keep_best(&mut ctx, stage)?;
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
        let task = LocomotionTask::for_training(model.clone(), cfg.task.clone(), s.envs, seed, POOL, progress)?;
        Ok(LocomotionEnv::new(task))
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

/// What one stage's loop drives: a learner, its envs and what it logs.
trait StageLoop {
    /// Iterations done.
    fn iteration(&self) -> u64;
    /// Loads the checkpoint at `path` (after `iteration`); false: it holds no env state and
    /// the envs restart.
    fn resume(&mut self, path: &Path, iteration: u64) -> Result<bool, TrainError>;
    /// One iteration: its log record and summary line (the loop adds the ETA).
    fn iterate(&mut self) -> (Value, String);
    /// After an iteration is logged (scenes).
    fn logged(&self, _ctx: &Context, _iteration: u64) -> Result<(), TrainError> {
        Ok(())
    }
    /// Writes a periodic checkpoint with the envs' state into `dir`.
    fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError>;
    /// Writes the stage's result into `dir`.
    fn save_final(&self, dir: &Path) -> Result<(), TrainError>;
    /// After a checkpoint (not the one of a stop) is written (checkpoint evals).
    fn saved(&self, _ctx: &mut Context, _iteration: u64, _dir: &Path) -> Result<(), TrainError> {
        Ok(())
    }
    /// After the final checkpoint and its eval are written.
    fn finished(&self, _ctx: &mut Context, _run: &RunDir) -> Result<(), TrainError> {
        Ok(())
    }
}

/// A stage: resume from its newest checkpoint, iterate, log, checkpoint (with the envs' state
/// every `save_every` iterations), stop on request. Returns the iteration it stopped at, if
/// stopped early.
fn run_stage(
    ctx: &mut Context,
    stage: Stage,
    total: u64,
    save_every: u64,
    schema: &Value,
    l: &mut impl StageLoop,
) -> Result<Option<u64>, TrainError> {
    let run = ctx.opts.run.clone();
    if let Some((it, path)) = run.latest_checkpoint(stage) {
        let restart = if l.resume(&path, it)? { "" } else { " (no env state: the envs restart)" };
        ctx.say(&format!("{}: resumed from {}{restart}", stage.name(), path.display()));
    }
    let topic = format!("/train/{}", stage.name());
    let start = l.iteration();
    ctx.progress.stage_begin(stage, start, total);
    let started = Instant::now();
    while l.iteration() < total {
        let (record, summary) = l.iterate();
        let it = l.iteration();
        ctx.log.log_json(&topic, schema, &record, now());
        let eta = started.elapsed().as_secs_f64() / (it - start) as f64 * (total - it) as f64;
        let line = format!("{summary} · ETA {}", format_seconds(eta));
        ctx.log.log_text(&line, false, now());
        ctx.progress.iteration(&IterationReport { stage, iteration: it, total, line, record: &record });
        ctx.log.flush()?;
        l.logged(ctx, it)?;
        let stopping = ctx.opts.stop.load(Ordering::SeqCst);
        if it < total && (it.is_multiple_of(save_every) || stopping) {
            let dir = run.checkpoint(stage, it);
            l.save_checkpoint(&dir)?;
            run.keep_env_state_only_in(stage, &dir);
            if stopping {
                return Ok(Some(it));
            }
            l.saved(ctx, it, &dir)?;
        }
    }
    let dir = run.final_checkpoint(stage);
    l.save_final(&dir)?;
    l.saved(ctx, total, &dir)?;
    l.finished(ctx, &run)?;
    Ok(None)
}

/// A PPO stage's loop (stages 1 and 3).
struct PpoLoop<'a, E, M, S> {
    stage: Stage,
    s: &'a PpoStageConfig,
    env: E,
    runner: Runner,
    windows: BalanceWindows,
    // Builds the envs for a seed, their first episodes under the curriculum at a progress.
    // Called once; again only to resume from a checkpoint without env state.
    make_env: M,
    term_names: &'a [&'a str],
    scene: S,
    // Stage 3: the locomotion and adaptation checkpoints it runs on (for checkpoint evals).
    runs_on: Option<(&'a Path, &'a Path)>,
    seed: u64,
    policy_dt: f64,
}

impl<E, M, S> PpoLoop<'_, E, M, S> {
    fn progress(&self, iteration: u64) -> f32 {
        iteration as f32 / self.s.iterations as f32
    }

    fn batch(&self) -> u64 {
        self.s.batch()
    }
}

impl<E, M, S> StageLoop for PpoLoop<'_, E, M, S>
where
    E: VecEnv + Stats + Resumable,
    M: Fn(u64, f32) -> Result<E, TrainError>,
    S: Fn(&Context, &Runner) -> Result<(), TrainError>,
{
    fn iteration(&self) -> u64 {
        self.runner.iteration
    }

    fn resume(&mut self, path: &Path, it: u64) -> Result<bool, TrainError> {
        self.runner.load(path)?;
        let invalid = |why: String| CheckpointError::Invalid { path: path.to_path_buf(), why };
        match read_env_state::<PpoEnvState<E::Snapshot>>(path)? {
            Some(saved) => {
                self.env.restore(saved.envs).map_err(invalid)?;
                self.runner.restore_rollout_state(saved.rollout).map_err(invalid)?;
                self.windows = saved.windows;
                Ok(true)
            }
            None => {
                self.env = (self.make_env)(stage_seed(self.seed, self.stage, it), self.progress(it))?;
                self.runner.reset_episodes();
                Ok(false)
            }
        }
    }

    fn iterate(&mut self) -> (Value, String) {
        let progress = self.progress(self.runner.iteration);
        let schedule = self.env.set_progress(progress);
        if let Some(ceiling) = self.s.std_ceiling(progress) {
            self.runner.ppo.cap_action_std(ceiling);
        }
        let st = self.runner.iterate(&mut self.env);
        let ep = self.env.take_stats();
        self.windows.add(&ep.ended);
        let (it, total, windows) = (self.runner.iteration, self.s.total_iterations(), &self.windows);
        let name = self.stage.name();
        let env_steps = it * self.batch();
        let record = metrics::ppo_record(name, &st, &ep, windows, self.term_names, env_steps, self.policy_dt, schedule);
        let busy = st.rollout_seconds + st.update_seconds;
        let line = format!(
            "{name} {it}/{total} · reward/step {:+.3e} · ep len {}{} · falls 3-leg {} [{}] 4-leg {} · <0 {:.0}% · {:.0} steps/s (sim {:.0}% · act {:.0}% · update {:.0}%)",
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
        );
        (record, line)
    }

    fn logged(&self, ctx: &Context, it: u64) -> Result<(), TrainError> {
        let every = ctx.cfg.log.scene_every;
        if every > 0 && it.is_multiple_of(every) { (self.scene)(ctx, &self.runner) } else { Ok(()) }
    }

    fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let saved = PpoEnvState {
            envs: self.env.snapshot(),
            rollout: self.runner.rollout_state(),
            windows: self.windows.clone(),
        };
        Ok(self.runner.save_with(dir, |partial| write_env_state(partial, &saved))?)
    }

    fn save_final(&self, dir: &Path) -> Result<(), TrainError> {
        Ok(self.runner.save(dir)?)
    }

    fn saved(&self, ctx: &mut Context, iteration: u64, dir: &Path) -> Result<(), TrainError> {
        let (stage, runs_on, env_steps) = (self.stage, self.runs_on, iteration * self.batch());
        ctx.checkpoint_eval(SavedCheckpoint { stage, iteration, env_steps, dir, runs_on })
    }

    fn finished(&self, ctx: &mut Context, run: &RunDir) -> Result<(), TrainError> {
        if self.s.keep_best { keep_best(ctx, self.stage, run) } else { Ok(()) }
    }
}

/// `keep_best`: the checkpoint with the best eval becomes `final`. Idempotent: a final that
/// already is the best checkpoint's copy stays, so a run killed before or during the promotion
/// finishes it when resumed ([`finish_killed_keep_best`]).
fn keep_best(ctx: &mut Context, stage: Stage, run: &RunDir) -> Result<(), TrainError> {
    promote_best(stage, run, &mut |text| ctx.say(text))
}

/// [`keep_best`]'s choice and promotion, saying what it chose through `say`.
fn promote_best(stage: Stage, run: &RunDir, say: &mut dyn FnMut(&str)) -> Result<(), TrainError> {
    let name = stage.name();
    let Some((best, record)) = run.best_checkpoint(stage, &KEEP_BEST) else {
        say(&format!("{name}: keep_best: no checkpoint eval was written; final is the last iteration"));
        return Ok(());
    };
    let shuttle = validation_summary(&record);
    let what = format!(
        "iteration {} (tracking eval: mean {:.2} cm, {} of {} goals ending in a fall{shuttle})",
        record["iteration"],
        100.0 * record["mean_error_m"].as_f64().unwrap_or(f64::NAN),
        record["falls"],
        record["goals"]
    );
    let (fin, last) = (run.final_checkpoint(stage), run.last_checkpoint(stage));
    let final_is_best = RunDir::checkpoint_eval(&fin).is_some_and(|r| r["iteration"] == record["iteration"]);
    if !final_is_best {
        run.promote_to_final(stage, &best)?;
    }
    if last.is_dir() {
        say(&format!("{name}: keep_best: final is {what}; the last iteration is in {}", last.display()));
    } else {
        say(&format!("{name}: keep_best: the last iteration is the best checkpoint, {what}"));
    }
    Ok(())
}

/// `keep_best` again on a finished stage 3, with fresh checkpoint evals: for a run whose
/// `[deploy]` section changed after it trained (the checkpoint evals run the task as deployed).
/// `evaluate` makes each checkpoint's record as [`Progress::checkpoint`] does in training; once
/// every checkpoint has one (a failed eval changes nothing), they replace the checkpoints'
/// [`CHECKPOINT_EVAL`] (train.mcap keeps the records training logged), a final promoted earlier
/// goes back to being the last iteration, and the best checkpoint becomes `final`.
pub fn keep_best_again(
    run: &RunDir,
    evaluate: &mut dyn FnMut(&SavedCheckpoint) -> Option<Value>,
    say: &mut dyn FnMut(&str),
) -> Result<(), TrainError> {
    let stage = Stage::Manipulation;
    let cfg = run.config().map_err(|e| TrainError::Refused(e.to_string()))?;
    if !cfg.manipulation.keep_best {
        return Err(TrainError::Refused(format!(
            "{}: manipulation.keep_best is false, so final is the last iteration and there is nothing to choose",
            run.config_path().display()
        )));
    }
    let (loco, adapt) = (run.require_final(Stage::Locomotion), run.require_final(Stage::Adaptation));
    let (loco, adapt) = (loco.map_err(TrainError::Missing)?, adapt.map_err(TrainError::Missing)?);
    let fin = run.require_final(stage).map_err(TrainError::Missing)?;
    // The last iteration is in last/ where an earlier choice promoted another checkpoint.
    let last = Some(run.last_checkpoint(stage)).filter(|l| l.is_dir()).unwrap_or(fin);
    let s = &cfg.manipulation;
    let mut checkpoints = run.periodic_checkpoints(stage);
    checkpoints.push((s.total_iterations(), last));
    let mut records = Vec::with_capacity(checkpoints.len());
    for (iteration, dir) in &checkpoints {
        let runs_on = Some((loco.as_path(), adapt.as_path()));
        let saved = SavedCheckpoint { stage, iteration: *iteration, env_steps: iteration * s.batch(), dir, runs_on };
        let Some(Value::Object(mut record)) = evaluate(&saved) else {
            return Err(TrainError::Refused(format!("{}: its checkpoint eval failed", dir.display())));
        };
        record.insert("iteration".into(), saved.iteration.into());
        record.insert("env_steps".into(), saved.env_steps.into());
        records.push(Value::Object(record));
    }
    for ((_, dir), record) in checkpoints.iter().zip(&records) {
        write_json(&dir.join(CHECKPOINT_EVAL), record)?;
    }
    run.unpromote_final(stage)?;
    promote_best(stage, run, say)
}

/// Stage 3 found finished on resume: where `keep_best` is on (stage 3's only) and the run was
/// killed after the final checkpoint was written but before the choice (the final's eval, the
/// promotion), does what is left of them.
fn finish_killed_keep_best(ctx: &mut Context, stage: Stage) -> Result<(), TrainError> {
    let s = &ctx.cfg.manipulation;
    if stage != Stage::Manipulation || !s.keep_best {
        return Ok(());
    }
    let (run, src) = (ctx.opts.run.clone(), source_run(ctx));
    let fin = run.final_checkpoint(stage);
    if !fin.join(CHECKPOINT_EVAL).is_file() && !run.last_checkpoint(stage).is_dir() {
        let (iteration, batch) = (s.total_iterations(), s.batch());
        let loco = src.require_final(Stage::Locomotion).map_err(TrainError::Missing)?;
        let adapt = src.require_final(Stage::Adaptation).map_err(TrainError::Missing)?;
        let (dir, runs_on) = (fin.as_path(), Some((loco.as_path(), adapt.as_path())));
        ctx.checkpoint_eval(SavedCheckpoint { stage, iteration, env_steps: iteration * batch, dir, runs_on })?;
    }
    keep_best(ctx, stage, &run)
}

/// `keep_best`'s bounds, issue 18's targets: at most 2 % of the tracking eval's goals ending in
/// a fall; ranked by the validation trials where the tracking eval's mean error is at most 3 cm;
/// a validation stand trial passes with the foot within 3 cm of its moving goal.
const KEEP_BEST: KeepBestRule =
    KeepBestRule { max_fall_share: 0.02, max_error_m: 0.03, stand_max_goal_distance_m: 0.03 };

/// A PPO stage (see [`run_stage`]).
fn ppo_stage<E: VecEnv + Stats + Resumable>(
    ctx: &mut Context,
    stage: Stage,
    s: &PpoStageConfig,
    make_env: impl Fn(u64, f32) -> Result<E, TrainError>,
    term_names: &[&str],
    scene: impl Fn(&Context, &Runner) -> Result<(), TrainError>,
    runs_on: Option<(&Path, &Path)>,
) -> Result<Option<u64>, TrainError> {
    let seed = ctx.cfg.seed;
    let env = make_env(stage_seed(seed, stage, 0), 0.0)?;
    let runner = Runner::new(
        &env,
        s.ppo.clone(),
        s.normalize_observations,
        learner_seed(seed, stage),
        Device::flex().autodiff(),
    );
    let policy_dt = ctx.cfg.task.policy_dt() as f64;
    let windows = BalanceWindows::new(BALANCE_WINDOW);
    let mut l = PpoLoop { stage, s, env, runner, windows, make_env, term_names, scene, runs_on, seed, policy_dt };
    let schema = metrics::ppo_schema(stage.name(), term_names);
    run_stage(ctx, stage, s.total_iterations(), s.save_every, &schema, &mut l)
}

/// Stage 2's loop: the adaptation module φ regressing the frozen teacher's latent.
struct AdaptationLoop<'a, M> {
    a: &'a AdaptationStageConfig,
    teacher: Runner,
    trainer: AdaptationTrainer,
    env: LocomotionEnv,
    // Builds the envs for a seed (again only to resume from a checkpoint without env state).
    make_env: M,
    seed: u64,
}

impl<M: Fn(u64) -> Result<LocomotionEnv, TrainError>> StageLoop for AdaptationLoop<'_, M> {
    fn iteration(&self) -> u64 {
        self.trainer.iteration
    }

    fn resume(&mut self, path: &Path, it: u64) -> Result<bool, TrainError> {
        self.trainer.load(path)?;
        let invalid = |why: String| CheckpointError::Invalid { path: path.to_path_buf(), why };
        match read_env_state::<AdaptationEnvState<<LocomotionEnv as Resumable>::Snapshot>>(path)? {
            Some(saved) => {
                self.env.restore(saved.envs).map_err(invalid)?;
                self.trainer.restore_histories(saved.history, saved.fresh).map_err(invalid)?;
                Ok(true)
            }
            None => {
                self.env = (self.make_env)(stage_seed(self.seed, Stage::Adaptation, it))?;
                Ok(false)
            }
        }
    }

    fn iterate(&mut self) -> (Value, String) {
        let a = self.a;
        let batch = (a.envs * a.steps_per_iteration) as u64;
        let t = Instant::now();
        let loss = self.teacher.adapt(&mut self.env, &mut self.trainer, a.steps_per_iteration);
        let sps = batch as f64 / t.elapsed().as_secs_f64();
        self.trainer.iteration += 1;
        let it = self.trainer.iteration;
        let ep = self.env.take_stats();
        let record = metrics::adaptation_record(it, loss, &ep, sps, it * batch);
        let total = a.iterations;
        let line = format!(
            "adaptation {it}/{total} · ‖ẑ − z‖² {loss:.5} · falls {} · {sps:.0} steps/s",
            percent(ep.fall_rate())
        );
        (record, line)
    }

    fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let (history, fresh) = self.trainer.histories();
        let saved = AdaptationEnvState { envs: self.env.snapshot(), history, fresh };
        Ok(self.trainer.save_with(dir, |partial| write_env_state(partial, &saved))?)
    }

    fn save_final(&self, dir: &Path) -> Result<(), TrainError> {
        Ok(self.trainer.save(dir)?)
    }
}

fn adaptation_stage(ctx: &mut Context) -> Result<Option<u64>, TrainError> {
    let stage = Stage::Adaptation;
    let src = source_run(ctx);
    let teacher_dir = src.require_final(Stage::Locomotion).map_err(TrainError::Missing)?;
    let (model, cfg) = (ctx.model.clone(), ctx.cfg);
    let a = &cfg.adaptation;
    let make_env = |seed: u64| -> Result<LocomotionEnv, TrainError> {
        Ok(LocomotionEnv::new(LocomotionTask::new(model.clone(), cfg.task.clone(), a.envs, seed, POOL)?))
    };
    let device = Device::flex().autodiff();
    let teacher = Runner::from_checkpoint(&teacher_dir, a.envs, device.clone())?;
    let latent = teacher.ppo.model().encoder.as_ref().map_or(0, |_| cfg.locomotion.ppo.network.latent);
    if latent == 0 {
        return Err(TrainError::Missing(format!(
            "{}: the locomotion policy has no privileged encoder",
            teacher_dir.display()
        )));
    }
    let obs_size = teacher.sizes()[0];
    let trainer =
        AdaptationTrainer::new(a.module.clone(), a.envs, obs_size, latent, learner_seed(cfg.seed, stage), device);
    let env = make_env(stage_seed(cfg.seed, stage, 0))?;
    let mut l = AdaptationLoop { a, teacher, trainer, env, make_env, seed: cfg.seed };
    run_stage(ctx, stage, a.iterations, a.save_every, &metrics::adaptation_schema(), &mut l)
}
