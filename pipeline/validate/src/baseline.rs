//! The baseline every validation reports beside the Hill model: a sign-constrained linear
//! regression of the measured torque on delayed envelopes,
//! `τ(t) ≈ b + Σ_c w_c·e_c(t − d)` with `w_c ≥ 0` for a flexor channel and `w_c ≤ 0` for an
//! extensor channel (so every channel keeps the direction its muscle pulls), fitted on the
//! subject's calibration trials, its delay d chosen there from the grid [`DELAYS_S`] by the
//! lowest mean squared residual. If the musculoskeletal model does not beat it on held-out
//! trials, it adds nothing over a regression.
//!
//! Channels are the distinct envelopes among the model's units (a channel that `also_drives`
//! a second unit enters once). The bounded least squares is the calibration's own
//! trust-region reflective solver on a dense linear problem.

use argmin::core::{Executor, State};
use emgpipe_calibrate::solver::{DenseProblem, TrustRegionReflective};
use emgpipe_calibrate::timing::{delayed, TrialInputs};
use emgpipe_model::{Muscle, MuscleGroup};
use nalgebra::{DMatrix, DVector};

/// The delays the baseline may choose from: 0–200 ms in 10 ms steps.
pub const DELAYS_S: [f64; 21] = [
    0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10, 0.11, 0.12, 0.13, 0.14, 0.15,
    0.16, 0.17, 0.18, 0.19, 0.20,
];

/// A fitted baseline.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearBaseline {
    /// The envelopes' delay behind the torque [s], chosen on the calibration trials.
    pub delay_s: f64,
    /// For each regressor: the position of its envelope among the model's units, and the unit.
    pub channels: Vec<(usize, Muscle)>,
    /// One weight per channel [N·m per unit of envelope].
    pub weights: Vec<f64>,
    /// The regression's constant term [N·m].
    pub intercept_nm: f64,
}

/// The distinct envelopes of `trial` among the units (the first unit of each).
fn distinct_channels(trial: &TrialInputs, muscles: &[Muscle]) -> Vec<(usize, Muscle)> {
    let mut out: Vec<(usize, Muscle)> = Vec::new();
    for (u, &m) in muscles.iter().enumerate() {
        let same = |&(v, _): &(usize, Muscle)| {
            trial.emg[v]
                .iter()
                .zip(&trial.emg[u])
                .all(|(a, b)| a.to_bits() == b.to_bits())
        };
        if !out.iter().any(same) {
            out.push((u, m));
        }
    }
    out
}

/// Rows of the regression for `trials` at delay `delay_s`: (design, target), every
/// `decimate`-th usable row.
fn rows(
    trials: &[TrialInputs],
    channels: &[(usize, Muscle)],
    delay_s: f64,
    residual_rate_hz: f64,
) -> (DMatrix<f64>, DVector<f64>) {
    let mut values = Vec::new();
    let mut target = Vec::new();
    for trial in trials {
        let rate = trial.rate_hz();
        let shifted: Vec<Vec<f64>> = channels
            .iter()
            .map(|&(u, _)| delayed(&trial.emg[u], rate, delay_s))
            .collect();
        let step = emgpipe_calibrate::decimation(&trial.time_s, residual_rate_hz);
        for i in (0..trial.len()).step_by(step) {
            let usable = !trial.interpolated[i]
                && trial.human_torque_nm[i].is_finite()
                && shifted.iter().all(|e| e[i].is_finite());
            if !usable {
                continue;
            }
            values.push(1.0);
            values.extend(shifted.iter().map(|e| e[i]));
            target.push(trial.human_torque_nm[i]);
        }
    }
    let columns = channels.len() + 1;
    (
        DMatrix::from_row_slice(target.len(), columns, &values),
        DVector::from_vec(target),
    )
}

/// Solves `min ‖A·x − y‖²` with the intercept free and each weight's sign fixed.
fn solve(
    design: &DMatrix<f64>,
    target: &DVector<f64>,
    channels: &[(usize, Muscle)],
) -> Result<(DVector<f64>, f64), String> {
    let n = design.ncols();
    let sign = |c: usize| match channels[c].1.group() {
        MuscleGroup::Flexor => 1.0,
        MuscleGroup::Extensor => -1.0,
    };
    let lower = DVector::from_iterator(
        n,
        std::iter::once(f64::NEG_INFINITY).chain((0..n - 1).map(|c| {
            if sign(c) > 0.0 {
                0.0
            } else {
                f64::NEG_INFINITY
            }
        })),
    );
    let upper = DVector::from_iterator(
        n,
        std::iter::once(f64::INFINITY).chain((0..n - 1).map(|c| {
            if sign(c) > 0.0 {
                f64::INFINITY
            } else {
                0.0
            }
        })),
    );
    // Strictly inside the box: 1 N·m per unit envelope in each muscle's direction.
    let x0 = DVector::from_iterator(n, std::iter::once(0.0).chain((0..n - 1).map(sign)));
    let problem = DenseProblem {
        residuals: |x: &DVector<f64>| design * x - target,
        jacobian: |_: &DVector<f64>| design.clone(),
    };
    let solver = TrustRegionReflective::new(lower, upper)
        .and_then(|t| t.with_cost_tolerance(1e-12))
        .and_then(|t| t.with_step_tolerance(1e-12))
        .and_then(|t| t.with_gradient_tolerance(1e-12))
        .map_err(|e| e.to_string())?;
    let result = Executor::new(problem, solver)
        .configure(|s| s.param(x0).max_iters(500))
        .run()
        .map_err(|e| format!("baseline regression: {e}"))?;
    let x = result
        .state
        .get_best_param()
        .cloned()
        .ok_or("baseline regression: no solution")?;
    let cost = result.state.get_best_cost();
    Ok((x, cost))
}

impl LinearBaseline {
    /// Fits the baseline on a subject's calibration trials (their envelopes of `muscles`).
    pub fn fit(trials: &[TrialInputs], muscles: &[Muscle]) -> Result<Self, String> {
        let first = trials
            .first()
            .ok_or("no calibration trials for the baseline")?;
        let channels = distinct_channels(first, muscles);
        let mut best: Option<(f64, Self)> = None;
        for &delay_s in &DELAYS_S {
            let (design, target) = rows(trials, &channels, delay_s, 100.0);
            if target.len() <= design.ncols() {
                continue;
            }
            let (x, cost) = solve(&design, &target, &channels)?;
            let mean = 2.0 * cost / target.len() as f64;
            if best.as_ref().is_none_or(|b| mean < b.0) {
                best = Some((
                    mean,
                    Self {
                        delay_s,
                        channels: channels.clone(),
                        weights: x.iter().skip(1).copied().collect(),
                        intercept_nm: x[0],
                    },
                ));
            }
        }
        best.map(|b| b.1)
            .ok_or_else(|| "too few calibration samples for the baseline".into())
    }

    /// The baseline's torque over a trial (NaN where a delayed envelope is missing).
    pub fn predict(&self, trial: &TrialInputs) -> Vec<f64> {
        let rate = trial.rate_hz();
        let shifted: Vec<Vec<f64>> = self
            .channels
            .iter()
            .map(|&(u, _)| delayed(&trial.emg[u], rate, self.delay_s))
            .collect();
        (0..trial.len())
            .map(|i| {
                self.intercept_nm
                    + self
                        .weights
                        .iter()
                        .zip(&shifted)
                        .map(|(w, e)| w * e[i])
                        .sum::<f64>()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial whose torque is a known signed combination of two delayed envelopes.
    fn trial(delay_samples: usize) -> TrialInputs {
        let n = 3000;
        let flexor: Vec<f64> = (0..n)
            .map(|i| 0.3 + 0.2 * (i as f64 * 0.031).sin())
            .collect();
        let extensor: Vec<f64> = (0..n)
            .map(|i| 0.25 + 0.2 * (i as f64 * 0.017).cos())
            .collect();
        let torque = (0..n)
            .map(|i| {
                if i < delay_samples {
                    f64::NAN
                } else {
                    2.0 + 40.0 * flexor[i - delay_samples] - 25.0 * extensor[i - delay_samples]
                }
            })
            .collect();
        TrialInputs {
            trial_id: "T".into(),
            time_s: (0..n).map(|i| i as f64 * 0.01).collect(),
            knee_angle_rad: vec![0.3; n],
            knee_velocity_rad_per_s: vec![0.0; n],
            human_torque_nm: torque,
            interpolated: vec![false; n],
            in_window: Vec::new(),
            second_joint_rad: [None, None],
            second_joint_velocity_rad_per_s: [None, None],
            emg: vec![extensor, flexor.clone(), flexor],
            measured_geometry: Vec::new(),
            weight: 1.0,
        }
    }

    #[test]
    fn recovers_a_signed_delayed_regression_and_merges_shared_channels() {
        let muscles = [
            Muscle::VastusLateralis,
            Muscle::Semimembranosus,
            Muscle::Semitendinosus,
        ];
        let t = trial(8);
        let b = LinearBaseline::fit(std::slice::from_ref(&t), &muscles).unwrap();
        assert_eq!(
            b.channels.len(),
            2,
            "semitendinosus shares the semimembranosus envelope"
        );
        assert!((b.delay_s - 0.08).abs() < 1e-12);
        assert!((b.intercept_nm - 2.0).abs() < 1e-6, "{b:?}");
        assert!((b.weights[0] + 25.0).abs() < 1e-6 && (b.weights[1] - 40.0).abs() < 1e-6);
    }

    #[test]
    fn a_weight_of_the_wrong_sign_is_held_at_zero() {
        // Torque that grows with the extensor envelope: an extensor may not explain it.
        let mut t = trial(0);
        t.human_torque_nm = t.emg[0].iter().map(|e| 10.0 * e).collect();
        let b =
            LinearBaseline::fit(&[t], &[Muscle::VastusLateralis, Muscle::Semimembranosus]).unwrap();
        assert!(b.weights[0] <= 0.0 && b.weights[0] > -1e-9, "{b:?}");
    }
}
