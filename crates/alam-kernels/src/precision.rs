//! What a fused layer's matrix products compute in: a value each call carries.

use crate::amx;

/// The precision of a fused linear layer's (or MLP's) matrix products, forward and backward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Products {
    /// f32 operands and sums (gemm's AVX-512 / AVX2 kernels).
    #[default]
    F32,
    /// Operands rounded to bf16, f32 sums, on Intel AMX (mixed precision); f32 on a CPU
    /// without AMX-BF16.
    Bf16,
}

impl Products {
    /// Whether these products run on AMX's bf16 tiles on this CPU.
    pub fn on_amx(self) -> bool {
        self == Products::Bf16 && amx::available()
    }
}
