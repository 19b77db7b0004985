//! A trained run's policies loaded for use: eval, play and export read them from here.

use std::path::Path;

use alam_ppo::student::Student;
use alam_ppo::{CheckpointError, Runner};
use burn::tensor::Device;

use crate::config::TrainConfig;
use crate::run::{RunDir, Stage};

/// Errors of loading a trained run.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The run lacks a stage or its config.
    #[error("{0}")]
    Run(String),
    /// A checkpoint could not be read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// The two trained policies of a run, ready to run or export.
pub struct TrainedPolicies {
    /// The locomotion policy on ẑ.
    pub locomotion: Student,
    /// The manipulation & base-command policy (its runner holds the normaliser).
    pub manipulation: Runner,
    /// The run's config.
    pub config: TrainConfig,
}

impl TrainedPolicies {
    /// Loads a finished run's policies for `envs` envs.
    pub fn load(run: &RunDir, envs: usize) -> Result<Self, LoadError> {
        let config = run.config().map_err(|e| LoadError::Run(e.to_string()))?;
        let need = |stage| run.require_final(stage).map_err(LoadError::Run);
        let locomotion = Student::from_checkpoints(&need(Stage::Locomotion)?, &need(Stage::Adaptation)?, envs)?;
        let manipulation = Runner::from_checkpoint(&need(Stage::Manipulation)?, envs, Device::flex().autodiff())?;
        Ok(Self { locomotion, manipulation, config })
    }
}

/// A PPO stage's policy (e.g. stage 1's teacher, on privileged observations) from its
/// checkpoint `dir`, for `envs` envs.
pub fn load_runner(dir: &Path, envs: usize) -> Result<Runner, CheckpointError> {
    Runner::from_checkpoint(dir, envs, Device::flex().autodiff())
}

/// Mean actions of a policy without privileged inputs from raw observations.
pub fn mean_actions(runner: &Runner, obs: &[f32], actions: &mut [f32]) {
    let mut x = obs.to_vec();
    if let Some(nz) = &runner.obs_normalizer {
        nz.normalize(&mut x);
    }
    let ones = vec![1.0; actions.len()];
    runner.ppo.act_mean(&x, &[], &ones, actions);
}
