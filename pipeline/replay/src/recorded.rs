//! Recorded inputs: a validated trial's calibrated-model torque τ̂_h (Eq. 9) and STI (Eq. 10)
//! over time, as paper 000 §6.2 drives its simulation with the recorded τ̂_h and K_ref.
//!
//! Two readings of "the human" are offered, because a recorded EMG trial was made against its
//! own load and exoskeleton, not against the replayed plant:
//! - [`AppliedTorque::Estimate`]: τ_h = τ̂_h is applied to the plant, as §6.2 does. Meaningful
//!   when the trial is the motion the plant models (a sit-to-stand for Eq. 18); otherwise the
//!   plant is driven far from the recorded motion.
//! - [`AppliedTorque::TrackRecordedAngle`] (default): the human makes the plant follow the
//!   trial's recorded knee angle (computed torque of the human link plus PD feedback, as
//!   [`crate::profiles::TrackingHuman`]), while the controller sees the recorded τ̂_h and STI.
//!   The replay then answers "what would this controller have done during this recording, and
//!   how much of the torque would it have carried". The EMG cannot react to the assistance: the
//!   recorded activations are open loop, which any replay of recorded EMG shares.

use serde::{Deserialize, Serialize};

use crate::plant::{SeaKnee, State};
use crate::replay::{Human, HumanOutput};

/// What the replayed human applies to the plant (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AppliedTorque {
    /// τ_h = τ̂_h, as paper 000 §6.2.
    Estimate,
    /// The human makes the plant follow the recorded knee angle (the default).
    #[default]
    TrackRecordedAngle,
}

/// One validated trial's series (`validate/series/subject=<id>/trial=<id>.parquet`).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTrial {
    /// The subject.
    pub subject_id: String,
    /// The trial.
    pub trial_id: String,
    /// Sample times [s].
    pub time_s: Vec<f64>,
    /// Recorded knee angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// τ̂_h of the calibrated model.
    pub torque_estimate_nm: Vec<f64>,
    /// The STI of Eq. 10 along the trial.
    pub stiffness_trend_index: Vec<f64>,
}

impl RecordedTrial {
    /// Checks the series are usable: same lengths, at least three samples, increasing time,
    /// finite values (the validate stage writes null where the model had no input; those
    /// samples arrive here as NaN and are named). Leading samples without a model torque are
    /// dropped first: a subject calibrated with an electromechanical delay d has no model input
    /// for the trial's first d seconds, and the replay starts where the estimate does. A gap
    /// anywhere after that still rejects the trial.
    pub fn new(
        subject_id: String,
        trial_id: String,
        time_s: Vec<f64>,
        knee_angle_rad: Vec<f64>,
        torque_estimate_nm: Vec<f64>,
        stiffness_trend_index: Vec<f64>,
    ) -> Result<Self, String> {
        let start = (0..time_s.len())
            .find(|&i| {
                torque_estimate_nm.get(i).is_some_and(|v| v.is_finite())
                    && stiffness_trend_index.get(i).is_some_and(|v| v.is_finite())
            })
            .unwrap_or(0);
        let tail = |v: Vec<f64>| {
            if start == 0 {
                v
            } else {
                v.get(start..).unwrap_or(&[]).to_vec()
            }
        };
        let (time_s, knee_angle_rad, torque_estimate_nm, stiffness_trend_index) = (
            tail(time_s),
            tail(knee_angle_rad),
            tail(torque_estimate_nm),
            tail(stiffness_trend_index),
        );
        let n = time_s.len();
        if n < 3
            || knee_angle_rad.len() != n
            || torque_estimate_nm.len() != n
            || stiffness_trend_index.len() != n
        {
            return Err(format!(
                "needs at least 3 samples of time, knee angle, model torque and STI of equal length, got {}/{}/{}/{}",
                n,
                knee_angle_rad.len(),
                torque_estimate_nm.len(),
                stiffness_trend_index.len()
            ));
        }
        for (name, column) in [
            ("time_s", &time_s),
            ("knee_angle_rad", &knee_angle_rad),
            ("model_torque_nm", &torque_estimate_nm),
            ("stiffness_trend_index_nm", &stiffness_trend_index),
        ] {
            if let Some(k) = column.iter().position(|v| !v.is_finite()) {
                return Err(format!(
                    "{name} is missing or not finite at sample {} (t = {:.4} s)",
                    k + start,
                    time_s[k]
                ));
            }
        }
        if let Some(k) = time_s.windows(2).position(|w| w[1] <= w[0]) {
            return Err(format!(
                "time does not increase at sample {} (t = {} s)",
                k + 1,
                time_s[k + 1]
            ));
        }
        Ok(Self {
            subject_id,
            trial_id,
            time_s,
            knee_angle_rad,
            torque_estimate_nm,
            stiffness_trend_index,
        })
    }

    /// From the first to the last sample [s].
    pub fn duration_s(&self) -> f64 {
        self.time_s[self.time_s.len() - 1] - self.time_s[0]
    }

    /// The sample in force at replay time `t` (sample and hold; t = 0 is the first sample).
    fn index(&self, t: f64) -> usize {
        let absolute = self.time_s[0] + t;
        match self
            .time_s
            .binary_search_by(|x| x.partial_cmp(&absolute).expect("finite times"))
        {
            Ok(k) => k,
            Err(k) => k.saturating_sub(1),
        }
    }
}

/// The human of a recorded replay (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTrialHuman {
    trial: RecordedTrial,
    plant: SeaKnee,
    applied: AppliedTorque,
    stiffness_nm_per_rad: f64,
    damping_nm_s_per_rad: f64,
    /// Central-difference velocity and acceleration of the recorded angle.
    velocity: Vec<f64>,
    acceleration: Vec<f64>,
}

impl RecordedTrialHuman {
    /// The human of `trial` on `plant`, tracking with the given stiffness and damping when `applied` says so.
    pub fn new(
        trial: RecordedTrial,
        plant: SeaKnee,
        applied: AppliedTorque,
        stiffness_nm_per_rad: f64,
        damping_nm_s_per_rad: f64,
    ) -> Self {
        let derivative = |y: &[f64], t: &[f64]| -> Vec<f64> {
            let n = y.len();
            (0..n)
                .map(|k| {
                    let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                    (y[b] - y[a]) / (t[b] - t[a])
                })
                .collect()
        };
        let velocity = derivative(&trial.knee_angle_rad, &trial.time_s);
        let acceleration = derivative(&velocity, &trial.time_s);
        Self {
            trial,
            plant,
            applied,
            stiffness_nm_per_rad,
            damping_nm_s_per_rad,
            velocity,
            acceleration,
        }
    }
}

impl Human for RecordedTrialHuman {
    fn output(&mut self, time_s: f64, x: &State, spring_torque_nm: f64) -> HumanOutput {
        let k = self.trial.index(time_s);
        let estimate = self.trial.torque_estimate_nm[k];
        let torque = match self.applied {
            AppliedTorque::Estimate => estimate,
            AppliedTorque::TrackRecordedAngle => {
                let p = &self.plant;
                let (q, v, a) = (
                    self.trial.knee_angle_rad[k],
                    self.velocity[k],
                    self.acceleration[k],
                );
                p.human_inertia_kg_m2() * a + p.parameters.human_damping_nm_s_per_rad * v
                    - p.gravity_torque_nm(x[0])
                    - spring_torque_nm
                    + self.stiffness_nm_per_rad * (q - x[0])
                    + self.damping_nm_s_per_rad * (v - x[1])
            }
        };
        HumanOutput {
            torque_nm: torque,
            torque_estimate_nm: estimate,
            stiffness_trend_index: self.trial.stiffness_trend_index[k],
            environment_torque_nm: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_leading_stretch_without_model_torque_is_dropped_and_a_later_gap_rejects() {
        let n = 50;
        let time: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let mut torque: Vec<f64> = (0..n).map(|i| i as f64).collect();
        torque[..16].fill(f64::NAN); // a 160 ms delay: no model input yet
        let sti = torque.clone();
        let t = RecordedTrial::new(
            "S".into(),
            "T".into(),
            time.clone(),
            vec![0.1; n],
            torque.clone(),
            sti.clone(),
        )
        .unwrap();
        assert_eq!(t.time_s.len(), n - 16);
        assert_eq!(t.time_s[0], time[16]);
        assert_eq!(t.torque_estimate_nm[0], 16.0);
        let mut gap = torque;
        gap[30] = f64::NAN;
        let err =
            RecordedTrial::new("S".into(), "T".into(), time, vec![0.1; n], gap, sti).unwrap_err();
        assert!(
            err.contains("model_torque_nm") && err.contains("sample 30"),
            "{err}"
        );
    }
}
