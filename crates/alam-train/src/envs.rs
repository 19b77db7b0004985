//! The two tasks as the learner's [`VecEnv`]s, with the per-iteration statistics the logs
//! report (reward terms, falls, time-outs).

use alam_ppo::adaptation::ObsHistory;
use alam_ppo::student::Student;
use alam_ppo::symmetry::{SignedPermutation, Symmetry};
use alam_ppo::{Transition, VecEnv};
use alam_robot::{NUM_JOINTS, NUM_LEGS};
use alam_task::{
    LocomotionSnapshot, LocomotionTask, MANIPULATION_ACTIONS, ManipulationSnapshot, ManipulationTask, Mirror,
    ObsLayout, StepOutput,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Envs whose whole state goes into training checkpoints, so that training goes on from one
/// exactly, without rebuilding (and so re-synchronising) the envs.
pub trait Resumable {
    /// What is saved.
    type Snapshot: Serialize + DeserializeOwned;
    /// A copy of the envs' state.
    fn snapshot(&self) -> Self::Snapshot;
    /// Puts the envs back in a saved state (from envs built alike).
    fn restore(&mut self, snapshot: Self::Snapshot) -> Result<(), String>;
}

/// Sums over the steps since the last [`EpisodeStats::take`].
#[derive(Clone, Debug, Default)]
pub struct EpisodeStats {
    /// Per reward term, the sum of its weighted value over envs and steps.
    pub term_sums: Vec<f64>,
    /// Env steps.
    pub steps: u64,
    /// Episodes ended by a fall.
    pub falls: u64,
    /// Episodes ended by the time limit (or an env fault).
    pub timeouts: u64,
    /// Steps whose plain sum of weighted terms was negative (what a clip at zero removes).
    pub negative_sum_steps: u64,
    /// Every episode that ended, in order.
    pub ended: Vec<EndedEpisode>,
    /// Sum over env steps with a goal of the foot's distance to it, m, and their count.
    pub goal_distance: (f64, u64),
}

/// One ended episode, for the balance logs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EndedEpisode {
    /// Its manipulation leg (None: it walked on all four legs).
    pub leg: Option<usize>,
    /// It ended in a fall.
    pub fell: bool,
    /// Its length, policy steps.
    pub steps: u32,
}

impl EndedEpisode {
    /// It walked on all four legs.
    pub fn four_leg(&self) -> bool {
        self.leg.is_none()
    }
}

impl EpisodeStats {
    fn add(&mut self, out: &StepOutput) {
        let n = out.reward.len();
        let k = self.term_sums.len();
        if k > 0 {
            for row in out.terms.chunks(k) {
                for (s, v) in self.term_sums.iter_mut().zip(row) {
                    *s += *v as f64;
                }
            }
        }
        self.steps += n as u64;
        self.falls += out.fell.iter().filter(|&&f| f).count() as u64;
        self.timeouts += out.timeout.iter().filter(|&&t| t).count() as u64;
        self.negative_sum_steps += out.negative_sum.iter().filter(|&&c| c).count() as u64;
        for d in out.goal_distance.iter().filter(|d| d.is_finite()) {
            self.goal_distance = (self.goal_distance.0 + *d as f64, self.goal_distance.1 + 1);
        }
        for i in (0..n).filter(|&i| out.done[i]) {
            let leg = out.manipulation_leg[i];
            self.ended.push(EndedEpisode { leg, fell: out.fell[i], steps: out.episode_steps[i] });
        }
    }

    /// Share of env steps whose plain sum of weighted terms was negative.
    pub fn negative_sum_share(&self) -> f64 {
        self.negative_sum_steps as f64 / self.steps.max(1) as f64
    }

    /// Returns the sums so far and starts again from zero.
    pub fn take(&mut self) -> Self {
        let fresh = Self { term_sums: vec![0.0; self.term_sums.len()], ..Self::default() };
        std::mem::replace(self, fresh)
    }

    /// Mean weighted value per env step of each term.
    pub fn term_means(&self) -> Vec<f64> {
        self.term_sums.iter().map(|s| s / self.steps.max(1) as f64).collect()
    }

    /// Mean distance of the manipulation foot to its goal over the steps (None without goals).
    pub fn mean_goal_distance(&self) -> Option<f64> {
        let (sum, n) = self.goal_distance;
        (n > 0).then(|| sum / n as f64)
    }

    /// Falls per ended episode (None if none ended).
    pub fn fall_rate(&self) -> Option<f64> {
        let ended = self.falls + self.timeouts;
        (ended > 0).then(|| self.falls as f64 / ended as f64)
    }
}

fn copy_transition(out: &StepOutput, t: &mut Transition) {
    t.reward.copy_from_slice(&out.reward);
    t.done.copy_from_slice(&out.done);
    t.timeout.copy_from_slice(&out.timeout);
}

/// Stage 1–2: the locomotion task (12 actions, privileged observations).
pub struct LocomotionEnv {
    /// The task.
    pub task: LocomotionTask,
    /// Statistics since the last take.
    pub stats: EpisodeStats,
}

impl LocomotionEnv {
    /// Wraps a task.
    pub fn new(task: LocomotionTask) -> Self {
        let stats = EpisodeStats { term_sums: vec![0.0; task.term_names().len()], ..Default::default() };
        Self { task, stats }
    }
}

impl Resumable for LocomotionEnv {
    type Snapshot = LocomotionSnapshot;
    fn snapshot(&self) -> LocomotionSnapshot {
        self.task.snapshot()
    }
    fn restore(&mut self, snapshot: LocomotionSnapshot) -> Result<(), String> {
        self.task.restore(snapshot).map_err(|e| e.to_string())
    }
}

impl VecEnv for LocomotionEnv {
    fn num_envs(&self) -> usize {
        self.task.num_envs()
    }
    fn obs_size(&self) -> usize {
        self.task.layout().size()
    }
    fn privileged_size(&self) -> usize {
        self.task.privileged_layout().size()
    }
    fn action_size(&self) -> usize {
        NUM_JOINTS
    }
    fn observe(&mut self, obs: &mut [f32], privileged: &mut [f32]) {
        self.task.observe(obs, privileged);
    }
    fn action_mask(&self, out: &mut [f32]) {
        self.task.action_masks(out);
    }
    fn symmetry(&self) -> Option<Symmetry> {
        Some(locomotion_symmetry(self.task.layout(), self.task.privileged_layout()))
    }
    fn step(&mut self, actions: &[f32], t: &mut Transition) {
        let out = self.task.step(actions);
        copy_transition(out, t);
        self.stats.add(out);
    }
}

fn permutation((source, sign): (Vec<usize>, Vec<f32>)) -> SignedPermutation {
    SignedPermutation::new(source, sign).expect("the layouts' mirrors are involutions (tested)")
}

/// The locomotion task's left–right mirror (FR ↔ FL, RR ↔ RL, y → −y) on its observations,
/// privileged observations and joint-position actions, as the learner applies it.
pub fn locomotion_symmetry(obs: &ObsLayout, privileged: &ObsLayout) -> Symmetry {
    Symmetry {
        obs: permutation(obs.mirror()),
        privileged: permutation(privileged.mirror()),
        actions: permutation(Mirror::JointAngles.signed_permutation(NUM_JOINTS).into_iter().unzip()),
    }
}

/// The manipulation task's left–right mirror on its observations and its actions (a_man's
/// hip offset, a_cmd's v_y and ω_z flip). Nearest-hip selection, the goal distribution and
/// the command ranges (validated symmetric) are mirror-symmetric; the frozen locomotion policy
/// inside the env is only as symmetric as stage 1 made it.
pub fn manipulation_symmetry(obs: &ObsLayout) -> Symmetry {
    Symmetry {
        obs: permutation(obs.mirror()),
        privileged: permutation((Vec::new(), Vec::new())),
        actions: permutation(Mirror::ManipulationAction.signed_permutation(MANIPULATION_ACTIONS).into_iter().unzip()),
    }
}

/// The most recent ended episodes of one kind (three-leg or four-leg): their fall rate and
/// mean length over a window, not only over the episodes of one iteration.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeWindow {
    recent: std::collections::VecDeque<EndedEpisode>,
    capacity: usize,
}

impl EpisodeWindow {
    /// A window of the last `capacity` episodes.
    pub fn new(capacity: usize) -> Self {
        Self { recent: Default::default(), capacity: capacity.max(1) }
    }

    /// Adds an ended episode, dropping the oldest beyond the capacity.
    pub fn push(&mut self, e: EndedEpisode) {
        if self.recent.len() == self.capacity {
            self.recent.pop_front();
        }
        self.recent.push_back(e);
    }

    /// Episodes in the window.
    pub fn len(&self) -> usize {
        self.recent.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.recent.is_empty()
    }

    /// Falls per episode in the window (None if empty).
    pub fn fall_rate(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.recent.iter().filter(|e| e.fell).count() as f64 / self.len() as f64)
    }

    /// Mean episode length in the window, policy steps (None if empty).
    pub fn mean_steps(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.recent.iter().map(|e| e.steps as f64).sum::<f64>() / self.len() as f64)
    }
}

/// Three-leg and four-leg episode windows (the balance logs of issue 17), and the three-leg
/// episodes by manipulation leg (FR, FL, RR, RL).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BalanceWindows {
    /// Episodes with a manipulation leg.
    pub three_leg: EpisodeWindow,
    /// Episodes on four legs.
    pub four_leg: EpisodeWindow,
    /// Episodes with each manipulation leg.
    pub by_leg: [EpisodeWindow; NUM_LEGS],
}

impl BalanceWindows {
    /// Windows of `capacity` episodes each.
    pub fn new(capacity: usize) -> Self {
        let w = || EpisodeWindow::new(capacity);
        Self { three_leg: w(), four_leg: w(), by_leg: std::array::from_fn(|_| w()) }
    }

    /// Adds an iteration's ended episodes.
    pub fn add(&mut self, ended: &[EndedEpisode]) {
        for &e in ended {
            match e.leg {
                Some(l) => {
                    self.three_leg.push(e);
                    self.by_leg[l].push(e);
                }
                None => self.four_leg.push(e),
            }
        }
    }
}

/// Stage 3: the manipulation & base-command task (6 actions) on top of the frozen
/// locomotion policy, which runs on ẑ and takes its base command from a_cmd.
pub struct ManipulationEnv {
    /// The task.
    pub task: ManipulationTask,
    /// The frozen locomotion policy.
    pub student: Student,
    /// Statistics since the last take.
    pub stats: EpisodeStats,
    loco_obs: Vec<f32>,
    loco_mask: Vec<f32>,
    loco_actions: Vec<f32>,
    fresh: Vec<bool>,
}

impl ManipulationEnv {
    /// Wraps a task and the locomotion policy that walks for it (made for as many envs).
    pub fn new(task: ManipulationTask, mut student: Student) -> Self {
        let n = task.num_envs();
        student.clear();
        let stats = EpisodeStats { term_sums: vec![0.0; task.term_names().len()], ..Default::default() };
        Self {
            loco_obs: vec![0.0; n * student.obs_size()],
            loco_mask: vec![1.0; n * NUM_JOINTS],
            loco_actions: vec![0.0; n * NUM_JOINTS],
            fresh: vec![true; n],
            task,
            student,
            stats,
        }
    }

    /// The locomotion policy's last actions (`num_envs × 12`).
    pub fn locomotion_actions(&self) -> &[f32] {
        &self.loco_actions
    }
}

/// The manipulation envs' state and the frozen locomotion policy's view of them.
#[derive(Serialize, Deserialize)]
pub struct ManipulationEnvSnapshot {
    task: ManipulationSnapshot,
    history: ObsHistory,
    fresh: Vec<bool>,
}

impl Resumable for ManipulationEnv {
    type Snapshot = ManipulationEnvSnapshot;
    fn snapshot(&self) -> ManipulationEnvSnapshot {
        ManipulationEnvSnapshot {
            task: self.task.snapshot(),
            history: self.student.history().clone(),
            fresh: self.fresh.clone(),
        }
    }
    fn restore(&mut self, s: ManipulationEnvSnapshot) -> Result<(), String> {
        if s.fresh.len() != self.fresh.len() {
            return Err(format!("{} envs saved, {} built", s.fresh.len(), self.fresh.len()));
        }
        self.task.restore(s.task).map_err(|e| e.to_string())?;
        self.student.restore_history(s.history)?;
        self.fresh = s.fresh;
        Ok(())
    }
}

impl VecEnv for ManipulationEnv {
    fn num_envs(&self) -> usize {
        self.task.num_envs()
    }
    fn obs_size(&self) -> usize {
        self.task.layout().size()
    }
    fn action_size(&self) -> usize {
        MANIPULATION_ACTIONS
    }
    fn observe(&mut self, obs: &mut [f32], _privileged: &mut [f32]) {
        self.task.observe(obs);
    }
    fn symmetry(&self) -> Option<Symmetry> {
        Some(manipulation_symmetry(self.task.layout()))
    }
    fn step(&mut self, a_mc: &[f32], t: &mut Transition) {
        self.task.command(a_mc, &mut self.loco_obs);
        self.task.locomotion_masks(&mut self.loco_mask);
        self.student.act(&self.loco_obs, &self.fresh, &self.loco_mask, &mut self.loco_actions);
        let out = self.task.step(&self.loco_actions);
        self.fresh.copy_from_slice(&out.done);
        copy_transition(out, t);
        self.stats.add(out);
    }
}
