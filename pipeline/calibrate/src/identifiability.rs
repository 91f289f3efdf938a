//! What the calibration data can and cannot pin down: Gauss–Newton standard errors,
//! parameter correlations, and the directions `JᵀJ` does not see.
//!
//! At the solution the covariance of the normalized parameters is approximated by
//! `C = s²·(JᵀJ)⁺` with `s² = Σ w·r² / (m − n)` (Seber & Wild 2003, *Nonlinear Regression*,
//! §2.1). Two honest corrections are applied:
//! - **Serial correlation.** Neighbouring residuals of an envelope-driven model are strongly
//!   correlated, so m overstates the independent information. Standard errors are inflated by
//!   `√((1 + ρ)/(1 − ρ))`, with ρ the lag-1 autocorrelation of the residuals pooled within
//!   trials (the AR(1) variance factor; an approximation, stated as such in the outputs).
//! - **Rank deficiency.** Eigen-directions of `JᵀJ` below `n·ε·λ_max` (the numerical rank of
//!   an f64 matrix) are not inverted; a parameter that loads on them by more than 1 % is
//!   reported as not identifiable at all (infinite standard error). Directions just above the
//!   threshold are inverted and show up as very large standard errors instead.
//!
//! Standard errors describe the local curvature of the cost; a parameter on its bound has a
//! one-sided uncertainty that they do not capture (the table marks `at_bound`).

use nalgebra::{DMatrix, SymmetricEigen};

/// Uncertainty of the free parameters, in the order of `ParameterLayout::free`.
#[derive(Debug, Clone, PartialEq)]
pub struct Uncertainty {
    /// Standard errors of the normalized parameters (multiply by |nominal| for physical units);
    /// infinite for parameters in the unidentifiable subspace.
    pub normalized_standard_error: Vec<f64>,
    /// Correlations of the free parameters' estimates.
    pub correlation: DMatrix<f64>,
    /// `Σ w·r² / (m − n)`.
    pub residual_variance: f64,
    /// Lag-1 autocorrelation of the residuals.
    pub lag1_autocorrelation: f64,
    /// The factor applied to the standard errors for serial correlation.
    pub serial_inflation: f64,
    /// Eigen-directions of `JᵀJ` above the numerical-rank threshold `n·ε·λ_max`.
    pub rank: usize,
    /// `λ_max / λ_min` of `JᵀJ` (normalized parameters), infinite when rank-deficient.
    pub condition_number: f64,
    /// Share of each parameter in the unidentifiable subspace (0 when full rank).
    pub null_space_loading: Vec<f64>,
}

/// Lag-1 autocorrelation of residuals, pooled over trials (pairs never straddle two trials).
pub fn lag1_autocorrelation(residuals: &[f64], trial: &[u32]) -> f64 {
    let n = residuals.len();
    if n < 3 {
        return 0.0;
    }
    let mean = residuals.iter().sum::<f64>() / n as f64;
    let variance: f64 = residuals.iter().map(|r| (r - mean) * (r - mean)).sum();
    if variance == 0.0 {
        return 0.0;
    }
    let covariance: f64 = (1..n)
        .filter(|&i| trial[i] == trial[i - 1])
        .map(|i| (residuals[i] - mean) * (residuals[i - 1] - mean))
        .sum();
    (covariance / variance).clamp(-0.999, 0.999)
}

/// The uncertainty at a solution with normal matrix `gram`, weighted sum of squares
/// `2·cost`, `m` residuals and lag-1 residual autocorrelation `rho`.
pub fn gauss_newton_uncertainty(gram: &DMatrix<f64>, cost: f64, m: usize, rho: f64) -> Uncertainty {
    let n = gram.nrows();
    let degrees_of_freedom = m.saturating_sub(n).max(1);
    let residual_variance = 2.0 * cost / degrees_of_freedom as f64;
    let serial_inflation = if rho > 0.0 {
        ((1.0 + rho) / (1.0 - rho)).sqrt()
    } else {
        1.0
    };
    let eigen = SymmetricEigen::new(gram.clone());
    let largest = eigen.eigenvalues.iter().fold(0.0_f64, |a, &b| a.max(b));
    let threshold = n as f64 * f64::EPSILON * largest;
    let mut pseudo_inverse = DMatrix::zeros(n, n);
    let mut null_space_loading = vec![0.0; n];
    let mut rank = 0;
    let mut smallest = f64::INFINITY;
    for k in 0..n {
        let lambda = eigen.eigenvalues[k];
        let vector = eigen.eigenvectors.column(k);
        if lambda > threshold {
            rank += 1;
            smallest = smallest.min(lambda);
            pseudo_inverse += vector * vector.transpose() / lambda;
        } else {
            for i in 0..n {
                null_space_loading[i] += vector[i] * vector[i];
            }
        }
    }
    let covariance = pseudo_inverse * residual_variance * serial_inflation * serial_inflation;
    let normalized_standard_error: Vec<f64> = (0..n)
        .map(|i| {
            if null_space_loading[i] > 0.01 {
                f64::INFINITY
            } else {
                covariance[(i, i)].max(0.0).sqrt()
            }
        })
        .collect();
    let correlation = DMatrix::from_fn(n, n, |i, j| {
        let d = (covariance[(i, i)] * covariance[(j, j)]).sqrt();
        if i == j {
            1.0
        } else if d > 0.0 {
            (covariance[(i, j)] / d).clamp(-1.0, 1.0)
        } else {
            f64::NAN
        }
    });
    Uncertainty {
        normalized_standard_error,
        correlation,
        residual_variance,
        lag1_autocorrelation: rho,
        serial_inflation,
        rank,
        condition_number: if rank == n && smallest > 0.0 {
            largest / smallest
        } else {
            f64::INFINITY
        },
        null_space_loading,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn linear_regression_standard_errors_match_the_closed_form() {
        // y = a + b·t + noise; SE(b) = s / √Σ(t − t̄)², SE(a) = s·√(1/m + t̄²/Σ(t − t̄)²).
        let m = 50;
        let t: Vec<f64> = (0..m).map(|i| i as f64 * 0.1).collect();
        let noise: Vec<f64> = (0..m)
            .map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.5)
            .collect();
        let j = DMatrix::from_fn(m, 2, |i, c| if c == 0 { 1.0 } else { t[i] });
        let y = DVector::from_iterator(m, (0..m).map(|i| 1.0 + 2.0 * t[i] + noise[i]));
        let beta = (j.tr_mul(&j)).lu().solve(&j.tr_mul(&y)).unwrap();
        let r = &j * &beta - &y;
        let u = gauss_newton_uncertainty(&j.tr_mul(&j), 0.5 * r.norm_squared(), m, 0.0);
        let s = (r.norm_squared() / (m - 2) as f64).sqrt();
        let mean = t.iter().sum::<f64>() / m as f64;
        let sxx: f64 = t.iter().map(|v| (v - mean) * (v - mean)).sum();
        assert!((u.normalized_standard_error[1] - s / sxx.sqrt()).abs() < 1e-12);
        let se_a = s * (1.0 / m as f64 + mean * mean / sxx).sqrt();
        assert!((u.normalized_standard_error[0] - se_a).abs() < 1e-12);
        // corr(a, b) = −t̄ / √(t̄² + Sxx/m)
        let corr = -mean / (mean * mean + sxx / m as f64).sqrt();
        assert!((u.correlation[(0, 1)] - corr).abs() < 1e-12);
        assert_eq!(u.rank, 2);
    }

    #[test]
    fn duplicated_column_is_reported_unidentifiable() {
        let j = DMatrix::from_fn(20, 3, |i, c| match c {
            0 => 1.0,
            1 => i as f64,
            _ => i as f64,
        });
        let u = gauss_newton_uncertainty(&j.tr_mul(&j), 1.0, 20, 0.0);
        assert_eq!(u.rank, 2);
        assert!(u.condition_number.is_infinite());
        assert!(u.normalized_standard_error[0].is_finite());
        assert!(u.normalized_standard_error[1].is_infinite());
        assert!(u.normalized_standard_error[2].is_infinite());
    }

    #[test]
    fn autocorrelation_of_a_smooth_signal_is_high_and_of_alternation_negative() {
        let smooth: Vec<f64> = (0..200).map(|i| (i as f64 * 0.05).sin()).collect();
        let alternating: Vec<f64> = (0..200)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let one_trial = vec![0; 200];
        assert!(lag1_autocorrelation(&smooth, &one_trial) > 0.9);
        assert!(lag1_autocorrelation(&alternating, &one_trial) < -0.9);
        // Pairs across a trial boundary do not count.
        let two_trials: Vec<u32> = (0..200).map(|i| u32::from(i >= 100)).collect();
        let step: Vec<f64> = (0..200).map(|i| if i < 100 { 1.0 } else { -1.0 }).collect();
        assert!(lag1_autocorrelation(&step, &two_trials) > 0.98);
    }
}
