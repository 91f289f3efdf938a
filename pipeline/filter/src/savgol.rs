//! Savitzky–Golay smoothing and differentiation, as `scipy.signal.savgol_filter(x,
//! window_length, polyorder, deriv, delta, mode='interp')`: inside, the least-squares polynomial
//! of `polyorder` over each centred window, evaluated (or differentiated) at its centre; within
//! half a window of either end, the polynomial fitted to the first (last) `window_length` samples,
//! evaluated at each edge sample.
//!
//! Written by hand (Savitzky & Golay 1964, Anal. Chem. 36:1627): no Rust crate implements the
//! `interp` edges. The fit uses the pseudo-inverse of the centred Vandermonde matrix by SVD, so
//! windows of a few hundred samples stay well conditioned.

use nalgebra::DMatrix;

use super::FilterError;

/// A designed filter: weights for every evaluation position of one window.
#[derive(Debug, Clone)]
pub struct SavitzkyGolay {
    window: usize,
    /// `weights[p]`: weights over the window for the estimate at window position p.
    weights: Vec<Vec<f64>>,
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

impl SavitzkyGolay {
    /// `window` odd and greater than `polyorder`; `deriv` ≤ `polyorder`; `delta` the sample
    /// spacing (the derivative is per unit of `delta`).
    pub fn new(
        window: usize,
        polyorder: usize,
        deriv: usize,
        delta: f64,
    ) -> Result<Self, FilterError> {
        if window.is_multiple_of(2) || window <= polyorder {
            return Err(FilterError::Design(format!(
                "Savitzky–Golay window {window} must be odd and longer than the polynomial order {polyorder}"
            )));
        }
        if deriv > polyorder {
            return Err(FilterError::Design(format!(
                "derivative {deriv} of a polynomial of order {polyorder} is zero"
            )));
        }
        if !(delta.is_finite() && delta > 0.0) {
            return Err(FilterError::Design(format!(
                "sample spacing {delta} must be positive"
            )));
        }
        // Positions scaled to [−1, 1]: with raw offsets (±50 for a 101-sample window) the columns
        // of u⁵ and 1 differ by 10⁸ and the fit loses eight digits at the edges.
        let half = ((window / 2) as f64).max(1.0);
        let vandermonde = DMatrix::from_fn(window, polyorder + 1, |i, j| {
            ((i as f64 - (window / 2) as f64) / half).powi(j as i32)
        });
        let pinv = vandermonde
            .svd(true, true)
            .pseudo_inverse(1e-12)
            .map_err(|e| FilterError::Design(e.to_string()))?;
        // d/du = (1/half)·d/dt per derivative, and per unit of delta.
        let scale = (delta * half).powi(deriv as i32);
        let weights = (0..window)
            .map(|p| {
                let u = (p as f64 - (window / 2) as f64) / half;
                // d-th derivative of [1, u, u², …] at u.
                let basis: Vec<f64> = (0..=polyorder)
                    .map(|j| {
                        if j < deriv {
                            0.0
                        } else {
                            factorial(j) / factorial(j - deriv) * u.powi((j - deriv) as i32)
                        }
                    })
                    .collect();
                (0..window)
                    .map(|i| {
                        (0..=polyorder)
                            .map(|j| basis[j] * pinv[(j, i)])
                            .sum::<f64>()
                            / scale
                    })
                    .collect()
            })
            .collect();
        Ok(Self { window, weights })
    }

    /// Filters `x` (at least one window long).
    pub fn apply(&self, x: &[f64]) -> Result<Vec<f64>, FilterError> {
        let (n, w) = (x.len(), self.window);
        if n < w {
            return Err(FilterError::ShorterThanWindow { len: n, window: w });
        }
        let half = w / 2;
        let dot = |weights: &[f64], start: usize| -> f64 {
            weights
                .iter()
                .zip(&x[start..start + w])
                .map(|(a, b)| a * b)
                .sum()
        };
        let mut y = Vec::with_capacity(n);
        for k in 0..half {
            y.push(dot(&self.weights[k], 0));
        }
        let centre = &self.weights[half];
        for k in half..n - half {
            y.push(dot(centre, k - half));
        }
        for k in n - half..n {
            y.push(dot(&self.weights[k - (n - w)], n - w));
        }
        Ok(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cubic_is_differentiated_exactly_everywhere() {
        let dt = 0.01;
        let f = |t: f64| 2.0 - t + 3.0 * t * t - 0.5 * t.powi(3);
        let x: Vec<f64> = (0..60).map(|k| f(k as f64 * dt)).collect();
        let v = SavitzkyGolay::new(11, 3, 1, dt).unwrap().apply(&x).unwrap();
        let a = SavitzkyGolay::new(11, 3, 2, dt).unwrap().apply(&x).unwrap();
        for k in 0..60 {
            let t = k as f64 * dt;
            assert!(
                (v[k] - (-1.0 + 6.0 * t - 1.5 * t * t)).abs() < 1e-9,
                "v[{k}] = {}",
                v[k]
            );
            assert!((a[k] - (6.0 - 3.0 * t)).abs() < 1e-7, "a[{k}]");
        }
    }

    #[test]
    fn bad_designs_and_short_signals_are_errors() {
        assert!(SavitzkyGolay::new(10, 3, 0, 1.0).is_err());
        assert!(SavitzkyGolay::new(5, 5, 0, 1.0).is_err());
        assert!(SavitzkyGolay::new(7, 2, 3, 1.0).is_err());
        assert!(SavitzkyGolay::new(7, 2, 1, 0.0).is_err());
        let f = SavitzkyGolay::new(7, 2, 0, 1.0).unwrap();
        assert_eq!(
            f.apply(&[1.0; 6]).unwrap_err(),
            FilterError::ShorterThanWindow { len: 6, window: 7 }
        );
    }
}
