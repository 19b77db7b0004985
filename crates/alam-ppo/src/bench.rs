//! Learner speed on synthetic data: PPO update samples/s and actor inference time, for the
//! paper's network (`alam bench learner`).

use std::time::Instant;

use burn::tensor::Device;
use serde::Serialize;

use crate::ppo::{Ppo, PpoConfig};
use crate::rng::LearnerRng;
use crate::storage::Rollout;

/// One mini-batch size's figures.
#[derive(Clone, Debug, Serialize)]
pub struct UpdateBench {
    /// Mini-batch size.
    pub mini_batch: usize,
    /// Samples per second through forward, backward and the optimiser step (median).
    pub samples_per_second: f64,
    /// Share of one update in the forward pass and loss.
    pub forward_share: f64,
    /// Share in backward and the gradient clip.
    pub backward_share: f64,
    /// Share in the optimiser step.
    pub optimizer_share: f64,
}

/// The report of `alam bench learner`.
#[derive(Clone, Debug, Serialize)]
pub struct LearnerBench {
    /// Observation, action sizes and hidden sizes measured.
    pub network: String,
    /// Update throughput per mini-batch size.
    pub updates: Vec<UpdateBench>,
    /// Actor inference (means only) at `inference_batch` rows, ms (median).
    pub inference_ms: f64,
    /// Rows of the inference measurement.
    pub inference_batch: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn synthetic_rollout(rows: usize, obs: usize, actions: usize, rng: &mut LearnerRng) -> Rollout {
    let mut ro = Rollout::new(1, rows, obs, 0, actions);
    let mut fill = |v: &mut [f32]| v.iter_mut().for_each(|x| *x = rng.normal());
    fill(&mut ro.obs);
    fill(&mut ro.actions);
    fill(&mut ro.advantages);
    fill(&mut ro.returns);
    fill(&mut ro.values);
    fill(&mut ro.means);
    ro.log_probs.iter_mut().for_each(|x| *x = -12.0);
    ro
}

/// Measures the update at each mini-batch size (4 mini-batches, 1 epoch, `repeats` times)
/// and inference at `inference_batch` rows.
pub fn bench_learner(
    cfg: &PpoConfig,
    obs: usize,
    actions: usize,
    mini_batches: &[usize],
    inference_batch: usize,
    repeats: usize,
    device: Device,
) -> LearnerBench {
    let mut rng = LearnerRng::new(0);
    let mut updates = Vec::new();
    for &mb in mini_batches {
        let cfg = PpoConfig { epochs: 1, mini_batches: 4, desired_kl: 0.0, ..cfg.clone() };
        let mut ppo = Ppo::new(cfg, obs, 0, actions, 1, device.clone());
        let ro = synthetic_rollout(4 * mb, obs, actions, &mut rng);
        ppo.update(&ro, None); // warm-up: allocator pools, kernels
        let mut rates = Vec::new();
        let mut split = [0.0f64; 3];
        for _ in 0..repeats {
            let t0 = Instant::now();
            let s = ppo.update(&ro, None);
            rates.push((4 * mb) as f64 / t0.elapsed().as_secs_f64());
            split[0] += s.forward_seconds;
            split[1] += s.backward_seconds;
            split[2] += s.optimizer_seconds;
        }
        let total: f64 = split.iter().sum();
        updates.push(UpdateBench {
            mini_batch: mb,
            samples_per_second: median(rates),
            forward_share: split[0] / total,
            backward_share: split[1] / total,
            optimizer_share: split[2] / total,
        });
    }
    let ppo = Ppo::new(cfg.clone(), obs, 0, actions, 1, device);
    let ro = synthetic_rollout(inference_batch, obs, actions, &mut rng);
    let mut a = vec![0.0; inference_batch * actions];
    let mask = vec![1.0; inference_batch * actions];
    let mut times = Vec::new();
    for _ in 0..repeats + 1 {
        let t0 = Instant::now();
        ppo.act_mean(&ro.obs, &[], &mask, &mut a);
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    times.remove(0);
    LearnerBench {
        network: format!(
            "obs {obs}, actions {actions}, actor {:?}, critic {:?}, ELU",
            cfg.network.actor_hidden, cfg.network.critic_hidden
        ),
        updates,
        inference_ms: median(times),
        inference_batch,
    }
}
