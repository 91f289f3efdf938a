//! What the analysis is given: the `[analyze]` settings ([`AnalyzeConfig`]), paper 000's
//! tele-impedance loop (§6.2–6.3) and paper 001's OFAC cases, with the papers' values as
//! defaults and every setting checked before any work.

use std::cmp::Ordering;

use emgpipe_replay::plant::{Gravity, SeaKneeParameters};
use emgpipe_replay::vswing::VSwingParameters;
use serde::{Deserialize, Serialize};

use crate::mu::UncertaintyReading;
use crate::ofac::{self, OfacDesign};
use crate::teleimpedance::{DampingSign, GainSide, TeleImpedanceLoop, TransferReading};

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
    /// The plant in the form paper 001's analysis takes (lever 1: values at the joint).
    pub fn linear(&self) -> emgpipe_replay::vswing::LinearVSwing {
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
