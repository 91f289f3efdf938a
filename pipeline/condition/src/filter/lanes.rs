//! The recursion of [`super::sosfilt`] on up to eight channels at once: [`sosfilt_lanes`] runs
//! a cascade over interleaved samples `[f64; 8]`, one channel per lane, in place;
//! [`sosfilt_lanes_into`] writes the output elsewhere and [`sosfilt_lanes_state`] keeps only
//! the final state (a backward pass's warm-up, whose outputs are not wanted).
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
    use std::arch::x86_64::{
        __m512d, _mm512_abs_pd, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_mul_pd, _mm512_set1_pd,
        _mm512_storeu_pd,
    };
    let c: [[__m512d; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, -a1, -a2].map(|v| _mm512_set1_pd(v))
    });
    // SAFETY (all loads and stores below): a `Lane` is the 64 contiguous bytes a 512-bit
    // unaligned load or store touches.
    let load = |v: *const Lane| unsafe { _mm512_loadu_pd(v.cast::<f64>()) };
    let mut state: [[__m512d; 2]; S] = std::array::from_fn(|s| [load(&z[s][0]), load(&z[s][1])]);
    io.for_each(backward, |k| {
        // SAFETY: k < io.len (the caller's contract).
        let mut input = load(unsafe { io.src.add(k) });
        for s in 0..S {
            let [b0, b1, b2, minus_a1, minus_a2] = c[s];
            let y = _mm512_fmadd_pd(b0, input, state[s][0]);
            state[s][0] = _mm512_fmadd_pd(minus_a1, y, _mm512_fmadd_pd(b1, input, state[s][1]));
            state[s][1] = _mm512_fmadd_pd(minus_a2, y, _mm512_mul_pd(b2, input));
            input = y;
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
