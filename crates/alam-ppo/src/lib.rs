//! PPO for alam, in burn: trains any [`VecEnv`]; it never sees the robot.

pub mod adaptation;
pub mod bench;
pub mod checkpoint;
pub mod env;
pub mod modules;
pub mod normalizer;
pub mod pendulum;
pub mod ppo;
pub mod rng;
pub mod runner;
pub mod storage;
pub mod student;
pub mod symmetry;

pub use checkpoint::CheckpointError;
pub use env::{Transition, VecEnv};
pub use ppo::{Matmul, Ppo, PpoConfig, UpdateStats};
pub use runner::{IterationStats, RolloutState, Runner};
