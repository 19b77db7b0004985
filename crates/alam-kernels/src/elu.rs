//! ELU (α = 1) as a burn backend extension: one vectorised, multi-threaded pass forward and one
//! backward, where burn's primitive ops take five element-wise passes each way (the clamp, its
//! mask, a scalar `exp` that the backward evaluates again, two subtractions). The backward
//! reads the saved output: dELU/dx = 1 for y > 0, y + 1 below.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::{DType, Tensor, TensorData};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::simd::{CHUNK, exp_nonpositive, wide};

/// The extension: ELU (α = 1) and its backward from the output.
#[backend_extension(Flex, Autodiff)]
pub trait FusedElu: Backend {
    /// ELU(x) = x for x > 0, eˣ − 1 otherwise.
    fn fused_elu(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The gradient of ELU at the input whose output was `y`, times `grad`.
    fn fused_elu_backward(grad: FloatTensor<Self>, y: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// ELU through the fused kernel (the CPU backend, with or without autodiff).
pub fn elu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedElu>::fused_elu(x.into_dispatch()))
}

/// ELU composed of burn's primitive ops, as x − m + exp(m) − 1 with m = min(x, 0) (so `exp`
/// never sees a positive argument): the reference the fused kernel is tested against.
pub fn elu_composed<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let m = x.clone().clamp_max(0.0);
    x - m.clone() + m.exp().sub_scalar(1.0)
}

pub(crate) fn contiguous_f32(t: &FlexTensor) -> (FlexTensor, burn::tensor::Shape) {
    assert_eq!(t.dtype(), DType::F32, "the fused ELU runs on f32 tensors");
    let t = t.to_contiguous();
    let shape = t.layout().shape().clone();
    (t, shape)
}

/// Applies `f` to each element of `a` (and `b`, same shape) into a new tensor.
fn map2(a: &FlexTensor, b: Option<&FlexTensor>, f: impl Fn(f32, f32) -> f32 + Sync) -> FlexTensor {
    let (a, shape) = contiguous_f32(a);
    let b = b.map(|b| contiguous_f32(b).0);
    let xa = a.as_slice::<f32>().expect("contiguous f32");
    let xb = b.as_ref().map(|b| b.as_slice::<f32>().expect("contiguous f32"));
    // Written once below, so the buffer is not zeroed first (a fresh 50 MB buffer per layer and
    // mini-batch at the paper's sizes).
    let mut out: Vec<f32> = Vec::with_capacity(xa.len());
    let dst = &mut out.spare_capacity_mut()[..xa.len()];
    match xb {
        Some(xb) => {
            assert_eq!(xa.len(), xb.len(), "the fused ELU backward needs equal shapes");
            dst.par_chunks_mut(CHUNK).zip(xa.par_chunks(CHUNK)).zip(xb.par_chunks(CHUNK)).for_each(|((o, a), b)| {
                wide!({
                    for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                        o.write(f(a, b));
                    }
                })
            })
        }
        None => dst.par_chunks_mut(CHUNK).zip(xa.par_chunks(CHUNK)).for_each(|(o, a)| {
            wide!({
                for (o, &a) in o.iter_mut().zip(a) {
                    o.write(f(a, 0.0));
                }
            })
        }),
    }
    // SAFETY: the loops above wrote every one of the first `xa.len()` elements.
    unsafe { out.set_len(xa.len()) };
    FlexTensor::from_data(TensorData::new(out, shape))
}

impl FusedElu for Flex {
    fn fused_elu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        map2(&x, None, |x, _| if x > 0.0 { x } else { exp_nonpositive(x) - 1.0 })
    }

    fn fused_elu_backward(grad: FloatTensor<Self>, y: FloatTensor<Self>) -> FloatTensor<Self> {
        map2(&grad, Some(&y), |g, y| if y > 0.0 { g } else { g * (y + 1.0) })
    }
}

#[derive(Debug)]
struct EluBackward;

impl<B: Backend + FusedElu> Backward<B, 1> for EluBackward {
    /// The forward output y.
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let y = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| B::fused_elu_backward(grad, y));
    }
}

impl<B: Backend + FusedElu, C: CheckpointStrategy> FusedElu for Autodiff<B, C> {
    fn fused_elu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        match EluBackward.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let y = B::fused_elu(x.into_primitive());
                prep.finish(y.clone(), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_elu(x.into_primitive())),
        }
    }

    fn fused_elu_backward(grad: FloatTensor<Self>, y: FloatTensor<Self>) -> FloatTensor<Self> {
        // Used inside backward passes only, which are not differentiated again.
        Self::from_inner(B::fused_elu_backward(Self::inner(grad), Self::inner(y)))
    }
}
