//! One unit's rigid-tendon torque τ_i (paper 000 Eq. 1–8) and its gradient with respect to the
//! unit's seven parameters, for **four samples at once**: the calibration's Jacobian kernel.
//!
//! The same chain rule as [`crate::rigid_tendon_flexion_torque_gradient`], rearranged for
//! speed in two ways:
//! - **samples in lanes**: each operation acts on four samples in one [`F64x4`], so a caller
//!   compiled for AVX2 computes the value chain (square roots, divisions, the exponentials of
//!   Eq. 1 and of the Thelen curves, through [`crate::lanes`]) once per four samples;
//! - **structural zeros dropped**: a derivative is carried only for the parameters it depends
//!   on (the tendon-direction length only on C0–C2, the fiber width only on ψo and lo_m, …),
//!   so a sample costs about 60 derivative operations instead of the 7-lane arrays' 120.
//!
//! Branches of the scalar code become lane selects: the three force–velocity branches are one
//! formula `(c + α·ṽ)/(c + β·ṽ)` with per-lane (α, β), a slack unit's lanes are zeroed at the
//! end. Where a rearrangement is mathematically equal but rounds differently (1 − cos²φ taken
//! as sin²φ, which is also the more accurate form), the results differ from the scalar kernel
//! in the last bits; the tests hold them to it at 1e-13 relative. Every build (AVX2 or
//! baseline) computes the same bits: no fused multiply-adds, one fixed exponential.

use crate::lanes::{exp, expm1, Lanes};
use crate::muscle::{GradientConstants, ModelOptions};

/// The inputs of four samples, one lane each.
#[derive(Debug, Clone, Copy)]
pub struct SampleLanes<V> {
    /// u_i(t), the unit's excitation.
    pub excitation: V,
    /// θ, the knee flexion angle.
    pub knee_angle_rad: V,
    /// dθ/dt.
    pub knee_velocity_rad_per_s: V,
    /// The fixed multi-joint terms of Eq. 6 ([`crate::GeometryOffset`]'s fields), 0 in the
    /// paper's knee-only form.
    pub offset_length_m: V,
    /// See `offset_length_m`.
    pub offset_moment_arm_m: V,
    /// See `offset_length_m`.
    pub offset_length_rate_m_per_s: V,
}

/// ∂(f_l·f_v·a + f_p) for one parameter: (f'_l·f_v·a + f'_p)·∂l̃ + f_l·a·(∂f_v/∂ṽ)·∂ṽ.
/// A function, not a closure: a closure inside a `#[target_feature]` caller may be compiled
/// on its own, without the caller's vector width.
#[inline(always)]
fn d_shape<V: Lanes>(
    d_length: V,
    d_velocity: V,
    (through_length, active_activation, through_velocity): (V, V, V),
) -> V {
    through_length * d_length + active_activation * (through_velocity * d_velocity)
}

/// −Fmax·(∂shape·cos φ + shape·∂cos φ)·r: ∂τ without the moment arm's own derivative.
#[inline(always)]
fn torque_derivative<V: Lanes>(
    d_shape: V,
    d_cos: V,
    (shape_term, cos_pennation, max_force, moment_arm): (V, V, f64, V),
) -> V {
    -(((d_shape * cos_pennation + shape_term * d_cos) * max_force) * moment_arm)
}

/// τ_i and ∂τ_i/∂p (p in [`crate::PARAMETER_NAMES`] order) at four samples; see the module
/// notes. Always inlined, so that it is compiled with the caller's vector width.
#[inline(always)]
pub fn rigid_tendon_flexion_torque_gradient_x4<V: Lanes>(
    parameters: &[f64; 7],
    constants: &GradientConstants,
    tendon_slack_length_m: f64,
    options: &ModelOptions,
    inputs: &SampleLanes<V>,
) -> (V, [V; 7]) {
    let [max_force, _, optimal_length, shape, c0, c1, c2] = *parameters;
    let zero = V::splat(0.0);
    let one = V::splat(1.0);
    let q = inputs.knee_angle_rad;
    let u = inputs.excitation;
    // Eq. 1 and ∂a/∂A (a parameter-only branch: the same for all lanes).
    let (activation, d_activation_shape) = if shape.abs() < 1e-9 {
        (u, zero)
    } else {
        // Divisions by parameter-only values are multiplications by their reciprocals (a
        // vector division costs several multiplies' worth of latency on the critical path).
        let denominator = constants.exp_m1_shape;
        let numerator = expm1(u * shape);
        // e^(A·u) as expm1 + 1: no second exponential for a derivative.
        let da = ((u * (numerator + 1.0)) * denominator - numerator * constants.exp_shape)
            * (1.0 / (denominator * denominator));
        (numerator * (1.0 / denominator), da)
    };
    // Eq. 6–8 plus the fixed multi-joint terms.
    let muscle_tendon_length = (q * c2 + c1) * q + c0 + inputs.offset_length_m;
    let moment_arm = q * (2.0 * c2) + c1 + inputs.offset_moment_arm_m;
    let along = muscle_tendon_length - tendon_slack_length_m;
    let taut = along.gt(zero);
    let q_squared = q * q;
    // ∂along: C0 → 1, C1 → q, C2 → q². ∂r: C1 → 1, C2 → 2q.
    // Eq. 3 with constant width w = lo·sin ψo: ∂w: lo → sin ψo, ψo → lo·cos ψo.
    let (sin_psi, cos_psi) = (constants.sin_pennation, constants.cos_pennation);
    let width = V::splat(optimal_length * sin_psi);
    let fiber = (along * along + width * width).sqrt();
    let inverse_fiber = one / fiber;
    let cos_pennation = along * inverse_fiber;
    let sin_pennation = width * inverse_fiber;
    // ∂l_f = (along·∂along + w·∂w)/l_f.
    let d_fiber_c0 = cos_pennation;
    let d_fiber_c1 = cos_pennation * q;
    let d_fiber_c2 = cos_pennation * q_squared;
    let d_fiber_lo = sin_pennation * sin_psi;
    let d_fiber_psi = sin_pennation * (optimal_length * cos_psi);
    // ∂cos φ = (∂along − cos φ·∂l_f)/l_f; for C0–C2 that is ∂along·sin²φ/l_f.
    let sin_squared_over_fiber = sin_pennation * sin_pennation * inverse_fiber;
    let d_cos_c0 = sin_squared_over_fiber;
    let d_cos_c1 = sin_squared_over_fiber * q;
    let d_cos_c2 = sin_squared_over_fiber * q_squared;
    let d_cos_lo = -(cos_pennation * d_fiber_lo) * inverse_fiber;
    let d_cos_psi = -(cos_pennation * d_fiber_psi) * inverse_fiber;
    // Eq. 4: l_o(a) = lo·((1 − a)γ + 1); ∂: lo → stretch, A → −lo·γ·∂a/∂A.
    let gamma = options.optimal_length_activation_gain;
    let stretch = (one - activation) * gamma + 1.0;
    let optimal_now = stretch * optimal_length;
    let inverse_optimal = one / optimal_now;
    let normalized_length = fiber * inverse_optimal;
    let d_length_c0 = d_fiber_c0 * inverse_optimal;
    let d_length_c1 = d_fiber_c1 * inverse_optimal;
    let d_length_c2 = d_fiber_c2 * inverse_optimal;
    let d_length_psi = d_fiber_psi * inverse_optimal;
    let d_length_lo = (d_fiber_lo - normalized_length * stretch) * inverse_optimal;
    let d_length_shape =
        normalized_length * (optimal_length * gamma) * d_activation_shape * inverse_optimal;
    let c = &options.curves;
    // ṽ = cos φ·(r·θ̇ + ∂l_mt/∂φ₂·φ̇₂)/(lo·v_max); ∂ through cos φ, r, and 1/lo.
    let (v, dv_c0, dv_c1, dv_c2, dv_lo, dv_psi) = if options.use_force_velocity {
        let per_length = 1.0 / (optimal_length * c.max_contraction_velocity_per_s);
        let speed = (moment_arm * inputs.knee_velocity_rad_per_s
            + inputs.offset_length_rate_m_per_s)
            * per_length;
        let scale = inputs.knee_velocity_rad_per_s * per_length;
        let v = cos_pennation * speed;
        (
            v,
            d_cos_c0 * speed,
            d_cos_c1 * speed + cos_pennation * scale,
            d_cos_c2 * speed + cos_pennation * scale * (q * 2.0),
            d_cos_lo * speed - v * (1.0 / optimal_length),
            d_cos_psi * speed,
        )
    } else {
        (zero, zero, zero, zero, zero, zero)
    };
    // Thelen curves and their derivatives in l̃ (Thelen 2003 Eq. 4–5).
    let stretch_from_optimal = normalized_length - 1.0;
    let active =
        exp((stretch_from_optimal * stretch_from_optimal) * (-1.0 / c.active_force_length_width));
    let d_active_dl = active * (stretch_from_optimal * (-2.0 / c.active_force_length_width));
    let k = c.passive_shape_factor;
    let e = c.passive_strain_at_max_force;
    let grown = expm1(stretch_from_optimal * (k / e));
    let passive_on = normalized_length.gt(one);
    let passive = V::select(
        passive_on,
        grown * (1.0 / constants.exp_m1_passive_shape),
        zero,
    );
    let d_passive_dl = V::select(
        passive_on,
        (grown + 1.0) * (k / e / constants.exp_m1_passive_shape),
        zero,
    );
    // f(ṽ, a): c = 0.25 + 0.75·clamp(a, 0, 1); f = (c + α·ṽ)/(c + β·ṽ) with (α, β) =
    // (1, −1/A_f) shortening, (F_len·s, s) lengthening, s = (2 + 2/A_f)/(F_len − 1); 0 past ṽ = −c.
    let inside = V::and(activation.ge(zero), activation.le(one));
    let bounded = V::select(
        activation.lt(zero),
        zero,
        V::select(activation.gt(one), one, activation),
    );
    let cc = bounded * 0.75 + 0.25;
    let d_cc_shape = V::select(inside, d_activation_shape * 0.75, zero);
    let af = c.force_velocity_shape_factor;
    let f_len = c.max_eccentric_force;
    let slope = (2.0 + 2.0 / af) / (f_len - 1.0);
    let shortening = v.le(zero);
    let alpha = V::select(shortening, one, V::splat(f_len * slope));
    let beta = V::select(shortening, V::splat(-1.0 / af), V::splat(slope));
    let numerator = cc + alpha * v;
    let denominator = cc + beta * v;
    let inverse_denominator = one / denominator;
    let stalled = v.le(-cc);
    let velocity_factor = V::select(stalled, zero, numerator * inverse_denominator);
    // ∂f = (∂num·den − num·∂den)/den², with ∂num = ∂c + α·∂ṽ, ∂den = ∂c + β·∂ṽ.
    let inverse_denominator_squared =
        V::select(stalled, zero, inverse_denominator * inverse_denominator);
    let through_v = (alpha * denominator - numerator * beta) * inverse_denominator_squared;
    let d_fv_shape =
        (d_cc_shape * denominator - numerator * d_cc_shape) * inverse_denominator_squared;
    // Eq. 2 and τ = −F·r.
    let active_velocity = active * velocity_factor;
    let shape_term = active_velocity * activation + passive;
    let force = shape_term * cos_pennation * max_force;
    let torque = -(force * moment_arm);
    // ∂(shape term) = (f'_l·f_v·a + f'_p)·∂l̃ + f_l·a·∂f_v + f_l·f_v·∂a.
    let through_length = d_active_dl * velocity_factor * activation + d_passive_dl;
    let active_activation = active * activation;
    let chain = (through_length, active_activation, through_v);
    // ∂τ = −(Fmax·(∂shape·cos φ + shape·∂cos φ)·r + F·∂r).
    let terms = (shape_term, cos_pennation, max_force, moment_arm);
    let g_fmax = -((shape_term * cos_pennation) * moment_arm);
    let g_psi = torque_derivative(d_shape(d_length_psi, dv_psi, chain), d_cos_psi, terms);
    let g_lo = torque_derivative(d_shape(d_length_lo, dv_lo, chain), d_cos_lo, terms);
    let d_shape_shape = through_length * d_length_shape
        + active_activation * d_fv_shape
        + active_velocity * d_activation_shape;
    let g_shape = torque_derivative(d_shape_shape, zero, terms);
    let g_c0 = torque_derivative(d_shape(d_length_c0, dv_c0, chain), d_cos_c0, terms);
    let g_c1 = torque_derivative(d_shape(d_length_c1, dv_c1, chain), d_cos_c1, terms) - force;
    let g_c2 =
        torque_derivative(d_shape(d_length_c2, dv_c2, chain), d_cos_c2, terms) - force * (q * 2.0);
    // A slack unit (tendon-direction length ≤ 0) produces no force: its lanes are zero.
    let gradient = [
        V::select(taut, g_fmax, zero),
        V::select(taut, g_psi, zero),
        V::select(taut, g_lo, zero),
        V::select(taut, g_shape, zero),
        V::select(taut, g_c0, zero),
        V::select(taut, g_c1, zero),
        V::select(taut, g_c2, zero),
    ];
    (V::select(taut, torque, zero), gradient)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::{with_widest_lanes, LaneTask, MAX_LANES};
    use crate::{
        rigid_tendon_flexion_torque_gradient, GeometryOffset, OperatingPoint, ParameterSet,
    };

    /// The kernel over a list of points, four at a time (the last group padded).
    struct Evaluate<'a> {
        parameters: [f64; 7],
        tendon_slack_length_m: f64,
        options: &'a ModelOptions,
        points: &'a [OperatingPoint],
    }

    impl LaneTask for Evaluate<'_> {
        type Output = Vec<(f64, [f64; 7])>;
        #[inline(always)]
        fn run<V: Lanes>(self) -> Self::Output {
            let constants = GradientConstants::new(&self.parameters, self.options);
            let mut out = Vec::new();
            for group in self.points.chunks(V::LANES) {
                let at = |l: usize| group[l.min(group.len() - 1)];
                let lane = |f: fn(&OperatingPoint) -> f64| V::gather(|l| f(&at(l)));
                let inputs = SampleLanes {
                    excitation: lane(|p| p.excitation),
                    knee_angle_rad: lane(|p| p.knee_angle_rad),
                    knee_velocity_rad_per_s: lane(|p| p.knee_velocity_rad_per_s),
                    offset_length_m: lane(|p| p.offset.length_m),
                    offset_moment_arm_m: lane(|p| p.offset.moment_arm_m),
                    offset_length_rate_m_per_s: lane(|p| p.offset.length_rate_m_per_s),
                };
                let (torque, gradient) = rigid_tendon_flexion_torque_gradient_x4(
                    &self.parameters,
                    &constants,
                    self.tendon_slack_length_m,
                    self.options,
                    &inputs,
                );
                let mut torques = [0.0; MAX_LANES];
                torque.store(&mut torques);
                let mut gradients = [[0.0; MAX_LANES]; 7];
                for (g, out) in gradient.iter().zip(&mut gradients) {
                    g.store(out);
                }
                let (torque, gradient) = (torques, gradients);
                for l in 0..group.len() {
                    out.push((torque[l], std::array::from_fn(|k| gradient[k][l])));
                }
            }
            out
        }
    }

    /// Rest, shortening past the stall, lengthening, the passive region and a slack unit,
    /// with and without multi-joint offsets, parameters off nominal; with and without the
    /// force–velocity curve.
    #[test]
    fn four_lanes_equal_the_scalar_hand_gradient_and_every_lane_type_agrees() {
        let mut points: Vec<OperatingPoint> = Vec::new();
        for &u in &[0.0, 0.02, 0.4, 1.0, 1.3] {
            for &deg in &[-30.0_f64, 2.0, 35.0, 80.0, 115.0, 150.0] {
                for &qd in &[-30.0, -3.0, -0.2, 0.0, 0.5, 4.0, 25.0] {
                    for with_offset in [false, true] {
                        let offset = if with_offset {
                            GeometryOffset {
                                length_m: 0.011,
                                moment_arm_m: -0.003,
                                length_rate_m_per_s: 0.04,
                            }
                        } else {
                            GeometryOffset::NONE
                        };
                        points.push(OperatingPoint {
                            excitation: u,
                            knee_angle_rad: deg.to_radians(),
                            knee_velocity_rad_per_s: qd,
                            offset,
                        });
                    }
                }
            }
        }
        // A slack unit: the muscle–tendon length below the tendon's slack length.
        let slack = GeometryOffset {
            length_m: -1.0,
            ..GeometryOffset::NONE
        };
        points.push(OperatingPoint {
            excitation: 0.3,
            knee_angle_rad: 0.5,
            knee_velocity_rad_per_s: 0.1,
            offset: slack,
        });
        let mut compared = 0;
        for use_force_velocity in [true, false] {
            let options = ModelOptions {
                use_force_velocity,
                ..ModelOptions::default()
            };
            let model = ParameterSet::gait2392().model(options);
            for (index, unit) in model.units.iter().enumerate() {
                let mut p = unit.parameters.to_array();
                for (k, v) in p.iter_mut().enumerate() {
                    *v *= 1.0 + 0.03 * (k as f64 - 3.0) / 3.0;
                }
                p[1] = p[1].max(0.05 * index as f64); // zero pennation on the first unit
                if index == 2 {
                    p[3] = 0.0; // the linear branch of Eq. 1
                }
                let task = || Evaluate {
                    parameters: p,
                    tendon_slack_length_m: unit.tendon_slack_length_m,
                    options: &options,
                    points: &points,
                };
                let widest = with_widest_lanes(false, task());
                let portable = with_widest_lanes(true, task());
                for ((point, wide), narrow) in points.iter().zip(&widest).zip(&portable) {
                    let (u, q, qd) = (
                        point.excitation,
                        point.knee_angle_rad,
                        point.knee_velocity_rad_per_s,
                    );
                    let bits = |(t, g): &(f64, [f64; 7])| (t.to_bits(), g.map(f64::to_bits));
                    assert_eq!(
                        bits(wide),
                        bits(narrow),
                        "{:?} u={u} q={q} qd={qd}",
                        unit.muscle
                    );
                    let (t, g) = rigid_tendon_flexion_torque_gradient(
                        &p,
                        unit.tendon_slack_length_m,
                        &options,
                        *point,
                    );
                    let close =
                        |a: f64, b: f64, scale: f64| a == b || (a - b).abs() <= 1e-13 * scale;
                    assert!(
                        close(wide.0, t, t.abs()),
                        "{:?} u={u} q={q} qd={qd}: τ {} vs {t}",
                        unit.muscle,
                        wide.0
                    );
                    let scale = g.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                    for ((name, &lanes), &scalar) in
                        crate::PARAMETER_NAMES.iter().zip(&wide.1).zip(&g)
                    {
                        assert!(
                            close(lanes, scalar, scale),
                            "{:?} ∂τ/∂{name} at u={u} q={q} qd={qd} fv={use_force_velocity}: \
                             lanes {lanes} vs scalar {scalar}",
                            unit.muscle,
                        );
                    }
                    compared += 1;
                }
            }
        }
        assert_eq!(compared, 2 * 6 * (5 * 6 * 7 * 2 + 1));
    }
}
