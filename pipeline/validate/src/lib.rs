//! Validation of calibrated subject models on held-out trials (paper 000 §3.2, Fig. 4,
//! Eq. 14): NRMSE, RMSE, R², peak error and lag-optimal correlation of the model torque
//! (Eq. 9) against the measured torque τ_measured = τ_g + τ_e (Eq. 13), per trial, with the
//! uncalibrated nominal model as a baseline; then aggregates per subject, task and cohort.
//!
//! - [`metrics::metrics`]: the metrics of one pair of series (which form of Eq. 14, and why).
//! - [`trial::validate_trial`]: the pure core for one trial.
//! - [`aggregate::summarize`]: polars lazy queries over `validation_metrics.parquet`.
//! - [`validate_dataset`]: the I/O edge (reads `condition/` and `calibrate/`, writes
//!   `validate/validation_metrics.parquet`, `validate/series/…`, `validate/validation_summary.parquet`).
//!
//! ```
//! use emgpipe_validate::metrics::metrics;
//! let measured = [0.0, 1.0, 2.0, 3.0];
//! let model = [0.5, 1.0, 2.0, 2.0];
//! let m = metrics(&measured, &model, 1000.0, 0.0);
//! assert!((m.nrmse - (1.25f64 / 4.0).sqrt() / 3.0).abs() < 1e-15);
//! ```

pub mod aggregate;
pub mod baseline;
pub mod metrics;
pub mod tables;
pub mod trial;

use std::path::{Path, PathBuf};

use emgpipe_io::{
    read_parquet_metadata, sha256_file, write_parquet, IoError, Manifest, OutputLayout, Provenance,
    Rejected, Stage,
};
use emgpipe_model::{KneeModel, ModelOptions, MuscleTendonUnit, ParameterSet};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use trial::{validate_trial, TrialValidation};

/// Which trials are held out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "trials")]
pub enum ValidationSplit {
    /// Trials whose manifest role is `validation` (the odd-numbered Table 1 trials).
    ManifestRole,
    /// Trials with an odd trial number (the Table 1 protocol alternates calibration and validation).
    OddNumbered,
    /// These trial ids.
    Trials(Vec<String>),
}

/// What [`validate_dataset`] scores, and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValidateConfig {
    /// Which trials are held out.
    pub split: ValidationSplit,
    /// Largest lag searched for the lag-optimal correlation. 0.25 s covers the electromechanical
    /// delay of surface EMG (tens of ms) and the group delay a causal envelope would add.
    pub max_lag_s: f64,
}

impl Default for ValidateConfig {
    fn default() -> Self {
        Self {
            split: ValidationSplit::ManifestRole,
            max_lag_s: 0.25,
        }
    }
}

impl ValidateConfig {
    /// Checks the fields once, before any work, naming the field and its range.
    pub fn validate(&self) -> Result<(), String> {
        emgpipe_io::check::non_negative("max_lag_s", self.max_lag_s)?;
        if let ValidationSplit::Trials(ids) = &self.split {
            if ids.is_empty() {
                return Err("split: an empty list of held-out trials".into());
            }
        }
        Ok(())
    }
}

/// Why validation could not run at all (a trial that fails is listed in [`ValidateSummary::rejected`] instead).
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// Reading or writing a table failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// An input table or the configuration is unusable; the message names it.
    #[error("{0}")]
    Input(String),
    /// The polars aggregation over the metrics table failed.
    #[error("aggregating {path}: {source}")]
    Aggregate {
        /// The metrics table.
        path: String,
        /// What polars reported.
        source: polars::error::PolarsError,
    },
}

/// What [`validate_dataset`] did.
#[derive(Debug, Clone)]
pub struct ValidateSummary {
    /// Every validated trial, sorted by subject and trial.
    pub trials: Vec<TrialValidation>,
    /// The per-subject, per-task and cohort aggregates.
    pub summary: Vec<aggregate::SummaryRow>,
    /// Subjects (trial `*`) and trials that could not be validated, with the reason.
    pub rejected: Vec<Rejected>,
    /// The `validate/` folder written.
    pub out_dir: PathBuf,
}

/// The model options the calibration ran with, from its provenance metadata.
pub fn calibration_model_options(parameters_path: &Path) -> Result<ModelOptions, String> {
    let metadata = read_parquet_metadata(parameters_path).map_err(|e| e.to_string())?;
    let config = metadata
        .iter()
        .find(|(k, _)| k == "emgpipe.config")
        .map(|(_, v)| v.clone())
        .ok_or_else(|| format!("{}: no emgpipe.config metadata", parameters_path.display()))?;
    let json: serde_json::Value = serde_json::from_str(&config)
        .map_err(|e| format!("{}: emgpipe.config: {e}", parameters_path.display()))?;
    serde_json::from_value(json["calibrate"]["model"].clone())
        .map_err(|e| format!("{}: calibrate.model: {e}", parameters_path.display()))
}

/// Validates every calibrated subject (the layout's `calibrate/` and `condition/`) on its
/// held-out trials and writes the tables of its `validate/`.
pub fn validate_dataset(
    manifest: &Manifest,
    layout: &OutputLayout,
    nominal: &ParameterSet,
    config: &ValidateConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<ValidateSummary, ValidateError> {
    config.validate().map_err(ValidateError::Input)?;
    let out_dir = layout.stage_dir(Stage::Validate);
    let parameters_path = layout.table_path(Stage::Calibrate, "calibration_parameters");
    let fitted = emgpipe_calibrate::read_fitted_parameters(&parameters_path)
        .map_err(ValidateError::Input)?;
    let options = calibration_model_options(&parameters_path).map_err(ValidateError::Input)?;
    let nominal_model = nominal.model(options);
    // Per subject: the calibrated model (the nominal set's geometry and slack lengths with the
    // fitted parameters) and the linear baseline fitted on the same calibration trials.
    let mut subject_rejects = Vec::new();
    let mut subjects: std::collections::HashMap<String, (KneeModel, baseline::LinearBaseline)> =
        Default::default();
    let mut fitted_sorted: Vec<_> = fitted.iter().collect();
    fitted_sorted.sort_by(|a, b| a.0.cmp(b.0));
    for (subject, fit) in fitted_sorted {
        let reject = |reason: String| Rejected {
            subject_id: subject.clone(),
            trial_id: "*".into(),
            reason,
        };
        if fit.muscles != nominal.muscles() {
            subject_rejects.push(reject(format!(
                "calibrated with units {:?}, but the nominal parameter set {} has {:?}: validate with the set it was calibrated with",
                fit.muscles, nominal.name, nominal.muscles()
            )));
            continue;
        }
        let units = nominal
            .units()
            .into_iter()
            .zip(&fit.parameters)
            .map(|(unit, p)| MuscleTendonUnit {
                parameters: *p,
                ..unit
            })
            .collect();
        let model = KneeModel { units, options };
        let calibration: Result<Vec<_>, String> = fit
            .trials
            .iter()
            .map(|id| {
                let path = layout.trial_table_path(Stage::Condition, "conditioned", subject, id);
                emgpipe_calibrate::read_trial_inputs(&path, id, &fit.muscles, 1.0)
            })
            .collect();
        match calibration.and_then(|trials| baseline::LinearBaseline::fit(&trials, &fit.muscles)) {
            Ok(b) => {
                subjects.insert(subject.clone(), (model, b));
            }
            Err(reason) => subject_rejects.push(reject(format!("baseline: {reason}"))),
        }
    }
    let held_out: Vec<_> = manifest
        .trials
        .iter()
        .filter(|t| match &config.split {
            ValidationSplit::ManifestRole => t.role == "validation",
            ValidationSplit::OddNumbered => t.number.is_some_and(|n| n % 2 == 1),
            ValidationSplit::Trials(ids) => ids.contains(&t.id),
        })
        .filter(|t| subjects.contains_key(&t.subject))
        .collect();
    // A validated trial and its input's provenance entry (path, SHA-256).
    type Outcome = Result<(TrialValidation, (String, String)), Rejected>;
    let outcomes: Vec<Outcome> = held_out
        .par_iter()
        .map(|t| {
            let path = layout.trial_table_path(Stage::Condition, "conditioned", &t.subject, &t.id);
            let result = sha256_file(&path)
                .map_err(|e| e.to_string())
                .and_then(|sha| {
                    let fit = &fitted[&t.subject];
                    let inputs = trial::TrialInputs::read(&path, &fit.muscles, &fit.timing)?;
                    // The nominal model as paper 000 has it: no delay, no activation dynamics.
                    let paper = emgpipe_calibrate::Timing {
                        delay_s: 0.0,
                        settings: emgpipe_calibrate::Hyperparameters {
                            prior_weight: 0.0,
                            dynamics: emgpipe_calibrate::ActivationDynamics::None,
                            c0_slack_fraction: None,
                        },
                    };
                    let nominal_inputs = trial::TrialInputs::read(&path, &fit.muscles, &paper)?;
                    Ok((inputs, nominal_inputs, sha))
                })
                .map(|(inputs, nominal_inputs, sha)| {
                    let (model, baseline) = &subjects[&t.subject];
                    let v = validate_trial(
                        &t.subject,
                        &t.id,
                        t.number,
                        &t.task,
                        inputs,
                        model,
                        &nominal_model,
                        &nominal_inputs,
                        baseline,
                        config.max_lag_s,
                    );
                    let relative = path.strip_prefix(layout.root()).unwrap_or(&path);
                    (v, (relative.display().to_string(), sha))
                });
            progress();
            result.map_err(|reason| Rejected::trial(t, reason))
        })
        .collect();
    let base = Provenance::new(
        "validate",
        serde_json::json!({"validate": config, "nominal_parameter_set": nominal.name, "model": options}),
    )
    .with_input(
        "calibrate/calibration_parameters.parquet",
        sha256_file(&parameters_path)?,
    );
    let mut validated = Vec::new();
    let mut rejected = subject_rejects;
    for o in outcomes {
        match o {
            Ok(pair) => validated.push(pair),
            Err(r) => rejected.push(r),
        }
    }
    validated
        .sort_by(|a, b| (&a.0.subject_id, &a.0.trial_id).cmp(&(&b.0.subject_id, &b.0.trial_id)));
    // A trial's series names its own conditioned input; the metrics table names all of them.
    validated.par_iter().try_for_each(|(v, (path, sha))| {
        write_parquet(
            &layout.trial_table_path(Stage::Validate, "series", &v.subject_id, &v.trial_id),
            &[tables::series_table(v)?],
            &base.clone().with_input(path.clone(), sha.clone()),
        )
    })?;
    let mut provenance = base;
    let mut trials = Vec::with_capacity(validated.len());
    for (v, (path, sha)) in validated {
        provenance = provenance.with_input(path, sha);
        trials.push(v);
    }
    let metrics_path = layout.table_path(Stage::Validate, "validation_metrics");
    write_parquet(
        &metrics_path,
        &[tables::metrics_table(&trials)?],
        &provenance,
    )?;
    let summary =
        aggregate::summarize(&metrics_path).map_err(|source| ValidateError::Aggregate {
            path: metrics_path.display().to_string(),
            source,
        })?;
    let provenance = Provenance::new("validate", serde_json::json!({"validate": config}))
        .with_input(
            "validate/validation_metrics.parquet",
            sha256_file(&metrics_path)?,
        );
    let table = tables::summary_table(&summary)?;
    layout.write_table(Stage::Validate, "validation_summary", &table, &provenance)?;
    Ok(ValidateSummary {
        trials,
        summary,
        rejected,
        out_dir,
    })
}
