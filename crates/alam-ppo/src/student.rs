//! The deployed locomotion policy (paper Fig. 2, evaluation): the frozen actor running on ẑ
//! from the history adaptation module instead of the privileged encoder's z, so it needs no
//! privileged inputs. Stage 3 trains on top of it; eval, play and export run it.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

use crate::adaptation::{AdaptationModule, ObsHistory, load_module};
use crate::checkpoint::CheckpointError;
use crate::modules::ActorCritic;
use crate::normalizer::Normalizer;
use crate::runner::Runner;

/// A frozen actor, its observation normaliser and φ with per-env observation histories.
pub struct Student {
    actor: ActorCritic,
    adaptation: AdaptationModule,
    normalizer: Option<Normalizer>,
    history: ObsHistory,
    history_len: usize,
    obs_size: usize,
    actions: usize,
    normalized: Vec<f32>,
    device: Device,
}

impl Student {
    /// Loads the locomotion policy from a PPO checkpoint and φ from an adaptation checkpoint,
    /// for `envs` envs, on the CPU (inference device).
    pub fn from_checkpoints(locomotion: &Path, adaptation: &Path, envs: usize) -> Result<Self, CheckpointError> {
        let runner = Runner::from_checkpoint(locomotion, 1, Device::flex().autodiff())?;
        let device = Device::flex();
        let (module, cfg) = load_module(adaptation, &device)?;
        let [obs_size, _, actions] = runner.sizes();
        Ok(Self {
            actor: runner.ppo.model().valid(),
            adaptation: module,
            normalizer: runner.obs_normalizer.clone(),
            history: ObsHistory::new(envs, cfg.history, obs_size),
            history_len: cfg.history,
            obs_size,
            actions,
            normalized: vec![0.0; envs * obs_size],
            device,
        })
    }

    /// The actor-critic (its actor runs here; the critic is kept for completeness).
    pub fn actor_critic(&self) -> &ActorCritic {
        &self.actor
    }

    /// φ.
    pub fn adaptation(&self) -> &AdaptationModule {
        &self.adaptation
    }

    /// The observation normaliser (None: observations enter raw).
    pub fn normalizer(&self) -> Option<&Normalizer> {
        self.normalizer.as_ref()
    }

    /// History length H.
    pub fn history_len(&self) -> usize {
        self.history_len
    }

    /// Observation size.
    pub fn obs_size(&self) -> usize {
        self.obs_size
    }

    /// Empties every env's history.
    pub fn clear(&mut self) {
        self.history.clear();
    }

    /// Every env's observation history (φ's input).
    pub fn history(&self) -> &ObsHistory {
        &self.history
    }

    /// Goes on from [`Self::history`] of a student for as many envs.
    pub fn restore_history(&mut self, history: ObsHistory) -> Result<(), String> {
        self.history.restore(history)
    }

    /// Mean actions (masked) from raw observations (`envs × obs`); `reset` marks the envs whose
    /// episode just began, whose histories start empty.
    pub fn act(&mut self, obs: &[f32], reset: &[bool], mask: &[f32], actions: &mut [f32]) {
        self.normalized.copy_from_slice(obs);
        if let Some(nz) = &self.normalizer {
            nz.normalize(&mut self.normalized);
        }
        self.history.push(&self.normalized, reset);
        let rows = obs.len() / self.obs_size;
        let z_hat = self.adaptation.forward(self.history.tensor(&self.device));
        let x = Tensor::<2>::from_data(TensorData::new(self.normalized.clone(), [rows, self.obs_size]), &self.device);
        let mu = self.actor.actor_with_latent(x, z_hat).into_data().try_to_vec::<f32>().expect("f32");
        for (i, m) in mu.into_iter().enumerate() {
            actions[i] = m * mask[i];
        }
        debug_assert_eq!(actions.len(), rows * self.actions);
    }
}
