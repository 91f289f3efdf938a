//! Ground-truth tables of a synthetic cohort (schemas `ground_truth_*`).

use arrow_array::RecordBatch;
use emgpipe_io::{IoError, TableBuilder};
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
    let col = |f: fn(&SyntheticSubject) -> f64| subjects.iter().map(f).collect::<Vec<_>>();
    TableBuilder::new("ground_truth_subjects")
        .utf8("subject_id", subjects.iter().map(|s| s.id.as_str()))
        .f64("body_mass_kg", col(|s| s.body_mass_kg))
        .f64("shank_mass_kg", col(|s| s.shank_mass_kg))
        .f64(
            "exo_lower_segment_mass_kg",
            col(|s| s.exo_lower_segment_mass_kg),
        )
        .f64("com_distance_m", col(|s| s.com_distance_m))
        .f64("inertia_kg_m2", col(|s| s.inertia_kg_m2))
        .f64("damping_nm_s_per_rad", col(|s| s.damping_nm_s_per_rad))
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
    let mut builder = TableBuilder::new("ground_truth_signals")
        .utf8_repeat("subject_id", subject_id, n)
        .utf8_repeat("trial_id", trial_id, n)
        .i64("sample_index", (0..n as i64).collect())
        .f64("time_s", (0..n).map(|k| k as f64 / s.rate_hz).collect())
        .f64("knee_angle_rad", s.knee_angle_rad.clone())
        .f64("knee_velocity_rad_per_s", s.knee_velocity_rad_per_s.clone())
        .f64(
            "knee_acceleration_rad_per_s2",
            s.knee_acceleration_rad_per_s2.clone(),
        )
        .f64("exo_equilibrium_rad", s.exo_equilibrium_rad.clone())
        .f64(
            "exo_stiffness_nm_per_rad",
            s.exo_stiffness_nm_per_rad.clone(),
        )
        .f64("exo_torque_nm", s.exo_torque_nm.clone())
        .f64("gravity_torque_nm", s.gravity_torque_nm.clone())
        .f64(
            "quasi_static_torque_nm",
            (0..n).map(|k| s.quasi_static_torque_nm(k)).collect(),
        )
        .f64("human_torque_nm", s.human_torque_nm.clone())
        .f64("model_torque_nm", s.model_torque_nm.clone())
        .f64(
            "stiffness_trend_index_nm",
            s.stiffness_trend_index_nm.clone(),
        );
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
