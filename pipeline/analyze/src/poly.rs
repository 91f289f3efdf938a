//! Real polynomials in s and rational transfer functions, evaluated on the imaginary axis.
//!
//! Written by hand: the analysis needs only products, sums, evaluation at jω and the roots of
//! quartics, and the control crates of the ecosystem either pull a BLAS or do not expose roots.
//! The roots come from the Aberth–Ehrlich iteration (Aberth 1973, "Iteration methods for finding
//! all zeros of a polynomial simultaneously", Math. Comp. 27), which does not go through an
//! eigenvalue solver, so the state-space poles (eigenvalues) and these roots check each other.

use nalgebra::Complex;

/// A complex number of f64.
pub type C64 = Complex<f64>;

/// c₀ + c₁·s + c₂·s² + … (ascending coefficients; trailing zeros trimmed).
#[derive(Debug, Clone, PartialEq)]
pub struct Poly(Vec<f64>);

impl Poly {
    /// The polynomial of `coefficients`, ascending.
    pub fn new(mut coefficients: Vec<f64>) -> Self {
        while coefficients.len() > 1 && coefficients.last() == Some(&0.0) {
            coefficients.pop();
        }
        if coefficients.is_empty() {
            coefficients.push(0.0);
        }
        Self(coefficients)
    }

    /// The constant `c`.
    pub fn constant(c: f64) -> Self {
        Self::new(vec![c])
    }

    /// a·s + b.
    pub fn linear(a: f64, b: f64) -> Self {
        Self::new(vec![b, a])
    }

    /// a·s² + b·s + c.
    pub fn quadratic(a: f64, b: f64, c: f64) -> Self {
        Self::new(vec![c, b, a])
    }

    /// The coefficients, ascending.
    pub fn coefficients(&self) -> &[f64] {
        &self.0
    }

    /// The degree (0 for constants).
    pub fn degree(&self) -> usize {
        self.0.len() - 1
    }

    /// Horner's rule at a complex point.
    pub fn eval(&self, s: C64) -> C64 {
        self.0
            .iter()
            .rev()
            .fold(C64::new(0.0, 0.0), |acc, &c| acc * s + c)
    }

    /// The derivative.
    pub fn derivative(&self) -> Poly {
        if self.0.len() == 1 {
            return Poly::constant(0.0);
        }
        Poly::new(
            self.0
                .iter()
                .enumerate()
                .skip(1)
                .map(|(k, c)| k as f64 * c)
                .collect(),
        )
    }

    /// The sum.
    pub fn add(&self, other: &Poly) -> Poly {
        let n = self.0.len().max(other.0.len());
        Poly::new(
            (0..n)
                .map(|k| self.0.get(k).unwrap_or(&0.0) + other.0.get(k).unwrap_or(&0.0))
                .collect(),
        )
    }

    /// The difference.
    pub fn sub(&self, other: &Poly) -> Poly {
        self.add(&other.scale(-1.0))
    }

    /// The product.
    pub fn mul(&self, other: &Poly) -> Poly {
        let mut out = vec![0.0; self.0.len() + other.0.len() - 1];
        for (i, a) in self.0.iter().enumerate() {
            for (j, b) in other.0.iter().enumerate() {
                out[i + j] += a * b;
            }
        }
        Poly::new(out)
    }

    /// The product with `k`.
    pub fn scale(&self, k: f64) -> Poly {
        Poly::new(self.0.iter().map(|c| c * k).collect())
    }

    /// Multiplied by s.
    pub fn shift(&self) -> Poly {
        let mut c = vec![0.0];
        c.extend_from_slice(&self.0);
        Poly::new(c)
    }

    /// All complex roots, by the Aberth–Ehrlich iteration from points on a circle of the
    /// Cauchy bound's radius (rotated off the real axis so conjugate pairs separate).
    pub fn roots(&self) -> Vec<C64> {
        let n = self.degree();
        if n == 0 {
            return Vec::new();
        }
        let lead = self.0[n];
        let monic: Vec<f64> = self.0.iter().map(|c| c / lead).collect();
        let p = Poly::new(monic.clone());
        let dp = p.derivative();
        let radius = 1.0 + monic[..n].iter().fold(0.0f64, |m, c| m.max(c.abs()));
        let mut z: Vec<C64> = (0..n)
            .map(|k| {
                C64::from_polar(
                    radius * 0.5,
                    std::f64::consts::TAU * k as f64 / n as f64 + 0.4,
                )
            })
            .collect();
        for _ in 0..500 {
            let mut largest_step = 0.0f64;
            for k in 0..n {
                let ratio = p.eval(z[k]) / dp.eval(z[k]);
                let repulsion: C64 = (0..n)
                    .filter(|&j| j != k)
                    .map(|j| C64::new(1.0, 0.0) / (z[k] - z[j]))
                    .sum();
                let step = ratio / (C64::new(1.0, 0.0) - ratio * repulsion);
                if step.is_finite() {
                    z[k] -= step;
                    largest_step = largest_step.max(step.norm() / z[k].norm().max(1.0));
                }
            }
            if largest_step < 1e-15 {
                break;
            }
        }
        z.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        z
    }
}

/// num(s)/den(s).
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    /// num(s).
    pub numerator: Poly,
    /// den(s).
    pub denominator: Poly,
}

impl TransferFunction {
    /// H(s).
    pub fn at(&self, s: C64) -> C64 {
        self.numerator.eval(s) / self.denominator.eval(s)
    }

    /// H(jω).
    pub fn at_frequency(&self, omega_rad_per_s: f64) -> C64 {
        self.at(C64::new(0.0, omega_rad_per_s))
    }

    /// The denominator's roots.
    pub fn poles(&self) -> Vec<C64> {
        self.denominator.roots()
    }
}

/// Magnitude in dB and phase in degrees on a grid, the phase unwrapped along the grid (from the
/// principal value at the first point) so a Bode plot has no 360° jumps.
pub fn bode(h: &TransferFunction, omegas: &[f64]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(omegas.len());
    let mut previous: Option<f64> = None;
    for &w in omegas {
        let v = h.at_frequency(w);
        let mut phase = v.arg().to_degrees();
        if let Some(p) = previous {
            phase += 360.0 * ((p - phase) / 360.0).round();
        }
        previous = Some(phase);
        out.push((20.0 * v.norm().log10(), phase));
    }
    out
}

/// `n` points from `lo` to `hi` evenly spaced in log ω.
pub fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let (a, b) = (lo.ln(), hi.ln());
    (0..n)
        .map(|k| (a + (b - a) * k as f64 / (n - 1).max(1) as f64).exp())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_of_a_quartic_with_known_factors() {
        // (s + 1)(s + 2)(s² + 2·0.1·10·s + 100)
        let p = Poly::linear(1.0, 1.0)
            .mul(&Poly::linear(1.0, 2.0))
            .mul(&Poly::quadratic(1.0, 2.0, 100.0));
        let roots = p.roots();
        let expected = [
            C64::new(-2.0, 0.0),
            C64::new(-1.0, -(99f64).sqrt()),
            C64::new(-1.0, (99f64).sqrt()),
            C64::new(-1.0, 0.0),
        ];
        for e in expected {
            let nearest = roots
                .iter()
                .map(|r| (r - e).norm())
                .fold(f64::MAX, f64::min);
            assert!(nearest < 1e-10, "{e} not among {roots:?}");
        }
    }

    #[test]
    fn bode_of_a_first_order_lag_matches_its_closed_form() {
        let h = TransferFunction {
            numerator: Poly::constant(1.0),
            denominator: Poly::linear(0.1, 1.0),
        };
        for (w, (db, deg)) in [1.0f64, 10.0, 100.0]
            .iter()
            .zip(bode(&h, &[1.0, 10.0, 100.0]))
        {
            let exact_db = -10.0 * (1.0 + (0.1 * w) * (0.1 * w)).log10();
            assert!((db - exact_db).abs() < 1e-12);
            assert!((deg + (0.1 * w).atan().to_degrees()).abs() < 1e-12);
        }
    }

    #[test]
    fn the_unwrapped_phase_of_a_fourth_order_lag_passes_minus_180() {
        let p = Poly::quadratic(1.0, 0.2, 1.0).mul(&Poly::quadratic(1.0, 0.2, 1.0));
        let h = TransferFunction {
            numerator: Poly::constant(1.0),
            denominator: p,
        };
        let b = bode(&h, &log_grid(0.01, 100.0, 400));
        assert!((b.last().unwrap().1 + 360.0).abs() < 1.0, "{:?}", b.last());
    }
}
