//! Agreement metrics between model and measured torque on one trial.
//!
//! # NRMSE (paper 000 Eq. 14)
//! The paper prints `NRMSE = √(Σ (τ_model − τ_measured)²) / (τ_max − τ_min)` without `1/n` under
//! the root. As printed, the value grows with √n: for a 10 s trial at 1 kHz it is ~100× the
//! root-mean form, so the published 12.4 % average is only attainable with the mean, i.e.
//! `NRMSE = RMSE / (τ_measured,max − τ_measured,min)`. That is the form of [`Metrics::nrmse`];
//! the literal form is kept as [`Metrics::nrmse_as_printed`] so that nobody has to take this on
//! trust. `τ_measured = τ_g + τ_e` (the text under Eq. 14), i.e. τ̂_h of Eq. 13.

use serde::Serialize;

/// How well a predicted torque follows the measured one on one trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// Samples compared (those where both torques are finite).
    pub samples: usize,
    /// Root-mean-square error [N·m].
    pub rmse_nm: f64,
    /// max − min of the measured torque.
    pub range_nm: f64,
    /// RMSE / range (the root-mean reading of Eq. 14).
    pub nrmse: f64,
    /// √(Σ e²) / range, Eq. 14 exactly as printed.
    pub nrmse_as_printed: f64,
    /// 1 − SS_res / SS_tot about the measured mean.
    pub r_squared: f64,
    /// Largest absolute error [N·m].
    pub peak_abs_error_nm: f64,
    /// Pearson correlation at zero lag.
    pub correlation: f64,
    /// The lag (s) of the model behind the measurement that maximizes the correlation, within
    /// ±max lag; positive: the model responds later.
    pub best_lag_s: f64,
    /// The correlation at that lag.
    pub best_lag_correlation: f64,
}

/// Pearson correlation of `a[i]` with `b[i + lag]` over the overlap.
fn lagged_correlation(a: &[f64], b: &[f64], lag: isize) -> f64 {
    let n = a.len() as isize;
    let (start, end) = (0.max(-lag), n.min(n - lag));
    if end - start < 3 {
        return f64::NAN;
    }
    let pairs = (start..end).map(|i| (a[i as usize], b[(i + lag) as usize]));
    let count = (end - start) as f64;
    let (mut sa, mut sb) = (0.0, 0.0);
    for (x, y) in pairs.clone() {
        sa += x;
        sb += y;
    }
    let (ma, mb) = (sa / count, sb / count);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        return f64::NAN;
    }
    sab / (saa * sbb).sqrt()
}

/// The metrics of `model` against `measured` (same clock, `rate_hz`), searching lags up to
/// `max_lag_s` for the correlation. Samples where either is not finite are skipped for the
/// error metrics; the lag search uses the finite prefix-aligned pairs only.
pub fn metrics(measured: &[f64], model: &[f64], rate_hz: f64, max_lag_s: f64) -> Metrics {
    let pairs = emgpipe_io::columns::finite_pairs(measured, model);
    let n = pairs.len();
    let nan = f64::NAN;
    if n == 0 {
        return Metrics {
            samples: 0,
            rmse_nm: nan,
            range_nm: nan,
            nrmse: nan,
            nrmse_as_printed: nan,
            r_squared: nan,
            peak_abs_error_nm: nan,
            correlation: nan,
            best_lag_s: nan,
            best_lag_correlation: nan,
        };
    }
    let squares: f64 = pairs.iter().map(|(a, b)| (b - a) * (b - a)).sum();
    let (min, max) = pairs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, _)| {
            (lo.min(*a), hi.max(*a))
        });
    let range = max - min;
    let mean = pairs.iter().map(|(a, _)| a).sum::<f64>() / n as f64;
    let total: f64 = pairs.iter().map(|(a, _)| (a - mean) * (a - mean)).sum();
    let rmse = (squares / n as f64).sqrt();
    let a: Vec<f64> = pairs.iter().map(|p| p.0).collect();
    let b: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let max_lag = (max_lag_s * rate_hz).round() as isize;
    let (best_lag, best) = (-max_lag..=max_lag)
        .map(|lag| (lag, lagged_correlation(&a, &b, lag)))
        .filter(|(_, r)| r.is_finite())
        .fold((0, f64::NAN), |best, cur| {
            if best.1.is_nan() || cur.1 > best.1 {
                cur
            } else {
                best
            }
        });
    Metrics {
        samples: n,
        rmse_nm: rmse,
        range_nm: range,
        nrmse: rmse / range,
        nrmse_as_printed: squares.sqrt() / range,
        r_squared: 1.0 - squares / total,
        peak_abs_error_nm: pairs.iter().map(|(a, b)| (b - a).abs()).fold(0.0, f64::max),
        correlation: lagged_correlation(&a, &b, 0),
        best_lag_s: best_lag as f64 / rate_hz,
        best_lag_correlation: best,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_case() {
        // measured 0, 1, 2, 3; model 0.5, 1, 2, 2: errors 0.5, 0, 0, −1.
        let m = metrics(&[0.0, 1.0, 2.0, 3.0], &[0.5, 1.0, 2.0, 2.0], 1.0, 0.0);
        assert_eq!(m.samples, 4);
        let rmse = (1.25_f64 / 4.0).sqrt();
        assert!((m.rmse_nm - rmse).abs() < 1e-15);
        assert_eq!(m.range_nm, 3.0);
        assert!((m.nrmse - rmse / 3.0).abs() < 1e-15);
        assert!((m.nrmse_as_printed - 1.25_f64.sqrt() / 3.0).abs() < 1e-15);
        // SS_tot about 1.5: 2.25 + 0.25 + 0.25 + 2.25 = 5.
        assert!((m.r_squared - (1.0 - 1.25 / 5.0)).abs() < 1e-15);
        assert_eq!(m.peak_abs_error_nm, 1.0);
        // corr of (0,1,2,3) and (0.5,1,2,2): cov = Σ(a−1.5)(b−1.375) = 3.75/… computed by hand:
        // b − 1.375 = (−0.875, −0.375, 0.625, 0.625); a − 1.5 = (−1.5, −0.5, 0.5, 1.5)
        // Σ = 1.3125 + 0.1875 + 0.3125 + 0.9375 = 2.75; Σa² = 5; Σb² = 0.765625+0.140625+0.390625·2 = 1.6875
        let r = 2.75 / (5.0_f64 * 1.6875).sqrt();
        assert!((m.correlation - r).abs() < 1e-15);
    }

    #[test]
    fn a_delayed_copy_is_found_at_its_lag() {
        let rate = 1000.0;
        let measured: Vec<f64> = (0..3000).map(|i| (i as f64 / rate * 3.0).sin()).collect();
        // The model responds 40 ms later.
        let model: Vec<f64> = (0..3000)
            .map(|i| ((i as f64 - 40.0) / rate * 3.0).sin())
            .collect();
        let m = metrics(&measured, &model, rate, 0.2);
        assert!((m.best_lag_s - 0.040).abs() < 1e-12, "{}", m.best_lag_s);
        assert!(m.best_lag_correlation > 0.999_999);
        assert!(m.correlation < m.best_lag_correlation);
    }

    #[test]
    fn perfect_model_scores_zero_error_and_unit_r_squared() {
        let x: Vec<f64> = (0..100).map(|i| (i as f64 * 0.1).cos()).collect();
        let m = metrics(&x, &x, 100.0, 0.1);
        assert_eq!(m.rmse_nm, 0.0);
        assert_eq!(m.nrmse, 0.0);
        assert_eq!(m.r_squared, 1.0);
        assert_eq!(m.best_lag_s, 0.0);
    }

    #[test]
    fn non_finite_samples_are_skipped_not_propagated() {
        let m = metrics(
            &[0.0, f64::NAN, 2.0, 4.0],
            &[0.0, 1.0, f64::INFINITY, 4.0],
            1.0,
            0.0,
        );
        assert_eq!(m.samples, 2);
        assert_eq!(m.rmse_nm, 0.0);
        let empty = metrics(&[], &[], 1.0, 0.0);
        assert_eq!(empty.samples, 0);
        assert!(empty.nrmse.is_nan());
    }
}
