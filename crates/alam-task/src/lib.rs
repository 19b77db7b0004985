//! The paper's two MDPs on the Go1 simulator (§3.1–3.3, Tables 1–3): the locomotion task and
//! the manipulation & base-command task. Reward terms are pure functions of the simulator's
//! state read-out, each a small named function with its weight in config.

pub mod actions;
pub mod config;
pub mod curriculum;
pub mod geometry;
pub mod goals;
pub mod legs;
pub mod locomotion;
pub mod manipulation;
pub mod obs;
pub mod rewards;
pub mod scripted;
pub mod task;

pub use config::TaskConfig;
pub use locomotion::{LocomotionSnapshot, LocomotionTask};
pub use manipulation::{MANIPULATION_ACTIONS, ManipulationSnapshot, ManipulationTask};
pub use obs::{LEG_MIRROR, Mirror, ObsLayout};
pub use task::{StepOutput, TaskError};
