//! One held-out trial: the calibrated and nominal models evaluated on its conditioned inputs.

use emgpipe_io::columns::{f64_values, read_table};
use emgpipe_model::{KneeModel, Muscle};
use std::path::Path;

use crate::metrics::{metrics, Metrics};

/// A conditioned trial's model inputs and measured torque.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrialInputs {
    pub time_s: Vec<f64>,
    pub knee_angle_rad: Vec<f64>,
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// τ_measured = τ_g + τ_e (Eq. 13).
    pub measured_torque_nm: Vec<f64>,
    /// u_i(t) in [`Muscle::ALL`] order.
    pub emg: [Vec<f64>; 6],
}

impl TrialInputs {
    pub fn read(path: &Path) -> Result<Self, String> {
        let origin = path.display().to_string();
        let batch = read_table(path).map_err(|e| e.to_string())?;
        let column = |name: &str| f64_values(&batch, name, &origin);
        let emg = Muscle::ALL.map(|m| column(&format!("emg_{}", m.name())));
        let mut channels: [Vec<f64>; 6] = Default::default();
        for (i, c) in emg.into_iter().enumerate() {
            channels[i] = c?;
        }
        let inputs = Self {
            time_s: column("time_s")?,
            knee_angle_rad: column("knee_angle_rad")?,
            knee_velocity_rad_per_s: column("knee_velocity_rad_per_s")?,
            measured_torque_nm: column("human_torque_nm")?,
            emg: channels,
        };
        if inputs.measured_torque_nm.iter().all(|v| v.is_nan()) {
            return Err(format!(
                "{origin}: no measured torque (human_torque_nm is null), nothing to validate against"
            ));
        }
        Ok(inputs)
    }

    /// The sample rate from the time column (median step).
    pub fn rate_hz(&self) -> f64 {
        let mut steps: Vec<f64> = self.time_s.windows(2).map(|w| w[1] - w[0]).collect();
        steps.sort_by(f64::total_cmp);
        steps.get(steps.len() / 2).map_or(f64::NAN, |s| 1.0 / s)
    }
}

/// The model's torque and STI over a trial; NaN where an input is missing.
pub fn model_series(model: &KneeModel, inputs: &TrialInputs) -> (Vec<f64>, Vec<f64>) {
    (0..inputs.time_s.len())
        .map(|i| {
            let u: [f64; 6] = std::array::from_fn(|m| inputs.emg[m][i]);
            let (q, qd) = (inputs.knee_angle_rad[i], inputs.knee_velocity_rad_per_s[i]);
            if !(u.iter().all(|v| v.is_finite()) && q.is_finite() && qd.is_finite()) {
                return (f64::NAN, f64::NAN);
            }
            let state = model.evaluate(&u, q, qd);
            (state.torque_nm, state.stiffness_trend_index_nm)
        })
        .unzip()
}

/// Everything validation says about one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialValidation {
    pub subject_id: String,
    pub trial_id: String,
    pub trial_number: Option<i32>,
    pub task: String,
    pub inputs: TrialInputs,
    pub model_torque_nm: Vec<f64>,
    pub nominal_model_torque_nm: Vec<f64>,
    pub stiffness_trend_index_nm: Vec<f64>,
    pub metrics: Metrics,
    pub nominal_metrics: Metrics,
}

/// Validates the calibrated `model` (and the `nominal` baseline) on one trial.
#[allow(clippy::too_many_arguments)]
pub fn validate_trial(
    subject_id: &str,
    trial_id: &str,
    trial_number: Option<i32>,
    task: &str,
    inputs: TrialInputs,
    model: &KneeModel,
    nominal: &KneeModel,
    max_lag_s: f64,
) -> TrialValidation {
    let (model_torque_nm, stiffness_trend_index_nm) = model_series(model, &inputs);
    let (nominal_model_torque_nm, _) = model_series(nominal, &inputs);
    let rate = inputs.rate_hz();
    let metrics = metrics(
        &inputs.measured_torque_nm,
        &model_torque_nm,
        rate,
        max_lag_s,
    );
    // The baseline needs no lag search.
    let nominal_metrics = crate::metrics::metrics(
        &inputs.measured_torque_nm,
        &nominal_model_torque_nm,
        rate,
        0.0,
    );
    TrialValidation {
        subject_id: subject_id.to_string(),
        trial_id: trial_id.to_string(),
        trial_number,
        task: task.to_string(),
        inputs,
        model_torque_nm,
        nominal_model_torque_nm,
        stiffness_trend_index_nm,
        metrics,
        nominal_metrics,
    }
}
