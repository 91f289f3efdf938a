//! The trust-region subproblem `min gᵀp + ½·pᵀBp subject to ‖p‖ ≤ Δ` for a symmetric positive
//! semi-definite `B`, solved through the eigendecomposition of `B`.
//!
//! With `B = V·Λ·Vᵀ` and `c = Vᵀg`, the solution is `p(λ) = −V·(Λ + λI)⁻¹·c` with `λ = 0` when
//! that step is inside the region, and otherwise the `λ > 0` at which `‖p(λ)‖ = Δ` (Moré &
//! Sorensen 1983, "Computing a trust region step", SIAM J. Sci. Stat. Comput. 4:553–572). The
//! root is found by Newton's method on the secular equation `1/Δ − 1/‖p(λ)‖ = 0`, which is
//! nearly linear in λ, safeguarded by bisection. `n` is the number of free parameters (≤ 42
//! here), so the decomposition costs nothing next to one pass over the data; scipy's 'trf'
//! takes the SVD of the m×n Jacobian instead, which is where its time goes.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// `B`'s decomposition, computed once per outer iteration and reused by every inner step.
pub struct Decomposed {
    eigenvalues: DVector<f64>,
    eigenvectors: DMatrix<f64>,
    /// Eigenvalues at or below this count as zero (the rank-deficient directions).
    zero_threshold: f64,
}

impl Decomposed {
    /// The eigendecomposition of the symmetric `b`.
    pub fn new(b: &DMatrix<f64>) -> Self {
        let eigen = SymmetricEigen::new(b.clone());
        let largest = eigen
            .eigenvalues
            .iter()
            .fold(0.0_f64, |m, &l| m.max(l.abs()));
        let zero_threshold = largest * 1e-10;
        Self {
            eigenvalues: eigen.eigenvalues,
            eigenvectors: eigen.eigenvectors,
            zero_threshold,
        }
    }

    /// The step and the multiplier λ it was taken with.
    pub fn step(&self, gradient: &DVector<f64>, radius: f64) -> (DVector<f64>, f64) {
        let c = self.eigenvectors.tr_mul(gradient);
        let c_scale = c.amax();
        let n = c.len();
        // λ = 0 is admissible when the model is bounded below: no zero eigenvalue carries a
        // gradient component. Then the minimum-norm minimizer is the pseudo-inverse step.
        let bounded = (0..n).all(|i| {
            self.eigenvalues[i] > self.zero_threshold || c[i].abs() <= f64::EPSILON.sqrt() * c_scale
        });
        let coefficients = |lambda: f64| {
            DVector::from_iterator(
                n,
                (0..n).map(|i| {
                    let denominator = self.eigenvalues[i].max(0.0) + lambda;
                    if denominator > self.zero_threshold {
                        -c[i] / denominator
                    } else {
                        0.0
                    }
                }),
            )
        };
        if bounded {
            let y = coefficients(0.0);
            if y.norm() <= radius {
                return (&self.eigenvectors * y, 0.0);
            }
        }
        // ‖p(λ)‖ ≤ ‖c‖/λ, so this λ is on the inside.
        let mut high = c.norm() / radius;
        let mut low = 0.0;
        let mut lambda = high * 1e-3;
        for _ in 0..100 {
            let y = coefficients(lambda);
            let norm = y.norm();
            if (norm - radius).abs() <= 1e-3 * radius {
                break;
            }
            if norm > radius {
                low = lambda;
            } else {
                high = lambda;
            }
            // d‖p‖/dλ = −Σ c_i²/(λ_i + λ)³ / ‖p‖.
            let derivative: f64 = (0..n)
                .map(|i| {
                    let d = self.eigenvalues[i].max(0.0) + lambda;
                    -c[i] * c[i] / (d * d * d)
                })
                .sum::<f64>()
                / norm;
            // Newton on φ(λ) = 1/Δ − 1/‖p‖: φ' = (d‖p‖/dλ)/‖p‖².
            let phi = 1.0 / radius - 1.0 / norm;
            let phi_slope = derivative / (norm * norm);
            let newton = lambda - phi / phi_slope;
            lambda = if newton.is_finite() && newton > low && newton < high {
                newton
            } else {
                0.5 * (low + high)
            };
            if high - low <= f64::EPSILON * high {
                break;
            }
        }
        (&self.eigenvectors * coefficients(lambda), lambda)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quadratic(b: &DMatrix<f64>, g: &DVector<f64>, p: &DVector<f64>) -> f64 {
        g.dot(p) + 0.5 * p.dot(&(b * p))
    }

    #[test]
    fn interior_newton_step_when_it_fits() {
        let b = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 3.0]);
        let g = DVector::from_column_slice(&[1.0, -2.0]);
        let (p, lambda) = Decomposed::new(&b).step(&g, 10.0);
        let newton = b.clone().lu().solve(&(-&g)).unwrap();
        assert_eq!(lambda, 0.0);
        assert!((p - newton).norm() < 1e-14);
    }

    #[test]
    fn boundary_step_has_the_radius_and_beats_sampled_points() {
        let b = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.0, 0.5, 1.0, 0.2, 0.0, 0.2, 0.1]);
        let g = DVector::from_column_slice(&[3.0, -1.0, 2.0]);
        let radius = 0.5;
        let (p, lambda) = Decomposed::new(&b).step(&g, radius);
        assert!(lambda > 0.0);
        assert!((p.norm() - radius).abs() <= 1e-3 * radius);
        let best = quadratic(&b, &g, &p);
        // No point of the sphere does better (up to the 0.1 % radius tolerance of the root).
        for k in 0..2000 {
            let (t, s) = (k as f64 * 0.7, k as f64 * 1.3);
            let d = DVector::from_column_slice(&[t.sin() * s.cos(), t.sin() * s.sin(), t.cos()]);
            let q = quadratic(&b, &g, &(d * radius));
            assert!(q >= best - 1e-3 * best.abs(), "{q} < {best}");
        }
    }

    #[test]
    fn singular_matrix_with_gradient_in_its_range_takes_the_pseudo_inverse_step() {
        // B has a zero eigenvalue along (0, 1); g has no component there.
        let b = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.0]);
        let g = DVector::from_column_slice(&[1.0, 0.0]);
        let (p, lambda) = Decomposed::new(&b).step(&g, 5.0);
        assert_eq!(lambda, 0.0);
        assert!((p[0] + 0.5).abs() < 1e-15 && p[1].abs() < 1e-15);
    }

    #[test]
    fn singular_matrix_with_gradient_in_its_null_space_goes_to_the_boundary() {
        let b = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.0]);
        let g = DVector::from_column_slice(&[1.0, 1.0]);
        let (p, lambda) = Decomposed::new(&b).step(&g, 0.3);
        assert!(lambda > 0.0);
        assert!((p.norm() - 0.3).abs() <= 1e-3 * 0.3);
        assert!(p[1] < 0.0);
    }
}
