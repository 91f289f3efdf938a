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
//! registers), or portable code on whatever vector width the target has. Every lane performs
//! exactly the operations of the scalar path in the same order, fused multiply-adds included
//! (see [`super::apply`]: each is one IEEE-754 rounding, the same on every CPU, and a cascade
//! runs in the factored or the general form by its coefficients alone,
//! [`super::apply::factored`]), so the results are bit-identical to it, which the tests here
//! and in [`super::stream`] (which drives these kernels block by block with the padding and
//! initial conditions of `sosfiltfilt`) check.
//!
//! How the AVX kernel lays out its work: a section's recursion is latency-bound (in the
//! factored form an add then a multiply-add per sample, ~6–7 cycles), so a core needs several
//! independent chains in flight to fill its multiply-add pipes. The sections of a cascade are
//! such chains (section s at sample k + 1 does not wait for section s + 1 at sample k), and so
//! are the two 4-lane halves of a sample. Both halves at once keep 4·S state registers live;
//! with AVX's sixteen registers that fits for S ≤ 2 only, and beyond it the compiler spilled
//! states to the stack, on the recursion itself. So cascades of up to two sections run both
//! halves per sample, longer ones one half at a time over L1-sized chunks ([`HALF_CHUNK`]),
//! where the S sections are the chains. Measured on AMD EPYC (Zen 5, AVX forced) for the
//! 4-section band-pass: 5.9 ns per 8-lane sample one half at a time against 7.8 for both
//! halves at once; for the 2-section envelope filter 2.7 against 4.6 the other way round.
//! The layout is a function of the section count only, so every machine runs the same one.

use std::mem::MaybeUninit;

use super::apply::{factored, factored_coefficients};
use super::kernel::Kernel;
#[cfg(target_arch = "x86_64")]
use super::kernel::KernelKind;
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

/// Samples per chunk when the AVX kernel runs a cascade one 4-lane half at a time: 256 samples
/// are 16 KiB, so the second half's pass over a chunk reads it from L1 (64 and 256 measured
/// alike).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) const HALF_CHUNK: usize = 256;

/// Whether the AVX kernel runs an `S`-section cascade one half at a time (see the module
/// documentation): when both halves' states, 4·S registers, would not leave room in sixteen.
#[cfg(target_arch = "x86_64")]
const fn one_half_at_a_time(sections: usize) -> bool {
    sections > 2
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

/// The sample-major cascade of `apply::sosfilt_sample_major`, eight lanes wide, in the
/// factored form when `FACTORED` (the caller passes [`factored`]`(sos)`), else the general one.
/// Without hardware FMA (`f64::mul_add` then calls libm's exact software fma) this is slow but
/// gives the same bits.
///
/// # Safety
/// `io.src` is valid for reads of `io.len` samples and, when `STORE`, `io.dst` for writes of
/// as many (it may equal `io.src`).
#[inline(always)]
unsafe fn cascade<const S: usize, const STORE: bool, const FACTORED: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    let splat = |v: f64| [v; LANES];
    let general: [[Lane; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [splat(b0), splat(b1), splat(b2), splat(-a1), splat(-a2)]
    });
    let (gain, unit) = if FACTORED {
        let (gain, c) = factored_coefficients::<S>(sos);
        (splat(gain), c.map(|c| c.map(splat)))
    } else {
        (splat(1.0), [[splat(0.0); 3]; S])
    };
    let mut state: [[Lane; 2]; S] = std::array::from_fn(|s| z[s]);
    each_sample!(io.len, backward, k, {
        // SAFETY: k < io.len (the caller's contract).
        let mut input = unsafe { io.src.add(k).read() };
        if FACTORED {
            input = mul(gain, input);
            for (c, z) in unit.iter().zip(state.iter_mut()) {
                let [beta, minus_a1, minus_a2] = *c;
                let y = add(input, z[0]);
                z[0] = fused(minus_a1, y, fused(beta, input, z[1]));
                z[1] = fused(minus_a2, y, input);
                input = y;
            }
        } else {
            for (c, z) in general.iter().zip(state.iter_mut()) {
                let [b0, b1, b2, minus_a1, minus_a2] = *c;
                let y = fused(b0, input, z[0]);
                z[0] = fused(minus_a1, y, fused(b1, input, z[1]));
                z[1] = fused(minus_a2, y, mul(b2, input));
                input = y;
            }
        }
        if STORE {
            let y = if rectify { input.map(f64::abs) } else { input };
            // SAFETY: as above.
            unsafe { io.dst.add(k).write(y) };
        }
    });
    z.copy_from_slice(&state);
}

/// A cascade's coefficients in vector registers (each broadcast to every lane of the register)
/// and one sample of a register's lanes through it: `apply::sosfilt_sample_major`'s operations
/// in the factored form when `FACTORED`, else in the general one. One macro for the AVX and
/// the AVX-512 registers, which differ only in their type and intrinsics.
#[cfg(target_arch = "x86_64")]
macro_rules! cascade_in_registers {
    ($name:ident, $vector:ident, $feature:literal, $set1:ident, $add:ident, $fmadd:ident, $mul:ident) => {
        #[derive(Clone, Copy)]
        struct $name<const S: usize, const FACTORED: bool> {
            gain: std::arch::x86_64::$vector,
            /// `[β, −a1, −a2]` of the factored form.
            unit: [[std::arch::x86_64::$vector; 3]; S],
            /// `[b0, b1, b2, −a1, −a2]` of the general form.
            general: [[std::arch::x86_64::$vector; 5]; S],
        }

        impl<const S: usize, const FACTORED: bool> $name<S, FACTORED> {
            #[inline]
            #[target_feature(enable = $feature)]
            fn new(sos: &Sos) -> Self {
                use std::arch::x86_64::$set1;
                let (gain, unit) = if FACTORED {
                    factored_coefficients::<S>(sos)
                } else {
                    (1.0, [[0.0; 3]; S])
                };
                Self {
                    gain: $set1(gain),
                    unit: unit.map(|c| c.map(|v| $set1(v))),
                    general: std::array::from_fn(|s| {
                        let [b0, b1, b2, _, a1, a2] = sos[s];
                        [b0, b1, b2, -a1, -a2].map(|v| $set1(v))
                    }),
                }
            }

            /// One sample `x` through the cascade, from and updating `z`.
            #[inline]
            #[target_feature(enable = $feature)]
            fn step(
                &self,
                z: &mut [[std::arch::x86_64::$vector; 2]; S],
                x: std::arch::x86_64::$vector,
            ) -> std::arch::x86_64::$vector {
                use std::arch::x86_64::{$add, $fmadd, $mul};
                let mut input = x;
                if FACTORED {
                    input = $mul(self.gain, input);
                    for (c, z) in self.unit.iter().zip(z.iter_mut()) {
                        let [beta, minus_a1, minus_a2] = *c;
                        let y = $add(input, z[0]);
                        z[0] = $fmadd(minus_a1, y, $fmadd(beta, input, z[1]));
                        z[1] = $fmadd(minus_a2, y, input);
                        input = y;
                    }
                } else {
                    for (c, z) in self.general.iter().zip(z.iter_mut()) {
                        let [b0, b1, b2, minus_a1, minus_a2] = *c;
                        let y = $fmadd(b0, input, z[0]);
                        z[0] = $fmadd(minus_a1, y, $fmadd(b1, input, z[1]));
                        z[1] = $fmadd(minus_a2, y, $mul(b2, input));
                        input = y;
                    }
                }
                input
            }
        }
    };
}

// Four lanes per register.
#[cfg(target_arch = "x86_64")]
cascade_in_registers!(
    CascadeAvx,
    __m256d,
    "avx,fma",
    _mm256_set1_pd,
    _mm256_add_pd,
    _mm256_fmadd_pd,
    _mm256_mul_pd
);

// Eight lanes per register.
#[cfg(target_arch = "x86_64")]
cascade_in_registers!(
    CascadeAvx512,
    __m512d,
    "avx512f",
    _mm512_set1_pd,
    _mm512_add_pd,
    _mm512_fmadd_pd,
    _mm512_mul_pd
);

/// The states of `z` in AVX registers, half by half: `[h][s]` is section s's pair for lanes
/// 4h..4h + 4.
///
/// # Safety
/// On a CPU with AVX; `z` holds at least `S` state pairs.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx")]
unsafe fn load_states_avx<const S: usize>(
    z: &[[Lane; 2]],
) -> [[[std::arch::x86_64::__m256d; 2]; S]; 2] {
    use std::arch::x86_64::_mm256_loadu_pd;
    std::array::from_fn(|h| {
        std::array::from_fn(|s| {
            z[s].map(|v| {
                // SAFETY: each half of a `Lane` is the 32 bytes an unaligned 256-bit load reads.
                unsafe { _mm256_loadu_pd(v.as_ptr().add(4 * h)) }
            })
        })
    })
}

/// Writes the registers of [`load_states_avx`] back into `z`.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx")]
fn store_states_avx<const S: usize>(
    state: &[[[std::arch::x86_64::__m256d; 2]; S]; 2],
    z: &mut [[Lane; 2]],
) {
    use std::arch::x86_64::_mm256_storeu_pd;
    for (h, halves) in state.iter().enumerate() {
        for (zs, registers) in z.iter_mut().zip(halves) {
            for (zk, register) in zs.iter_mut().zip(registers) {
                // SAFETY: `zk` is a `Lane`; half h is the 32 bytes the store writes.
                unsafe { _mm256_storeu_pd(zk.as_mut_ptr().add(4 * h), *register) };
            }
        }
    }
}

/// [`cascade`] in AVX registers with FMA: a sample of the eight lanes is two `__m256d`, both
/// run per sample for cascades of up to two sections and one half at a time over chunks of
/// [`HALF_CHUNK`] samples for longer ones (see the module documentation). Within a half the
/// samples run in the pass's order and the chunks too, so the values do not depend on the
/// layout.
///
/// # Safety
/// As [`cascade`], on a CPU with AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn cascade_avx<const S: usize, const STORE: bool, const FACTORED: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    use std::arch::x86_64::{_mm256_andnot_pd, _mm256_loadu_pd, _mm256_set1_pd, _mm256_storeu_pd};
    // |y| by clearing the sign bit: exact, as f64::abs.
    let sign = _mm256_set1_pd(-0.0);
    let cascade = CascadeAvx::<S, FACTORED>::new(sos);
    // SAFETY: z holds S pairs (the caller's contract, checked by `run`).
    let mut state = unsafe { load_states_avx::<S>(z) };
    let load = |k: usize, h: usize| {
        // SAFETY: k < io.len (the caller's contract); each half of a `Lane` is the 32 bytes an
        // unaligned 256-bit load reads.
        unsafe { _mm256_loadu_pd(io.src.add(k).cast::<f64>().add(4 * h)) }
    };
    let store = |k: usize, h: usize, mut y| {
        if rectify {
            y = _mm256_andnot_pd(sign, y);
        }
        // SAFETY: k < io.len and, when STORE, dst is valid for io.len samples; each half of a
        // `Lane` is the 32 bytes an unaligned 256-bit store writes.
        unsafe { _mm256_storeu_pd(io.dst.add(k).cast::<f64>().add(4 * h), y) };
    };
    if one_half_at_a_time(S) {
        let chunks = io.len.div_ceil(HALF_CHUNK);
        for j in 0..chunks {
            let j = if backward { chunks - 1 - j } else { j };
            let start = j * HALF_CHUNK;
            let len = HALF_CHUNK.min(io.len - start);
            for (h, half) in state.iter_mut().enumerate() {
                // A local copy, so that the states stay in registers through the loop.
                let mut z = *half;
                each_sample!(len, backward, i, {
                    let y = cascade.step(&mut z, load(start + i, h));
                    if STORE {
                        store(start + i, h, y);
                    }
                });
                *half = z;
            }
        }
    } else {
        let [mut low, mut high] = state;
        each_sample!(io.len, backward, k, {
            let y = [
                cascade.step(&mut low, load(k, 0)),
                cascade.step(&mut high, load(k, 1)),
            ];
            if STORE {
                store(k, 0, y[0]);
                store(k, 1, y[1]);
            }
        });
        state = [low, high];
    }
    store_states_avx(&state, z);
}

/// [`cascade_avx`] forward over samples gathered from up to eight columns, as
/// [`cascade_columns_avx512`] does with AVX-512: each four samples are loaded from the columns,
/// transposed into lanes (two 4×4 blocks) and offset in registers, then run through the
/// cascade and stored, both halves per sample whatever the section count. Measured on AMD EPYC
/// (Zen 5, AVX forced), the whole chain: gathering chunks of 256 samples into lanes first and
/// filtering them there one half at a time (as [`cascade_avx`] runs long cascades) was no
/// faster (the gathering then waits on memory on its own), nor were prefetch distances of 128
/// to 512 samples; on Zen 2/3 (AVX2) gathering first was 0–5 % slower. `whole` is a multiple
/// of four.
///
/// # Safety
/// On a CPU with AVX and FMA; every column is valid for reads of `whole` values and `dst` for
/// writes of `whole` samples.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn cascade_columns_avx<const S: usize, const FACTORED: bool>(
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
    let cascade = CascadeAvx::<S, FACTORED>::new(sos);
    // SAFETY: `offset` is a `Lane`; each half is the 32 bytes an unaligned load reads.
    let offset: [__m256d; 2] =
        std::array::from_fn(|h| unsafe { _mm256_loadu_pd(offset.as_ptr().add(4 * h)) });
    let sources = sources(columns, 4);
    // SAFETY: z holds S pairs (checked by `sosfilt_columns`).
    let [mut low, mut high] = unsafe { load_states_avx::<S>(z) };
    // Samples k..k + 4 of every column, transposed and offset: four samples of two halves.
    let gather = |k: usize| -> [[__m256d; 2]; 4] {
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
        std::array::from_fn(|j| {
            [
                _mm256_sub_pd(low[j], offset[0]),
                _mm256_sub_pd(high[j], offset[1]),
            ]
        })
    };
    let store = |k: usize, h: usize, y| {
        // SAFETY: sample k < whole lies within dst; each half of a `Lane` is 32 bytes.
        unsafe { _mm256_storeu_pd(dst.add(k).cast::<f64>().add(4 * h), y) }
    };
    for k in (0..whole).step_by(4) {
        for (j, [l, h]) in gather(k).into_iter().enumerate() {
            store(k + j, 0, cascade.step(&mut low, l));
            store(k + j, 1, cascade.step(&mut high, h));
        }
    }
    store_states_avx(&[low, high], z);
}

/// [`cascade_avx`] backward over `len` samples of `src` (both halves per sample, so at most two
/// sections), each output written straight into its lane's column: lane `l` of sample `k` to
/// `dests[l] + k` (dropped where `dests[l]` is null), |y| when `rectify`. Groups of four
/// samples (from the top down, after the `len % 4` last ones) are transposed in registers and
/// stored four values per lane, as [`super::interleave::avx::deinterleave`] stores them. Why:
/// written after the pass, in a phase of their own, the outputs (fresh memory, minutes of
/// channels) waited on memory with the arithmetic idle; written as they are computed, the two
/// overlap. Measured on AMD EPYC (Zen 5, AVX forced): see `direct_to_columns`.
///
/// # Safety
/// On a CPU with AVX and FMA; `src` is valid for reads of `len` samples and every non-null
/// `dests[l]` for writes of `len` values; `S` is at most 2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn cascade_to_columns_avx<const S: usize, const FACTORED: bool>(
    sos: &Sos,
    src: *const Lane,
    len: usize,
    dests: [*mut f64; LANES],
    z: &mut [[Lane; 2]],
    rectify: bool,
) {
    use super::interleave::avx::transpose;
    use std::arch::x86_64::{_mm256_andnot_pd, _mm256_loadu_pd, _mm256_set1_pd, _mm256_storeu_pd};
    debug_assert!(!one_half_at_a_time(S));
    let sign = _mm256_set1_pd(-0.0);
    let cascade = CascadeAvx::<S, FACTORED>::new(sos);
    // SAFETY: z holds S pairs (checked by `sosfilt_lanes_to_columns`).
    let [mut low, mut high] = unsafe { load_states_avx::<S>(z) };
    // A macro, not a closure (see `each_sample!`): the states stay in registers.
    macro_rules! sample {
        ($k:expr) => {{
            let k = $k;
            // SAFETY: k < len, within src; each half of a `Lane` is the 32 bytes a load reads.
            let x = |h: usize| unsafe { _mm256_loadu_pd(src.add(k).cast::<f64>().add(4 * h)) };
            let mut y = [cascade.step(&mut low, x(0)), cascade.step(&mut high, x(1))];
            if rectify {
                y = [_mm256_andnot_pd(sign, y[0]), _mm256_andnot_pd(sign, y[1])];
            }
            y
        }};
    }
    let whole = len - len % 4;
    for k in (whole..len).rev() {
        let y = sample!(k);
        let mut values = [0.0; LANES];
        for (h, v) in y.into_iter().enumerate() {
            // SAFETY: `values` holds eight f64; half h is the 32 bytes the store writes.
            unsafe { _mm256_storeu_pd(values.as_mut_ptr().add(4 * h), v) };
        }
        for (dest, v) in dests.iter().zip(values) {
            if !dest.is_null() {
                // SAFETY: k < len, within the destination (the caller's contract).
                unsafe { dest.add(k).write(v) };
            }
        }
    }
    for group in (0..whole).step_by(4).rev() {
        let mut y = [[_mm256_set1_pd(0.0); 2]; 4];
        for j in (0..4).rev() {
            y[j] = sample!(group + j);
        }
        let halves = [
            transpose([y[0][0], y[1][0], y[2][0], y[3][0]]),
            transpose([y[0][1], y[1][1], y[2][1], y[3][1]]),
        ];
        for (lanes, dests) in halves.iter().zip(dests.chunks_exact(4)) {
            for (column, dest) in lanes.iter().zip(dests) {
                if !dest.is_null() {
                    // SAFETY: group + 4 <= len, within the destination.
                    unsafe { _mm256_storeu_pd(dest.add(group), *column) };
                }
            }
        }
    }
    store_states_avx(&[low, high], z);
}

/// The states of `z` in AVX-512 registers, one per state.
///
/// # Safety
/// On a CPU with AVX-512F; `z` holds at least `S` state pairs.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn load_states_avx512<const S: usize>(
    z: &[[Lane; 2]],
) -> [[std::arch::x86_64::__m512d; 2]; S] {
    use std::arch::x86_64::_mm512_loadu_pd;
    // SAFETY: a `Lane` is the 64 contiguous bytes a 512-bit unaligned load reads.
    std::array::from_fn(|s| z[s].map(|v| unsafe { _mm512_loadu_pd(v.as_ptr()) }))
}

/// Writes the registers of [`load_states_avx512`] back into `z`.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn store_states_avx512<const S: usize>(
    state: &[[std::arch::x86_64::__m512d; 2]; S],
    z: &mut [[Lane; 2]],
) {
    use std::arch::x86_64::_mm512_storeu_pd;
    for (zs, registers) in z.iter_mut().zip(state) {
        for (zk, register) in zs.iter_mut().zip(registers) {
            // SAFETY: `zk` is a `Lane`, the 64 bytes the store writes.
            unsafe { _mm512_storeu_pd(zk.as_mut_ptr(), *register) };
        }
    }
}

/// [`cascade`] in AVX-512 registers: one `__m512d` per sample of the eight lanes.
///
/// # Safety
/// As [`cascade`], on a CPU with AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn cascade_avx512<const S: usize, const STORE: bool, const FACTORED: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    use std::arch::x86_64::{_mm512_abs_pd, _mm512_loadu_pd, _mm512_storeu_pd};
    let cascade = CascadeAvx512::<S, FACTORED>::new(sos);
    // SAFETY: z holds S pairs (the caller's contract, checked by `run`).
    let mut state = unsafe { load_states_avx512::<S>(z) };
    each_sample!(io.len, backward, k, {
        // SAFETY: k < io.len (the caller's contract); a `Lane` is the 64 bytes a 512-bit
        // unaligned load reads.
        let mut y = cascade.step(&mut state, unsafe { _mm512_loadu_pd(io.src.add(k).cast()) });
        if STORE {
            if rectify {
                y = _mm512_abs_pd(y);
            }
            // SAFETY: k < io.len and, when STORE, dst is valid for io.len samples.
            unsafe { _mm512_storeu_pd(io.dst.add(k).cast::<f64>(), y) };
        }
    });
    store_states_avx512(&state, z);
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
unsafe fn cascade_columns_avx512<const S: usize, const FACTORED: bool>(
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
    let cascade = CascadeAvx512::<S, FACTORED>::new(sos);
    // SAFETY: `offset` is a `Lane`, the 64 bytes an unaligned 512-bit load reads.
    let offset = unsafe { _mm512_loadu_pd(offset.as_ptr()) };
    // SAFETY: z holds S pairs (checked by `sosfilt_columns`).
    let mut state = unsafe { load_states_avx512::<S>(z) };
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
            let y = cascade.step(&mut state, _mm512_sub_pd(x, offset));
            // SAFETY: k + j < whole, within dst.
            unsafe { _mm512_storeu_pd(dst.add(k + j).cast::<f64>(), y) };
        }
    }
    store_states_avx512(&state, z);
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
    if let Some((columns_kernel, step)) = columns_kernel(kernel, sos) {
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
fn columns_kernel(kernel: Kernel, sos: &Sos) -> Option<(ColumnsKernel, usize)> {
    macro_rules! by_sections {
        ($f:ident, $factored:literal) => {
            match sos.len() {
                1 => $f::<1, $factored> as ColumnsKernel,
                2 => $f::<2, $factored>,
                3 => $f::<3, $factored>,
                4 => $f::<4, $factored>,
                5 => $f::<5, $factored>,
                6 => $f::<6, $factored>,
                7 => $f::<7, $factored>,
                _ => $f::<8, $factored>,
            }
        };
    }
    macro_rules! by_form {
        ($f:ident) => {
            if factored(sos) {
                by_sections!($f, true)
            } else {
                by_sections!($f, false)
            }
        };
    }
    match kernel.kind() {
        KernelKind::Avx512 if sos.len() <= 8 => Some((by_form!(cascade_columns_avx512), 8)),
        KernelKind::Avx if sos.len() <= 8 => Some((by_form!(cascade_columns_avx), 4)),
        _ => None,
    }
}

/// # Safety
/// As [`cascade`].
unsafe fn dispatch<const S: usize, const STORE: bool, const FACTORED: bool>(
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
            unsafe { cascade_avx512::<S, STORE, FACTORED>(sos, io, z, backward, rectify) };
            return;
        }
        KernelKind::Avx => {
            // SAFETY: a Kernel of this kind exists only where the CPU supports AVX and FMA;
            // the rest is the caller's.
            unsafe { cascade_avx::<S, STORE, FACTORED>(sos, io, z, backward, rectify) };
            return;
        }
        KernelKind::Portable => {}
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = kernel;
    // SAFETY: the caller's contract.
    unsafe { cascade::<S, STORE, FACTORED>(sos, io, z, backward, rectify) };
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
    macro_rules! by_sections {
        ($factored:literal) => {
            match sos.len() {
                1 => dispatch::<1, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                2 => dispatch::<2, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                3 => dispatch::<3, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                4 => dispatch::<4, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                5 => dispatch::<5, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                6 => dispatch::<6, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                7 => dispatch::<7, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                8 => dispatch::<8, STORE, $factored>(kernel, sos, io, z, backward, rectify),
                _ => unreachable!("longer cascades run section by section"),
            }
        };
    }
    // SAFETY: every arm forwards the caller's contract unchanged.
    unsafe {
        if factored(sos) {
            by_sections!(true)
        } else {
            by_sections!(false)
        }
    }
}

/// Whether [`sosfilt_lanes_to_columns`] can run `sos` with `kernel`: the AVX kernel, for
/// cascades it runs both halves per sample at once (up to two sections: the envelope filter
/// at the end of the EMG chain). Elsewhere the last filter writes into a buffer that is then
/// deinterleaved (`interleave::deinterleave`); the AVX-512 path does that with streaming
/// stores. Measured on AMD EPYC (Zen 5, AVX forced), the whole chain: writing the outputs as
/// they are computed 7–9 % faster than the buffer (alternated runs).
pub(crate) fn direct_to_columns(kernel: Kernel, sos: &Sos) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        kernel.kind() == KernelKind::Avx && !one_half_at_a_time(sos.len())
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (kernel, sos);
        false
    }
}

/// [`sosfilt_lanes_into`] backward over `src` with the outputs written straight into their
/// lanes' columns: lane `l` of sample `k` to `dests[l][k]`, for the lanes that have a
/// destination (each as long as `src`). Only where [`direct_to_columns`] says so.
pub(crate) fn sosfilt_lanes_to_columns(
    kernel: Kernel,
    sos: &Sos,
    src: &[Lane],
    dests: &mut [Option<&mut [MaybeUninit<f64>]>; LANES],
    z: &mut [[Lane; 2]],
    rectify: bool,
) {
    assert!(
        direct_to_columns(kernel, sos),
        "no direct kernel for this cascade"
    );
    assert_eq!(sos.len(), z.len(), "one state pair per section");
    assert!(
        dests.iter().flatten().all(|d| d.len() == src.len()),
        "destinations as long as the source"
    );
    #[cfg(target_arch = "x86_64")]
    {
        let pointers: [*mut f64; LANES] = std::array::from_fn(|l| {
            dests[l]
                .as_mut()
                .map_or(std::ptr::null_mut(), |d| d.as_mut_ptr().cast::<f64>())
        });
        macro_rules! run {
            ($s:literal) => {
                if factored(sos) {
                    cascade_to_columns_avx::<$s, true>
                } else {
                    cascade_to_columns_avx::<$s, false>
                }
            };
        }
        let kernel_fn = if sos.len() == 1 { run!(1) } else { run!(2) };
        // SAFETY: the AVX kernel exists only where the CPU has AVX and FMA (checked by
        // `direct_to_columns`, as is the section count); src holds src.len() samples and every
        // destination as many values (asserted); MaybeUninit<f64> is laid out as f64.
        unsafe { kernel_fn(sos, src.as_ptr(), src.len(), pointers, z, rectify) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = rectify;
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
    use crate::interleave::interleave;
    use crate::{butter, Band};

    type RawKernel = unsafe fn(&Sos, Io, &mut [[Lane; 2]], bool, bool);

    /// Every kernel this CPU can run, by name, for `S`-section cascades in the given form: the
    /// portable one always, AVX and AVX-512 where the CPU has them. Each as a pass that stores
    /// and one that keeps the state only.
    fn every_kernel<const S: usize>(factored: bool) -> Vec<(&'static str, RawKernel, RawKernel)> {
        macro_rules! pair {
            ($f:ident) => {
                if factored {
                    (
                        $f::<S, true, true> as RawKernel,
                        $f::<S, false, true> as RawKernel,
                    )
                } else {
                    (
                        $f::<S, true, false> as RawKernel,
                        $f::<S, false, false> as RawKernel,
                    )
                }
            };
        }
        let (stored, state_only) = pair!(cascade);
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut kernels = vec![("portable", stored, state_only)];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx")
                && std::arch::is_x86_feature_detected!("fma")
            {
                let (stored, state_only) = pair!(cascade_avx);
                kernels.push(("avx", stored, state_only));
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                let (stored, state_only) = pair!(cascade_avx512);
                kernels.push(("avx512", stored, state_only));
            }
        }
        kernels
    }

    /// `sos` nudged off the factored form: the later sections' numerators moved off one.
    fn nudged(sos: &Sos) -> Sos {
        let mut nudged = sos.clone();
        for s in nudged.iter_mut().skip(1) {
            s[0] = 1.0 + f64::EPSILON;
            s[2] = 1.0 - f64::EPSILON / 2.0;
        }
        nudged
    }

    /// Every kernel against the scalar `sosfilt`, lane by lane, bit for bit: forward and
    /// backward, stored, rectified, and state only, for `S`-section cascades in both forms
    /// (`factored` says which `sos` is in).
    fn check_kernels<const S: usize>(sos: &Sos, factored_form: bool) {
        assert_eq!(sos.len(), S);
        assert_eq!(factored(sos), factored_form);
        // Miri interprets every operation: a shorter signal still crosses every code path
        // (AVX's chunks of one half at a time included, with a short last one).
        let n = if cfg!(miri) {
            HALF_CHUNK + 41
        } else {
            3 * HALF_CHUNK + 9
        };
        let channels: Vec<Vec<f64>> = (0..LANES)
            .map(|l| crate::signals::test_noise(l as u64 + 1, n, |_| 1e-3))
            .collect();
        let x: Vec<Lane> = (0..n)
            .map(|k| std::array::from_fn(|l| channels[l][k]))
            .collect();
        let z0: Vec<[Lane; 2]> = (0..S)
            .map(|s| [[0.01 * s as f64; LANES], [-0.02; LANES]])
            .collect();
        for (backward, rectify) in [(false, false), (true, false), (false, true)] {
            // The scalar path, lane by lane (backward: on the reversed signal).
            let mut want = x.clone();
            let mut want_z = z0.clone();
            for l in 0..LANES {
                let mut zi: Vec<[f64; 2]> = z0.iter().map(|z| [z[0][l], z[1][l]]).collect();
                let mut y = channels[l].clone();
                if backward {
                    y.reverse();
                }
                super::super::sosfilt(sos, &mut y, &mut zi);
                if backward {
                    y.reverse();
                }
                for (k, v) in y.into_iter().enumerate() {
                    want[k][l] = if rectify { v.abs() } else { v };
                }
                for (wz, z) in want_z.iter_mut().zip(&zi) {
                    wz[0][l] = z[0];
                    wz[1][l] = z[1];
                }
            }
            let bits =
                |v: &[Lane]| -> Vec<u64> { v.iter().flatten().map(|x| x.to_bits()).collect() };
            for (name, stored, state_only) in every_kernel::<S>(factored_form) {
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
                let case = format!("{name}, {S} sections, factored {factored_form}");
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "{case}, backward {backward}, rectify {rectify}"
                );
                assert_eq!(bits(&z.concat()), bits(&want_z.concat()), "{case}: states");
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
                    "{case}: state only"
                );
            }
        }
    }

    #[test]
    fn every_kernel_on_this_cpu_is_the_scalar_recursion_bit_for_bit() {
        // Butterworth designs (the factored form), and the same with the later sections'
        // numerators nudged off one (the general form): four sections (AVX runs them one half
        // at a time) and two (both halves at once).
        let band = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
        let low = butter(4, Band::Lowpass(6.0), 2000.0).unwrap();
        check_kernels::<4>(&band, true);
        check_kernels::<4>(&nudged(&band), false);
        check_kernels::<2>(&low, true);
        check_kernels::<2>(&nudged(&low), false);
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
                .map(|c| crate::signals::test_noise(c as u64 + 3, total, |_| 1e-3))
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
