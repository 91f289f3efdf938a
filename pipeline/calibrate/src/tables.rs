//! The calibrate stage's tables (schemas in `schemas/calibration_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{field_columns, IoError, TableBuilder};
use emgpipe_model::{PARAMETER_NAMES, PARAMETER_SYMBOLS};

use crate::fit::SubjectCalibration;
use crate::search::{dynamics_label, Hyperparameters};

/// The `calibration_parameters` table: one row per subject, unit and parameter.
pub fn parameters_table(fits: &[SubjectCalibration]) -> Result<RecordBatch, IoError> {
    let rows: Vec<_> = fits
        .iter()
        .flat_map(|f| f.parameters.iter().map(move |p| (f.subject_id.as_str(), p)))
        .collect();
    let b = TableBuilder::new("calibration_parameters")
        .utf8("subject_id", rows.iter().map(|r| r.0))
        .utf8("muscle", rows.iter().map(|r| r.1.muscle.name()))
        .utf8("parameter", rows.iter().map(|r| PARAMETER_NAMES[r.1.index]))
        .utf8("symbol", rows.iter().map(|r| PARAMETER_SYMBOLS[r.1.index]));
    field_columns!(b, rows, |r| r.1;
        f64: nominal, lower, upper, fitted;
        bool: free, at_bound;
        opt_f64: standard_error;
        bool: identifiable)
    .opt_utf8("note", rows.iter().map(|r| r.1.note.as_deref()))
    .finish()
}

/// The `calibration_correlations` table: one row per pair of free parameters.
pub fn correlations_table(fits: &[SubjectCalibration]) -> Result<RecordBatch, IoError> {
    let rows: Vec<_> = fits
        .iter()
        .flat_map(|f| {
            f.correlations
                .iter()
                .map(move |c| (f.subject_id.as_str(), c))
        })
        .collect();
    TableBuilder::new("calibration_correlations")
        .utf8("subject_id", rows.iter().map(|r| r.0))
        .utf8("parameter_a", rows.iter().map(|r| r.1 .0.as_str()))
        .utf8("parameter_b", rows.iter().map(|r| r.1 .1.as_str()))
        .f64("correlation", rows.iter().map(|r| r.1 .2).collect())
        .finish()
}

/// The `calibration_trace` table: cost and step per iteration of every start.
pub fn trace_table(fits: &[SubjectCalibration]) -> Result<RecordBatch, IoError> {
    let rows: Vec<_> = fits
        .iter()
        .flat_map(|f| {
            f.starts.iter().flat_map(move |s| {
                s.trace
                    .iter()
                    .map(move |t| (f.subject_id.as_str(), s.start, t))
            })
        })
        .collect();
    let b = TableBuilder::new("calibration_trace")
        .utf8("subject_id", rows.iter().map(|r| r.0))
        .i64("start", rows.iter().map(|r| r.1 as i64).collect())
        .i64(
            "iteration",
            rows.iter().map(|r| r.2.iteration as i64).collect(),
        );
    field_columns!(b, rows, |r| r.2; f64: cost, step_norm, radius, gradient_norm)
        .i64(
            "evaluations",
            rows.iter().map(|r| r.2.evaluations as i64).collect(),
        )
        .finish()
}

/// The `calibration_summary` table: one row per subject and start; `preset` is recorded.
pub fn summary_table(fits: &[SubjectCalibration], preset: &str) -> Result<RecordBatch, IoError> {
    let rows: Vec<_> = fits
        .iter()
        .flat_map(|f| f.starts.iter().map(move |s| (f, s)))
        .collect();
    let b = TableBuilder::new("calibration_summary")
        .utf8(
            "subject_id",
            rows.iter().map(|(f, _)| f.subject_id.as_str()),
        )
        .i64("start", rows.iter().map(|(_, s)| s.start as i64).collect())
        .bool(
            "selected",
            rows.iter().map(|(f, s)| s.start == f.selected).collect(),
        )
        .utf8("trials", rows.iter().map(|(f, _)| f.trials.join(",")))
        .i64(
            "samples",
            rows.iter().map(|(f, _)| f.samples as i64).collect(),
        )
        .i64(
            "free_parameters",
            rows.iter()
                .map(|(_, s)| s.normalized.len() as i64)
                .collect(),
        );
    field_columns!(b, rows, |r| r.1; f64: initial_cost, final_cost, rmse_nm)
        .i64(
            "iterations",
            rows.iter().map(|(_, s)| s.iterations as i64).collect(),
        )
        .i64(
            "cost_evaluations",
            rows.iter()
                .map(|(_, s)| s.cost_evaluations as i64)
                .collect(),
        )
        .i64(
            "jacobian_evaluations",
            rows.iter()
                .map(|(_, s)| s.jacobian_evaluations as i64)
                .collect(),
        )
        .utf8(
            "termination",
            rows.iter().map(|(_, s)| s.termination.as_str()),
        )
        .f64(
            "residual_lag1_autocorrelation",
            rows.iter()
                .map(|(f, _)| f.uncertainty.lag1_autocorrelation)
                .collect(),
        )
        .f64(
            "standard_error_inflation",
            rows.iter()
                .map(|(f, _)| f.uncertainty.serial_inflation)
                .collect(),
        )
        .i64(
            "jtj_rank",
            rows.iter()
                .map(|(f, _)| f.uncertainty.rank as i64)
                .collect(),
        )
        .f64(
            "jtj_condition_number",
            rows.iter()
                .map(|(f, _)| f.uncertainty.condition_number)
                .collect(),
        )
        .utf8("preset", rows.iter().map(|_| preset))
        .utf8(
            "muscles",
            rows.iter().map(|(f, _)| {
                f.muscles
                    .iter()
                    .map(|m| m.name())
                    .collect::<Vec<_>>()
                    .join(",")
            }),
        )
        .f64(
            "delay_s",
            rows.iter().map(|(f, _)| f.timing.delay_s).collect(),
        )
        .utf8(
            "activation_dynamics",
            rows.iter()
                .map(|(f, _)| dynamics_label(&f.timing.settings.dynamics)),
        )
        .utf8(
            "activation_dynamics_json",
            rows.iter().map(|(f, _)| {
                serde_json::to_string(&f.timing.settings.dynamics).expect("serializable")
            }),
        )
        .f64(
            "prior_weight",
            rows.iter()
                .map(|(f, _)| f.timing.settings.prior_weight)
                .collect(),
        )
        .opt_f64(
            "c0_slack_fraction",
            rows.iter()
                .map(|(f, _)| f.timing.settings.c0_slack_fraction)
                .collect(),
        )
        .opt_f64(
            "prior_cost",
            rows.iter()
                .map(|(f, s)| (s.start == f.selected).then_some(f.prior_cost))
                .collect(),
        )
        .finish()
}

/// `calibration_selection`: the cross-validation scores and the final delay profile.
pub fn selection_table(fits: &[SubjectCalibration]) -> Result<RecordBatch, IoError> {
    // Named as the table's columns, but for the settings (three columns).
    struct Row<'a> {
        subject_id: &'a str,
        stage: &'static str,
        settings: Hyperparameters,
        fold: Option<i64>,
        delay_s: f64,
        held_out_nrmse: Option<f64>,
        mean_squared_residual: Option<f64>,
        chosen: bool,
    }
    let mut rows = Vec::new();
    for f in fits {
        let t = &f.timing;
        for s in &f.cross_validation {
            rows.push(Row {
                subject_id: &f.subject_id,
                stage: "cross_validation",
                settings: s.settings,
                fold: Some(s.fold as i64),
                delay_s: s.delay_s,
                held_out_nrmse: Some(s.held_out_nrmse),
                mean_squared_residual: None,
                chosen: s.settings == t.settings,
            });
        }
        for p in &f.delay_profile {
            rows.push(Row {
                subject_id: &f.subject_id,
                stage: "delay_search",
                settings: t.settings,
                fold: None,
                delay_s: p.delay_s,
                held_out_nrmse: None,
                mean_squared_residual: Some(p.mean_squared_residual),
                chosen: p.delay_s == t.delay_s,
            });
        }
    }
    let labels: Vec<String> = rows
        .iter()
        .map(|r| dynamics_label(&r.settings.dynamics))
        .collect();
    let b = TableBuilder::new("calibration_selection")
        .utf8("subject_id", rows.iter().map(|r| r.subject_id))
        .utf8("stage", rows.iter().map(|r| r.stage))
        .f64(
            "prior_weight",
            rows.iter().map(|r| r.settings.prior_weight).collect(),
        )
        .utf8("activation_dynamics", labels.iter().map(String::as_str))
        .opt_f64(
            "c0_slack_fraction",
            rows.iter().map(|r| r.settings.c0_slack_fraction).collect(),
        );
    field_columns!(b, rows, |r| r;
        opt_i64: fold;
        f64: delay_s;
        opt_f64: held_out_nrmse, mean_squared_residual;
        bool: chosen)
    .finish()
}
