//! Applying second-order sections: causal (`sosfilt`) and zero-phase (`sosfiltfilt`).

use super::{FilterError, Sos};

/// Filters `x` through the cascade in place (direct form II transposed, as scipy's `sosfilt`,
/// in a factored form, the gain taken out in front, where the numerators allow, as every
/// Butterworth design's do; docs/condition.md),
/// starting from and updating the per-section state `zi`.
pub fn sosfilt(sos: &Sos, x: &mut [f64], zi: &mut [[f64; 2]]) {
    sosfilt_directed(sos, x, zi, false);
}

/// One section, one sample, direct form II transposed as scipy's `sosfilt`
/// (`y = b0·x + z0`, `z0 ← b1·x − a1·y + z1`, `z1 ← b2·x − a2·y`) with fused multiply-adds:
/// `y = fma(b0, x, z0)`, `z0 ← fma(−a1, y, fma(b1, x, z1))`, `z1 ← fma(−a2, y, b2·x)`. The
/// general form, for cascades that are not [`factored`].
///
/// Why fused: each multiply-add is one IEEE-754 rounding instead of two, so the result is the
/// same on every CPU (hardware FMA, or libm's exact software `fma` where there is none), and the
/// recursion through a section shortens from three dependent operations per sample (add,
/// multiply, subtract) to two, with five operations per section instead of nine. The lane
/// kernels ([`super::lanes`]) do exactly these operations, so they equal this path bit for bit;
/// scipy's unfused loop differs in the last bits only (agreement ~1e-13, tested at 1e-9).
#[inline(always)]
pub(crate) fn section_step(section: &[f64; 6], state: &mut [f64; 2], input: f64) -> f64 {
    let [b0, b1, b2, _, a1, a2] = *section;
    let y = b0.mul_add(input, state[0]);
    state[0] = (-a1).mul_add(y, b1.mul_add(input, state[1]));
    state[1] = (-a2).mul_add(y, b2 * input);
    y
}

/// Whether a cascade runs in the factored form ([`unit_step`]): the first section's numerator
/// is `g·[1, β, 1]` (`b2 = b0 = g`, a normal number) and every later one is `[1, b1, 1]`. Every
/// Butterworth design of `butter` has this shape (scipy's `zpk2sos` puts the whole gain into the
/// first section and leaves the others' zeros at ±1: `[1, ±2, 1]`), as does `iirnotch`'s
/// single section.
///
/// Why: in the general form the first section's output `y = fma(b0, x, z0)` is a multiply-add
/// on the recursion `z0 → y → z0`, which makes it the slowest link of a cascade (two dependent
/// multiply-adds per sample, 8 cycles on current x86 cores); with the gain taken out in front
/// (`u = g·x`, outside every recursion) each section's output is an add (`y = u + z0`) and
/// each section needs three coefficients instead of five, which frees vector registers. The
/// lane kernels are latency- and register-bound, so this is what makes them fast on AVX2. The
/// states are the general form's (`b1·x = β·u` in exact arithmetic), so `sosfilt_zi` and the
/// steady-state starts apply unchanged; the outputs differ from the general form's by rounding
/// only (the product `g·x` is rounded once before the add, and `β = b1/b0` is exact for
/// Butterworth sections, where `b1 = ±2·b0`).
pub(crate) fn factored(sos: &[[f64; 6]]) -> bool {
    let Some(first) = sos.first() else {
        return false;
    };
    first[0] == first[2]
        && first[0].is_normal()
        && sos[1..].iter().all(|s| s[0] == 1.0 && s[2] == 1.0)
}

/// The factored form's coefficients of a [`factored`] cascade: the gain `g` and, per section,
/// `[β, −a1, −a2]` (`β = b1/g` for the first section, `b1` for the rest).
pub(crate) fn factored_coefficients<const S: usize>(sos: &[[f64; 6]]) -> (f64, [[f64; 3]; S]) {
    let gain = sos[0][0];
    let sections = std::array::from_fn(|s| {
        let [b0, b1, _, _, a1, a2] = sos[s];
        [if s == 0 { b1 / b0 } else { b1 }, -a1, -a2]
    });
    (gain, sections)
}

/// One section of a [`factored`] cascade, one sample: the unit-numerator section `[1, β, 1]`
/// on the scaled input `u` (the first section's input is `g·x`, each later one's the previous
/// output): `y = u + z0`, `z0 ← fma(−a1, y, fma(β, u, z1))`, `z1 ← fma(−a2, y, u)`.
#[inline(always)]
pub(crate) fn unit_step(c: &[f64; 3], state: &mut [f64; 2], u: f64) -> f64 {
    let [beta, minus_a1, minus_a2] = *c;
    let y = u + state[0];
    state[0] = minus_a1.mul_add(y, beta.mul_add(u, state[1]));
    state[1] = minus_a2.mul_add(y, u);
    y
}

/// [`sosfilt`], running from the last sample to the first when `backward` (the second pass of
/// `sosfiltfilt` without reversing the signal twice). Compiled twice on x86-64, with and without
/// hardware FMA, and chosen at run time: the values are the same, the speed is not.
fn sosfilt_directed(sos: &Sos, x: &mut [f64], zi: &mut [[f64; 2]], backward: bool) {
    assert_eq!(sos.len(), zi.len(), "one state pair per section");
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") {
        #[target_feature(enable = "fma")]
        fn with_fma(sos: &Sos, x: &mut [f64], zi: &mut [[f64; 2]], backward: bool) {
            sosfilt_any(sos, x, zi, backward);
        }
        // SAFETY: the CPU supports FMA (detected).
        unsafe { with_fma(sos, x, zi, backward) };
        return;
    }
    sosfilt_any(sos, x, zi, backward);
}

#[inline(always)]
fn sosfilt_any(sos: &Sos, x: &mut [f64], zi: &mut [[f64; 2]], backward: bool) {
    macro_rules! run {
        ($s:literal) => {
            if backward {
                sosfilt_sample_major::<$s>(sos, x.iter_mut().rev(), zi)
            } else {
                sosfilt_sample_major::<$s>(sos, x.iter_mut(), zi)
            }
        };
    }
    match sos.len() {
        1 => run!(1),
        2 => run!(2),
        3 => run!(3),
        4 => run!(4),
        5 => run!(5),
        6 => run!(6),
        7 => run!(7),
        8 => run!(8),
        _ if backward => {
            x.reverse();
            sosfilt_section_major(sos, x, zi);
            x.reverse();
        }
        _ => sosfilt_section_major(sos, x, zi),
    }
}

/// All sections per sample, with coefficients and states in registers. Each section's recursion
/// is a serial chain (its next state needs its last output), but section s+1 at sample k and
/// section s at sample k+1 are independent, so the CPU overlaps the S chains; streaming one
/// section over the whole signal instead leaves it waiting on one chain (measured 2–3× slower
/// for 4 sections). Same operations in the same order per section: identical results.
#[inline(always)]
fn sosfilt_sample_major<'a, const S: usize>(
    sos: &[[f64; 6]],
    x: impl Iterator<Item = &'a mut f64>,
    zi: &mut [[f64; 2]],
) {
    let mut z: [[f64; 2]; S] = std::array::from_fn(|s| zi[s]);
    if factored(sos) {
        let (gain, c) = factored_coefficients::<S>(sos);
        for v in x {
            let mut input = gain * *v;
            for s in 0..S {
                input = unit_step(&c[s], &mut z[s], input);
            }
            *v = input;
        }
    } else {
        let c: [[f64; 6]; S] = std::array::from_fn(|s| sos[s]);
        for v in x {
            let mut input = *v;
            for s in 0..S {
                input = section_step(&c[s], &mut z[s], input);
            }
            *v = input;
        }
    }
    zi.copy_from_slice(&z);
}

/// Long cascades: one section at a time over the whole signal, each section in the form it
/// takes on its own (as the lane kernels run long cascades).
#[inline(always)]
fn sosfilt_section_major(sos: &Sos, x: &mut [f64], zi: &mut [[f64; 2]]) {
    for (section, state) in sos.iter().zip(zi.iter_mut()) {
        sosfilt_sample_major::<1>(
            std::slice::from_ref(section),
            x.iter_mut(),
            std::slice::from_mut(state),
        );
    }
}

/// Steady-state initial conditions for a unit step, as `scipy.signal.sosfilt_zi`: each section's
/// `lfilter_zi`, scaled by the DC gain of the sections before it.
pub fn sosfilt_zi(sos: &Sos) -> Vec<[f64; 2]> {
    let mut scale = 1.0;
    sos.iter()
        .map(|s| {
            let [b0, b1, b2, a0, a1, a2] = *s;
            let (b0, b1, b2, a1, a2) = (b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0);
            // (I − Aᵀ)·zi = b[1:] − a[1:]·b0 for the companion matrix A of a, solved in closed form.
            let r0 = b1 - a1 * b0;
            let r1 = b2 - a2 * b0;
            let zi0 = (r0 + r1) / (1.0 + a1 + a2);
            let zi1 = r1 - a2 * zi0;
            let out = [scale * zi0, scale * zi1];
            scale *= (s[0] + s[1] + s[2]) / (s[3] + s[4] + s[5]);
            out
        })
        .collect()
}

/// scipy's default `padlen` for `sosfiltfilt`: 3 × (2·sections + 1 − the number of trailing
/// zero coefficients shared by numerator and denominator, i.e. first-order sections).
pub fn sosfiltfilt_padlen(sos: &Sos) -> usize {
    let ntaps = 2 * sos.len() + 1;
    let b2_zero = sos.iter().filter(|s| s[2] == 0.0).count();
    let a2_zero = sos.iter().filter(|s| s[5] == 0.0).count();
    3 * (ntaps - b2_zero.min(a2_zero))
}

/// How `sosfiltfilt` extends the signal beyond its ends (scipy's `padtype`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PadType {
    /// Point reflection about the end sample: 2·x₀ − x₁…ₙ (scipy's default). Keeps the end value
    /// and slope, which suits zero-mean signals such as band-passed EMG.
    #[default]
    Odd,
    /// Mirror reflection: x₁…ₙ. Keeps the local level; the right choice for a rectified signal,
    /// whose single end sample is noise (odd reflection about a near-zero sample drags the
    /// envelope down to zero at every segment edge).
    Even,
    /// The end value repeated.
    Constant,
}

/// Zero-phase filtering as `scipy.signal.sosfiltfilt(sos, x, padtype='odd', padlen=padlen)`:
/// odd extension by `padlen` samples at both ends (scipy's default when `None`), a forward pass
/// from the steady state of the first sample, a backward pass from the steady state of the last
/// output, and the extension cut off again.
pub fn sosfiltfilt(sos: &Sos, x: &[f64], padlen: Option<usize>) -> Result<Vec<f64>, FilterError> {
    sosfiltfilt_padded(sos, x, padlen, PadType::Odd)
}

/// [`sosfiltfilt`] with scipy's `padtype` chosen.
pub fn sosfiltfilt_padded(
    sos: &Sos,
    x: &[f64],
    padlen: Option<usize>,
    padtype: PadType,
) -> Result<Vec<f64>, FilterError> {
    let mut out = x.to_vec();
    sosfiltfilt_in_place(sos, &mut out, padlen, padtype, &mut Vec::new())?;
    Ok(out)
}

/// [`sosfiltfilt_padded`] overwriting `x`, with `work` as the scratch buffer for the extended
/// signal (reused across calls, so a chain of filters over long signals allocates nothing:
/// fresh multi-megabyte buffers cost more in page faults than the filtering itself).
pub fn sosfiltfilt_in_place(
    sos: &Sos,
    x: &mut [f64],
    padlen: Option<usize>,
    padtype: PadType,
    work: &mut Vec<f64>,
) -> Result<(), FilterError> {
    let edge = padlen.unwrap_or_else(|| sosfiltfilt_padlen(sos));
    let n = x.len();
    if n <= edge {
        return Err(FilterError::TooShort {
            len: n,
            padlen: edge,
        });
    }
    let ext = work;
    ext.clear();
    ext.reserve(n + 2 * edge);
    if edge > 0 {
        let (first, last) = (x[0], x[n - 1]);
        match padtype {
            PadType::Odd => {
                ext.extend((1..=edge).rev().map(|i| 2.0 * first - x[i]));
                ext.extend_from_slice(x);
                ext.extend((1..=edge).map(|i| 2.0 * last - x[n - 1 - i]));
            }
            PadType::Even => {
                ext.extend((1..=edge).rev().map(|i| x[i]));
                ext.extend_from_slice(x);
                ext.extend((1..=edge).map(|i| x[n - 1 - i]));
            }
            PadType::Constant => {
                ext.extend(std::iter::repeat_n(first, edge));
                ext.extend_from_slice(x);
                ext.extend(std::iter::repeat_n(last, edge));
            }
        }
    } else {
        ext.extend_from_slice(x);
    }
    let zi = sosfilt_zi(sos);
    let mut state: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * ext[0], z[1] * ext[0]]).collect();
    sosfilt_directed(sos, ext, &mut state, false);
    let start = ext[ext.len() - 1];
    let mut state: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * start, z[1] * start]).collect();
    sosfilt_directed(sos, ext, &mut state, true);
    x.copy_from_slice(&ext[edge..edge + n]);
    Ok(())
}
