//! Replayed controller studies: which runs to make (controllers × inputs × parameter sweeps),
//! running them in parallel, and the per-run summary (paper 000 §6–8, paper 001 §7).
//!
//! Three studies, each optional:
//! - **sit-to-stand** (paper 000 §6.2, Fig. 10/15): the synthetic tracking human on Eq. 18 with
//!   tele-impedance, torque amplification, zero torque and the motor off; sweeps over K_max,
//!   k_f and K_s.
//! - **VSwing** (paper 001 §7.1, Fig. 19): the 20°, 5 rad/s harmonic on the linear and nonlinear
//!   VSwing models, unassisted and with OFAC; sweeps over α, β and K_s.
//! - **recorded** (paper 000 §6.2's use of recorded τ̂_h and STI): each validated trial's
//!   calibrated-model torque and STI (`validate/series`) drive the controllers.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::controller::{
    Controller, Off, TeleImpedance, TeleImpedanceSettings, TorqueAmplification, ZeroTorque,
};
use crate::observer::HighGainObserver;
use crate::ofac::{replay_vswing, Harmonic, Ofac, VSwingModel, VSwingSeries, VelocitySource};
use crate::plant::{Gravity, SeaKnee, SeaKneeParameters, State};
use crate::profiles::{MinimumJerk, TrackingHuman};
use crate::recorded::{AppliedTorque, RecordedTrial, RecordedTrialHuman};
use crate::replay::{replay, Human, ReplaySeries};
use crate::vswing::{VSwing, VSwingParameters};

/// Values of a swept parameter; empty means "the study's setting".
pub type Sweep = Vec<f64>;

/// Parameters swept in the series-elastic knee studies.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeaSweep {
    pub max_stiffness_nm_per_rad: Sweep,
    pub sensitivity: Sweep,
    pub series_stiffness_nm_per_rad: Sweep,
}

/// The synthetic sit-to-stand of paper 000 §6.2/§7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SitToStandStudy {
    pub enabled: bool,
    /// Eq. 18's constants. The default carries half of §6.2's 60 kg: the exoskeleton is worn on
    /// one leg and both legs stand up, and the per-knee user torque of §7 (about 80 N·m) is what
    /// m_h·g·l·sin q gives for 30 kg (peak 103 N·m), not for 60 kg (206 N·m).
    pub plant: SeaKneeParameters,
    pub gravity: Gravity,
    pub seated_deg: f64,
    pub standing_deg: f64,
    pub start_s: f64,
    pub rise_duration_s: f64,
    pub total_s: f64,
    /// The tracking human's feedback (see [`TrackingHuman`]).
    pub human_stiffness_nm_per_rad: f64,
    pub human_damping_nm_s_per_rad: f64,
    /// STI = |τ_h| / this, capped at 1.
    pub sti_torque_scale_nm: f64,
    /// The chair carries the body until seat-off, handing it over in this time (see
    /// [`TrackingHuman`]); 0 = no chair.
    pub weight_transfer_s: f64,
    pub tele_impedance: TeleImpedanceSettings,
    /// τ_ref = gain·τ̂_h for the torque-amplification baseline.
    pub amplification_gain: f64,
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
    #[default]
    HighGainObserver,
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

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VSwingSweep {
    pub alpha: Sweep,
    pub beta_s: Sweep,
    pub spring_stiffness_n_per_m: Sweep,
}

/// The VSwing study of paper 001 §7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VSwingStudy {
    pub enabled: bool,
    pub parameters: VSwingParameters,
    pub trajectory: Harmonic,
    /// Length of the replay in periods of the harmonic.
    pub periods: f64,
    pub models: Vec<VSwingModel>,
    /// `configured` takes `alpha`, `beta_s` below; `designed` replaces them by the analyze
    /// stage's optimum of Eq. 14 (see [`GainSource`]).
    pub gains: GainSource,
    /// With `gains = "designed"`: the design case of `[analyze.ofac]` to take.
    pub design_case: String,
    /// With `gains = "designed"`: the reading of Δ whose design to take (`complex_repeated`
    /// reproduces the paper's Simulation I; docs/analysis.md).
    pub design_reading: String,
    pub alpha: f64,
    pub beta_s: f64,
    pub velocity: VelocitySetting,
    pub observer_gamma: f64,
    pub observer_epsilon: f64,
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
    pub enabled: bool,
    pub plant: SeaKneeParameters,
    pub gravity: Gravity,
    pub applied: AppliedTorque,
    pub tracking_stiffness_nm_per_rad: f64,
    pub tracking_damping_nm_s_per_rad: f64,
    /// K_min/K_max, k_f, a, … The STI extremes are replaced by the subject's own (min and max
    /// of its replayed trials' STI, §7) unless `sti_from_subject` is false.
    pub tele_impedance: TeleImpedanceSettings,
    pub sti_from_subject: bool,
    pub amplification_gain: f64,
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
    pub sit_to_stand: SitToStandStudy,
    pub vswing: VSwingStudy,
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
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be a finite number > 0"))
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be a finite number ≥ 0"))
            }
        };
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

/// The swept values of one run (None where the parameter does not apply).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RunParameters {
    pub max_stiffness_nm_per_rad: Option<f64>,
    pub sensitivity: Option<f64>,
    pub series_stiffness: Option<f64>,
    pub alpha: Option<f64>,
    pub beta_s: Option<f64>,
}

/// A run's time series in the columns of `schemas/replay_series.json` (None = not applicable).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunSeries {
    pub time_s: Vec<f64>,
    pub knee_angle_rad: Vec<f64>,
    pub knee_velocity_rad_per_s: Vec<f64>,
    pub human_torque_nm: Vec<f64>,
    pub exo_torque_nm: Vec<f64>,
    pub human_torque_estimate_nm: Option<Vec<f64>>,
    pub stiffness_trend_index: Option<Vec<f64>>,
    pub unassisted_human_torque_nm: Option<Vec<f64>>,
    pub exo_angle_rad: Option<Vec<f64>>,
    pub position_reference_rad: Option<Vec<f64>>,
    pub stiffness_reference_nm_per_rad: Option<Vec<f64>>,
    pub torque_reference_nm: Option<Vec<f64>>,
    pub motor_torque_nm: Option<Vec<f64>>,
    pub spring_deflection_rad: Option<Vec<f64>>,
    pub actuator_stroke_m: Option<Vec<f64>>,
    pub motor_position_m: Option<Vec<f64>>,
    pub spring_deflection_m: Option<Vec<f64>>,
}

impl From<ReplaySeries> for RunSeries {
    fn from(s: ReplaySeries) -> Self {
        Self {
            time_s: s.time_s,
            knee_angle_rad: s.knee_angle_rad,
            knee_velocity_rad_per_s: s.knee_velocity_rad_per_s,
            human_torque_nm: s.human_torque_nm,
            exo_torque_nm: s.exo_torque_nm,
            human_torque_estimate_nm: Some(s.human_torque_estimate_nm),
            stiffness_trend_index: Some(s.stiffness_trend_index),
            exo_angle_rad: Some(s.exo_angle_rad),
            position_reference_rad: Some(s.position_reference_rad),
            stiffness_reference_nm_per_rad: Some(s.stiffness_reference_nm_per_rad),
            torque_reference_nm: Some(s.torque_reference_nm),
            motor_torque_nm: Some(s.motor_torque_nm),
            spring_deflection_rad: Some(s.spring_deflection_rad),
            ..Self::default()
        }
    }
}

impl RunSeries {
    fn from_vswing(s: VSwingSeries, assisted: bool) -> Self {
        Self {
            time_s: s.time_s,
            knee_angle_rad: s.knee_angle_rad,
            knee_velocity_rad_per_s: s.knee_velocity_rad_per_s,
            human_torque_nm: s.human_torque_nm,
            exo_torque_nm: s.exo_torque_nm,
            unassisted_human_torque_nm: Some(s.unassisted_torque_nm),
            actuator_stroke_m: Some(s.stroke_m),
            motor_position_m: assisted.then_some(s.motor_position_m),
            spring_deflection_m: assisted.then_some(s.spring_deflection_m),
            ..Self::default()
        }
    }
}

/// Figures of merit of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RunSummary {
    pub duration_s: f64,
    pub peak_human_torque_nm: f64,
    pub rms_human_torque_nm: f64,
    pub peak_exo_torque_nm: f64,
    pub rms_exo_torque_nm: f64,
    /// ∫|τ_exo| / (∫|τ_exo| + ∫|τ_h|).
    pub exo_impulse_share: f64,
    /// peak |τ_exo| / peak |τ_h| (paper 000 §8's "about 30 % of the user's torque").
    pub exo_to_human_peak_ratio: f64,
    /// RMS of dτ_exo/dt: the smoothness of the assistance (paper 000 §7 compares it with
    /// torque amplification).
    pub rms_exo_torque_rate_nm_per_s: f64,
    /// RMS knee jerk (second difference of the velocity).
    pub rms_jerk_rad_per_s3: f64,
    /// 1 − RMS τ_h / RMS τ_h of the unassisted baseline (motor off for the knee plant, the
    /// actuator detached for VSwing), filled in when the baseline ran.
    pub human_rms_reduction: Option<f64>,
    pub human_peak_reduction: Option<f64>,
    /// Where the unassisted torque is known (VSwing): the share of the human's torque impulse
    /// spent against the unassisted torque's direction — over-assistance the user must resist.
    pub human_reversal_share: Option<f64>,
}

impl RunSeries {
    /// The run's figures of merit (the baseline comparisons are filled in by [`plan_and_run`]).
    pub fn summary(&self) -> RunSummary {
        summarize(self)
    }
}

fn summarize(s: &RunSeries) -> RunSummary {
    let peak = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let impulse = |v: &[f64]| v.iter().map(|x| x.abs()).sum::<f64>();
    let dt = if s.time_s.len() > 1 {
        s.time_s[1] - s.time_s[0]
    } else {
        1.0
    };
    let (human, exo) = (impulse(&s.human_torque_nm), impulse(&s.exo_torque_nm));
    let rate: Vec<f64> = s
        .exo_torque_nm
        .windows(2)
        .map(|w| (w[1] - w[0]) / dt)
        .collect();
    let v = &s.knee_velocity_rad_per_s;
    let jerk: Vec<f64> = v
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]) / (dt * dt))
        .collect();
    let peak_human = peak(&s.human_torque_nm);
    RunSummary {
        duration_s: s.time_s.last().copied().unwrap_or(0.0)
            - s.time_s.first().copied().unwrap_or(0.0),
        peak_human_torque_nm: peak_human,
        rms_human_torque_nm: rms(&s.human_torque_nm),
        peak_exo_torque_nm: peak(&s.exo_torque_nm),
        rms_exo_torque_nm: rms(&s.exo_torque_nm),
        exo_impulse_share: if human + exo > 0.0 {
            exo / (human + exo)
        } else {
            0.0
        },
        exo_to_human_peak_ratio: if peak_human > 0.0 {
            peak(&s.exo_torque_nm) / peak_human
        } else {
            0.0
        },
        rms_exo_torque_rate_nm_per_s: rms(&rate),
        rms_jerk_rad_per_s3: rms(&jerk),
        human_rms_reduction: None,
        human_peak_reduction: None,
        human_reversal_share: s.unassisted_human_torque_nm.as_ref().map(|u| {
            let against: f64 = s
                .human_torque_nm
                .iter()
                .zip(u)
                .filter(|(h, u)| *h * *u < 0.0)
                .map(|(h, _)| h.abs())
                .sum();
            if human > 0.0 {
                against / human
            } else {
                0.0
            }
        }),
    }
}

/// One finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Unique and stable: `<study>/<input>/<plant>/<controller>/<parameters>`, filesystem-safe.
    pub run_id: String,
    pub study: String,
    pub input: String,
    pub subject_id: Option<String>,
    pub trial_id: Option<String>,
    pub plant: String,
    pub controller: String,
    pub parameters: RunParameters,
    pub series: RunSeries,
    pub summary: RunSummary,
}

/// A run to make: its description and how to make it.
struct Job {
    study: &'static str,
    input: String,
    subject_id: Option<String>,
    trial_id: Option<String>,
    plant: String,
    controller: String,
    parameters: RunParameters,
    /// The key of the unassisted run it is compared with (same input and plant).
    baseline_key: String,
    is_baseline: bool,
    make: Box<dyn FnOnce() -> RunSeries + Send>,
}

fn values(sweep: &Sweep, default: f64) -> Vec<f64> {
    if sweep.is_empty() {
        vec![default]
    } else {
        sweep.clone()
    }
}

fn label(x: f64) -> String {
    // Short, exact enough and filesystem-safe: 1.078 → "1.078", 0.024 → "0.024".
    let s = format!("{x}");
    s.replace('-', "m")
}

fn parameter_tag(p: &RunParameters) -> String {
    let mut parts = Vec::new();
    for (name, v) in [
        ("kmax", p.max_stiffness_nm_per_rad),
        ("kf", p.sensitivity),
        ("ks", p.series_stiffness),
        ("alpha", p.alpha),
        ("beta", p.beta_s),
    ] {
        if let Some(v) = v {
            parts.push(format!("{name}{}", label(v)));
        }
    }
    if parts.is_empty() {
        "default".into()
    } else {
        parts.join("_")
    }
}

/// The knee controllers of one parameter set: tele-impedance, amplification, zero torque, off.
fn sea_controllers(
    settings: TeleImpedanceSettings,
    gain: f64,
) -> Result<Vec<Box<dyn Controller + Send>>, String> {
    Ok(vec![
        Box::new(TeleImpedance::new(settings)?),
        Box::new(TorqueAmplification {
            gain,
            torque_loop: settings.torque_loop,
        }),
        Box::new(ZeroTorque {
            torque_loop: settings.torque_loop,
        }),
        Box::new(Off),
    ])
}

/// What the knee-plant runs of one input share.
struct SeaInput<'a> {
    study: &'static str,
    input: String,
    subject_and_trial: (Option<String>, Option<String>),
    plant: SeaKneeParameters,
    gravity: Gravity,
    settings: TeleImpedanceSettings,
    gain: f64,
    sweep: &'a SeaSweep,
}

fn sea_jobs(
    jobs: &mut Vec<Job>,
    spec: SeaInput,
    human: impl Fn(SeaKnee) -> (Box<dyn Human + Send>, State, f64) + Clone + Send + 'static,
    rates: (f64, usize),
) -> Result<(), String> {
    let SeaInput {
        study,
        input,
        subject_and_trial,
        plant: base_plant,
        gravity,
        settings,
        gain,
        sweep,
    } = spec;
    let input = input.as_str();
    for k_max in values(
        &sweep.max_stiffness_nm_per_rad,
        settings.max_stiffness_nm_per_rad,
    ) {
        for k_f in values(&sweep.sensitivity, settings.sensitivity) {
            for k_s in values(
                &sweep.series_stiffness_nm_per_rad,
                base_plant.series_stiffness_nm_per_rad,
            ) {
                let mut s = settings;
                s.max_stiffness_nm_per_rad = k_max;
                s.sensitivity = k_f;
                let mut plant = SeaKnee::new(SeaKneeParameters {
                    series_stiffness_nm_per_rad: k_s,
                    ..base_plant
                });
                plant.gravity = gravity;
                let parameters = RunParameters {
                    max_stiffness_nm_per_rad: Some(k_max),
                    sensitivity: Some(k_f),
                    series_stiffness: Some(k_s),
                    ..RunParameters::default()
                };
                let tag = parameter_tag(&parameters);
                for (index, controller) in sea_controllers(s, gain)?.into_iter().enumerate() {
                    let name = controller.name();
                    let human = human.clone();
                    let mut controller = controller;
                    jobs.push(Job {
                        study,
                        input: input.to_string(),
                        subject_id: subject_and_trial.0.clone(),
                        trial_id: subject_and_trial.1.clone(),
                        plant: "sea_knee".into(),
                        controller: name,
                        parameters,
                        baseline_key: format!("{study}/{input}/{tag}"),
                        is_baseline: index == 3,
                        make: Box::new(move || {
                            let (mut person, initial, duration) = human(plant);
                            RunSeries::from(replay(
                                &plant,
                                controller.as_mut(),
                                person.as_mut(),
                                initial,
                                duration,
                                rates.0,
                                rates.1,
                            ))
                        }),
                    });
                }
            }
        }
    }
    Ok(())
}

/// Plans the configured runs and makes them in parallel; `progress(done, total)` after each.
pub fn plan_and_run(
    config: &ReplayConfig,
    recorded: &[RecordedTrial],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<Run>, String> {
    if !(config.controller_rate_hz.is_finite() && config.controller_rate_hz > 0.0) {
        return Err(format!(
            "controller_rate_hz must be positive, got {}",
            config.controller_rate_hz
        ));
    }
    let rates = (config.controller_rate_hz, config.substeps.max(1));
    let mut jobs: Vec<Job> = Vec::new();
    let st = &config.sit_to_stand;
    if st.enabled {
        let st2 = st.clone();
        sea_jobs(
            &mut jobs,
            SeaInput {
                study: "sit_to_stand",
                input: "minimum_jerk".into(),
                subject_and_trial: (None, None),
                plant: st.plant,
                gravity: st.gravity,
                settings: st.tele_impedance,
                gain: st.amplification_gain,
                sweep: &st.sweep,
            },
            move |plant| {
                let seated = st2.seated_deg.to_radians();
                let human = TrackingHuman {
                    plant,
                    trajectory: MinimumJerk {
                        from_rad: seated,
                        to_rad: st2.standing_deg.to_radians(),
                        start_s: st2.start_s,
                        duration_s: st2.rise_duration_s,
                    },
                    stiffness_nm_per_rad: st2.human_stiffness_nm_per_rad,
                    damping_nm_s_per_rad: st2.human_damping_nm_s_per_rad,
                    sti_torque_scale_nm: st2.sti_torque_scale_nm,
                    weight_transfer_s: st2.weight_transfer_s,
                };
                (
                    Box::new(human) as Box<dyn Human + Send>,
                    [seated, 0.0, seated, 0.0],
                    st2.total_s,
                )
            },
            rates,
        )?;
    }
    let rc = &config.recorded;
    if rc.enabled {
        for trial in recorded {
            let mut settings = rc.tele_impedance;
            if rc.sti_from_subject {
                let (lo, hi) = recorded
                    .iter()
                    .filter(|t| t.subject_id == trial.subject_id)
                    .flat_map(|t| t.stiffness_trend_index.iter())
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                        (lo.min(*v), hi.max(*v))
                    });
                if lo.is_finite() && hi > lo {
                    settings.sti_min = lo;
                    settings.sti_max = hi;
                }
            }
            let t = trial.clone();
            let rc2 = rc.clone();
            sea_jobs(
                &mut jobs,
                SeaInput {
                    study: "recorded",
                    input: format!("{}_{}", trial.subject_id, trial.trial_id),
                    subject_and_trial: (
                        Some(trial.subject_id.clone()),
                        Some(trial.trial_id.clone()),
                    ),
                    plant: rc.plant,
                    gravity: rc.gravity,
                    settings,
                    gain: rc.amplification_gain,
                    sweep: &rc.sweep,
                },
                move |plant| {
                    let q0 = t.knee_angle_rad.first().copied().unwrap_or(0.0);
                    let human = RecordedTrialHuman::new(
                        t.clone(),
                        plant,
                        rc2.applied,
                        rc2.tracking_stiffness_nm_per_rad,
                        rc2.tracking_damping_nm_s_per_rad,
                    );
                    (
                        Box::new(human) as Box<dyn Human + Send>,
                        [q0, 0.0, q0, 0.0],
                        t.duration_s(),
                    )
                },
                rates,
            )
            .map_err(|e| format!("{} {}: {e}", trial.subject_id, trial.trial_id))?;
        }
    }
    let vs = &config.vswing;
    if vs.enabled {
        let velocity = match vs.velocity {
            VelocitySetting::Exact => VelocitySource::Exact,
            VelocitySetting::HighGainObserver => VelocitySource::Observer(
                HighGainObserver::default()
                    .with_gamma(vs.observer_gamma)?
                    .with_epsilon(vs.observer_epsilon)?,
            ),
        };
        let duration = vs.periods * vs.trajectory.period_s();
        for &model in &vs.models {
            for k_s in values(
                &vs.sweep.spring_stiffness_n_per_m,
                vs.parameters.spring_stiffness_n_per_m,
            ) {
                let plant = VSwing::new(VSwingParameters {
                    spring_stiffness_n_per_m: k_s,
                    ..vs.parameters
                });
                let trajectory = vs.trajectory;
                let base = RunParameters {
                    series_stiffness: Some(k_s),
                    ..RunParameters::default()
                };
                let key = format!("vswing/harmonic/{}/{}", model.name(), parameter_tag(&base));
                jobs.push(Job {
                    study: "vswing",
                    input: "harmonic".into(),
                    subject_id: None,
                    trial_id: None,
                    plant: model.name().into(),
                    controller: "unassisted".into(),
                    parameters: base,
                    baseline_key: key.clone(),
                    is_baseline: true,
                    make: Box::new(move || {
                        RunSeries::from_vswing(
                            replay_vswing(&plant, model, None, &trajectory, duration, rates.0),
                            false,
                        )
                    }),
                });
                for alpha in values(&vs.sweep.alpha, vs.alpha) {
                    for beta in values(&vs.sweep.beta_s, vs.beta_s) {
                        let ofac = Ofac::default()
                            .with_alpha(alpha)?
                            .with_beta(beta)?
                            .with_velocity(velocity);
                        jobs.push(Job {
                            study: "vswing",
                            input: "harmonic".into(),
                            subject_id: None,
                            trial_id: None,
                            plant: model.name().into(),
                            controller: "ofac".into(),
                            parameters: RunParameters {
                                alpha: Some(alpha),
                                beta_s: Some(beta),
                                ..base
                            },
                            baseline_key: key.clone(),
                            is_baseline: false,
                            make: Box::new(move || {
                                RunSeries::from_vswing(
                                    replay_vswing(
                                        &plant,
                                        model,
                                        Some(&ofac),
                                        &trajectory,
                                        duration,
                                        rates.0,
                                    ),
                                    true,
                                )
                            }),
                        });
                    }
                }
            }
        }
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    let mut runs: Vec<(Run, String, bool)> = jobs
        .into_par_iter()
        .map(|job| {
            let series = (job.make)();
            let summary = summarize(&series);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                total,
            );
            let run_id = format!(
                "{}__{}__{}__{}__{}",
                job.study,
                job.input,
                job.plant,
                job.controller,
                parameter_tag(&job.parameters)
            );
            (
                Run {
                    run_id,
                    study: job.study.into(),
                    input: job.input,
                    subject_id: job.subject_id,
                    trial_id: job.trial_id,
                    plant: job.plant,
                    controller: job.controller,
                    parameters: job.parameters,
                    series,
                    summary,
                },
                job.baseline_key,
                job.is_baseline,
            )
        })
        .collect();
    // Compare every run with its unassisted baseline.
    let baselines: std::collections::HashMap<String, RunSummary> = runs
        .iter()
        .filter(|(_, _, is)| *is)
        .map(|(r, key, _)| (key.clone(), r.summary))
        .collect();
    for (run, key, _) in runs.iter_mut() {
        if let Some(b) = baselines.get(key) {
            if b.rms_human_torque_nm > 0.0 {
                run.summary.human_rms_reduction =
                    Some(1.0 - run.summary.rms_human_torque_nm / b.rms_human_torque_nm);
            }
            if b.peak_human_torque_nm > 0.0 {
                run.summary.human_peak_reduction =
                    Some(1.0 - run.summary.peak_human_torque_nm / b.peak_human_torque_nm);
            }
        }
    }
    let mut runs: Vec<Run> = runs.into_iter().map(|(r, _, _)| r).collect();
    runs.sort_by(|a, b| a.run_id.cmp(&b.run_id));
    Ok(runs)
}
