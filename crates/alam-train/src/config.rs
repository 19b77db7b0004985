//! The training config: one TOML file with the task, the three stages and the logs. Unknown
//! keys are rejected and every error names the key path and what was expected.

use std::path::Path;

use alam_ppo::PpoConfig;
use alam_ppo::adaptation::AdaptationConfig;
use alam_task::TaskConfig;
use serde::{Deserialize, Serialize};

/// The embedded default config (`configs/default.toml`): the paper's settings scaled to fit a
/// few hours on 2 cores.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/default.toml");

/// A config error: where (file and key path) and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// The TOML is malformed or a key is unknown or of the wrong type.
    #[error("{origin}: {detail}")]
    Parse {
        /// The file (or "embedded default config").
        origin: String,
        /// Key path, line and message.
        detail: String,
    },
    /// A value is out of range.
    #[error("{origin}: {detail}")]
    Range {
        /// The file.
        origin: String,
        /// Key path and the expected range.
        detail: String,
    },
}

/// Settings of a PPO stage (locomotion or manipulation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoStageConfig {
    /// Parallel envs.
    pub envs: usize,
    /// PPO iterations: the length of the stage's curricula (progress = iteration / iterations).
    pub iterations: u64,
    /// More iterations after `iterations` (ours; 0: none), at progress past 1, where every
    /// curriculum ramp is at its end and a ramp of [1, 1] (e.g.
    /// `task.curriculum.zero_command_ramp`) is on for them alone.
    pub extra_iterations: u64,
    /// Write a checkpoint every this many iterations (with the envs' whole state: a resumed
    /// run is identical to an uninterrupted one).
    pub save_every: u64,
    /// Normalise observations with running statistics.
    pub normalize_observations: bool,
    /// PPO and network settings.
    pub ppo: PpoConfig,
    /// An annealed ceiling on the action std (ours; absent: rsl_rl's freely learned std).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub std_anneal: Option<StdAnneal>,
    /// Stage 3 (ours; false: the last iteration's weights, the paper's reading): `final` becomes
    /// the checkpoint whose checkpoint eval (`alam train`'s tracking eval of
    /// `log.tracking_curve_goals` goals after every `save_every` iterations, other goals than
    /// `alam eval`'s) has the lowest mean error with ≤ 2 % of its goals ending in a fall, or,
    /// with `log.validation_shuttle_trials`, the most validation shuttles completed among those
    /// within 3 cm; the last iteration's weights go to `last`.
    pub keep_best: bool,
}

impl Default for PpoStageConfig {
    fn default() -> Self {
        Self {
            envs: 4096,
            iterations: 2000,
            extra_iterations: 0,
            save_every: 100,
            normalize_observations: true,
            ppo: PpoConfig::default(),
            std_anneal: None,
            keep_best: false,
        }
    }
}

impl PpoStageConfig {
    /// The ceiling on the action std at a fraction of the stage, if any.
    pub fn std_ceiling(&self, progress: f32) -> Option<f32> {
        self.std_anneal.as_ref().and_then(|a| a.ceiling(self.ppo.network.init_std, progress))
    }

    /// Iterations in all: `iterations` + `extra_iterations`.
    pub fn total_iterations(&self) -> u64 {
        self.iterations + self.extra_iterations
    }

    /// Env-steps per iteration: envs × steps per env.
    pub fn batch(&self) -> u64 {
        (self.envs * self.ppo.steps_per_env) as u64
    }
}

/// A ceiling on the action std: none before `ramp` (fractions of the stage), then falling
/// geometrically from the initial std to `final_std` over it, and `final_std` after. The
/// policy's mean, which eval and deployment run, becomes the behaviour it trained, not one it
/// only met among noisy actions. Below the ceiling the std is learned as usual.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StdAnneal {
    /// Start and end of the fall, as fractions of the stage's iterations.
    pub ramp: [f32; 2],
    /// The ceiling from the end of the ramp on.
    pub final_std: f32,
}

impl StdAnneal {
    /// The ceiling at `progress` (none before the ramp), starting from `init_std`.
    pub fn ceiling(&self, init_std: f32, progress: f32) -> Option<f32> {
        // Geometric: the curriculum's linear ramp of log std.
        (progress >= self.ramp[0])
            .then(|| alam_task::curriculum::ramp(self.ramp, init_std.ln(), self.final_std.ln(), progress).exp())
    }
}

/// Settings of the history adaptation stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptationStageConfig {
    /// Parallel envs.
    pub envs: usize,
    /// Iterations.
    pub iterations: u64,
    /// Policy steps (one regression step each) per iteration.
    pub steps_per_iteration: usize,
    /// Write a checkpoint every this many iterations.
    pub save_every: u64,
    /// φ's history length, architecture and learning rate.
    pub module: AdaptationConfig,
}

impl Default for AdaptationStageConfig {
    fn default() -> Self {
        Self {
            envs: 1024,
            iterations: 500,
            steps_per_iteration: 24,
            save_every: 50,
            module: AdaptationConfig::default(),
        }
    }
}

/// What `train.mcap` records besides the metrics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// Every this many iterations, a short deterministic rollout as a 3-D scene (0: never).
    pub scene_every: u64,
    /// Envs in a scene rollout.
    pub scene_envs: usize,
    /// Simulated seconds of a scene rollout.
    pub scene_seconds: f32,
    /// Goals of the short tracking eval (§4.3) of every stage-3 checkpoint, logged as
    /// `/train/manipulation/checkpoint_eval`: the sample-efficiency curve `alam report` plots (0: none).
    pub tracking_curve_goals: usize,
    /// Trials of a validation shuttle (§4.4.1's run on its own seed and goal lines, not
    /// `alam eval`'s) added to every stage-3 checkpoint eval; `manipulation.keep_best` then
    /// chooses by it among the checkpoints that meet the tracking target (0: none).
    pub validation_shuttle_trials: usize,
    /// Trials of a validation stand (§4.2's on its own goal path, trial k on leg k mod 4)
    /// added to every stage-3 checkpoint eval; `manipulation.keep_best` then ranks the
    /// checkpoints that complete as many validation shuttles by the worse of their tracking
    /// error and the stand's worst foot–goal mean, each over its 3 cm target (0: none).
    pub validation_stand_trials: usize,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            scene_every: 50,
            scene_envs: 4,
            scene_seconds: 4.0,
            tracking_curve_goals: 200,
            validation_shuttle_trials: 0,
            validation_stand_trials: 0,
        }
    }
}

/// What the controller around the trained policies does where they are deployed: eval, play and
/// export read it on top of `task`; training never does. Each key absent: the task's own value.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeployConfig {
    /// `task.manipulation_return_seconds` as deployed (the leg losing the manipulation role
    /// goes back to its stance over this many seconds first).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manipulation_return_seconds: Option<f32>,
    /// `task.manipulation_command_limit` as deployed (the planar norm a_cmd is capped at).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manipulation_command_limit: Option<f32>,
    /// `task.manipulation_hold_seconds` as deployed (a leg that takes the manipulation role
    /// keeps its stance this long before a_man moves it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manipulation_hold_seconds: Option<f32>,
    /// `task.observed_goal_max_distance` as deployed (G_B's horizontal part capped at this many
    /// metres, so a goal beyond the training disc reads like one at its edge).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observed_goal_max_distance: Option<f32>,
}

impl DeployConfig {
    /// Each key with its value and the field of `task` it overrides: the one list that
    /// [`TrainConfig::deployed_task`] applies and [`TrainConfig::validate`] checks.
    fn overrides<'a>(&self, task: &'a mut TaskConfig) -> [(&'static str, Option<f32>, &'a mut f32); 4] {
        [
            ("manipulation_return_seconds", self.manipulation_return_seconds, &mut task.manipulation_return_seconds),
            ("manipulation_command_limit", self.manipulation_command_limit, &mut task.manipulation_command_limit),
            ("manipulation_hold_seconds", self.manipulation_hold_seconds, &mut task.manipulation_hold_seconds),
            ("observed_goal_max_distance", self.observed_goal_max_distance, &mut task.observed_goal_max_distance),
        ]
    }
}

/// The whole training config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of everything random (envs, weights, noise, mini-batches).
    pub seed: u64,
    /// Both tasks: simulator, rewards, commands, goals, leg selection.
    pub task: TaskConfig,
    /// Stage 1: the locomotion policy with the privileged encoder.
    pub locomotion: PpoStageConfig,
    /// Stage 2: the history adaptation module.
    pub adaptation: AdaptationStageConfig,
    /// Stage 3: the manipulation & base-command policy.
    pub manipulation: PpoStageConfig,
    /// The training log.
    pub log: LogConfig,
    /// Deployment settings (eval, play, export) that training does not use.
    pub deploy: DeployConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            task: TaskConfig::default(),
            locomotion: PpoStageConfig::default(),
            adaptation: AdaptationStageConfig::default(),
            manipulation: PpoStageConfig::default(),
            log: LogConfig::default(),
            deploy: DeployConfig::default(),
        }
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Parses a TOML document into `T` (unknown keys rejected where `T` says so); errors name
/// `origin`, the key path and the line.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, ConfigError> {
    let parse_error = |detail: String| ConfigError::Parse { origin: origin.to_string(), detail };
    let de = toml::Deserializer::parse(text).map_err(|e| {
        parse_error(format!("line {}: {}", e.span().map_or(1, |s| line_of(text, s.start)), e.message()))
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        let line = inner.span().map(|s| format!(" (line {})", line_of(text, s.start))).unwrap_or_default();
        let key = if path == "." { String::new() } else { format!("{path}: ") };
        parse_error(format!("{key}{}{line}", inner.message().trim()))
    })
}

/// [`parse_toml`], then `validate` (whose message names the key and the expected range).
pub fn parse_checked<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
    validate: impl Fn(&T) -> Result<(), String>,
) -> Result<T, ConfigError> {
    let cfg: T = parse_toml(text, origin)?;
    validate(&cfg).map_err(|detail| ConfigError::Range { origin: origin.to_string(), detail })?;
    Ok(cfg)
}

/// Reads `path` and parses it with `parse`, which is told the path for its errors.
pub fn read_toml<T>(path: &Path, parse: impl Fn(&str, &str) -> Result<T, ConfigError>) -> Result<T, ConfigError> {
    let text =
        std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.display().to_string(), source })?;
    parse(&text, &path.display().to_string())
}

impl TrainConfig {
    /// Parses and validates a TOML config; `origin` names it in errors.
    /// Every reward term's weight in force is written into the weight tables (see
    /// [`TaskConfig::resolve_reward_weights`]).
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut cfg: Self = parse_checked(text, origin, Self::validate)?;
        cfg.task.resolve_reward_weights();
        Ok(cfg)
    }

    /// Reads a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        read_toml(path, Self::from_toml)
    }

    /// The embedded default config.
    pub fn embedded_default() -> Self {
        Self::from_toml(DEFAULT_CONFIG, "embedded default config").expect("the embedded default config is valid")
    }

    /// The task as deployed: `task` with the `deploy` section's values in force (what eval, play
    /// and export run).
    pub fn deployed_task(&self) -> TaskConfig {
        let mut task = self.task.clone();
        for (_, value, field) in self.deploy.overrides(&mut task) {
            if let Some(v) = value {
                *field = v;
            }
        }
        task
    }

    /// The config as TOML (written into every run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config serialises")
    }

    /// Checks what the config asks of this machine: `bf16` products need AMX-BF16. The error
    /// names the key path.
    pub fn check_machine(&self) -> Result<(), String> {
        for (key, stage) in
            [("locomotion.ppo.matmul", &self.locomotion), ("manipulation.ppo.matmul", &self.manipulation)]
        {
            stage.ppo.matmul.check(key)?;
        }
        Ok(())
    }

    /// Checks every range; the error names the key path.
    pub fn validate(&self) -> Result<(), String> {
        self.task.validate().map_err(|e| format!("task.{e}"))?;
        validate_ppo_stage("locomotion", &self.locomotion)?;
        validate_ppo_stage("manipulation", &self.manipulation)?;
        if self.manipulation.ppo.symmetry.active() {
            // The mirror flips a_cmd's v_y and ω_z: only ranges symmetric about 0 map a
            // mirrored action to the mirrored command.
            let c = &self.task.commands;
            for (key, [lo, hi]) in [("lin_vel_y", c.lin_vel_y), ("yaw_rate", c.yaw_rate)] {
                if lo != -hi {
                    return Err(format!(
                        "manipulation.ppo.symmetry needs task.commands.{key} symmetric about 0 (the mirror \
                         flips it), got [{lo}, {hi}]"
                    ));
                }
            }
        }
        if self.locomotion.keep_best {
            return Err("locomotion.keep_best: only stage 3 evaluates its checkpoints (the tracking eval); \
                        set it under [manipulation]"
                .into());
        }
        if self.manipulation.keep_best && self.log.tracking_curve_goals == 0 {
            return Err("manipulation.keep_best chooses by the checkpoint evals: log.tracking_curve_goals \
                        must be ≥ 1, got 0"
                .into());
        }
        for (key, trials) in [
            ("log.validation_shuttle_trials", self.log.validation_shuttle_trials),
            ("log.validation_stand_trials", self.log.validation_stand_trials),
        ] {
            if trials > 0 && self.log.tracking_curve_goals == 0 {
                return Err(format!(
                    "{key} is part of the checkpoint evals: log.tracking_curve_goals must be ≥ 1, got 0"
                ));
            }
        }
        let a = &self.adaptation;
        at_least("adaptation.envs", a.envs as u64, 1)?;
        at_least("adaptation.iterations", a.iterations, 1)?;
        at_least("adaptation.steps_per_iteration", a.steps_per_iteration as u64, 1)?;
        at_least("adaptation.save_every", a.save_every, 1)?;
        a.module.validate().map_err(|e| e.replacen("adaptation.", "adaptation.module.", 1))?;
        positive("adaptation.module.learning_rate", a.module.learning_rate as f32)?;
        if let alam_ppo::adaptation::AdaptationArch::Mlp { hidden } = &a.module.arch
            && (hidden.is_empty() || hidden.contains(&0))
        {
            return Err(format!("adaptation.module.arch.hidden must be non-empty sizes ≥ 1, got {hidden:?}"));
        }
        if self.locomotion.ppo.network.latent == 0 {
            return Err("locomotion.ppo.network.latent must be ≥ 1 (the adaptation module regresses onto z)".into());
        }
        for (key, value, _) in self.deploy.overrides(&mut self.task.clone()) {
            if let Some(v) = value {
                non_negative(&format!("deploy.{key}"), v)?;
            }
        }
        if self.log.scene_every > 0 {
            at_least("log.scene_envs", self.log.scene_envs as u64, 1)?;
            positive("log.scene_seconds", self.log.scene_seconds)?;
        }
        Ok(())
    }
}

fn at_least(key: &str, v: u64, min: u64) -> Result<(), String> {
    if v >= min { Ok(()) } else { Err(format!("{key} must be ≥ {min}, got {v}")) }
}

fn non_negative(key: &str, v: f32) -> Result<(), String> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(format!("{key} must be ≥ 0, got {v}")) }
}

fn positive(key: &str, v: f32) -> Result<(), String> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("{key} must be a number > 0, got {v}")) }
}

fn validate_ppo_stage(stage: &str, s: &PpoStageConfig) -> Result<(), String> {
    at_least(&format!("{stage}.envs"), s.envs as u64, 1)?;
    at_least(&format!("{stage}.iterations"), s.iterations, 1)?;
    at_least(&format!("{stage}.save_every"), s.save_every, 1)?;
    let p = &s.ppo;
    let key = |k: &str| format!("{stage}.ppo.{k}");
    at_least(&key("steps_per_env"), p.steps_per_env as u64, 1)?;
    at_least(&key("epochs"), p.epochs as u64, 1)?;
    at_least(&key("mini_batches"), p.mini_batches as u64, 1)?;
    if p.mini_batches > s.envs * p.steps_per_env {
        return Err(format!(
            "{} must be ≤ envs × steps_per_env = {}, got {}",
            key("mini_batches"),
            s.envs * p.steps_per_env,
            p.mini_batches
        ));
    }
    positive(&key("clip"), p.clip)?;
    for (k, v) in [("gamma", p.gamma), ("lambda", p.lambda)] {
        if !(v > 0.0 && v <= 1.0) {
            return Err(format!("{} must be in (0, 1], got {v}", key(k)));
        }
    }
    for (k, v) in [("value_coef", p.value_coef), ("entropy_coef", p.entropy_coef), ("desired_kl", p.desired_kl)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{} must be ≥ 0, got {v}", key(k)));
        }
    }
    positive(&key("learning_rate"), p.learning_rate as f32)?;
    positive(&key("max_grad_norm"), p.max_grad_norm)?;
    let [lo, hi] = p.lr_bounds;
    if !(lo > 0.0 && lo <= hi) {
        return Err(format!("{} must be [low, high] with 0 < low ≤ high, got [{lo}, {hi}]", key("lr_bounds")));
    }
    let n = &p.network;
    if n.actor_hidden.is_empty() || n.actor_hidden.contains(&0) {
        return Err(format!("{} must be non-empty sizes ≥ 1, got {:?}", key("network.actor_hidden"), n.actor_hidden));
    }
    if n.critic_hidden.is_empty() || n.critic_hidden.contains(&0) {
        return Err(format!("{} must be non-empty sizes ≥ 1, got {:?}", key("network.critic_hidden"), n.critic_hidden));
    }
    if n.encoder_hidden.contains(&0) {
        return Err(format!("{} must be sizes ≥ 1, got {:?}", key("network.encoder_hidden"), n.encoder_hidden));
    }
    positive(&key("network.init_std"), n.init_std)?;
    let m = p.symmetry.mirror_loss;
    if !(m.is_finite() && m >= 0.0) {
        return Err(format!("{} must be ≥ 0, got {m}", key("symmetry.mirror_loss")));
    }
    if let Some(a) = &s.std_anneal {
        let [lo, hi] = a.ramp;
        if !(0.0..=1.0).contains(&lo) || !(0.0..=1.0).contains(&hi) || lo > hi {
            return Err(format!(
                "{stage}.std_anneal.ramp must be [start, end] with 0 ≤ start ≤ end ≤ 1, got [{lo}, {hi}]"
            ));
        }
        positive(&format!("{stage}.std_anneal.final_std"), a.final_std)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{StdAnneal, TrainConfig};

    #[test]
    fn the_deploy_section_changes_the_deployed_task_only() {
        let text = "[task]\nmanipulation_return_seconds = 0.1\nmanipulation_hold_seconds = 1.0\n[deploy]\nmanipulation_return_seconds = 0.5\nmanipulation_command_limit = 1.2\nmanipulation_hold_seconds = 0.25\nobserved_goal_max_distance = 2.0\n";
        let cfg = TrainConfig::from_toml(text, "t.toml").unwrap();
        assert_eq!(cfg.task.manipulation_return_seconds, 0.1, "training reads the task's value");
        assert_eq!(cfg.task.manipulation_command_limit, 0.0);
        assert_eq!(cfg.deployed_task().manipulation_return_seconds, 0.5);
        assert_eq!(cfg.deployed_task().manipulation_command_limit, 1.2);
        assert_eq!((cfg.task.manipulation_hold_seconds, cfg.deployed_task().manipulation_hold_seconds), (1.0, 0.25));
        assert_eq!(cfg.task.observed_goal_max_distance, 0.0);
        assert_eq!(cfg.deployed_task().observed_goal_max_distance, 2.0);
        let again = TrainConfig::from_toml(&cfg.to_toml(), "again.toml").unwrap();
        assert_eq!(again, cfg, "a run folder's config.toml keeps the section");
        let bad = TrainConfig::from_toml("[deploy]\nmanipulation_return_seconds = -1.0\n", "bad.toml");
        assert!(bad.unwrap_err().to_string().contains("deploy.manipulation_return_seconds"));
        let plain = TrainConfig::from_toml("", "plain.toml").unwrap();
        assert_eq!(plain.deployed_task(), plain.task, "no section: deployed as trained");
    }

    #[test]
    fn keep_best_is_stage_3s_and_needs_the_checkpoint_evals() {
        let err = |text: &str| TrainConfig::from_toml(text, "t.toml").unwrap_err().to_string();
        assert!(err("[locomotion]\nkeep_best = true\n").contains("locomotion.keep_best"));
        let e = err("[manipulation]\nkeep_best = true\n[log]\ntracking_curve_goals = 0\n");
        assert!(e.contains("manipulation.keep_best") && e.contains("log.tracking_curve_goals"), "{e}");
        let e = err("[log]\ntracking_curve_goals = 0\nvalidation_shuttle_trials = 5\n");
        assert!(e.contains("log.validation_shuttle_trials") && e.contains("log.tracking_curve_goals"), "{e}");
        let e = err("[log]\ntracking_curve_goals = 0\nvalidation_stand_trials = 4\n");
        assert!(e.contains("log.validation_stand_trials") && e.contains("log.tracking_curve_goals"), "{e}");
        let cfg = TrainConfig::from_toml("[manipulation]\nkeep_best = true\n", "t.toml").unwrap();
        assert!(cfg.manipulation.keep_best && !cfg.locomotion.keep_best);
        assert_eq!(TrainConfig::from_toml(&cfg.to_toml(), "again.toml").unwrap(), cfg);
    }

    #[test]
    fn stage_3s_symmetry_needs_symmetric_lateral_command_ranges() {
        let sym = "[manipulation.ppo.symmetry]\naugment = true\n";
        assert!(TrainConfig::from_toml(sym, "t.toml").is_ok(), "the default ranges are symmetric");
        let e = TrainConfig::from_toml(&format!("{sym}[task.commands]\nyaw_rate = [-1.0, 0.5]\n"), "t.toml");
        let e = e.unwrap_err().to_string();
        assert!(e.contains("manipulation.ppo.symmetry") && e.contains("task.commands.yaw_rate"), "{e}");
    }

    #[test]
    fn the_std_ceiling_falls_geometrically_over_its_ramp_and_stays() {
        let a = StdAnneal { ramp: [0.5, 0.9], final_std: 0.1 };
        let at = |p: f32| a.ceiling(0.4, p);
        assert_eq!((at(0.0), at(0.49)), (None, None), "no ceiling before the ramp");
        let near = |p: f32, want: f32| (at(p).unwrap() - want).abs() < 1e-6;
        assert!(near(0.5, 0.4) && near(0.7, 0.2), "half way: the geometric mean, got {:?}", at(0.7));
        assert!(near(0.9, 0.1) && near(1.0, 0.1));
        let step = StdAnneal { ramp: [0.8, 0.8], final_std: 0.2 };
        assert_eq!(step.ceiling(0.5, 0.79), None);
        assert!((step.ceiling(0.5, 0.8).unwrap() - 0.2).abs() < 1e-6);
    }
}
