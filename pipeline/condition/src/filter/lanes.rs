//! The recursion of [`super::sosfilt`] on up to eight channels at once: [`sosfilt_lanes`] runs
//! a cascade over interleaved samples `[f64; 8]`, one channel per lane, in place;
//! [`sosfilt_lanes_into`] writes the output elsewhere, [`sosfilt_lanes_state`] keeps only
//! the final state (a backward pass's warm-up, whose outputs are not wanted) and
//! [`sosfilt_columns`] gathers its input from up to eight channels itself.
//!
//! Why: each section's recursion is a serial chain of multiply-adds, so a single channel
//! leaves most of the CPU's floating-point width idle; the channels of a segment share their
//! clock and their filters, so several can ride the same instructions. The kernel is chosen at
//! run time: AVX-512 (the eight lanes in one 512-bit register), AVX with FMA (two 256-bit
//! registers, two independent chains the CPU overlaps), or portable code on whatever vector
//! width the target has. Every lane performs exactly the operations of the scalar
//! path in the same order, fused multiply-adds included (see [`super::apply`]: each is one
//! IEEE-754 rounding, the same on every CPU), so the results are bit-identical to it, which
//! the tests (in [`super::stream`], which drives these kernels block by block with the
//! padding and initial conditions of `sosfiltfilt`) check.

use std::mem::MaybeUninit;

use super::kernel::{Kernel, KernelKind};
use super::Sos;

pub use super::interleave::{Lane, LANES};

#[inline(always)]
fn mul(a: Lane, b: Lane) -> Lane {
    std::array::from_fn(|i| a[i] * b[i])
}
#[inline(always)]
fn add(a: Lane, b: Lane) -> Lane {
    std::array::from_fn(|i| a[i] + b[i])
}
/// a·b + c, rounded once.
#[inline(always)]
fn fused(a: Lane, b: Lane, c: Lane) -> Lane {
    std::array::from_fn(|i| a[i].mul_add(b[i], c[i]))
}

/// A section whose numerator is `[1, b1, 1]`: every section of a Butterworth design but the
/// one that carries the gain (scipy's `zpk2sos` puts the gain into the first), so four of the
/// six sections of the usual EMG chain. There `b0·x + z0` is `x + z0` and `b2·x` is `x`, exactly
/// (a product by one is exact, so the fused multiply-add rounds the same sum as the add), so
/// the kernels run an add instead of a multiply-add and skip the multiply: the same values,
/// bit for bit, with two fused operations per section instead of four plus a multiply. On AMD
/// Zen the adds go to pipes of their own, on Intel they share the multiply-add ports; either
/// way the recursion `z0 → y → z0` gets shorter (an add's latency instead of an FMA's).
#[inline(always)]
pub(crate) fn unit_numerator(section: &[f64; 6]) -> bool {
    section[0] == 1.0 && section[2] == 1.0
}

/// Where a pass reads and writes: raw pointers, so that one kernel serves in-place,
/// source-to-destination and state-only passes (`dst` unused when the kernel's `STORE` is
/// false). Built only by the safe functions at the end of this module, which check the lengths.
#[derive(Clone, Copy)]
struct Io {
    src: *const Lane,
    dst: *mut Lane,
    len: usize,
}

/// Runs `body` for each sample index `k` below `len`, in the pass's order. A macro, not a
/// method taking a closure: a closure inside a `#[target_feature]` kernel was compiled as a
/// function of its own, called once per sample, with the filter states behind a reference in
/// memory instead of in registers (`perf annotate`: every state stored and reloaded each
/// sample). Written out as a loop, the whole chain ran 1.3–1.4× faster on AMD EPYC (AVX2).
macro_rules! each_sample {
    ($len:expr, $backward:expr, $k:ident, $body:block) => {
        if $backward {
            for $k in (0..$len).rev() $body
        } else {
            for $k in 0..$len $body
        }
    };
}

/// The sample-major cascade of `apply::sosfilt_sample_major`, eight lanes wide. Without
/// hardware FMA (`f64::mul_add` then calls libm's exact software fma) this is slow but gives
/// the same bits.
///
/// # Safety
/// `io.src` is valid for reads of `io.len` samples and, when `STORE`, `io.dst` for writes of
/// as many (it may equal `io.src`).
#[inline(always)]
unsafe fn cascade<const S: usize, const STORE: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    let splat = |v: f64| [v; LANES];
    let c: [[Lane; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [splat(b0), splat(b1), splat(b2), splat(-a1), splat(-a2)]
    });
    let unit: [bool; S] = std::array::from_fn(|s| unit_numerator(&sos[s]));
    let mut state: [[Lane; 2]; S] = std::array::from_fn(|s| z[s]);
    each_sample!(io.len, backward, k, {
        // SAFETY: k < io.len (the caller's contract).
        let mut input = unsafe { io.src.add(k).read() };
        for s in 0..S {
            let [b0, b1, b2, minus_a1, minus_a2] = c[s];
            let (y, b2_x) = if unit[s] {
                (add(input, state[s][0]), input)
            } else {
                (fused(b0, input, state[s][0]), mul(b2, input))
            };
            state[s][0] = fused(minus_a1, y, fused(b1, input, state[s][1]));
            state[s][1] = fused(minus_a2, y, b2_x);
            input = y;
        }
        if STORE {
            let y = if rectify { input.map(f64::abs) } else { input };
            // SAFETY: as above.
            unsafe { io.dst.add(k).write(y) };
        }
    });
    z.copy_from_slice(&state);
}

/// One section, one sample of four lanes: [`super::apply::section_step`]'s operations (with
/// the shortcut of [`unit_numerator`] when `unit`).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx,fma")]
fn section_avx(
    c: &[std::arch::x86_64::__m256d; 5],
    unit: bool,
    z: &mut [std::arch::x86_64::__m256d; 2],
    x: std::arch::x86_64::__m256d,
) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::{_mm256_add_pd, _mm256_fmadd_pd, _mm256_mul_pd};
    let [b0, b1, b2, minus_a1, minus_a2] = *c;
    let (y, b2_x) = if unit {
        (_mm256_add_pd(x, z[0]), x)
    } else {
        (_mm256_fmadd_pd(b0, x, z[0]), _mm256_mul_pd(b2, x))
    };
    z[0] = _mm256_fmadd_pd(minus_a1, y, _mm256_fmadd_pd(b1, x, z[1]));
    z[1] = _mm256_fmadd_pd(minus_a2, y, b2_x);
    y
}

/// The sections' coefficients `[b0, b1, b2, −a1, −a2]`, each broadcast to four lanes, and which
/// have a [`unit_numerator`].
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx")]
fn coefficients_avx<const S: usize>(
    sos: &Sos,
) -> ([[std::arch::x86_64::__m256d; 5]; S], [bool; S]) {
    use std::arch::x86_64::_mm256_set1_pd;
    let c = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, -a1, -a2].map(|v| _mm256_set1_pd(v))
    });
    (c, std::array::from_fn(|s| unit_numerator(&sos[s])))
}

/// [`cascade`] in AVX registers with FMA: a sample of the eight lanes is two `__m256d`, run
/// through each section in turn (section-major: both halves of a section, then the next
/// section). The two halves are independent chains, so the CPU overlaps them; the order within
/// a sample does not change any value. Measured on AMD EPYC (Zen, AVX2), the whole chain:
/// section-major 8–15 % faster than half by half; running the sections two at a time over
/// L1-sized chunks (to keep fewer states live in sixteen registers) no faster; two or three
/// groups of eight lanes interleaved in one loop (more chains to hide the multiply-add
/// latency) 20–40 % slower, their states spilled.
///
/// # Safety
/// As [`cascade`], on a CPU with AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn cascade_avx<const S: usize, const STORE: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    use std::arch::x86_64::{
        __m256d, _mm256_andnot_pd, _mm256_loadu_pd, _mm256_set1_pd, _mm256_storeu_pd,
    };
    // |y| by clearing the sign bit: exact, as f64::abs.
    let sign = _mm256_set1_pd(-0.0);
    let (c, unit) = coefficients_avx::<S>(sos);
    // SAFETY (all loads and stores below): samples k < io.len (the caller's contract) and the
    // states are `Lane`s; each half of a `Lane` is the 32 bytes an unaligned 256-bit load or
    // store touches.
    // SAFETY: `v` points at a `Lane` (a state or a sample below io.len); half h is in it.
    let load = |v: *const Lane, h: usize| unsafe { _mm256_loadu_pd(v.cast::<f64>().add(4 * h)) };
    // state[s][h]: section s's two state registers for half h (lanes 4h..4h+4).
    let mut state: [[[__m256d; 2]; 2]; S] =
        std::array::from_fn(|s| std::array::from_fn(|h| [load(&z[s][0], h), load(&z[s][1], h)]));
    each_sample!(io.len, backward, k, {
        // SAFETY: k < io.len (the caller's contract).
        let mut input: [__m256d; 2] = std::array::from_fn(|h| load(unsafe { io.src.add(k) }, h));
        for ((c, unit), halves) in c.iter().zip(unit).zip(state.iter_mut()) {
            for (x, z) in input.iter_mut().zip(halves.iter_mut()) {
                *x = section_avx(c, unit, z, *x);
            }
        }
        if STORE {
            for (h, mut y) in input.into_iter().enumerate() {
                if rectify {
                    y = _mm256_andnot_pd(sign, y);
                }
                // SAFETY: k < io.len and, when STORE, dst is valid for io.len samples.
                unsafe { _mm256_storeu_pd(io.dst.add(k).cast::<f64>().add(4 * h), y) };
            }
        }
    });
    for (zs, halves) in z.iter_mut().zip(&state) {
        for (h, registers) in halves.iter().enumerate() {
            for (zk, register) in zs.iter_mut().zip(registers) {
                // SAFETY: `zk` is a `Lane`; half h is in it.
                unsafe { _mm256_storeu_pd(zk.as_mut_ptr().add(4 * h), *register) };
            }
        }
    }
}

/// [`cascade_avx`] forward over samples gathered from up to eight columns, as
/// [`cascade_columns_avx512`] does with AVX-512: each four samples are loaded from the columns,
/// transposed into lanes (two 4×4 blocks) and offset in registers, then run through the
/// cascade and stored. `whole` is a multiple of four. Measured on AMD EPYC (AVX2): gathering
/// 256 samples into lanes first and filtering them from L1 was 0–5 % slower.
///
/// # Safety
/// On a CPU with AVX and FMA; every column is valid for reads of `whole` values and `dst` for
/// writes of `whole` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn cascade_columns_avx<const S: usize>(
    sos: &Sos,
    columns: &[&[f64]],
    offset: &Lane,
    whole: usize,
    dst: *mut Lane,
    z: &mut [[Lane; 2]],
) {
    use super::interleave::{avx::transpose, sources};
    use std::arch::x86_64::{
        __m256d, _mm256_loadu_pd, _mm256_storeu_pd, _mm256_sub_pd, _mm_prefetch, _MM_HINT_T0,
    };
    const PREFETCH_AHEAD: usize = 64;
    let (c, unit) = coefficients_avx::<S>(sos);
    // SAFETY (loads and stores of half lanes): a `Lane` is eight contiguous f64; each half is
    // the 32 bytes an unaligned 256-bit load or store touches.
    // SAFETY: `v` points at a `Lane` (a state or the offset); half h is in it.
    let load = |v: *const Lane, h: usize| unsafe { _mm256_loadu_pd(v.cast::<f64>().add(4 * h)) };
    let mut state: [[[__m256d; 2]; 2]; S] =
        std::array::from_fn(|s| std::array::from_fn(|h| [load(&z[s][0], h), load(&z[s][1], h)]));
    let offset: [__m256d; 2] = std::array::from_fn(|h| load(offset, h));
    let sources = sources(columns, 4);
    for k in (0..whole).step_by(4) {
        // rows[h][i]: four samples of column 4h + i.
        let rows: [[__m256d; 4]; 2] = std::array::from_fn(|h| {
            std::array::from_fn(|i| {
                let (p, step) = sources[4 * h + i];
                // SAFETY: k + 4 <= whole, the columns' length (or the zeros, step 0).
                unsafe { _mm256_loadu_pd(p.add(k / 4 * step)) }
            })
        });
        if k + PREFETCH_AHEAD < whole {
            for &(p, step) in &sources {
                // SAFETY: within the column (a prefetch never faults anyway).
                unsafe {
                    _mm_prefetch::<_MM_HINT_T0>(p.add((k + PREFETCH_AHEAD) / 4 * step).cast())
                };
            }
        }
        let [low, high] = [transpose(rows[0]), transpose(rows[1])];
        for (j, (low, high)) in low.into_iter().zip(high).enumerate() {
            let mut input = [
                _mm256_sub_pd(low, offset[0]),
                _mm256_sub_pd(high, offset[1]),
            ];
            for ((c, unit), halves) in c.iter().zip(unit).zip(state.iter_mut()) {
                for (x, z) in input.iter_mut().zip(halves.iter_mut()) {
                    *x = section_avx(c, unit, z, *x);
                }
            }
            for (h, y) in input.into_iter().enumerate() {
                // SAFETY: k + j < whole, within dst.
                unsafe { _mm256_storeu_pd(dst.add(k + j).cast::<f64>().add(4 * h), y) };
            }
        }
    }
    for (zs, halves) in z.iter_mut().zip(&state) {
        for (h, registers) in halves.iter().enumerate() {
            for (zk, register) in zs.iter_mut().zip(registers) {
                // SAFETY: zk is a Lane; half h is 32 bytes within it.
                unsafe { _mm256_storeu_pd(zk.as_mut_ptr().add(4 * h), *register) };
            }
        }
    }
}

/// The sections' coefficients `[b0, b1, b2, −a1, −a2]`, each broadcast to eight lanes, and which
/// have a [`unit_numerator`].
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn coefficients_avx512<const S: usize>(
    sos: &Sos,
) -> ([[std::arch::x86_64::__m512d; 5]; S], [bool; S]) {
    use std::arch::x86_64::_mm512_set1_pd;
    let c = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, -a1, -a2].map(|v| _mm512_set1_pd(v))
    });
    (c, std::array::from_fn(|s| unit_numerator(&sos[s])))
}

/// One section, one sample of eight lanes: [`super::apply::section_step`]'s operations (with
/// the shortcut of [`unit_numerator`] when `unit`).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn section_avx512(
    c: &[std::arch::x86_64::__m512d; 5],
    unit: bool,
    z: &mut [std::arch::x86_64::__m512d; 2],
    x: std::arch::x86_64::__m512d,
) -> std::arch::x86_64::__m512d {
    use std::arch::x86_64::{_mm512_add_pd, _mm512_fmadd_pd, _mm512_mul_pd};
    let [b0, b1, b2, minus_a1, minus_a2] = *c;
    let (y, b2_x) = if unit {
        (_mm512_add_pd(x, z[0]), x)
    } else {
        (_mm512_fmadd_pd(b0, x, z[0]), _mm512_mul_pd(b2, x))
    };
    z[0] = _mm512_fmadd_pd(minus_a1, y, _mm512_fmadd_pd(b1, x, z[1]));
    z[1] = _mm512_fmadd_pd(minus_a2, y, b2_x);
    y
}

/// [`cascade`] in AVX-512 registers: one `__m512d` per sample of the eight lanes.
///
/// # Safety
/// As [`cascade`], on a CPU with AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn cascade_avx512<const S: usize, const STORE: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    use std::arch::x86_64::{__m512d, _mm512_abs_pd, _mm512_loadu_pd, _mm512_storeu_pd};
    let (c, unit) = coefficients_avx512::<S>(sos);
    // SAFETY (all loads and stores below): a `Lane` is the 64 contiguous bytes a 512-bit
    // unaligned load or store touches.
    // SAFETY: `v` points at a `Lane` (a state or a sample below io.len).
    let load = |v: *const Lane| unsafe { _mm512_loadu_pd(v.cast::<f64>()) };
    let mut state: [[__m512d; 2]; S] = std::array::from_fn(|s| [load(&z[s][0]), load(&z[s][1])]);
    each_sample!(io.len, backward, k, {
        // SAFETY: k < io.len (the caller's contract).
        let mut input = load(unsafe { io.src.add(k) });
        for ((c, unit), z) in c.iter().zip(unit).zip(state.iter_mut()) {
            input = section_avx512(c, unit, z, input);
        }
        if STORE {
            if rectify {
                input = _mm512_abs_pd(input);
            }
            // SAFETY: k < io.len and, when STORE, dst is valid for io.len samples.
            unsafe { _mm512_storeu_pd(io.dst.add(k).cast::<f64>(), input) };
        }
    });
    for s in 0..S {
        for (k, register) in state[s].iter().enumerate() {
            // SAFETY: `z[s][k]` is a `Lane`, the 64 bytes the store writes.
            unsafe { _mm512_storeu_pd(z[s][k].as_mut_ptr(), *register) };
        }
    }
}

/// [`cascade_avx512`] forward over samples gathered from up to eight columns: each eight
/// samples are loaded from the columns, transposed into lanes and offset in registers
/// ([`super::interleave`]'s operations), then run through the cascade and stored. `whole` is a
/// multiple of eight.
///
/// # Safety
/// On a CPU with AVX-512F; every column is valid for reads of `whole` values and `dst` for
/// writes of `whole` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn cascade_columns_avx512<const S: usize>(
    sos: &Sos,
    columns: &[&[f64]],
    offset: &Lane,
    whole: usize,
    dst: *mut Lane,
    z: &mut [[Lane; 2]],
) {
    use super::interleave::{avx512::transpose, sources};
    use std::arch::x86_64::{
        __m512d, _mm512_loadu_pd, _mm512_storeu_pd, _mm512_sub_pd, _mm_prefetch, _MM_HINT_T0,
    };
    const PREFETCH_AHEAD: usize = 64;
    let (c, unit) = coefficients_avx512::<S>(sos);
    // SAFETY (loads and stores of lanes): a `Lane` is the 64 contiguous bytes a 512-bit
    // unaligned load or store touches.
    // SAFETY: `v` points at a `Lane` (a state or the offset).
    let load = |v: *const Lane| unsafe { _mm512_loadu_pd(v.cast::<f64>()) };
    let mut state: [[__m512d; 2]; S] = std::array::from_fn(|s| [load(&z[s][0]), load(&z[s][1])]);
    let offset = load(offset);
    let sources = sources(columns, 8);
    for k in (0..whole).step_by(8) {
        let rows: [__m512d; 8] = std::array::from_fn(|l| {
            let (p, step) = sources[l];
            // SAFETY: k + 8 <= whole, the columns' length (or the zeros, step 0).
            unsafe { _mm512_loadu_pd(p.add(k / 8 * step)) }
        });
        // The hardware's stream prefetch alone leaves eight streams waiting on memory now and
        // then; asking for each stream's line 64 samples ahead was 2–7 % faster (six of six
        // alternated runs; 128 or more ahead no better).
        if k + PREFETCH_AHEAD < whole {
            for &(p, step) in &sources {
                // SAFETY: k + PREFETCH_AHEAD < whole, within the column (a prefetch never
                // faults anyway).
                unsafe {
                    _mm_prefetch::<_MM_HINT_T0>(p.add((k + PREFETCH_AHEAD) / 8 * step).cast())
                };
            }
        }
        for (j, x) in transpose(rows).into_iter().enumerate() {
            let mut input = _mm512_sub_pd(x, offset);
            for ((c, unit), z) in c.iter().zip(unit).zip(state.iter_mut()) {
                input = section_avx512(c, unit, z, input);
            }
            // SAFETY: k + j < whole, within dst.
            unsafe { _mm512_storeu_pd(dst.add(k + j).cast::<f64>(), input) };
        }
    }
    for s in 0..S {
        for (k, register) in state[s].iter().enumerate() {
            // SAFETY: z[s][k] is a Lane, 64 bytes.
            unsafe { _mm512_storeu_pd(z[s][k].as_mut_ptr(), *register) };
        }
    }
}

/// [`sosfilt_lanes`] forward over `columns[l][k] − offset[l]`, laid out as
/// [`super::interleave::interleave`] lays them out, the outputs appended to `dst`. With
/// AVX-512 or AVX the samples go from the columns through the cascade in one pass
/// ([`cascade_columns_avx512`], [`cascade_columns_avx`]): they are read from memory while the cascade computes instead
/// of in a pass of their own, which mostly waited on memory (~20 % of the whole chain's time
/// on 10-minute channels with AVX-512, ~10 % with AVX). Elsewhere, and for the last few
/// samples, interleave then filter.
/// The same operations either way, so the same bits.
pub(crate) fn sosfilt_columns(
    kernel: Kernel,
    sos: &Sos,
    columns: &[&[f64]],
    offset: &Lane,
    z: &mut [[Lane; 2]],
    dst: &mut Vec<Lane>,
) {
    use super::interleave::interleave;
    assert!(columns.len() <= LANES, "at most {LANES} columns");
    assert_eq!(sos.len(), z.len(), "one state pair per section");
    let len = columns.first().map_or(0, |c| c.len());
    assert!(
        columns.iter().all(|c| c.len() == len),
        "columns of one length"
    );
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if let Some((columns_kernel, step)) = columns_kernel(kernel, sos.len()) {
        let whole = len - len % step;
        dst.reserve(whole);
        let start = dst.len();
        // SAFETY: the spare capacity holds `whole` samples past `start`.
        let out = unsafe { dst.as_mut_ptr().add(start) };
        // SAFETY: the kernel's CPU features are present (a Kernel exists only for those), the
        // columns hold `len` >= `whole` values, `whole` is a multiple of the kernel's step and
        // `out` has room for `whole` samples; the kernel writes all of them.
        unsafe {
            columns_kernel(sos, columns, offset, whole, out, z);
            dst.set_len(start + whole);
        }
        done = whole;
    }
    let rest: Vec<&[f64]> = columns.iter().map(|c| &c[done..]).collect();
    let start = dst.len();
    interleave(&rest, offset, dst);
    sosfilt_lanes(kernel, sos, &mut dst[start..], z, false, false);
}

/// A kernel that filters straight from the columns ([`cascade_columns_avx512`],
/// [`cascade_columns_avx`]): `(sos, columns, offset, whole, dst, z)`.
#[cfg(target_arch = "x86_64")]
type ColumnsKernel = unsafe fn(&Sos, &[&[f64]], &Lane, usize, *mut Lane, &mut [[Lane; 2]]);

/// The column kernel for `kernel` and a cascade of `sections`, with the number of samples it
/// takes at a time; `None` where there is none (the portable kernel, long cascades).
#[cfg(target_arch = "x86_64")]
fn columns_kernel(kernel: Kernel, sections: usize) -> Option<(ColumnsKernel, usize)> {
    macro_rules! by_sections {
        ($f:ident) => {
            match sections {
                1 => $f::<1> as ColumnsKernel,
                2 => $f::<2>,
                3 => $f::<3>,
                4 => $f::<4>,
                5 => $f::<5>,
                6 => $f::<6>,
                7 => $f::<7>,
                _ => $f::<8>,
            }
        };
    }
    match kernel.kind() {
        KernelKind::Avx512 if sections <= 8 => Some((by_sections!(cascade_columns_avx512), 8)),
        KernelKind::Avx if sections <= 8 => Some((by_sections!(cascade_columns_avx), 4)),
        _ => None,
    }
}

/// # Safety
/// As [`cascade`].
unsafe fn dispatch<const S: usize, const STORE: bool>(
    kernel: Kernel,
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    #[cfg(target_arch = "x86_64")]
    match kernel.kind() {
        KernelKind::Avx512 => {
            // SAFETY: a Kernel of this kind exists only where the CPU supports AVX-512F
            // (Kernel::new); the rest is the caller's contract.
            unsafe { cascade_avx512::<S, STORE>(sos, io, z, backward, rectify) };
            return;
        }
        KernelKind::Avx => {
            // SAFETY: a Kernel of this kind exists only where the CPU supports AVX and FMA;
            // the rest is the caller's.
            unsafe { cascade_avx::<S, STORE>(sos, io, z, backward, rectify) };
            return;
        }
        KernelKind::Portable => {}
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = kernel;
    // SAFETY: the caller's contract.
    unsafe { cascade::<S, STORE>(sos, io, z, backward, rectify) };
}

/// # Safety
/// As [`cascade`].
unsafe fn run<const STORE: bool>(
    kernel: Kernel,
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    assert_eq!(sos.len(), z.len(), "one state pair per section");
    // SAFETY: every arm forwards the caller's contract unchanged.
    unsafe {
        match sos.len() {
            1 => dispatch::<1, STORE>(kernel, sos, io, z, backward, rectify),
            2 => dispatch::<2, STORE>(kernel, sos, io, z, backward, rectify),
            3 => dispatch::<3, STORE>(kernel, sos, io, z, backward, rectify),
            4 => dispatch::<4, STORE>(kernel, sos, io, z, backward, rectify),
            5 => dispatch::<5, STORE>(kernel, sos, io, z, backward, rectify),
            6 => dispatch::<6, STORE>(kernel, sos, io, z, backward, rectify),
            7 => dispatch::<7, STORE>(kernel, sos, io, z, backward, rectify),
            8 => dispatch::<8, STORE>(kernel, sos, io, z, backward, rectify),
            _ => unreachable!("longer cascades run section by section"),
        }
    }
}

/// Runs the cascade over `x` in place (last sample first when `backward`), from and updating
/// the per-section states `z`; with `rectify` it stores |y|.
pub(crate) fn sosfilt_lanes(
    kernel: Kernel,
    sos: &Sos,
    x: &mut [Lane],
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    if sos.len() > 8 {
        // Section-major for long cascades, one section at a time.
        let last = sos.len() - 1;
        for (s, (section, state)) in sos.iter().zip(z.iter_mut()).enumerate() {
            let rectify = rectify && s == last;
            sosfilt_lanes(
                kernel,
                &vec![*section],
                x,
                std::slice::from_mut(state),
                backward,
                rectify,
            );
        }
        return;
    }
    // One pointer for both: `as_ptr` then `as_mut_ptr` would invalidate the first (a fresh
    // unique borrow of `x`), which Miri reports as undefined behaviour under Stacked Borrows.
    let p = x.as_mut_ptr();
    let io = Io {
        src: p.cast_const(),
        dst: p,
        len: x.len(),
    };
    // SAFETY: src and dst are `x`, valid for `x.len()` samples.
    unsafe { run::<true>(kernel, sos, io, z, backward, rectify) };
}

/// [`sosfilt_lanes`] reading `src` and writing every sample of `dst` (of the same length,
/// possibly uninitialised).
pub(crate) fn sosfilt_lanes_into(
    kernel: Kernel,
    sos: &Sos,
    src: &[Lane],
    dst: &mut [MaybeUninit<Lane>],
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    assert_eq!(src.len(), dst.len(), "source and destination of one length");
    if sos.len() > 8 {
        for (d, s) in dst.iter_mut().zip(src) {
            d.write(*s);
        }
        // SAFETY: every sample of dst was just written.
        let dst = unsafe { &mut *(dst as *mut [MaybeUninit<Lane>] as *mut [Lane]) };
        sosfilt_lanes(kernel, sos, dst, z, backward, rectify);
        return;
    }
    let io = Io {
        src: src.as_ptr(),
        dst: dst.as_mut_ptr().cast::<Lane>(),
        len: src.len(),
    };
    // SAFETY: src is valid for reads and dst (a distinct &mut, MaybeUninit<Lane> laid out as
    // Lane) for writes of src.len() samples.
    unsafe { run::<true>(kernel, sos, io, z, backward, rectify) };
}

/// [`sosfilt_lanes`] over `src` keeping only the updated states.
pub(crate) fn sosfilt_lanes_state(
    kernel: Kernel,
    sos: &Sos,
    src: &[Lane],
    z: &mut [[Lane; 2]],
    backward: bool,
) {
    if sos.len() > 8 {
        let mut scratch = src.to_vec();
        sosfilt_lanes(kernel, sos, &mut scratch, z, backward, false);
        return;
    }
    let io = Io {
        src: src.as_ptr(),
        dst: std::ptr::null_mut(),
        len: src.len(),
    };
    // SAFETY: src is valid for reads of src.len() samples; nothing is written.
    unsafe { run::<false>(kernel, sos, io, z, backward, false) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::interleave::interleave;
    use crate::filter::{butter, Band};

    type RawKernel = unsafe fn(&Sos, Io, &mut [[Lane; 2]], bool, bool);

    /// Every kernel this CPU can run, by name, for four-section cascades (the dispatch by
    /// section count is the same for all): the portable one always, AVX and AVX-512 where the
    /// CPU has them.
    fn every_kernel() -> Vec<(&'static str, RawKernel, RawKernel)> {
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut kernels: Vec<(&'static str, RawKernel, RawKernel)> =
            vec![("portable", cascade::<4, true>, cascade::<4, false>)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx")
                && std::arch::is_x86_feature_detected!("fma")
            {
                kernels.push(("avx", cascade_avx::<4, true>, cascade_avx::<4, false>));
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                kernels.push((
                    "avx512",
                    cascade_avx512::<4, true>,
                    cascade_avx512::<4, false>,
                ));
            }
        }
        kernels
    }

    #[test]
    fn every_kernel_on_this_cpu_is_the_scalar_recursion_bit_for_bit() {
        // A Butterworth band-pass (one general section, three with unit numerators, which take
        // the kernels' shortcut), and the same with the unit sections' numerators nudged off
        // one (all general): forward and backward, stored, rectified, and state only.
        let band = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
        assert_eq!(band.iter().filter(|s| unit_numerator(s)).count(), 3);
        let mut nudged = band.clone();
        for s in nudged.iter_mut().skip(1) {
            s[0] = 1.0 + f64::EPSILON;
            s[2] = 1.0 - f64::EPSILON / 2.0;
        }
        // Miri interprets every operation: a shorter signal still crosses every code path.
        let n = if cfg!(miri) { 41 } else { 777 };
        let channels: Vec<Vec<f64>> = (0..LANES)
            .map(|l| crate::test_noise(l as u64 + 1, n, |_| 1e-3))
            .collect();
        let x: Vec<Lane> = (0..n)
            .map(|k| std::array::from_fn(|l| channels[l][k]))
            .collect();
        let z0: Vec<[Lane; 2]> = (0..4)
            .map(|s| [[0.01 * s as f64; LANES], [-0.02; LANES]])
            .collect();
        for sos in [&band, &nudged] {
            for (backward, rectify) in [(false, false), (true, false), (false, true)] {
                // The scalar recursion, lane by lane.
                let mut want = x.clone();
                let mut want_z = z0.clone();
                for l in 0..LANES {
                    let mut state: Vec<[f64; 2]> = z0.iter().map(|z| [z[0][l], z[1][l]]).collect();
                    let order: Vec<usize> = if backward {
                        (0..n).rev().collect()
                    } else {
                        (0..n).collect()
                    };
                    for k in order {
                        let mut v = x[k][l];
                        for (section, z) in sos.iter().zip(state.iter_mut()) {
                            v = super::super::apply::section_step(section, z, v);
                        }
                        want[k][l] = if rectify { v.abs() } else { v };
                    }
                    for (wz, z) in want_z.iter_mut().zip(&state) {
                        wz[0][l] = z[0];
                        wz[1][l] = z[1];
                    }
                }
                let bits =
                    |v: &[Lane]| -> Vec<u64> { v.iter().flatten().map(|x| x.to_bits()).collect() };
                for (name, stored, state_only) in every_kernel() {
                    let mut got = x.clone();
                    let mut z = z0.clone();
                    let p = got.as_mut_ptr();
                    let io = Io {
                        src: p.cast_const(),
                        dst: p,
                        len: n,
                    };
                    // SAFETY: src and dst are `got`, n samples; the kernel runs on this CPU.
                    unsafe { stored(sos, io, &mut z, backward, rectify) };
                    assert_eq!(
                        bits(&got),
                        bits(&want),
                        "{name}, backward {backward}, rectify {rectify}"
                    );
                    assert_eq!(bits(&z.concat()), bits(&want_z.concat()), "{name}: states");
                    let mut z = z0.clone();
                    let io = Io {
                        src: x.as_ptr(),
                        dst: std::ptr::null_mut(),
                        len: n,
                    };
                    // SAFETY: src is `x`, n samples; nothing is written.
                    unsafe { state_only(sos, io, &mut z, backward, false) };
                    assert_eq!(
                        bits(&z.concat()),
                        bits(&want_z.concat()),
                        "{name}: state only"
                    );
                }
            }
        }
    }

    #[test]
    fn filtering_straight_from_columns_is_interleave_then_filter_bit_for_bit() {
        let band = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
        let offset: Lane = std::array::from_fn(|l| l as f64 * 1e-4 - 2e-4);
        // Fewer columns than lanes, lengths off the eight-sample step, and the state carried
        // from one call into the next.
        let long = if cfg!(miri) { [61, 59] } else { [1001, 999] };
        let cases = [(6, [100, 37]), (8, [8, 3]), (1, [0, 64]), (3, long)];
        for ((count, lengths), kernel) in cases
            .into_iter()
            .flat_map(|case| Kernel::available().into_iter().map(move |k| (case, k)))
        {
            let total = lengths[0] + lengths[1];
            let columns: Vec<Vec<f64>> = (0..count)
                .map(|c| crate::test_noise(c as u64 + 3, total, |_| 1e-3))
                .collect();
            let mut fused = Vec::new();
            let mut separate = Vec::new();
            let mut z_fused = vec![[[0.25; LANES]; 2]; band.len()];
            let mut z_separate = z_fused.clone();
            let mut start = 0;
            for len in lengths {
                let views: Vec<&[f64]> = columns.iter().map(|c| &c[start..start + len]).collect();
                sosfilt_columns(kernel, &band, &views, &offset, &mut z_fused, &mut fused);
                let first = separate.len();
                interleave(&views, &offset, &mut separate);
                let scalar_order = Kernel::PORTABLE;
                sosfilt_lanes(
                    scalar_order,
                    &band,
                    &mut separate[first..],
                    &mut z_separate,
                    false,
                    false,
                );
                start += len;
            }
            let bits =
                |v: &[Lane]| -> Vec<u64> { v.iter().flatten().map(|x| x.to_bits()).collect() };
            assert_eq!(
                bits(&fused),
                bits(&separate),
                "{} kernel, {count} columns, {lengths:?}",
                kernel.name()
            );
            let states = |z: &[[Lane; 2]]| bits(&z.concat());
            assert_eq!(
                states(&z_fused),
                states(&z_separate),
                "final states, {count} columns"
            );
        }
    }
}
