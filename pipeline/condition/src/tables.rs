//! The condition stage's tables (`conditioned`, `normalization`).

use arrow_array::RecordBatch;
use emgpipe_io::{series_columns, IoError, TableBuilder};
use emgpipe_model::{MeasuredGeometry, Muscle};

use crate::normalize::Divisor;
use crate::trial::ConditionedTrial;

/// The `conditioned` table of one trial, its envelopes divided by `divisors` (`schemas/conditioned.json`).
pub fn conditioned_table(
    t: &ConditionedTrial,
    divisors: &[Divisor],
) -> Result<RecordBatch, IoError> {
    let n = t.clock.len();
    let optional = |v: &Option<Vec<f64>>| match v {
        Some(v) => v.iter().map(|x| Some(*x)).collect(),
        None => vec![None; n],
    };
    // One of a measured geometry's three series.
    type Series = fn(&MeasuredGeometry) -> &[f64];
    let geometry = |m: Muscle, series: Series| match &t.measured_geometry[m.index()] {
        Some(g) => series(g).iter().map(|x| Some(*x)).collect(),
        None => vec![None; n],
    };
    let b = TableBuilder::new("conditioned")
        .utf8_repeat("subject_id", &t.subject_id, n)
        .utf8_repeat("trial_id", &t.trial_id, n);
    let b = series_columns!(b, t.clock;
        i64: sample_index;
        f64: time_s);
    let b = series_columns!(b, t;
        bool: interpolated, in_window;
        f64: knee_angle_rad, knee_velocity_rad_per_s, knee_acceleration_rad_per_s2);
    let mut b = series_columns!(b, t, optional;
        opt_f64: exo_torque_nm, gravity_torque_nm, human_torque_nm)
    .opt_f64("hip_flexion_rad", optional(&t.second_joint_rad[0]))
    .opt_f64("ankle_angle_rad", optional(&t.second_joint_rad[1]))
    .opt_f64(
        "hip_flexion_velocity_rad_per_s",
        optional(&t.second_joint_velocity_rad_per_s[0]),
    )
    .opt_f64(
        "ankle_angle_velocity_rad_per_s",
        optional(&t.second_joint_velocity_rad_per_s[1]),
    );
    for m in Muscle::KNOWN {
        let divisor = divisors.iter().find(|d| d.muscle == m).map(|d| d.divisor_v);
        let column = match (&t.envelopes[m.index()], divisor) {
            (Some(env), Some(d)) => env.values_v.iter().map(|v| Some(v / d)).collect(),
            _ => vec![None; n],
        };
        b = b.opt_f64(&format!("emg_{}", m.name()), column);
    }
    // Every muscle's lengths, then every muscle's rates, then every muscle's moment arms.
    let geometry_columns: [(&str, &str, Series); 3] = [
        ("mtu_length_", "_m", |g| &g.mtu_length_m),
        ("mtu_velocity_", "_m_per_s", |g| &g.mtu_velocity_m_per_s),
        ("knee_moment_arm_", "_m", |g| &g.knee_moment_arm_m),
    ];
    for (prefix, suffix, series) in geometry_columns {
        for m in Muscle::KNOWN {
            b = b.opt_f64(
                &format!("{prefix}{}{suffix}", m.name()),
                geometry(m, series),
            );
        }
    }
    b.finish()
}

/// The `normalization` table: one row per subject and muscle.
pub fn normalization_table(divisors: &[Divisor]) -> Result<RecordBatch, IoError> {
    TableBuilder::new("normalization")
        .utf8("subject_id", divisors.iter().map(|d| d.subject_id.as_str()))
        .utf8("muscle", divisors.iter().map(|d| d.muscle.name()))
        .utf8("channel", divisors.iter().map(|d| d.channel.as_str()))
        .utf8("method", divisors.iter().map(|d| d.method))
        .f64("divisor_v", divisors.iter().map(|d| d.divisor_v).collect())
        .utf8(
            "source_trial",
            divisors.iter().map(|d| d.source_trial.as_str()),
        )
        .opt_utf8(
            "declared_reference",
            divisors.iter().map(|d| d.declared_reference.as_deref()),
        )
        .finish()
}
