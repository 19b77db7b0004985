//! rapier3d worlds of the Go1: explicit PD control, contacts, the state read-out rewards and
//! observations share, domain randomisation and batches of envs stepped in parallel.
//!
//! Physics knows no rewards: tasks read [`RobotState`] and set PD targets.

mod batch;
mod config;
mod ground;
mod snapshot;
mod state;
mod world;

pub use batch::{BatchSim, BatchSnapshot, Env, Outcome, SimError, classify, reset_env, worker_pool};
pub use config::{NOMINAL_FRICTION, RandomizationConfig, ResetConfig, SimConfig};
pub use snapshot::{EnvRng, array_rows};
pub use state::{BodyContacts, RobotState, center_of_pressure};
pub use world::{CONTACT_FORCE_THRESHOLD, DomainParams, Go1World, NUM_BODIES, WorldSnapshot};
