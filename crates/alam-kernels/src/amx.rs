//! Matrix products with bf16 operands and f32 sums on Intel AMX (Xeon 4th generation and
//! later): each tile instruction does 16 × 16 × 32 multiply-adds, so on the PPO update's shapes
//! a product takes about a third of the time of the f32 AVX-512 kernels. The operands are
//! rounded to bf16 (8 significant bits, round to nearest even) and every sum is exact f32
//! arithmetic, which is what mixed-precision training does on GPUs. [`crate::linear`] and
//! [`crate::mlp`] are the callers, and only where [`crate::Products::Bf16`] asks for it.

use std::cell::Cell;
use std::mem::MaybeUninit;
use std::sync::OnceLock;

use rayon::prelude::*;

/// Tile edge: rows of a tile, and f32 columns of an accumulator tile.
const TILE: usize = 16;
/// bf16 values per tile row along the summed dimension (64 bytes).
const TILE_K: usize = 32;
/// Rows and columns of C computed by one 2 × 2 block of accumulator tiles.
const BLOCK: usize = 2 * TILE;

/// The environment variable that, set to `off` (or `0`, `false`, `no`), keeps alam off AMX: it
/// then runs as on a CPU without AMX-BF16 (`auto` multiplies in f32, `bf16` is refused).
pub const ENV_SWITCH: &str = "ALAM_AMX";

/// Whether this CPU and kernel run AMX-BF16 and [`ENV_SWITCH`] does not turn it off (read,
/// detected, and the tile state requested from the kernel, once per process).
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        let off = std::env::var(ENV_SWITCH)
            .is_ok_and(|v| matches!(v.trim().to_ascii_lowercase().as_str(), "off" | "0" | "false" | "no"));
        !off && detect()
    })
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn detect() -> bool {
    if !(std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512bw")) {
        return false;
    }
    // CPUID leaf 7: EDX bit 22 is AMX-BF16, bit 24 AMX-TILE.
    let edx = std::arch::x86_64::__cpuid_count(7, 0).edx;
    if edx & (1 << 22) == 0 || edx & (1 << 24) == 0 {
        return false;
    }
    // Linux grants a process the (8 KiB) tile register state only on request.
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: arch_prctl with these arguments only changes this process's permissions.
    unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0 }
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn detect() -> bool {
    false
}

/// f32 → bf16, rounded to nearest even.
#[inline(always)]
fn bf16(x: f32) -> u16 {
    let b = x.to_bits();
    ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// The value a bf16 holds.
pub fn bf16_value(x: f32) -> f32 {
    f32::from_bits((bf16(x) as u32) << 16)
}

/// The right operand `[k, n]` in bf16, in AMX's pair-interleaved layout: row r holds rows 2r
/// and 2r + 1 of the matrix, element by element; zero-padded to `kp` rows (a multiple of 32)
/// and `np` columns (a multiple of 32).
pub struct PackedRhs {
    data: Vec<u16>,
    k: usize,
    n: usize,
    kp: usize,
    np: usize,
}

impl PackedRhs {
    /// Packs `rhs`, `[k, n]` row-major (`[n, k]` when `transposed`).
    pub fn new(rhs: &[f32], transposed: bool, k: usize, n: usize) -> Self {
        Self::new_in(Vec::new(), rhs, transposed, k, n)
    }

    /// [`PackedRhs::new`] in `data`'s allocation (see [`PackedRhs::into_buffer`]).
    pub fn new_in(mut data: Vec<u16>, rhs: &[f32], transposed: bool, k: usize, n: usize) -> Self {
        assert!(available(), "AMX-BF16 products on a CPU without them");
        assert_eq!(rhs.len(), k * n, "matmul: right operand size");
        let (kp, np) = (k.next_multiple_of(TILE_K), n.next_multiple_of(BLOCK));
        let row = 2 * np;
        if transposed {
            data.clear();
            data.resize(kp * np, 0);
            // Small (weights) only: reads each of its rows once, writes strided.
            for j in 0..n {
                for (kk, &v) in rhs[j * k..(j + 1) * k].iter().enumerate() {
                    data[(kk / 2) * row + 2 * j + (kk & 1)] = bf16(v);
                }
            }
        } else {
            // Every element is written below, so stale ones may stay. The padding is zeroed: a
            // stale NaN there would meet the left operand's zero padding and give NaN.
            data.resize(kp * np, 0);
            data.par_chunks_mut(64 * row).enumerate().for_each(|(c, dst)| {
                for (r, d) in dst.chunks_exact_mut(row).enumerate() {
                    let kk = 2 * (64 * c + r);
                    let r0 = rhs.get(kk * n..(kk + 1) * n);
                    let r1 = rhs.get((kk + 1) * n..(kk + 2) * n);
                    match (r0, r1) {
                        (Some(r0), Some(r1)) => {
                            // SAFETY: this CPU has AVX-512 (`available`, asserted above, checked it).
                            unsafe { interleave(d, r0, r1) };
                            d[2 * n..].fill(0);
                        }
                        (Some(r0), None) => {
                            d.fill(0);
                            for (j, &v) in r0.iter().enumerate() {
                                d[2 * j] = bf16(v);
                            }
                        }
                        _ => d.fill(0),
                    }
                }
            });
        }
        Self { data, k, n, kp, np }
    }

    /// The allocation, for a later [`PackedRhs::new_in`].
    pub fn into_buffer(self) -> Vec<u16> {
        self.data
    }
}

/// `d[2j] = bf16(r0[j])`, `d[2j + 1] = bf16(r1[j])`.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx512f,avx512bw"))]
unsafe fn interleave(d: &mut [u16], r0: &[f32], r1: &[f32]) {
    for ((pair, &a), &b) in d.chunks_exact_mut(2).zip(r0).zip(r1) {
        pair[0] = bf16(a);
        pair[1] = bf16(b);
    }
}

thread_local! {
    /// Each thread's packed block of the left operand (taken and put back, as [`RHS`]).
    static LHS: Cell<Vec<u16>> = const { Cell::new(Vec::new()) };
    /// Each thread's packed right operand of a weight-gradient block.
    static RHS: Cell<Vec<u16>> = const { Cell::new(Vec::new()) };
}

/// Packs rows `rows` of the left operand `[m, k]` (`[k, m]` when `transposed`) as bf16 into
/// `dst`, `[BLOCK-padded rows, kp]`, zero-padded.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx512f,avx512bw"))]
unsafe fn pack_lhs(
    dst: &mut [u16],
    lhs: &[f32],
    transposed: bool,
    m: usize,
    k: usize,
    kp: usize,
    rows: std::ops::Range<usize>,
) {
    // Only the padding needs zeros: the loops below write every other element.
    for row in dst[..rows.len() * kp].chunks_exact_mut(kp) {
        row[k..].fill(0);
    }
    dst[rows.len() * kp..].fill(0);
    if transposed {
        // Through 32 × 32 blocks that stay in L1: writing straight into `dst` would scatter
        // each element to a row 2·kp bytes from the last.
        let mut block = [[0u16; TILE_K]; BLOCK];
        for (sub, dst) in rows.clone().step_by(BLOCK).zip(dst.chunks_mut(BLOCK * kp)) {
            let nr = BLOCK.min(rows.end - sub);
            for kb in (0..k).step_by(TILE_K) {
                let kn = TILE_K.min(k - kb);
                for kk in 0..kn {
                    let src = &lhs[(kb + kk) * m + sub..][..nr];
                    for (row, &v) in block.iter_mut().zip(src) {
                        row[kk] = bf16(v);
                    }
                }
                for (i, row) in block[..nr].iter().enumerate() {
                    dst[i * kp + kb..i * kp + kb + kn].copy_from_slice(&row[..kn]);
                }
            }
        }
    } else {
        for (i, r) in rows.enumerate() {
            for (d, &v) in dst[i * kp..i * kp + k].iter_mut().zip(&lhs[r * k..(r + 1) * k]) {
                *d = bf16(v);
            }
        }
    }
}

/// `out = lhs·rhs` for rows `rows` of the product, `out` being those rows (`[rows, n]`,
/// uninitialised on entry); `lhs` is `[m, k]` (`[k, m]` when `transposed`). Runs on the calling
/// thread. Panics unless [`available`].
pub fn matmul_rows(
    out: &mut [MaybeUninit<f32>],
    lhs: &[f32],
    transposed: bool,
    m: usize,
    rhs: &PackedRhs,
    rows: std::ops::Range<usize>,
) {
    assert!(available(), "AMX-BF16 products on a CPU without them");
    assert_eq!(lhs.len(), m * rhs.k, "matmul: left operand size");
    assert!(rows.end <= m && out.len() == rows.len() * rhs.n, "matmul: output rows");
    let mut a = LHS.take();
    let padded = rows.len().next_multiple_of(BLOCK);
    a.resize(padded * rhs.kp, 0);
    // SAFETY: `available` checked AVX-512 and AMX, and the kernel's reads and writes stay in
    // the slices (sizes checked above).
    unsafe {
        pack_lhs(&mut a, lhs, transposed, m, rhs.k, rhs.kp, rows.clone());
        tiles(out.as_mut_ptr().cast(), rows.len(), &a, rhs);
    }
    LHS.set(a);
}

/// One block's xᵀ·dz, x `[r, m]` and dz `[r, n]`, transposed (`[n, m]`, as dzᵀ·x) where dz is
/// the narrower: the left operand is packed transposed, the slow part, so that one is the
/// narrower. [`sum_weight_gradients`] undoes it. [`crate::linear`]'s bf16 backward calls it per
/// block of rows and sums the blocks in their order: the same bits for any thread count.
pub fn weight_gradient_block(x: &[f32], dz: &[f32], m: usize, n: usize) -> Vec<f32> {
    let (lhs, rhs, m, n) = if n < m { (dz, x, n, m) } else { (x, dz, m, n) };
    let r = lhs.len() / m;
    let packed = PackedRhs::new_in(RHS.take(), rhs, false, r, n);
    let mut out: Vec<f32> = Vec::with_capacity(m * n);
    matmul_rows(&mut out.spare_capacity_mut()[..m * n], lhs, true, m, &packed, 0..m);
    RHS.set(packed.into_buffer());
    // SAFETY: the product wrote all `m·n` elements.
    unsafe { out.set_len(m * n) };
    out
}

/// The sum of [`weight_gradient_block`]s in their order, as `[m, n]`. Each element adds the
/// blocks in order whichever thread sums it, so the bits do not depend on the thread count.
pub fn sum_weight_gradients<'a>(blocks: impl IntoIterator<Item = &'a [f32]>, m: usize, n: usize) -> Vec<f32> {
    const CHUNK: usize = 4096;
    let blocks: Vec<&[f32]> = blocks.into_iter().collect();
    let mut sum = vec![0.0f32; m * n];
    sum.par_chunks_mut(CHUNK).enumerate().for_each(|(c, dst)| {
        for b in &blocks {
            dst.iter_mut().zip(&b[c * CHUNK..]).for_each(|(s, &v)| *s += v);
        }
    });
    if n < m { (0..m * n).map(|e| sum[(e % n) * m + e / n]).collect() } else { sum }
}

/// The tile configuration: palette 1, all eight tiles 16 rows of 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

const TILE_CONFIG: TileConfig = {
    let mut c = [0u8; 64];
    c[0] = 1;
    let mut t = 0;
    while t < 8 {
        c[16 + 2 * t] = 64; // bytes per row (u16, little-endian)
        c[48 + t] = TILE as u8; // rows
        t += 1;
    }
    TileConfig(c)
};

/// C (`rows × rhs.n` f32 at `c`, row stride `rhs.n`) = A·B, with A the packed left block
/// (`[rows padded to 32, kp]`). Accumulators tmm0–3 hold a 32 × 32 block of C, tmm4–5 two
/// 16-row strips of A, tmm6–7 two 16-column strips of B.
///
/// # Safety
/// The CPU runs AMX-BF16 and the process holds the tile state ([`available`]); `a` holds
/// `rows` padded to 32 rows of `rhs.kp`; `c` is valid for `rows · rhs.n` writes.
#[cfg(target_arch = "x86_64")]
unsafe fn tiles(c: *mut f32, rows: usize, a: &[u16], rhs: &PackedRhs) {
    use std::arch::asm;
    let (kp, np, n) = (rhs.kp, rhs.np, rhs.n);
    let (a_stride, b_stride) = (kp * 2, np * 4);
    let mut edge = [0f32; BLOCK * BLOCK];
    // SAFETY: the caller's contract; each load reads 16 rows of 64 bytes inside `a` or
    // `rhs.data` (both padded to whole tiles), each store writes inside `c` or `edge`.
    unsafe {
        asm!("ldtilecfg [{}]", in(reg) TILE_CONFIG.0.as_ptr(), options(nostack, readonly));
        for i in (0..rows).step_by(BLOCK) {
            for j in (0..n).step_by(BLOCK) {
                asm!("tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3", options(nostack, nomem));
                for kk in (0..kp).step_by(TILE_K) {
                    let a0 = a.as_ptr().add(i * kp + kk);
                    let b0 = rhs.data.as_ptr().add((kk / 2) * np * 2 + j * 2);
                    asm!(
                        "tileloadd tmm4, [{a0} + {sa}*1]",
                        "tileloadd tmm5, [{a1} + {sa}*1]",
                        "tileloadd tmm6, [{b0} + {sb}*1]",
                        "tileloadd tmm7, [{b1} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        a0 = in(reg) a0,
                        a1 = in(reg) a0.add(TILE * kp),
                        b0 = in(reg) b0,
                        b1 = in(reg) b0.add(2 * TILE),
                        sa = in(reg) a_stride,
                        sb = in(reg) b_stride,
                        options(nostack, readonly),
                    );
                }
                let whole = i + BLOCK <= rows && j + BLOCK <= n;
                let (dst, stride) = if whole { (c.add(i * n + j), n) } else { (edge.as_mut_ptr(), BLOCK) };
                asm!(
                    "tilestored [{c0} + {s}*1], tmm0",
                    "tilestored [{c1} + {s}*1], tmm1",
                    "tilestored [{c2} + {s}*1], tmm2",
                    "tilestored [{c3} + {s}*1], tmm3",
                    c0 = in(reg) dst,
                    c1 = in(reg) dst.add(TILE),
                    c2 = in(reg) dst.add(TILE * stride),
                    c3 = in(reg) dst.add(TILE * stride + TILE),
                    s = in(reg) stride * 4,
                    options(nostack),
                );
                if !whole {
                    let cols = BLOCK.min(n - j);
                    for r in 0..BLOCK.min(rows - i) {
                        std::ptr::copy_nonoverlapping(edge.as_ptr().add(r * BLOCK), c.add((i + r) * n + j), cols);
                    }
                }
            }
        }
        asm!("tilerelease", options(nostack, nomem));
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn tiles(_: *mut f32, _: usize, _: &[u16], _: &PackedRhs) {
    unreachable!("AMX is x86-64 only")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// lhs·rhs in f64 from the bf16 values of the operands: what the tiles must give, up to f32
    /// rounding of the sums.
    fn reference(lhs: &[f32], lhs_t: bool, rhs: &[f32], rhs_t: bool, (m, k, n): (usize, usize, usize)) -> Vec<f64> {
        let a = |i: usize, kk: usize| bf16_value(if lhs_t { lhs[kk * m + i] } else { lhs[i * k + kk] }) as f64;
        let b = |kk: usize, j: usize| bf16_value(if rhs_t { rhs[j * k + kk] } else { rhs[kk * n + j] }) as f64;
        (0..m * n).map(|e| (0..k).map(|kk| a(e / n, kk) * b(kk, e % n)).sum()).collect()
    }

    #[test]
    fn the_tiles_give_the_product_of_the_bf16_operands_on_every_layout_and_edge() {
        if !available() {
            eprintln!("skipped: this CPU has no AMX-BF16");
            return;
        }
        let mut seed = 7u64;
        let mut draw = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        // Sizes on and off the 16 / 32 tile edges, and a long summed dimension.
        for (m, k, n) in [(300, 61, 12), (64, 64, 64), (33, 1, 1), (47, 700, 130), (5, 2001, 40)] {
            for (lhs_t, rhs_t) in [(false, false), (true, false), (false, true)] {
                let lhs: Vec<f32> = (0..m * k).map(|_| draw()).collect();
                let rhs: Vec<f32> = (0..k * n).map(|_| draw()).collect();
                let packed = PackedRhs::new(&rhs, rhs_t, k, n);
                let mut out = vec![MaybeUninit::new(f32::NAN); m * n];
                // In blocks of 64 rows, the last one partial, as the layers call it.
                for (b, o) in out.chunks_mut(64 * n).enumerate() {
                    matmul_rows(o, &lhs, lhs_t, m, &packed, 64 * b..64 * b + o.len() / n);
                }
                let want = reference(&lhs, lhs_t, &rhs, rhs_t, (m, k, n));
                for (e, (o, w)) in out.iter().zip(&want).enumerate() {
                    // SAFETY: every element was written (NaN would fail the check anyway).
                    let o = unsafe { o.assume_init() } as f64;
                    let tol = 1e-5 * (k as f64).sqrt().max(1.0) + 1e-6 * w.abs();
                    assert!((o - w).abs() <= tol, "{m}×{k}×{n} lhs_t {lhs_t} rhs_t {rhs_t}: [{e}] {o} against {w}");
                }
            }
        }
    }

    /// xᵀ·dz in blocks of 256 rows, as the fused backward forms it.
    fn weight_gradient(x: &[f32], dz: &[f32], rows: usize, m: usize, n: usize) -> Vec<f32> {
        const ROWS: usize = 256;
        let blocks: Vec<Vec<f32>> = (0..rows.div_ceil(ROWS))
            .map(|b| {
                let r = b * ROWS..rows.min((b + 1) * ROWS);
                weight_gradient_block(&x[r.start * m..r.end * m], &dz[r.start * n..r.end * n], m, n)
            })
            .collect();
        sum_weight_gradients(blocks.iter().map(|b| &b[..]), m, n)
    }

    #[test]
    fn the_weight_gradient_sums_its_row_blocks_to_the_bf16_product() {
        if !available() {
            eprintln!("skipped: this CPU has no AMX-BF16");
            return;
        }
        // 700 rows: two whole blocks of 256 and a partial one; x wider and narrower than dz.
        for (rows, m, n) in [(700, 45, 70), (700, 70, 12), (300, 20, 33)] {
            let x: Vec<f32> = (0..rows * m).map(|i| ((i * 7919 % 2003) as f32 / 1001.0) - 1.0).collect();
            let dz: Vec<f32> = (0..rows * n).map(|i| ((i * 104_729 % 1999) as f32 / 999.0) - 1.0).collect();
            let got = weight_gradient(&x, &dz, rows, m, n);
            let want = reference(&x, true, &dz, false, (m, rows, n));
            for (e, (&g, &w)) in got.iter().zip(&want).enumerate() {
                let tol = 1e-5 * (rows as f64).sqrt() + 1e-6 * w.abs();
                assert!((g as f64 - w).abs() <= tol, "{m}×{n} [{e}] {g} against {w}");
            }
        }
    }

    #[test]
    fn a_reused_packed_block_keeps_no_stale_values_in_its_padding() {
        if !available() {
            eprintln!("skipped: this CPU has no AMX-BF16");
            return;
        }
        // A block of NaNs leaves its packed copy in this thread's buffer; the next, smaller
        // block's padding rows meet the left operand's zero padding, and NaN · 0 is NaN.
        let _ = weight_gradient_block(&[1.0; 256 * 8], &[f32::NAN; 256 * 40], 8, 40);
        let (x, dz) = (vec![0.5f32; 100 * 8], vec![0.25f32; 100 * 20]);
        let got = weight_gradient_block(&x, &dz, 8, 20);
        assert!(got.iter().all(|&g| g == 12.5), "{:?}", &got[..8]);
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(bf16_value(1.0), 1.0);
        // 1 + 2⁻⁸ lies halfway between 1 and 1 + 2⁻⁷: ties go to the even significand, 1.
        assert_eq!(bf16_value(1.0 + 1.0 / 256.0), 1.0);
        assert_eq!(bf16_value(1.0 + 3.0 / 256.0), 1.0 + 4.0 / 256.0);
        assert_eq!(bf16_value(-2.5), -2.5);
    }
}
