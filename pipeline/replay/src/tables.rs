//! The replay stage's tables (schemas in `schemas/replay_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{field_columns, series_columns, IoError, TableBuilder};

use crate::study::Run;

fn optional(values: &Option<Vec<f64>>, n: usize) -> Vec<Option<f64>> {
    match values {
        Some(v) => v.iter().map(|x| x.is_finite().then_some(*x)).collect(),
        None => vec![None; n],
    }
}

/// The `replay_series` table of one run (`schemas/replay_series.json`).
pub fn series_table(run: &Run) -> Result<RecordBatch, IoError> {
    let s = &run.series;
    let n = s.time_s.len();
    let b = TableBuilder::new("replay_series").utf8_repeat("run_id", &run.run_id, n);
    let b = series_columns!(b, s;
        f64: time_s, knee_angle_rad, knee_velocity_rad_per_s, human_torque_nm, exo_torque_nm);
    series_columns!(b, s, |v| optional(v, n);
        opt_f64: human_torque_estimate_nm, stiffness_trend_index, unassisted_human_torque_nm,
            exo_angle_rad, position_reference_rad, stiffness_reference_nm_per_rad,
            torque_reference_nm, motor_torque_nm, spring_deflection_rad, actuator_stroke_m,
            motor_position_m, spring_deflection_m)
    .finish()
}

/// The `replay_summary` table: one row per run.
pub fn summary_table(runs: &[Run]) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("replay_summary")
        .utf8("run_id", runs.iter().map(|r| r.run_id.as_str()))
        .utf8("study", runs.iter().map(|r| r.study.name()))
        .utf8("input", runs.iter().map(|r| r.input.as_str()))
        .opt_utf8("subject_id", runs.iter().map(|r| r.subject_id.as_deref()))
        .opt_utf8("trial_id", runs.iter().map(|r| r.trial_id.as_deref()))
        .utf8("plant", runs.iter().map(|r| r.plant.as_str()))
        .utf8("controller", runs.iter().map(|r| r.controller.name()));
    let b = field_columns!(b, runs, |r| r.parameters;
        opt_f64: max_stiffness_nm_per_rad, sensitivity, series_stiffness, alpha, beta_s);
    field_columns!(b, runs, |r| r.summary;
        f64: duration_s, peak_human_torque_nm, rms_human_torque_nm, peak_exo_torque_nm,
            rms_exo_torque_nm, exo_impulse_share, exo_to_human_peak_ratio,
            rms_exo_torque_rate_nm_per_s, rms_jerk_rad_per_s3;
        opt_f64: human_rms_reduction, human_peak_reduction, human_reversal_share)
    .finish()
}
