//! Leg states ℓ and manipulation-leg selection.

use std::fmt;

use alam_robot::{LEG_NAMES, NUM_LEGS};
use nalgebra::Vector3;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::geometry::LegStates;

/// ℓ with `manipulation` as the manipulation leg (None: all four legs walk).
pub fn leg_states(manipulation: Option<usize>) -> LegStates {
    std::array::from_fn(|l| Some(l) != manipulation)
}

/// A leg by name, as written in config (`"FR"`, `"FL"`, `"RR"`, `"RL"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LegName(pub usize);

impl Serialize for LegName {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(LEG_NAMES[self.0])
    }
}

impl<'de> Deserialize<'de> for LegName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        LEG_NAMES
            .iter()
            .position(|n| *n == s)
            .map(LegName)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown leg `{s}`, expected one of FR, FL, RR, RL")))
    }
}

impl fmt::Display for LegName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(LEG_NAMES[self.0])
    }
}

/// How the manipulation leg is chosen: `"nearest"` (ALaM) or `{ fixed = "FR" }` (Pedipulate).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LegSelection {
    /// The leg whose hip is nearest the goal, with hysteresis.
    #[default]
    Nearest,
    /// Always this leg.
    Fixed(LegName),
}

/// Chooses the manipulation leg from the goal; sticky within a hysteresis band.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LegSelector {
    mode: LegSelection,
    hysteresis: f32,
    current: Option<usize>,
}

impl LegSelector {
    /// A selector; `hysteresis` is how much nearer (m) another hip must be to take over.
    pub fn new(mode: LegSelection, hysteresis: f32) -> Self {
        Self { mode, hysteresis, current: None }
    }

    /// Forgets the current leg (a new episode).
    pub fn reset(&mut self) {
        self.current = None;
    }

    /// The manipulation leg for a goal at `goal` (base frame), hips at `hips` (base frame).
    pub fn select(&mut self, hips: &[Vector3<f32>; NUM_LEGS], goal: Vector3<f32>) -> usize {
        let leg = match self.mode {
            LegSelection::Fixed(LegName(l)) => l,
            LegSelection::Nearest => {
                let dist = |l: usize| (hips[l] - goal).norm();
                let nearest = (0..NUM_LEGS).min_by(|&a, &b| dist(a).total_cmp(&dist(b))).unwrap_or(0);
                match self.current {
                    Some(c) if dist(nearest) > dist(c) - self.hysteresis => c,
                    _ => nearest,
                }
            }
        };
        self.current = Some(leg);
        leg
    }
}

/// Draws an episode's manipulation leg for locomotion training: none (all four walk) with
/// probability `p_all_locomotion`, else one of the four uniformly.
pub fn sample_manipulation_leg(rng: &mut impl Rng, p_all_locomotion: f32) -> Option<usize> {
    if rng.random::<f32>() < p_all_locomotion { None } else { Some(rng.random_range(0..NUM_LEGS)) }
}
