//! Musculoskeletal geometry, paper 000 Eq. 6–8.
//!
//! Units (chosen once, for the whole project): the knee angle θ is in **radians, flexion
//! positive, 0 = full extension**; muscle–tendon length is in **metres**. Eq. 6 is then
//! `l_mt(θ) = C0 + C1·θ + C2·θ²` with C0 [m], C1 [m/rad], C2 [m/rad²], and the moment arm of
//! Eq. 7 is `r = ∂l_mt/∂θ = C1 + 2·C2·θ` [m].
//!
//! The paper prints Eq. 6 in percent of segment length with θ in degrees, and Eq. 8 carries the
//! factor 180/π that converts its degree-based derivative to one per radian. Both forms are the
//! same polynomial scaled: [`LengthPolynomial::from_percent_and_degrees`] converts. Because each
//! coefficient scales by a positive constant, the ±10 % calibration bounds are the same in both.

use serde::{Deserialize, Serialize};

use crate::muscle::SecondJoint;

/// Muscle–tendon length as a quadratic in the knee angle (paper 000 Eq. 6), SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LengthPolynomial {
    /// C0 [m]: muscle–tendon length at full extension.
    pub c0_m: f64,
    /// C1 [m/rad].
    pub c1_m_per_rad: f64,
    /// C2 [m/rad²].
    pub c2_m_per_rad2: f64,
}

impl LengthPolynomial {
    /// Converts the paper's form (percent of the segment length, θ in degrees) to SI.
    pub fn from_percent_and_degrees(
        c0_percent: f64,
        c1_percent_per_deg: f64,
        c2_percent_per_deg2: f64,
        segment_length_m: f64,
    ) -> Self {
        let per_percent = segment_length_m / 100.0;
        let deg_per_rad = 180.0 / std::f64::consts::PI;
        Self {
            c0_m: c0_percent * per_percent,
            c1_m_per_rad: c1_percent_per_deg * per_percent * deg_per_rad,
            c2_m_per_rad2: c2_percent_per_deg2 * per_percent * deg_per_rad * deg_per_rad,
        }
    }

    /// Muscle–tendon length l_mt(θ) [m], Eq. 6.
    pub fn length_m(&self, knee_angle_rad: f64) -> f64 {
        self.c0_m + knee_angle_rad * (self.c1_m_per_rad + knee_angle_rad * self.c2_m_per_rad2)
    }

    /// Moment arm r(θ) = ∂l_mt/∂θ [m], Eq. 7–8. Positive for a muscle that lengthens with
    /// flexion (an extensor); its flexion torque is `−F·r`.
    pub fn moment_arm_m(&self, knee_angle_rad: f64) -> f64 {
        self.c1_m_per_rad + 2.0 * self.c2_m_per_rad2 * knee_angle_rad
    }
}

/// One fixed term `c·θ^a·φ^b` of the multi-joint extension of Eq. 6 (θ the knee flexion angle,
/// φ the second joint's angle, both in radians; `c` in m/rad^(a+b)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolynomialTerm {
    /// a, the power of the knee angle θ.
    pub knee_power: u8,
    /// b, the power of the second joint's angle φ.
    pub joint_power: u8,
    /// c [m/rad^(a+b)].
    pub coefficient: f64,
}

/// The muscle–tendon length beyond paper 000's quadratic: Eq. 6 extended to
/// `l_mt(θ, φ) = C0 + C1·θ + C2·θ² + Σ c_ab·θ^a·φ^b`, where φ is the angle of the second joint a
/// biarticular unit crosses (hip flexion for rectus femoris and the long hamstrings, ankle angle
/// for the gastrocnemii) and the sum holds every other term of a polynomial of total degree
/// `degree` (knee powers above 2 too). C0–C2 stay the paper's calibrated knee terms; these
/// terms are fixed at their fitted values. The moment arm of Eq. 7 stays the derivative with
/// respect to the knee: `r = C1 + 2·C2·θ + Σ a·c_ab·θ^(a−1)·φ^b`.
///
/// Empty (the default) is the paper's form.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryExtension {
    /// The second joint; `None` for a knee-only polynomial of degree > 2.
    #[serde(default)]
    pub joint: Option<SecondJoint>,
    /// The fixed terms c_ab·θ^a·φ^b.
    #[serde(default)]
    pub terms: Vec<PolynomialTerm>,
}

/// What the fixed terms add, at one instant, to Eq. 6's length and Eq. 7's moment arm, and
/// to the musculotendon velocity: `length_rate_m_per_s` is the part of dl_mt/dt that does not
/// come from the knee, ∂l_mt/∂φ·dφ/dt for a second joint φ (the knee's part stays r·dθ/dt).
/// For a biarticular unit in gait it is of the knee part's size: over the CEINMS-RT walks the
/// hamstrings' and gastrocnemii's dl_mt/dt differ from r·dθ/dt by 0.05–0.10 of their maximum
/// contraction velocity (RMS), which moves f(v) of Eq. 2 by tens of percent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GeometryOffset {
    /// Added to Eq. 6's length [m].
    pub length_m: f64,
    /// Added to Eq. 7's moment arm [m].
    pub moment_arm_m: f64,
    /// The second joint's part of dl_mt/dt [m/s].
    pub length_rate_m_per_s: f64,
}

/// A unit's musculotendon geometry as a dataset measured it, per sample of a trial (OpenSim's
/// MuscleAnalysis): where a trial carries it, Eq. 6–7's polynomial is replaced by it frame by
/// frame (the calibrated C0–C2 then act as changes from nominal; see `emgpipe-calibrate`).
/// The three series are one type because they come, and are checked, together.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeasuredGeometry {
    /// Musculotendon length l_mt [m].
    pub mtu_length_m: Vec<f64>,
    /// Its rate dl_mt/dt [m/s]; empty when unknown (the velocity is then the knee's part
    /// alone, r·dθ/dt).
    pub mtu_velocity_m_per_s: Vec<f64>,
    /// Knee moment arm r = ∂l_mt/∂θ [m], θ knee flexion.
    pub knee_moment_arm_m: Vec<f64>,
}

impl GeometryOffset {
    /// The paper's form: nothing added.
    pub const NONE: GeometryOffset = GeometryOffset {
        length_m: 0.0,
        moment_arm_m: 0.0,
        length_rate_m_per_s: 0.0,
    };
}

impl GeometryExtension {
    /// No terms: the paper's quadratic in the knee angle.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// The offsets at knee angle θ and second-joint angle φ (ignored without a second joint),
    /// without the second joint's velocity (see [`GeometryExtension::offset_moving`]).
    pub fn offset(&self, knee_angle_rad: f64, second_joint_rad: f64) -> GeometryOffset {
        self.offset_moving(knee_angle_rad, second_joint_rad, 0.0)
    }

    /// The offsets at θ and φ with the second joint moving at dφ/dt: `length_rate_m_per_s` is
    /// `Σ b·c_ab·θ^a·φ^(b−1) · dφ/dt`.
    pub fn offset_moving(
        &self,
        knee_angle_rad: f64,
        second_joint_rad: f64,
        second_joint_velocity_rad_per_s: f64,
    ) -> GeometryOffset {
        let mut out = GeometryOffset::NONE;
        let (phi, phi_dot) = if self.joint.is_some() {
            (second_joint_rad, second_joint_velocity_rad_per_s)
        } else {
            (0.0, 0.0)
        };
        for t in &self.terms {
            let knee = knee_angle_rad.powi(i32::from(t.knee_power));
            let joint = phi.powi(i32::from(t.joint_power));
            out.length_m += t.coefficient * knee * joint;
            if t.knee_power > 0 {
                out.moment_arm_m += t.coefficient
                    * f64::from(t.knee_power)
                    * knee_angle_rad.powi(i32::from(t.knee_power) - 1)
                    * joint;
            }
            if t.joint_power > 0 {
                out.length_rate_m_per_s += t.coefficient
                    * f64::from(t.joint_power)
                    * knee
                    * phi.powi(i32::from(t.joint_power) - 1)
                    * phi_dot;
            }
        }
        out
    }

    /// Checks the terms: none of the paper's C0–C2 (those are calibrated), no term twice, no
    /// joint power without a joint, finite coefficients.
    pub fn validate(&self) -> Result<(), String> {
        let mut seen = std::collections::BTreeSet::new();
        for t in &self.terms {
            if t.joint_power == 0 && t.knee_power <= 2 {
                return Err(format!(
                    "term θ^{} is one of Eq. 6's C0–C2, which are calibrated: give it as length_c{}",
                    t.knee_power, t.knee_power
                ));
            }
            if t.joint_power > 0 && self.joint.is_none() {
                return Err("a term has a joint power but the geometry names no joint".into());
            }
            if !t.coefficient.is_finite() {
                return Err(format!(
                    "term θ^{}·φ^{} has a non-finite coefficient",
                    t.knee_power, t.joint_power
                ));
            }
            if !seen.insert((t.knee_power, t.joint_power)) {
                return Err(format!(
                    "term θ^{}·φ^{} appears twice",
                    t.knee_power, t.joint_power
                ));
            }
        }
        Ok(())
    }
}

/// The result of fitting Eq. 6's multi-joint extension to sampled geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryFit {
    /// C0–C2 of the fit.
    pub knee: LengthPolynomial,
    /// The fit's other terms.
    pub extension: GeometryExtension,
    /// Root-mean-square differences over the fitted samples [m].
    pub length_rms_m: f64,
    /// See `length_rms_m`.
    pub moment_arm_rms_m: f64,
}

/// Fits `l_mt(θ, φ)` of total degree `degree` (≥ 2) to sampled muscle–tendon lengths and knee
/// moment arms (e.g. an OpenSim sweep), by linear least squares on both at once: the lengths and
/// the moment arms (the polynomial's knee derivative) are rows of one system, so the moment arm
/// of Eq. 7 is fitted, not only implied. `second` is `None` for a knee-only unit. Solved through
/// nalgebra's SVD (the columns are monomials, poorly scaled but few).
pub fn fit_geometry(
    knee_angle_rad: &[f64],
    second: Option<(SecondJoint, &[f64])>,
    length_m: &[f64],
    moment_arm_m: &[f64],
    degree: u8,
) -> Result<GeometryFit, String> {
    let n = knee_angle_rad.len();
    if !(2..=6).contains(&degree) {
        return Err(format!("degree must be in 2..=6, got {degree}"));
    }
    if length_m.len() != n || moment_arm_m.len() != n || second.is_some_and(|(_, s)| s.len() != n) {
        return Err("every column of the geometry samples must have the same length".into());
    }
    let powers: Vec<(u8, u8)> = (0..=degree)
        .flat_map(|a| (0..=degree - a).map(move |b| (a, b)))
        .filter(|&(_, b)| second.is_some() || b == 0)
        .collect();
    if n < powers.len() {
        return Err(format!(
            "{n} samples cannot determine {} coefficients",
            powers.len()
        ));
    }
    let phi = |i: usize| second.map_or(0.0, |(_, s)| s[i]);
    let mut design = nalgebra::DMatrix::zeros(2 * n, powers.len());
    let mut target = nalgebra::DVector::zeros(2 * n);
    for i in 0..n {
        let (q, f) = (knee_angle_rad[i], phi(i));
        for (c, &(a, b)) in powers.iter().enumerate() {
            let joint = f.powi(i32::from(b));
            design[(i, c)] = q.powi(i32::from(a)) * joint;
            if a > 0 {
                design[(n + i, c)] = f64::from(a) * q.powi(i32::from(a) - 1) * joint;
            }
        }
        target[i] = length_m[i];
        target[n + i] = moment_arm_m[i];
    }
    let coefficients = design
        .clone()
        .svd(true, true)
        .solve(&target, 1e-14)
        .map_err(|e| format!("least squares failed: {e}"))?;
    let residual = &design * &coefficients - &target;
    let rms = |range: std::ops::Range<usize>| {
        (residual.rows(range.start, range.len()).norm_squared() / n as f64).sqrt()
    };
    let coefficient = |a: u8| coefficients[powers.iter().position(|&p| p == (a, 0)).unwrap()];
    let knee = LengthPolynomial {
        c0_m: coefficient(0),
        c1_m_per_rad: coefficient(1),
        c2_m_per_rad2: coefficient(2),
    };
    let terms = powers
        .iter()
        .zip(coefficients.iter())
        .filter(|(&(a, b), _)| !(b == 0 && a <= 2))
        .map(|(&(a, b), &c)| PolynomialTerm {
            knee_power: a,
            joint_power: b,
            coefficient: c,
        })
        .collect();
    Ok(GeometryFit {
        knee,
        extension: GeometryExtension {
            joint: second.map(|(j, _)| j),
            terms,
        },
        length_rms_m: rms(0..n),
        moment_arm_rms_m: rms(n..2 * n),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moment_arm_equals_finite_difference_of_length() {
        // Semimembranosus fit of the CEINMS-RT gait2392 knee sweep.
        let poly = LengthPolynomial {
            c0_m: 0.41687,
            c1_m_per_rad: -0.04499,
            c2_m_per_rad2: 0.00438,
        };
        let h = 1e-6;
        for k in 0..=24 {
            let theta = k as f64 * 0.1;
            let fd = (poly.length_m(theta + h) - poly.length_m(theta - h)) / (2.0 * h);
            assert!((poly.moment_arm_m(theta) - fd).abs() < 1e-10, "θ = {theta}");
        }
    }

    #[test]
    fn paper_units_convert_to_the_same_curve() {
        // A polynomial in percent of a 0.4 m segment and degrees, and Eq. 8's 180/π factor.
        let (c0, c1, c2, seg) = (100.0, 0.05, -1e-4, 0.4);
        let si = LengthPolynomial::from_percent_and_degrees(c0, c1, c2, seg);
        for deg in [0.0_f64, 30.0, 75.0, 110.0] {
            let percent = c0 + c1 * deg + c2 * deg * deg;
            let rad = deg.to_radians();
            assert!((si.length_m(rad) - percent / 100.0 * seg).abs() < 1e-12);
            let eq8_percent = (c1 + 2.0 * c2 * deg) * 180.0 / std::f64::consts::PI;
            assert!((si.moment_arm_m(rad) - eq8_percent / 100.0 * seg).abs() < 1e-12);
        }
    }

    #[test]
    fn extension_moment_arm_is_the_knee_derivative_of_its_length() {
        let ext = GeometryExtension {
            joint: Some(SecondJoint::HipFlexion),
            terms: vec![
                PolynomialTerm {
                    knee_power: 3,
                    joint_power: 0,
                    coefficient: 0.002,
                },
                PolynomialTerm {
                    knee_power: 1,
                    joint_power: 1,
                    coefficient: -0.011,
                },
                PolynomialTerm {
                    knee_power: 0,
                    joint_power: 2,
                    coefficient: 0.004,
                },
                PolynomialTerm {
                    knee_power: 2,
                    joint_power: 2,
                    coefficient: -0.0007,
                },
            ],
        };
        ext.validate().unwrap();
        let h = 1e-6;
        for k in 0..=12 {
            let (q, phi) = (k as f64 * 0.15, 0.3 - k as f64 * 0.07);
            let fd =
                (ext.offset(q + h, phi).length_m - ext.offset(q - h, phi).length_m) / (2.0 * h);
            assert!((ext.offset(q, phi).moment_arm_m - fd).abs() < 1e-10);
            // The second joint's part of dl_mt/dt: ∂l/∂φ · dφ/dt, and nothing at rest.
            let phi_dot = 1.7 - 0.2 * k as f64;
            let fd_phi =
                (ext.offset(q, phi + h).length_m - ext.offset(q, phi - h).length_m) / (2.0 * h);
            let moving = ext.offset_moving(q, phi, phi_dot);
            assert!((moving.length_rate_m_per_s - fd_phi * phi_dot).abs() < 1e-10);
            assert_eq!(moving.length_m, ext.offset(q, phi).length_m);
            assert_eq!(ext.offset(q, phi).length_rate_m_per_s, 0.0);
        }
    }

    #[test]
    fn the_fit_recovers_a_two_joint_polynomial_exactly() {
        // Samples of a known cubic in (θ, φ) on a grid: the fit returns its coefficients.
        let truth = |q: f64, f: f64| {
            0.41 + 0.058 * q - 0.0096 * q * q + 0.02 * f - 0.013 * q * f + 0.0031 * q * q * q
                - 0.004 * f * f * q
        };
        let arm = |q: f64, f: f64| {
            0.058 - 2.0 * 0.0096 * q - 0.013 * f + 3.0 * 0.0031 * q * q - 0.004 * f * f
        };
        let (mut qs, mut fs, mut ls, mut rs) = (vec![], vec![], vec![], vec![]);
        for a in 0..20 {
            for b in 0..10 {
                let (q, f) = (a as f64 * 0.1, -0.5 + b as f64 * 0.2);
                qs.push(q);
                fs.push(f);
                ls.push(truth(q, f));
                rs.push(arm(q, f));
            }
        }
        let fit = fit_geometry(&qs, Some((SecondJoint::HipFlexion, &fs)), &ls, &rs, 3).unwrap();
        assert!(
            (fit.knee.c0_m - 0.41).abs() < 1e-12 && (fit.knee.c1_m_per_rad - 0.058).abs() < 1e-12
        );
        assert!((fit.knee.c2_m_per_rad2 + 0.0096).abs() < 1e-12);
        assert!(fit.length_rms_m < 1e-13 && fit.moment_arm_rms_m < 1e-13);
        let cross = fit
            .extension
            .terms
            .iter()
            .find(|t| (t.knee_power, t.joint_power) == (1, 1))
            .unwrap();
        assert!((cross.coefficient + 0.013).abs() < 1e-12);
        for (q, f) in [(0.3, 0.2), (1.7, -0.4)] {
            let o = fit.extension.offset(q, f);
            assert!((fit.knee.length_m(q) + o.length_m - truth(q, f)).abs() < 1e-12);
            assert!((fit.knee.moment_arm_m(q) + o.moment_arm_m - arm(q, f)).abs() < 1e-12);
        }
    }

    #[test]
    fn paper_terms_are_refused_in_the_extension() {
        let ext = GeometryExtension {
            joint: None,
            terms: vec![PolynomialTerm {
                knee_power: 2,
                joint_power: 0,
                coefficient: 0.1,
            }],
        };
        assert!(ext.validate().unwrap_err().contains("C0–C2"));
    }
}
