//! The replay stage's tables (schemas in `schemas/replay_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{IoError, TableBuilder};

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
    TableBuilder::new("replay_series")
        .utf8_repeat("run_id", &run.run_id, n)
        .f64("time_s", s.time_s.clone())
        .f64("knee_angle_rad", s.knee_angle_rad.clone())
        .f64("knee_velocity_rad_per_s", s.knee_velocity_rad_per_s.clone())
        .f64("human_torque_nm", s.human_torque_nm.clone())
        .f64("exo_torque_nm", s.exo_torque_nm.clone())
        .opt_f64(
            "human_torque_estimate_nm",
            optional(&s.human_torque_estimate_nm, n),
        )
        .opt_f64(
            "stiffness_trend_index",
            optional(&s.stiffness_trend_index, n),
        )
        .opt_f64(
            "unassisted_human_torque_nm",
            optional(&s.unassisted_human_torque_nm, n),
        )
        .opt_f64("exo_angle_rad", optional(&s.exo_angle_rad, n))
        .opt_f64(
            "position_reference_rad",
            optional(&s.position_reference_rad, n),
        )
        .opt_f64(
            "stiffness_reference_nm_per_rad",
            optional(&s.stiffness_reference_nm_per_rad, n),
        )
        .opt_f64("torque_reference_nm", optional(&s.torque_reference_nm, n))
        .opt_f64("motor_torque_nm", optional(&s.motor_torque_nm, n))
        .opt_f64(
            "spring_deflection_rad",
            optional(&s.spring_deflection_rad, n),
        )
        .opt_f64("actuator_stroke_m", optional(&s.actuator_stroke_m, n))
        .opt_f64("motor_position_m", optional(&s.motor_position_m, n))
        .opt_f64("spring_deflection_m", optional(&s.spring_deflection_m, n))
        .finish()
}

/// The `replay_summary` table: one row per run.
pub fn summary_table(runs: &[Run]) -> Result<RecordBatch, IoError> {
    let m = |f: fn(&Run) -> f64| runs.iter().map(f).collect::<Vec<f64>>();
    let o = |f: fn(&Run) -> Option<f64>| runs.iter().map(f).collect::<Vec<Option<f64>>>();
    TableBuilder::new("replay_summary")
        .utf8("run_id", runs.iter().map(|r| r.run_id.as_str()))
        .utf8("study", runs.iter().map(|r| r.study.name()))
        .utf8("input", runs.iter().map(|r| r.input.as_str()))
        .opt_utf8("subject_id", runs.iter().map(|r| r.subject_id.as_deref()))
        .opt_utf8("trial_id", runs.iter().map(|r| r.trial_id.as_deref()))
        .utf8("plant", runs.iter().map(|r| r.plant.as_str()))
        .utf8("controller", runs.iter().map(|r| r.controller.name()))
        .opt_f64(
            "max_stiffness_nm_per_rad",
            o(|r| r.parameters.max_stiffness_nm_per_rad),
        )
        .opt_f64("sensitivity", o(|r| r.parameters.sensitivity))
        .opt_f64("series_stiffness", o(|r| r.parameters.series_stiffness))
        .opt_f64("alpha", o(|r| r.parameters.alpha))
        .opt_f64("beta_s", o(|r| r.parameters.beta_s))
        .f64("duration_s", m(|r| r.summary.duration_s))
        .f64(
            "peak_human_torque_nm",
            m(|r| r.summary.peak_human_torque_nm),
        )
        .f64("rms_human_torque_nm", m(|r| r.summary.rms_human_torque_nm))
        .f64("peak_exo_torque_nm", m(|r| r.summary.peak_exo_torque_nm))
        .f64("rms_exo_torque_nm", m(|r| r.summary.rms_exo_torque_nm))
        .f64("exo_impulse_share", m(|r| r.summary.exo_impulse_share))
        .f64(
            "exo_to_human_peak_ratio",
            m(|r| r.summary.exo_to_human_peak_ratio),
        )
        .f64(
            "rms_exo_torque_rate_nm_per_s",
            m(|r| r.summary.rms_exo_torque_rate_nm_per_s),
        )
        .f64("rms_jerk_rad_per_s3", m(|r| r.summary.rms_jerk_rad_per_s3))
        .opt_f64("human_rms_reduction", o(|r| r.summary.human_rms_reduction))
        .opt_f64(
            "human_peak_reduction",
            o(|r| r.summary.human_peak_reduction),
        )
        .opt_f64(
            "human_reversal_share",
            o(|r| r.summary.human_reversal_share),
        )
        .finish()
}
