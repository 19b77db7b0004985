//! A whole MLP as one op when the products run in bf16 (burn backend extension): each block of
//! rows goes through every layer in one task, forward and backward, so the activations and
//! their gradients between layers are made and used while they are in the core's cache. The
//! per-block arithmetic and the order of the blocks' sums are [`crate::linear::linear`]'s, so
//! the values and gradients are its own, bit for bit (tests hold the two together). What it
//! saves: forward, a read of every hidden activation from memory; backward, a write and a read
//! of every hidden activation's gradient; and the autodiff graph holds one node per MLP, not
//! one per layer. With f32 products the MLP runs layer by layer.

use std::cell::Cell;
use std::mem::MaybeUninit;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::nn::Linear;
use burn::tensor::Tensor;
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::amx;
use crate::elu::contiguous_f32;
use crate::linear::{ROW_BLOCK, bias_and_elu, block_backward, block_rows, matrix, sum_in_order, tensor};
use crate::precision::Products;

/// The extension: an MLP of three or four layers (two or three hidden, as the paper's and the
/// default config's networks) with ELU after every layer but the last, bf16 products;
/// `p` = [W₁, b₁, W₂, b₂, …], W `[in, out]`. (Backend extensions take neither a `Vec` nor an
/// `Option` of tensors, hence one argument per parameter and one op per depth.)
#[allow(clippy::too_many_arguments)]
#[backend_extension(Flex, Autodiff)]
pub trait FusedMlp: Backend {
    /// The three-layer MLP's output for x `[rows, in]`.
    fn fused_mlp3(
        x: FloatTensor<Self>,
        p0: FloatTensor<Self>,
        p1: FloatTensor<Self>,
        p2: FloatTensor<Self>,
        p3: FloatTensor<Self>,
        p4: FloatTensor<Self>,
        p5: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
    /// The four-layer MLP's output for x `[rows, in]`.
    fn fused_mlp4(
        x: FloatTensor<Self>,
        p0: FloatTensor<Self>,
        p1: FloatTensor<Self>,
        p2: FloatTensor<Self>,
        p3: FloatTensor<Self>,
        p4: FloatTensor<Self>,
        p5: FloatTensor<Self>,
        p6: FloatTensor<Self>,
        p7: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// The fused MLP's forward and backward on the backend under autodiff.
pub trait FusedMlpKernels: Backend {
    /// Every layer's output, input side first.
    fn mlp_forward(x: &FloatTensor<Self>, params: &[FloatTensor<Self>]) -> Vec<FloatTensor<Self>>;
    /// From the output gradient: dx (when `x_grad`) and the gradients of `params`, in order.
    fn mlp_backward(
        grad: FloatTensor<Self>,
        x: &FloatTensor<Self>,
        params: &[FloatTensor<Self>],
        outputs: &[FloatTensor<Self>],
        x_grad: bool,
    ) -> (Option<FloatTensor<Self>>, Vec<FloatTensor<Self>>);
}

/// The MLP `layers` on x, with ELU between layers, its products as `products` says: one op
/// where they run in bf16 on AMX, else [`crate::linear::linear`] layer by layer.
pub fn mlp(x: Tensor<2>, layers: &[Linear], products: Products) -> Tensor<2> {
    let n = layers.len();
    if !products.on_amx() || !(3..=4).contains(&n) {
        return layers.iter().enumerate().fold(x, |x, (i, layer)| crate::linear::linear(x, layer, i + 1 < n, products));
    }
    let mut p = layers.iter().flat_map(|l| {
        let b = l.bias.as_ref().expect("alam's linear layers have a bias").val();
        [l.weight.val().into_dispatch(), b.into_dispatch()]
    });
    let mut next = || p.next().expect("two parameters per layer");
    let x = x.into_dispatch();
    Tensor::from_dispatch(if n == 3 {
        <Dispatch as FusedMlp>::fused_mlp3(x, next(), next(), next(), next(), next(), next())
    } else {
        <Dispatch as FusedMlp>::fused_mlp4(x, next(), next(), next(), next(), next(), next(), next(), next())
    })
}

/// One layer's parameters (contiguous), and its input and output widths.
struct Layer {
    w: FlexTensor,
    b: FlexTensor,
    k: usize,
    n: usize,
}

impl Layer {
    fn w(&self) -> &[f32] {
        self.w.as_slice().expect("contiguous f32")
    }

    fn b(&self) -> &[f32] {
        self.b.as_slice().expect("contiguous f32")
    }
}

/// The layers of `params`, checked against the input width.
fn layers(params: &[FlexTensor], input: usize) -> Vec<Layer> {
    assert!(!params.is_empty() && params.len().is_multiple_of(2), "fused MLP: weight and bias per layer");
    let mut k = input;
    params
        .chunks_exact(2)
        .map(|wb| {
            let (w, kw, n) = matrix(&wb[0]);
            let (b, _) = contiguous_f32(&wb[1]);
            assert_eq!(kw, k, "fused MLP: layer input {kw} against the width before it {k}");
            assert_eq!(b.as_slice::<f32>().expect("f32").len(), n, "fused MLP: bias length");
            k = n;
            Layer { w, b, k: kw, n }
        })
        .collect()
}

/// A buffer's start, shared by the tasks that write its disjoint row blocks.
#[derive(Clone, Copy)]
struct Rows(*mut f32);
// SAFETY: each task writes only its own block of rows (see the uses).
unsafe impl Send for Rows {}
unsafe impl Sync for Rows {}

impl Rows {
    /// Rows `r` of a buffer `width` wide, uninitialised.
    ///
    /// # Safety
    /// The buffer holds at least `r.end · width` elements, and no one else touches these rows
    /// while the slice lives.
    #[allow(clippy::mut_from_ref)]
    unsafe fn block(&self, r: &std::ops::Range<usize>, width: usize) -> &mut [MaybeUninit<f32>] {
        // SAFETY: the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(r.start * width).cast(), r.len() * width) }
    }
}

/// Every layer's output of the MLP on x: one task per block of rows through all the layers.
fn forward_blocks(x: &FlexTensor, params: &[FlexTensor]) -> Vec<FlexTensor> {
    let (x, m, k) = matrix(x);
    let xs = x.as_slice::<f32>().expect("f32");
    let layers = layers(params, k);
    let packed: Vec<amx::PackedRhs> = layers.iter().map(|l| amx::PackedRhs::new(l.w(), false, l.k, l.n)).collect();
    let mut outputs: Vec<Vec<f32>> = layers.iter().map(|l| Vec::with_capacity(m * l.n)).collect();
    let starts: Vec<Rows> = outputs.iter_mut().map(|o| Rows(o.as_mut_ptr())).collect();
    let last = layers.len() - 1;
    (0..m.div_ceil(ROW_BLOCK)).into_par_iter().for_each(|b| {
        let r = block_rows(b, m);
        let mut input = &xs[r.start * k..r.end * k];
        for (l, (layer, w)) in layers.iter().zip(&packed).enumerate() {
            // SAFETY: output l holds m rows of `layer.n`; rows r are this task's alone.
            let out = unsafe { starts[l].block(&r, layer.n) };
            amx::matmul_rows(out, input, false, r.len(), w, 0..r.len());
            // SAFETY: the product initialised the block.
            let out = unsafe { &mut *(out as *mut [MaybeUninit<f32>] as *mut [f32]) };
            bias_and_elu(out, layer.b(), l < last);
            input = out;
        }
    });
    outputs
        .into_iter()
        .zip(&layers)
        .map(|(mut o, l)| {
            // SAFETY: the blocks wrote all `m·n` elements.
            unsafe { o.set_len(m * l.n) };
            tensor(o, &[m, l.n])
        })
        .collect()
}

thread_local! {
    /// Each thread's dz and the two gradients it passes down, in [`backward_blocks`]: taken,
    /// and put back when a block is done (a thread that waits in the weight gradient's nested
    /// parallel packing runs other blocks, which take buffers of their own).
    static BUFFERS: Cell<[Vec<f32>; 3]> = const { Cell::new([Vec::new(), Vec::new(), Vec::new()]) };
}

/// The MLP's backward: one task per block of rows goes down through the layers, forming each
/// layer's dz (through the ELU, from the saved output), bias sums and weight-gradient part, and
/// the gradient at the layer's input, kept in the task's buffer for the layer below. The
/// blocks' parts are added in block order: the same bits for any thread count.
fn backward_blocks(
    grad: &FlexTensor,
    x: &FlexTensor,
    params: &[FlexTensor],
    outputs: &[FlexTensor],
    x_grad: bool,
) -> (Option<FlexTensor>, Vec<FlexTensor>) {
    let (x, m, k0) = matrix(x);
    let xs = x.as_slice::<f32>().expect("f32");
    let layers = layers(params, k0);
    let last = layers.len() - 1;
    let (g, mg, ng) = matrix(grad);
    assert_eq!((mg, ng), (m, layers[last].n), "fused MLP backward: gradient shape");
    let gs = g.as_slice::<f32>().expect("f32");
    let ys: Vec<&[f32]> = outputs.iter().map(|y| y.as_slice::<f32>().expect("contiguous f32 outputs")).collect();
    assert_eq!(ys.len(), layers.len(), "fused MLP backward: one saved output per layer");
    // Wᵀ, `[n, k]`, packed once per layer for every block's input gradient.
    let wt: Vec<Option<amx::PackedRhs>> = layers
        .iter()
        .enumerate()
        .map(|(l, layer)| (l > 0 || x_grad).then(|| amx::PackedRhs::new(layer.w(), true, layer.n, layer.k)))
        .collect();
    let mut dx: Vec<f32> = Vec::with_capacity(if x_grad { m * k0 } else { 0 });
    let dx_rows = Rows(dx.as_mut_ptr());
    let block = |b: usize| -> Vec<(Vec<f32>, Vec<f32>)> {
        let r = block_rows(b, m);
        let [mut dz_buf, mut g_buf, mut next_buf] = BUFFERS.take();
        let mut parts = Vec::with_capacity(layers.len());
        // The gradient at the current layer's output: the op's own for the last layer.
        let mut g_in_buf = false;
        for l in (0..=last).rev() {
            let (k, n) = (layers[l].k, layers[l].n);
            let g: &[f32] = if g_in_buf { &g_buf[..r.len() * n] } else { &gs[r.start * n..r.end * n] };
            let y = (l < last).then(|| &ys[l][r.start * n..r.end * n]);
            let input = if l == 0 { &xs[r.start * k..r.end * k] } else { &ys[l - 1][r.start * k..r.end * k] };
            let dx = match &wt[l] {
                // SAFETY: dx holds m rows of k0; rows r are this task's alone.
                Some(wt) if l == 0 => Some((wt, unsafe { dx_rows.block(&r, k) })),
                Some(wt) => {
                    next_buf.resize(r.len() * k, 0.0);
                    // SAFETY: f32 has no invalid bit patterns; the product writes every element.
                    Some((wt, unsafe { &mut *(&mut next_buf[..] as *mut [f32] as *mut [MaybeUninit<f32>]) }))
                }
                None => None,
            };
            let (sums, dw) = block_backward(g, y, Some(input), dx, &mut dz_buf, (k, n));
            parts.push((sums, dw.expect("the weight gradient of every layer")));
            std::mem::swap(&mut g_buf, &mut next_buf);
            g_in_buf = true;
        }
        BUFFERS.set([dz_buf, g_buf, next_buf]);
        parts.reverse();
        parts
    };
    let blocks: Vec<Vec<(Vec<f32>, Vec<f32>)>> = (0..m.div_ceil(ROW_BLOCK)).into_par_iter().map(block).collect();
    let mut grads = Vec::with_capacity(2 * layers.len());
    for (l, layer) in layers.iter().enumerate() {
        let dw = blocks.iter().map(|p| &p[l].1[..]);
        grads.push(tensor(amx::sum_weight_gradients(dw, layer.k, layer.n), &[layer.k, layer.n]));
        grads.push(sum_in_order(blocks.iter().map(|p| &p[l].0[..]), layer.n));
    }
    let dx = x_grad.then(|| {
        // SAFETY: the blocks wrote all `m·k0` elements.
        unsafe { dx.set_len(m * k0) };
        tensor(dx, &[m, k0])
    });
    (dx, grads)
}

impl FusedMlp for Flex {
    fn fused_mlp3(
        x: FlexTensor,
        p0: FlexTensor,
        p1: FlexTensor,
        p2: FlexTensor,
        p3: FlexTensor,
        p4: FlexTensor,
        p5: FlexTensor,
    ) -> FlexTensor {
        forward_blocks(&x, &[p0, p1, p2, p3, p4, p5]).pop().expect("three layers")
    }

    fn fused_mlp4(
        x: FlexTensor,
        p0: FlexTensor,
        p1: FlexTensor,
        p2: FlexTensor,
        p3: FlexTensor,
        p4: FlexTensor,
        p5: FlexTensor,
        p6: FlexTensor,
        p7: FlexTensor,
    ) -> FlexTensor {
        forward_blocks(&x, &[p0, p1, p2, p3, p4, p5, p6, p7]).pop().expect("four layers")
    }
}

impl FusedMlpKernels for Flex {
    fn mlp_forward(x: &FlexTensor, params: &[FlexTensor]) -> Vec<FlexTensor> {
        forward_blocks(x, params)
    }

    fn mlp_backward(
        grad: FlexTensor,
        x: &FlexTensor,
        params: &[FlexTensor],
        outputs: &[FlexTensor],
        x_grad: bool,
    ) -> (Option<FlexTensor>, Vec<FlexTensor>) {
        backward_blocks(&grad, x, params, outputs, x_grad)
    }
}

#[derive(Debug)]
struct MlpBackward;

impl<B: Backend + FusedMlpKernels, const N: usize> Backward<B, N> for MlpBackward {
    /// x, the parameters and every layer's output.
    type State = (FloatTensor<B>, Vec<FloatTensor<B>>, Vec<FloatTensor<B>>);

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let (x, params, outputs) = ops.state;
        let mut parents = ops.parents.into_iter();
        let node_x = parents.next().expect("x is the first parent");
        let (dx, dparams) = B::mlp_backward(grad, &x, &params, &outputs, node_x.is_some());
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<B>(node.id, dx);
        }
        for (node, g) in parents.zip(dparams) {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

/// The op under autodiff with `N` = 1 + the number of parameters parents.
fn tracked<B, C, const N: usize>(
    x: FloatTensor<Autodiff<B, C>>,
    params: Vec<FloatTensor<Autodiff<B, C>>>,
) -> FloatTensor<Autodiff<B, C>>
where
    B: Backend + FusedMlp + FusedMlpKernels,
    C: CheckpointStrategy,
{
    assert_eq!(params.len() + 1, N, "fused MLP: parents");
    let nodes = std::array::from_fn(|i| if i == 0 { x.node() } else { params[i - 1].node() });
    let primitives = |params: Vec<FloatTensor<Autodiff<B, C>>>| -> Vec<FloatTensor<B>> {
        params.into_iter().map(|p| p.into_primitive()).collect()
    };
    match <MlpBackward as Backward<B, N>>::prepare::<C>(MlpBackward, nodes).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let (x, params) = (x.into_primitive(), primitives(params));
            let outputs = B::mlp_forward(&x, &params);
            let y = outputs.last().expect("at least one layer").clone();
            prep.finish((x, params, outputs), y)
        }
        OpsKind::UnTracked(prep) => {
            let outputs = B::mlp_forward(&x.into_primitive(), &primitives(params));
            prep.finish(outputs.last().expect("at least one layer").clone())
        }
    }
}

impl<B: Backend + FusedMlp + FusedMlpKernels, C: CheckpointStrategy> FusedMlp for Autodiff<B, C> {
    fn fused_mlp3(
        x: FloatTensor<Self>,
        p0: FloatTensor<Self>,
        p1: FloatTensor<Self>,
        p2: FloatTensor<Self>,
        p3: FloatTensor<Self>,
        p4: FloatTensor<Self>,
        p5: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        tracked::<B, C, 7>(x, vec![p0, p1, p2, p3, p4, p5])
    }

    fn fused_mlp4(
        x: FloatTensor<Self>,
        p0: FloatTensor<Self>,
        p1: FloatTensor<Self>,
        p2: FloatTensor<Self>,
        p3: FloatTensor<Self>,
        p4: FloatTensor<Self>,
        p5: FloatTensor<Self>,
        p6: FloatTensor<Self>,
        p7: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        tracked::<B, C, 9>(x, vec![p0, p1, p2, p3, p4, p5, p6, p7])
    }
}
