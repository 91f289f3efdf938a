//! The EMG-driven musculoskeletal knee model of Karavas et al. 2015 (paper 000 §2, Eq. 1–11).
//!
//! Processed EMG `u_i(t)` of six thigh muscles becomes activation (Eq. 1), muscle–tendon force
//! through a Hill-type model (Eq. 2–5, curves of Thelen 2003), moment arms from a quadratic
//! muscle–tendon length (Eq. 6–8), and finally the net knee torque (Eq. 9), the stiffness trend
//! index STI (Eq. 10) and the joint stiffness (Eq. 11).
//!
//! Also shared by the stages downstream: [`observer::HighGainObserver`] (paper 001 Eq. 47, a
//! velocity estimator that conditioning offers for the knee angle and replay runs inside OFAC)
//! and the fixed-step integrator [`integrate::rk4_step`] it and the replay plants use.
//!
//! # Conventions (used by the whole project)
//! - Knee angle θ in **radians**, **flexion positive**, 0 = full extension.
//! - Torques in N·m, **flexion positive**: extensors produce negative torque.
//! - Eq. 6 in **metres** and radians (`l_mt = C0 + C1·θ + C2·θ²`); the paper's percent-of-segment
//!   and degree form converts with [`LengthPolynomial::from_percent_and_degrees`].
//! - Moment arm `r = ∂l_mt/∂θ` (Eq. 7), positive for extensors; a muscle's torque is `−F·r`.
//!
//! # Use
//! ```
//! use emgpipe_model::{ModelOptions, ParameterSet};
//! let model = ParameterSet::gait2392().model(ModelOptions::default());
//! // Hamstrings at 30 % excitation, quadriceps silent, knee at 30° flexion, at rest.
//! let u = [0.0, 0.0, 0.0, 0.3, 0.3, 0.3];
//! let state = model.evaluate(&u, 30f64.to_radians(), 0.0);
//! assert!(state.torque_nm > 0.0); // flexion torque
//! assert!(state.stiffness_trend_index_nm >= state.torque_nm.abs()); // Eq. 10 vs Eq. 9
//! ```

pub mod activation;
pub mod batch;
pub mod curves;
pub mod geometry;
pub mod integrate;
pub mod knee;
pub mod lanes;
pub mod muscle;
pub mod nominal;
pub mod observer;
pub mod params;
pub mod roots;

/// A number type the model's formulas can be evaluated in: `f64`, or a dual number of
/// [`num_dual`] that carries derivatives along (forward-mode automatic differentiation, used by
/// the calibration stage for its Jacobian). With `f64` every generic formula performs the same
/// floating-point operations as a plain `f64` function would.
pub trait Scalar: num_dual::DualNum<f64> + Copy {}
impl<T: num_dual::DualNum<f64> + Copy> Scalar for T {}

pub use activation::{activation_from_excitation, excitation_from_activation};
pub use curves::CurveShapes;
pub use geometry::{
    fit_geometry, GeometryExtension, GeometryFit, GeometryOffset, LengthPolynomial,
    MeasuredGeometry, PolynomialTerm,
};
pub use knee::{joint_stiffness_nm_per_rad, KneeModel, KneeState};
pub use muscle::{
    rigid_tendon_flexion_torque, rigid_tendon_flexion_torque_gradient, GradientConstants,
    ModelOptions, Muscle, MuscleGroup, MuscleParameters, MuscleState, MuscleTendonUnit,
    OperatingPoint, SecondJoint, TendonModel, PARAMETER_NAMES, PARAMETER_SYMBOLS,
};
pub use params::{model_with_parameters, ParameterSet, ParameterSetError};

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> KneeModel {
        ParameterSet::gait2392().model(ModelOptions::default())
    }

    fn only(muscle: Muscle, u: f64) -> [f64; 6] {
        let mut e = [0.0; 6];
        e[muscle.index()] = u;
        e
    }

    #[test]
    fn each_group_has_its_torque_sign() {
        let model = nominal();
        for deg in [5.0_f64, 20.0, 45.0, 70.0] {
            let theta = deg.to_radians();
            let rest = model.evaluate(&[0.0; 6], theta, 0.0).torque_nm;
            for m in Muscle::PAPER {
                let active = model.evaluate(&only(m, 0.5), theta, 0.0).torque_nm - rest;
                match m.group() {
                    MuscleGroup::Flexor => assert!(active > 1.0, "{m:?} at {deg}°: {active}"),
                    MuscleGroup::Extensor => assert!(active < -1.0, "{m:?} at {deg}°: {active}"),
                }
            }
        }
    }

    #[test]
    fn stiffness_trend_index_bounds_the_net_torque() {
        let model = nominal();
        let mut seed = 12345_u64;
        let mut next = || {
            // xorshift: a dependency-free stream of test inputs.
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let u = [next(), next(), next(), next(), next(), next()];
            let theta = next() * 1.8;
            let s = model.evaluate(&u, theta, (next() - 0.5) * 2.0);
            assert!(s.stiffness_trend_index_nm >= s.torque_nm.abs() - 1e-12);
            // Co-contraction raises STI without changing the sum of the group torques.
            assert!((s.torque_nm - (s.flexor_torque_nm + s.extensor_torque_nm)).abs() < 1e-9);
        }
    }

    #[test]
    fn force_length_peaks_where_the_fiber_is_at_optimal_length() {
        // Fully active vastus lateralis, isometric: force/cos ψ as a function of knee angle peaks
        // where l_m / l_o(a = 1) = 1 (passive force is zero below and negligible near it).
        let model = nominal();
        let unit = model.unit(Muscle::VastusLateralis);
        let opts = ModelOptions::default();
        let mut best = (0.0, f64::MIN);
        for k in 0..=2000 {
            let theta = k as f64 * 0.001;
            let s = unit.evaluate(&opts, 1.0, theta, 0.0);
            let active_only = s.force_n / s.pennation_rad.cos()
                - unit.parameters.max_isometric_force_n
                    * opts.curves.passive_force_length(s.normalized_fiber_length);
            if active_only > best.1 {
                best = (s.normalized_fiber_length, active_only);
            }
        }
        assert!((best.0 - 1.0).abs() < 2e-3, "peak at l̃ = {}", best.0);
        assert!((best.1 - unit.parameters.max_isometric_force_n).abs() < 1.0);
    }

    #[test]
    fn optimal_length_grows_as_activation_falls() {
        // Eq. 4: l_o(a) = l_o (γ(1 − a) + 1), so the same fiber is relatively shorter at low a.
        let model = nominal();
        let unit = model.unit(Muscle::VastusMedialis);
        let opts = ModelOptions::default();
        let full = unit.evaluate(&opts, 1.0, 0.8, 0.0);
        let low = unit.evaluate(&opts, 0.01, 0.8, 0.0);
        assert!(
            (full.normalized_fiber_length / low.normalized_fiber_length
                - (1.0 + 0.15 * (1.0 - low.activation)))
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn elastic_tendon_is_in_force_equilibrium() {
        let opts = ModelOptions {
            tendon: TendonModel::Elastic,
            ..ModelOptions::default()
        };
        let model = ParameterSet::gait2392().model(opts);
        for m in Muscle::PAPER {
            let unit = model.unit(m);
            let s = unit.evaluate(&opts, 0.6, 0.5, 0.0);
            let strain =
                (s.tendon_length_m - unit.tendon_slack_length_m) / unit.tendon_slack_length_m;
            let tendon = unit.parameters.max_isometric_force_n * opts.curves.tendon_force(strain);
            assert!(
                (tendon - s.force_n).abs() < 1e-6 * unit.parameters.max_isometric_force_n,
                "{m:?}"
            );
            // A compliant tendon stretches, so the fiber is shorter than with a rigid one.
            let rigid = unit.evaluate(&ModelOptions::default(), 0.6, 0.5, 0.0);
            assert!(s.fiber_length_m < rigid.fiber_length_m);
        }
    }

    #[test]
    fn shortening_reduces_force() {
        let model = nominal();
        let u = only(Muscle::VastusLateralis, 0.8);
        let theta = 0.9;
        let isometric = model.evaluate(&u, theta, 0.0).torque_nm;
        // Knee extending (θ decreasing) shortens the extensors: less extension torque.
        let extending = model.evaluate(&u, theta, -2.0).torque_nm;
        let flexing = model.evaluate(&u, theta, 2.0).torque_nm;
        assert!(extending > isometric && flexing < isometric);
    }

    #[test]
    fn slack_muscle_produces_no_force() {
        let model = nominal();
        let unit = model.unit(Muscle::Semimembranosus);
        // l_mt falls below the tendon slack length in deep flexion with the hip extended.
        let s = unit.evaluate(&ModelOptions::default(), 1.0, 2.0, 0.0);
        assert!(s.slack);
        assert_eq!(s.force_n, 0.0);
    }

    #[test]
    fn stiffness_is_affine_in_sti() {
        assert_eq!(joint_stiffness_nm_per_rad(100.0, 0.5, 3.0), 53.0);
    }

    #[test]
    fn parameter_arrays_round_trip() {
        for p in ParameterSet::gait2392().paper_parameters().unwrap() {
            assert_eq!(MuscleParameters::from_array(p.to_array()), p);
        }
    }

    #[test]
    fn a_set_without_a_muscle_is_not_the_paper_six() {
        let start = params::GAIT2392_TOML
            .find("[[muscle]]\nmuscle = \"semitendinosus\"")
            .unwrap();
        let five = ParameterSet::from_toml(&params::GAIT2392_TOML[..start], "test").unwrap();
        assert_eq!(five.muscles().len(), 5);
        let err = five.paper_parameters().unwrap_err().to_string();
        assert!(err.contains("needs exactly the six muscles"), "{err}");
    }

    #[test]
    fn rejects_a_muscle_twice() {
        let start = params::GAIT2392_TOML
            .find("[[muscle]]\nmuscle = \"semitendinosus\"")
            .unwrap();
        let text = format!(
            "{}{}",
            params::GAIT2392_TOML,
            &params::GAIT2392_TOML[start..]
        );
        let err = ParameterSet::from_toml(&text, "test")
            .unwrap_err()
            .to_string();
        assert!(err.contains("semitendinosus appears 2 times"), "{err}");
    }
}
