//! alam's CPU kernels for burn's Flex backend: fused ELU, linear layer and MLP (forward and
//! backward, as backend extensions), the SIMD dispatch they run under, and Intel AMX bf16
//! products. The learner (alam-ppo) calls them through its modules; nothing here knows PPO.

pub mod amx;
pub mod elu;
pub mod linear;
pub mod mlp;
pub mod precision;
mod simd;

pub use elu::{elu, elu_composed};
pub use linear::linear;
pub use mlp::mlp;
pub use precision::Products;
