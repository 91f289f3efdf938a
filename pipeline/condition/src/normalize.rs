//! Per-subject amplitude normalization of the envelopes (paper 000 §2.1: "normalized").

use emgpipe_model::{Muscle, MuscleGroup};

use crate::config::Normalization;
use crate::trial::ConditionedTrial;

/// One muscle's divisor and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Divisor {
    /// The subject the divisor belongs to.
    pub subject_id: String,
    /// The muscle whose envelopes it divides.
    pub muscle: Muscle,
    /// The channel that recorded it.
    pub channel: String,
    /// How it was found (the `normalization` setting's name).
    pub method: &'static str,
    /// The divisor [V].
    pub divisor_v: f64,
    /// The trial it was taken from.
    pub source_trial: String,
    /// For `declared`: what the source says the envelopes are normalized to.
    pub declared_reference: Option<String>,
}

fn mvc_task(muscle: Muscle) -> &'static str {
    match muscle.group() {
        MuscleGroup::Extensor => "mvc_extension",
        MuscleGroup::Flexor => "mvc_flexion",
    }
}

/// Largest mean over any `window` consecutive samples (the whole signal when shorter).
fn peak_window_mean(x: &[f64], window: usize) -> f64 {
    let w = window.clamp(1, x.len().max(1));
    let mut sum: f64 = x.iter().take(w).sum();
    let mut best = sum;
    for k in w..x.len() {
        sum += x[k] - x[k - w];
        best = best.max(sum);
    }
    best / w as f64
}

impl Divisor {
    /// `divisor_v` found by `method` in `trial`'s envelope of `muscle`.
    fn of(trial: &ConditionedTrial, muscle: Muscle, method: &'static str, divisor_v: f64) -> Self {
        Divisor {
            subject_id: trial.subject_id.clone(),
            muscle,
            channel: trial.envelopes[muscle.index()]
                .as_ref()
                .map(|e| e.channel.clone())
                .unwrap_or_default(),
            method,
            divisor_v,
            source_trial: trial.trial_id.clone(),
            declared_reference: None,
        }
    }
}

/// Divisors for one subject's trials: for each muscle, the largest `window_s` mean of its
/// envelope in its group's MVC trial(s), or its highest sample over all trials; envelopes the
/// dataset declares normalized keep divisor 1. A window mean rather than the
/// single highest sample, because the envelope of a steady contraction still fluctuates by
/// 10-20 % and its maximum would bias every normalized value low (the "highest 500 ms mean" of
/// common practice, e.g. Konrad 2005, "The ABC of EMG").
pub fn divisors(
    trials: &[&ConditionedTrial],
    method: Normalization,
    window_s: f64,
) -> Vec<Divisor> {
    let mut out = Vec::new();
    for muscle in Muscle::KNOWN {
        // Envelopes the dataset normalized itself are used as they are (divisor 1).
        if let Some((trial, reference)) = trials.iter().find_map(|t| {
            t.envelopes[muscle.index()]
                .as_ref()
                .and_then(|e| e.declared_normalization.as_ref())
                .map(|r| (*t, r))
        }) {
            out.push(Divisor {
                declared_reference: Some(reference.clone()),
                ..Divisor::of(trial, muscle, "declared", 1.0)
            });
            continue;
        }
        let peak_in = |filter: &dyn Fn(&ConditionedTrial) -> bool,
                       window_s: f64|
         -> Option<(f64, &ConditionedTrial)> {
            trials
                .iter()
                .filter(|t| filter(t))
                .filter_map(|t| {
                    let env = &t.envelopes[muscle.index()].as_ref()?.values_v;
                    let peak = peak_window_mean(env, (window_s * t.clock.rate_hz).round() as usize);
                    Some((peak, *t))
                })
                .max_by(|a, b| a.0.total_cmp(&b.0))
        };
        // Zero-length window: the single highest sample, so that every normalized value is ≤ 1.
        let (found, name) = match method {
            Normalization::Mvc => match peak_in(&|t| t.task == mvc_task(muscle), window_s) {
                Some(p) => (Some(p), "mvc"),
                None => (peak_in(&|_| true, 0.0), "peak_over_trials"),
            },
            Normalization::PeakOverTrials => (peak_in(&|_| true, 0.0), "peak_over_trials"),
        };
        if let Some((peak, trial)) = found {
            if peak > 0.0 {
                out.push(Divisor::of(trial, muscle, name, peak));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::peak_window_mean;

    #[test]
    fn window_mean_finds_the_best_stretch() {
        let x = [0.0, 1.0, 3.0, 3.0, 1.0, 0.0];
        assert_eq!(peak_window_mean(&x, 2), 3.0);
        assert_eq!(peak_window_mean(&x, 1), 3.0);
        assert!((peak_window_mean(&x, 3) - 7.0 / 3.0).abs() < 1e-15);
        assert_eq!(peak_window_mean(&x, 100), 8.0 / 6.0);
    }
}
