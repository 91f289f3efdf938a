//! The VSwing motion of paper 001 §4 (FUM-KneeExo with its linear series-elastic actuator,
//! FUM-LSEA): the nonlinear two-link model the paper uses but does not print, and its
//! linearization, Eq. 25–27 and Eq. 29–31, with the parameters of Table 1.
//!
//! **The motion.** The trunk is held vertical, the hip does not move, and the knee flexes while
//! the ankle stays vertically below the hip (§4, Fig. 7); the sole stays horizontal (§4.1), so
//! the foot translates without rotating. One degree of freedom: the knee flexion θ_h. With the
//! hip at the origin, x forward and y up, the thigh and shank point along
//! u(e) = (−sin e, −cos e), e₁ and e₂ being their rotations from the vertical (the paper's
//! θ₁ = π/2 + e₁, θ₂ = π/2 + e₂). The ankle below the hip means L₁ sin e₁ + L₂ sin e₂ = 0
//! (the paper's θ₁ = cos⁻¹(−L₂/L₁ cos θ₂)), and θ_h = θ₂ − θ₁ = e₂ − e₁.
//!
//! **The knee torque** is what moves the shank and the foot along that path: the moment balance
//! of the distal bodies about the (moving) knee,
//!
//! ```text
//! τ_dyn = I_cg2·ë₂ − Σ_{i = shank, foot} m_i·(r_i × (a_i − g))_z + B₂·θ̇_h
//! ```
//!
//! with r_i the centre of mass relative to the knee and a_i its acceleration (the thigh's motion,
//! which the hip drives, enters through the knee's acceleration). Linearized about standing this
//! is exactly Eq. 26–27: M_h^u = (I_cg2 + m₂L_cg2² − m₂L₂L_cg2)·L₁/(L₁ + L₂),
//! G_h^u = (m₂L_cg2 + m₃L₂)·g·L₁/(L₁ + L₂), V_h^u = B₂ — which is how this reading of the
//! omitted equations is checked (tests below and `tests/vswing_checks.rs`).
//!
//! **The actuator.** FUM-LSEA joins a point a₁ along the thigh and b₁ off it to a point a₂ along
//! the shank and b₂ off it (Table 1). Its length is
//! L_a(θ_h)² = a₁² + b₁² + a₂² + b₂² − 2(b₁b₂ − a₁a₂)·cos θ_h − 2(a₁b₂ + a₂b₁)·sin θ_h,
//! so L_a(0) = L_e0 and dL_a/dθ_h(0) = ϑ of Eq. 25/27 (−0.05 m/rad). The motor (position x_m)
//! and the spring are in series: x_h = L_a − L_e0 = x_m + x_s (Eq. 46); the spring force is
//! F = K_s·x_s + B_s·ẋ_s and its torque on the knee −F·dL_a/dθ_h, which linearizes to the
//! ϑ-terms of Eq. 26.
//!
//! **Units of B_s.** Table 1 prints B_s = 2.56 N·m·s/rad, but the FUM-LSEA is a linear actuator
//! (K_s in N/m) and Eq. 26 multiplies B_s by ϑ² like K_s. emgpipe reads B_s = 2.56 N·s/m, so
//! B_s′ = ϑ²B_s = 0.0064 N·m·s/rad. The other reading (B_s′ = 2.56 N·m·s/rad) makes the assisted
//! inertia M_h^a = M_h^u − β·B_s′ negative for the paper's β = 0.024, an unstable Eq. 29, while
//! this one reproduces the paper's mean assistance ratio: A(20 rad/s) = 0.420 against the
//! published 0.43 (§7.1; α, β are printed to three decimals).
//!
//! **The foot's centre of mass.** Eq. 27 puts the foot's mass at the ankle (m₃·L₂ in G_h^u);
//! Table 1's L_cg3 = 0.03 m has no stated direction. [`VSwingParameters::foot_com_forward_m`]
//! (default 0, as Eq. 27) places it forward of the ankle when wanted.

use serde::{Deserialize, Serialize};

const GRAVITY_M_PER_S2: f64 = 9.81;

/// Table 1 of paper 001, the "overall" (human + exoskeleton) values of the swinging links.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VSwingParameters {
    /// L₁.
    pub thigh_length_m: f64,
    /// L₂.
    pub shank_length_m: f64,
    /// I_cg2 (shank and the exoskeleton's shank link, about their centre of mass).
    pub shank_inertia_kg_m2: f64,
    /// m₂.
    pub shank_mass_kg: f64,
    /// L_cg2: knee to the shank's centre of mass.
    pub shank_com_m: f64,
    /// m₃.
    pub foot_mass_kg: f64,
    /// Foot centre of mass ahead of the ankle (see the module docs; Eq. 27 uses 0).
    pub foot_com_forward_m: f64,
    /// B₂: knee damping (human 1.05 + exoskeleton 0.5).
    pub knee_damping_nm_s_per_rad: f64,
    /// a₁, b₁: the actuator's thigh attachment, along and off the thigh.
    pub thigh_attachment_along_m: f64,
    /// See `thigh_attachment_along_m`.
    pub thigh_attachment_offset_m: f64,
    /// a₂, b₂: the actuator's shank attachment.
    pub shank_attachment_along_m: f64,
    /// See `shank_attachment_along_m`.
    pub shank_attachment_offset_m: f64,
    /// K_s of the FUM-LSEA spring.
    pub spring_stiffness_n_per_m: f64,
    /// B_s, read as N·s/m (see the module docs).
    pub spring_damping_n_s_per_m: f64,
}

impl Default for VSwingParameters {
    fn default() -> Self {
        Self {
            thigh_length_m: 0.441,
            shank_length_m: 0.443,
            shank_inertia_kg_m2: 0.399,
            shank_mass_kg: 6.65,
            shank_com_m: 0.178,
            foot_mass_kg: 1.45,
            foot_com_forward_m: 0.0,
            knee_damping_nm_s_per_rad: 1.55,
            thigh_attachment_along_m: 0.3,
            thigh_attachment_offset_m: 0.05,
            shank_attachment_along_m: 0.25,
            shank_attachment_offset_m: 0.05,
            spring_stiffness_n_per_m: 8600.0,
            spring_damping_n_s_per_m: 2.56,
        }
    }
}

/// The distal links' configuration for one knee angle: e₂, ė₂, ë₂ (shank from vertical) and
/// e₁, ė₁, ë₁ (thigh from vertical).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkMotion {
    /// e₂, ė₂, ë₂: the shank's angle from the vertical and its rates.
    pub shank: [f64; 3],
    /// e₁, ė₁, ë₁: the thigh's.
    pub thigh: [f64; 3],
}

/// The coefficients of the linearized model (Eq. 27, Eq. 30).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearVSwing {
    /// M_h^u [kg·m²].
    pub inertia: f64,
    /// V_h^u [N·m·s/rad].
    pub damping: f64,
    /// G_h^u [N·m/rad].
    pub stiffness: f64,
    /// ϑ [m/rad].
    pub lever_m_per_rad: f64,
    /// K_s′ = ϑ²K_s [N·m/rad].
    pub spring_stiffness_nm_per_rad: f64,
    /// B_s′ = ϑ²B_s [N·m·s/rad].
    pub spring_damping_nm_s_per_rad: f64,
}

/// (inertia, damping, stiffness) of a second-order admittance 1/(M s² + V s + G).
pub type Admittance = (f64, f64, f64);

impl LinearVSwing {
    /// Eq. 30: the apparent coefficients with the OFAC law Eq. 28.
    pub fn assisted(&self, alpha: f64, beta: f64) -> Admittance {
        let (k, b) = (
            self.spring_stiffness_nm_per_rad,
            self.spring_damping_nm_s_per_rad,
        );
        (
            self.inertia - beta * b,
            self.damping - beta * k - (alpha - 1.0) * b,
            self.stiffness - (alpha - 1.0) * k,
        )
    }

    /// Eq. 31.
    pub fn unassisted(&self) -> Admittance {
        (self.inertia, self.damping, self.stiffness)
    }

    /// Eq. 5: the mean assistance ratio over [0, ω_f], by the composite Simpson rule on
    /// `intervals` (even) intervals.
    pub fn mean_assistance_ratio(
        &self,
        alpha: f64,
        beta: f64,
        band_rad_per_s: f64,
        intervals: usize,
    ) -> f64 {
        let n = intervals + intervals % 2;
        let assisted = self.assisted(alpha, beta);
        let unassisted = self.unassisted();
        let ratio = |w: f64| {
            let ya = admittance_magnitude(assisted, w);
            let yu = admittance_magnitude(unassisted, w);
            ((ya - yu) / yu).max(0.0)
        };
        let h = band_rad_per_s / n as f64;
        let mut sum = ratio(0.0) + ratio(band_rad_per_s);
        for k in 1..n {
            sum += if k % 2 == 1 { 4.0 } else { 2.0 } * ratio(k as f64 * h);
        }
        sum * h / 3.0 / band_rad_per_s
    }
}

/// |1/(G − Mω² + jVω)|.
pub fn admittance_magnitude((m, v, g): Admittance, w: f64) -> f64 {
    1.0 / (g - m * w * w).hypot(v * w)
}

/// A second-order admittance is stable when its three coefficients share a sign (positive here).
pub fn is_stable((m, v, g): Admittance) -> bool {
    m > 0.0 && v > 0.0 && g > 0.0
}

/// The VSwing model: geometry, inverse dynamics and the actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VSwing {
    /// The constants.
    pub parameters: VSwingParameters,
}

impl VSwing {
    /// The VSwing of `parameters`.
    pub fn new(parameters: VSwingParameters) -> Self {
        Self { parameters }
    }

    fn ratio(&self) -> f64 {
        self.parameters.shank_length_m / self.parameters.thigh_length_m
    }

    /// Solves the ankle-below-hip constraint for the links' angles and rates (Newton on
    /// e₂ + asin(r·sin e₂) = θ_h, r = L₂/L₁, then the chain rule). Valid while r·sin e₂ < 1,
    /// i.e. up to about 170° of flexion with Table 1.
    pub fn links(&self, knee: [f64; 3]) -> LinkMotion {
        let [theta, theta_dot, theta_ddot] = knee;
        let p = &self.parameters;
        let r = self.ratio();
        let mut e2 = theta * p.thigh_length_m / (p.thigh_length_m + p.shank_length_m);
        for _ in 0..50 {
            let s = r * e2.sin();
            let residual = e2 + s.asin() - theta;
            let slope = 1.0 + r * e2.cos() / (1.0 - s * s).sqrt();
            let step = residual / slope;
            e2 -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        let (sin2, cos2) = e2.sin_cos();
        let root = (1.0 - r * r * sin2 * sin2).sqrt();
        // g = −de₁/de₂ and its derivative g′ (closed form: −r·sin e₂·(1 − r²)/root³).
        let g = r * cos2 / root;
        let g_prime = -r * sin2 * (1.0 - r * r) / root.powi(3);
        let e2_dot = theta_dot / (1.0 + g);
        let e2_ddot = (theta_ddot - g_prime * e2_dot * e2_dot) / (1.0 + g);
        let e1 = -(r * sin2).asin();
        let e1_dot = -g * e2_dot;
        let e1_ddot = -g_prime * e2_dot * e2_dot - g * e2_ddot;
        LinkMotion {
            shank: [e2, e2_dot, e2_ddot],
            thigh: [e1, e1_dot, e1_ddot],
        }
    }

    /// Knee, shank centre of mass and foot centre of mass: positions and accelerations (hip at
    /// the origin, x forward, y up).
    pub fn points(&self, links: &LinkMotion) -> [([f64; 2], [f64; 2]); 3] {
        let p = &self.parameters;
        // u(e) = (−sin e, −cos e) and its second time derivative.
        let direction = |[e, v, a]: [f64; 3]| {
            let (s, c) = e.sin_cos();
            ([-s, -c], [s * v * v - c * a, c * v * v + s * a])
        };
        let (u1, u1_ddot) = direction(links.thigh);
        let (u2, u2_ddot) = direction(links.shank);
        let along = |base: [f64; 2], u: [f64; 2], length: f64| {
            [base[0] + length * u[0], base[1] + length * u[1]]
        };
        let knee = (
            along([0.0; 2], u1, p.thigh_length_m),
            along([0.0; 2], u1_ddot, p.thigh_length_m),
        );
        let shank = (
            along(knee.0, u2, p.shank_com_m),
            along(knee.1, u2_ddot, p.shank_com_m),
        );
        let ankle = (
            along(knee.0, u2, p.shank_length_m),
            along(knee.1, u2_ddot, p.shank_length_m),
        );
        let foot = ([ankle.0[0] + p.foot_com_forward_m, ankle.0[1]], ankle.1);
        [knee, shank, foot]
    }

    /// τ_dyn: the knee flexion torque that moves the links along θ_h(t) without the actuator.
    pub fn knee_torque_nm(&self, knee: [f64; 3]) -> f64 {
        let p = &self.parameters;
        let links = self.links(knee);
        let [(k, _), (c2, a2), (c3, a3)] = self.points(&links);
        let moment = |c: [f64; 2], a: [f64; 2], m: f64| {
            let r = [c[0] - k[0], c[1] - k[1]];
            // a − g with g = (0, −9.81).
            let w = [a[0], a[1] + GRAVITY_M_PER_S2];
            m * (r[0] * w[1] - r[1] * w[0])
        };
        p.shank_inertia_kg_m2 * links.shank[2]
            - moment(c2, a2, p.shank_mass_kg)
            - moment(c3, a3, p.foot_mass_kg)
            + p.knee_damping_nm_s_per_rad * knee[1]
    }

    /// L_a(θ_h) and dL_a/dθ_h, d²L_a/dθ_h².
    pub fn actuator_length(&self, theta: f64) -> (f64, f64, f64) {
        let p = &self.parameters;
        let (a1, b1) = (p.thigh_attachment_along_m, p.thigh_attachment_offset_m);
        let (a2, b2) = (p.shank_attachment_along_m, p.shank_attachment_offset_m);
        let (c, s) = (b1 * b2 - a1 * a2, a1 * b2 + a2 * b1);
        let (sin, cos) = theta.sin_cos();
        let squared = a1 * a1 + b1 * b1 + a2 * a2 + b2 * b2 - 2.0 * c * cos - 2.0 * s * sin;
        let length = squared.sqrt();
        // d(L²)/dθ = 2c·sin θ − 2s·cos θ; d²(L²)/dθ² = 2c·cos θ + 2s·sin θ.
        let d1 = 2.0 * c * sin - 2.0 * s * cos;
        let d2 = 2.0 * c * cos + 2.0 * s * sin;
        let first = d1 / (2.0 * length);
        let second = (d2 - 2.0 * first * first) / (2.0 * length);
        (length, first, second)
    }

    /// L_e0 of Eq. 25.
    pub fn rest_length_m(&self) -> f64 {
        self.actuator_length(0.0).0
    }

    /// x_h = L_a − L_e0, ẋ_h, ẍ_h for a knee motion, and the lever dL_a/dθ_h.
    pub fn actuator_stroke(&self, knee: [f64; 3]) -> ([f64; 3], f64) {
        let (length, first, second) = self.actuator_length(knee[0]);
        (
            [
                length - self.rest_length_m(),
                first * knee[1],
                second * knee[1] * knee[1] + first * knee[2],
            ],
            first,
        )
    }

    /// Eq. 27 and Eq. 30's K_s′, B_s′.
    pub fn linearized(&self) -> LinearVSwing {
        let p = &self.parameters;
        let share = p.thigh_length_m / (p.thigh_length_m + p.shank_length_m);
        let lever = self.actuator_length(0.0).1;
        LinearVSwing {
            inertia: (p.shank_inertia_kg_m2 + p.shank_mass_kg * p.shank_com_m.powi(2)
                - p.shank_mass_kg * p.shank_length_m * p.shank_com_m)
                * share,
            damping: p.knee_damping_nm_s_per_rad,
            stiffness: (p.shank_mass_kg * p.shank_com_m + p.foot_mass_kg * p.shank_length_m)
                * GRAVITY_M_PER_S2
                * share,
            lever_m_per_rad: lever,
            spring_stiffness_nm_per_rad: lever * lever * p.spring_stiffness_n_per_m,
            spring_damping_nm_s_per_rad: lever * lever * p.spring_damping_n_s_per_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lever_and_rest_length_are_those_of_eq_25() {
        let v = VSwing::new(VSwingParameters::default());
        assert!((v.rest_length_m() - 0.55).abs() < 1e-15);
        let lin = v.linearized();
        assert!((lin.lever_m_per_rad + 0.0275 / 0.55).abs() < 1e-15);
        assert!((lin.spring_stiffness_nm_per_rad - 21.5).abs() < 1e-12);
    }

    #[test]
    fn actuator_length_derivatives_match_finite_differences() {
        let v = VSwing::new(VSwingParameters::default());
        let h = 1e-5;
        for theta in [0.0, 0.3, 0.8, 1.4] {
            let (_, d1, d2) = v.actuator_length(theta);
            let (lp, _, _) = v.actuator_length(theta + h);
            let (lm, _, _) = v.actuator_length(theta - h);
            let (l0, _, _) = v.actuator_length(theta);
            assert!((d1 - (lp - lm) / (2.0 * h)).abs() < 1e-9, "{theta}");
            assert!(
                (d2 - (lp - 2.0 * l0 + lm) / (h * h)).abs() < 1e-4,
                "{theta}"
            );
        }
    }

    #[test]
    fn the_ankle_stays_below_the_hip_and_accelerations_match_the_positions() {
        let v = VSwing::new(VSwingParameters::default());
        // θ_h(t) = 0.6 + 0.5·sin(3t): the analytic accelerations against second differences of
        // the positions along the path.
        let knee = |t: f64| {
            [
                0.6 + 0.5 * (3.0 * t).sin(),
                1.5 * (3.0 * t).cos(),
                -4.5 * (3.0 * t).sin(),
            ]
        };
        let h = 1e-4;
        for t in [0.1, 0.7, 1.3] {
            let points = |t: f64| v.points(&v.links(knee(t)));
            let (before, now, after) = (points(t - h), points(t), points(t + h));
            let ankle_x = now[2].0[0] - v.parameters.foot_com_forward_m;
            assert!(ankle_x.abs() < 1e-14, "ankle off the vertical by {ankle_x}");
            let links = v.links(knee(t));
            assert!((links.shank[0] - links.thigh[0] - knee(t)[0]).abs() < 1e-14);
            for body in 0..3 {
                for axis in 0..2 {
                    let fd = (after[body].0[axis] - 2.0 * now[body].0[axis] + before[body].0[axis])
                        / (h * h);
                    let analytic = now[body].1[axis];
                    assert!(
                        (fd - analytic).abs() < 1e-5 * analytic.abs().max(1.0),
                        "t {t} body {body} axis {axis}: {fd} vs {analytic}"
                    );
                }
            }
        }
    }

    #[test]
    fn small_motions_give_the_linear_coefficients_of_eq_27() {
        let v = VSwing::new(VSwingParameters::default());
        let lin = v.linearized();
        let theta = 1e-6;
        // Static: G_h^u·θ; pure acceleration at θ = 0: M_h^u·θ̈; pure velocity: V_h^u·θ̇.
        let static_torque = v.knee_torque_nm([theta, 0.0, 0.0]) / theta;
        let inertia = v.knee_torque_nm([0.0, 0.0, 1.0]);
        let damping = v.knee_torque_nm([0.0, 1e-6, 0.0]) / 1e-6;
        assert!((static_torque - lin.stiffness).abs() < 1e-6 * lin.stiffness);
        assert!((inertia - lin.inertia).abs() < 1e-12);
        assert!((damping - lin.damping).abs() < 1e-6);
        // Eq. 27 on Table 1 evaluated independently (numpy, the command in tests/vswing_checks.rs).
        assert!((lin.inertia - 0.042_563_234_728_506_78).abs() < 1e-15);
        assert!((lin.stiffness - 8.936_511_052_601_81).abs() < 1e-12);
    }
}
