//! The linear layer y = x·W + b with an optional ELU, forward and backward, as a burn backend
//! extension. It works in blocks of rows that stay in cache: each block's product, then its
//! bias and ELU; backward, dz and the bias sums in one pass. Its products run in f32 (gemm) or,
//! with [`crate::Products::Bf16`], in bf16 on Intel AMX ([`crate::amx`]), where the backward
//! does all of a block's work at once. [`crate::mlp`] runs a whole MLP with the same per-block
//! arithmetic; tests hold both to burn's own ops for equal values and gradients.

use std::cell::Cell;
use std::mem::MaybeUninit;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::{Tensor, TensorData};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::amx;
use crate::elu::contiguous_f32;
use crate::precision::Products;
use crate::simd::{exp_nonpositive, wide};

/// The extension: a linear layer y = x·W + b, optionally followed by ELU, with its backward.
///
/// On Flex, burn's `linear` is a matmul into a zero-filled buffer that is then copied to align
/// it, followed by a broadcast bias add into another buffer: four passes over every
/// activation before the ELU's own. Here the matrix multiply writes straight into an
/// uninitialised buffer and one pass adds the bias and applies the ELU in place; backward, one
/// pass forms the pre-activation gradient and the bias gradient together.
#[backend_extension(Flex, Autodiff)]
pub trait FusedLinear: Backend {
    /// y = x·W + b, then ELU when `elu`; x is `[rows, in]`, W `[in, out]`, b `[out]`; the
    /// products (and the backward's) in bf16 on AMX when `bf16`, else in f32.
    fn fused_linear(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        elu: bool,
        bf16: bool,
    ) -> FloatTensor<Self>;
}

/// The fused linear layer's backward, on the backend under autodiff.
pub trait FusedLinearBackward: Backend {
    /// The backward from the output gradient and the output y (read when `elu`): (dx = dz·Wᵀ
    /// when `w` is given, dW = xᵀ·dz when `x` is, db = the column sums of dz), with dz the
    /// gradient at the pre-activation; products in bf16 on AMX when `bf16`.
    fn fused_linear_backward(
        grad: FloatTensor<Self>,
        y: Option<FloatTensor<Self>>,
        x: Option<FloatTensor<Self>>,
        w: Option<FloatTensor<Self>>,
        elu: bool,
        bf16: bool,
    ) -> (Option<FloatTensor<Self>>, Option<FloatTensor<Self>>, FloatTensor<Self>);
}

/// `layer(x)`, then ELU when `elu`, through the fused kernels (the CPU backend, with or without
/// autodiff), its products (forward and backward) as `products` says.
pub fn linear(x: Tensor<2>, layer: &burn::nn::Linear, elu: bool, products: Products) -> Tensor<2> {
    let b = layer.bias.as_ref().expect("alam's linear layers have a bias").val();
    Tensor::from_dispatch(<Dispatch as FusedLinear>::fused_linear(
        x.into_dispatch(),
        layer.weight.val().into_dispatch(),
        b.into_dispatch(),
        elu,
        products.on_amx(),
    ))
}

/// Rows per parallel task of the row-wise passes: a block of activations (256 × 256 floats is
/// 256 KiB) stays in a core's L2 cache between the matrix multiply that writes it and the
/// pass that adds the bias and applies the ELU.
pub(crate) const ROW_BLOCK: usize = 256;

/// Rows of block `b` of [`ROW_BLOCK`] rows in a batch of `m` (the last block may be short).
pub(crate) fn block_rows(b: usize, m: usize) -> std::ops::Range<usize> {
    b * ROW_BLOCK..m.min((b + 1) * ROW_BLOCK)
}

pub(crate) fn matrix(t: &FlexTensor) -> (FlexTensor, usize, usize) {
    let (t, shape) = contiguous_f32(t);
    assert_eq!(shape.num_dims(), 2, "the fused linear layer takes matrices, got shape {shape:?}");
    (t, shape[0], shape[1])
}

/// `lhs·rhs` (or with either transposed) written into `out`, `[m, n]`, uninitialised on entry.
/// `lhs` is `[m, k]` (`[k, m]` when `lhs_t`), `rhs` `[k, n]` (`[n, k]` when `rhs_t`).
#[allow(clippy::too_many_arguments)]
fn gemm_into(
    out: &mut [MaybeUninit<f32>],
    lhs: &[f32],
    lhs_t: bool,
    rhs: &[f32],
    rhs_t: bool,
    (m, k, n): (usize, usize, usize),
    parallelism: gemm::Parallelism,
) {
    assert!(lhs.len() == m * k && rhs.len() == k * n && out.len() == m * n, "matmul operand sizes");
    let (lhs_cs, lhs_rs) = if lhs_t { (m as isize, 1) } else { (1, k as isize) };
    let (rhs_cs, rhs_rs) = if rhs_t { (k as isize, 1) } else { (1, n as isize) };
    // SAFETY: the pointers and strides describe the checked slices; with `read_dst` false gemm
    // only writes `out`, every one of its `m·n` elements.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr().cast::<f32>(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            rhs_cs,
            rhs_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// `lhs·rhs` (or with either transposed, as [`gemm_into`]) into a new `[m, n]` buffer.
fn matmul(lhs: &[f32], lhs_t: bool, rhs: &[f32], rhs_t: bool, m: usize, k: usize, n: usize) -> Vec<f32> {
    // As Flex: below this many multiply-adds threads cost more than they save.
    let parallelism = if m * n * k >= 192 * 192 * 192 { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
    let mut out: Vec<f32> = Vec::with_capacity(m * n);
    gemm_into(&mut out.spare_capacity_mut()[..m * n], lhs, lhs_t, rhs, rhs_t, (m, k, n), parallelism);
    // SAFETY: the product wrote all `m·n` elements.
    unsafe { out.set_len(m * n) };
    out
}

pub(crate) fn tensor(v: Vec<f32>, shape: &[usize]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(v, shape.to_vec()))
}

#[inline(always)]
fn elu_scalar(z: f32) -> f32 {
    if z > 0.0 { z } else { exp_nonpositive(z) - 1.0 }
}

/// Adds `bias` to every row of the block `yb` and applies the ELU when `elu`, in place.
pub(crate) fn bias_and_elu(yb: &mut [f32], bias: &[f32], elu: bool) {
    wide!({
        for row in yb.chunks_exact_mut(bias.len()) {
            if elu {
                row.iter_mut().zip(bias).for_each(|(y, &b)| *y = elu_scalar(*y + b));
            } else {
                row.iter_mut().zip(bias).for_each(|(y, &b)| *y += b);
            }
        }
    })
}

impl FusedLinear for Flex {
    fn fused_linear(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        elu: bool,
        bf16: bool,
    ) -> FloatTensor<Self> {
        let (x, m, k) = matrix(&x);
        let (w, kw, n) = matrix(&w);
        let (b, _) = contiguous_f32(&b);
        assert_eq!(k, kw, "linear: input width {k} against weight rows {kw}");
        let bias = b.as_slice::<f32>().expect("contiguous f32");
        assert_eq!(bias.len(), n, "linear: bias length");
        let (xs, ws) = (x.as_slice::<f32>().expect("f32"), w.as_slice::<f32>().expect("f32"));
        let packed = bf16.then(|| amx::PackedRhs::new(ws, false, k, n));
        let mut y: Vec<f32> = Vec::with_capacity(m * n);
        // Each block of rows: its product, then the bias and ELU while it is still in cache.
        y.spare_capacity_mut()[..m * n].par_chunks_mut(ROW_BLOCK * n).zip(xs.par_chunks(ROW_BLOCK * k)).for_each(
            |(yb, xb)| {
                let rows = xb.len() / k;
                match &packed {
                    Some(w) => amx::matmul_rows(yb, xb, false, rows, w, 0..rows),
                    None => gemm_into(yb, xb, false, ws, false, (rows, k, n), gemm::Parallelism::None),
                }
                // SAFETY: the product initialised the block.
                bias_and_elu(unsafe { &mut *(yb as *mut [MaybeUninit<f32>] as *mut [f32]) }, bias, elu);
            },
        );
        // SAFETY: the blocks cover all `m·n` elements.
        unsafe { y.set_len(m * n) };
        tensor(y, &[m, n])
    }
}

impl FusedLinearBackward for Flex {
    fn fused_linear_backward(
        grad: FlexTensor,
        y: Option<FlexTensor>,
        x: Option<FlexTensor>,
        w: Option<FlexTensor>,
        elu: bool,
        bf16: bool,
    ) -> (Option<FlexTensor>, Option<FlexTensor>, FlexTensor) {
        if bf16 {
            return backward_in_blocks(&grad, y.as_ref(), x.as_ref(), w.as_ref(), elu);
        }
        let (dz, db) = output_backward(grad, y, elu);
        let dx = w.map(|w| x_backward(&w, &dz));
        let dw = x.map(|x| weight_backward(&x, &dz));
        (dx, dw, db)
    }
}

/// One block of rows of the output gradient `gb` (rows of `n`): its column sums, and with
/// `elu_out` = (the output's block, dz's block) dz = grad·ELU′ (from the output: 1 above zero,
/// y + 1 below) and the sums of dz. Without it dz is the gradient itself.
fn dz_and_sums(n: usize, gb: &[f32], elu_out: Option<(&[f32], &mut [MaybeUninit<f32>])>) -> Vec<f32> {
    let mut sums = vec![0.0f32; n];
    wide!({
        match elu_out {
            Some((yb, dzb)) => {
                for ((g_row, y_row), dz_row) in gb.chunks_exact(n).zip(yb.chunks_exact(n)).zip(dzb.chunks_exact_mut(n))
                {
                    for (((s, d), &g), &y) in sums.iter_mut().zip(dz_row).zip(g_row).zip(y_row) {
                        let v = if y > 0.0 { g } else { g * (y + 1.0) };
                        d.write(v);
                        *s += v;
                    }
                }
            }
            None => gb.chunks_exact(n).for_each(|g_row| sums.iter_mut().zip(g_row).for_each(|(s, &g)| *s += g)),
        }
    });
    sums
}

/// The saved output y, `[m, n]` like the gradient, when the backward goes through the ELU.
fn elu_output(y: Option<&FlexTensor>, elu: bool, (m, n): (usize, usize)) -> Option<FlexTensor> {
    elu.then(|| {
        let (y, my, ny) = matrix(y.expect("the ELU's backward reads its output"));
        assert_eq!((m, n), (my, ny), "linear backward: gradient and output shapes");
        y
    })
}

/// The bias gradient: the blocks' column sums added in block order, the same bits for any
/// thread count.
pub(crate) fn sum_in_order<'a>(parts: impl IntoIterator<Item = &'a [f32]>, n: usize) -> FlexTensor {
    let mut db = vec![0.0f32; n];
    for p in parts {
        db.iter_mut().zip(p).for_each(|(d, &v)| *d += v);
    }
    tensor(db, &[n])
}

thread_local! {
    /// Each thread's block of dz in [`backward_in_blocks`]: taken, and put back when the block
    /// is done. The weight gradient packs in parallel inside a block, and a thread waiting
    /// there runs other blocks, which then take a buffer of their own (a `RefCell` borrowed
    /// across that wait would panic).
    static DZ_BLOCK: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
}

/// One layer's backward on one block of rows with bf16 products, from the gradient `g` at its
/// output (rows of `n`): dz (through the ELU from the output's block `y` when given, else `g`
/// itself; in `dz_buf`), its column sums, dx = dz·Wᵀ into the given block (Wᵀ packed, `[n, k]`),
/// and with the input's block `x` this block's part of dW = xᵀ·dz.
pub(crate) fn block_backward(
    g: &[f32],
    y: Option<&[f32]>,
    x: Option<&[f32]>,
    dx: Option<(&amx::PackedRhs, &mut [MaybeUninit<f32>])>,
    dz_buf: &mut Vec<f32>,
    (k, n): (usize, usize),
) -> (Vec<f32>, Option<Vec<f32>>) {
    let rows = g.len() / n;
    let (sums, dz) = match y {
        Some(y) => {
            dz_buf.resize(rows * n, 0.0);
            // SAFETY: f32 has no invalid bit patterns; `dz_and_sums` writes every element.
            let dst = unsafe { &mut *(dz_buf.as_mut_slice() as *mut [f32] as *mut [MaybeUninit<f32>]) };
            (dz_and_sums(n, g, Some((y, dst))), &dz_buf[..])
        }
        None => (dz_and_sums(n, g, None), g),
    };
    if let Some((wt, dx)) = dx {
        amx::matmul_rows(dx, dz, false, rows, wt, 0..rows);
    }
    (sums, x.map(|x| amx::weight_gradient_block(x, dz, k, n)))
}

/// The whole backward with bf16 products, one task per block of [`ROW_BLOCK`] rows:
/// its dz and bias sums, its rows of dx = dz·Wᵀ, and its part of dW = xᵀ·dz, while the block's
/// dz is in cache (dz is never written out whole). The blocks' sums are added in block order:
/// the same bits for any thread count.
fn backward_in_blocks(
    grad: &FlexTensor,
    y: Option<&FlexTensor>,
    x: Option<&FlexTensor>,
    w: Option<&FlexTensor>,
    elu: bool,
) -> (Option<FlexTensor>, Option<FlexTensor>, FlexTensor) {
    const ROWS: usize = ROW_BLOCK;
    let (g, m, n) = matrix(grad);
    let gs = g.as_slice::<f32>().expect("f32");
    let y = elu_output(y, elu, (m, n));
    let ys = y.as_ref().map(|y| y.as_slice::<f32>().expect("f32"));
    let x = x.map(matrix);
    let w = w.map(matrix);
    let k = match (&x, &w) {
        (Some((_, mx, k)), _) => {
            assert_eq!(*mx, m, "linear backward: input rows against gradient rows");
            *k
        }
        (None, Some((_, k, _))) => *k,
        (None, None) => 0,
    };
    let xs = x.as_ref().map(|(x, _, _)| x.as_slice::<f32>().expect("f32"));
    // Wᵀ, `[n, k]`, packed once for every block's dx.
    let wt = w.as_ref().map(|(w, _, nw)| {
        assert_eq!(*nw, n, "linear backward: weight columns against gradient width");
        amx::PackedRhs::new(w.as_slice::<f32>().expect("f32"), true, n, k)
    });
    let block = |b: usize, dx: Option<&mut [MaybeUninit<f32>]>| -> (Vec<f32>, Option<Vec<f32>>) {
        let r = block_rows(b, m);
        let mut buf = DZ_BLOCK.take();
        let part = block_backward(
            &gs[r.start * n..r.end * n],
            ys.map(|ys| &ys[r.start * n..r.end * n]),
            xs.map(|xs| &xs[r.start * k..r.end * k]),
            wt.as_ref().zip(dx),
            &mut buf,
            (k, n),
        );
        DZ_BLOCK.set(buf);
        part
    };
    let blocks = m.div_ceil(ROWS);
    let mut dx_buf: Vec<f32> = Vec::with_capacity(if wt.is_some() { m * k } else { 0 });
    let parts: Vec<(Vec<f32>, Option<Vec<f32>>)> = if wt.is_some() {
        dx_buf.spare_capacity_mut()[..m * k]
            .par_chunks_mut(ROWS * k)
            .enumerate()
            .map(|(b, dx)| block(b, Some(dx)))
            .collect()
    } else {
        (0..blocks).into_par_iter().map(|b| block(b, None)).collect()
    };
    let db = sum_in_order(parts.iter().map(|(sums, _)| &sums[..]), n);
    let dx = wt.is_some().then(|| {
        // SAFETY: the blocks wrote all `m·k` elements.
        unsafe { dx_buf.set_len(m * k) };
        tensor(dx_buf, &[m, k])
    });
    let dw = xs.map(|_| {
        let dw_blocks = parts.iter().map(|(_, dw)| &dw.as_ref().expect("each block's dW")[..]);
        tensor(amx::sum_weight_gradients(dw_blocks, k, n), &[k, n])
    });
    (dx, dw, db)
}

/// dz from the output gradient (through the ELU, from its output y, when `elu`) and its column
/// sums, the bias gradient.
fn output_backward(grad: FlexTensor, y: Option<FlexTensor>, elu: bool) -> (FlexTensor, FlexTensor) {
    let (g, m, n) = matrix(&grad);
    let gs = g.as_slice::<f32>().expect("f32");
    let y = elu_output(y.as_ref(), elu, (m, n));
    let ys = y.as_ref().map(|y| y.as_slice::<f32>().expect("f32"));
    // One pass per block of rows: dz = grad·ELU′ (from the output: 1 above zero, y + 1
    // below) and the block's column sums.
    let mut dz_buf: Vec<f32> = if elu { Vec::with_capacity(m * n) } else { Vec::new() };
    let partial: Vec<Vec<f32>> = match ys {
        Some(ys) => dz_buf.spare_capacity_mut()[..m * n]
            .par_chunks_mut(ROW_BLOCK * n)
            .zip(gs.par_chunks(ROW_BLOCK * n))
            .zip(ys.par_chunks(ROW_BLOCK * n))
            .map(|((dzb, gb), yb)| dz_and_sums(n, gb, Some((yb, dzb))))
            .collect(),
        None => gs.par_chunks(ROW_BLOCK * n).map(|gb| dz_and_sums(n, gb, None)).collect(),
    };
    let db = sum_in_order(partial.iter().map(|p| &p[..]), n);
    let dz = if elu {
        // SAFETY: the blocks wrote all `m·n` elements.
        unsafe { dz_buf.set_len(m * n) };
        tensor(dz_buf, &[m, n])
    } else {
        g
    };
    (dz, db)
}

/// dz·Wᵀ: the input gradient.
fn x_backward(w: &FlexTensor, dz: &FlexTensor) -> FlexTensor {
    let (w, k, n) = matrix(w);
    let (dz, m, nz) = matrix(dz);
    assert_eq!(n, nz, "linear backward: weight columns against gradient width");
    tensor(matmul(dz.as_slice().expect("f32"), false, w.as_slice().expect("f32"), true, m, n, k), &[m, k])
}

/// xᵀ·dz: the weight gradient.
fn weight_backward(x: &FlexTensor, dz: &FlexTensor) -> FlexTensor {
    let (x, m, k) = matrix(x);
    let (dz, mz, n) = matrix(dz);
    assert_eq!(m, mz, "linear backward: input rows against gradient rows");
    tensor(matmul(x.as_slice().expect("f32"), true, dz.as_slice().expect("f32"), false, k, m, n), &[k, n])
}

#[derive(Debug)]
struct LinearBackward {
    elu: bool,
    bf16: bool,
}

impl<B: Backend + FusedLinearBackward> Backward<B, 3> for LinearBackward {
    /// x (when W needs a gradient), W (when x does) and the output y (when ELU follows).
    type State = (Option<FloatTensor<B>>, Option<FloatTensor<B>>, Option<FloatTensor<B>>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, w, y) = ops.state;
        let (dx, dw, db) = B::fused_linear_backward(grad, y, x, w, self.elu, self.bf16);
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<B>(node.id, dx);
        }
        if let (Some(node), Some(dw)) = (node_w, dw) {
            grads.register::<B>(node.id, dw);
        }
        if let Some(node) = node_b {
            grads.register::<B>(node.id, db);
        }
    }
}

impl<B: Backend + FusedLinear + FusedLinearBackward, C: CheckpointStrategy> FusedLinear for Autodiff<B, C> {
    fn fused_linear(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        elu: bool,
        bf16: bool,
    ) -> FloatTensor<Self> {
        let (x_tracked, w_tracked) = (x.is_tracked(), w.is_tracked());
        let ops = LinearBackward { elu, bf16 };
        match ops.prepare::<C>([x.node(), w.node(), b.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (x, w) = (x.into_primitive(), w.into_primitive());
                let y = B::fused_linear(x.clone(), w.clone(), b.into_primitive(), elu, bf16);
                let state = (w_tracked.then_some(x), x_tracked.then_some(w), elu.then(|| y.clone()));
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::fused_linear(x.into_primitive(), w.into_primitive(), b.into_primitive(), elu, bf16))
            }
        }
    }
}
