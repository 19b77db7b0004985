//! Rollout storage and generalised advantage estimation (rsl_rl's `RolloutStorage`).

/// One rollout: `steps × envs` transitions, flat and step-major.
#[derive(Clone, Debug)]
pub struct Rollout {
    /// Steps per env.
    pub steps: usize,
    /// Envs.
    pub envs: usize,
    /// Normalised observations, `steps × envs × obs_size`.
    pub obs: Vec<f32>,
    /// Normalised privileged observations, `steps × envs × privileged_size`.
    pub privileged: Vec<f32>,
    /// Actions taken (masked), `steps × envs × action_size`.
    pub actions: Vec<f32>,
    /// Action masks, `steps × envs × action_size`.
    pub masks: Vec<f32>,
    /// log π(a|s) when acting.
    pub log_probs: Vec<f32>,
    /// Action means when acting (for the KL of the adaptive learning rate).
    pub means: Vec<f32>,
    /// V(s) when acting.
    pub values: Vec<f32>,
    /// Rewards, time-outs already bootstrapped (r += γ·V(s)).
    pub rewards: Vec<f32>,
    /// 1 where the episode ended at this step.
    pub dones: Vec<f32>,
    /// GAE advantages (normalised by [`Self::compute_returns`]).
    pub advantages: Vec<f32>,
    /// Value targets: advantages (before normalisation) + values.
    pub returns: Vec<f32>,
}

impl Rollout {
    /// Empty storage for `steps × envs` transitions.
    pub fn new(steps: usize, envs: usize, obs: usize, privileged: usize, actions: usize) -> Self {
        let n = steps * envs;
        Self {
            steps,
            envs,
            obs: vec![0.0; n * obs],
            privileged: vec![0.0; n * privileged],
            actions: vec![0.0; n * actions],
            masks: vec![1.0; n * actions],
            log_probs: vec![0.0; n],
            means: vec![0.0; n * actions],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            dones: vec![0.0; n],
            advantages: vec![0.0; n],
            returns: vec![0.0; n],
        }
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.steps * self.envs
    }

    /// Whether the rollout is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// GAE(γ, λ) with `last_values` = V(s_T); no bootstrap across episode ends. Advantages are
    /// then normalised over the whole rollout.
    pub fn compute_returns(&mut self, last_values: &[f32], gamma: f32, lambda: f32) {
        let (t_max, n) = (self.steps, self.envs);
        for e in 0..n {
            let mut adv = 0.0f32;
            for t in (0..t_max).rev() {
                let i = t * n + e;
                let next_value = if t + 1 == t_max { last_values[e] } else { self.values[i + n] };
                let not_done = 1.0 - self.dones[i];
                let delta = self.rewards[i] + gamma * next_value * not_done - self.values[i];
                adv = delta + gamma * lambda * not_done * adv;
                self.advantages[i] = adv;
                self.returns[i] = adv + self.values[i];
            }
        }
        let len = self.advantages.len() as f64;
        let mean = self.advantages.iter().map(|&a| a as f64).sum::<f64>() / len;
        let var = self.advantages.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (len - 1.0).max(1.0);
        let std = var.sqrt() + 1e-8;
        for a in &mut self.advantages {
            *a = ((*a as f64 - mean) / std) as f32;
        }
    }
}
