//! Activation dynamics, paper 000 Eq. 1.

use crate::Scalar;

/// Below this |A| the closed form of Eq. 1 is numerically 0/0; its limit as A → 0 is `a = u`.
const LINEAR_LIMIT: f64 = 1e-9;

/// Muscle activation from processed EMG, paper 000 Eq. 1:
/// `a = (exp(A·u) − 1) / (exp(A) − 1)` with the non-linear shape factor `−3 < A < 0`.
///
/// `expm1` keeps full precision for small `A·u` where `exp(A·u) − 1` would cancel.
/// The input is not clamped: values outside [0, 1] are the conditioning stage's responsibility.
///
/// Generic over [`Scalar`] in the shape factor, which calibration differentiates.
pub fn activation_from_excitation<T: Scalar>(excitation: f64, shape_factor: T) -> T {
    if shape_factor.re().abs() < LINEAR_LIMIT {
        return T::from(excitation);
    }
    (shape_factor * excitation).exp_m1() / shape_factor.exp_m1()
}

/// The inverse of Eq. 1: the processed EMG `u` that yields activation `a`.
/// Used by the synthetic generator to turn activations found by static optimization into EMG.
pub fn excitation_from_activation(activation: f64, shape_factor: f64) -> f64 {
    if shape_factor.abs() < LINEAR_LIMIT {
        return activation;
    }
    (activation * shape_factor.exp_m1()).ln_1p() / shape_factor
}

/// ∂a/∂u of Eq. 1.
pub fn activation_slope(excitation: f64, shape_factor: f64) -> f64 {
    if shape_factor.abs() < LINEAR_LIMIT {
        return 1.0;
    }
    shape_factor * (shape_factor * excitation).exp() / shape_factor.exp_m1()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_zero_and_one_for_every_shape() {
        for &a in &[-2.999, -2.0, -1.5, -0.5, -1e-3, -1e-12] {
            assert!(activation_from_excitation(0.0, a).abs() < 1e-15, "A = {a}");
            assert!(
                (activation_from_excitation(1.0, a) - 1.0).abs() < 1e-12,
                "A = {a}"
            );
        }
    }

    #[test]
    fn monotone_increasing_and_below_identity_for_negative_shape() {
        for &shape in &[-2.9, -1.5, -0.3] {
            let mut previous = -1.0;
            for k in 0..=1000 {
                let u = k as f64 / 1000.0;
                let a = activation_from_excitation(u, shape);
                assert!(a > previous, "not increasing at u = {u}, A = {shape}");
                // A < 0 makes the curve concave: activation never falls below the excitation.
                assert!(a >= u - 1e-15, "a = {a} < u = {u} for A = {shape}");
                assert!(activation_slope(u, shape) > 0.0);
                previous = a;
            }
        }
    }

    #[test]
    fn more_negative_shape_means_more_curvature() {
        let u = 0.3;
        assert!(activation_from_excitation(u, -2.5) > activation_from_excitation(u, -1.0));
    }

    #[test]
    fn inverse_round_trips() {
        for &shape in &[-2.5, -1.0, -1e-12] {
            for k in 0..=20 {
                let u = k as f64 / 20.0;
                let a = activation_from_excitation(u, shape);
                assert!((excitation_from_activation(a, shape) - u).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn slope_matches_central_difference() {
        let (u, shape, h) = (0.4, -1.7, 1e-6);
        let fd = (activation_from_excitation(u + h, shape)
            - activation_from_excitation(u - h, shape))
            / (2.0 * h);
        assert!((activation_slope(u, shape) - fd).abs() < 1e-8);
    }
}
