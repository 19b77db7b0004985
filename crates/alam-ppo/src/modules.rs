//! Networks: MLPs with ELU, the Gaussian actor-critic with a state-independent std, and the
//! privileged encoder μ_pr (paper Fig. 2).

use alam_kernels::Products;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};

use crate::rng::LearnerRng;

/// A linear layer initialised as PyTorch's default (U(−1/√in, 1/√in) for weight and bias),
/// drawn from our own stream so the same seed gives the same network.
pub(crate) fn linear(input: usize, output: usize, rng: &mut LearnerRng, device: &Device) -> Linear {
    let k = 1.0 / (input as f64).sqrt();
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| ((2.0 * rng.uniform() - 1.0) * k) as f32).collect() };
    let weight = Tensor::<2>::from_data(TensorData::new(draw(input * output), [input, output]), device);
    let bias = Tensor::<1>::from_data(TensorData::new(draw(output), [output]), device);
    Linear { weight: Param::from_tensor(weight), bias: Some(Param::from_tensor(bias)) }
}

/// ELU (α = 1), fused into one pass each way on the CPU backend ([`alam_kernels::elu`]). burn's own
/// `elu` is not used: its backward evaluates exp(x) on positive inputs too, overflows past
/// x ≈ 88 and turns the gradient into NaN (inf × 0).
pub fn elu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    alam_kernels::elu(x)
}

/// A multilayer perceptron with ELU between layers and a linear output.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// The linear layers, input first (ELU between consecutive ones).
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// Layers `input → hidden… → output`.
    pub fn new(input: usize, hidden: &[usize], output: usize, rng: &mut LearnerRng, device: &Device) -> Self {
        let mut sizes = vec![input];
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        Self { layers: sizes.windows(2).map(|w| linear(w[0], w[1], rng, device)).collect() }
    }

    /// Applies the network to a batch `[rows, input]`, its products in f32.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_in(x, Products::F32)
    }

    /// Applies the network to a batch `[rows, input]`, its products (and their backward) as
    /// `products` says.
    pub fn forward_in(&self, x: Tensor<2>, products: Products) -> Tensor<2> {
        alam_kernels::mlp(x, &self.layers, products)
    }
}

/// Actor and critic on the same input (paper §4.1), a learnable log std per action, and an
/// optional privileged encoder whose latent z is appended to the input.
#[derive(Module, Debug)]
pub struct ActorCritic {
    /// Policy mean network.
    pub actor: Mlp,
    /// Value network.
    pub critic: Mlp,
    /// log σ, state-independent.
    pub log_std: Param<Tensor<1>>,
    /// μ_pr: privileged vector → z (None without privileged input).
    pub encoder: Option<Mlp>,
}

/// Sizes of an [`ActorCritic`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Actor hidden sizes (paper: [512, 256, 128]).
    pub actor_hidden: Vec<usize>,
    /// Critic hidden sizes.
    pub critic_hidden: Vec<usize>,
    /// Encoder hidden sizes.
    pub encoder_hidden: Vec<usize>,
    /// Latent size of z (0: no encoder even with privileged input).
    pub latent: usize,
    /// Initial action std.
    pub init_std: f32,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            encoder_hidden: vec![64, 32],
            latent: 16,
            init_std: 1.0,
        }
    }
}

impl ActorCritic {
    /// A fresh network for `obs` inputs, `privileged` privileged inputs and `actions` outputs.
    pub fn new(
        cfg: &NetworkConfig,
        obs: usize,
        privileged: usize,
        actions: usize,
        rng: &mut LearnerRng,
        device: &Device,
    ) -> Self {
        let use_encoder = privileged > 0 && cfg.latent > 0;
        let input = obs + if use_encoder { cfg.latent } else { 0 };
        Self {
            actor: Mlp::new(input, &cfg.actor_hidden, actions, rng, device),
            critic: Mlp::new(input, &cfg.critic_hidden, 1, rng, device),
            log_std: Param::from_tensor(Tensor::ones([actions], device).mul_scalar(cfg.init_std.ln())),
            encoder: use_encoder.then(|| Mlp::new(privileged, &cfg.encoder_hidden, cfg.latent, rng, device)),
        }
    }

    /// The policy input: observations, with z = μ_pr(privileged) appended when there is an encoder.
    pub fn input(&self, obs: Tensor<2>, privileged: Option<Tensor<2>>, products: Products) -> Tensor<2> {
        match (&self.encoder, privileged) {
            (Some(enc), Some(p)) => Tensor::cat(vec![obs, enc.forward_in(p, products)], 1),
            _ => obs,
        }
    }

    /// Action means from observations and a given latent (the student's ẑ instead of z).
    pub fn actor_with_latent(&self, obs: Tensor<2>, latent: Tensor<2>) -> Tensor<2> {
        self.actor.forward(Tensor::cat(vec![obs, latent], 1))
    }

    /// Action means only (no critic).
    pub fn actor_forward(&self, obs: Tensor<2>, privileged: Option<Tensor<2>>, products: Products) -> Tensor<2> {
        self.actor.forward_in(self.input(obs, privileged, products), products)
    }

    /// Action means and values for a batch.
    pub fn forward(&self, obs: Tensor<2>, privileged: Option<Tensor<2>>, products: Products) -> (Tensor<2>, Tensor<2>) {
        let x = self.input(obs, privileged, products);
        (self.actor.forward_in(x.clone(), products), self.critic.forward_in(x, products))
    }
}
