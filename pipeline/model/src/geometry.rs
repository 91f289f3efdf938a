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
}
