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
use serde::Serialize;

use crate::config::{
    RecordedStudy, ReplayConfig, SeaSweep, SitToStandStudy, Sweep, VSwingStudy, VelocitySetting,
};
use crate::controller::{
    Controller, ControllerKind, Off, TeleImpedance, TeleImpedanceSettings, TorqueAmplification,
    ZeroTorque,
};
use crate::observer::HighGainObserver;
use crate::ofac::{replay_vswing, Ofac, VSwingSeries, VelocitySource};
use crate::plant::{Gravity, SeaKnee, SeaKneeParameters, State};
use crate::profiles::{MinimumJerk, TrackingHuman};
use crate::recorded::{RecordedTrial, RecordedTrialHuman};
use crate::replay::{replay, Human, ReplaySeries};
use crate::vswing::{VSwing, VSwingParameters};

/// The swept values of one run (None where the parameter does not apply).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RunParameters {
    /// K_max [N·m/rad] (knee-plant runs).
    pub max_stiffness_nm_per_rad: Option<f64>,
    /// k_f of Eq. 16 (knee-plant runs).
    pub sensitivity: Option<f64>,
    /// K_s: [N·m/rad] on the knee plant, [N/m] on VSwing.
    pub series_stiffness: Option<f64>,
    /// α (OFAC runs).
    pub alpha: Option<f64>,
    /// β [s] (OFAC runs).
    pub beta_s: Option<f64>,
}

/// A run's time series in the columns of `schemas/replay_series.json` (None = not applicable).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunSeries {
    /// Time [s].
    pub time_s: Vec<f64>,
    /// Knee angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// Knee angular velocity [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// τ_h, the human's torque [N·m].
    pub human_torque_nm: Vec<f64>,
    /// The exoskeleton's torque on the knee [N·m].
    pub exo_torque_nm: Vec<f64>,
    /// τ̂_h the controller saw.
    pub human_torque_estimate_nm: Option<Vec<f64>>,
    /// The STI the controller saw.
    pub stiffness_trend_index: Option<Vec<f64>>,
    /// The human's torque without assistance at the same motion (VSwing).
    pub unassisted_human_torque_nm: Option<Vec<f64>>,
    /// Exoskeleton-link angle [rad].
    pub exo_angle_rad: Option<Vec<f64>>,
    /// θ_ref [rad].
    pub position_reference_rad: Option<Vec<f64>>,
    /// K_ref [N·m/rad].
    pub stiffness_reference_nm_per_rad: Option<Vec<f64>>,
    /// τ_ref [N·m].
    pub torque_reference_nm: Option<Vec<f64>>,
    /// τ_e at the link [N·m].
    pub motor_torque_nm: Option<Vec<f64>>,
    /// θ_s [rad].
    pub spring_deflection_rad: Option<Vec<f64>>,
    /// VSwing actuator stroke [m].
    pub actuator_stroke_m: Option<Vec<f64>>,
    /// VSwing motor position [m].
    pub motor_position_m: Option<Vec<f64>>,
    /// VSwing spring deflection [m].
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
    /// Length of the run [s].
    pub duration_s: f64,
    /// Peak |τ_h| [N·m].
    pub peak_human_torque_nm: f64,
    /// RMS τ_h [N·m].
    pub rms_human_torque_nm: f64,
    /// Peak |τ_exo| [N·m].
    pub peak_exo_torque_nm: f64,
    /// RMS τ_exo [N·m].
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
    /// 1 − peak |τ_h| / the baseline's peak |τ_h|.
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

/// The studies of a replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Study {
    /// Paper 000 §6.2, Fig. 10/15: the synthetic tracking human on Eq. 18.
    SitToStand,
    /// Each validated trial's calibrated-model torque and STI driving the controllers.
    Recorded,
    /// Paper 001 §7.1, Fig. 19: the harmonic on the VSwing models.
    VSwing,
}

impl Study {
    /// The name in the `study` column and in run ids.
    pub const fn name(self) -> &'static str {
        match self {
            Study::SitToStand => "sit_to_stand",
            Study::Recorded => "recorded",
            Study::VSwing => "vswing",
        }
    }
}

/// One finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Unique and stable: `<study>/<input>/<plant>/<controller>/<parameters>`, filesystem-safe.
    pub run_id: String,
    /// Which study made the run.
    pub study: Study,
    /// The input: `minimum_jerk`, `harmonic` or `<subject>_<trial>`.
    pub input: String,
    /// The subject, for recorded runs.
    pub subject_id: Option<String>,
    /// The trial, for recorded runs.
    pub trial_id: Option<String>,
    /// The plant model: `sea_knee`, `vswing_linear` or `vswing_nonlinear`.
    pub plant: String,
    /// The controller.
    pub controller: ControllerKind,
    /// The swept values of the run.
    pub parameters: RunParameters,
    /// The time series.
    pub series: RunSeries,
    /// The figures of merit.
    pub summary: RunSummary,
}

/// A run to make: its description and how to make it.
struct Job {
    study: Study,
    input: String,
    subject_id: Option<String>,
    trial_id: Option<String>,
    plant: String,
    controller: ControllerKind,
    parameters: RunParameters,
    /// The key of the unassisted run it is compared with (same input and plant).
    baseline_key: String,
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
    study: Study,
    input: String,
    subject_and_trial: (Option<String>, Option<String>),
    plant: SeaKneeParameters,
    gravity: Gravity,
    settings: TeleImpedanceSettings,
    gain: f64,
    sweep: &'a SeaSweep,
}

/// The controller rate [Hz] and the plant substeps per controller period.
type Rates = (f64, usize);

fn sea_jobs(
    jobs: &mut Vec<Job>,
    spec: SeaInput,
    human: impl Fn(SeaKnee) -> (Box<dyn Human + Send>, State, f64) + Clone + Send + 'static,
    rates: Rates,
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
                for mut controller in sea_controllers(s, gain)? {
                    let human = human.clone();
                    jobs.push(Job {
                        study,
                        input: input.to_string(),
                        subject_id: subject_and_trial.0.clone(),
                        trial_id: subject_and_trial.1.clone(),
                        plant: "sea_knee".into(),
                        controller: controller.kind(),
                        parameters,
                        baseline_key: format!("{}/{input}/{tag}", study.name()),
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

/// The sit-to-stand study's runs: the minimum-jerk rise of the tracking human.
fn sit_to_stand_jobs(
    st: &SitToStandStudy,
    rates: Rates,
    jobs: &mut Vec<Job>,
) -> Result<(), String> {
    let st2 = st.clone();
    sea_jobs(
        jobs,
        SeaInput {
            study: Study::SitToStand,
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
    )
}

/// The recorded study's runs: each validated trial drives the knee controllers, with the STI
/// range of its subject when `sti_from_subject`.
fn recorded_jobs(
    rc: &RecordedStudy,
    recorded: &[RecordedTrial],
    rates: Rates,
    jobs: &mut Vec<Job>,
) -> Result<(), String> {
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
            jobs,
            SeaInput {
                study: Study::Recorded,
                input: format!("{}_{}", trial.subject_id, trial.trial_id),
                subject_and_trial: (Some(trial.subject_id.clone()), Some(trial.trial_id.clone())),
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
    Ok(())
}

/// The VSwing study's runs: per model and spring stiffness, the unassisted harmonic and OFAC
/// over the α, β sweep.
fn vswing_jobs(vs: &VSwingStudy, rates: Rates, jobs: &mut Vec<Job>) -> Result<(), String> {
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
            let job = |controller, parameters, make: Box<dyn FnOnce() -> RunSeries + Send>| Job {
                study: Study::VSwing,
                input: "harmonic".into(),
                subject_id: None,
                trial_id: None,
                plant: model.name().into(),
                controller,
                parameters,
                baseline_key: key.clone(),
                make,
            };
            jobs.push(job(
                ControllerKind::Unassisted,
                base,
                Box::new(move || {
                    RunSeries::from_vswing(
                        replay_vswing(&plant, model, None, &trajectory, duration, rates.0),
                        false,
                    )
                }),
            ));
            for alpha in values(&vs.sweep.alpha, vs.alpha) {
                for beta in values(&vs.sweep.beta_s, vs.beta_s) {
                    let ofac = Ofac::default()
                        .with_alpha(alpha)?
                        .with_beta(beta)?
                        .with_velocity(velocity);
                    let parameters = RunParameters {
                        alpha: Some(alpha),
                        beta_s: Some(beta),
                        ..base
                    };
                    jobs.push(job(
                        ControllerKind::Ofac,
                        parameters,
                        Box::new(move || {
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
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Makes `jobs` in parallel, `progress(done, total)` after each; each run with the key of its
/// baseline.
fn run_jobs(jobs: Vec<Job>, progress: &(dyn Fn(usize, usize) + Sync)) -> Vec<(Run, String)> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    jobs.into_par_iter()
        .map(|job| {
            let series = (job.make)();
            let summary = summarize(&series);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                total,
            );
            let run_id = format!(
                "{}__{}__{}__{}__{}",
                job.study.name(),
                job.input,
                job.plant,
                job.controller.name(),
                parameter_tag(&job.parameters)
            );
            (
                Run {
                    run_id,
                    study: job.study,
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
            )
        })
        .collect()
}

/// Fills in each run's reductions against its unassisted baseline (same input and plant).
fn compare_with_baselines(runs: &mut [(Run, String)]) {
    let baselines: std::collections::HashMap<String, RunSummary> = runs
        .iter()
        .filter(|(r, _)| r.controller.is_baseline())
        .map(|(r, key)| (key.clone(), r.summary))
        .collect();
    for (run, key) in runs.iter_mut() {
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
}

/// Plans the configured runs and makes them in parallel; `progress(done, total)` after each.
/// The runs come back sorted by id, each compared with its unassisted baseline.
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
    if config.sit_to_stand.enabled {
        sit_to_stand_jobs(&config.sit_to_stand, rates, &mut jobs)?;
    }
    if config.recorded.enabled {
        recorded_jobs(&config.recorded, recorded, rates, &mut jobs)?;
    }
    if config.vswing.enabled {
        vswing_jobs(&config.vswing, rates, &mut jobs)?;
    }
    let mut runs = run_jobs(jobs, progress);
    compare_with_baselines(&mut runs);
    let mut runs: Vec<Run> = runs.into_iter().map(|(r, _)| r).collect();
    runs.sort_by(|a, b| a.run_id.cmp(&b.run_id));
    Ok(runs)
}
