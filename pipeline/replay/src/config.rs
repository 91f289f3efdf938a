//! The replay's settings (`[replay]` of a run file, or `--replay-config`): which studies run,
//! on which plants, with which controllers and sweeps. [`ReplayConfig::validate`] checks them
//! once, before any run, naming the field. The studies themselves are in [`crate::study`].

use serde::{Deserialize, Serialize};

use emgpipe_io::check::{non_negative, positive};

use crate::controller::TeleImpedanceSettings;
use crate::ofac::{Harmonic, VSwingModel};
use crate::plant::{Gravity, SeaKneeParameters};
use crate::recorded::AppliedTorque;
use crate::vswing::VSwingParameters;

/// Values of a swept parameter; empty means "the study's setting".
pub type Sweep = Vec<f64>;

/// Parameters swept in the series-elastic knee studies.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeaSweep {
    /// K_max values [N·m/rad].
    pub max_stiffness_nm_per_rad: Sweep,
    /// k_f values of Eq. 16.
    pub sensitivity: Sweep,
    /// K_s values [N·m/rad].
    pub series_stiffness_nm_per_rad: Sweep,
}

/// The synthetic sit-to-stand of paper 000 §6.2/§7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SitToStandStudy {
    /// Whether the study runs.
    pub enabled: bool,
    /// Eq. 18's constants. The default carries half of §6.2's 60 kg: the exoskeleton is worn on
    /// one leg and both legs stand up, and the per-knee user torque of §7 (about 80 N·m) is what
    /// m_h·g·l·sin q gives for 30 kg (peak 103 N·m), not for 60 kg (206 N·m).
    pub plant: SeaKneeParameters,
    /// Which way gravity acts on the human link.
    pub gravity: Gravity,
    /// The knee angle seated [deg].
    pub seated_deg: f64,
    /// The knee angle standing [deg].
    pub standing_deg: f64,
    /// When the rise starts [s].
    pub start_s: f64,
    /// How long the minimum-jerk rise takes [s].
    pub rise_duration_s: f64,
    /// Length of the replay [s].
    pub total_s: f64,
    /// The tracking human's feedback (see [`TrackingHuman`]).
    pub human_stiffness_nm_per_rad: f64,
    /// See `human_stiffness_nm_per_rad`.
    pub human_damping_nm_s_per_rad: f64,
    /// STI = |τ_h| / this, capped at 1.
    pub sti_torque_scale_nm: f64,
    /// The chair carries the body until seat-off, handing it over in this time (see
    /// [`TrackingHuman`]); 0 = no chair.
    pub weight_transfer_s: f64,
    /// The tele-impedance controller's settings.
    pub tele_impedance: TeleImpedanceSettings,
    /// τ_ref = gain·τ̂_h for the torque-amplification baseline.
    pub amplification_gain: f64,
    /// Values swept, each run with every combination.
    pub sweep: SeaSweep,
}

impl Default for SitToStandStudy {
    fn default() -> Self {
        Self {
            enabled: true,
            plant: SeaKneeParameters {
                body_mass_kg: 30.0,
                ..SeaKneeParameters::default()
            },
            gravity: Gravity::Flexion,
            seated_deg: 90.0,
            standing_deg: 5.0,
            start_s: 0.5,
            rise_duration_s: 2.0,
            total_s: 3.5,
            human_stiffness_nm_per_rad: 300.0,
            human_damping_nm_s_per_rad: 30.0,
            sti_torque_scale_nm: 100.0,
            weight_transfer_s: 0.3,
            tele_impedance: TeleImpedanceSettings::default(),
            amplification_gain: 0.3,
            sweep: SeaSweep {
                max_stiffness_nm_per_rad: vec![30.0, 60.0, 120.0],
                sensitivity: vec![],
                series_stiffness_nm_per_rad: vec![],
            },
        }
    }
}

/// Where OFAC's stroke rate comes from, in the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocitySetting {
    /// The high-gain observer of paper 001 Eq. 47 on the measured stroke (the default, as the paper).
    #[default]
    HighGainObserver,
    /// The exact stroke rate (an idealized sensor).
    Exact,
}

/// Where the VSwing study's OFAC gains α, β come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GainSource {
    /// `alpha` and `beta_s` as configured (default: paper 001's published 1.078, 0.024 s).
    #[default]
    Configured,
    /// The optimum of paper 001 Eq. 14 that the analyze stage found: the row
    /// `design_case`/`design_reading` of `analyze/analysis_design.parquet`.
    Designed,
}

/// Values swept in the VSwing study.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VSwingSweep {
    /// α values of OFAC.
    pub alpha: Sweep,
    /// β values [s].
    pub beta_s: Sweep,
    /// K_s values of the spring [N/m].
    pub spring_stiffness_n_per_m: Sweep,
}

/// The VSwing study of paper 001 §7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VSwingStudy {
    /// Whether the study runs.
    pub enabled: bool,
    /// The VSwing's constants (paper 001 Table 1).
    pub parameters: VSwingParameters,
    /// The knee trajectory the human follows.
    pub trajectory: Harmonic,
    /// Length of the replay in periods of the harmonic.
    pub periods: f64,
    /// The plant models replayed (linear Eq. 26–31, nonlinear two-link).
    pub models: Vec<VSwingModel>,
    /// `configured` takes `alpha`, `beta_s` below; `designed` replaces them by the analyze
    /// stage's optimum of Eq. 14 (see [`GainSource`]).
    pub gains: GainSource,
    /// With `gains = "designed"`: the design case of `[analyze.ofac]` to take.
    pub design_case: String,
    /// With `gains = "designed"`: the reading of Δ whose design to take (`complex_repeated`
    /// reproduces the paper's Simulation I; docs/analysis.md).
    pub design_reading: String,
    /// α of OFAC (paper 001: 1.078).
    pub alpha: f64,
    /// β of OFAC [s] (paper 001: 0.024 s).
    pub beta_s: f64,
    /// Where OFAC's stroke rate comes from.
    pub velocity: VelocitySetting,
    /// γ of the observer (paper 001 Eq. 47).
    pub observer_gamma: f64,
    /// ε of the observer [s].
    pub observer_epsilon: f64,
    /// Values swept, each run with every combination.
    pub sweep: VSwingSweep,
}

impl Default for VSwingStudy {
    fn default() -> Self {
        Self {
            enabled: true,
            parameters: VSwingParameters::default(),
            trajectory: Harmonic::default(),
            periods: 5.0,
            models: vec![VSwingModel::Linear, VSwingModel::Nonlinear],
            gains: GainSource::Configured,
            design_case: "simulation_1".into(),
            design_reading: "complex_repeated".into(),
            alpha: 1.078,
            beta_s: 0.024,
            velocity: VelocitySetting::HighGainObserver,
            observer_gamma: 10.0,
            observer_epsilon: 0.005,
            sweep: VSwingSweep::default(),
        }
    }
}

/// Recorded inputs: validated trials of calibrated subjects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordedStudy {
    /// Whether the study runs (it needs `validate/series`).
    pub enabled: bool,
    /// Eq. 18's constants.
    pub plant: SeaKneeParameters,
    /// Which way gravity acts on the human link.
    pub gravity: Gravity,
    /// What the replayed human does (see [`AppliedTorque`]).
    pub applied: AppliedTorque,
    /// Stiffness of the human's tracking of the recorded angle [N·m/rad].
    pub tracking_stiffness_nm_per_rad: f64,
    /// Damping of that tracking [N·m·s/rad].
    pub tracking_damping_nm_s_per_rad: f64,
    /// K_min/K_max, k_f, a, … The STI extremes are replaced by the subject's own (min and max
    /// of its replayed trials' STI, §7) unless `sti_from_subject` is false.
    pub tele_impedance: TeleImpedanceSettings,
    /// Take the STI extremes from the subject's replayed trials.
    pub sti_from_subject: bool,
    /// τ_ref = gain·τ̂_h for the torque-amplification baseline.
    pub amplification_gain: f64,
    /// Values swept, each run with every combination.
    pub sweep: SeaSweep,
}

impl Default for RecordedStudy {
    fn default() -> Self {
        Self {
            enabled: true,
            plant: SeaKneeParameters::default(),
            gravity: Gravity::Flexion,
            applied: AppliedTorque::TrackRecordedAngle,
            tracking_stiffness_nm_per_rad: 300.0,
            tracking_damping_nm_s_per_rad: 30.0,
            tele_impedance: TeleImpedanceSettings::default(),
            sti_from_subject: true,
            amplification_gain: 0.3,
            sweep: SeaSweep::default(),
        }
    }
}

/// The replay stage's configuration (TOML: `emgpipe replay --replay-config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// The controllers' rate (1 kHz, paper 000 §5).
    pub controller_rate_hz: f64,
    /// RK4 steps per controller period.
    pub substeps: usize,
    /// The synthetic sit-to-stand study.
    pub sit_to_stand: SitToStandStudy,
    /// The VSwing study of paper 001.
    pub vswing: VSwingStudy,
    /// The recorded-trials study.
    pub recorded: RecordedStudy,
    /// Series of at most this many runs are written (summaries always); runs beyond it, in the
    /// order of the summary table, keep only their summary row.
    pub max_series: usize,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            controller_rate_hz: 1000.0,
            substeps: 1,
            sit_to_stand: SitToStandStudy::default(),
            vswing: VSwingStudy::default(),
            recorded: RecordedStudy::default(),
            max_series: 200,
        }
    }
}

impl ReplayConfig {
    /// Checks the rates, durations, gains and observer settings once, before any run: an
    /// error names the field, its value and the allowed range.
    pub fn validate(&self) -> Result<(), String> {
        positive("controller_rate_hz", self.controller_rate_hz)?;
        if self.substeps == 0 {
            return Err("substeps = 0: must be ≥ 1 (RK4 steps per controller period)".into());
        }
        let s = &self.sit_to_stand;
        if s.enabled {
            positive("sit_to_stand.total_s", s.total_s)?;
            positive("sit_to_stand.rise_duration_s", s.rise_duration_s)?;
            non_negative("sit_to_stand.start_s", s.start_s)?;
            non_negative("sit_to_stand.weight_transfer_s", s.weight_transfer_s)?;
            if s.start_s + s.rise_duration_s > s.total_s {
                return Err(format!(
                    "sit_to_stand: start_s + rise_duration_s = {} s is past total_s = {} s",
                    s.start_s + s.rise_duration_s,
                    s.total_s
                ));
            }
            non_negative(
                "sit_to_stand.human_stiffness_nm_per_rad",
                s.human_stiffness_nm_per_rad,
            )?;
            non_negative(
                "sit_to_stand.human_damping_nm_s_per_rad",
                s.human_damping_nm_s_per_rad,
            )?;
            positive("sit_to_stand.sti_torque_scale_nm", s.sti_torque_scale_nm)?;
        }
        let v = &self.vswing;
        if v.enabled {
            positive("vswing.periods", v.periods)?;
            positive("vswing.observer_gamma", v.observer_gamma)?;
            positive("vswing.observer_epsilon", v.observer_epsilon)?;
            if !v.alpha.is_finite() {
                return Err(format!("vswing.alpha = {}: must be finite", v.alpha));
            }
            non_negative("vswing.beta_s", v.beta_s)?;
            if v.gains == GainSource::Designed {
                if v.design_case.is_empty() || v.design_reading.is_empty() {
                    return Err(
                        "vswing.gains = \"designed\" needs vswing.design_case and vswing.design_reading".into(),
                    );
                }
                if !v.sweep.alpha.is_empty() || !v.sweep.beta_s.is_empty() {
                    return Err("vswing.gains = \"designed\" takes one (α, β) from the analysis: leave vswing.sweep.alpha and vswing.sweep.beta_s empty, or set vswing.gains = \"configured\"".into());
                }
            }
            if v.models.is_empty() {
                return Err("vswing.models is empty: name at least one plant model, or set vswing.enabled = false".into());
            }
        }
        let r = &self.recorded;
        if r.enabled {
            non_negative(
                "recorded.tracking_stiffness_nm_per_rad",
                r.tracking_stiffness_nm_per_rad,
            )?;
            non_negative(
                "recorded.tracking_damping_nm_s_per_rad",
                r.tracking_damping_nm_s_per_rad,
            )?;
        }
        Ok(())
    }
}
