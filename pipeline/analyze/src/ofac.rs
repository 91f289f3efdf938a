//! The OFAC design procedure of paper 001: the measures of Eq. 4–6, the nominal stability
//! bounds of Eq. 32, passivity, the robustness constraints of Eq. 9 and Eq. 13 (through
//! [`crate::mu`]) and the optimization of Eq. 14 over (α, β), on the linearized VSwing model
//! (Eq. 29–31, `emgpipe_replay::vswing`).
//!
//! **Frequency grids.** The nominal constraints of Eq. 14 hold "∀ω ∈ [0, ω_f]"; they are checked
//! on `band_points` evenly spaced points of (0, ω_f] (ω = 0 itself is a limit: the comfort ratio
//! divides by ∠Yᵘ(0) = 0, and is taken at the first grid point instead). The μ constraints hold
//! "∀ω"; they are checked on `mu_points` log-spaced points from `mu_min_rad_per_s` to
//! `mu_max_rad_per_s`.
//!
//! **Phase.** ∠Y of 1/(M s² + V s + G) is taken continuous from 0 at ω = 0, −atan2(Vω, G − Mω²),
//! so a stable second order runs from 0 to −180°; the comfort condition compares these.
//!
//! **Passivity.** An integral admittance Y (torque to angle) is passive when s·Y is positive
//! real; for 1/(M s² + V s + G) with M, G > 0 that is V ≥ 0, the same as its phase staying in
//! [−180°, 0] (paper 001 §2, its ref. [34]). Both are evaluated; the report uses the phase test
//! on the grid, the closed form is the check.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::mu::{UncertainPair, UncertaintyReading, C64};
use emgpipe_replay::vswing::{Admittance, LinearVSwing};

/// A first-order weight (a·s + b)/(s + c), the form of Eq. 41 and Eq. 42.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirstOrderWeight {
    /// a of (a·s + b)/(s + c).
    pub numerator_s: f64,
    /// b.
    pub numerator_1: f64,
    /// c [rad/s].
    pub pole_rad_per_s: f64,
}

impl FirstOrderWeight {
    /// The weight at `s`.
    pub fn at(&self, s: C64) -> C64 {
        (s * self.numerator_s + self.numerator_1) / (s + self.pole_rad_per_s)
    }
}

/// The design problem of Eq. 14.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OfacDesign {
    /// ω_f [rad/s] (§7.1: 20).
    pub band_rad_per_s: f64,
    /// The lower bound on PA(ω) over the band (0; the relaxed case of §7.1: −0.2).
    pub min_point_assistance: f64,
    /// δ of the comfort condition (0.2; relaxed: 0.4).
    pub comfort_delta: f64,
    /// p_M = p_V = p_G (Eq. 41: (0.5 s + 3)/(s + 20)).
    pub uncertainty_weight: FirstOrderWeight,
    /// W_p (Eq. 42: (0.1 s + 50)/(s + 45)).
    pub performance_weight: FirstOrderWeight,
    /// W_p is multiplied by this (1; relaxed: 0.8).
    pub performance_weight_scale: f64,
    /// The reading of Δ.
    pub reading: UncertaintyReading,
    /// Whether μ_Δh(M₁₁ᵃ) ≤ 1 and μ_Δp(Mᵒ) ≤ 1 are constraints (Eq. 14) or only reported.
    pub robust_constraints: bool,
    /// Points of the band where PA and comfort are checked.
    pub band_points: usize,
    /// Points of the μ grid.
    pub mu_points: usize,
    /// Lowest μ frequency [rad/s].
    pub mu_min_rad_per_s: f64,
    /// Highest μ frequency [rad/s].
    pub mu_max_rad_per_s: f64,
    /// Simpson intervals of Eq. 5.
    pub assistance_intervals: usize,
    /// The global grid over α and β.
    pub alpha_min: f64,
    /// See `alpha_min`.
    pub alpha_max: f64,
    /// Smallest β of the grid [s].
    pub beta_min_s: f64,
    /// Largest β of the grid [s].
    pub beta_max_s: f64,
    /// Grid points per axis.
    pub grid_points: usize,
}

impl Default for OfacDesign {
    fn default() -> Self {
        Self {
            band_rad_per_s: 20.0,
            min_point_assistance: 0.0,
            comfort_delta: 0.2,
            uncertainty_weight: FirstOrderWeight {
                numerator_s: 0.5,
                numerator_1: 3.0,
                pole_rad_per_s: 20.0,
            },
            performance_weight: FirstOrderWeight {
                numerator_s: 0.1,
                numerator_1: 50.0,
                pole_rad_per_s: 45.0,
            },
            performance_weight_scale: 1.0,
            reading: UncertaintyReading::default(),
            robust_constraints: true,
            band_points: 200,
            mu_points: 200,
            mu_min_rad_per_s: 0.01,
            mu_max_rad_per_s: 1000.0,
            assistance_intervals: 2000,
            alpha_min: 0.9,
            alpha_max: 1.4,
            beta_min_s: 0.0,
            beta_max_s: 0.08,
            grid_points: 41,
        }
    }
}

impl OfacDesign {
    /// The relaxed case of §7.1 (Fig. 16): PA ≥ −0.2, δ = 0.4, 0.8·W_p.
    pub fn relaxed() -> Self {
        Self {
            min_point_assistance: -0.2,
            comfort_delta: 0.4,
            performance_weight_scale: 0.8,
            ..Self::default()
        }
    }

    /// Checks the settings, naming the field out of range.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "analyze.ofac.{name} must be finite and > 0, got {v}"
                ))
            }
        };
        positive("band_rad_per_s", self.band_rad_per_s)?;
        positive("comfort_delta", self.comfort_delta)?;
        positive("performance_weight_scale", self.performance_weight_scale)?;
        positive("mu_min_rad_per_s", self.mu_min_rad_per_s)?;
        if self.mu_max_rad_per_s.partial_cmp(&self.mu_min_rad_per_s) != Some(Ordering::Greater) {
            return Err(format!(
                "analyze.ofac.mu_max_rad_per_s must exceed mu_min_rad_per_s ({}), got {}",
                self.mu_min_rad_per_s, self.mu_max_rad_per_s
            ));
        }
        if !self.min_point_assistance.is_finite() {
            return Err("analyze.ofac.min_point_assistance must be finite".into());
        }
        for (name, w) in [
            ("uncertainty_weight", self.uncertainty_weight),
            ("performance_weight", self.performance_weight),
        ] {
            if !(w.numerator_s.is_finite()
                && w.numerator_1.is_finite()
                && w.pole_rad_per_s.is_finite()
                && w.pole_rad_per_s > 0.0)
            {
                return Err(format!(
                    "analyze.ofac.{name} needs finite numerator terms and a pole > 0 rad/s (a stable weight)"
                ));
            }
        }
        for (name, n, min) in [
            ("band_points", self.band_points, 10),
            ("mu_points", self.mu_points, 10),
            ("assistance_intervals", self.assistance_intervals, 10),
            ("grid_points", self.grid_points, 3),
        ] {
            if n < min {
                return Err(format!("analyze.ofac.{name} must be ≥ {min}, got {n}"));
            }
        }
        if !(self.alpha_max > self.alpha_min
            && self.alpha_min.is_finite()
            && self.alpha_max.is_finite())
        {
            return Err("analyze.ofac.alpha_min must be below alpha_max (both finite)".into());
        }
        if !(self.beta_max_s > self.beta_min_s
            && self.beta_min_s.is_finite()
            && self.beta_max_s.is_finite())
        {
            return Err("analyze.ofac.beta_min_s must be below beta_max_s (both finite)".into());
        }
        Ok(())
    }

    /// The band's frequencies: ω_f·k/n for k = 1..n [rad/s].
    pub fn band_grid(&self) -> Vec<f64> {
        let n = self.band_points;
        (1..=n)
            .map(|k| self.band_rad_per_s * k as f64 / n as f64)
            .collect()
    }

    /// The μ grid, log-spaced [rad/s].
    pub fn mu_grid(&self) -> Vec<f64> {
        crate::poly::log_grid(self.mu_min_rad_per_s, self.mu_max_rad_per_s, self.mu_points)
    }
}

/// |Y(jω)| and ∠Y(jω) of 1/(M s² + V s + G), the phase continuous from 0.
pub fn admittance(coefficients: Admittance, omega: f64) -> (f64, f64) {
    let (m, v, g) = coefficients;
    let re = g - m * omega * omega;
    let im = v * omega;
    (1.0 / re.hypot(im), -im.atan2(re))
}

fn impedance(coefficients: Admittance, s: C64) -> C64 {
    let (m, v, g) = coefficients;
    s * s * m + s * v + g
}

/// Eq. 6.
pub fn point_assistance(plant: &LinearVSwing, alpha: f64, beta: f64, omega: f64) -> f64 {
    let (ya, _) = admittance(plant.assisted(alpha, beta), omega);
    let (yu, _) = admittance(plant.unassisted(), omega);
    (ya - yu) / yu
}

/// The comfort ratio of Eq. 4/14: |(∠Yᵃ − ∠Yᵘ)/∠Yᵘ|.
pub fn comfort_ratio(plant: &LinearVSwing, alpha: f64, beta: f64, omega: f64) -> f64 {
    let (_, pa) = admittance(plant.assisted(alpha, beta), omega);
    let (_, pu) = admittance(plant.unassisted(), omega);
    ((pa - pu) / pu).abs()
}

/// Eq. 32: (α bound, β bound) for the nominal assisted system's stability.
pub fn stability_bounds(plant: &LinearVSwing, alpha: f64) -> (f64, f64) {
    let k = plant.spring_stiffness_nm_per_rad;
    let b = plant.spring_damping_nm_s_per_rad;
    (
        1.0 + plant.stiffness / k,
        ((plant.damping - b * (alpha - 1.0)) / k).min(plant.inertia / b),
    )
}

/// Everything the design map holds for one (α, β).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignPoint {
    /// α.
    pub alpha: f64,
    /// β [s].
    pub beta_s: f64,
    /// Eq. 5.
    pub mean_assistance: f64,
    /// min over the band of PA(ω) − the bound (≥ 0 satisfies the constraint).
    pub point_assistance_margin: f64,
    /// δ − max over the band of the comfort ratio.
    pub comfort_margin: f64,
    /// Eq. 32 (strict), which for this second-order system is also the Routh–Hurwitz test.
    pub stable: bool,
    /// The phase test on the μ grid.
    pub passive: bool,
    /// max over the μ grid of μ_Δh(M₁₁ᵃ) (NaN when not computed: nominally infeasible).
    pub robust_stability_mu: f64,
    /// max over the μ grid of μ_Δp(Mᵒ).
    pub robust_performance_mu: f64,
    /// Every constraint of Eq. 14 holds.
    pub feasible: bool,
}

/// The perturbation data of one frequency for the μ module.
pub fn uncertain_pair(
    plant: &LinearVSwing,
    design: &OfacDesign,
    alpha: f64,
    beta: f64,
    omega: f64,
) -> UncertainPair {
    let s = C64::new(0.0, omega);
    let p = design.uncertainty_weight.at(s);
    UncertainPair {
        q: [
            p * s * s * plant.inertia,
            p * s * plant.damping,
            p * plant.stiffness,
        ],
        unassisted: impedance(plant.unassisted(), s),
        assisted: impedance(plant.assisted(alpha, beta), s),
        performance_weight: design.performance_weight.at(s) * design.performance_weight_scale,
    }
}

/// (μ_RS, μ_RP) curves on the μ grid.
pub fn mu_curves(
    plant: &LinearVSwing,
    design: &OfacDesign,
    reading: UncertaintyReading,
    alpha: f64,
    beta: f64,
) -> Vec<(f64, f64, f64)> {
    design
        .mu_grid()
        .into_iter()
        .map(|w| {
            let pair = uncertain_pair(plant, design, alpha, beta, w);
            (
                w,
                pair.robust_stability(reading.field),
                pair.robust_performance(reading),
            )
        })
        .collect()
}

/// Evaluates (α, β) against every constraint of Eq. 14. μ is computed only where the nominal
/// constraints hold (it is a hard constraint on top of them, and by far the costliest).
pub fn evaluate(plant: &LinearVSwing, design: &OfacDesign, alpha: f64, beta: f64) -> DesignPoint {
    let band = design.band_grid();
    let assisted = plant.assisted(alpha, beta);
    let (alpha_bound, beta_bound) = stability_bounds(plant, alpha);
    let stable = alpha < alpha_bound && beta < beta_bound;
    let mean_assistance = plant.mean_assistance_ratio(
        alpha,
        beta,
        design.band_rad_per_s,
        design.assistance_intervals,
    );
    let point_assistance_margin = band
        .iter()
        .map(|&w| point_assistance(plant, alpha, beta, w))
        .fold(f64::INFINITY, f64::min)
        - design.min_point_assistance;
    let comfort_margin = design.comfort_delta
        - band
            .iter()
            .map(|&w| comfort_ratio(plant, alpha, beta, w))
            .fold(0.0, f64::max);
    let passive = stable
        && design.mu_grid().iter().all(|&w| {
            let (_, phase) = admittance(assisted, w);
            (-std::f64::consts::PI..=0.0).contains(&phase)
        });
    let nominal = stable && passive && point_assistance_margin >= 0.0 && comfort_margin >= 0.0;
    let (mut rs, mut rp) = (f64::NAN, f64::NAN);
    if nominal {
        let curves = mu_curves(plant, design, design.reading, alpha, beta);
        rs = curves.iter().map(|c| c.1).fold(0.0, f64::max);
        rp = curves.iter().map(|c| c.2).fold(0.0, f64::max);
    }
    let feasible = nominal && (!design.robust_constraints || (rs <= 1.0 && rp <= 1.0));
    DesignPoint {
        alpha,
        beta_s: beta,
        mean_assistance,
        point_assistance_margin,
        comfort_margin,
        stable,
        passive,
        robust_stability_mu: rs,
        robust_performance_mu: rp,
        feasible,
    }
}

/// The global grid of Eq. 14's (α, β) (row-major: β fastest), then a compass search from the
/// best feasible grid point that accepts only feasible moves that raise A(ω_f), halving its step
/// to 1e-7 of the grid's span. `None` when no grid point is feasible.
pub fn optimize(
    plant: &LinearVSwing,
    design: &OfacDesign,
    map: &[DesignPoint],
) -> Option<DesignPoint> {
    let mut best = *map
        .iter()
        .filter(|p| p.feasible)
        .max_by(|a, b| a.mean_assistance.total_cmp(&b.mean_assistance))?;
    let n = (design.grid_points - 1) as f64;
    let mut step = [
        (design.alpha_max - design.alpha_min) / n,
        (design.beta_max_s - design.beta_min_s) / n,
    ];
    let floor = [step[0] * 1e-7, step[1] * 1e-7];
    while step[0] > floor[0] || step[1] > floor[1] {
        let mut improved = false;
        for (da, db) in [
            (step[0], 0.0),
            (-step[0], 0.0),
            (0.0, step[1]),
            (0.0, -step[1]),
            (step[0], step[1]),
            (-step[0], -step[1]),
            (step[0], -step[1]),
            (-step[0], step[1]),
        ] {
            let candidate = evaluate(plant, design, best.alpha + da, best.beta_s + db);
            if candidate.feasible && candidate.mean_assistance > best.mean_assistance {
                best = candidate;
                improved = true;
                break;
            }
        }
        if !improved {
            step = [step[0] * 0.5, step[1] * 0.5];
        }
    }
    Some(best)
}

/// The (α, β) grid of the design map.
pub fn design_grid(design: &OfacDesign) -> Vec<(f64, f64)> {
    let n = design.grid_points;
    let at = |lo: f64, hi: f64, k: usize| lo + (hi - lo) * k as f64 / (n - 1) as f64;
    (0..n)
        .flat_map(|i| {
            (0..n).map(move |j| {
                (
                    at(design.alpha_min, design.alpha_max, i),
                    at(design.beta_min_s, design.beta_max_s, j),
                )
            })
        })
        .collect()
}
