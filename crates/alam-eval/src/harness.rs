//! What every experiment shares: nominal envs (§3.1.1, §4.1), the policy under test, batched
//! rollouts and the MCAP scene of the first envs.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use alam_log::McapLog;
use alam_ppo::student::Student;
use alam_ppo::{Runner, Transition, VecEnv};
use alam_robot::{NUM_JOINTS, RobotModel};
use alam_task::{LocomotionTask, MANIPULATION_ACTIONS, ManipulationTask, TaskConfig};
use alam_train::envs::{LocomotionEnv, ManipulationEnv};
use alam_train::trained::{TrainedPolicies, load_runner, mean_actions};
use alam_train::{RunDir, Stage};
use nalgebra::Vector3;

use crate::EvalError;
use crate::locomotion::{LocomotionActor, StandStill};

/// The envs of an eval: the run's task with the domain parameters at their nominal values, no
/// observation noise, and every env starting in the default pose at its origin facing +x.
#[derive(Clone)]
pub struct EvalSetup {
    model: Arc<RobotModel>,
    task: TaskConfig,
    threads: Option<usize>,
    env_steps: Arc<AtomicU64>,
    stop: Option<Arc<AtomicBool>>,
}

impl EvalSetup {
    /// Nominal envs of `task` for `model`, stepped on a pool of `threads` workers (None: the caller's rayon pool).
    pub fn nominal(model: Arc<RobotModel>, task: TaskConfig, threads: Option<usize>) -> Self {
        let task = task.nominal();
        Self { model, task, threads, env_steps: Arc::default(), stop: None }
    }

    /// Stops every experiment on this setup at its next policy step once `stop` is raised
    /// (Ctrl-C): the experiment returns [`EvalError::Interrupted`].
    pub fn with_stop(mut self, stop: Arc<AtomicBool>) -> Self {
        self.stop = Some(stop);
        self
    }

    /// Env-steps simulated so far by every experiment on this setup (for progress displays).
    pub fn env_steps(&self) -> Arc<AtomicU64> {
        self.env_steps.clone()
    }

    /// The robot.
    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }

    /// The task settings (nominal).
    pub fn task_config(&self) -> &TaskConfig {
        &self.task
    }

    /// Policy step, s.
    pub fn policy_dt(&self) -> f32 {
        self.task.policy_dt()
    }

    /// Policy steps in `seconds`.
    pub fn steps(&self, seconds: f32) -> usize {
        (seconds / self.policy_dt()).round().max(1.0) as usize
    }

    /// Counts `n` env-steps simulated (for progress displays); Err once the stop flag is up.
    pub(crate) fn count_env_steps(&self, n: u64) -> Result<(), EvalError> {
        self.env_steps.fetch_add(n, Ordering::Relaxed);
        match &self.stop {
            Some(stop) if stop.load(Ordering::Relaxed) => Err(EvalError::Interrupted),
            _ => Ok(()),
        }
    }

    /// `n` locomotion envs (stage 1's task) whose episodes last `seconds`: the time-out ends each
    /// trial; the manipulation leg is handed over every `switch_seconds` ([0, 0]: never).
    pub fn locomotion_task(
        &self,
        n: usize,
        seed: u64,
        seconds: f32,
        switch_seconds: [f32; 2],
    ) -> Result<LocomotionTask, EvalError> {
        let mut cfg = self.task.clone();
        cfg.sim.episode_seconds = seconds;
        cfg.scripted_leg.switch_seconds = switch_seconds;
        LocomotionTask::new(self.model.clone(), cfg, n, seed, self.threads).map_err(|e| EvalError::Setup(e.to_string()))
    }

    /// `n` envs whose episodes outlast `seconds`, so no time-out restarts a trial.
    pub fn task(&self, n: usize, seed: u64, seconds: f32) -> Result<ManipulationTask, EvalError> {
        let mut cfg = self.task.clone();
        cfg.sim.episode_seconds = seconds + 2.0 * cfg.policy_dt();
        ManipulationTask::new(self.model.clone(), cfg, n, seed, self.threads)
            .map_err(|e| EvalError::Setup(e.to_string()))
    }
}

/// One policy driving a batch of envs.
pub trait Agent {
    /// The envs.
    fn task(&self) -> &ManipulationTask;
    /// The envs, to move goals or force the base command.
    fn task_mut(&mut self) -> &mut ManipulationTask;
    /// One policy step of every env; `ended[i]`: env i's episode ended (a fall or a fault)
    /// and it restarted.
    fn step(&mut self, ended: &mut [bool]);
}

/// A policy under test: it takes over a batch of envs.
pub trait Policy {
    /// What results.json calls it.
    fn name(&self) -> String;
    /// An agent driving `task`'s envs.
    fn attach(&self, task: ManipulationTask) -> Result<Box<dyn Agent>, EvalError>;
    /// Its locomotion policy alone, for a batch of `envs` locomotion envs (stage 1's eval).
    fn locomotion(&self, envs: usize) -> Result<Box<dyn LocomotionActor>, EvalError>;
}

/// A trained run's policies: the manipulation & base-command policy's mean actions on top of
/// the locomotion policy running on ẑ (no privileged inputs).
pub struct TrainedPolicy {
    run: RunDir,
    /// The locomotion, adaptation and manipulation checkpoints to run instead of the run's
    /// final ones (a stage-3 checkpoint during training).
    checkpoints: Option<[PathBuf; 3]>,
}

impl TrainedPolicy {
    /// The policies of the run in `run`, checked now so a bad run fails early: every stage
    /// where `manipulation` is set, else the locomotion stage (the adaptation module too
    /// where it is trained).
    pub fn new(run: &Path, manipulation: bool) -> Result<Self, EvalError> {
        let dir = RunDir::new(run.to_path_buf());
        if !dir.exists() {
            return Err(EvalError::Setup(format!("--run {}: not a run folder (no config.toml)", run.display())));
        }
        let policy = Self { run: dir, checkpoints: None };
        if manipulation {
            TrainedPolicies::load(&policy.run, 1)
                .map_err(|e| EvalError::Setup(format!("--run {}: {e}", run.display())))?;
        } else {
            policy.locomotion(1)?;
        }
        Ok(policy)
    }

    /// The manipulation checkpoint `manipulation` of `run` on the locomotion policy and
    /// adaptation module of `locomotion` and `adaptation`, not checked until attached.
    pub fn at_checkpoints(run: &Path, locomotion: &Path, adaptation: &Path, manipulation: &Path) -> Self {
        let checkpoints = Some([locomotion.to_path_buf(), adaptation.to_path_buf(), manipulation.to_path_buf()]);
        Self { run: RunDir::new(run.to_path_buf()), checkpoints }
    }

    /// The run's task settings as deployed (its `deploy` section in force).
    pub fn task_config(&self) -> Result<TaskConfig, EvalError> {
        let cfg = self.run.config().map_err(|e| EvalError::Setup(e.to_string()))?;
        Ok(cfg.deployed_task())
    }

    /// The run folder.
    pub fn path(&self) -> &Path {
        &self.run.path
    }
}

struct TrainedAgent {
    env: ManipulationEnv,
    manipulation: Runner,
    obs: Vec<f32>,
    actions: Vec<f32>,
    transition: Transition,
}

impl Policy for TrainedPolicy {
    fn name(&self) -> String {
        match &self.checkpoints {
            None => format!("run {}", self.run.path.display()),
            Some([.., m]) => format!("run {} at {}", self.run.path.display(), m.display()),
        }
    }

    fn attach(&self, task: ManipulationTask) -> Result<Box<dyn Agent>, EvalError> {
        let n = task.num_envs();
        let setup = |e: String| EvalError::Setup(e);
        let (locomotion, manipulation) = match &self.checkpoints {
            None => {
                let TrainedPolicies { locomotion, manipulation, .. } =
                    TrainedPolicies::load(&self.run, n).map_err(|e| setup(e.to_string()))?;
                (locomotion, manipulation)
            }
            Some([l, a, m]) => (
                Student::from_checkpoints(l, a, n).map_err(|e| setup(e.to_string()))?,
                load_runner(m, n).map_err(|e| setup(e.to_string()))?,
            ),
        };
        let env = ManipulationEnv::new(task, locomotion);
        Ok(Box::new(TrainedAgent {
            obs: vec![0.0; n * env.obs_size()],
            actions: vec![0.0; n * MANIPULATION_ACTIONS],
            transition: Transition::new(n),
            env,
            manipulation,
        }))
    }

    fn locomotion(&self, envs: usize) -> Result<Box<dyn LocomotionActor>, EvalError> {
        let setup = |e: String| EvalError::Setup(format!("--run {}: {e}", self.run.path.display()));
        let (loco, adapt) = match &self.checkpoints {
            Some([l, a, _]) => (l.clone(), Some(a.clone())),
            None => (
                self.run.require_final(Stage::Locomotion).map_err(setup)?,
                self.run.stage_finished(Stage::Adaptation).then(|| self.run.final_checkpoint(Stage::Adaptation)),
            ),
        };
        if let Some(adapt) = adapt {
            let student = Student::from_checkpoints(&loco, &adapt, envs).map_err(|e| setup(e.to_string()))?;
            let obs_size = student.obs_size();
            Ok(Box::new(StudentActor {
                student,
                obs: vec![0.0; envs * obs_size],
                privileged: Vec::new(),
                mask: vec![0.0; envs * NUM_JOINTS],
            }))
        } else {
            let runner = load_runner(&loco, envs).map_err(|e| setup(e.to_string()))?;
            Ok(Box::new(TeacherActor { runner }))
        }
    }
}

/// The deployed locomotion policy: the student on ẑ from its observation history.
struct StudentActor {
    student: Student,
    obs: Vec<f32>,
    /// The task writes them; the student never reads them.
    privileged: Vec<f32>,
    mask: Vec<f32>,
}

impl LocomotionActor for StudentActor {
    fn name(&self) -> String {
        "student: locomotion policy on the adaptation module's ẑ".into()
    }
    fn act(&mut self, env: &mut LocomotionEnv, fresh: &[bool], actions: &mut [f32]) {
        // Sized on first use: the privileged layout depends on the run's task config.
        self.privileged.resize(env.num_envs() * env.privileged_size(), 0.0);
        env.observe(&mut self.obs, &mut self.privileged);
        env.action_mask(&mut self.mask);
        self.student.act(&self.obs, fresh, &self.mask, actions);
    }
}

/// The teacher: the locomotion policy on its privileged encoder's z (a run without stage 2 yet).
struct TeacherActor {
    runner: Runner,
}

impl LocomotionActor for TeacherActor {
    fn name(&self) -> String {
        "teacher: locomotion policy on privileged observations (no adaptation module yet)".into()
    }
    fn act(&mut self, env: &mut LocomotionEnv, _: &[bool], actions: &mut [f32]) {
        self.runner.act_deterministic(env, actions);
    }
}

impl Agent for TrainedAgent {
    fn task(&self) -> &ManipulationTask {
        &self.env.task
    }
    fn task_mut(&mut self) -> &mut ManipulationTask {
        &mut self.env.task
    }
    fn step(&mut self, ended: &mut [bool]) {
        self.env.observe(&mut self.obs, &mut []);
        mean_actions(&self.manipulation, &self.obs, &mut self.actions);
        self.env.step(&self.actions, &mut self.transition);
        ended.copy_from_slice(&self.transition.done);
    }
}

/// A reference policy that stands on the default pose and holds the manipulation foot where
/// it was when the leg took the role (a_man drives its joints back there, a_cmd = 0); the
/// eval's own tests measure it against distances known in advance.
pub struct HoldStill;

struct HoldStillAgent {
    task: ManipulationTask,
    hold: Vec<Option<(usize, [f32; 3])>>,
    a_mc: Vec<f32>,
    loco_obs: Vec<f32>,
    a_loc: Vec<f32>,
}

impl Policy for HoldStill {
    fn name(&self) -> String {
        "hold-still".into()
    }

    fn attach(&self, task: ManipulationTask) -> Result<Box<dyn Agent>, EvalError> {
        let n = task.num_envs();
        Ok(Box::new(HoldStillAgent {
            hold: vec![None; n],
            a_mc: vec![0.0; n * MANIPULATION_ACTIONS],
            loco_obs: vec![0.0; n * alam_task::ObsLayout::locomotion().size()],
            a_loc: vec![0.0; n * NUM_JOINTS],
            task,
        }))
    }

    fn locomotion(&self, _: usize) -> Result<Box<dyn LocomotionActor>, EvalError> {
        Ok(Box::new(StandStill))
    }
}

impl Agent for HoldStillAgent {
    fn task(&self) -> &ManipulationTask {
        &self.task
    }
    fn task_mut(&mut self) -> &mut ManipulationTask {
        &mut self.task
    }
    fn step(&mut self, ended: &mut [bool]) {
        let alpha = self.task.config().action_scale;
        for i in 0..self.task.num_envs() {
            let leg = self.task.manipulation_leg(i);
            let q = &self.task.sim().state(i).q[3 * leg..3 * leg + 3];
            let hold = match self.hold[i] {
                Some((l, h)) if l == leg => h,
                _ => {
                    let h = [q[0], q[1], q[2]];
                    self.hold[i] = Some((leg, h));
                    h
                }
            };
            for k in 0..3 {
                self.a_mc[i * MANIPULATION_ACTIONS + k] = (hold[k] - q[k]) / alpha;
            }
        }
        self.task.command(&self.a_mc, &mut self.loco_obs);
        let out = self.task.step(&self.a_loc);
        ended.copy_from_slice(&out.done);
        for (h, &e) in self.hold.iter_mut().zip(ended.iter()) {
            if e {
                *h = None;
            }
        }
    }
}

/// The manipulation foot's position and its distance to the goal of env `i` (world frame).
pub fn foot_and_distance(task: &ManipulationTask, i: usize) -> (Vector3<f32>, f32) {
    let foot = task.sim().state(i).foot_pos_world[task.manipulation_leg(i)];
    (foot, (foot - task.goal_world(i)).norm())
}

/// The MCAP of one experiment: the first envs of its first batch as a 3-D scene with their
/// goals, and each trial's result as JSON.
pub struct Scene {
    log: McapLog,
    names: Vec<String>,
    envs: usize,
    path: PathBuf,
}

impl Scene {
    /// Creates `path` drawing up to `envs` envs, their origins `spacing` m apart.
    pub fn create(path: &Path, model: &RobotModel, envs: usize, spacing: f32) -> Result<Self, EvalError> {
        let log = McapLog::create(path).map_err(|e| EvalError::Write(path.to_path_buf(), e.to_string()))?;
        log.log_env_origins(envs, spacing, 0.0);
        log.log_robot(model, envs, 0.0);
        Ok(Self { log, names: alam_log::body_names(model), envs, path: path.to_path_buf() })
    }

    fn draw(&self, task: &ManipulationTask, t: f64) {
        for i in 0..self.envs.min(task.num_envs()) {
            self.log.log_poses(i, &self.names, &task.sim().body_poses(i), t);
            self.log.log_goal(i, task.goal_world(i), t);
        }
    }

    /// Logs one trial's result on `/eval/<experiment>`.
    pub fn log_trial(&mut self, experiment: &str, value: &serde_json::Value, t: f64) {
        let schema = serde_json::json!({ "title": format!("alam.eval.{experiment}"), "type": "object" });
        self.log.log_json(&format!("/eval/{experiment}"), &schema, value, t);
    }

    /// Closes the file.
    pub fn finish(self) -> Result<PathBuf, EvalError> {
        let path = self.path;
        self.log.finish().map_err(|e| EvalError::Write(path, e.to_string()))
    }
}

/// An experiment's per-trial bookkeeping, driven by [`run_batches`].
pub trait Trials {
    /// Prepares a fresh batch (goals, forced commands); its env i is trial `first + i`.
    fn begin(&mut self, first: usize, agent: &mut dyn Agent);
    /// After policy step `step` (0-based) of the batch: `ended[i]` says env i's episode just
    /// ended. Returns whether every trial of the batch is finished.
    fn after_step(&mut self, first: usize, step: usize, agent: &mut dyn Agent, ended: &[bool]) -> bool;
}

/// Rolls `trials` trials out for `seconds` at most, in batches of at most `batch` envs seeded
/// from `seed`; only the first batch is drawn in `scene`.
#[allow(clippy::too_many_arguments)]
pub fn run_batches(
    setup: &EvalSetup,
    policy: &dyn Policy,
    trials: usize,
    batch: usize,
    seed: u64,
    seconds: f32,
    mut scene: Option<&mut Scene>,
    experiment: &mut dyn Trials,
) -> Result<(), EvalError> {
    let steps = setup.steps(seconds);
    let dt = setup.policy_dt() as f64;
    let mut first = 0;
    while first < trials {
        let n = batch.min(trials - first);
        let task = setup.task(n, seed.wrapping_add(first as u64), seconds)?;
        let mut agent = policy.attach(task)?;
        experiment.begin(first, agent.as_mut());
        let mut ended = vec![false; n];
        let draw = if first == 0 { scene.as_deref_mut() } else { None };
        if let Some(s) = &draw {
            s.draw(agent.task(), 0.0);
        }
        for step in 0..steps {
            agent.step(&mut ended);
            setup.count_env_steps(n as u64)?;
            if let Some(s) = &draw {
                s.draw(agent.task(), (step + 1) as f64 * dt);
            }
            if experiment.after_step(first, step, agent.as_mut(), &ended) {
                break;
            }
        }
        first += n;
    }
    Ok(())
}
