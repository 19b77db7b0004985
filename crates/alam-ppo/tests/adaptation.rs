//! The history adaptation module learns to infer the encoder's latent from observations.

use alam_ppo::adaptation::{AdaptationArch, AdaptationConfig, AdaptationModule, AdaptationTrainer};
use alam_ppo::modules::NetworkConfig;
use alam_ppo::rng::LearnerRng;
use alam_ppo::{PpoConfig, Runner, Transition, VecEnv};
use burn::tensor::{Device, Tensor};

/// A point on a hidden drift g ∈ [0.5, 2] drawn per episode: x' = x + 0.1·(g + u). The
/// observation (sin x, last u, last Δx) reveals g only through its history; privileged = [g].
struct HiddenGain {
    x: Vec<f32>,
    g: Vec<f32>,
    last: Vec<(f32, f32)>,
    t: Vec<u32>,
    rng: LearnerRng,
}

impl HiddenGain {
    fn new(n: usize) -> Self {
        let mut env = Self {
            x: vec![0.0; n],
            g: vec![1.0; n],
            last: vec![(0.0, 0.0); n],
            t: vec![0; n],
            rng: LearnerRng::new(5),
        };
        for i in 0..n {
            env.reset(i);
        }
        env
    }
    fn reset(&mut self, i: usize) {
        self.x[i] = (self.rng.uniform() as f32 - 0.5) * 2.0;
        self.g[i] = 0.5 + 1.5 * self.rng.uniform() as f32;
        self.last[i] = (0.0, 0.0);
        self.t[i] = 0;
    }
}

impl VecEnv for HiddenGain {
    fn num_envs(&self) -> usize {
        self.x.len()
    }
    fn obs_size(&self) -> usize {
        3
    }
    fn privileged_size(&self) -> usize {
        1
    }
    fn action_size(&self) -> usize {
        1
    }
    fn observe(&mut self, obs: &mut [f32], privileged: &mut [f32]) {
        for i in 0..self.x.len() {
            obs[3 * i..3 * i + 3].copy_from_slice(&[self.x[i].sin(), self.last[i].0, self.last[i].1]);
            privileged[i] = self.g[i];
        }
    }
    fn step(&mut self, actions: &[f32], out: &mut Transition) {
        for i in 0..self.x.len() {
            // Exploration noise on top of the policy so every step is informative.
            let u = (actions[i] + (self.rng.uniform() as f32 - 0.5)).clamp(-1.0, 1.0);
            let dx = 0.1 * (self.g[i] + u);
            self.x[i] += dx;
            self.last[i] = (u, dx);
            self.t[i] += 1;
            out.reward[i] = -self.x[i].sin().abs();
            out.done[i] = self.t[i] >= 200;
            out.timeout[i] = out.done[i];
            if out.done[i] {
                self.reset(i);
            }
        }
    }
}

#[test]
fn the_adaptation_module_learns_the_hidden_latent_from_history() {
    let device = Device::flex().autodiff();
    let mut env = HiddenGain::new(64);
    let cfg = PpoConfig {
        network: NetworkConfig {
            actor_hidden: vec![16],
            critic_hidden: vec![16],
            encoder_hidden: vec![16],
            latent: 4,
            init_std: 1.0,
        },
        ..PpoConfig::default()
    };
    let mut runner = Runner::new(&env, cfg, true, 3, device.clone());
    let acfg = AdaptationConfig { history: 8, arch: AdaptationArch::Mlp { hidden: vec![64, 64] }, learning_rate: 3e-3 };
    let mut trainer = AdaptationTrainer::new(acfg, 64, 3, 4, 9, device);
    let first = runner.adapt(&mut env, &mut trainer, 20);
    let mut last = first;
    for _ in 0..600 {
        last = runner.adapt(&mut env, &mut trainer, 20);
    }
    // What a history-blind predictor (the mean latent) would score: the variance of z.
    let (mut obs, mut privileged) = (vec![0.0; 64 * 3], vec![0.0; 64]);
    env.observe(&mut obs, &mut privileged);
    runner.privileged_normalizer.as_ref().unwrap().normalize(&mut privileged);
    let z = runner.ppo.teacher_latent(&privileged);
    let mut var = 0.0;
    for k in 0..4 {
        let col: Vec<f32> = (0..64).map(|e| z[e * 4 + k]).collect();
        let m = col.iter().sum::<f32>() / 64.0;
        var += col.iter().map(|x| (x - m).powi(2)).sum::<f32>() / 64.0 / 4.0;
    }
    eprintln!("regression loss {first:.5} → {last:.5}; variance of z {var:.5}");
    assert!(last < 0.25 * first, "‖ẑ − z‖²: {first} → {last}");
    assert!(last < 0.6 * var, "ẑ must use the history: loss {last} vs a constant predictor's {var}");
}

#[test]
fn the_conv_architecture_maps_a_50_step_history_to_the_latent() {
    let device = Device::flex();
    let cfg = AdaptationConfig::default();
    assert_eq!(cfg.history, 50);
    let m = AdaptationModule::new(&cfg, 65, 16, &mut LearnerRng::new(0), &device);
    let z = m.forward(Tensor::zeros([3, 50, 65], &device));
    assert_eq!(z.dims(), [3, 16]);
    let short = AdaptationConfig { history: 20, ..AdaptationConfig::default() };
    assert!(short.validate().unwrap_err().contains("adaptation.history"));
}
