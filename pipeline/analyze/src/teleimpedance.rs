//! The tele-impedance loop of paper 000 §6.2–6.3 in the frequency domain and in state space.
//!
//! **Eq. 19–23.** With G_h = I_h s² + B_h s, G_s = K_s, G_e = I_e s² + B_e s, the controller's
//! virtual impedance G_c = K_c + b·K_c·s (Eq. 21, perfect torque tracking) and the equilibrium
//! X_eq = G_f·τ_h with G_f = k_f/s (Eq. 22, the dead band left out), eliminating τ_m and τ_h
//! gives, with G_hs = G_h + G_s, G_es = G_e + G_s, P = G_es·G_hs + n·G_c·G_hs − G_s² and n the
//! gain's side (below):
//!
//! ```text
//! X_h = (G_es + n·G_c + n·G_f·G_c·G_s) / (G_f·P) · X_eq  +  (G_es + n·G_c) / P · τ_g
//! ```
//!
//! Eq. 23 prints the denominator G_f·P and the τ_g term exactly so, but its first numerator as
//! N·G_f·G_c + N·G_c + G_es: the first term lacks the factor G_s, which its units demand
//! (N·G_f·G_c is dimensionless, the other two are N·m/rad). [`TransferReading::Rederived`] (the
//! default) keeps G_s; [`TransferReading::AsPrinted`] drops it for comparison. The paper calls
//! the first ratio X_h/X_e (Fig. 11); its denominator shows it is X_h/X_eq, the knee's response
//! to the equilibrium the EMG sets, and emgpipe names it so (`x_h_over_x_eq`). Its product with
//! G_f, X_h/τ_h, is the assisted knee's admittance to the user's own torque (`x_h_over_tau_h`).
//!
//! **The gear.** Eq. 20 writes N·τ_m, the motor torque τ_m = G_c·(X_eq − X_e) times the gear
//! ratio, so K_c would be a motor-side gain (N = 100 multiplies it). Eq. 28 of §6.3, and the
//! replay's controller, apply τ_e = −K_c·θ_e at the link. [`GainSide::Link`] (n = 1, the default)
//! is that reading; [`GainSide::Motor`] (n = N) is Eq. 20 as printed.
//!
//! **Eq. 29–36, state space.** z = [q, θ_e, q̇, θ̇_e], ż = A(K_c)·z = (A₀ + A_var(K_c))·z. Two
//! printed signs are open:
//! - gravity: Eq. 30 puts G = diag(−m g l, 0) on the right of Eq. 29, a restoring torque; for a
//!   flexion angle with the body on the thigh it is +m g l (see `emgpipe_replay::plant`), which
//!   destabilizes. [`emgpipe_replay::plant::Gravity`] selects it (`AsPrinted`, `Flexion`, `Off`);
//! - the active damping: Eq. 32 adds +M⁻¹·B_c·ẋ with B_c = diag(0, −b K_c), a damping; Eq. 36
//!   prints −M⁻¹·B_c in A_var, which makes it an anti-damping. [`DampingSign::Eq32`] (default)
//!   or [`DampingSign::Eq36AsPrinted`].

use nalgebra::{Matrix4, SMatrix};
use serde::{Deserialize, Serialize};

use crate::poly::{Poly, TransferFunction, C64};
use emgpipe_replay::plant::{Gravity, SeaKneeParameters};

const GRAVITY_M_PER_S2: f64 = 9.81;

/// Where the controller's K_c acts (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GainSide {
    /// K_c at the link (n = 1).
    #[default]
    Link,
    /// K_c before the gear (n = N).
    Motor,
}

/// Eq. 23's first numerator (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TransferReading {
    /// With G_s in the first numerator.
    #[default]
    Rederived,
    /// As printed, without it.
    AsPrinted,
}

/// The sign of the active damping in A_var (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingSign {
    /// +M⁻¹·B_c: a damping (Eq. 32).
    #[default]
    Eq32,
    /// −M⁻¹·B_c: an anti-damping (Eq. 36 as printed).
    Eq36AsPrinted,
}

/// The human–exoskeleton loop with the tele-impedance controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleImpedanceLoop {
    /// Eq. 18's constants.
    pub plant: SeaKneeParameters,
    /// b of B_c = b·K_c [s].
    pub damping_ratio_s: f64,
    /// k_f of Eq. 16/22 [rad/(N·m·s)].
    pub sensitivity: f64,
    /// Where K_c acts.
    pub gain_side: GainSide,
    /// Eq. 23's reading.
    pub reading: TransferReading,
    /// The gravity reading.
    pub gravity: Gravity,
    /// The damping-sign reading.
    pub damping_sign: DampingSign,
}

impl TeleImpedanceLoop {
    fn human_inertia(&self) -> f64 {
        self.plant.body_mass_kg * self.plant.com_distance_m.powi(2)
    }

    /// The multiplier of G_c: 1 at the link, N at the motor.
    fn n(&self) -> f64 {
        match self.gain_side {
            GainSide::Link => 1.0,
            GainSide::Motor => self.plant.gear_ratio,
        }
    }

    fn with_series_stiffness(&self, k_s: f64) -> Self {
        let mut out = *self;
        out.plant.series_stiffness_nm_per_rad = k_s;
        out
    }

    /// (G_hs, G_es, n·G_c, G_s) as polynomials in s.
    fn blocks(&self, k_c: f64) -> (Poly, Poly, Poly, f64) {
        let p = &self.plant;
        let k_s = p.series_stiffness_nm_per_rad;
        let g_hs = Poly::quadratic(self.human_inertia(), p.human_damping_nm_s_per_rad, k_s);
        let g_es = Poly::quadratic(p.exo_inertia_kg_m2, p.exo_damping_nm_s_per_rad, k_s);
        let n_g_c = Poly::linear(self.damping_ratio_s * k_c, k_c).scale(self.n());
        (g_hs, g_es, n_g_c, k_s)
    }

    /// P(s) = G_es·G_hs + n·G_c·G_hs − G_s²: the characteristic polynomial of the loop (its
    /// roots are the poles of every transfer below, G_f's integrator aside).
    pub fn characteristic(&self, k_c: f64) -> Poly {
        let (g_hs, g_es, n_g_c, k_s) = self.blocks(k_c);
        g_es.mul(&g_hs)
            .add(&n_g_c.mul(&g_hs))
            .sub(&Poly::constant(k_s * k_s))
    }

    /// X_h/X_eq (Eq. 23's first term, the paper's "X_h/X_e"), numerator and denominator
    /// multiplied by s to clear G_f = k_f/s.
    pub fn knee_over_equilibrium(&self, k_c: f64) -> TransferFunction {
        let (_, g_es, n_g_c, k_s) = self.blocks(k_c);
        let k_f = self.sensitivity;
        let feedforward = match self.reading {
            TransferReading::Rederived => n_g_c.scale(k_f * k_s),
            TransferReading::AsPrinted => n_g_c.scale(k_f),
        };
        TransferFunction {
            numerator: g_es.add(&n_g_c).shift().add(&feedforward),
            denominator: self.characteristic(k_c).scale(k_f),
        }
    }

    /// X_h/τ_h = G_f·X_h/X_eq: the assisted knee's admittance to the user's torque.
    pub fn knee_over_human_torque(&self, k_c: f64) -> TransferFunction {
        let h = self.knee_over_equilibrium(k_c);
        TransferFunction {
            numerator: h.numerator.scale(self.sensitivity),
            denominator: h.denominator.shift(),
        }
    }

    /// X_h/τ_g (Eq. 23's second term; as printed and re-derived agree).
    pub fn knee_over_gravity_torque(&self, k_c: f64) -> TransferFunction {
        let (_, g_es, n_g_c, _) = self.blocks(k_c);
        TransferFunction {
            numerator: g_es.add(&n_g_c),
            denominator: self.characteristic(k_c),
        }
    }

    /// A(K_c) of Eq. 34–36 with the configured gravity and damping signs.
    pub fn state_matrix(&self, k_c: f64) -> Matrix4<f64> {
        let p = &self.plant;
        let (i_h, i_e) = (self.human_inertia(), p.exo_inertia_kg_m2);
        let k_s = p.series_stiffness_nm_per_rad;
        let weight = p.body_mass_kg * GRAVITY_M_PER_S2 * p.com_distance_m;
        // Eq. 30: the linear gravity "matrix" on the right of Eq. 29.
        let g = match self.gravity {
            Gravity::AsPrinted => -weight,
            Gravity::Flexion => weight,
            Gravity::Off => 0.0,
        };
        let n_k_c = self.n() * k_c;
        let n_b_c = self.n() * self.damping_ratio_s * k_c;
        // −M⁻¹·B + (sign)·M⁻¹·B_c, B_c = diag(0, −n b K_c).
        let active_damping = match self.damping_sign {
            DampingSign::Eq32 => -n_b_c,
            DampingSign::Eq36AsPrinted => n_b_c,
        };
        let mut a = Matrix4::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        // q̈ = (−K_s q + K_s θ_e + g q − B_h q̇)/I_h
        a[(2, 0)] = (-k_s + g) / i_h;
        a[(2, 1)] = k_s / i_h;
        a[(2, 2)] = -p.human_damping_nm_s_per_rad / i_h;
        // θ̈_e = (K_s q − K_s θ_e − n K_c θ_e − B_e θ̇_e ± n b K_c θ̇_e)/I_e
        a[(3, 0)] = k_s / i_e;
        a[(3, 1)] = (-k_s - n_k_c) / i_e;
        a[(3, 3)] = (-p.exo_damping_nm_s_per_rad + active_damping) / i_e;
        a
    }

    /// The poles as eigenvalues of A(K_c), sorted by real part then imaginary part.
    pub fn state_poles(&self, k_c: f64) -> Vec<C64> {
        let m: SMatrix<f64, 4, 4> = self.state_matrix(k_c);
        let mut poles: Vec<C64> = m.complex_eigenvalues().iter().copied().collect();
        poles.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        poles
    }

    /// The dominant pole pair (the two poles nearest the imaginary axis) of P(s) for a series
    /// stiffness K_s, as the second-order ω_n and ζ of §6.2 / Fig. 12: ω_n² = p₁p₂,
    /// 2ζω_n = −(p₁ + p₂), which covers a complex pair and two real poles alike.
    pub fn dominant_pair(&self, k_c: f64, k_s: f64) -> DominantPair {
        let poles = self.with_series_stiffness(k_s).characteristic(k_c).roots();
        let mut by_real = poles.clone();
        by_real.sort_by(|a, b| b.re.total_cmp(&a.re));
        let (p1, p2) = (by_real[0], by_real[1]);
        let product = (p1 * p2).re;
        let sum = (p1 + p2).re;
        let natural = product.max(0.0).sqrt();
        DominantPair {
            poles: [p1, p2],
            natural_frequency_rad_per_s: natural,
            damping_ratio: if natural > 0.0 {
                -sum / (2.0 * natural)
            } else {
                f64::NAN
            },
        }
    }
}

/// The dominant pole pair of the loop: the two poles nearest the imaginary axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DominantPair {
    /// The pair.
    pub poles: [C64; 2],
    /// ω_n [rad/s].
    pub natural_frequency_rad_per_s: f64,
    /// ζ.
    pub damping_ratio: f64,
}

/// The resonant peak of |H(jω)| on a grid, refined by a parabola through the three grid points
/// around the maximum (in log ω and dB): (ω at the peak, peak in dB).
pub fn resonant_peak(h: &TransferFunction, omegas: &[f64]) -> (f64, f64) {
    let db: Vec<f64> = omegas
        .iter()
        .map(|&w| 20.0 * h.at_frequency(w).norm().log10())
        .collect();
    let k = (0..db.len())
        .max_by(|&a, &b| db[a].total_cmp(&db[b]))
        .unwrap_or(0);
    if k == 0 || k + 1 >= db.len() {
        return (omegas[k], db[k]);
    }
    let (x0, x1, x2) = (omegas[k - 1].ln(), omegas[k].ln(), omegas[k + 1].ln());
    let (y0, y1, y2) = (db[k - 1], db[k], db[k + 1]);
    let d = (x0 - x1) * (x0 - x2) * (x1 - x2);
    let a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / d;
    let b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / d;
    if a >= 0.0 {
        return (omegas[k], db[k]);
    }
    let x = -b / (2.0 * a);
    let w = x.exp();
    (w, 20.0 * h.at_frequency(w).norm().log10())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// §5/§6.2's loop: b = 0.01 s, k_f = 0.034, K_c at the link, Eq. 23 re-derived.
    fn paper() -> TeleImpedanceLoop {
        crate::TeleImpedanceAnalysis::default().loop_for(Gravity::Off, DampingSign::Eq32)
    }

    /// The transfer functions against Eq. 19–22 solved as a linear system at one frequency,
    /// with complex arithmetic written out independently of the polynomial route.
    #[test]
    fn the_transfers_solve_eq_19_to_22() {
        let l = paper();
        let p = &l.plant;
        let k_c = 40.0;
        for w in [0.3, 2.0, 9.0, 40.0] {
            let s = C64::new(0.0, w);
            let i_h = p.body_mass_kg * p.com_distance_m.powi(2);
            let g_h = s * s * i_h + s * p.human_damping_nm_s_per_rad;
            let g_e = s * s * p.exo_inertia_kg_m2 + s * p.exo_damping_nm_s_per_rad;
            let g_s = C64::new(p.series_stiffness_nm_per_rad, 0.0);
            let g_c = s * (0.01 * k_c) + k_c;
            let g_f = C64::new(0.034, 0.0) / s;
            // Unknowns X_h, X_e for τ_h = 1, τ_g = 0: (19) and (20)+(21)+(22).
            // (G_h + G_s) X_h − G_s X_e = 1
            // −G_s X_h + (G_e + G_s + G_c) X_e = G_c G_f
            let (a11, a12, a21, a22) = (g_h + g_s, -g_s, -g_s, g_e + g_s + g_c);
            let (b1, b2) = (C64::new(1.0, 0.0), g_c * g_f);
            let det = a11 * a22 - a12 * a21;
            let x_h = (b1 * a22 - a12 * b2) / det;
            let tau = l.knee_over_human_torque(k_c).at(s);
            assert!(
                (tau - x_h).norm() < 1e-12 * x_h.norm(),
                "{w}: {tau} vs {x_h}"
            );
            let eq = l.knee_over_equilibrium(k_c).at(s);
            assert!((eq - x_h / g_f).norm() < 1e-12 * eq.norm(), "{w}");
            // τ_g = 1, τ_h = 0 (so X_eq = 0).
            let x_g = a22 / det;
            let g = l.knee_over_gravity_torque(k_c).at(s);
            assert!((g - x_g).norm() < 1e-12 * g.norm(), "{w}");
        }
    }

    #[test]
    fn state_poles_are_the_roots_of_the_characteristic_polynomial() {
        for k_c in [1.0, 30.0, 1000.0] {
            let l = paper();
            let eig = l.state_poles(k_c);
            let roots = l.characteristic(k_c).roots();
            for e in &eig {
                let nearest = roots
                    .iter()
                    .map(|r| (r - e).norm())
                    .fold(f64::MAX, f64::min);
                assert!(
                    nearest < 1e-8 * e.norm().max(1.0),
                    "{k_c}: {e} vs {roots:?}"
                );
            }
        }
    }
}
