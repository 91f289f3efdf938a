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

use super::Sos;

pub const LANES: usize = 8;
/// One sample of eight channels.
pub type Lane = [f64; LANES];

#[inline(always)]
fn mul(a: Lane, b: Lane) -> Lane {
    std::array::from_fn(|i| a[i] * b[i])
}
/// a·b + c, rounded once.
#[inline(always)]
fn fused(a: Lane, b: Lane, c: Lane) -> Lane {
    std::array::from_fn(|i| a[i].mul_add(b[i], c[i]))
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

impl Io {
    /// Sample indices in the pass's order.
    #[inline(always)]
    fn for_each(self, backward: bool, mut step: impl FnMut(usize)) {
        if backward {
            (0..self.len).rev().for_each(&mut step);
        } else {
            (0..self.len).for_each(&mut step);
        }
    }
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
    let mut state: [[Lane; 2]; S] = std::array::from_fn(|s| z[s]);
    io.for_each(backward, |k| {
        // SAFETY: k < io.len (the caller's contract).
        let mut input = unsafe { io.src.add(k).read() };
        for s in 0..S {
            let [b0, b1, b2, minus_a1, minus_a2] = c[s];
            let y = fused(b0, input, state[s][0]);
            state[s][0] = fused(minus_a1, y, fused(b1, input, state[s][1]));
            state[s][1] = fused(minus_a2, y, mul(b2, input));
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

/// [`cascade`] in AVX registers with FMA: a sample of the eight lanes is two `__m256d`.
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
        __m256d, _mm256_andnot_pd, _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd,
        _mm256_storeu_pd,
    };
    // |y| by clearing the sign bit: exact, as f64::abs.
    let sign = _mm256_set1_pd(-0.0);
    let c: [[__m256d; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, -a1, -a2].map(|v| _mm256_set1_pd(v))
    });
    // SAFETY (all loads and stores below): a `Lane` is eight contiguous f64; each half is the 32
    // bytes an unaligned 256-bit load or store touches.
    let load = |v: *const Lane, h: usize| unsafe { _mm256_loadu_pd(v.cast::<f64>().add(4 * h)) };
    // state[h][s]: half h (lanes 4h..4h+4) of section s's two state registers.
    let mut state: [[[__m256d; 2]; S]; 2] =
        std::array::from_fn(|h| std::array::from_fn(|s| [load(&z[s][0], h), load(&z[s][1], h)]));
    io.for_each(backward, |k| {
        for (h, half) in state.iter_mut().enumerate() {
            // SAFETY: k < io.len (the caller's contract).
            let mut input = load(unsafe { io.src.add(k) }, h);
            for (z, [b0, b1, b2, minus_a1, minus_a2]) in half.iter_mut().zip(c) {
                let y = _mm256_fmadd_pd(b0, input, z[0]);
                z[0] = _mm256_fmadd_pd(minus_a1, y, _mm256_fmadd_pd(b1, input, z[1]));
                z[1] = _mm256_fmadd_pd(minus_a2, y, _mm256_mul_pd(b2, input));
                input = y;
            }
            if STORE {
                if rectify {
                    input = _mm256_andnot_pd(sign, input);
                }
                unsafe { _mm256_storeu_pd(io.dst.add(k).cast::<f64>().add(4 * h), input) };
            }
        }
    });
    for (h, half) in state.iter().enumerate() {
        for (zs, registers) in z.iter_mut().zip(half) {
            for (zk, register) in zs.iter_mut().zip(registers) {
                unsafe { _mm256_storeu_pd(zk.as_mut_ptr().add(4 * h), *register) };
            }
        }
    }
}

/// The sections' coefficients `[b0, b1, b2, −a1, −a2]`, each broadcast to eight lanes.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn coefficients_avx512<const S: usize>(sos: &Sos) -> [[std::arch::x86_64::__m512d; 5]; S] {
    use std::arch::x86_64::_mm512_set1_pd;
    std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, -a1, -a2].map(|v| _mm512_set1_pd(v))
    })
}

/// One section, one sample of eight lanes: [`super::apply::section_step`]'s operations.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn section_avx512(
    c: &[std::arch::x86_64::__m512d; 5],
    z: &mut [std::arch::x86_64::__m512d; 2],
    x: std::arch::x86_64::__m512d,
) -> std::arch::x86_64::__m512d {
    use std::arch::x86_64::{_mm512_fmadd_pd, _mm512_mul_pd};
    let [b0, b1, b2, minus_a1, minus_a2] = *c;
    let y = _mm512_fmadd_pd(b0, x, z[0]);
    z[0] = _mm512_fmadd_pd(minus_a1, y, _mm512_fmadd_pd(b1, x, z[1]));
    z[1] = _mm512_fmadd_pd(minus_a2, y, _mm512_mul_pd(b2, x));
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
    let c = coefficients_avx512::<S>(sos);
    // SAFETY (all loads and stores below): a `Lane` is the 64 contiguous bytes a 512-bit
    // unaligned load or store touches.
    let load = |v: *const Lane| unsafe { _mm512_loadu_pd(v.cast::<f64>()) };
    let mut state: [[__m512d; 2]; S] = std::array::from_fn(|s| [load(&z[s][0]), load(&z[s][1])]);
    io.for_each(backward, |k| {
        // SAFETY: k < io.len (the caller's contract).
        let mut input = load(unsafe { io.src.add(k) });
        for (c, z) in c.iter().zip(state.iter_mut()) {
            input = section_avx512(c, z, input);
        }
        if STORE {
            if rectify {
                input = _mm512_abs_pd(input);
            }
            unsafe { _mm512_storeu_pd(io.dst.add(k).cast::<f64>(), input) };
        }
    });
    for s in 0..S {
        for (k, register) in state[s].iter().enumerate() {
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
    use super::interleave::avx512::{sources, transpose};
    use std::arch::x86_64::{
        __m512d, _mm512_loadu_pd, _mm512_storeu_pd, _mm512_sub_pd, _mm_prefetch, _MM_HINT_T0,
    };
    const PREFETCH_AHEAD: usize = 64;
    let c = coefficients_avx512::<S>(sos);
    // SAFETY (loads and stores of lanes): a `Lane` is the 64 contiguous bytes a 512-bit
    // unaligned load or store touches.
    let load = |v: *const Lane| unsafe { _mm512_loadu_pd(v.cast::<f64>()) };
    let mut state: [[__m512d; 2]; S] = std::array::from_fn(|s| [load(&z[s][0]), load(&z[s][1])]);
    let offset = load(offset);
    let sources = sources(columns);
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
            for (c, z) in c.iter().zip(state.iter_mut()) {
                input = section_avx512(c, z, input);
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
/// AVX-512 the samples go from the columns through the cascade in one pass
/// ([`cascade_columns_avx512`]): they are read from memory while the cascade computes instead
/// of in a pass of their own, which mostly waited on memory (~20 % of the whole chain's time
/// on 10-minute channels). Elsewhere, and for the last few samples, interleave then filter.
/// The same operations either way, so the same bits.
pub(crate) fn sosfilt_columns(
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
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if Kernel::detect() == Kernel::Avx512 && sos.len() <= 8 {
        let whole = len - len % 8;
        dst.reserve(whole);
        let start = dst.len();
        // SAFETY: the spare capacity holds `whole` samples past `start`.
        let out = unsafe { dst.as_mut_ptr().add(start) };
        // SAFETY (each arm): the CPU supports AVX-512F (detected), the columns hold `len` >=
        // `whole` values and `out` has room for `whole` samples.
        unsafe {
            match sos.len() {
                1 => cascade_columns_avx512::<1>(sos, columns, offset, whole, out, z),
                2 => cascade_columns_avx512::<2>(sos, columns, offset, whole, out, z),
                3 => cascade_columns_avx512::<3>(sos, columns, offset, whole, out, z),
                4 => cascade_columns_avx512::<4>(sos, columns, offset, whole, out, z),
                5 => cascade_columns_avx512::<5>(sos, columns, offset, whole, out, z),
                6 => cascade_columns_avx512::<6>(sos, columns, offset, whole, out, z),
                7 => cascade_columns_avx512::<7>(sos, columns, offset, whole, out, z),
                _ => cascade_columns_avx512::<8>(sos, columns, offset, whole, out, z),
            }
            // SAFETY: the kernel wrote all `whole` samples.
            dst.set_len(start + whole);
        }
        done = whole;
    }
    let rest: Vec<&[f64]> = columns.iter().map(|c| &c[done..]).collect();
    let start = dst.len();
    interleave(&rest, offset, dst);
    sosfilt_lanes(sos, &mut dst[start..], z, false, false);
}

/// Which kernel runs; `EMGPIPE_LANES_KERNEL=avx|portable` forces a narrower one (benchmarks
/// and tests compare them). `Avx` needs FMA as well (every x86-64 CPU since 2013 has both);
/// without it the portable kernel runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    Avx512,
    Avx,
    Portable,
}

impl Kernel {
    pub fn detect() -> Self {
        static KERNEL: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *KERNEL.get_or_init(|| {
            let forced = std::env::var("EMGPIPE_LANES_KERNEL").ok();
            #[cfg(target_arch = "x86_64")]
            {
                let avx512 = std::arch::is_x86_feature_detected!("avx512f");
                let avx = std::arch::is_x86_feature_detected!("avx")
                    && std::arch::is_x86_feature_detected!("fma");
                match forced.as_deref() {
                    Some("portable") => return Kernel::Portable,
                    Some("avx") if avx => return Kernel::Avx,
                    _ if avx512 => return Kernel::Avx512,
                    _ if avx => return Kernel::Avx,
                    _ => {}
                }
            }
            let _ = forced;
            Kernel::Portable
        })
    }
}

/// # Safety
/// As [`cascade`].
unsafe fn dispatch<const S: usize, const STORE: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        let kernel = Kernel::detect();
        if kernel == Kernel::Avx512 {
            // SAFETY: the CPU supports AVX-512F (detected); the rest is the caller's contract.
            unsafe { cascade_avx512::<S, STORE>(sos, io, z, backward, rectify) };
            return;
        }
        if kernel == Kernel::Avx {
            // SAFETY: the CPU supports AVX and FMA (detected); the rest is the caller's.
            unsafe { cascade_avx::<S, STORE>(sos, io, z, backward, rectify) };
            return;
        }
    }
    // SAFETY: the caller's contract.
    unsafe { cascade::<S, STORE>(sos, io, z, backward, rectify) };
}

/// # Safety
/// As [`cascade`].
unsafe fn run<const STORE: bool>(
    sos: &Sos,
    io: Io,
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    assert_eq!(sos.len(), z.len(), "one state pair per section");
    // SAFETY (each arm): the caller's contract.
    unsafe {
        match sos.len() {
            1 => dispatch::<1, STORE>(sos, io, z, backward, rectify),
            2 => dispatch::<2, STORE>(sos, io, z, backward, rectify),
            3 => dispatch::<3, STORE>(sos, io, z, backward, rectify),
            4 => dispatch::<4, STORE>(sos, io, z, backward, rectify),
            5 => dispatch::<5, STORE>(sos, io, z, backward, rectify),
            6 => dispatch::<6, STORE>(sos, io, z, backward, rectify),
            7 => dispatch::<7, STORE>(sos, io, z, backward, rectify),
            8 => dispatch::<8, STORE>(sos, io, z, backward, rectify),
            _ => unreachable!("longer cascades run section by section"),
        }
    }
}

/// Runs the cascade over `x` in place (last sample first when `backward`), from and updating
/// the per-section states `z`; with `rectify` it stores |y|.
pub(crate) fn sosfilt_lanes(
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
                &vec![*section],
                x,
                std::slice::from_mut(state),
                backward,
                rectify,
            );
        }
        return;
    }
    let io = Io {
        src: x.as_ptr(),
        dst: x.as_mut_ptr(),
        len: x.len(),
    };
    // SAFETY: src and dst are `x`, valid for `x.len()` samples.
    unsafe { run::<true>(sos, io, z, backward, rectify) };
}

/// [`sosfilt_lanes`] reading `src` and writing every sample of `dst` (of the same length,
/// possibly uninitialised).
pub(crate) fn sosfilt_lanes_into(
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
        sosfilt_lanes(sos, dst, z, backward, rectify);
        return;
    }
    let io = Io {
        src: src.as_ptr(),
        dst: dst.as_mut_ptr().cast::<Lane>(),
        len: src.len(),
    };
    // SAFETY: src is valid for reads and dst (a distinct &mut, MaybeUninit<Lane> laid out as
    // Lane) for writes of src.len() samples.
    unsafe { run::<true>(sos, io, z, backward, rectify) };
}

/// [`sosfilt_lanes`] over `src` keeping only the updated states.
pub(crate) fn sosfilt_lanes_state(sos: &Sos, src: &[Lane], z: &mut [[Lane; 2]], backward: bool) {
    if sos.len() > 8 {
        let mut scratch = src.to_vec();
        sosfilt_lanes(sos, &mut scratch, z, backward, false);
        return;
    }
    let io = Io {
        src: src.as_ptr(),
        dst: std::ptr::null_mut(),
        len: src.len(),
    };
    // SAFETY: src is valid for reads of src.len() samples; nothing is written.
    unsafe { run::<false>(sos, io, z, backward, false) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::interleave::interleave;
    use crate::filter::{butter, Band};

    #[test]
    fn filtering_straight_from_columns_is_interleave_then_filter_bit_for_bit() {
        let band = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
        let offset: Lane = std::array::from_fn(|l| l as f64 * 1e-4 - 2e-4);
        // Fewer columns than lanes, lengths off the eight-sample step, and the state carried
        // from one call into the next.
        for (count, lengths) in [(6, [100, 37]), (8, [8, 3]), (1, [0, 64]), (3, [1001, 999])] {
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
                sosfilt_columns(&band, &views, &offset, &mut z_fused, &mut fused);
                let first = separate.len();
                interleave(&views, &offset, &mut separate);
                sosfilt_lanes(&band, &mut separate[first..], &mut z_separate, false, false);
                start += len;
            }
            let bits =
                |v: &[Lane]| -> Vec<u64> { v.iter().flatten().map(|x| x.to_bits()).collect() };
            assert_eq!(
                bits(&fused),
                bits(&separate),
                "{count} columns, {lengths:?}"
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
