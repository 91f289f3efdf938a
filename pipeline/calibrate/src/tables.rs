//! The calibrate stage's tables (schemas in `schemas/calibration_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{IoError, TableBuilder};
use emgpipe_model::{PARAMETER_NAMES, PARAMETER_SYMBOLS};

use crate::fit::SubjectCalibration;
use crate::search::dynamics_label;

/// The `calibration_parameters` table: one row per subject, unit and parameter.
pub fn parameters_table(fits: &[SubjectCalibration]) -> Result<RecordBatch, IoError> {
    let rows: Vec<_> = fits
        .iter()
        .flat_map(|f| f.parameters.iter().map(move |p| (f.subject_id.as_str(), p)))
        .collect();
    TableBuilder::new("calibration_parameters")
        .utf8("subject_id", rows.iter().map(|r| r.0))
        .utf8("muscle", rows.iter().map(|r| r.1.muscle.name()))
        .utf8("parameter", rows.iter().map(|r| PARAMETER_NAMES[r.1.index]))
        .utf8("symbol", rows.iter().map(|r| PARAMETER_SYMBOLS[r.1.index]))
        .f64("nominal", rows.iter().map(|r| r.1.nominal).collect())
        .f64("lower", rows.iter().map(|r| r.1.lower).collect())
        .f64("upper", rows.iter().map(|r| r.1.upper).collect())
        .f64("fitted", rows.iter().map(|r| r.1.fitted).collect())
        .bool("free", rows.iter().map(|r| r.1.free).collect())
        .bool("at_bound", rows.iter().map(|r| r.1.at_bound).collect())
        .opt_f64(
            "standard_error",
            rows.iter().map(|r| r.1.standard_error).collect(),
        )
        .bool(
            "identifiable",
            rows.iter().map(|r| r.1.identifiable).collect(),
        )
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
    TableBuilder::new("calibration_trace")
        .utf8("subject_id", rows.iter().map(|r| r.0))
        .i64("start", rows.iter().map(|r| r.1 as i64).collect())
        .i64(
            "iteration",
            rows.iter().map(|r| r.2.iteration as i64).collect(),
        )
        .f64("cost", rows.iter().map(|r| r.2.cost).collect())
        .f64("step_norm", rows.iter().map(|r| r.2.step_norm).collect())
        .f64("radius", rows.iter().map(|r| r.2.radius).collect())
        .f64(
            "gradient_norm",
            rows.iter().map(|r| r.2.gradient_norm).collect(),
        )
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
    TableBuilder::new("calibration_summary")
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
        )
        .f64(
            "initial_cost",
            rows.iter().map(|(_, s)| s.initial_cost).collect(),
        )
        .f64(
            "final_cost",
            rows.iter().map(|(_, s)| s.final_cost).collect(),
        )
        .f64("rmse_nm", rows.iter().map(|(_, s)| s.rmse_nm).collect())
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
            rows.iter().map(|(f, _)| dynamics_label(&f.timing.dynamics)),
        )
        .utf8(
            "activation_dynamics_json",
            rows.iter()
                .map(|(f, _)| serde_json::to_string(&f.timing.dynamics).expect("serializable")),
        )
        .f64(
            "prior_weight",
            rows.iter().map(|(f, _)| f.timing.prior_weight).collect(),
        )
        .opt_f64(
            "c0_slack_fraction",
            rows.iter()
                .map(|(f, _)| f.timing.c0_slack_fraction)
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
    struct Row<'a> {
        subject: &'a str,
        stage: &'static str,
        weight: f64,
        dynamics: String,
        c0_box: Option<f64>,
        fold: Option<i64>,
        delay: f64,
        nrmse: Option<f64>,
        mse: Option<f64>,
        chosen: bool,
    }
    let mut rows = Vec::new();
    for f in fits {
        let t = &f.timing;
        for s in &f.cross_validation {
            rows.push(Row {
                subject: &f.subject_id,
                stage: "cross_validation",
                weight: s.prior_weight,
                dynamics: dynamics_label(&s.dynamics),
                c0_box: s.c0_slack_fraction,
                fold: Some(s.fold as i64),
                delay: s.delay_s,
                nrmse: Some(s.held_out_nrmse),
                mse: None,
                chosen: s.prior_weight == t.prior_weight
                    && s.dynamics == t.dynamics
                    && s.c0_slack_fraction == t.c0_slack_fraction,
            });
        }
        for p in &f.delay_profile {
            rows.push(Row {
                subject: &f.subject_id,
                stage: "delay_search",
                weight: t.prior_weight,
                dynamics: dynamics_label(&t.dynamics),
                c0_box: t.c0_slack_fraction,
                fold: None,
                delay: p.delay_s,
                nrmse: None,
                mse: Some(p.mean_squared_residual),
                chosen: p.delay_s == t.delay_s,
            });
        }
    }
    TableBuilder::new("calibration_selection")
        .utf8("subject_id", rows.iter().map(|r| r.subject))
        .utf8("stage", rows.iter().map(|r| r.stage))
        .f64("prior_weight", rows.iter().map(|r| r.weight).collect())
        .utf8(
            "activation_dynamics",
            rows.iter().map(|r| r.dynamics.as_str()),
        )
        .opt_f64("c0_slack_fraction", rows.iter().map(|r| r.c0_box).collect())
        .opt_i64("fold", rows.iter().map(|r| r.fold).collect())
        .f64("delay_s", rows.iter().map(|r| r.delay).collect())
        .opt_f64("held_out_nrmse", rows.iter().map(|r| r.nrmse).collect())
        .opt_f64(
            "mean_squared_residual",
            rows.iter().map(|r| r.mse).collect(),
        )
        .bool("chosen", rows.iter().map(|r| r.chosen).collect())
        .finish()
}
