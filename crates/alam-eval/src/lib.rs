//! The paper's experiments (§4) on a trained run, with the domain parameters at nominal values
//! (§3.1.1, §4.1): standing with a moving leg (§4.2), goal-tracking error (§4.3), the shuttle
//! run (§4.4.1), radial reach (§4.4.2) and far goals (§4.5). Each writes its part of
//! `results.json` and `results.md`, PNG figures and an MCAP of its trajectories; every touch
//! and error is measured on the simulated foot.

pub mod config;
pub mod curves;
pub mod far;
pub mod figures;
pub mod harness;
pub mod locomotion;
pub mod radial;
pub mod report;
pub mod shuttle;
pub mod stand;
pub mod touch;
pub mod tracking;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use config::EvalConfig;
pub use harness::{EvalSetup, HoldStill, Policy, TrainedPolicy};

/// Errors of an eval.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The run, its config or the envs could not be set up.
    #[error("{0}")]
    Setup(String),
    /// A file could not be written.
    #[error("{0}: {1}")]
    Write(PathBuf, String),
    /// A results file could not be read.
    #[error("{0}: {1}")]
    Read(PathBuf, String),
    /// The stop flag was raised (Ctrl-C) while an experiment ran.
    #[error("interrupted")]
    Interrupted,
}

/// One experiment of §4.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Experiment {
    /// Stage 1's locomotion policy alone (§3.2).
    Locomotion,
    /// §4.2 standing with a moving manipulation leg.
    Stand,
    /// §4.3 goal-tracking error.
    Tracking,
    /// §4.4.1 shuttle run.
    Shuttle,
    /// §4.4.2 radial reach.
    Radial,
    /// §4.5 far goals.
    Far,
}

impl Experiment {
    /// Every experiment, in the paper's order.
    pub const ALL: [Experiment; 6] = [
        Experiment::Locomotion,
        Experiment::Stand,
        Experiment::Tracking,
        Experiment::Shuttle,
        Experiment::Radial,
        Experiment::Far,
    ];

    /// Distance between the drawn envs' origins in its MCAP scene, m: twice its farthest goal
    /// and a margin, so robots never overlap.
    fn scene_spacing(self) -> f32 {
        match self {
            Experiment::Locomotion | Experiment::Stand => 1.5,
            Experiment::Tracking | Experiment::Radial => 12.0,
            Experiment::Shuttle => 6.0,
            Experiment::Far => 22.0,
        }
    }

    /// Its name on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Experiment::Locomotion => "locomotion",
            Experiment::Stand => "stand",
            Experiment::Tracking => "tracking",
            Experiment::Shuttle => "shuttle",
            Experiment::Radial => "radial",
            Experiment::Far => "far",
        }
    }
}

/// Everything an eval measured (`results.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Results {
    /// The alam version that measured it.
    pub alam_version: String,
    /// The command that reproduces it.
    pub command: String,
    /// The policy evaluated.
    pub policy: String,
    /// The engine and robot model that measured it where that is not alam's own rapier world
    /// (`scripts/sim2sim_mujoco.py` writes one: e.g. "mujoco 4.2.0, urdf: go1.urdf").
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub simulator: Option<String>,
    /// The settings.
    pub config: EvalConfig,
    /// The experiment a stop (Ctrl-C) cut short: it and the ones after it are missing.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub interrupted: Option<Experiment>,
    /// Stage 1's locomotion policy.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub locomotion: Option<locomotion::LocomotionResult>,
    /// §4.2.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub stand: Option<stand::StandResult>,
    /// §4.3.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub tracking: Option<tracking::TrackingResult>,
    /// §4.4.1.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub shuttle: Option<shuttle::ShuttleResult>,
    /// §4.4.2.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub radial: Option<radial::RadialResult>,
    /// §4.5.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub far: Option<far::FarResult>,
}

/// The mean of `v` (None if empty).
pub fn mean(v: &[f32]) -> Option<f32> {
    (!v.is_empty()).then(|| (v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64) as f32)
}

/// Runs `experiments` with `policy` on `setup`'s envs, writing each experiment's MCAP
/// (`OUT/<experiment>.mcap`) into `out` when `cfg.scene_envs > 0`; `started` is told each
/// experiment as it begins. A stop ([`EvalSetup::with_stop`]) ends the eval with the
/// experiments finished so far and the one it cut short in [`Results::interrupted`].
pub fn evaluate(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &EvalConfig,
    experiments: &[Experiment],
    out: &Path,
    started: &mut dyn FnMut(Experiment),
) -> Result<Results, EvalError> {
    let mut results = Results {
        alam_version: env!("CARGO_PKG_VERSION").to_string(),
        policy: policy.name(),
        config: cfg.clone(),
        ..Results::default()
    };
    for &e in experiments {
        started(e);
        match run_one(setup, policy, cfg, e, out, &mut results) {
            Err(EvalError::Interrupted) => {
                results.interrupted = Some(e);
                break;
            }
            r => r?,
        }
    }
    Ok(results)
}

/// Runs one experiment into its field of `results`.
fn run_one(
    setup: &EvalSetup,
    policy: &dyn Policy,
    cfg: &EvalConfig,
    e: Experiment,
    out: &Path,
    results: &mut Results,
) -> Result<(), EvalError> {
    let batch = cfg.batch_envs;
    if e == Experiment::Locomotion {
        results.locomotion = Some(locomotion::run(setup, policy, &cfg.locomotion, batch)?);
        return Ok(());
    }
    let mut scene = if cfg.scene_envs > 0 {
        let path = out.join(format!("{}.mcap", e.name()));
        Some(harness::Scene::create(&path, setup.model(), cfg.scene_envs, e.scene_spacing())?)
    } else {
        None
    };
    let s = scene.as_mut();
    // Each run leaves its result in `results`; a stop still closes the scene drawn so far.
    let ran = (|| -> Result<(), EvalError> {
        match e {
            Experiment::Locomotion => unreachable!("run above"),
            Experiment::Stand => results.stand = Some(stand::run(setup, policy, &cfg.stand, batch, s)?),
            Experiment::Tracking => {
                let goals = alam_task::goals::protocols::tracking(cfg.tracking.goals, cfg.tracking.seed);
                results.tracking = Some(tracking::run(setup, policy, &cfg.tracking, &goals, batch, s)?);
            }
            Experiment::Shuttle => results.shuttle = Some(shuttle::run(setup, policy, &cfg.shuttle, batch, s)?),
            Experiment::Radial => results.radial = Some(radial::run(setup, policy, &cfg.radial, batch, s)?),
            Experiment::Far => results.far = Some(far::run(setup, policy, &cfg.far, batch, s)?),
        }
        Ok(())
    })();
    if let Some(scene) = scene {
        scene.finish()?;
    }
    ran
}
