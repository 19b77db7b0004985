//! The eval config: every threshold, time-out, trial count and seed of the experiments of §4.
//! `results.md` prints it, and `OUT/eval.toml` holds it so the printed command reproduces
//! every number.

use std::path::Path;

use alam_train::ConfigError;
use serde::{Deserialize, Serialize};

/// Settings of all experiments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Envs stepped together at most (trials beyond run in further batches).
    pub batch_envs: usize,
    /// Envs of the first batch drawn in each experiment's MCAP scene.
    pub scene_envs: usize,
    /// Stage 1's locomotion policy alone (§3.2): falls and command tracking per leg state.
    pub locomotion: LocomotionConfig,
    /// §4.2 standing with a moving manipulation leg.
    pub stand: StandConfig,
    /// §4.3 goal-tracking error.
    pub tracking: TrackingConfig,
    /// §4.4.1 shuttle run.
    pub shuttle: ShuttleConfig,
    /// §4.4.2 radial reach.
    pub radial: RadialConfig,
    /// §4.5 far goals.
    pub far: FarConfig,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            batch_envs: 1000,
            scene_envs: 8,
            locomotion: LocomotionConfig::default(),
            stand: StandConfig::default(),
            tracking: TrackingConfig::default(),
            shuttle: ShuttleConfig::default(),
            radial: RadialConfig::default(),
            far: FarConfig::default(),
        }
    }
}

/// Stage 1's eval: the locomotion policy on three legs (the manipulation leg scripted as in
/// training) and on four, base commands as in training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocomotionConfig {
    /// Seed.
    pub seed: u64,
    /// Three-leg episodes, evenly over FR, FL, RR, RL.
    pub episodes: usize,
    /// Four-leg episodes (as many as the three-leg set by default: a target of ≤ 0.01 cannot
    /// be judged on fewer, where one fall is already 0.016).
    pub four_leg_episodes: usize,
    /// Length of an episode, s.
    pub seconds: f32,
    /// Tracking errors are averaged from this long after the episode's start, s.
    pub settle_seconds: f32,
    /// Three-leg episodes whose manipulation leg is handed over to another leg every
    /// `hand_over_seconds` (drawn uniformly), as stage 3's leg selection does when its goal
    /// changes quadrant; evenly over the first leg (0: none). The other sets keep one leg per
    /// episode whatever the run trained with, so they compare across runs.
    pub hand_over_episodes: usize,
    /// Seconds between hand-overs in those episodes, [lo, hi].
    pub hand_over_seconds: [f32; 2],
}

impl Default for LocomotionConfig {
    fn default() -> Self {
        Self {
            seed: 6,
            episodes: 256,
            four_leg_episodes: 256,
            seconds: 20.0,
            settle_seconds: 1.0,
            hand_over_episodes: 128,
            hand_over_seconds: [2.0, 5.0],
        }
    }
}

/// §4.2: base command zero, the goal moving inside the manipulation leg's reach.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StandConfig {
    /// Seed.
    pub seed: u64,
    /// Trials; trial k moves leg k mod 4 (FR, FL, RR, RL).
    pub trials: usize,
    /// Duration of a trial, s.
    pub seconds: f32,
    /// The base "stayed put" if its horizontal displacement never exceeded this, m.
    pub stay_put_radius: f32,
    /// Keep the goal "within the reachable region" (§4.2): its path's elevation about the hip
    /// in `protocols::STAND_ELEVATION_REACHABLE`, inside every leg's soft joint limits. false:
    /// alam's stand until 2026-12-24 (`STAND_ELEVATION_DRAWN`), up to hip height, a third to
    /// half of it beyond the joint limits.
    pub reachable: bool,
    /// The foot–goal mean leaves out the first this many seconds, the foot's way up from its
    /// stance to the moving goal (as §4.3's tracking error leaves out the way to its goal);
    /// the whole trial's mean is reported beside it. 0: the whole trial (alam until 2026-12-24).
    pub settle_seconds: f32,
    /// The goal's path starts this many seconds into its Lissajous figure (0: §4.2's trials
    /// as `alam eval` runs them; training's validation stand starts elsewhere on it).
    pub phase_seconds: f32,
}

impl Default for StandConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            trials: 4,
            seconds: 20.0,
            stay_put_radius: 0.1,
            reachable: true,
            settle_seconds: 2.0,
            phase_seconds: 0.0,
        }
    }
}

/// §4.3: random goals; the error is averaged over a window after a settling time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Seed of the goal draw.
    pub seed: u64,
    /// Goals, x and y in [−5, 5] m, z in [0.2, 0.5] m (paper: 2,000).
    pub goals: usize,
    /// The error window starts this long after the episode start, s (paper: 14).
    pub settle_seconds: f32,
    /// Length of the error window, s (paper: 1).
    pub window_seconds: f32,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self { seed: 2, goals: 2000, settle_seconds: 14.0, window_seconds: 1.0 }
    }
}

/// §4.4.1: goals ahead and behind, touched alternately.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShuttleConfig {
    /// Seed.
    pub seed: u64,
    /// Trials. Trial 0 is the paper's line (+x and −x); the others turn the goal line by
    /// headings spread evenly over ±`heading_spread_degrees`, so that the trials are not
    /// copies of one deterministic run.
    pub trials: usize,
    /// Touches in all (paper: 10).
    pub touches: usize,
    /// Distance of the goals ahead and behind, m (paper: 2).
    pub distance: f32,
    /// Goal height, m.
    pub height: f32,
    /// A touch: the manipulation foot within this distance of the goal, m.
    pub touch_threshold: f32,
    /// A trial ends unfinished after this long, s.
    pub timeout_seconds: f32,
    /// The largest turn of a trial's goal line about the start, degrees (0: every trial on
    /// the paper's line).
    pub heading_spread_degrees: f32,
}

impl ShuttleConfig {
    /// The turn of trial `k`'s goal line, rad: 0 for trial 0, then ±spread·i/m alternately
    /// (i = 1..m, m = ⌊trials / 2⌋), so every trial count keeps the paper's line first.
    pub fn heading(&self, k: usize) -> f32 {
        let m = (self.trials / 2).max(1) as f32;
        let i = k.div_ceil(2) as f32;
        let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
        (sign * self.heading_spread_degrees * i / m).to_radians()
    }
}

impl Default for ShuttleConfig {
    fn default() -> Self {
        Self {
            seed: 3,
            trials: 5,
            touches: 10,
            distance: 2.0,
            height: 0.25,
            touch_threshold: 0.05,
            timeout_seconds: 120.0,
            heading_spread_degrees: 10.0,
        }
    }
}

/// §4.4.2: goals at 1–5 m every 30°.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadialConfig {
    /// Seed.
    pub seed: u64,
    /// Trials per goal.
    pub trials: usize,
    /// Goal height, m.
    pub height: f32,
    /// A touch: the manipulation foot within this distance of the goal, m.
    pub touch_threshold: f32,
    /// A goal counts as not reached after this long, s.
    pub timeout_seconds: f32,
}

impl Default for RadialConfig {
    fn default() -> Self {
        Self { seed: 4, trials: 1, height: 0.25, touch_threshold: 0.05, timeout_seconds: 30.0 }
    }
}

/// §4.5: goals at 0.5–10 m in 0.5 m steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FarConfig {
    /// Seed of the goal draw.
    pub seed: u64,
    /// Trials per distance (paper: 100).
    pub trials: usize,
    /// Goal height range, m.
    pub height: [f32; 2],
    /// A success: the manipulation foot within this distance of the goal, m (paper: 0.05).
    pub success_threshold: f32,
    /// A trial fails after this long, s.
    pub timeout_seconds: f32,
}

impl Default for FarConfig {
    fn default() -> Self {
        Self { seed: 5, trials: 100, height: [0.2, 0.5], success_threshold: 0.05, timeout_seconds: 40.0 }
    }
}

impl EvalConfig {
    /// Parses and checks a TOML eval config; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        alam_train::config::parse_checked(text, origin, Self::validate)
    }

    /// Reads an eval config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        alam_train::config::read_toml(path, Self::from_toml)
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the eval config serialises")
    }

    /// Sets the trial count of every experiment (`--episodes`): stand trials, tracking goals,
    /// shuttle trials, radial trials per goal, far trials per distance.
    pub fn set_episodes(&mut self, n: usize) {
        self.locomotion.episodes = n;
        self.locomotion.four_leg_episodes = n;
        self.locomotion.hand_over_episodes = n.div_ceil(2);
        self.stand.trials = n;
        self.tracking.goals = n;
        self.shuttle.trials = n;
        self.radial.trials = n;
        self.far.trials = n;
    }

    /// Sets every experiment's seed (`--seed`).
    pub fn set_seed(&mut self, seed: u64) {
        self.locomotion.seed = seed;
        self.stand.seed = seed;
        self.tracking.seed = seed;
        self.shuttle.seed = seed;
        self.radial.seed = seed;
        self.far.seed = seed;
    }

    /// Checks ranges; the error names the key and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |k: &str, v: f32| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("{k} must be a number > 0, got {v}")) }
        };
        let count = |k: &str, v: usize| if v >= 1 { Ok(()) } else { Err(format!("{k} must be ≥ 1, got {v}")) };
        count("batch_envs", self.batch_envs)?;
        count("locomotion.episodes", self.locomotion.episodes)?;
        pos("locomotion.seconds", self.locomotion.seconds)?;
        // A settling time leaves some of its experiment's seconds to measure.
        let settle = |k: &str, v: f32, seconds: f32| {
            if (0.0..seconds).contains(&v) {
                Ok(())
            } else {
                Err(format!("{k}.settle_seconds must be in [0, {k}.seconds), got {v}"))
            }
        };
        settle("locomotion", self.locomotion.settle_seconds, self.locomotion.seconds)?;
        let [lo, hi] = self.locomotion.hand_over_seconds;
        if self.locomotion.hand_over_episodes > 0 && !(hi.is_finite() && (0.1..=hi).contains(&lo)) {
            return Err(format!("locomotion.hand_over_seconds must be [lo, hi] with 0.1 ≤ lo ≤ hi, got [{lo}, {hi}]"));
        }
        count("stand.trials", self.stand.trials)?;
        pos("stand.seconds", self.stand.seconds)?;
        pos("stand.stay_put_radius", self.stand.stay_put_radius)?;
        settle("stand", self.stand.settle_seconds, self.stand.seconds)?;
        if !(self.stand.phase_seconds.is_finite() && self.stand.phase_seconds >= 0.0) {
            return Err(format!("stand.phase_seconds must be ≥ 0, got {}", self.stand.phase_seconds));
        }
        count("tracking.goals", self.tracking.goals)?;
        pos("tracking.window_seconds", self.tracking.window_seconds)?;
        if !(self.tracking.settle_seconds.is_finite() && self.tracking.settle_seconds >= 0.0) {
            return Err(format!("tracking.settle_seconds must be ≥ 0, got {}", self.tracking.settle_seconds));
        }
        count("shuttle.trials", self.shuttle.trials)?;
        count("shuttle.touches", self.shuttle.touches)?;
        pos("shuttle.distance", self.shuttle.distance)?;
        pos("shuttle.height", self.shuttle.height)?;
        pos("shuttle.touch_threshold", self.shuttle.touch_threshold)?;
        pos("shuttle.timeout_seconds", self.shuttle.timeout_seconds)?;
        if !(0.0..=90.0).contains(&self.shuttle.heading_spread_degrees) {
            return Err(format!(
                "shuttle.heading_spread_degrees must be in [0, 90], got {}",
                self.shuttle.heading_spread_degrees
            ));
        }
        count("radial.trials", self.radial.trials)?;
        pos("radial.height", self.radial.height)?;
        pos("radial.touch_threshold", self.radial.touch_threshold)?;
        pos("radial.timeout_seconds", self.radial.timeout_seconds)?;
        count("far.trials", self.far.trials)?;
        let [lo, hi] = self.far.height;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi) {
            return Err(format!("far.height must be [lo, hi] with 0 < lo ≤ hi, got [{lo}, {hi}]"));
        }
        pos("far.success_threshold", self.far.success_threshold)?;
        pos("far.timeout_seconds", self.far.timeout_seconds)
    }
}

#[cfg(test)]
mod tests {
    use super::ShuttleConfig;

    #[test]
    fn shuttle_trials_keep_the_papers_line_first_and_spread_symmetrically_to_the_limit() {
        let cfg = ShuttleConfig { trials: 5, heading_spread_degrees: 10.0, ..ShuttleConfig::default() };
        let deg: Vec<f32> = (0..5).map(|k| cfg.heading(k).to_degrees()).collect();
        for (got, want) in deg.iter().zip([0.0, 5.0, -5.0, 10.0, -10.0]) {
            assert!((got - want).abs() < 1e-4, "{deg:?}");
        }
        let one = ShuttleConfig { trials: 1, ..cfg.clone() };
        assert_eq!(one.heading(0), 0.0, "one trial: the paper's line");
        let none = ShuttleConfig { heading_spread_degrees: 0.0, ..cfg };
        assert!((0..5).all(|k| none.heading(k) == 0.0));
    }
}
