//! Empirical observation normalisation: running mean and variance (rsl_rl's
//! `EmpiricalNormalization`), saved with every checkpoint.

use serde::{Deserialize, Serialize};

/// Running per-feature mean and variance; `normalize` maps x to (x − μ)/(σ + ε).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Per-feature mean.
    pub mean: Vec<f64>,
    /// Per-feature variance.
    pub var: Vec<f64>,
    /// Samples seen.
    pub count: f64,
    /// ε added to the standard deviation.
    pub eps: f64,
}

impl Normalizer {
    /// A normaliser for `n` features (mean 0, variance 1 until data arrives).
    pub fn new(n: usize) -> Self {
        Self { mean: vec![0.0; n], var: vec![1.0; n], count: 0.0, eps: 1e-2 }
    }

    /// Number of features.
    pub fn size(&self) -> usize {
        self.mean.len()
    }

    /// Folds a batch (`rows × size`, row-major) into the statistics (Chan et al.'s parallel
    /// update, in f64).
    pub fn update(&mut self, batch: &[f32]) {
        let n = self.size();
        let rows = batch.len() / n;
        if rows == 0 {
            return;
        }
        let mut bm = vec![0.0f64; n];
        for r in batch.chunks(n) {
            for (m, x) in bm.iter_mut().zip(r) {
                *m += *x as f64;
            }
        }
        bm.iter_mut().for_each(|m| *m /= rows as f64);
        let mut bv = vec![0.0f64; n];
        for r in batch.chunks(n) {
            for ((v, x), m) in bv.iter_mut().zip(r).zip(&bm) {
                *v += (*x as f64 - m).powi(2);
            }
        }
        bv.iter_mut().for_each(|v| *v /= rows as f64);
        let (na, nb) = (self.count, rows as f64);
        let total = na + nb;
        for k in 0..n {
            let delta = bm[k] - self.mean[k];
            let m2 = self.var[k] * na + bv[k] * nb + delta * delta * na * nb / total;
            self.mean[k] += delta * nb / total;
            self.var[k] = m2 / total;
        }
        self.count = total;
    }

    /// Normalises `x` (`rows × size`) in place.
    pub fn normalize(&self, x: &mut [f32]) {
        let n = self.size();
        for r in x.chunks_mut(n) {
            for k in 0..n {
                r[k] = ((r[k] as f64 - self.mean[k]) / (self.var[k].sqrt() + self.eps)) as f32;
            }
        }
    }
}
