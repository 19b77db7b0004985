//! What the fused linear layers' matrix products compute in, and where that is set.

use std::cell::Cell;

use serde::{Deserialize, Serialize};

use crate::amx;

/// What the fused linear layers' matrix products compute in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Matmul {
    /// f32 operands and sums (gemm's AVX-512 / AVX2 kernels).
    #[default]
    F32,
    /// Operands rounded to bf16, f32 sums, on Intel AMX (mixed precision); needs AMX-BF16.
    Bf16,
    /// bf16 where the CPU has AMX-BF16, f32 elsewhere.
    Auto,
}

impl Matmul {
    /// Whether products run in bf16 on this CPU (`Bf16` without AMX-BF16 runs in f32: callers
    /// refuse that setting first, with [`Matmul::check`]).
    pub fn uses_bf16(self) -> bool {
        self != Matmul::F32 && amx::available()
    }

    /// An error naming `key` where `Bf16` is asked of a CPU without AMX-BF16.
    pub fn check(self, key: &str) -> Result<(), String> {
        if self == Matmul::Bf16 && !amx::available() {
            return Err(format!(
                "{key} = \"bf16\" needs a CPU with AMX-BF16 (Intel Xeon 4th generation or later), which this one is not; use \"auto\" or \"f32\""
            ));
        }
        Ok(())
    }
}

thread_local! {
    /// Whether this thread's fused linear layers multiply in bf16.
    static BF16_PRODUCTS: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with the fused linear layers called from this thread multiplying as `matmul` says
/// (the setting is read where a layer's forward or backward starts, on the calling thread).
pub fn with_matmul<R>(matmul: Matmul, f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            BF16_PRODUCTS.set(self.0);
        }
    }
    let _restore = Restore(BF16_PRODUCTS.replace(matmul.uses_bf16()));
    f()
}

pub(crate) fn bf16_products() -> bool {
    BF16_PRODUCTS.get()
}
