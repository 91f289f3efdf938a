//! Ground-truth tables of a synthetic cohort (schemas `ground_truth_*`).

use arrow_array::RecordBatch;
use emgpipe_io::{field_columns, series_columns, IoError, TableBuilder};
use emgpipe_model::{Muscle, ParameterSet, PARAMETER_NAMES, PARAMETER_SYMBOLS};

use crate::subject::SyntheticSubject;
use crate::trial::TrialSignals;

/// The `ground_truth_parameters` table: every subject's true parameters.
pub fn parameters_table(
    subjects: &[SyntheticSubject],
    nominal: &ParameterSet,
) -> Result<RecordBatch, IoError> {
    let nominal_parameters = crate::subject::paper_six(nominal).0;
    let (mut subject, mut muscle, mut parameter, mut symbol) = (vec![], vec![], vec![], vec![]);
    let (mut nominal_values, mut true_values, mut deviation) = (vec![], vec![], vec![]);
    for s in subjects {
        for m in Muscle::PAPER {
            let nominal_array = nominal_parameters[m.index()].to_array();
            let true_array = s.true_parameters[m.index()].to_array();
            for k in 0..7 {
                subject.push(s.id.clone());
                muscle.push(m.name());
                parameter.push(PARAMETER_NAMES[k]);
                symbol.push(PARAMETER_SYMBOLS[k]);
                nominal_values.push(nominal_array[k]);
                true_values.push(true_array[k]);
                deviation.push(
                    (nominal_array[k] != 0.0).then(|| true_array[k] / nominal_array[k] - 1.0),
                );
            }
        }
    }
    TableBuilder::new("ground_truth_parameters")
        .utf8("subject_id", subject)
        .utf8("muscle", muscle)
        .utf8("parameter", parameter)
        .utf8("symbol", symbol)
        .f64("nominal", nominal_values)
        .f64("true_value", true_values)
        .opt_f64("relative_deviation", deviation)
        .finish()
}

/// The `ground_truth_subjects` table: every subject's anthropometrics.
pub fn subjects_table(
    subjects: &[SyntheticSubject],
    series_stiffness_nm_per_rad: f64,
) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("ground_truth_subjects")
        .utf8("subject_id", subjects.iter().map(|s| s.id.as_str()));
    field_columns!(b, subjects, |s| s;
        f64: body_mass_kg, shank_mass_kg, exo_lower_segment_mass_kg, com_distance_m,
            inertia_kg_m2, damping_nm_s_per_rad)
    .f64(
        "series_stiffness_nm_per_rad",
        vec![series_stiffness_nm_per_rad; subjects.len()],
    )
    .finish()
}

/// The `ground_truth_signals` table of one trial: its noise-free signals.
pub fn signals_table(
    subject_id: &str,
    trial_id: &str,
    s: &TrialSignals,
) -> Result<RecordBatch, IoError> {
    let n = s.len();
    let builder = TableBuilder::new("ground_truth_signals")
        .utf8_repeat("subject_id", subject_id, n)
        .utf8_repeat("trial_id", trial_id, n)
        .i64("sample_index", (0..n as i64).collect())
        .f64("time_s", (0..n).map(|k| k as f64 / s.rate_hz).collect());
    let builder = series_columns!(builder, s;
        f64: knee_angle_rad, knee_velocity_rad_per_s, knee_acceleration_rad_per_s2,
            exo_equilibrium_rad, exo_stiffness_nm_per_rad, exo_torque_nm, gravity_torque_nm)
    .f64(
        "quasi_static_torque_nm",
        (0..n).map(|k| s.quasi_static_torque_nm(k)).collect(),
    );
    let mut builder = series_columns!(builder, s;
        f64: human_torque_nm, model_torque_nm, stiffness_trend_index_nm);
    for m in Muscle::PAPER {
        builder = builder.f64(
            &format!("excitation_{}", m.name()),
            s.excitation.iter().map(|u| u[m.index()]).collect(),
        );
    }
    for m in Muscle::PAPER {
        builder = builder.f64(
            &format!("activation_{}", m.name()),
            s.activation.iter().map(|a| a[m.index()]).collect(),
        );
    }
    builder.finish()
}
