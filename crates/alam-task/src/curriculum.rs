//! The locomotion curriculum (the paper has none): the scripted leg's reach grows with the
//! stage's training progress, so the policy first learns to stand and walk on three legs with
//! the lifted foot near its stance, then with the foot anywhere in its reach.

use serde::{Deserialize, Serialize};

/// Schedule of the curriculum as a function of training progress (iterations done / total).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Curriculum {
    /// Progress at which the scripted leg's reach scale starts to grow and at which it is
    /// full (1); [0, 0]: full reach from the start (no curriculum).
    pub reach_ramp: [f32; 2],
    /// Reach scale before the ramp: each goal is this fraction of the way from the stance foot
    /// to a goal drawn in the reach sphere.
    pub reach_start: f32,
}

impl Default for Curriculum {
    fn default() -> Self {
        Self { reach_ramp: [0.0, 0.2], reach_start: 0.1 }
    }
}

impl Curriculum {
    /// The scripted leg's reach scale at `progress` in [0, 1]: `reach_start` up to the ramp,
    /// linear through it, 1 after it.
    pub fn reach_scale(&self, progress: f32) -> f32 {
        let [a, b] = self.reach_ramp;
        let t = if progress >= b {
            1.0
        } else if progress <= a {
            0.0
        } else {
            (progress - a) / (b - a)
        };
        self.reach_start + (1.0 - self.reach_start) * t
    }

    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let [a, b] = self.reach_ramp;
        if !(0.0..=1.0).contains(&a) || !(0.0..=1.0).contains(&b) || a > b {
            return Err(format!("curriculum.reach_ramp must be [a, b] with 0 ≤ a ≤ b ≤ 1, got [{a}, {b}]"));
        }
        if !(0.0..=1.0).contains(&self.reach_start) {
            return Err(format!("curriculum.reach_start must be in [0, 1], got {}", self.reach_start));
        }
        Ok(())
    }
}
