//! Proximal policy optimisation (rsl_rl's `algorithms/ppo.py`): acting, the clipped surrogate
//! and value losses, the KL-adaptive learning rate and the global gradient-norm clip.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::modules::{ActorCritic, NetworkConfig};
use crate::rng::LearnerRng;
use crate::storage::Rollout;
use crate::symmetry::{NormalisedSymmetry, SymmetryConfig};
use alam_kernels::{Products, amx};

/// What the PPO update's matrix products compute in (a setting; [`Matmul::products`] is what
/// it gives on this CPU).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matmul {
    /// f32 operands and sums (gemm's AVX-512 / AVX2 kernels).
    #[default]
    F32,
    /// Operands rounded to bf16, f32 sums, on Intel AMX (mixed precision); needs AMX-BF16.
    Bf16,
    /// bf16 where the CPU has AMX-BF16, f32 elsewhere.
    Auto,
}

impl Matmul {
    /// The products this setting gives on this CPU (`Bf16` without AMX-BF16 gives f32:
    /// callers refuse that setting first, with [`Matmul::check`]).
    pub fn products(self) -> Products {
        if self != Matmul::F32 && amx::available() { Products::Bf16 } else { Products::F32 }
    }

    /// An error naming `key` where `Bf16` is asked of a CPU without AMX-BF16.
    pub fn check(self, key: &str) -> Result<(), String> {
        if self == Matmul::Bf16 && !amx::available() {
            return Err(format!(
                "{key} = \"bf16\" needs a CPU with AMX-BF16 (Intel Xeon 4th generation or later), which this one is not; use \"auto\" or \"f32\""
            ));
        }
        Ok(())
    }
}

/// PPO settings (defaults: rsl_rl's, REFERENCE.md §3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Steps per env per iteration.
    pub steps_per_env: usize,
    /// Epochs over each rollout.
    pub epochs: usize,
    /// Mini-batches per epoch.
    pub mini_batches: usize,
    /// Ratio clip ε (also the value clip).
    pub clip: f32,
    /// Discount γ.
    pub gamma: f32,
    /// GAE λ.
    pub lambda: f32,
    /// Value loss coefficient.
    pub value_coef: f32,
    /// Entropy coefficient.
    pub entropy_coef: f32,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// Target KL of the adaptive learning rate (0 disables adaptation).
    pub desired_kl: f32,
    /// Learning-rate bounds of the adaptation.
    pub lr_bounds: [f64; 2],
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
    /// The update's matrix products: `f32`, `bf16` (bf16 operands and f32 sums on Intel AMX, as
    /// mixed-precision training on GPUs) or `auto` (bf16 where the CPU has AMX-BF16). Acting
    /// in the rollout ([`Ppo::act`], [`Ppo::values`]) multiplies the same way; evaluation's
    /// deterministic actions always in f32.
    pub matmul: Matmul,
    /// Networks.
    pub network: NetworkConfig,
    /// Use of the env's left–right symmetry in the update (default: none).
    pub symmetry: SymmetryConfig,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            steps_per_env: 24,
            epochs: 5,
            mini_batches: 4,
            clip: 0.2,
            gamma: 0.99,
            lambda: 0.95,
            value_coef: 1.0,
            entropy_coef: 0.01,
            learning_rate: 1e-3,
            desired_kl: 0.01,
            lr_bounds: [1e-5, 1e-2],
            max_grad_norm: 1.0,
            matmul: Matmul::F32,
            network: NetworkConfig::default(),
            symmetry: SymmetryConfig::default(),
        }
    }
}

/// Losses and statistics of one update, averaged over its mini-batches.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss.
    pub policy_loss: f32,
    /// Clipped value loss.
    pub value_loss: f32,
    /// Mean entropy of the policy (unmasked dimensions).
    pub entropy: f32,
    /// Mean KL(old ‖ new) per mini-batch.
    pub kl: f32,
    /// Mean squared asymmetry ‖μ(M_s s) − M_a μ(s)‖² per action value (0 without symmetry).
    pub mirror_loss: f32,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean action std.
    pub action_std: f32,
    /// Seconds in the forward pass and loss (all mini-batches).
    pub forward_seconds: f64,
    /// Seconds in the backward pass and the gradient clip.
    pub backward_seconds: f64,
    /// Seconds in the optimiser step.
    pub optimizer_seconds: f64,
    /// Mini-batches whose gradient was not finite, so no step was taken.
    pub skipped_steps: u32,
}

/// One mini-batch's tensors on the autodiff device.
struct MiniBatch {
    obs: Tensor<2>,
    privileged: Option<Tensor<2>>,
    act: Tensor<2>,
    mask: Tensor<2>,
    old_lp: Tensor<2>,
    adv: Tensor<2>,
    ret: Tensor<2>,
    old_v: Tensor<2>,
}

/// Where [`Ppo::act`] writes, per row: actions, log-probabilities, means and values.
pub struct ActOutput<'a> {
    /// Sampled actions (masked), `rows × actions`.
    pub actions: &'a mut [f32],
    /// log π(a|s), `rows`.
    pub log_probs: &'a mut [f32],
    /// Action means (masked), `rows × actions`.
    pub means: &'a mut [f32],
    /// V(s), `rows`.
    pub values: &'a mut [f32],
}

/// PPO state: the network, its optimiser, the learning rate and the learner's random stream.
pub struct Ppo {
    /// The actor-critic (autodiff device); None only inside an optimiser step.
    model: Option<ActorCritic>,
    optim: ModuleOptimizer,
    /// Current learning rate.
    pub learning_rate: f64,
    /// Settings.
    pub cfg: PpoConfig,
    /// Random stream of action noise and mini-batch order.
    pub rng: LearnerRng,
    device: Device,
    obs: usize,
    privileged: usize,
    actions: usize,
}

const LOG_SQRT_2PI: f32 = 0.918_938_5;

/// Rows per parallel task of the update's gathers and sums: fixed, so that sums add the same
/// parts in the same order on any thread count.
const ROWS_PER_TASK: usize = 512;

/// Rows `rows` of `src` (rows of `w` values), in that order.
fn gather_rows(src: &[f32], w: usize, rows: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() * w);
    if w > 0 {
        let dst = &mut out.spare_capacity_mut()[..rows.len() * w];
        dst.par_chunks_mut(ROWS_PER_TASK * w).zip(rows.par_chunks(ROWS_PER_TASK)).for_each(|(dst, rows)| {
            for (d, &i) in dst.chunks_exact_mut(w).zip(rows) {
                for (d, &v) in d.iter_mut().zip(&src[i * w..(i + 1) * w]) {
                    d.write(v);
                }
            }
        });
        // SAFETY: the tasks wrote all `rows.len() · w` elements.
        unsafe { out.set_len(rows.len() * w) };
    }
    out
}

/// Σ over rows of KL(old ‖ new) between diagonal Gaussians over the unmasked actions (means
/// `[rows, a]`, one std per action).
fn sum_kl(old_mu: &[f32], new_mu: &[f32], old_std: &[f32], new_std: &[f32], mask: &[f32]) -> f64 {
    let a = old_std.len();
    let parts: Vec<f64> = (
        old_mu.par_chunks(ROWS_PER_TASK * a),
        new_mu.par_chunks(ROWS_PER_TASK * a),
        mask.par_chunks(ROWS_PER_TASK * a),
    )
        .into_par_iter()
        .map(|(old_mu, new_mu, mask)| {
            let mut kl = 0.0f64;
            for (i, &m) in mask.iter().enumerate() {
                if m != 0.0 {
                    let k = i % a;
                    let (s0, s1) = (old_std[k] as f64, new_std[k] as f64);
                    let dm = (old_mu[i] - new_mu[i]) as f64;
                    kl += (s1 / s0).ln() + (s0 * s0 + dm * dm) / (2.0 * s1 * s1) - 0.5;
                }
            }
            kl
        })
        .collect();
    parts.iter().sum()
}

fn tensor2(data: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// log π(a|s) of a diagonal Gaussian over the unmasked dimensions, per row `[rows, 1]`.
///
/// Locomotion action selection (§3.2.3): the mean is multiplied by the mask, so masked
/// dimensions add nothing to log π and their mean and log σ receive exactly zero gradient.
pub fn masked_log_prob(mu: Tensor<2>, log_std: Tensor<1>, act: Tensor<2>, mask: Tensor<2>) -> Tensor<2> {
    let mu = mu * mask.clone();
    let log_std = log_std.unsqueeze::<2>();
    let inv_var = log_std.clone().mul_scalar(-2.0).exp();
    let per_dim = (act - mu).square().mul(inv_var).mul_scalar(-0.5) - log_std - LOG_SQRT_2PI;
    (per_dim * mask).sum_dim(1)
}

/// Sums the squares of every float gradient of a module (for the global norm clip).
struct GradNorm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for GradNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.sum += to_vec(g.square().sum()).first().copied().unwrap_or(0.0) as f64;
        }
    }
}

/// Multiplies every gradient by a factor.
struct GradScale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for GradScale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register::<D>(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// Rescales `grads` so their global L2 norm is at most `max_norm`; returns the norm before.
pub fn clip_global_grad_norm<M: Module>(model: &M, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let mut norm = GradNorm { grads, sum: 0.0 };
    model.visit(&mut norm);
    let total = norm.sum.sqrt() as f32;
    if total > max_norm {
        let mut scale = GradScale { grads, factor: max_norm / (total + 1e-6) };
        model.visit(&mut scale);
    }
    total
}

impl Ppo {
    /// A fresh learner for the given sizes on `device` (an autodiff device).
    pub fn new(cfg: PpoConfig, obs: usize, privileged: usize, actions: usize, seed: u64, device: Device) -> Self {
        let mut rng = LearnerRng::new(seed);
        let model = ActorCritic::new(&cfg.network, obs, privileged, actions, &mut rng, &device);
        Self {
            model: Some(model),
            optim: Self::fresh_optimizer(),
            learning_rate: cfg.learning_rate,
            cfg,
            rng,
            device,
            obs,
            privileged,
            actions,
        }
    }

    /// Adam with PyTorch's ε (burn's default ε is 1e-5).
    fn fresh_optimizer() -> ModuleOptimizer {
        AdamConfig::new().with_epsilon(1e-8).init()
    }

    /// The actor-critic.
    pub fn model(&self) -> &ActorCritic {
        self.model.as_ref().expect("the model is only absent inside an optimiser step")
    }

    /// Replaces the actor-critic (checkpoint loading).
    pub fn set_model(&mut self, model: ActorCritic) {
        self.model = Some(model);
    }

    /// The optimiser (its state goes into checkpoints).
    pub fn optimizer(&self) -> &ModuleOptimizer {
        &self.optim
    }

    /// Replaces the optimiser state from a checkpoint record.
    pub fn load_optimizer(&mut self, record: burn::optim::OptimizerRecord) {
        self.optim = Self::fresh_optimizer().load_record(record);
    }

    /// Current action std per dimension.
    pub fn action_std(&self) -> Vec<f32> {
        to_vec(self.model().log_std.val().exp())
    }

    /// Lowers every action std above `max_std` to it (the others and the optimiser state
    /// stay): the projection step of an annealed exploration noise.
    pub fn cap_action_std(&mut self, max_std: f32) {
        let mut model = self.model.take().expect("the model is only absent inside an optimiser step");
        let cap = max_std.ln();
        model.log_std = model.log_std.map(|t| t.clamp_max(cap).detach().require_grad());
        self.model = Some(model);
    }

    fn privileged_tensor(&self, data: &[f32], rows: usize, device: &Device) -> Option<Tensor<2>> {
        (self.privileged > 0 && self.model().encoder.is_some())
            .then(|| tensor2(data.to_vec(), rows, self.privileged, device))
    }

    /// Samples actions for a batch of (normalised) observations: a = (μ + σ·ε) ⊙ mask. Writes
    /// actions, their log-probabilities over the unmasked dimensions, the means and values.
    /// The products run as the update's ([`PpoConfig::matmul`]), so the means and values are
    /// those the update computes before its first step.
    pub fn act(&mut self, obs: &[f32], privileged: &[f32], mask: &[f32], out: ActOutput) {
        let ActOutput { actions, log_probs, means, values } = out;
        let rows = obs.len() / self.obs;
        let (mu, v) = self.rollout_forward(obs, privileged);
        let mu = to_vec(mu);
        let std = self.action_std();
        let log_std: Vec<f32> = std.iter().map(|s| s.ln()).collect();
        values.copy_from_slice(&to_vec(v));
        let a = self.actions;
        for r in 0..rows {
            let mut lp = 0.0;
            for k in 0..a {
                let i = r * a + k;
                let m = mask[i];
                let mean = mu[i] * m;
                let act = (mean + std[k] * self.rng.normal()) * m;
                means[i] = mean;
                actions[i] = act;
                if m != 0.0 {
                    let z = (act - mean) / std[k];
                    lp += -0.5 * z * z - log_std[k] - LOG_SQRT_2PI;
                }
            }
            log_probs[r] = lp;
        }
    }

    /// Deterministic actions (the mean, masked) for evaluation.
    pub fn act_mean(&self, obs: &[f32], privileged: &[f32], mask: &[f32], actions: &mut [f32]) {
        let rows = obs.len() / self.obs;
        let valid = self.model().valid();
        let device = self.device.clone().inner();
        let p = self.privileged_tensor(privileged, rows, &device);
        let mu = valid.actor_forward(tensor2(obs.to_vec(), rows, self.obs, &device), p, Products::F32);
        for (i, m) in to_vec(mu).into_iter().enumerate() {
            actions[i] = m * mask[i];
        }
    }

    /// The teacher's latent z = μ_pr(privileged), `rows × latent` (empty without an encoder).
    pub fn teacher_latent(&self, privileged: &[f32]) -> Vec<f32> {
        let Some(enc) = self.model().encoder.as_ref() else { return Vec::new() };
        let rows = privileged.len() / self.privileged.max(1);
        let device = self.device.clone().inner();
        to_vec(enc.valid().forward(tensor2(privileged.to_vec(), rows, self.privileged, &device)))
    }

    /// Mean actions (masked) with `latent` in place of the encoder's z: the policy running on
    /// the adaptation module's ẑ.
    pub fn act_mean_with_latent(&self, obs: &[f32], latent: &[f32], mask: &[f32], actions: &mut [f32]) {
        let rows = obs.len() / self.obs;
        let device = self.device.clone().inner();
        let z = tensor2(latent.to_vec(), rows, latent.len() / rows.max(1), &device);
        let mu = self.model().valid().actor_with_latent(tensor2(obs.to_vec(), rows, self.obs, &device), z);
        for (i, m) in to_vec(mu).into_iter().enumerate() {
            actions[i] = m * mask[i];
        }
    }

    /// V(s) for a batch (used to bootstrap the rollout's last step), in the update's precision.
    pub fn values(&self, obs: &[f32], privileged: &[f32]) -> Vec<f32> {
        to_vec(self.rollout_forward(obs, privileged).1)
    }

    /// Means and values for a batch, without autodiff, with the update's products.
    fn rollout_forward(&self, obs: &[f32], privileged: &[f32]) -> (Tensor<2>, Tensor<2>) {
        let rows = obs.len() / self.obs;
        let valid = self.model().valid();
        let device = self.device.clone().inner();
        let p = self.privileged_tensor(privileged, rows, &device);
        valid.forward(tensor2(obs.to_vec(), rows, self.obs, &device), p, self.cfg.matmul.products())
    }

    /// PPO's clipped surrogate, clipped value loss and entropy on one mini-batch, and the
    /// masked action means.
    fn losses(&self, b: MiniBatch) -> (Tensor<1>, Tensor<1>, Tensor<1>, Tensor<2>) {
        let (mu, v) = self.model().forward(b.obs, b.privileged, self.cfg.matmul.products());
        let log_std = self.model().log_std.val();
        let log_prob = masked_log_prob(mu.clone(), log_std.clone(), b.act, b.mask.clone());
        let entropy = ((log_std.unsqueeze::<2>() + 0.5 + LOG_SQRT_2PI) * b.mask.clone()).sum_dim(1).mean();
        let mu = mu * b.mask;
        let ratio = (log_prob - b.old_lp).exp();
        let surrogate = b.adv.clone().neg() * ratio.clone();
        let clipped = b.adv.neg() * ratio.clamp(1.0 - self.cfg.clip, 1.0 + self.cfg.clip);
        let policy_loss = surrogate.max_pair(clipped).mean();
        let v_clipped = b.old_v.clone() + (v.clone() - b.old_v).clamp(-self.cfg.clip, self.cfg.clip);
        let value_loss = (v - b.ret.clone()).square().max_pair((v_clipped - b.ret).square()).mean();
        (policy_loss, value_loss, entropy, mu)
    }

    /// The PPO update over a rollout whose returns and advantages are computed. With
    /// `symmetry` (the env's mirror on the rollout's normalised inputs) the update uses it as
    /// [`PpoConfig::symmetry`] says; without it, it does not.
    pub fn update(&mut self, ro: &Rollout, symmetry: Option<&NormalisedSymmetry>) -> UpdateStats {
        let sym_cfg = self.cfg.symmetry.clone();
        let symmetry = symmetry.filter(|_| sym_cfg.active());
        let n = ro.len();
        let batch = n / self.cfg.mini_batches.max(1);
        let (d, pd, a) = (self.obs, self.privileged, self.actions);
        let old_std = self.action_std();
        let mut stats = UpdateStats::default();
        let mut count = 0;
        for _ in 0..self.cfg.epochs {
            let order = self.rng.permutation(n);
            for mb in order.chunks(batch).filter(|c| c.len() == batch) {
                let gather = |src: &[f32], w: usize| gather_rows(src, w, mb);
                let t_forward = std::time::Instant::now();
                let dev = &self.device;
                let rows = mb.len();
                let use_privileged = pd > 0 && self.model().encoder.is_some();
                let (obs, privileged) =
                    (gather(&ro.obs, d), if use_privileged { gather(&ro.privileged, pd) } else { vec![] });
                let (act, mask_v) = (gather(&ro.actions, a), gather(&ro.masks, a));
                let column = |src: &[f32]| tensor2(gather(src, 1), rows, 1, dev);
                let (old_lp, adv, ret, old_v) =
                    (column(&ro.log_probs), column(&ro.advantages), column(&ro.returns), column(&ro.values));
                let old_mu = gather(&ro.means, a);
                let batch = |obs: &[f32], privileged: &[f32], act: &[f32], mask: &[f32]| MiniBatch {
                    obs: tensor2(obs.to_vec(), rows, d, dev),
                    privileged: use_privileged.then(|| tensor2(privileged.to_vec(), rows, pd, dev)),
                    act: tensor2(act.to_vec(), rows, a, dev),
                    mask: tensor2(mask.to_vec(), rows, a, dev),
                    old_lp: old_lp.clone(),
                    adv: adv.clone(),
                    ret: ret.clone(),
                    old_v: old_v.clone(),
                };
                // The mirrored inputs (symmetry on): states, privileged states, actions, masks.
                let mirrored = symmetry.map(|m| {
                    (m.obs.apply(&obs), m.privileged.apply(&privileged), m.actions.apply(&act), m.masks.apply(&mask_v))
                });

                let (mut policy_loss, mut value_loss, mut entropy, mu) =
                    self.losses(batch(&obs, &privileged, &act, &mask_v));
                let new_mu = to_vec(mu.clone().inner());
                let mut mirrored_mu = None;
                if let (Some((m_obs, m_priv, m_act, m_mask)), true) = (&mirrored, sym_cfg.augment) {
                    // Augmentation: the mirrored transitions count as much as the originals,
                    // with the originals' old log π, advantages and returns (rsl_rl).
                    let (pl, vl, en, mu_m) = self.losses(batch(m_obs, m_priv, m_act, m_mask));
                    policy_loss = (policy_loss + pl).mul_scalar(0.5);
                    value_loss = (value_loss + vl).mul_scalar(0.5);
                    entropy = (entropy + en).mul_scalar(0.5);
                    mirrored_mu = Some(mu_m);
                }
                let mut loss = policy_loss.clone() + value_loss.clone().mul_scalar(self.cfg.value_coef)
                    - entropy.clone().mul_scalar(self.cfg.entropy_coef);
                let mut mirror_loss_value = 0.0;
                if let (Some(m), Some((m_obs, m_priv, _, m_mask))) = (symmetry, &mirrored) {
                    // ‖μ(M_s s) − M_a μ(s)‖², the target detached: a loss term with a weight,
                    // else only a statistic (augmentation alone).
                    let mu_m = mirrored_mu.unwrap_or_else(|| {
                        let p = use_privileged.then(|| tensor2(m_priv.clone(), rows, pd, dev));
                        self.model().actor_forward(tensor2(m_obs.clone(), rows, d, dev), p, self.cfg.matmul.products())
                            * tensor2(m_mask.clone(), rows, a, dev)
                    });
                    let target = tensor2(m.actions.apply(&new_mu), rows, a, dev);
                    let mirror_loss = (mu_m - target).square().mean();
                    mirror_loss_value = to_vec(mirror_loss.clone().inner())[0];
                    if sym_cfg.mirror_loss > 0.0 {
                        loss = loss + mirror_loss.mul_scalar(sym_cfg.mirror_loss);
                    }
                }

                // KL(old ‖ new) on this mini-batch's own transitions, for the adaptive learning rate.
                let new_std = self.action_std();
                let kl = (sum_kl(&old_mu, &new_mu, &old_std, &new_std, &mask_v) / rows as f64) as f32;
                if self.cfg.desired_kl > 0.0 {
                    if kl > 2.0 * self.cfg.desired_kl {
                        self.learning_rate = (self.learning_rate / 1.5).max(self.cfg.lr_bounds[0]);
                    } else if kl < 0.5 * self.cfg.desired_kl && kl > 0.0 {
                        self.learning_rate = (self.learning_rate * 1.5).min(self.cfg.lr_bounds[1]);
                    }
                }

                stats.forward_seconds += t_forward.elapsed().as_secs_f64();
                let t_backward = std::time::Instant::now();
                let mut grads = GradientsParams::from_grads(loss.backward(), self.model());
                let norm = clip_global_grad_norm(self.model(), &mut grads, self.cfg.max_grad_norm);
                stats.backward_seconds += t_backward.elapsed().as_secs_f64();
                if !norm.is_finite() {
                    // An overflow (e.g. exp of a huge log-ratio) would put NaN into every
                    // weight: skip this mini-batch's step instead.
                    stats.skipped_steps += 1;
                    continue;
                }
                let t_step = std::time::Instant::now();
                let model = self.model.take().expect("model present");
                self.model = Some(self.optim.step(self.learning_rate, model, grads));
                stats.optimizer_seconds += t_step.elapsed().as_secs_f64();

                stats.policy_loss += to_vec(policy_loss.inner())[0];
                stats.value_loss += to_vec(value_loss.inner())[0];
                stats.entropy += to_vec(entropy.inner())[0];
                stats.kl += kl;
                stats.mirror_loss += mirror_loss_value;
                count += 1;
            }
        }
        let c = count.max(1) as f32;
        stats.policy_loss /= c;
        stats.value_loss /= c;
        stats.entropy /= c;
        stats.kl /= c;
        stats.mirror_loss /= c;
        stats.learning_rate = self.learning_rate;
        let std = self.action_std();
        stats.action_std = std.iter().sum::<f32>() / std.len() as f32;
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kl_sum_counts_unmasked_actions_over_every_task() {
        // 1100 rows of 2 actions: three tasks of 512 rows, the last one partial.
        let rows = 1100;
        let (old_std, new_std) = ([0.5f32, 1.0], [0.5f32, 2.0]);
        let old_mu = vec![0.0f32; rows * 2];
        let new_mu: Vec<f32> = (0..rows * 2).map(|i| if i % 2 == 0 { 0.25 } else { 0.0 }).collect();
        let mut mask = vec![1.0f32; rows * 2];
        mask[2 * 1099 + 1] = 0.0;
        // Action 0: same std, mean shifted 0.25 → 0.25² / (2 · 0.5²) = 0.125 per row. Action 1:
        // std 1 → 2, same mean → ln 2 + 1/8 − 1/2 per unmasked row.
        let want = 0.125 * rows as f64 + (2f64.ln() + 0.125 - 0.5) * (rows - 1) as f64;
        let got = sum_kl(&old_mu, &new_mu, &old_std, &new_std, &mask);
        assert!((got - want).abs() < 1e-9 * want, "{got} against {want}");
    }

    #[test]
    fn gathered_rows_come_in_the_order_asked() {
        let src: Vec<f32> = (0..3000).map(|i| i as f32).collect();
        let rows: Vec<usize> = (0..1000).rev().collect();
        let got = gather_rows(&src, 3, &rows);
        assert_eq!(got.len(), 3000);
        assert_eq!(&got[..6], &[2997.0, 2998.0, 2999.0, 2994.0, 2995.0, 2996.0]);
        assert_eq!(&got[2997..], &[0.0, 1.0, 2.0]);
        assert!(gather_rows(&src, 0, &rows).is_empty());
    }
}
