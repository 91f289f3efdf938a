//! What a calibration run does, with its defaults and why.

use std::collections::BTreeMap;

use emgpipe_model::{ModelOptions, Muscle, PARAMETER_NAMES, PARAMETER_SYMBOLS};
use serde::{Deserialize, Serialize};

/// Which trials a subject is calibrated on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "trials")]
pub enum CalibrationSplit {
    /// Trials whose manifest `role` is `calibration`. The synthetic cohorts and the Table 1
    /// protocol mark the even-numbered trials so (paper 000 §3.1 calibrates on half of them).
    ManifestRole,
    /// Even-numbered trials, whatever the manifest says.
    EvenNumbered,
    /// Exactly these trial ids.
    Trials(Vec<String>),
}

/// Stopping rules of [`crate::solver::TrustRegionReflective`] for this problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    pub max_iterations: u64,
    pub cost_tolerance: f64,
    pub step_tolerance: f64,
    pub gradient_tolerance: f64,
    pub jacobian_scaling: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        // scipy's least_squares defaults, so that the benchmark compares like with like.
        Self {
            max_iterations: 200,
            cost_tolerance: 1e-8,
            step_tolerance: 1e-8,
            gradient_tolerance: 1e-8,
            jacobian_scaling: true,
        }
    }
}

/// The calibration of paper 000 §3.1 and its knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrateConfig {
    pub split: CalibrationSplit,
    /// Half-width of each parameter's box as a fraction of |nominal| (paper 000 §3.1: ±10 %).
    pub bound_fraction: f64,
    /// Explicit boxes `[lower, upper]` in physical units for single parameters, keyed
    /// `<muscle>.<parameter or symbol>`, e.g. `"biceps_femoris.Fmax"`; they replace the
    /// ±`bound_fraction` box (and must contain the nominal value).
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Parameters held at nominal: a symbol or name for all muscles (`"A"`), or one muscle's
    /// (`"rectus_femoris.C0"`). A parameter whose nominal is 0 has an empty ±10 % box and is
    /// always fixed (e.g. the gait2392 biceps femoris pennation).
    ///
    /// Default: `["lo_m"]`. With the rigid tendon the model has an exact scaling symmetry
    /// (see `fit::scaling_symmetry`): lo_m, C0 − l_s, C1, C2 × λ with Fmax / λ give the same
    /// torque, so torque data cannot separate lo_m from the other four. Left free (`fixed = []`,
    /// the paper's seven), the solver wanders along that flat valley into the bounds and stops
    /// on its iteration limit (measured on the sample cohort: 200 iterations, no convergence);
    /// fixed, it converges on the cost tolerance. Holding lo_m at its anatomical value is the
    /// usual practice (it comes from dissection or imaging, not from joint torques).
    pub fixed: Vec<String>,
    /// Weight of each trial's residuals, by trial id (default 1).
    pub trial_weights: BTreeMap<String, f64>,
    /// Rate the residuals are taken at: every k-th sample with k = round(trial rate / this),
    /// at least 1. The envelopes are low-passed at 6 Hz and the kinematics at 10 Hz, so 100 Hz
    /// (k = 10 on a 1 kHz encoder clock, k = 1 on the 100 Hz CEINMS-RT files) keeps every feature
    /// the model can respond to, and neighbouring residuals are less correlated, which keeps the
    /// Gauss–Newton standard errors less optimistic (see [`crate::identifiability`]).
    pub residual_rate_hz: f64,
    /// Number of starts: the nominal values, then seeded uniform draws inside the box. The
    /// lowest final cost wins.
    pub starts: usize,
    pub seed: u64,
    pub solver: SolverSettings,
    /// The model the parameters are fitted for. Only the rigid tendon can be differentiated
    /// exactly (see `emgpipe_model::rigid_tendon_flexion_torque`).
    pub model: ModelOptions,
    /// A parameter is reported as poorly identified when its standard error exceeds this share
    /// of its box half-width, or when it correlates beyond `max_correlation` with another.
    pub max_relative_standard_error: f64,
    pub max_correlation: f64,
}

impl Default for CalibrateConfig {
    fn default() -> Self {
        Self {
            split: CalibrationSplit::ManifestRole,
            bound_fraction: 0.10,
            bounds: BTreeMap::new(),
            fixed: vec!["lo_m".into()],
            trial_weights: BTreeMap::new(),
            residual_rate_hz: 100.0,
            starts: 3,
            seed: 2015,
            solver: SolverSettings::default(),
            model: ModelOptions::default(),
            max_relative_standard_error: 0.5,
            max_correlation: 0.95,
        }
    }
}

/// A parameter key `<muscle>.<parameter>` as used in tables and configuration.
pub fn parameter_key(muscle: Muscle, index: usize) -> String {
    format!("{}.{}", muscle.name(), PARAMETER_NAMES[index])
}

/// Whether the configuration entry `entry` (`"A"`, `"activation_shape"`,
/// `"rectus_femoris.C0"`, …) names parameter `index` of `muscle`.
pub fn entry_matches(entry: &str, muscle: Muscle, index: usize) -> bool {
    let names_parameter = |p: &str| p == PARAMETER_NAMES[index] || p == PARAMETER_SYMBOLS[index];
    match entry.split_once('.') {
        Some((m, p)) => Muscle::from_name(m) == Some(muscle) && names_parameter(p),
        None => names_parameter(entry),
    }
}

impl CalibrateConfig {
    /// Checks what serde cannot: ranges, and that every named parameter exists.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.bound_fraction > 0.0 && self.bound_fraction < 1.0) {
            return Err(format!(
                "bound_fraction must be in (0, 1), got {}",
                self.bound_fraction
            ));
        }
        if self.residual_rate_hz.is_nan() || self.residual_rate_hz <= 0.0 {
            return Err(format!(
                "residual_rate_hz must be positive, got {}",
                self.residual_rate_hz
            ));
        }
        if self.starts == 0 {
            return Err("starts must be ≥ 1".into());
        }
        if self.model.tendon != emgpipe_model::TendonModel::Rigid {
            return Err(
                "calibration needs the rigid tendon: the elastic equilibrium is not differentiated"
                    .into(),
            );
        }
        let known = |entry: &str| {
            Muscle::ALL
                .iter()
                .any(|&m| (0..7).any(|k| entry_matches(entry, m, k)))
        };
        for entry in self.fixed.iter().chain(self.bounds.keys()) {
            if !known(entry) {
                return Err(format!(
                    "unknown parameter {entry:?}: use a symbol ({}) or a name, optionally after `<muscle>.`",
                    PARAMETER_SYMBOLS.join(", ")
                ));
            }
        }
        for (trial, &w) in &self.trial_weights {
            if !(w.is_finite() && w >= 0.0) {
                return Err(format!("trial weight of {trial} must be finite and ≥ 0"));
            }
        }
        if !(self.max_correlation > 0.0 && self.max_correlation <= 1.0) {
            return Err("max_correlation must be in (0, 1]".into());
        }
        Ok(())
    }
}
