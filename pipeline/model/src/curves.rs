//! Normalized muscle and tendon curves of Thelen (2003), the closed forms used by OpenSim's
//! `Thelen2003Muscle` (the model of `gait2392.osim`).
//!
//! Reference: D. G. Thelen, "Adjustment of muscle mechanics model parameters to simulate dynamic
//! contractions in older adults", J. Biomech. Eng. 125(1):70–77, 2003 (Eq. 2–6 there).
//! The smooth closed forms are preferred over CEINMS's piecewise-linear tables because the
//! calibration stage differentiates through them.

use serde::{Deserialize, Serialize};

use crate::Scalar;

/// Shape constants of the Thelen (2003) curves; the defaults are that paper's values for young adults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurveShapes {
    /// Width γ of the Gaussian active force–length curve `exp(−(l̃ − 1)² / γ)`.
    pub active_force_length_width: f64,
    /// Exponential shape factor k_PE of the passive force–length curve.
    pub passive_shape_factor: f64,
    /// Passive fiber strain ε₀ᴹ at one maximum isometric force.
    pub passive_strain_at_max_force: f64,
    /// Hill's force–velocity shape factor A_f.
    pub force_velocity_shape_factor: f64,
    /// Maximum normalized eccentric force F_len (the lengthening asymptote of f(v)).
    pub max_eccentric_force: f64,
    /// Maximum contraction velocity in optimal fiber lengths per second.
    pub max_contraction_velocity_per_s: f64,
    /// Tendon strain at one maximum isometric force, ε₀ᵀ.
    pub tendon_strain_at_max_force: f64,
}

impl Default for CurveShapes {
    fn default() -> Self {
        Self {
            active_force_length_width: 0.45,
            passive_shape_factor: 4.0,
            passive_strain_at_max_force: 0.6,
            force_velocity_shape_factor: 0.25,
            max_eccentric_force: 1.4,
            max_contraction_velocity_per_s: 10.0,
            tendon_strain_at_max_force: 0.04,
        }
    }
}

impl CurveShapes {
    /// Active force–length f(l), Thelen 2003 Eq. 5: unity at the optimal length.
    ///
    /// Generic over [`Scalar`] so that calibration can differentiate it with dual numbers; with
    /// `f64` it is the plain formula.
    pub fn active_force_length<T: Scalar>(&self, normalized_fiber_length: T) -> T {
        let d = normalized_fiber_length - 1.0;
        (-d * d / self.active_force_length_width).exp()
    }

    /// Passive force–length f_p(l), Thelen 2003 Eq. 4, taken as zero below the optimal length
    /// (as OpenSim does; the raw formula turns slightly negative there, which is unphysical).
    pub fn passive_force_length<T: Scalar>(&self, normalized_fiber_length: T) -> T {
        if normalized_fiber_length <= 1.0 {
            return T::from(0.0);
        }
        let k = self.passive_shape_factor;
        ((normalized_fiber_length - 1.0) * k / self.passive_strain_at_max_force).exp_m1()
            / k.exp_m1()
    }

    /// Force–velocity multiplier f(v) for a normalized fiber velocity `ṽ = v / (v_max · l_o)`
    /// (negative when shortening) at activation `a`.
    ///
    /// Thelen 2003 Eq. 6 gives velocity as a function of force; solving it for force in closed
    /// form gives, with `c = 0.25 + 0.75·a` (the activation-dependent maximum velocity),
    /// shortening: `f = (c + ṽ) / (c − ṽ/A_f)`, zero past `ṽ = −c`;
    /// lengthening: `f = (c + k·F_len) / (c + k)` with `k = ṽ·(2 + 2/A_f)/(F_len − 1)`.
    /// Both branches are 1 at ṽ = 0 and continuous.
    pub fn force_velocity<T: Scalar>(&self, normalized_fiber_velocity: T, activation: T) -> T {
        let v = normalized_fiber_velocity;
        let bounded_activation = if activation < 0.0 {
            T::from(0.0)
        } else if activation > 1.0 {
            T::from(1.0)
        } else {
            activation
        };
        let c = bounded_activation * 0.75 + 0.25;
        let af = self.force_velocity_shape_factor;
        if v <= 0.0 {
            if v <= -c {
                return T::from(0.0);
            }
            (c + v) / (c - v / af)
        } else {
            let f_len = self.max_eccentric_force;
            let k = v * (2.0 + 2.0 / af) / (f_len - 1.0);
            (c + k * f_len) / (c + k)
        }
    }

    /// Normalized tendon force f_T(ε) for tendon strain ε, Thelen 2003 Eq. 3: an exponential
    /// toe region up to ε_toe = 0.609·ε₀ᵀ, linear above; zero for a slack tendon.
    pub fn tendon_force(&self, tendon_strain: f64) -> f64 {
        const TOE_FORCE: f64 = 0.33;
        const TOE_SHAPE: f64 = 3.0;
        if tendon_strain <= 0.0 {
            return 0.0;
        }
        let strain_at_max = self.tendon_strain_at_max_force;
        let toe_strain = 0.609 * strain_at_max;
        if tendon_strain <= toe_strain {
            TOE_FORCE / TOE_SHAPE.exp_m1() * (TOE_SHAPE * tendon_strain / toe_strain).exp_m1()
        } else {
            let linear_stiffness = 1.712 / strain_at_max;
            linear_stiffness * (tendon_strain - toe_strain) + TOE_FORCE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn active_force_length_peaks_at_optimal_length() {
        let curves = CurveShapes::default();
        assert_eq!(curves.active_force_length(1.0), 1.0);
        for k in 1..200 {
            let d = k as f64 * 0.005;
            assert!(curves.active_force_length(1.0 + d) < 1.0);
            assert!(curves.active_force_length(1.0 - d) < 1.0);
        }
        // A maximum: the central derivative vanishes there.
        let h = 1e-6;
        let slope =
            (curves.active_force_length(1.0 + h) - curves.active_force_length(1.0 - h)) / (2.0 * h);
        assert!(slope.abs() < 1e-9);
    }

    #[test]
    fn passive_force_is_one_at_its_reference_strain() {
        let curves = CurveShapes::default();
        assert_eq!(curves.passive_force_length(0.8), 0.0);
        assert!((curves.passive_force_length(1.6) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn force_velocity_is_continuous_and_bounded() {
        let curves = CurveShapes::default();
        for &a in &[0.0, 0.5, 1.0] {
            assert!((curves.force_velocity(0.0, a) - 1.0).abs() < 1e-15);
            assert!((curves.force_velocity(1e-9, a) - 1.0).abs() < 1e-7);
            assert!((curves.force_velocity(-1e-9, a) - 1.0).abs() < 1e-7);
            assert_eq!(curves.force_velocity(-2.0, a), 0.0);
            assert!(curves.force_velocity(100.0, a) < curves.max_eccentric_force);
            assert!(curves.force_velocity(0.3, a) > 1.0);
            assert!(curves.force_velocity(-0.1, a) < 1.0);
        }
    }

    #[test]
    fn tendon_force_is_one_at_reference_strain_and_continuous_at_toe() {
        let curves = CurveShapes::default();
        assert!((curves.tendon_force(0.04) - 1.0).abs() < 2e-3);
        let toe = 0.609 * 0.04;
        assert!((curves.tendon_force(toe - 1e-12) - curves.tendon_force(toe + 1e-12)).abs() < 1e-9);
        assert_eq!(curves.tendon_force(-0.01), 0.0);
    }
}
