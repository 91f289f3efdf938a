//! Analyze: the controllers' frequency responses, stability and robust design — the analyses
//! that are the main results of paper 000 §6 and paper 001 §3–7, for a plant and a set of
//! readings of the papers that a configuration names.
//!
//! The pure core:
//! - [`poly`]: polynomials and transfer functions, Bode data, roots (Aberth–Ehrlich);
//! - [`teleimpedance`]: paper 000 Eq. 19–23 (re-derived; where Eq. 23 as printed differs, both
//!   are selectable) and the state matrices of Eq. 29–36, with the gravity and damping signs the
//!   paper leaves open;
//! - [`lmi`]: quadratic stability (Eq. 24–27) as an SDP solved by Clarabel, every answer
//!   certified by eigenvalues, and the largest stable K_c range by bisection;
//! - [`mu`]: structured singular values, exact for the paper's uncertainty structure (Eq. 9,
//!   Eq. 13), with general D-scaling upper and search lower bounds;
//! - [`ofac`]: paper 001 Eq. 4–6, 14 and 32: assistance, comfort, passivity, stability, the
//!   design map and the optimum.
//!
//! [`analyze`] runs the configured studies into typed tables ([`Analysis`]);
//! [`analyze_dataset`], the I/O edge, writes them to `<root>/analyze/` (schemas in
//! `schemas/analysis_*.json`).
//!
//! ```
//! use emgpipe_analyze::ofac::{evaluate, OfacDesign};
//! use emgpipe_replay::vswing::{VSwing, VSwingParameters};
//! let plant = VSwing::new(VSwingParameters::default()).linearized();
//! let point = evaluate(&plant, &OfacDesign::default(), 1.078, 0.024);
//! assert!((point.mean_assistance - 0.420).abs() < 1e-3);
//! ```

pub mod lmi;
pub mod mu;
pub mod ofac;
pub mod poly;
pub mod tables;
pub mod teleimpedance;

use std::cmp::Ordering;
use std::path::PathBuf;

use emgpipe_io::{IoError, OutputLayout, Provenance, Stage};
use emgpipe_replay::plant::{Gravity, SeaKneeParameters};
use emgpipe_replay::vswing::{VSwing, VSwingParameters};
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use lmi::{largest_stable_range, QuadraticStability};
use mu::UncertaintyReading;
use ofac::{DesignPoint, OfacDesign};
use teleimpedance::{DampingSign, GainSide, TeleImpedanceLoop, TransferReading};

/// Why the analysis could not run.
#[derive(Debug, thiserror::Error)]
pub enum AnalyzeError {
    /// Writing a table failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The configuration is invalid; the message names the field.
    #[error("{0}")]
    Config(String),
    /// The SDP solver failed on an LMI.
    #[error("the quadratic-stability SDP failed: {0}")]
    Solver(String),
}

/// Paper 000 §6.2–6.3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleImpedanceAnalysis {
    /// Whether the tele-impedance analysis runs.
    pub enabled: bool,
    /// §6.2's constants (M_h = 60 kg, B_h = 2.5, I_e = 0.36, B_e = 0.607, K_s = 200, N = 100).
    pub plant: SeaKneeParameters,
    /// b of B_c = b·K_c [s] (§5: 0.01).
    pub damping_ratio_s: f64,
    /// k_f [rad/(N·m·s)] (§6.2: 0.034).
    pub sensitivity: f64,
    /// Where K_c acts: at the link (Eq. 28) or before the gear (Eq. 20 as printed).
    pub gain_side: GainSide,
    /// Eq. 23's first numerator: re-derived (with G_s) or as printed.
    pub transfer_reading: TransferReading,
    /// K_c values of the Bode curves (Fig. 11: 1–200 N·m/rad).
    pub bode_stiffnesses_nm_per_rad: Vec<f64>,
    /// K_c values of the pole curves (Fig. 12).
    pub pole_stiffnesses_nm_per_rad: Vec<f64>,
    /// K_s values of the pole curves (Fig. 12).
    pub series_stiffnesses_nm_per_rad: Vec<f64>,
    /// Lowest frequency of the Bode data [rad/s].
    pub omega_min_rad_per_s: f64,
    /// Highest frequency [rad/s].
    pub omega_max_rad_per_s: f64,
    /// Frequencies, log-spaced.
    pub omega_points: usize,
    /// §6.3: the K_c range whose quadratic stability is tested ([1, 1000] N·m/rad).
    pub lmi_min_stiffness_nm_per_rad: f64,
    /// See `lmi_min_stiffness_nm_per_rad`.
    pub lmi_max_stiffness_nm_per_rad: f64,
    /// The bisection for the largest stable K_max searches up to this.
    pub lmi_search_limit_nm_per_rad: f64,
    /// Bisection steps of that search.
    pub lmi_bisection_steps: usize,
    /// Gravity readings tested (Eq. 30 as printed, the flexion reading, none).
    pub lmi_gravity: Vec<Gravity>,
    /// Damping-sign readings tested (Eq. 32, Eq. 36 as printed).
    pub lmi_damping_signs: Vec<DampingSign>,
}

impl Default for TeleImpedanceAnalysis {
    fn default() -> Self {
        Self {
            enabled: true,
            plant: SeaKneeParameters::default(),
            damping_ratio_s: 0.01,
            sensitivity: 0.034,
            gain_side: GainSide::Link,
            transfer_reading: TransferReading::Rederived,
            bode_stiffnesses_nm_per_rad: vec![
                1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 50.0, 100.0, 150.0, 200.0,
            ],
            pole_stiffnesses_nm_per_rad: vec![
                1.0, 2.0, 5.0, 10.0, 20.0, 35.0, 50.0, 100.0, 150.0, 200.0,
            ],
            series_stiffnesses_nm_per_rad: vec![50.0, 100.0, 200.0, 400.0, 800.0],
            omega_min_rad_per_s: 0.1,
            omega_max_rad_per_s: 1000.0,
            omega_points: 400,
            lmi_min_stiffness_nm_per_rad: 1.0,
            lmi_max_stiffness_nm_per_rad: 1000.0,
            lmi_search_limit_nm_per_rad: 1e6,
            lmi_bisection_steps: 40,
            lmi_gravity: vec![Gravity::AsPrinted, Gravity::Flexion, Gravity::Off],
            lmi_damping_signs: vec![DampingSign::Eq32, DampingSign::Eq36AsPrinted],
        }
    }
}

impl TeleImpedanceAnalysis {
    /// The loop of these settings under one gravity and damping-sign reading.
    pub fn loop_for(&self, gravity: Gravity, damping_sign: DampingSign) -> TeleImpedanceLoop {
        TeleImpedanceLoop {
            plant: self.plant,
            damping_ratio_s: self.damping_ratio_s,
            sensitivity: self.sensitivity,
            gain_side: self.gain_side,
            reading: self.transfer_reading,
            gravity,
            damping_sign,
        }
    }

    /// Checks the settings, naming the field out of range.
    pub fn validate(&self) -> Result<(), String> {
        let p = &self.plant;
        for (name, v) in [
            ("plant.body_mass_kg", p.body_mass_kg),
            ("plant.com_distance_m", p.com_distance_m),
            ("plant.exo_inertia_kg_m2", p.exo_inertia_kg_m2),
            (
                "plant.series_stiffness_nm_per_rad",
                p.series_stiffness_nm_per_rad,
            ),
            ("plant.gear_ratio", p.gear_ratio),
            ("sensitivity", self.sensitivity),
            ("omega_min_rad_per_s", self.omega_min_rad_per_s),
            (
                "lmi_min_stiffness_nm_per_rad",
                self.lmi_min_stiffness_nm_per_rad,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "analyze.tele_impedance.{name} must be finite and > 0, got {v}"
                ));
            }
        }
        for (name, v) in [
            (
                "plant.human_damping_nm_s_per_rad",
                p.human_damping_nm_s_per_rad,
            ),
            ("plant.exo_damping_nm_s_per_rad", p.exo_damping_nm_s_per_rad),
            ("damping_ratio_s", self.damping_ratio_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "analyze.tele_impedance.{name} must be finite and ≥ 0, got {v}"
                ));
            }
        }
        if self
            .omega_max_rad_per_s
            .partial_cmp(&self.omega_min_rad_per_s)
            != Some(Ordering::Greater)
        {
            return Err(format!(
                "analyze.tele_impedance.omega_max_rad_per_s must exceed omega_min_rad_per_s ({}), got {}",
                self.omega_min_rad_per_s, self.omega_max_rad_per_s
            ));
        }
        if self.omega_points < 10 {
            return Err(format!(
                "analyze.tele_impedance.omega_points must be ≥ 10, got {}",
                self.omega_points
            ));
        }
        let at_least =
            |a: f64, b: f64| matches!(a.partial_cmp(&b), Some(Ordering::Greater | Ordering::Equal));
        if !at_least(
            self.lmi_max_stiffness_nm_per_rad,
            self.lmi_min_stiffness_nm_per_rad,
        ) || !at_least(
            self.lmi_search_limit_nm_per_rad,
            self.lmi_max_stiffness_nm_per_rad,
        ) || !self.lmi_search_limit_nm_per_rad.is_finite()
        {
            return Err("analyze.tele_impedance needs lmi_min_stiffness_nm_per_rad ≤ lmi_max_stiffness_nm_per_rad ≤ lmi_search_limit_nm_per_rad (finite)".into());
        }
        for (name, list) in [
            (
                "bode_stiffnesses_nm_per_rad",
                &self.bode_stiffnesses_nm_per_rad,
            ),
            (
                "pole_stiffnesses_nm_per_rad",
                &self.pole_stiffnesses_nm_per_rad,
            ),
            (
                "series_stiffnesses_nm_per_rad",
                &self.series_stiffnesses_nm_per_rad,
            ),
        ] {
            if let Some(v) = list.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(format!(
                    "analyze.tele_impedance.{name} must hold finite values > 0, got {v}"
                ));
            }
        }
        Ok(())
    }
}

/// The coefficients of a linearized plant given directly (paper 001 Table 2), instead of the
/// VSwing model: Eq. 29–31's M_h^u, V_h^u, G_h^u and the SEA's K_s′, B_s′ at the joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearPlant {
    /// M_h^u [kg·m²].
    pub inertia_kg_m2: f64,
    /// V_h^u [N·m·s/rad].
    pub damping_nm_s_per_rad: f64,
    /// G_h^u [N·m/rad].
    pub stiffness_nm_per_rad: f64,
    /// K_s′ at the joint [N·m/rad].
    pub spring_stiffness_nm_per_rad: f64,
    /// B_s′ at the joint [N·m·s/rad].
    pub spring_damping_nm_s_per_rad: f64,
}

impl LinearPlant {
    fn linear(&self) -> emgpipe_replay::vswing::LinearVSwing {
        emgpipe_replay::vswing::LinearVSwing {
            inertia: self.inertia_kg_m2,
            damping: self.damping_nm_s_per_rad,
            stiffness: self.stiffness_nm_per_rad,
            lever_m_per_rad: 1.0,
            spring_stiffness_nm_per_rad: self.spring_stiffness_nm_per_rad,
            spring_damping_nm_s_per_rad: self.spring_damping_nm_s_per_rad,
        }
    }
}

/// One OFAC design case (the paper's, the relaxed one, or a lab's own).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OfacCase {
    /// The case's name (ASCII letters, digits, `_`, `-`), in the tables and `[replay.vswing] design_case`.
    pub name: String,
    /// The design problem of Eq. 14.
    pub design: OfacDesign,
    /// The plant, when not the VSwing model of `parameters` (Simulation II gives Table 2).
    #[serde(default)]
    pub linear_plant: Option<LinearPlant>,
    /// The paper's result for this case, reported beside ours.
    #[serde(default)]
    pub published: Option<Published>,
}

/// A published design: α, β when the paper prints them, and A(ω_f).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Published {
    /// α, when printed.
    pub alpha: Option<f64>,
    /// β [s], when printed.
    pub beta_s: Option<f64>,
    /// A(ω_f) of Eq. 5.
    pub mean_assistance: f64,
}

/// Paper 001.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OfacAnalysis {
    /// Whether the OFAC analysis runs.
    pub enabled: bool,
    /// Table 1's VSwing values (the same struct as the replay's).
    pub parameters: VSwingParameters,
    /// The design cases.
    pub cases: Vec<OfacCase>,
    /// Each case is designed once per reading of Δ listed here (the case's own `reading` is
    /// replaced), its map, optimum and μ curves tagged with the reading.
    pub readings: Vec<UncertaintyReading>,
}

impl Default for OfacAnalysis {
    fn default() -> Self {
        Self {
            enabled: true,
            parameters: VSwingParameters::default(),
            cases: vec![
                OfacCase {
                    name: "simulation_1".into(),
                    design: OfacDesign::default(),
                    linear_plant: None,
                    published: Some(Published {
                        alpha: Some(1.078),
                        beta_s: Some(0.024),
                        mean_assistance: 0.43,
                    }),
                },
                OfacCase {
                    name: "simulation_1_relaxed".into(),
                    design: OfacDesign::relaxed(),
                    linear_plant: None,
                    published: Some(Published {
                        alpha: None,
                        beta_s: None,
                        mean_assistance: 0.93,
                    }),
                },
                // §7.2: Table 2's overall coefficients, the contact compliance as the SEA
                // (K_s = 1905, B_s = 9.47, taken at the joint: the paper gives no lever), the
                // weights of Eq. 43–44. The paper does not give ω_f here; Simulation I's 20 rad/s
                // is kept. The grid spans Eq. 32's stable region for this plant,
                // α < 1 + G/K′ = 1.029 and β < V/K′ = 0.0018 s (Simulation I's grid would leave
                // it a sliver of one cell).
                OfacCase {
                    name: "simulation_2".into(),
                    design: OfacDesign {
                        uncertainty_weight: ofac::FirstOrderWeight {
                            numerator_s: 0.15,
                            numerator_1: 1.5,
                            pole_rad_per_s: 15.0,
                        },
                        performance_weight: ofac::FirstOrderWeight {
                            numerator_s: 0.1,
                            numerator_1: 47.0,
                            pole_rad_per_s: 45.0,
                        },
                        alpha_min: 0.97,
                        alpha_max: 1.03,
                        beta_min_s: 0.0,
                        beta_max_s: 0.002,
                        ..OfacDesign::default()
                    },
                    linear_plant: Some(LinearPlant {
                        inertia_kg_m2: 3.392,
                        damping_nm_s_per_rad: 3.513,
                        stiffness_nm_per_rad: 55.039,
                        spring_stiffness_nm_per_rad: 1905.0,
                        spring_damping_nm_s_per_rad: 9.47,
                    }),
                    published: Some(Published {
                        alpha: Some(1.0011),
                        beta_s: Some(0.001),
                        mean_assistance: 0.12,
                    }),
                },
            ],
            readings: UncertaintyReading::all().to_vec(),
        }
    }
}

impl OfacAnalysis {
    /// Checks the settings, naming the case and field out of range.
    pub fn validate(&self) -> Result<(), String> {
        if self.enabled && (self.cases.is_empty() || self.readings.is_empty()) {
            return Err("analyze.ofac.cases and analyze.ofac.readings must not be empty".into());
        }
        for c in &self.cases {
            if c.name.is_empty()
                || !c
                    .name
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
            {
                return Err(format!(
                    "analyze.ofac.cases: name {:?} must be non-empty ASCII letters, digits, _ or -",
                    c.name
                ));
            }
            if let Some(p) = &c.linear_plant {
                for (name, v) in [
                    ("inertia_kg_m2", p.inertia_kg_m2),
                    ("damping_nm_s_per_rad", p.damping_nm_s_per_rad),
                    ("stiffness_nm_per_rad", p.stiffness_nm_per_rad),
                    ("spring_stiffness_nm_per_rad", p.spring_stiffness_nm_per_rad),
                    ("spring_damping_nm_s_per_rad", p.spring_damping_nm_s_per_rad),
                ] {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(format!(
                            "analyze.ofac.cases[{}].linear_plant.{name} must be finite and > 0, got {v}",
                            c.name
                        ));
                    }
                }
            }
            c.design.validate().map_err(|e| {
                e.replacen(
                    "analyze.ofac.",
                    &format!("analyze.ofac.cases[{}].", c.name),
                    1,
                )
            })?;
        }
        Ok(())
    }
}

/// The `[analyze]` settings: paper 000's tele-impedance loop and paper 001's OFAC design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct AnalyzeConfig {
    /// Paper 000 §6.2–6.3.
    pub tele_impedance: TeleImpedanceAnalysis,
    /// Paper 001.
    pub ofac: OfacAnalysis,
}

impl AnalyzeConfig {
    /// Checks every setting once, before any work, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        self.tele_impedance.validate()?;
        self.ofac.validate()
    }
}

/// One Bode point.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseRow {
    /// `tele_impedance` or `ofac`.
    pub study: &'static str,
    /// The transfer function: `x_h_over_x_eq`, `x_h_over_tau_h`, `x_h_over_tau_g`, `ofac_unassisted` or `ofac_assisted`.
    pub transfer: &'static str,
    /// The OFAC case and reading, `<case>/<reading>`.
    pub case: Option<String>,
    /// K_c [N·m/rad] (tele-impedance).
    pub active_stiffness_nm_per_rad: Option<f64>,
    /// K_s [N·m/rad] (tele-impedance).
    pub series_stiffness_nm_per_rad: Option<f64>,
    /// α (OFAC).
    pub alpha: Option<f64>,
    /// β [s] (OFAC).
    pub beta_s: Option<f64>,
    /// ω [rad/s].
    pub omega_rad_per_s: f64,
    /// |H(jω)| [dB].
    pub magnitude_db: f64,
    /// arg H(jω) [deg].
    pub phase_deg: f64,
}

/// The resonant peak of X_h/X_eq for one K_c (Fig. 11's reading).
#[derive(Debug, Clone, PartialEq)]
pub struct PeakRow {
    /// K_c [N·m/rad].
    pub active_stiffness_nm_per_rad: f64,
    /// The peak's frequency [rad/s].
    pub peak_omega_rad_per_s: f64,
    /// The peak's height [dB].
    pub peak_db: f64,
}

/// One closed-loop pole of the tele-impedance loop (Fig. 12).
#[derive(Debug, Clone, PartialEq)]
pub struct PoleRow {
    /// K_c [N·m/rad].
    pub active_stiffness_nm_per_rad: f64,
    /// K_s [N·m/rad].
    pub series_stiffness_nm_per_rad: f64,
    /// Real part [1/s].
    pub real: f64,
    /// Imaginary part [rad/s].
    pub imag: f64,
    /// Whether it belongs to the dominant pair (the two poles nearest the imaginary axis).
    pub dominant: bool,
    /// ω_n of its pair [rad/s].
    pub natural_frequency_rad_per_s: f64,
    /// ζ of its pair.
    pub damping_ratio: f64,
}

/// The quadratic stability of K_c ∈ [K_min, K_max] under one reading of the printed signs (§6.3).
#[derive(Debug, Clone, PartialEq)]
pub struct StabilityRow {
    /// The gravity reading.
    pub gravity: Gravity,
    /// The damping-sign reading.
    pub damping_sign: DampingSign,
    /// Where K_c acts.
    pub gain_side: GainSide,
    /// K_min [N·m/rad].
    pub min_stiffness_nm_per_rad: f64,
    /// K_max [N·m/rad].
    pub max_stiffness_nm_per_rad: f64,
    /// The LMI's verdict and its certificate.
    pub result: lmi::QuadraticStabilityResult,
    /// The largest K_max with [K_min, K_max] quadratically stable (None: not even K_min), and
    /// whether it hit the search limit.
    pub largest_stable_max_nm_per_rad: Option<f64>,
    /// The bisection's upper limit [N·m/rad].
    pub search_limit_nm_per_rad: f64,
    /// The most destabilizing periodic switch between K_min and K_max found: (monodromy
    /// spectral radius, dwell at K_min, dwell at K_max).
    pub switching: (f64, f64, f64),
}

/// μ for robust stability and performance at one frequency of one design.
#[derive(Debug, Clone, PartialEq)]
pub struct MuRow {
    /// The OFAC case.
    pub case: String,
    /// The reading of Δ.
    pub reading: UncertaintyReading,
    /// α of the design.
    pub alpha: f64,
    /// β [s] of the design.
    pub beta_s: f64,
    /// ω [rad/s].
    pub omega_rad_per_s: f64,
    /// μ_Δh(M₁₁ᵃ).
    pub robust_stability: f64,
    /// μ_Δp(Mᵒ).
    pub robust_performance: f64,
}

/// The optimum of Eq. 14 for one case and reading.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignRow {
    /// The OFAC case.
    pub case: String,
    /// The reading of Δ.
    pub reading: UncertaintyReading,
    /// The best feasible (α, β); `None` when none is.
    pub optimum: Option<DesignPoint>,
    /// The paper's result for the case, when it prints one.
    pub published: Option<Published>,
    /// The paper's (α, β) evaluated under this case, when published.
    pub at_published: Option<DesignPoint>,
}

/// Everything [`analyze`] computes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Analysis {
    /// Bode data (Fig. 11; OFAC's admittances).
    pub responses: Vec<ResponseRow>,
    /// Resonant peaks over K_c.
    pub peaks: Vec<PeakRow>,
    /// Closed-loop poles over K_c and K_s (Fig. 12).
    pub poles: Vec<PoleRow>,
    /// Quadratic stability per reading.
    pub stability: Vec<StabilityRow>,
    /// μ curves of each optimum.
    pub mu: Vec<MuRow>,
    /// Every grid point of each design: (case, reading, point).
    pub design_map: Vec<(String, UncertaintyReading, DesignPoint)>,
    /// The optimum of each case and reading.
    pub designs: Vec<DesignRow>,
}

fn tele_impedance(config: &TeleImpedanceAnalysis, out: &mut Analysis) -> Result<(), AnalyzeError> {
    let l = config.loop_for(Gravity::Off, DampingSign::Eq32);
    let omegas = poly::log_grid(
        config.omega_min_rad_per_s,
        config.omega_max_rad_per_s,
        config.omega_points,
    );
    let k_s = config.plant.series_stiffness_nm_per_rad;
    for &k_c in &config.bode_stiffnesses_nm_per_rad {
        for (transfer, h) in [
            ("x_h_over_x_eq", l.knee_over_equilibrium(k_c)),
            ("x_h_over_tau_h", l.knee_over_human_torque(k_c)),
            ("x_h_over_tau_g", l.knee_over_gravity_torque(k_c)),
        ] {
            for (&w, (db, deg)) in omegas.iter().zip(poly::bode(&h, &omegas)) {
                out.responses.push(ResponseRow {
                    study: "tele_impedance",
                    transfer,
                    case: None,
                    active_stiffness_nm_per_rad: Some(k_c),
                    series_stiffness_nm_per_rad: Some(k_s),
                    alpha: None,
                    beta_s: None,
                    omega_rad_per_s: w,
                    magnitude_db: db,
                    phase_deg: deg,
                });
            }
        }
        let (w, db) = teleimpedance::resonant_peak(&l.knee_over_equilibrium(k_c), &omegas);
        out.peaks.push(PeakRow {
            active_stiffness_nm_per_rad: k_c,
            peak_omega_rad_per_s: w,
            peak_db: db,
        });
    }
    for &k_s in &config.series_stiffnesses_nm_per_rad {
        for &k_c in &config.pole_stiffnesses_nm_per_rad {
            let pair = l.dominant_pair(k_c, k_s);
            let mut plant = l;
            plant.plant.series_stiffness_nm_per_rad = k_s;
            for p in plant.characteristic(k_c).roots() {
                let dominant = pair.poles.iter().any(|d| (d - p).norm() == 0.0);
                out.poles.push(PoleRow {
                    active_stiffness_nm_per_rad: k_c,
                    series_stiffness_nm_per_rad: k_s,
                    real: p.re,
                    imag: p.im,
                    dominant,
                    natural_frequency_rad_per_s: pair.natural_frequency_rad_per_s,
                    damping_ratio: pair.damping_ratio,
                });
            }
        }
    }
    let solver = QuadraticStability::default();
    let readings: Vec<(Gravity, DampingSign)> = config
        .lmi_gravity
        .iter()
        .flat_map(|g| config.lmi_damping_signs.iter().map(move |d| (*g, *d)))
        .collect();
    let rows: Result<Vec<StabilityRow>, String> = readings
        .par_iter()
        .map(|&(gravity, damping_sign)| {
            let l = config.loop_for(gravity, damping_sign);
            let a = |k: f64| DMatrix::from_column_slice(4, 4, l.state_matrix(k).as_slice());
            let (k_min, k_max) = (
                config.lmi_min_stiffness_nm_per_rad,
                config.lmi_max_stiffness_nm_per_rad,
            );
            let result = solver.solve(&[a(k_min), a(k_max)])?;
            let switching = lmi::periodic_switching_growth(
                &l.state_matrix(k_min),
                &l.state_matrix(k_max),
                1e-3,
                10.0,
                80,
            );
            let largest = largest_stable_range(
                &solver,
                &a,
                k_min,
                config.lmi_search_limit_nm_per_rad,
                config.lmi_bisection_steps,
            )?;
            Ok(StabilityRow {
                gravity,
                damping_sign,
                gain_side: config.gain_side,
                min_stiffness_nm_per_rad: k_min,
                max_stiffness_nm_per_rad: k_max,
                result,
                largest_stable_max_nm_per_rad: largest.map(|(k, _)| k),
                search_limit_nm_per_rad: config.lmi_search_limit_nm_per_rad,
                switching,
            })
        })
        .collect();
    out.stability = rows.map_err(AnalyzeError::Solver)?;
    Ok(())
}

fn ofac_studies(config: &OfacAnalysis, out: &mut Analysis) {
    let vswing = VSwing::new(config.parameters).linearized();
    for case in &config.cases {
        let plant = case.linear_plant.map_or(vswing, |p| p.linear());
        for reading in &config.readings {
            let d = OfacDesign {
                reading: *reading,
                ..case.design
            };
            let map: Vec<DesignPoint> = ofac::design_grid(&d)
                .par_iter()
                .map(|&(a, b)| ofac::evaluate(&plant, &d, a, b))
                .collect();
            let optimum = ofac::optimize(&plant, &d, &map);
            let at_published = case
                .published
                .and_then(|p| Some(ofac::evaluate(&plant, &d, p.alpha?, p.beta_s?)));
            out.design_map
                .extend(map.iter().map(|p| (case.name.clone(), *reading, *p)));
            if let Some(best) = &optimum {
                // The nominal and assisted admittances at the optimum (Fig. 13).
                let omegas = poly::log_grid(0.1, 1000.0, 400);
                for (transfer, coefficients) in [
                    ("ofac_unassisted", plant.unassisted()),
                    ("ofac_assisted", plant.assisted(best.alpha, best.beta_s)),
                ] {
                    for &w in &omegas {
                        let (mag, phase) = ofac::admittance(coefficients, w);
                        out.responses.push(ResponseRow {
                            study: "ofac",
                            transfer,
                            case: Some(format!("{}/{}", case.name, reading.name())),
                            active_stiffness_nm_per_rad: None,
                            series_stiffness_nm_per_rad: None,
                            alpha: Some(best.alpha),
                            beta_s: Some(best.beta_s),
                            omega_rad_per_s: w,
                            magnitude_db: 20.0 * mag.log10(),
                            phase_deg: phase.to_degrees(),
                        });
                    }
                }
                for (w, rs, rp) in ofac::mu_curves(&plant, &d, *reading, best.alpha, best.beta_s) {
                    out.mu.push(MuRow {
                        case: case.name.clone(),
                        reading: *reading,
                        alpha: best.alpha,
                        beta_s: best.beta_s,
                        omega_rad_per_s: w,
                        robust_stability: rs,
                        robust_performance: rp,
                    });
                }
            }
            out.designs.push(DesignRow {
                case: case.name.clone(),
                reading: *reading,
                optimum,
                published: case.published,
                at_published,
            });
        }
    }
}

/// The pure core: every configured study.
pub fn analyze(config: &AnalyzeConfig) -> Result<Analysis, AnalyzeError> {
    config.validate().map_err(AnalyzeError::Config)?;
    let mut out = Analysis::default();
    if config.tele_impedance.enabled {
        tele_impedance(&config.tele_impedance, &mut out)?;
    }
    if config.ofac.enabled {
        ofac_studies(&config.ofac, &mut out);
    }
    Ok(out)
}

/// What [`analyze_dataset`] wrote.
#[derive(Debug, Clone)]
pub struct AnalyzeSummary {
    /// What was computed.
    pub analysis: Analysis,
    /// The `analyze/` folder written.
    pub out_dir: PathBuf,
    /// Tables written.
    pub tables: usize,
}

/// Runs [`analyze`] and writes `<root>/analyze/analysis_*.parquet`.
pub fn analyze_dataset(
    layout: &OutputLayout,
    config: &AnalyzeConfig,
) -> Result<AnalyzeSummary, AnalyzeError> {
    let analysis = analyze(config)?;
    let out_dir = layout.stage_dir(Stage::Analyze);
    let provenance = Provenance::new("analyze", serde_json::json!({ "analyze": config }));
    let tables = [
        (
            "analysis_frequency_response",
            tables::responses(&analysis.responses)?,
        ),
        ("analysis_peaks", tables::peaks(&analysis.peaks)?),
        ("analysis_poles", tables::poles(&analysis.poles)?),
        (
            "analysis_stability",
            tables::stability(&analysis.stability)?,
        ),
        ("analysis_mu", tables::mu(&analysis.mu)?),
        (
            "analysis_design_map",
            tables::design_map(&analysis.design_map)?,
        ),
        ("analysis_design", tables::designs(&analysis.designs)?),
    ];
    for (name, table) in &tables {
        layout.write_table(Stage::Analyze, name, table, &provenance)?;
    }
    Ok(AnalyzeSummary {
        analysis,
        out_dir,
        tables: tables.len(),
    })
}
