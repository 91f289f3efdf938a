//! One held-out trial: the calibrated and nominal models evaluated on its conditioned inputs.

use emgpipe_calibrate::timing::{model_excitations, offsets_at, UnitGeometry};
use emgpipe_calibrate::Timing;
use emgpipe_model::{KneeModel, Muscle};
use std::path::Path;

use crate::metrics::{metrics, Metrics};

/// A conditioned trial's model inputs and measured torque.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrialInputs {
    /// The trial's columns as calibration reads them: time, knee angle and velocity, the
    /// measured torque (its `human_torque_nm`, see [`TrialInputs::measured_torque_nm`]) and the
    /// envelopes of the model's units.
    pub raw: emgpipe_calibrate::TrialInputs,
    /// The model's muscles, in the order of the envelope columns.
    pub muscles: Vec<Muscle>,
    /// u_i(t) after the subject's delay and activation dynamics, one per unit (unit order).
    pub emg: Vec<Vec<f64>>,
}

impl TrialInputs {
    /// Reads the trial's envelopes of `muscles` and applies `timing`'s delay and dynamics.
    pub fn read(path: &Path, muscles: &[Muscle], timing: &Timing) -> Result<Self, String> {
        let raw = emgpipe_calibrate::read_trial_inputs(path, "", muscles, 1.0)?;
        let emg = model_excitations(&raw, timing.delay_s, &timing.settings.dynamics);
        Ok(Self {
            muscles: muscles.to_vec(),
            emg,
            raw,
        })
    }

    /// Sample times [s].
    pub fn time_s(&self) -> &[f64] {
        &self.raw.time_s
    }

    /// τ_measured = τ_g + τ_e (Eq. 13), or the external moment: what the model is judged by.
    pub fn measured_torque_nm(&self) -> &[f64] {
        &self.raw.human_torque_nm
    }

    /// The sample rate from the time column (median step).
    pub fn rate_hz(&self) -> f64 {
        let mut steps: Vec<f64> = self.time_s().windows(2).map(|w| w[1] - w[0]).collect();
        steps.sort_by(f64::total_cmp);
        steps.get(steps.len() / 2).map_or(f64::NAN, |s| 1.0 / s)
    }

    /// The rows of the analysis window only: history rows (which fed the delay and the
    /// activation dynamics of `emg`) are dropped once the excitations are computed.
    pub fn window_only(mut self) -> Self {
        let window = self.raw.window();
        if window.start == 0 {
            return self;
        }
        let crop = |v: &mut Vec<f64>| {
            v.drain(..window.start);
        };
        let raw = &mut self.raw;
        for v in [
            &mut raw.time_s,
            &mut raw.knee_angle_rad,
            &mut raw.knee_velocity_rad_per_s,
            &mut raw.human_torque_nm,
        ] {
            crop(v);
        }
        raw.interpolated.drain(..window.start);
        raw.in_window.drain(..window.start);
        for series in raw
            .second_joint_rad
            .iter_mut()
            .chain(raw.second_joint_velocity_rad_per_s.iter_mut())
            .flatten()
        {
            crop(series);
        }
        for g in raw.measured_geometry.iter_mut().flatten() {
            crop(&mut g.mtu_length_m);
            crop(&mut g.knee_moment_arm_m);
            if !g.mtu_velocity_m_per_s.is_empty() {
                crop(&mut g.mtu_velocity_m_per_s);
            }
        }
        raw.emg.iter_mut().for_each(crop);
        self.emg.iter_mut().for_each(crop);
        self
    }

    /// The processed envelope of `muscle`, if the model has it.
    pub fn envelope(&self, muscle: Muscle) -> Option<&[f64]> {
        self.muscles
            .iter()
            .position(|&m| m == muscle)
            .map(|u| self.emg[u].as_slice())
    }
}

/// The model's torque and STI over a trial; NaN where an input is missing. `model`'s units
/// must be `inputs.muscles`, in order. `nominal` is the nominal model the calibration started
/// from: its C0–C2 and multi-joint terms give each unit's geometry beyond the calibrated
/// quadratic, from the trial's second-joint angles or its measured lengths and moment arms
/// (`emgpipe_calibrate::timing::offsets_at`, the function calibration uses).
pub fn model_series(
    model: &KneeModel,
    nominal: &KneeModel,
    inputs: &TrialInputs,
) -> (Vec<f64>, Vec<f64>) {
    let geometry: Vec<UnitGeometry> = nominal
        .units
        .iter()
        .map(|unit| UnitGeometry {
            extension: unit.geometry.clone(),
            nominal_knee: unit.parameters.length,
        })
        .collect();
    let mut u = vec![0.0; inputs.emg.len()];
    (0..inputs.time_s().len())
        .map(|i| {
            for (m, e) in inputs.emg.iter().enumerate() {
                u[m] = e[i];
            }
            let (q, qd) = (
                inputs.raw.knee_angle_rad[i],
                inputs.raw.knee_velocity_rad_per_s[i],
            );
            if !(u.iter().all(|v| v.is_finite()) && q.is_finite() && qd.is_finite()) {
                return (f64::NAN, f64::NAN);
            }
            // A joint the trial lacks reads 0, as in calibration; a unit that needs it was
            // refused before (`check_second_joints`), so only units without it see the 0.
            let offsets = offsets_at(&inputs.raw, &geometry, i);
            // Eq. 9 and Eq. 10.
            let state = model.evaluate_with_offsets(&u, q, qd, &offsets);
            (state.torque_nm, state.stiffness_trend_index_nm)
        })
        .unzip()
}

/// Everything validation says about one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialValidation {
    /// The manifest's subject id.
    pub subject_id: String,
    /// The manifest's trial id.
    pub trial_id: String,
    /// The manifest's trial number, when it has one.
    pub trial_number: Option<i32>,
    /// The trial's task (e.g. `flexion`, `gait`).
    pub task: String,
    /// The conditioned inputs the torques were computed from.
    pub inputs: TrialInputs,
    /// The calibrated model's torque (Eq. 9) [N·m].
    pub model_torque_nm: Vec<f64>,
    /// The nominal model's torque (paper 000's form: no delay, no activation dynamics) [N·m].
    pub nominal_model_torque_nm: Vec<f64>,
    /// The stiffness trend index of Eq. 11 along the trial [N·m].
    pub stiffness_trend_index_nm: Vec<f64>,
    /// The calibrated model against the measured torque.
    pub metrics: Metrics,
    /// The nominal model against the measured torque.
    pub nominal_metrics: Metrics,
    /// The linear regression baseline's torque and metrics (see [`crate::baseline`]).
    pub baseline_torque_nm: Vec<f64>,
    /// The linear baseline against the measured torque.
    pub baseline_metrics: Metrics,
    /// The linear baseline's delay [s].
    pub baseline_delay_s: f64,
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
    nominal_inputs: &TrialInputs,
    baseline: &crate::baseline::LinearBaseline,
    max_lag_s: f64,
) -> TrialValidation {
    // Each model over the whole trial (a delay reaches into the history before the window),
    // then the window only.
    let window = inputs.raw.window();
    let from_window = |v: Vec<f64>| v[window.clone()].to_vec();
    let (model_torque_nm, stiffness_trend_index_nm) = model_series(model, nominal, &inputs);
    let (nominal_model_torque_nm, _) = model_series(nominal, nominal, nominal_inputs);
    let baseline_torque_nm = from_window(baseline.predict(&inputs.raw));
    let (model_torque_nm, stiffness_trend_index_nm, nominal_model_torque_nm) = (
        from_window(model_torque_nm),
        from_window(stiffness_trend_index_nm),
        from_window(nominal_model_torque_nm),
    );
    let inputs = inputs.window_only();
    let rate = inputs.rate_hz();
    // All three are scored on the same rows: those where the measurement and every model
    // have a value (a model whose delay reaches before the data has none on the first rows).
    let measured = inputs.measured_torque_nm();
    let scored: Vec<bool> = (0..measured.len())
        .map(|i| {
            [
                measured[i],
                model_torque_nm[i],
                nominal_model_torque_nm[i],
                baseline_torque_nm[i],
            ]
            .iter()
            .all(|v| v.is_finite())
        })
        .collect();
    let on_scored = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .zip(&scored)
            .map(|(x, s)| if *s { *x } else { f64::NAN })
            .collect()
    };
    let metrics = metrics(measured, &on_scored(&model_torque_nm), rate, max_lag_s);
    // The baseline needs no lag search.
    let nominal_metrics =
        crate::metrics::metrics(measured, &on_scored(&nominal_model_torque_nm), rate, 0.0);
    let baseline_metrics =
        crate::metrics::metrics(measured, &on_scored(&baseline_torque_nm), rate, 0.0);
    TrialValidation {
        baseline_torque_nm,
        baseline_metrics,
        baseline_delay_s: baseline.delay_s,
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
