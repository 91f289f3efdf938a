//! The validate stage's tables (schemas in `schemas/validation_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{IoError, TableBuilder};
use emgpipe_model::Muscle;

use crate::aggregate::SummaryRow;
use crate::trial::TrialValidation;

fn optional(values: &[f64]) -> Vec<Option<f64>> {
    values.iter().map(|v| v.is_finite().then_some(*v)).collect()
}

/// The `validation_series` table of one trial (`schemas/validation_series.json`).
pub fn series_table(v: &TrialValidation) -> Result<RecordBatch, IoError> {
    let n = v.inputs.time_s().len();
    let mut b = TableBuilder::new("validation_series")
        .utf8_repeat("subject_id", &v.subject_id, n)
        .utf8_repeat("trial_id", &v.trial_id, n)
        .f64("time_s", v.inputs.time_s().to_vec())
        .f64("knee_angle_rad", v.inputs.raw.knee_angle_rad.clone())
        .opt_f64(
            "measured_torque_nm",
            optional(v.inputs.measured_torque_nm()),
        )
        .opt_f64("model_torque_nm", optional(&v.model_torque_nm))
        .opt_f64(
            "nominal_model_torque_nm",
            optional(&v.nominal_model_torque_nm),
        )
        .opt_f64(
            "stiffness_trend_index_nm",
            optional(&v.stiffness_trend_index_nm),
        )
        .opt_f64("baseline_torque_nm", optional(&v.baseline_torque_nm));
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
    TableBuilder::new("validation_metrics")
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
        )
        .f64("rmse_nm", m(|t| t.metrics.rmse_nm))
        .f64("range_nm", m(|t| t.metrics.range_nm))
        .f64("nrmse", m(|t| t.metrics.nrmse))
        .f64("nrmse_as_printed", m(|t| t.metrics.nrmse_as_printed))
        .f64("r_squared", m(|t| t.metrics.r_squared))
        .f64("peak_abs_error_nm", m(|t| t.metrics.peak_abs_error_nm))
        .f64("correlation", m(|t| t.metrics.correlation))
        .f64("best_lag_s", m(|t| t.metrics.best_lag_s))
        .f64(
            "best_lag_correlation",
            m(|t| t.metrics.best_lag_correlation),
        )
        .f64("nominal_rmse_nm", m(|t| t.nominal_metrics.rmse_nm))
        .f64("nominal_nrmse", m(|t| t.nominal_metrics.nrmse))
        .f64("baseline_rmse_nm", m(|t| t.baseline_metrics.rmse_nm))
        .f64("baseline_nrmse", m(|t| t.baseline_metrics.nrmse))
        .f64("baseline_delay_s", m(|t| t.baseline_delay_s))
        .finish()
}

/// The `validation_summary` table: the aggregates.
pub fn summary_table(rows: &[SummaryRow]) -> Result<RecordBatch, IoError> {
    TableBuilder::new("validation_summary")
        .utf8("level", rows.iter().map(|r| r.level))
        .opt_utf8("subject_id", rows.iter().map(|r| r.subject_id.as_deref()))
        .opt_utf8("task", rows.iter().map(|r| r.task.as_deref()))
        .i64("trials", rows.iter().map(|r| r.trials).collect())
        .f64("nrmse_mean", rows.iter().map(|r| r.nrmse_mean).collect())
        .opt_f64("nrmse_sd", rows.iter().map(|r| r.nrmse_sd).collect())
        .f64(
            "nrmse_median",
            rows.iter().map(|r| r.nrmse_median).collect(),
        )
        .f64("nrmse_min", rows.iter().map(|r| r.nrmse_min).collect())
        .f64("nrmse_max", rows.iter().map(|r| r.nrmse_max).collect())
        .f64(
            "rmse_mean_nm",
            rows.iter().map(|r| r.rmse_mean_nm).collect(),
        )
        .f64(
            "r_squared_mean",
            rows.iter().map(|r| r.r_squared_mean).collect(),
        )
        .f64(
            "nominal_nrmse_mean",
            rows.iter().map(|r| r.nominal_nrmse_mean).collect(),
        )
        .f64(
            "baseline_nrmse_mean",
            rows.iter().map(|r| r.baseline_nrmse_mean).collect(),
        )
        .finish()
}
