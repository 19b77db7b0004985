//! The on-policy runner (rsl_rl's `runners/on_policy_runner.py`): collect a rollout from a
//! [`VecEnv`], compute GAE, update, and checkpoint exactly.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::adaptation::AdaptationTrainer;
use crate::checkpoint::{CheckpointError, read_json, write_dir_atomically};
use crate::env::{Transition, VecEnv};
use crate::normalizer::Normalizer;
use crate::ppo::{ActOutput, Ppo, PpoConfig, UpdateStats};
use crate::rng::LearnerRng;
use crate::storage::Rollout;
use crate::symmetry::Symmetry;

/// One iteration's figures.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct IterationStats {
    /// Iteration number (1-based, after this iteration).
    pub iteration: u64,
    /// Mean reward per env step in the rollout.
    pub mean_step_reward: f32,
    /// Mean return of the episodes that ended during the rollout (None if none ended).
    pub mean_episode_return: Option<f32>,
    /// Mean length of those episodes, steps.
    pub mean_episode_length: Option<f32>,
    /// Episodes that ended.
    pub episodes: usize,
    /// The update's losses and learning rate.
    pub update: UpdateStats,
    /// Seconds collecting (env stepping and inference).
    pub rollout_seconds: f64,
    /// Seconds of which were policy inference.
    pub inference_seconds: f64,
    /// Seconds updating.
    pub update_seconds: f64,
    /// Env steps per second over the whole iteration.
    pub steps_per_second: f64,
}

/// What a checkpoint holds besides the weights and the optimiser.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct LearnerState {
    format: String,
    iteration: u64,
    learning_rate: f64,
    rng: LearnerRng,
    obs_normalizer: Option<Normalizer>,
    privileged_normalizer: Option<Normalizer>,
    config: PpoConfig,
    sizes: [usize; 3],
}

const FORMAT: &str = "alam-ppo-checkpoint-1";

fn read_state(dir: &Path) -> Result<LearnerState, CheckpointError> {
    let state: LearnerState = read_json(&dir.join("state.json"))?;
    if state.format != FORMAT {
        return Err(CheckpointError::Invalid {
            path: dir.join("state.json"),
            why: format!("format `{}`, expected `{FORMAT}`", state.format),
        });
    }
    Ok(state)
}

/// What a runner carries from one iteration to the next besides the learner: the envs'
/// current (normalised) observations and their running episodes. Saved beside the envs'
/// own state, it lets training go on from a checkpoint exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutState {
    obs: Vec<f32>,
    privileged: Vec<f32>,
    episode_return: Vec<f32>,
    episode_length: Vec<u32>,
    have_obs: bool,
}

/// Collects rollouts and updates a [`Ppo`] learner.
pub struct Runner {
    /// The learner.
    pub ppo: Ppo,
    /// Running observation statistics (None: no normalisation).
    pub obs_normalizer: Option<Normalizer>,
    /// Running privileged-observation statistics.
    pub privileged_normalizer: Option<Normalizer>,
    /// Completed iterations.
    pub iteration: u64,
    rollout: Rollout,
    obs: Vec<f32>,
    privileged: Vec<f32>,
    mask: Vec<f32>,
    actions: Vec<f32>,
    transition: Transition,
    episode_return: Vec<f32>,
    episode_length: Vec<u32>,
    /// Whether `obs` holds the envs' current (normalised) observations; if not, whether the
    /// next observation is new data for the statistics.
    have_obs: bool,
    fold_next: bool,
    sizes: [usize; 3],
    /// The env's symmetry, for an update that uses it.
    symmetry: Option<Symmetry>,
}

impl Runner {
    /// A runner for `env` with a fresh learner (and the env's symmetry, if it has one).
    pub fn new(env: &impl VecEnv, cfg: PpoConfig, normalize: bool, seed: u64, device: Device) -> Self {
        let sizes = [env.obs_size(), env.privileged_size(), env.action_size()];
        let mut runner = Self::with_sizes(env.num_envs(), sizes, cfg, normalize, seed, device);
        runner.symmetry = env.symmetry();
        if let Some(s) = &runner.symmetry {
            assert_eq!([s.obs.len(), s.privileged.len(), s.actions.len()], sizes, "the env's symmetry has its sizes");
        }
        runner
    }

    /// A runner with a fresh learner for `n` envs of the given observation, privileged and
    /// action sizes.
    pub fn with_sizes(n: usize, sizes: [usize; 3], cfg: PpoConfig, normalize: bool, seed: u64, device: Device) -> Self {
        let [d, p, a] = sizes;
        let steps = cfg.steps_per_env;
        Self {
            ppo: Ppo::new(cfg, d, p, a, seed, device),
            obs_normalizer: normalize.then(|| Normalizer::new(d)),
            privileged_normalizer: (normalize && p > 0).then(|| Normalizer::new(p)),
            iteration: 0,
            rollout: Rollout::new(steps, n, d, p, a),
            obs: vec![0.0; n * d],
            privileged: vec![0.0; n * p],
            mask: vec![1.0; n * a],
            actions: vec![0.0; n * a],
            transition: Transition::new(n),
            episode_return: vec![0.0; n],
            episode_length: vec![0; n],
            have_obs: false,
            fold_next: true,
            sizes,
            symmetry: None,
        }
    }

    /// Observation, privileged and action sizes.
    pub fn sizes(&self) -> [usize; 3] {
        self.sizes
    }

    /// Forgets the running episode returns and lengths and the current observations (the
    /// envs were rebuilt).
    pub fn reset_episodes(&mut self) {
        self.episode_return.fill(0.0);
        self.episode_length.fill(0);
        self.have_obs = false;
        self.fold_next = true;
    }

    /// The envs' observations and running episodes as of now (see [`RolloutState`]).
    pub fn rollout_state(&self) -> RolloutState {
        RolloutState {
            obs: self.obs.clone(),
            privileged: self.privileged.clone(),
            episode_return: self.episode_return.clone(),
            episode_length: self.episode_length.clone(),
            have_obs: self.have_obs,
        }
    }

    /// Goes on from a [`RolloutState`] of a runner of the same sizes (after [`Self::load`]).
    pub fn restore_rollout_state(&mut self, s: RolloutState) -> Result<(), String> {
        let fits = s.obs.len() == self.obs.len()
            && s.privileged.len() == self.privileged.len()
            && s.episode_return.len() == self.episode_return.len()
            && s.episode_length.len() == self.episode_length.len();
        if !fits {
            return Err(format!(
                "a rollout state of {} envs, this runner has {}",
                s.episode_return.len(),
                self.episode_return.len()
            ));
        }
        (self.obs, self.privileged, self.episode_return, self.episode_length) =
            (s.obs, s.privileged, s.episode_return, s.episode_length);
        self.have_obs = s.have_obs;
        Ok(())
    }

    fn observe_normalized(&mut self, env: &mut impl VecEnv, update_stats: bool) {
        env.observe(&mut self.obs, &mut self.privileged);
        if let Some(nz) = &mut self.obs_normalizer {
            if update_stats {
                nz.update(&self.obs);
            }
            nz.normalize(&mut self.obs);
        }
        if let Some(nz) = &mut self.privileged_normalizer {
            if update_stats {
                nz.update(&self.privileged);
            }
            nz.normalize(&mut self.privileged);
        }
    }

    /// One iteration: a rollout of `steps_per_env` steps, GAE, the PPO update.
    pub fn iterate(&mut self, env: &mut impl VecEnv) -> IterationStats {
        let t0 = Instant::now();
        let mut inference = 0.0;
        let [d, p, a] = self.sizes;
        let n = env.num_envs();
        let (gamma, lambda) = (self.ppo.cfg.gamma, self.ppo.cfg.lambda);
        let mut finished = Vec::new();
        let mut reward_sum = 0.0f64;
        // Each observation is folded into the statistics once: the last one of a rollout is
        // the first of the next.
        if !self.have_obs {
            self.observe_normalized(env, self.fold_next);
        }
        for t in 0..self.rollout.steps {
            let ro = &mut self.rollout;
            let (o, pr, ac) = (t * n * d, t * n * p, t * n * a);
            ro.obs[o..o + n * d].copy_from_slice(&self.obs);
            ro.privileged[pr..pr + n * p].copy_from_slice(&self.privileged);
            env.action_mask(&mut self.mask);
            ro.masks[ac..ac + n * a].copy_from_slice(&self.mask);
            let ti = Instant::now();
            self.ppo.act(
                &self.obs,
                &self.privileged,
                &self.mask,
                ActOutput {
                    actions: &mut self.actions,
                    log_probs: &mut ro.log_probs[t * n..(t + 1) * n],
                    means: &mut ro.means[ac..ac + n * a],
                    values: &mut ro.values[t * n..(t + 1) * n],
                },
            );
            inference += ti.elapsed().as_secs_f64();
            ro.actions[ac..ac + n * a].copy_from_slice(&self.actions);
            env.step(&self.actions, &mut self.transition);
            for e in 0..n {
                let i = t * n + e;
                let r = self.transition.reward[e];
                reward_sum += r as f64;
                self.episode_return[e] += r;
                self.episode_length[e] += 1;
                // Bootstrap on time-outs, not on falls (rsl_rl: r += γ·V(s)).
                ro.rewards[i] = r + if self.transition.timeout[e] { gamma * ro.values[i] } else { 0.0 };
                ro.dones[i] = if self.transition.done[e] { 1.0 } else { 0.0 };
                if self.transition.done[e] {
                    finished.push((self.episode_return[e], self.episode_length[e]));
                    self.episode_return[e] = 0.0;
                    self.episode_length[e] = 0;
                }
            }
            self.observe_normalized(env, true);
        }
        self.have_obs = true;
        let ti = Instant::now();
        let last = self.ppo.values(&self.obs, &self.privileged);
        inference += ti.elapsed().as_secs_f64();
        self.rollout.compute_returns(&last, gamma, lambda);
        let rollout_seconds = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let symmetry = self.symmetry.as_ref().filter(|_| self.ppo.cfg.symmetry.active());
        let symmetry =
            symmetry.map(|s| s.normalised(self.obs_normalizer.as_ref(), self.privileged_normalizer.as_ref()));
        let update = self.ppo.update(&self.rollout, symmetry.as_ref());
        let update_seconds = t1.elapsed().as_secs_f64();
        self.iteration += 1;
        let episodes = finished.len();
        let mean = |f: &dyn Fn(&(f32, u32)) -> f32| {
            (episodes > 0).then(|| finished.iter().map(f).sum::<f32>() / episodes as f32)
        };
        IterationStats {
            iteration: self.iteration,
            mean_step_reward: (reward_sum / self.rollout.len() as f64) as f32,
            mean_episode_return: mean(&|e| e.0),
            mean_episode_length: mean(&|e| e.1 as f32),
            episodes,
            update,
            rollout_seconds,
            inference_seconds: inference,
            update_seconds,
            steps_per_second: self.rollout.len() as f64 / (rollout_seconds + update_seconds),
        }
    }

    /// Trains the adaptation module for `steps` steps: the policy acts (mean actions) with ẑ
    /// from `trainer`, and ẑ regresses onto the frozen encoder's z on the states it visits
    /// (DAgger-style). Histories carry over between calls. Returns the mean regression loss.
    pub fn adapt(&mut self, env: &mut impl VecEnv, trainer: &mut AdaptationTrainer, steps: usize) -> f32 {
        let mut total = 0.0;
        for _ in 0..steps {
            self.observe_normalized(env, false);
            trainer.push_observation(&self.obs);
            let z = self.ppo.teacher_latent(&self.privileged);
            let z_hat = trainer.predict();
            total += trainer.regress(&z);
            env.action_mask(&mut self.mask);
            self.ppo.act_mean_with_latent(&self.obs, &z_hat, &self.mask, &mut self.actions);
            env.step(&self.actions, &mut self.transition);
            trainer.mark_done(&self.transition.done);
        }
        total / steps.max(1) as f32
    }

    /// Deterministic (mean, masked) actions of the teacher for `env`'s current observations,
    /// normalised with the frozen statistics (scene rollouts and replays; `env` may have any
    /// number of envs).
    pub fn act_deterministic(&self, env: &mut impl VecEnv, actions: &mut [f32]) {
        let [d, p, a] = self.sizes;
        let n = env.num_envs();
        let (mut obs, mut privileged, mut mask) = (vec![0.0; n * d], vec![0.0; n * p], vec![0.0; n * a]);
        env.observe(&mut obs, &mut privileged);
        if let Some(nz) = &self.obs_normalizer {
            nz.normalize(&mut obs);
        }
        if let Some(nz) = &self.privileged_normalizer {
            nz.normalize(&mut privileged);
        }
        env.action_mask(&mut mask);
        self.ppo.act_mean(&obs, &privileged, &mask, actions);
    }

    /// Writes a checkpoint directory atomically: `dir.partial/` is filled, then renamed to `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        self.save_with(dir, |_| Ok(()))
    }

    /// [`Self::save`], with `extra` writing more files into the checkpoint before it is renamed.
    pub fn save_with(
        &self,
        dir: &Path,
        extra: impl FnOnce(&Path) -> Result<(), CheckpointError>,
    ) -> Result<(), CheckpointError> {
        write_dir_atomically(dir, |partial| {
            let invalid = |why: String| CheckpointError::Invalid { path: partial.to_path_buf(), why };
            self.ppo.model().clone().save_file(partial.join("model.bpk")).map_err(|e| invalid(e.to_string()))?;
            self.ppo.optimizer().to_record().save(partial.join("optim.bpk")).map_err(|e| invalid(e.to_string()))?;
            let state = LearnerState {
                format: FORMAT.into(),
                iteration: self.iteration,
                learning_rate: self.ppo.learning_rate,
                rng: self.ppo.rng.clone(),
                obs_normalizer: self.obs_normalizer.clone(),
                privileged_normalizer: self.privileged_normalizer.clone(),
                config: self.ppo.cfg.clone(),
                sizes: self.sizes,
            };
            crate::checkpoint::write_json(&partial.join("state.json"), &state)?;
            extra(partial)
        })
    }

    /// A runner for `num_envs` envs restored from a checkpoint (sizes and settings from its
    /// `state.json`), e.g. to run a trained policy.
    pub fn from_checkpoint(dir: &Path, num_envs: usize, device: Device) -> Result<Self, CheckpointError> {
        let state = read_state(dir)?;
        let [d, p, a] = state.sizes;
        let mut runner =
            Self::with_sizes(num_envs, [d, p, a], state.config.clone(), state.obs_normalizer.is_some(), 0, device);
        runner.load(dir)?;
        Ok(runner)
    }

    /// Restores weights, optimiser, learning rate, normalisers, iteration and random stream.
    pub fn load(&mut self, dir: &Path) -> Result<(), CheckpointError> {
        let invalid = |why: String| CheckpointError::Invalid { path: dir.to_path_buf(), why };
        let state = read_state(dir)?;
        if state.sizes != self.sizes {
            return Err(invalid(format!(
                "made for observation/privileged/action sizes {:?}, this learner has {:?}",
                state.sizes, self.sizes
            )));
        }
        let model =
            self.ppo.model().clone().try_load_file(dir.join("model.bpk")).map_err(|e| invalid(e.to_string()))?;
        let record = burn::optim::OptimizerRecord::load(dir.join("optim.bpk")).map_err(|e| invalid(e.to_string()))?;
        self.ppo.set_model(model);
        self.ppo.load_optimizer(record);
        self.ppo.learning_rate = state.learning_rate;
        self.ppo.rng = state.rng;
        self.obs_normalizer = state.obs_normalizer;
        self.privileged_normalizer = state.privileged_normalizer;
        self.iteration = state.iteration;
        // The env goes on from where the checkpoint left it: its observations were folded in.
        self.have_obs = false;
        self.fold_next = false;
        Ok(())
    }
}
