//! Calibration of the EMG-driven knee model, paper 000 §3.1: per subject, the seven parameters
//! of each of the six muscles (Fmax, ψo, lo_m, A, C0, C1, C2; Eq. 1–8) are fitted by bounded
//! nonlinear least squares (each within ±10 % of nominal) so that the model torque of Eq. 9
//! matches the measured human torque τ̂_h of Eq. 13 over the calibration trials.
//!
//! - [`solver::TrustRegionReflective`]: the bounded least-squares method, an argmin `Solver`.
//! - [`problem::KneeCalibrationProblem`]: residuals and the structured, chunked normal
//!   equations (forward-mode dual numbers per muscle).
//! - [`fit::calibrate_subject`]: the pure core, samples in, [`fit::SubjectCalibration`] out
//!   (starts, parameters, standard errors, identifiability).
//! - [`calibrate_dataset`]: the I/O edge that reads `condition/conditioned/…`, calibrates
//!   subjects in parallel and writes the five `calibration_*` tables.
//!
//! ```no_run
//! use emgpipe_calibrate::{calibrate_dataset, CalibrateConfig};
//! use emgpipe_model::ParameterSet;
//! let manifest = emgpipe_io::Manifest::from_path("datasets/sample/manifest.toml".as_ref())?;
//! let summary = calibrate_dataset(
//!     &manifest,
//!     &emgpipe_io::OutputLayout::new("outputs/sample"),
//!     &ParameterSet::gait2392(),
//!     &CalibrateConfig::default(),
//!     &|_subject| {},
//! )?;
//! println!("{} subjects calibrated", summary.fits.len());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod config;
pub mod consistency;
pub mod fit;
mod gram;
pub mod identifiability;
pub mod problem;
pub mod search;
pub mod solver;
pub mod tables;
pub mod timing;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use emgpipe_io::columns::TableColumns;
use emgpipe_io::manifest::Trial;
use emgpipe_io::{sha256_file, Manifest, OutputLayout, Provenance, Rejected, Stage, StageError};
use emgpipe_model::{Muscle, MuscleParameters, ParameterSet, PARAMETER_NAMES};
use rayon::prelude::*;

pub use config::{ActivationDynamics, CalibrateConfig, CalibrationSplit};
pub use fit::{calibrate_subject, SubjectCalibration};
pub use problem::CalibrationSamples;
pub use search::{Hyperparameters, Timing};
pub use timing::TrialInputs;

/// Why calibration could not run at all (a subject that fails is listed in [`CalibrateSummary::rejected`] instead).
pub type CalibrateError = StageError;

/// What [`calibrate_dataset`] did.
#[derive(Debug, Clone)]
pub struct CalibrateSummary {
    /// One calibration per subject that could be fitted.
    pub fits: Vec<SubjectCalibration>,
    /// Subjects (trial `*`) or single trials that could not be used, with the reason.
    pub rejected: Vec<Rejected>,
    /// The `calibrate/` folder written.
    pub out_dir: PathBuf,
}

/// The trials of `subject` that the split selects.
pub fn calibration_trials<'a>(
    manifest: &'a Manifest,
    subject: &str,
    split: &CalibrationSplit,
) -> Vec<&'a Trial> {
    manifest
        .trials
        .iter()
        .filter(|t| t.subject == subject)
        .filter(|t| match split {
            CalibrationSplit::ManifestRole => t.role == "calibration",
            CalibrationSplit::EvenNumbered => t.number.is_some_and(|n| n % 2 == 0),
            CalibrationSplit::Trials(ids) => ids.contains(&t.id),
        })
        .collect()
}

/// Every k-th row, k = round(rate / `residual_rate_hz`) ≥ 1, for a table on a clock of `time_s`.
pub fn decimation(time_s: &[f64], residual_rate_hz: f64) -> usize {
    if time_s.len() < 2 {
        return 1;
    }
    let rate = (time_s.len() - 1) as f64 / (time_s[time_s.len() - 1] - time_s[0]);
    ((rate / residual_rate_hz).round() as usize).max(1)
}

/// One conditioned trial's full-rate columns for the model's `muscles` (their `emg_<muscle>`
/// columns, the second-joint angles where the table has them). An error names the file and what
/// is missing.
pub fn read_trial_inputs(
    path: &Path,
    trial_id: &str,
    muscles: &[Muscle],
    weight: f64,
) -> Result<TrialInputs, String> {
    let table = TableColumns::read(path)?;
    let origin = table.origin();
    let torque = table.f64("human_torque_nm")?;
    if torque.iter().all(|t| t.is_nan()) {
        return Err(format!(
            "{origin}: no measured human torque (human_torque_nm is null: the trial lacks the spring deflection or subject masses of Eq. 13)"
        ));
    }
    let mut emg = Vec::with_capacity(muscles.len());
    for m in muscles {
        let column = format!("emg_{}", m.name());
        let values = if table.has(&column) {
            table.f64(&column)?
        } else {
            Vec::new()
        };
        if values.iter().all(|v| v.is_nan()) {
            return Err(format!(
                "{origin}: no EMG for {} ({column} is null), which the nominal parameter set's model needs: map a channel to it (`muscle` or `also_drives` in the manifest) or use a set without it",
                m.name()
            ));
        }
        emg.push(values);
    }
    let optional = |column: &str| {
        table
            .f64(column)
            .ok()
            .filter(|v| v.iter().any(|x| x.is_finite()))
    };
    let second_joint_rad = timing::second_joint_columns().map(|(_, column)| optional(&column));
    let second_joint_velocity_rad_per_s =
        timing::second_joint_velocity_columns().map(|(_, column)| optional(&column));
    let measured_geometry = muscles
        .iter()
        .map(|m| {
            let length = optional(&format!("mtu_length_{}_m", m.name()));
            let arm = optional(&format!("knee_moment_arm_{}_m", m.name()));
            let velocity = optional(&format!("mtu_velocity_{}_m_per_s", m.name()));
            match (length, arm) {
                (Some(mtu_length_m), Some(knee_moment_arm_m)) => {
                    Ok(Some(emgpipe_model::MeasuredGeometry {
                        mtu_length_m,
                        mtu_velocity_m_per_s: velocity.unwrap_or_default(),
                        knee_moment_arm_m,
                    }))
                }
                (None, None) => Ok(None),
                _ => Err(format!(
                    "{origin}: {} has a measured length or knee moment arm but not both",
                    m.name()
                )),
            }
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(TrialInputs {
        trial_id: trial_id.to_string(),
        time_s: table.f64("time_s")?,
        knee_angle_rad: table.f64("knee_angle_rad")?,
        knee_velocity_rad_per_s: table.f64("knee_velocity_rad_per_s")?,
        human_torque_nm: torque,
        interpolated: table.bool("interpolated")?,
        in_window: table.bool("in_window")?,
        second_joint_rad,
        second_joint_velocity_rad_per_s,
        emg,
        measured_geometry,
        weight,
    })
}

/// One subject's calibration from its trials' inputs: the delay, prior weight, activation
/// dynamics and C0 box chosen as [`search`] says, then the least-squares fit from every start.
pub fn calibrate_from_inputs(
    subject_id: &str,
    trials: &[TrialInputs],
    nominal: &ParameterSet,
    config: &CalibrateConfig,
) -> Result<SubjectCalibration, String> {
    let muscles = nominal.muscles();
    let geometry = timing::UnitGeometry::of(nominal, &muscles);
    timing::check_geometry_sources(trials, &muscles)?;
    for t in trials {
        timing::check_second_joints(t, &muscles, &geometry)?;
    }
    consistency::check_calibration_inputs(
        trials,
        &muscles,
        &geometry,
        &nominal.model(config.model),
    )?;
    let inputs = search::SubjectInputs {
        trials,
        muscles: &muscles,
        geometry,
        nominal,
        config,
    };
    let (chosen, scores, profile) = inputs.choose()?;
    let (samples, layout) = inputs.final_problem(&chosen)?;
    let ids = trials.iter().map(|t| t.trial_id.clone()).collect();
    let mut fit = calibrate_subject(subject_id, ids, &samples, &layout, config)?;
    fit.timing = chosen;
    fit.cross_validation = scores;
    fit.delay_profile = profile;
    Ok(fit)
}

/// Calibrates every subject of the manifest that has conditioned calibration trials in the
/// layout's `condition/`, subjects in parallel, and writes the `calibration_*` tables to its
/// `calibrate/`.
pub fn calibrate_dataset(
    manifest: &Manifest,
    layout: &OutputLayout,
    nominal: &ParameterSet,
    config: &CalibrateConfig,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<CalibrateSummary, CalibrateError> {
    config.validate().map_err(CalibrateError::Config)?;
    // Caught before any work: a box that excludes its nominal, a muscle the set lacks.
    fit::build_layout(nominal, &nominal.muscles(), config, 0.0).map_err(CalibrateError::Config)?;
    let muscles = nominal.muscles();
    type Outcome = Result<(SubjectCalibration, Vec<(String, String)>), Rejected>;
    let outcomes: Vec<(Outcome, Vec<Rejected>)> = manifest
        .subjects
        .par_iter()
        .map(|subject| {
            let reject = |reason: String| Rejected {
                subject_id: subject.id.clone(),
                trial_id: "*".into(),
                reason,
            };
            let mut trial_rejects = Vec::new();
            let mut trial_inputs = Vec::new();
            let mut used = Vec::new();
            let mut inputs = Vec::new();
            for t in calibration_trials(manifest, &subject.id, &config.split) {
                let path =
                    layout.trial_table_path(Stage::Condition, "conditioned", &t.subject, &t.id);
                if !path.exists() {
                    continue; // rejected upstream; ingest/condition listed it
                }
                let weight = config.trial_weights.get(&t.id).copied().unwrap_or(1.0);
                let appended = sha256_file(&path)
                    .map_err(|e| e.to_string())
                    .and_then(|sha| {
                        read_trial_inputs(&path, &t.id, &muscles, weight).map(|trial| {
                            trial_inputs.push(trial);
                            sha
                        })
                    });
                match appended {
                    Ok(sha) => {
                        let relative = path.strip_prefix(layout.root()).unwrap_or(&path);
                        inputs.push((relative.display().to_string(), sha));
                        used.push(t.id.clone());
                    }
                    Err(reason) => trial_rejects.push(Rejected::trial(t, reason)),
                }
            }
            let outcome = if used.is_empty() {
                Err(reject(format!(
                    "no conditioned calibration trials (split {:?})",
                    config.split
                )))
            } else {
                calibrate_from_inputs(&subject.id, &trial_inputs, nominal, config)
                    .map(|fit| (fit, inputs))
                    .map_err(reject)
            };
            progress(&subject.id);
            (outcome, trial_rejects)
        })
        .collect();
    let mut fits = Vec::new();
    let mut rejected = Vec::new();
    let mut all_inputs = Vec::new();
    for (outcome, trial_rejects) in outcomes {
        rejected.extend(trial_rejects);
        match outcome {
            Ok((fit, inputs)) => {
                fits.push(fit);
                all_inputs.extend(inputs);
            }
            Err(r) => rejected.push(r),
        }
    }
    let config_json = serde_json::json!({
        "calibrate": config,
        "nominal_parameter_set": nominal.name,
    });
    let mut provenance = Provenance::new("calibrate", config_json);
    for (path, sha) in all_inputs {
        provenance = provenance.with_input(path, sha);
    }
    let tables = [
        ("calibration_parameters", tables::parameters_table(&fits)?),
        (
            "calibration_correlations",
            tables::correlations_table(&fits)?,
        ),
        ("calibration_trace", tables::trace_table(&fits)?),
        (
            "calibration_summary",
            tables::summary_table(&fits, &config.preset)?,
        ),
        ("calibration_selection", tables::selection_table(&fits)?),
    ];
    for (name, batch) in tables {
        layout.write_table(Stage::Calibrate, name, &batch, &provenance)?;
    }
    Ok(CalibrateSummary {
        fits,
        rejected,
        out_dir: layout.stage_dir(Stage::Calibrate),
    })
}

/// A subject's calibrated model as the later stages need it.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedSubject {
    /// The model's units, in order.
    pub muscles: Vec<Muscle>,
    /// Their calibrated parameters.
    pub parameters: Vec<MuscleParameters>,
    /// The delay, dynamics, prior weight and C0 box the subject was calibrated with.
    pub timing: Timing,
    /// The calibration trials (for baselines fitted on the same data).
    pub trials: Vec<String>,
}

/// The calibrated parameters of every subject in `calibration_parameters.parquet`, with the
/// delay, dynamics and prior weight of the selected start in `calibration_summary.parquet`
/// beside it.
pub fn read_fitted_parameters(path: &Path) -> Result<HashMap<String, FittedSubject>, String> {
    let table = TableColumns::read(path)?;
    let origin = table.origin();
    let subjects = table.opt_text("subject_id")?;
    let muscles = table.opt_text("muscle")?;
    let names = table.opt_text("parameter")?;
    let fitted = table.f64("fitted")?;
    let mut values: HashMap<String, Vec<(Muscle, [f64; 7])>> = HashMap::new();
    for i in 0..fitted.len() {
        let (Some(subject), Some(muscle), Some(name)) = (&subjects[i], &muscles[i], &names[i])
        else {
            return Err(format!("{origin}: row {i} has a null key"));
        };
        let m = Muscle::from_name(muscle)
            .ok_or_else(|| format!("{origin}: row {i}: unknown muscle {muscle}"))?;
        let k = PARAMETER_NAMES
            .iter()
            .position(|p| p == name)
            .ok_or_else(|| format!("{origin}: row {i}: unknown parameter {name}"))?;
        let rows = values.entry(subject.clone()).or_default();
        if rows.last().is_none_or(|(last, _)| *last != m) {
            rows.push((m, [f64::NAN; 7]));
        }
        rows.last_mut().expect("pushed").1[k] = fitted[i];
    }
    let timings = read_timings(&path.with_file_name("calibration_summary.parquet"))?;
    values
        .into_iter()
        .map(|(subject, rows)| {
            if rows.iter().any(|(_, v)| v.iter().any(|x| !x.is_finite())) {
                return Err(format!(
                    "{origin}: subject {subject} lacks some of its units' seven parameters"
                ));
            }
            let (timing, trials) = timings.get(&subject).cloned().ok_or_else(|| {
                format!("{origin}: subject {subject} has no selected row in calibration_summary")
            })?;
            Ok((
                subject,
                FittedSubject {
                    muscles: rows.iter().map(|r| r.0).collect(),
                    parameters: rows
                        .iter()
                        .map(|r| MuscleParameters::from_array(r.1))
                        .collect(),
                    timing,
                    trials,
                },
            ))
        })
        .collect()
}

/// The delay, dynamics and prior weight of each subject's selected start.
fn read_timings(path: &Path) -> Result<HashMap<String, (Timing, Vec<String>)>, String> {
    let table = TableColumns::read(path)?;
    let origin = table.origin();
    let subjects = table.opt_text("subject_id")?;
    let selected = table.bool("selected")?;
    let delay = table.f64("delay_s")?;
    let weight = table.f64("prior_weight")?;
    let c0_box = table.f64("c0_slack_fraction")?;
    let dynamics = table.opt_text("activation_dynamics_json")?;
    let trials = table.opt_text("trials")?;
    let mut out = HashMap::new();
    for i in 0..subjects.len() {
        if !selected[i] {
            continue;
        }
        let (Some(subject), Some(json)) = (&subjects[i], &dynamics[i]) else {
            return Err(format!("{origin}: row {i} has a null key"));
        };
        let dynamics: ActivationDynamics = serde_json::from_str(json)
            .map_err(|e| format!("{origin}: row {i}: activation_dynamics_json: {e}"))?;
        let ids = trials[i]
            .as_deref()
            .unwrap_or_default()
            .split(',')
            .filter(|t| !t.is_empty())
            .map(str::to_string)
            .collect();
        out.insert(
            subject.clone(),
            (
                Timing {
                    delay_s: delay[i],
                    settings: Hyperparameters {
                        prior_weight: weight[i],
                        dynamics,
                        c0_slack_fraction: Some(c0_box[i]).filter(|f| !f.is_nan()),
                    },
                },
                ids,
            ),
        );
    }
    Ok(out)
}
