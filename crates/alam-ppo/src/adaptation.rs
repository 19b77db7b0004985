//! The history adaptation module φ (RMA; paper Fig. 2 at evaluation time): the last H policy
//! observations (proprioception, commands and the last action) → ẑ, trained by regression
//! ‖ẑ − sg(z)‖² on states visited by the policy acting with ẑ (DAgger-style), so the policy
//! runs without privileged inputs.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::checkpoint::{CheckpointError, read_json, write_dir_atomically, write_json};
use crate::modules::{Mlp, elu, linear};
use crate::rng::LearnerRng;

/// Architecture of φ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum AdaptationArch {
    /// An MLP over the flattened history (small; H = 10–20).
    Mlp {
        /// Hidden sizes.
        hidden: Vec<usize>,
    },
    /// RMA: each step embedded, then 1-D convolutions over time (k8 s4, k5 s1, k5 s1), then a
    /// linear head (H ≥ 40; the paper's setting is H = 50).
    Conv {
        /// Per-step embedding and channel width.
        channels: usize,
    },
}

/// Settings of the adaptation module and its training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptationConfig {
    /// History length H, policy steps.
    pub history: usize,
    /// Architecture.
    pub arch: AdaptationArch,
    /// Adam learning rate of the regression.
    pub learning_rate: f64,
}

impl Default for AdaptationConfig {
    fn default() -> Self {
        Self { history: 50, arch: AdaptationArch::Conv { channels: 32 }, learning_rate: 1e-3 }
    }
}

impl AdaptationConfig {
    /// Checks the history length fits the architecture.
    pub fn validate(&self) -> Result<(), String> {
        match &self.arch {
            AdaptationArch::Mlp { .. } if self.history == 0 => Err("adaptation.history must be ≥ 1".into()),
            AdaptationArch::Conv { .. } if self.history < 40 => {
                Err(format!("adaptation.history must be ≥ 40 for the conv architecture, got {}", self.history))
            }
            AdaptationArch::Conv { channels: 0 } => Err("adaptation.arch.channels must be ≥ 1".into()),
            _ => Ok(()),
        }
    }
}

/// The RMA-style temporal convolution encoder.
#[derive(Module, Debug)]
pub struct ConvHistory {
    /// Each step's embedding.
    pub embed: Linear,
    /// The temporal convolutions, input side first.
    pub convs: Vec<Conv1d>,
    /// The flattened convolution output → ẑ.
    pub head: Linear,
}

/// φ: history `[batch, H, step]` → ẑ `[batch, latent]`.
#[derive(Module, Debug)]
pub struct AdaptationModule {
    /// The flattened-history MLP, where that is the architecture.
    pub mlp: Option<Mlp>,
    /// The temporal convolution encoder, where that is the architecture.
    pub conv: Option<ConvHistory>,
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, rng: &mut LearnerRng, device: &Device) -> Conv1d {
    let mut c = Conv1dConfig::new(cin, cout, k).with_stride(stride).init(device);
    let bound = 1.0 / ((cin * k) as f64).sqrt();
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| ((2.0 * rng.uniform() - 1.0) * bound) as f32).collect() };
    c.weight =
        Param::from_tensor(Tensor::<3>::from_data(TensorData::new(draw(cout * cin * k), [cout, cin, k]), device));
    c.bias = Some(Param::from_tensor(Tensor::<1>::from_data(TensorData::new(draw(cout), [cout]), device)));
    c
}

impl AdaptationModule {
    /// A fresh φ for histories of `history` steps of `step` values each.
    pub fn new(cfg: &AdaptationConfig, step: usize, latent: usize, rng: &mut LearnerRng, device: &Device) -> Self {
        match &cfg.arch {
            AdaptationArch::Mlp { hidden } => {
                Self { mlp: Some(Mlp::new(cfg.history * step, hidden, latent, rng, device)), conv: None }
            }
            AdaptationArch::Conv { channels } => {
                let c = *channels;
                let l1 = (cfg.history - 8) / 4 + 1;
                let l3 = l1 - 8;
                Self {
                    mlp: None,
                    conv: Some(ConvHistory {
                        embed: linear(step, c, rng, device),
                        convs: vec![
                            conv(c, c, 8, 4, rng, device),
                            conv(c, c, 5, 1, rng, device),
                            conv(c, c, 5, 1, rng, device),
                        ],
                        head: linear(c * l3, latent, rng, device),
                    }),
                }
            }
        }
    }

    /// ẑ for a batch of histories `[batch, H, step]`.
    pub fn forward(&self, history: Tensor<3>) -> Tensor<2> {
        let [b, h, s] = history.dims();
        if let Some(mlp) = &self.mlp {
            return mlp.forward(history.reshape([b, h * s]));
        }
        let c = self.conv.as_ref().expect("one architecture is set");
        let e = elu(c.embed.forward(history.reshape([b * h, s])));
        let width = e.dims()[1];
        let mut x = e.reshape([b, h, width]).swap_dims(1, 2);
        for conv in &c.convs {
            x = elu(conv.forward(x));
        }
        let [_, ch, len] = x.dims();
        c.head.forward(x.reshape([b, ch * len]))
    }
}

/// The last H observations of every env, oldest first (`envs × H × step`), φ's input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsHistory {
    data: Vec<f32>,
    envs: usize,
    history: usize,
    step: usize,
}

impl ObsHistory {
    /// Empty (zero) histories of `history` steps of `step` values for `envs` envs.
    pub fn new(envs: usize, history: usize, step: usize) -> Self {
        Self { data: vec![0.0; envs * history * step], envs, history, step }
    }

    /// Appends each env's newest observation (`envs × step`); an env whose episode just began
    /// (`reset`) starts from an empty (zero) history.
    pub fn push(&mut self, obs: &[f32], reset: &[bool]) {
        let (h, s) = (self.history, self.step);
        for e in 0..self.envs {
            let hist = &mut self.data[e * h * s..(e + 1) * h * s];
            if reset[e] {
                hist.fill(0.0);
            }
            hist.copy_within(s.., 0);
            hist[(h - 1) * s..].copy_from_slice(&obs[e * s..(e + 1) * s]);
        }
    }

    /// The histories, `envs × H × step`, oldest first.
    pub fn values(&self) -> &[f32] {
        &self.data
    }

    /// Empties every history.
    pub fn clear(&mut self) {
        self.data.fill(0.0);
    }

    /// Takes `other`'s histories, which must be of the same shape.
    pub fn restore(&mut self, other: ObsHistory) -> Result<(), String> {
        let shape = |h: &ObsHistory| (h.envs, h.history, h.step, h.data.len());
        if shape(&other) != shape(self) {
            let ((e, h, s, _), (e2, h2, s2, _)) = (shape(&other), shape(self));
            return Err(format!("histories of {e} envs × {h} steps × {s} saved, {e2} × {h2} × {s2} here"));
        }
        *self = other;
        Ok(())
    }

    /// The histories as a `[envs, H, step]` tensor.
    pub fn tensor(&self, device: &Device) -> Tensor<3> {
        Tensor::from_data(TensorData::new(self.data.clone(), [self.envs, self.history, self.step]), device)
    }
}

/// What an adaptation checkpoint holds besides the weights and the optimiser.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct AdaptationState {
    format: String,
    iteration: u64,
    config: AdaptationConfig,
    step: usize,
    latent: usize,
}

const FORMAT: &str = "alam-adaptation-checkpoint-1";

/// Restores φ alone from a checkpoint directory (for running the policy), with its settings
/// and step size.
pub fn load_module(dir: &Path, device: &Device) -> Result<(AdaptationModule, AdaptationConfig), CheckpointError> {
    let state = read_state(dir)?;
    let mut rng = LearnerRng::new(0);
    let module = AdaptationModule::new(&state.config, state.step, state.latent, &mut rng, device)
        .try_load_file(dir.join("module.bpk"))
        .map_err(|e| CheckpointError::Invalid { path: dir.join("module.bpk"), why: e.to_string() })?;
    Ok((module, state.config))
}

fn read_state(dir: &Path) -> Result<AdaptationState, CheckpointError> {
    let state: AdaptationState = read_json(&dir.join("state.json"))?;
    if state.format != FORMAT {
        return Err(CheckpointError::Invalid {
            path: dir.join("state.json"),
            why: format!("format `{}`, expected `{FORMAT}`", state.format),
        });
    }
    Ok(state)
}

/// φ, its optimiser and the per-env histories it reads.
pub struct AdaptationTrainer {
    module: Option<AdaptationModule>,
    optim: ModuleOptimizer,
    cfg: AdaptationConfig,
    history: ObsHistory,
    /// Envs whose next observation begins a new episode.
    fresh: Vec<bool>,
    envs: usize,
    step: usize,
    latent: usize,
    device: Device,
    /// Completed training iterations (kept in checkpoints).
    pub iteration: u64,
}

impl AdaptationTrainer {
    /// A trainer for `envs` envs whose observations have `step` values and latent `latent`.
    pub fn new(cfg: AdaptationConfig, envs: usize, step: usize, latent: usize, seed: u64, device: Device) -> Self {
        let mut rng = LearnerRng::new(seed);
        let module = AdaptationModule::new(&cfg, step, latent, &mut rng, &device);
        Self {
            module: Some(module),
            optim: AdamConfig::new().with_epsilon(1e-8).init(),
            history: ObsHistory::new(envs, cfg.history, step),
            fresh: vec![true; envs],
            cfg,
            envs,
            step,
            latent,
            device,
            iteration: 0,
        }
    }

    /// φ (for export and eval).
    pub fn module(&self) -> &AdaptationModule {
        self.module.as_ref().expect("present outside a step")
    }

    /// The settings.
    pub fn config(&self) -> &AdaptationConfig {
        &self.cfg
    }

    /// Appends each env's newest observation; an env marked done since its last observation
    /// starts from an empty (zero) history.
    pub fn push_observation(&mut self, obs: &[f32]) {
        self.history.push(obs, &self.fresh);
        self.fresh.fill(false);
    }

    /// Marks the envs whose episode ended (their next observation starts a new history).
    pub fn mark_done(&mut self, done: &[bool]) {
        for (f, &d) in self.fresh.iter_mut().zip(done) {
            *f |= d;
        }
    }

    /// Every env's history and whether its next observation begins a new one.
    pub fn histories(&self) -> (ObsHistory, Vec<bool>) {
        (self.history.clone(), self.fresh.clone())
    }

    /// Goes on from [`Self::histories`] of a trainer for as many envs.
    pub fn restore_histories(&mut self, history: ObsHistory, fresh: Vec<bool>) -> Result<(), String> {
        if fresh.len() != self.fresh.len() {
            return Err(format!("{} envs saved, {} here", fresh.len(), self.fresh.len()));
        }
        self.history.restore(history)?;
        self.fresh = fresh;
        Ok(())
    }

    /// ẑ for every env from its current history (`envs × latent`).
    pub fn predict(&self) -> Vec<f32> {
        let device = self.device.clone().inner();
        self.module().valid().forward(self.history.tensor(&device)).into_data().try_to_vec::<f32>().expect("f32")
    }

    /// One regression step on ‖ẑ − sg(z)‖² over every env; returns the loss before the step.
    pub fn regress(&mut self, teacher: &[f32]) -> f32 {
        let z = Tensor::<2>::from_data(TensorData::new(teacher.to_vec(), [self.envs, self.latent]), &self.device);
        let z_hat = self.module().forward(self.history.tensor(&self.device));
        let loss = (z_hat - z).square().mean();
        let value = loss.clone().inner().into_data().try_to_vec::<f32>().expect("f32")[0];
        let grads = GradientsParams::from_grads(loss.backward(), self.module());
        let module = self.module.take().expect("present");
        self.module = Some(self.optim.step(self.cfg.learning_rate, module, grads));
        value
    }

    /// Writes φ, its optimiser and the iteration to `dir`, atomically.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        self.save_with(dir, |_| Ok(()))
    }

    /// [`Self::save`], with `extra` writing more files into it before it is renamed.
    pub fn save_with(
        &self,
        dir: &Path,
        extra: impl FnOnce(&Path) -> Result<(), CheckpointError>,
    ) -> Result<(), CheckpointError> {
        write_dir_atomically(dir, |partial| {
            let invalid = |why: String| CheckpointError::Invalid { path: partial.to_path_buf(), why };
            self.module().clone().save_file(partial.join("module.bpk")).map_err(|e| invalid(e.to_string()))?;
            self.optim.to_record().save(partial.join("optim.bpk")).map_err(|e| invalid(e.to_string()))?;
            let state = AdaptationState {
                format: FORMAT.into(),
                iteration: self.iteration,
                config: self.cfg.clone(),
                step: self.step,
                latent: self.latent,
            };
            write_json(&partial.join("state.json"), &state)?;
            extra(partial)
        })
    }

    /// Restores φ, its optimiser and the iteration from `dir`.
    pub fn load(&mut self, dir: &Path) -> Result<(), CheckpointError> {
        let invalid = |why: String| CheckpointError::Invalid { path: dir.to_path_buf(), why };
        let state = read_state(dir)?;
        if state.config != self.cfg || state.step != self.step || state.latent != self.latent {
            return Err(invalid(format!(
                "made for {:?} with step {} and latent {}, this trainer has {:?}, {}, {}",
                state.config, state.step, state.latent, self.cfg, self.step, self.latent
            )));
        }
        let module = self.module().clone().try_load_file(dir.join("module.bpk")).map_err(|e| invalid(e.to_string()))?;
        let record = burn::optim::OptimizerRecord::load(dir.join("optim.bpk")).map_err(|e| invalid(e.to_string()))?;
        self.module = Some(module);
        self.optim = AdamConfig::new().with_epsilon(1e-8).init().load_record(record);
        self.iteration = state.iteration;
        Ok(())
    }
}
