//! The history adaptation module φ (RMA; paper Fig. 2 at evaluation time): the last H policy
//! observations (proprioception, commands and the last action) → ẑ, trained by regression
//! ‖ẑ − sg(z)‖² on states visited by the policy acting with ẑ (DAgger-style), so the policy
//! runs without privileged inputs.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData, activation};
use serde::{Deserialize, Serialize};

use crate::modules::{Mlp, linear};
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
    embed: Linear,
    convs: Vec<Conv1d>,
    head: Linear,
}

/// φ: history `[batch, H, step]` → ẑ `[batch, latent]`.
#[derive(Module, Debug)]
pub struct AdaptationModule {
    mlp: Option<Mlp>,
    conv: Option<ConvHistory>,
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
        let e = activation::elu(c.embed.forward(history.reshape([b * h, s])), 1.0);
        let width = e.dims()[1];
        let mut x = e.reshape([b, h, width]).swap_dims(1, 2);
        for conv in &c.convs {
            x = activation::elu(conv.forward(x), 1.0);
        }
        let [_, ch, len] = x.dims();
        c.head.forward(x.reshape([b, ch * len]))
    }
}

/// φ, its optimiser and the per-env histories it reads.
pub struct AdaptationTrainer {
    module: Option<AdaptationModule>,
    optim: ModuleOptimizer,
    cfg: AdaptationConfig,
    /// `envs × H × step`, oldest first.
    history: Vec<f32>,
    envs: usize,
    step: usize,
    latent: usize,
    device: Device,
}

impl AdaptationTrainer {
    /// A trainer for `envs` envs whose observations have `step` values and latent `latent`.
    pub fn new(cfg: AdaptationConfig, envs: usize, step: usize, latent: usize, seed: u64, device: Device) -> Self {
        let mut rng = LearnerRng::new(seed);
        let module = AdaptationModule::new(&cfg, step, latent, &mut rng, &device);
        Self {
            module: Some(module),
            optim: AdamConfig::new().with_epsilon(1e-8).init(),
            history: vec![0.0; envs * cfg.history * step],
            cfg,
            envs,
            step,
            latent,
            device,
        }
    }

    /// φ (for export and eval).
    pub fn module(&self) -> &AdaptationModule {
        self.module.as_ref().expect("present outside a step")
    }

    /// Appends each env's newest observation; an env whose episode just began (`reset`)
    /// starts from an empty (zero) history.
    pub fn push(&mut self, obs: &[f32], reset: &[bool]) {
        let (h, s) = (self.cfg.history, self.step);
        for e in 0..self.envs {
            let hist = &mut self.history[e * h * s..(e + 1) * h * s];
            if reset[e] {
                hist.fill(0.0);
            }
            hist.copy_within(s.., 0);
            hist[(h - 1) * s..].copy_from_slice(&obs[e * s..(e + 1) * s]);
        }
    }

    fn history_tensor(&self, device: &Device) -> Tensor<3> {
        Tensor::from_data(TensorData::new(self.history.clone(), [self.envs, self.cfg.history, self.step]), device)
    }

    /// ẑ for every env from its current history (`envs × latent`).
    pub fn predict(&self) -> Vec<f32> {
        let device = self.device.clone().inner();
        self.module().valid().forward(self.history_tensor(&device)).into_data().try_to_vec::<f32>().expect("f32")
    }

    /// One regression step on ‖ẑ − sg(z)‖² over every env; returns the loss before the step.
    pub fn regress(&mut self, teacher: &[f32]) -> f32 {
        let z = Tensor::<2>::from_data(TensorData::new(teacher.to_vec(), [self.envs, self.latent]), &self.device);
        let z_hat = self.module().forward(self.history_tensor(&self.device));
        let loss = (z_hat - z).square().mean();
        let value = loss.clone().inner().into_data().try_to_vec::<f32>().expect("f32")[0];
        let grads = GradientsParams::from_grads(loss.backward(), self.module());
        let module = self.module.take().expect("present");
        self.module = Some(self.optim.step(self.cfg.learning_rate, module, grads));
        value
    }
}
