//! The recursion of [`super::sosfilt`] on up to eight channels at once: [`sosfilt_lanes`] runs
//! a cascade over interleaved samples `[f64; 8]`, one channel per lane.
//!
//! Why: each section's recursion is a serial chain of multiplies and adds, so a single channel
//! leaves most of the CPU's floating-point width idle; the channels of a segment share their
//! clock and their filters, so several can ride the same instructions. The kernel is chosen at
//! run time: AVX-512 (the eight lanes in one 512-bit register), AVX (two 256-bit registers,
//! two independent chains the CPU overlaps), or portable code on whatever vector width the
//! target has. Every lane performs exactly the operations of the scalar
//! path in the same order (no fused multiply-add), so the results are bit-identical to it, which
//! the tests (in [`super::stream`], which drives these kernels block by block with the
//! padding and initial conditions of `sosfiltfilt`) check.

use super::Sos;

pub const LANES: usize = 8;
/// One sample of eight channels.
pub type Lane = [f64; LANES];

#[inline(always)]
fn mul(a: Lane, b: Lane) -> Lane {
    std::array::from_fn(|i| a[i] * b[i])
}
#[inline(always)]
fn add(a: Lane, b: Lane) -> Lane {
    std::array::from_fn(|i| a[i] + b[i])
}
#[inline(always)]
fn sub(a: Lane, b: Lane) -> Lane {
    std::array::from_fn(|i| a[i] - b[i])
}

/// The sample-major cascade of `apply::sosfilt_sample_major`, four lanes wide.
#[inline(always)]
fn cascade<const S: usize>(
    sos: &Sos,
    x: &mut [Lane],
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    let splat = |v: f64| [v; LANES];
    let c: [[Lane; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [splat(b0), splat(b1), splat(b2), splat(a1), splat(a2)]
    });
    let mut state: [[Lane; 2]; S] = std::array::from_fn(|s| z[s]);
    let mut step = |v: &mut Lane| {
        let mut input = *v;
        for s in 0..S {
            let [b0, b1, b2, a1, a2] = c[s];
            let y = add(mul(b0, input), state[s][0]);
            state[s][0] = sub(add(mul(b1, input), state[s][1]), mul(a1, y));
            state[s][1] = sub(mul(b2, input), mul(a2, y));
            input = y;
        }
        *v = if rectify { input.map(f64::abs) } else { input };
    };
    if backward {
        x.iter_mut().rev().for_each(&mut step);
    } else {
        x.iter_mut().for_each(&mut step);
    }
    z.copy_from_slice(&state);
}

/// [`cascade`] in AVX registers: a sample of the eight lanes is two `__m256d`. Separate
/// multiplies and adds (no FMA), in the scalar path's order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn cascade_avx<const S: usize>(
    sos: &Sos,
    x: &mut [Lane],
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_andnot_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd,
        _mm256_storeu_pd, _mm256_sub_pd,
    };
    // |y| by clearing the sign bit: exact, as f64::abs.
    let sign = _mm256_set1_pd(-0.0);
    let c: [[__m256d; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, a1, a2].map(|v| _mm256_set1_pd(v))
    });
    // SAFETY (all loads and stores below): a `Lane` is eight contiguous f64; each half is the 32
    // bytes an unaligned 256-bit load or store touches.
    let load = |v: &Lane, h: usize| unsafe { _mm256_loadu_pd(v.as_ptr().add(4 * h)) };
    // state[h][s]: half h (lanes 4h..4h+4) of section s's two state registers.
    let mut state: [[[__m256d; 2]; S]; 2] =
        std::array::from_fn(|h| std::array::from_fn(|s| [load(&z[s][0], h), load(&z[s][1], h)]));
    let mut step = |v: &mut Lane| {
        for (h, half) in state.iter_mut().enumerate() {
            let mut input = load(v, h);
            for (z, [b0, b1, b2, a1, a2]) in half.iter_mut().zip(c) {
                let y = _mm256_add_pd(_mm256_mul_pd(b0, input), z[0]);
                z[0] = _mm256_sub_pd(
                    _mm256_add_pd(_mm256_mul_pd(b1, input), z[1]),
                    _mm256_mul_pd(a1, y),
                );
                z[1] = _mm256_sub_pd(_mm256_mul_pd(b2, input), _mm256_mul_pd(a2, y));
                input = y;
            }
            if rectify {
                input = _mm256_andnot_pd(sign, input);
            }
            unsafe { _mm256_storeu_pd(v.as_mut_ptr().add(4 * h), input) };
        }
    };
    if backward {
        x.iter_mut().rev().for_each(&mut step);
    } else {
        x.iter_mut().for_each(&mut step);
    }
    for (h, half) in state.iter().enumerate() {
        for (zs, registers) in z.iter_mut().zip(half) {
            for (zk, register) in zs.iter_mut().zip(registers) {
                unsafe { _mm256_storeu_pd(zk.as_mut_ptr().add(4 * h), *register) };
            }
        }
    }
}

/// [`cascade`] in AVX-512 registers: one `__m512d` per sample of the eight lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn cascade_avx512<const S: usize>(
    sos: &Sos,
    x: &mut [Lane],
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    use std::arch::x86_64::{
        __m512d, _mm512_abs_pd, _mm512_add_pd, _mm512_loadu_pd, _mm512_mul_pd, _mm512_set1_pd,
        _mm512_storeu_pd, _mm512_sub_pd,
    };
    let c: [[__m512d; 5]; S] = std::array::from_fn(|s| {
        let [b0, b1, b2, _, a1, a2] = sos[s];
        [b0, b1, b2, a1, a2].map(|v| _mm512_set1_pd(v))
    });
    // SAFETY (all loads and stores below): a `Lane` is the 64 contiguous bytes a 512-bit
    // unaligned load or store touches.
    let load = |v: &Lane| unsafe { _mm512_loadu_pd(v.as_ptr()) };
    let mut state: [[__m512d; 2]; S] = std::array::from_fn(|s| [load(&z[s][0]), load(&z[s][1])]);
    let mut step = |v: &mut Lane| {
        let mut input = load(v);
        for s in 0..S {
            let [b0, b1, b2, a1, a2] = c[s];
            let y = _mm512_add_pd(_mm512_mul_pd(b0, input), state[s][0]);
            state[s][0] = _mm512_sub_pd(
                _mm512_add_pd(_mm512_mul_pd(b1, input), state[s][1]),
                _mm512_mul_pd(a1, y),
            );
            state[s][1] = _mm512_sub_pd(_mm512_mul_pd(b2, input), _mm512_mul_pd(a2, y));
            input = y;
        }
        if rectify {
            input = _mm512_abs_pd(input);
        }
        unsafe { _mm512_storeu_pd(v.as_mut_ptr(), input) };
    };
    if backward {
        x.iter_mut().rev().for_each(&mut step);
    } else {
        x.iter_mut().for_each(&mut step);
    }
    for s in 0..S {
        for (k, register) in state[s].iter().enumerate() {
            unsafe { _mm512_storeu_pd(z[s][k].as_mut_ptr(), *register) };
        }
    }
}

/// Which kernel runs; `EMGPIPE_LANES_KERNEL=avx|portable` forces a narrower one (benchmarks
/// and tests compare them).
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
                let avx = std::arch::is_x86_feature_detected!("avx");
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

fn dispatch<const S: usize>(
    sos: &Sos,
    x: &mut [Lane],
    z: &mut [[Lane; 2]],
    backward: bool,
    rectify: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        let kernel = Kernel::detect();
        if kernel == Kernel::Avx512 {
            // SAFETY: the CPU supports AVX-512F (detected).
            unsafe { cascade_avx512::<S>(sos, x, z, backward, rectify) };
            return;
        }
        if kernel == Kernel::Avx {
            // SAFETY: the CPU supports AVX (detected).
            unsafe { cascade_avx::<S>(sos, x, z, backward, rectify) };
            return;
        }
    }
    cascade::<S>(sos, x, z, backward, rectify);
}

/// Section-major fallback for cascades longer than eight sections.
fn cascade_long(sos: &Sos, x: &mut [Lane], z: &mut [[Lane; 2]], backward: bool, rectify: bool) {
    let last = sos.len() - 1;
    for (s, (section, state)) in sos.iter().zip(z.iter_mut()).enumerate() {
        let section = vec![*section];
        dispatch::<1>(
            &section,
            x,
            std::slice::from_mut(state),
            backward,
            rectify && s == last,
        );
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
    match sos.len() {
        1 => dispatch::<1>(sos, x, z, backward, rectify),
        2 => dispatch::<2>(sos, x, z, backward, rectify),
        3 => dispatch::<3>(sos, x, z, backward, rectify),
        4 => dispatch::<4>(sos, x, z, backward, rectify),
        5 => dispatch::<5>(sos, x, z, backward, rectify),
        6 => dispatch::<6>(sos, x, z, backward, rectify),
        7 => dispatch::<7>(sos, x, z, backward, rectify),
        8 => dispatch::<8>(sos, x, z, backward, rectify),
        _ => cascade_long(sos, x, z, backward, rectify),
    }
}
