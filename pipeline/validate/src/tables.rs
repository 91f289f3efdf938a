//! The validate stage's tables (schemas in `schemas/validation_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{field_columns, series_columns, IoError, TableBuilder};
use emgpipe_model::Muscle;

use crate::aggregate::SummaryRow;
use crate::trial::TrialValidation;

fn optional(values: &[f64]) -> Vec<Option<f64>> {
    values.iter().map(|v| v.is_finite().then_some(*v)).collect()
}

/// The `validation_series` table of one trial (`schemas/validation_series.json`).
pub fn series_table(v: &TrialValidation) -> Result<RecordBatch, IoError> {
    let n = v.inputs.time_s().len();
    let b = TableBuilder::new("validation_series")
        .utf8_repeat("subject_id", &v.subject_id, n)
        .utf8_repeat("trial_id", &v.trial_id, n)
        .f64("time_s", v.inputs.time_s().to_vec())
        .f64("knee_angle_rad", v.inputs.raw.knee_angle_rad.clone())
        .opt_f64(
            "measured_torque_nm",
            optional(v.inputs.measured_torque_nm()),
        );
    let mut b = series_columns!(b, v, optional;
        opt_f64: model_torque_nm, nominal_model_torque_nm, stiffness_trend_index_nm,
            baseline_torque_nm);
    for m in Muscle::KNOWN {
        let column = match v.inputs.envelope(m) {
            Some(e) => optional(e),
            None => vec![None; n],
        };
        b = b.opt_f64(&format!("emg_{}", m.name()), column);
    }
    b.finish()
}

/// The `validation_metrics` table: one row per validated trial.
pub fn metrics_table(trials: &[TrialValidation]) -> Result<RecordBatch, IoError> {
    let m = |f: fn(&TrialValidation) -> f64| trials.iter().map(f).collect::<Vec<f64>>();
    let b = TableBuilder::new("validation_metrics")
        .utf8("subject_id", trials.iter().map(|t| t.subject_id.as_str()))
        .utf8("trial_id", trials.iter().map(|t| t.trial_id.as_str()))
        .opt_i32(
            "trial_number",
            trials.iter().map(|t| t.trial_number).collect(),
        )
        .utf8("task", trials.iter().map(|t| t.task.as_str()))
        .i64(
            "samples",
            trials.iter().map(|t| t.metrics.samples as i64).collect(),
        );
    field_columns!(b, trials, |t| t.metrics;
        f64: rmse_nm, range_nm, nrmse, nrmse_as_printed, r_squared, peak_abs_error_nm,
            correlation, best_lag_s, best_lag_correlation)
    .f64("nominal_rmse_nm", m(|t| t.nominal_metrics.rmse_nm))
    .f64("nominal_nrmse", m(|t| t.nominal_metrics.nrmse))
    .f64("baseline_rmse_nm", m(|t| t.baseline_metrics.rmse_nm))
    .f64("baseline_nrmse", m(|t| t.baseline_metrics.nrmse))
    .f64("baseline_delay_s", m(|t| t.baseline_delay_s))
    .finish()
}

/// The `validation_summary` table: the aggregates.
pub fn summary_table(rows: &[SummaryRow]) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("validation_summary")
        .utf8("level", rows.iter().map(|r| r.level))
        .opt_utf8("subject_id", rows.iter().map(|r| r.subject_id.as_deref()))
        .opt_utf8("task", rows.iter().map(|r| r.task.as_deref()));
    field_columns!(b, rows, |r| r;
        i64: trials;
        f64: nrmse_mean;
        opt_f64: nrmse_sd;
        f64: nrmse_median, nrmse_min, nrmse_max, rmse_mean_nm, r_squared_mean,
            nominal_nrmse_mean, baseline_nrmse_mean, correlation_mean)
    .utf8("verdict", rows.iter().map(|r| r.verdict.name()))
    .finish()
}
