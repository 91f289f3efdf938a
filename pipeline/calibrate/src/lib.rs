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
//!   subjects in parallel and writes the four `calibration_*` tables.
//!
//! ```no_run
//! use emgpipe_calibrate::{calibrate_dataset, CalibrateConfig};
//! use emgpipe_model::ParameterSet;
//! let manifest = emgpipe_io::Manifest::from_path("datasets/sample/manifest.toml".as_ref())?;
//! let summary = calibrate_dataset(
//!     &manifest,
//!     "outputs/sample/condition".as_ref(),
//!     "outputs/sample/calibrate".as_ref(),
//!     &ParameterSet::gait2392(),
//!     &CalibrateConfig::default(),
//!     &|_subject| {},
//! )?;
//! println!("{} subjects calibrated", summary.fits.len());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod config;
pub mod fit;
pub mod identifiability;
pub mod problem;
pub mod solver;
pub mod tables;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use emgpipe_ingest::{trial_table_path, Rejected};
use emgpipe_io::columns::{bool_values, f64_values, read_table, str_values};
use emgpipe_io::manifest::Trial;
use emgpipe_io::{sha256_file, write_parquet, IoError, Manifest, Provenance};
use emgpipe_model::{Muscle, MuscleParameters, ParameterSet, PARAMETER_NAMES};
use rayon::prelude::*;

pub use config::{CalibrateConfig, CalibrationSplit};
pub use fit::{calibrate_subject, SubjectCalibration};
pub use problem::CalibrationSamples;

#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("configuration: {0}")]
    Config(String),
}

#[derive(Debug, Clone)]
pub struct CalibrateSummary {
    pub fits: Vec<SubjectCalibration>,
    /// Subjects (trial `*`) or single trials that could not be used, with the reason.
    pub rejected: Vec<Rejected>,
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

/// One conditioned trial's usable rows (not interpolated, every input finite), decimated to about
/// `residual_rate_hz`, appended to `samples`. Returns how many rows were dropped for missing inputs.
pub fn append_trial_samples(
    path: &Path,
    trial_index: u32,
    weight: f64,
    residual_rate_hz: f64,
    samples: &mut CalibrationSamples,
) -> Result<usize, String> {
    let origin = path.display().to_string();
    let batch = read_table(path).map_err(|e| e.to_string())?;
    let decimate = decimation(&f64_values(&batch, "time_s", &origin)?, residual_rate_hz);
    let angle = f64_values(&batch, "knee_angle_rad", &origin)?;
    let velocity = f64_values(&batch, "knee_velocity_rad_per_s", &origin)?;
    let torque = f64_values(&batch, "human_torque_nm", &origin)?;
    let interpolated = bool_values(&batch, "interpolated", &origin)?;
    let emg: Vec<Vec<f64>> = Muscle::ALL
        .iter()
        .map(|m| f64_values(&batch, &format!("emg_{}", m.name()), &origin))
        .collect::<Result<_, _>>()?;
    if torque.iter().all(|t| t.is_nan()) {
        return Err(format!(
            "{origin}: no measured human torque (human_torque_nm is null: the trial lacks the spring deflection or subject masses of Eq. 13)"
        ));
    }
    if let Some(m) = Muscle::ALL
        .iter()
        .find(|m| emg[m.index()].iter().all(|v| v.is_nan()))
    {
        return Err(format!(
            "{origin}: no EMG for {} (emg_{} is null)",
            m.name(),
            m.name()
        ));
    }
    let mut dropped = 0;
    for i in (0..torque.len()).step_by(decimate) {
        let u: [f64; 6] = std::array::from_fn(|m| emg[m][i]);
        let usable = !interpolated[i]
            && angle[i].is_finite()
            && velocity[i].is_finite()
            && torque[i].is_finite()
            && u.iter().all(|v| v.is_finite());
        if !usable {
            dropped += 1;
            continue;
        }
        samples.excitations.push(u);
        samples.knee_angle_rad.push(angle[i]);
        samples.knee_velocity_rad_per_s.push(velocity[i]);
        samples.measured_torque_nm.push(torque[i]);
        samples.weight.push(weight);
        samples.trial.push(trial_index);
    }
    Ok(dropped)
}

/// Calibrates every subject of the manifest that has conditioned calibration trials in
/// `condition_dir`, subjects in parallel, and writes the `calibration_*` tables to `out_dir`.
pub fn calibrate_dataset(
    manifest: &Manifest,
    condition_dir: &Path,
    out_dir: &Path,
    nominal: &ParameterSet,
    config: &CalibrateConfig,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<CalibrateSummary, CalibrateError> {
    config.validate().map_err(CalibrateError::Config)?;
    let layout = fit::build_layout(nominal, config).map_err(CalibrateError::Config)?;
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
            let mut samples = CalibrationSamples::default();
            let mut used = Vec::new();
            let mut inputs = Vec::new();
            for t in calibration_trials(manifest, &subject.id, &config.split) {
                let path = trial_table_path(condition_dir, "conditioned", &t.subject, &t.id);
                if !path.exists() {
                    continue; // rejected upstream; ingest/condition listed it
                }
                let weight = config.trial_weights.get(&t.id).copied().unwrap_or(1.0);
                let appended = sha256_file(&path)
                    .map_err(|e| e.to_string())
                    .and_then(|sha| {
                        append_trial_samples(
                            &path,
                            used.len() as u32,
                            weight,
                            config.residual_rate_hz,
                            &mut samples,
                        )
                        .map(|_| sha)
                    });
                match appended {
                    Ok(sha) => {
                        let relative = path.strip_prefix(condition_dir).unwrap_or(&path);
                        inputs.push((format!("condition/{}", relative.display()), sha));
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
                calibrate_subject(&subject.id, used, &samples, &layout, config)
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
        ("calibration_summary", tables::summary_table(&fits)?),
    ];
    for (name, batch) in tables {
        write_parquet(
            &out_dir.join(format!("{name}.parquet")),
            &[batch],
            &provenance,
        )?;
    }
    Ok(CalibrateSummary {
        fits,
        rejected,
        out_dir: out_dir.to_path_buf(),
    })
}

/// The calibrated parameters of every subject in `calibration_parameters.parquet`.
pub fn read_fitted_parameters(
    path: &Path,
) -> Result<HashMap<String, [MuscleParameters; 6]>, String> {
    let origin = path.display().to_string();
    let batch = read_table(path).map_err(|e| e.to_string())?;
    let subjects = str_values(&batch, "subject_id", &origin)?;
    let muscles = str_values(&batch, "muscle", &origin)?;
    let names = str_values(&batch, "parameter", &origin)?;
    let fitted = f64_values(&batch, "fitted", &origin)?;
    let mut values: HashMap<String, [[f64; 7]; 6]> = HashMap::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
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
        values.entry(subject.clone()).or_insert([[f64::NAN; 7]; 6])[m.index()][k] = fitted[i];
        *seen.entry(subject.clone()).or_default() += 1;
    }
    values
        .into_iter()
        .map(|(subject, v)| {
            if seen[&subject] != 42 || v.iter().flatten().any(|x| !x.is_finite()) {
                return Err(format!(
                    "{origin}: subject {subject} does not have all 42 parameters"
                ));
            }
            Ok((subject, v.map(MuscleParameters::from_array)))
        })
        .collect()
}
