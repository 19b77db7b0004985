//! The alam training pipeline (paper Fig. 2): stage 1 trains the locomotion policy with the
//! privileged encoder, stage 2 the history adaptation module, stage 3 the manipulation &
//! base-command policy on top of the frozen locomotion policy. Checkpoints, resume and the
//! `train.mcap` log live here; the CLI only parses flags and draws progress.

pub mod config;
pub mod envs;
pub mod export;
pub mod metrics;
pub mod onnx;
pub mod pipeline;
pub mod run;
pub mod trained;

pub use config::{ConfigError, TrainConfig};
pub use pipeline::{
    IterationReport, Progress, SavedCheckpoint, TrainError, TrainOptions, TrainOutcome, keep_best_again, train,
};
pub use run::{RunDir, Stage};
