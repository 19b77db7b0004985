//! Symmetry augmentation and mirror loss (Mittal et al. 2024, "Symmetry considerations for
//! learning task symmetric robot policies"; rsl_rl's `symmetry_cfg`). The env declares a
//! symmetry as signed permutations of its observations and actions; the learner only applies
//! them. A mirrored transition is as likely under a symmetric task as the one it came from, so
//! PPO may learn from both, and a symmetric policy maps mirrored states to mirrored actions.

use serde::{Deserialize, Serialize};

use crate::normalizer::Normalizer;

/// How the update uses the env's symmetry (defaults: not at all, rsl_rl's default).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SymmetryConfig {
    /// Every mini-batch also holds its mirrored transitions (with the original's old
    /// log-probability, advantage and return): twice the rows per update.
    pub augment: bool,
    /// Weight of the mirror loss ‖μ(M_s s) − M_a μ(s)‖² (target detached); 0: none.
    pub mirror_loss: f32,
}

impl SymmetryConfig {
    /// Whether the update uses the symmetry at all.
    pub fn active(&self) -> bool {
        self.augment || self.mirror_loss > 0.0
    }
}

/// A signed permutation: `y[i] = sign[i] · x[source[i]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SignedPermutation {
    /// Where each value comes from.
    pub source: Vec<usize>,
    /// Its sign (±1).
    pub sign: Vec<f32>,
}

impl SignedPermutation {
    /// From `(source, sign)` lists; checks that they form a signed permutation that is its own
    /// inverse (a mirror applied twice is the identity).
    pub fn new(source: Vec<usize>, sign: Vec<f32>) -> Result<Self, String> {
        let n = source.len();
        if sign.len() != n {
            return Err(format!("{n} sources but {} signs", sign.len()));
        }
        let mut seen = vec![false; n];
        for (i, &s) in source.iter().enumerate() {
            if s >= n || std::mem::replace(&mut seen[s], true) {
                return Err(format!("value {i}'s source {s} is out of range or used twice"));
            }
            if sign[i].abs() != 1.0 {
                return Err(format!("value {i}'s sign is {}, not ±1", sign[i]));
            }
            if source[s] != i || sign[s] != sign[i] {
                return Err(format!("not an involution at value {i}"));
            }
        }
        Ok(Self { source, sign })
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// Whether it maps no values.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// The permutation with every sign +1 (for masks).
    pub fn unsigned(&self) -> Self {
        Self { source: self.source.clone(), sign: vec![1.0; self.len()] }
    }

    /// The same map on values normalised by `nz` (x̂ = (x − μ)/s): x̂'ᵢ = aᵢ·x̂[srcᵢ] + bᵢ.
    pub fn on_normalised(&self, nz: Option<&Normalizer>) -> AffineMirror {
        let n = self.len();
        let (mut scale, mut offset) = (self.sign.clone(), vec![0.0; n]);
        if let Some(nz) = nz {
            let sd = |k: usize| nz.var[k].sqrt() + nz.eps;
            for i in 0..n {
                let (j, s) = (self.source[i], self.sign[i] as f64);
                scale[i] = (s * sd(j) / sd(i)) as f32;
                offset[i] = ((s * nz.mean[j] - nz.mean[i]) / sd(i)) as f32;
            }
        }
        AffineMirror { source: self.source.clone(), scale, offset }
    }
}

/// A mirror on normalised values: `y[i] = scale[i] · x[source[i]] + offset[i]`.
#[derive(Clone, Debug, PartialEq)]
pub struct AffineMirror {
    source: Vec<usize>,
    scale: Vec<f32>,
    offset: Vec<f32>,
}

impl AffineMirror {
    /// Mirrors every row of `x` (rows of `source.len()` values).
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        let w = self.source.len();
        let mut out = vec![0.0; x.len()];
        if w == 0 {
            return out;
        }
        for (o, r) in out.chunks_exact_mut(w).zip(x.chunks_exact(w)) {
            for i in 0..w {
                o[i] = self.scale[i] * r[self.source[i]] + self.offset[i];
            }
        }
        out
    }
}

/// An env's left–right symmetry: signed permutations of its observations, privileged
/// observations and actions.
#[derive(Clone, Debug, PartialEq)]
pub struct Symmetry {
    /// Observations.
    pub obs: SignedPermutation,
    /// Privileged observations (may be empty).
    pub privileged: SignedPermutation,
    /// Actions (masks use the same permutation unsigned).
    pub actions: SignedPermutation,
}

/// A [`Symmetry`] on the learner's normalised inputs, for one update.
#[derive(Clone, Debug)]
pub struct NormalisedSymmetry {
    /// Observations.
    pub obs: AffineMirror,
    /// Privileged observations.
    pub privileged: AffineMirror,
    /// Actions.
    pub actions: AffineMirror,
    /// Action masks.
    pub masks: AffineMirror,
}

impl Symmetry {
    /// The maps on inputs normalised by `obs` and `privileged`.
    pub fn normalised(&self, obs: Option<&Normalizer>, privileged: Option<&Normalizer>) -> NormalisedSymmetry {
        NormalisedSymmetry {
            obs: self.obs.on_normalised(obs),
            privileged: self.privileged.on_normalised(privileged),
            actions: self.actions.on_normalised(None),
            masks: self.actions.unsigned().on_normalised(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mirror_must_be_an_involution() {
        assert!(SignedPermutation::new(vec![1, 0, 2], vec![1.0, 1.0, -1.0]).is_ok());
        assert!(SignedPermutation::new(vec![1, 2, 0], vec![1.0; 3]).is_err(), "a 3-cycle");
        assert!(SignedPermutation::new(vec![1, 0], vec![1.0, -1.0]).is_err(), "signs differ across a swap");
        assert!(SignedPermutation::new(vec![0, 0], vec![1.0; 2]).is_err());
        assert!(SignedPermutation::new(vec![0], vec![0.5]).is_err());
    }

    #[test]
    fn the_normalised_mirror_is_the_mirror_of_the_raw_values() {
        let m = SignedPermutation::new(vec![1, 0, 2], vec![1.0, 1.0, -1.0]).unwrap();
        let mut nz = Normalizer::new(3);
        nz.update(&[1.0, 5.0, 2.0, 3.0, -1.0, 0.5, 0.0, 2.0, 1.0]);
        let raw = [0.7f32, -0.2, 1.3];
        let mirrored_raw = [-0.2f32, 0.7, -1.3];
        let (mut x, mut want) = (raw.to_vec(), mirrored_raw.to_vec());
        nz.normalize(&mut x);
        nz.normalize(&mut want);
        let got = m.on_normalised(Some(&nz)).apply(&x);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} against {want:?}");
        }
    }
}
