//! Butterworth and notch design in the manner of `scipy.signal.butter` / `iirnotch`.

use num_complex::Complex64 as C;

use super::{FilterError, Sos};

/// Which band a Butterworth filter passes, in Hz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Band {
    /// Below the cutoff \[Hz\].
    Lowpass(f64),
    /// Above the cutoff \[Hz\].
    Highpass(f64),
    /// Between the two cutoffs \[Hz\].
    Bandpass(f64, f64),
    /// Outside the two cutoffs \[Hz\].
    Bandstop(f64, f64),
}

/// Digital Butterworth filter of `order` as second-order sections, as
/// `scipy.signal.butter(order, band, btype, output='sos', fs=sample_rate_hz)`: analog prototype,
/// frequency transformation at the prewarped edges `4·tan(π·Wn/2)`, bilinear transform at fs = 2,
/// then scipy's `zpk2sos` pairing. A band-pass or band-stop of order N has 2N poles.
pub fn butter(order: usize, band: Band, sample_rate_hz: f64) -> Result<Sos, FilterError> {
    if order == 0 {
        return Err(FilterError::Order);
    }
    let nyquist = sample_rate_hz / 2.0;
    let check = |f: f64| f > 0.0 && f < nyquist && f.is_finite();
    let bad = || FilterError::Frequency {
        given: format!("{band:?}"),
        nyquist_hz: nyquist,
    };
    let warp = |f: f64| 4.0 * (std::f64::consts::PI * (f / nyquist) / 2.0).tan();
    // Analog prototype (buttap): poles −exp(iπm/(2N)), m = −N+1, −N+3, …, N−1; no zeros; k = 1.
    let n = order as f64;
    let prototype: Vec<C> = (0..order)
        .map(|j| {
            let m = -(n - 1.0) + 2.0 * j as f64;
            -C::new(0.0, std::f64::consts::PI * m / (2.0 * n)).exp()
        })
        .collect();
    let (zeros, poles, gain) = match band {
        Band::Lowpass(f) | Band::Highpass(f) => {
            if !check(f) {
                return Err(bad());
            }
            let wo = warp(f);
            if matches!(band, Band::Lowpass(_)) {
                // lp2lp_zpk: scale poles, gain wo^degree.
                (
                    Vec::new(),
                    prototype.iter().map(|p| p * wo).collect(),
                    wo.powi(order as i32),
                )
            } else {
                // lp2hp_zpk: invert, degree zeros at the origin, gain real(Π(−z)/Π(−p)).
                let poles = prototype.iter().map(|p| wo / p).collect();
                let gain = (C::new(1.0, 0.0) / prototype.iter().map(|p| -p).product::<C>()).re;
                (vec![C::new(0.0, 0.0); order], poles, gain)
            }
        }
        Band::Bandpass(lo, hi) | Band::Bandstop(lo, hi) => {
            if !(check(lo) && check(hi) && lo < hi) {
                return Err(bad());
            }
            let (w1, w2) = (warp(lo), warp(hi));
            let bw = w2 - w1;
            let wo = (w1 * w2).sqrt();
            let split = |s: &[C]| -> Vec<C> {
                let mut out: Vec<C> = s.iter().map(|x| x + (x * x - wo * wo).sqrt()).collect();
                out.extend(s.iter().map(|x| x - (x * x - wo * wo).sqrt()));
                out
            };
            if matches!(band, Band::Bandpass(..)) {
                // lp2bp_zpk.
                let scaled: Vec<C> = prototype.iter().map(|p| p * (bw / 2.0)).collect();
                (
                    vec![C::new(0.0, 0.0); order],
                    split(&scaled),
                    bw.powi(order as i32),
                )
            } else {
                // lp2bs_zpk: zeros at ±i·wo, gain real(Π(−z)/Π(−p)).
                let inverted: Vec<C> = prototype.iter().map(|p| (bw / 2.0) / p).collect();
                let mut zeros = vec![C::new(0.0, wo); order];
                zeros.extend(vec![C::new(0.0, -wo); order]);
                let gain = (C::new(1.0, 0.0) / prototype.iter().map(|p| -p).product::<C>()).re;
                (zeros, split(&inverted), gain)
            }
        }
    };
    let (zeros, poles, gain) = bilinear(zeros, poles, gain);
    Ok(zpk2sos(zeros, poles, gain))
}

/// bilinear_zpk at fs = 2: z → (4 + s)/(4 − s), missing zeros at −1.
fn bilinear(zeros: Vec<C>, poles: Vec<C>, gain: f64) -> (Vec<C>, Vec<C>, f64) {
    let fs2 = 4.0;
    let degree = poles.len() - zeros.len();
    let numerator: C = zeros.iter().map(|z| fs2 - z).product();
    let denominator: C = poles.iter().map(|p| fs2 - p).product();
    let mut z: Vec<C> = zeros.iter().map(|z| (fs2 + z) / (fs2 - z)).collect();
    z.extend(std::iter::repeat_n(C::new(-1.0, 0.0), degree));
    let p = poles.iter().map(|p| (fs2 + p) / (fs2 - p)).collect();
    (z, p, gain * (numerator / denominator).re)
}

/// scipy's `_cplxreal`: the upper member of each conjugate pair (averaged with its partner) and
/// the real values, each sorted by real part, concatenated complex first.
fn cplxreal(values: &[C]) -> Vec<C> {
    let tol = 100.0 * f64::EPSILON;
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| {
        a.re.total_cmp(&b.re)
            .then(a.im.abs().total_cmp(&b.im.abs()))
    });
    let is_real = |z: &C| z.im.abs() <= tol * z.norm();
    let reals: Vec<C> = sorted
        .iter()
        .filter(|z| is_real(z))
        .map(|z| C::new(z.re, 0.0))
        .collect();
    let upper: Vec<C> = sorted
        .iter()
        .filter(|z| !is_real(z) && z.im > 0.0)
        .cloned()
        .collect();
    let lower: Vec<C> = sorted
        .iter()
        .filter(|z| !is_real(z) && z.im < 0.0)
        .cloned()
        .collect();
    // scipy re-sorts runs of equal real part by |imag| before matching halves. In Butterworth
    // designs the only such runs are repeated identical values (the band-stop zeros at ±i·wo,
    // mapped onto the unit circle), for which any order is the same, so halves are matched by
    // position.
    let mut out: Vec<C> = upper
        .iter()
        .zip(&lower)
        .map(|(p, n)| (p + n.conj()) / 2.0)
        .collect();
    out.extend(reals);
    out
}

fn is_real(z: &C) -> bool {
    z.im == 0.0
}

/// Index of the value of `from` nearest to `to` among the real, complex or all values.
fn nearest(from: &[C], to: C, which: Which) -> usize {
    let mut order: Vec<usize> = (0..from.len()).collect();
    order.sort_by(|&a, &b| (from[a] - to).norm().total_cmp(&(from[b] - to).norm()));
    *order
        .iter()
        .find(|&&i| match which {
            Which::Any => true,
            Which::Real => is_real(&from[i]),
            Which::Complex => !is_real(&from[i]),
        })
        .expect("scipy's pairing guarantees a candidate")
}

#[derive(Clone, Copy)]
enum Which {
    Real,
    Complex,
    Any,
}

/// One section from up to two zeros and poles: `zpk2tf`, right-aligned in the row.
fn section(zeros: &[C], poles: &[C]) -> [f64; 6] {
    let poly = |roots: &[C]| -> Vec<f64> {
        let mut c = vec![C::new(1.0, 0.0)];
        for r in roots {
            let mut next = vec![C::new(0.0, 0.0); c.len() + 1];
            for (i, v) in c.iter().enumerate() {
                next[i] += v;
                next[i + 1] -= v * r;
            }
            c = next;
        }
        c.iter().map(|v| v.re).collect()
    };
    let (b, a) = (poly(zeros), poly(poles));
    let mut row = [0.0; 6];
    row[3 - b.len()..3].copy_from_slice(&b);
    row[6 - a.len()..6].copy_from_slice(&a);
    row
}

/// scipy's `zpk2sos` with `pairing='nearest'` for digital filters.
fn zpk2sos(zeros: Vec<C>, poles: Vec<C>, gain: f64) -> Sos {
    let mut z = zeros;
    let mut p = poles;
    while z.len() < p.len() {
        z.push(C::new(0.0, 0.0));
    }
    while p.len() < z.len() {
        p.push(C::new(0.0, 0.0));
    }
    let sections = p.len().div_ceil(2);
    if p.len() % 2 == 1 {
        p.push(C::new(0.0, 0.0));
        z.push(C::new(0.0, 0.0));
    }
    let mut z = cplxreal(&z);
    let mut p = cplxreal(&p);
    let worst = |p: &[C]| -> usize {
        let mut best = 0;
        for i in 1..p.len() {
            if (1.0 - p[i].norm()).abs() < (1.0 - p[best].norm()).abs() {
                best = i;
            }
        }
        best
    };
    let mut sos = vec![[0.0; 6]; sections];
    for si in (0..sections).rev() {
        let p1 = p.remove(worst(&p));
        let real_poles_left = p.iter().filter(|x| is_real(x)).count();
        if is_real(&p1) && real_poles_left == 0 {
            let z1 = z.remove(nearest(&z, p1, Which::Real));
            sos[si] = section(&[z1, C::new(0.0, 0.0)], &[p1, C::new(0.0, 0.0)]);
        } else if p.len() + 1 == z.len()
            && !is_real(&p1)
            && real_poles_left == 1
            && z.iter().filter(|x| is_real(x)).count() == 1
        {
            let z1 = z.remove(nearest(&z, p1, Which::Complex));
            sos[si] = section(&[z1, z1.conj()], &[p1, p1.conj()]);
        } else {
            let p2 = if is_real(&p1) {
                let reals: Vec<usize> = (0..p.len()).filter(|&i| is_real(&p[i])).collect();
                let candidates: Vec<C> = reals.iter().map(|&i| p[i]).collect();
                p.remove(reals[worst(&candidates)])
            } else {
                p1.conj()
            };
            if z.is_empty() {
                sos[si] = section(&[], &[p1, p2]);
            } else {
                let z1 = z.remove(nearest(&z, p1, Which::Any));
                if !is_real(&z1) {
                    sos[si] = section(&[z1, z1.conj()], &[p1, p2]);
                } else if !z.is_empty() {
                    let z2 = z.remove(nearest(&z, p1, Which::Real));
                    sos[si] = section(&[z1, z2], &[p1, p2]);
                } else {
                    sos[si] = section(&[z1], &[p1, p2]);
                }
            }
        }
    }
    for c in sos[0][..3].iter_mut() {
        *c *= gain;
    }
    sos
}

/// Second-order IIR notch at `notch_hz` with quality factor `quality`, as
/// `scipy.signal.iirnotch(notch_hz, quality, fs=sample_rate_hz)`, as one section.
pub fn iirnotch(notch_hz: f64, quality: f64, sample_rate_hz: f64) -> Result<[f64; 6], FilterError> {
    let w0 = 2.0 * notch_hz / sample_rate_hz;
    if !(w0 > 0.0 && w0 < 1.0) {
        return Err(FilterError::Frequency {
            given: format!("{notch_hz} Hz"),
            nyquist_hz: sample_rate_hz / 2.0,
        });
    }
    if !(quality > 0.0 && quality.is_finite()) {
        return Err(FilterError::Quality(quality));
    }
    let bandwidth = w0 / quality * std::f64::consts::PI;
    let w0 = w0 * std::f64::consts::PI;
    let beta = (bandwidth / 2.0).tan();
    let gain = 1.0 / (1.0 + beta);
    Ok([
        gain,
        gain * -2.0 * w0.cos(),
        gain,
        1.0,
        -2.0 * gain * w0.cos(),
        2.0 * gain - 1.0,
    ])
}
