//! The outer loops around the least-squares fit: the electromechanical delay (a calibrated
//! quantity, by grid search on the calibration cost) and the settings that a lab cannot know in
//! advance (the prior's weight, the activation dynamics), chosen by cross-validation inside the
//! calibration trials. Held-out (validation) trials are never read here.
//!
//! Cross-validation: the calibration trials, concatenated in manifest order, are cut into
//! `folds` contiguous blocks of equal length (contiguous, because neighbouring samples of a
//! 6 Hz envelope are nearly copies of each other: a random split would score interpolation,
//! not prediction). For each candidate and each block, the model is calibrated on the other
//! blocks (delay searched there too) and scored by NRMSE (Eq. 14) on the block it did not see.
//! The candidate with the lowest mean NRMSE, or by the one-standard-error rule the most
//! regularized one within a standard error of it ([`select`]), is calibrated on every block.

use emgpipe_model::{Muscle, ParameterSet};
use nalgebra::DVector;

use crate::config::{ActivationDynamics, CalibrateConfig, SelectionRule};
use crate::decimation;
use crate::fit::{build_layout, run_start, set_prior, StartResult};
use crate::problem::{CalibrationSamples, KneeCalibrationProblem, ParameterLayout};
use crate::timing::{append_samples, model_excitations, TrialInputs};

/// The settings that cross-validation chooses among: what a lab cannot know in advance. A
/// candidate, each of its fold scores and the subject's final [`Timing`] carry one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hyperparameters {
    /// λ of the Gaussian prior [(N·m)²].
    pub prior_weight: f64,
    /// The excitation-to-activation filter.
    pub dynamics: ActivationDynamics,
    /// C0's box as a share of the tendon slack length (`None`: the configured bounds of C0).
    pub c0_slack_fraction: Option<f64>,
}

/// One cross-validated candidate: its settings and its held-out NRMSE on each fold.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The settings tried.
    pub settings: Hyperparameters,
    /// Held-out NRMSE on each fold.
    pub fold_nrmse: Vec<f64>,
}

impl Candidate {
    fn mean(&self) -> f64 {
        self.fold_nrmse.iter().sum::<f64>() / self.fold_nrmse.len() as f64
    }

    /// The standard error of the mean: the folds' sample standard deviation over √folds.
    fn standard_error(&self) -> f64 {
        let k = self.fold_nrmse.len() as f64;
        if k < 2.0 {
            return 0.0;
        }
        let mean = self.mean();
        let variance = self
            .fold_nrmse
            .iter()
            .map(|v| (v - mean) * (v - mean))
            .sum::<f64>()
            / (k - 1.0);
        (variance / k).sqrt()
    }
}

/// The index of the candidate that `rule` picks (see [`SelectionRule`]). `candidates` is not
/// empty.
pub fn select(candidates: &[Candidate], rule: SelectionRule) -> usize {
    // Strictly better only: ties keep the earlier (simpler) candidate.
    let lowest = (0..candidates.len()).fold(0, |best, i| {
        if candidates[i].mean() < candidates[best].mean() {
            i
        } else {
            best
        }
    });
    match rule {
        SelectionRule::LowestMean => lowest,
        SelectionRule::OneStandardError => {
            let limit = candidates[lowest].mean() + candidates[lowest].standard_error();
            (0..candidates.len())
                .filter(|&i| candidates[i].mean() <= limit)
                .fold(lowest, |best, i| {
                    let (c, b) = (&candidates[i], &candidates[best]);
                    // More regularized first: a heavier prior, then a narrower box.
                    let box_of =
                        |x: &Candidate| x.settings.c0_slack_fraction.unwrap_or(f64::INFINITY);
                    let simpler = c
                        .settings
                        .prior_weight
                        .total_cmp(&b.settings.prior_weight)
                        .then(box_of(b).total_cmp(&box_of(c)));
                    match simpler {
                        std::cmp::Ordering::Greater => i,
                        std::cmp::Ordering::Equal if c.mean() < b.mean() => i,
                        _ => best,
                    }
                })
        }
    }
}

/// The settings a subject was finally calibrated with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Electromechanical delay [s].
    pub delay_s: f64,
    /// The chosen settings; C0's box as calibrated (`None`: the configured bounds of C0 apply).
    pub settings: Hyperparameters,
}

/// One cross-validation score: a candidate, a fold, the delay chosen on the other folds, and
/// the NRMSE on the fold.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldScore {
    /// The candidate's settings.
    pub settings: Hyperparameters,
    /// The fold held out.
    pub fold: usize,
    /// The delay chosen on the other folds [s].
    pub delay_s: f64,
    /// NRMSE on the held-out fold.
    pub held_out_nrmse: f64,
}

/// One point of the final delay search: the delay and its mean squared torque residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayPoint {
    /// Delay [s].
    pub delay_s: f64,
    /// Mean squared torque residual at the fitted parameters [(N·m)²].
    pub mean_squared_residual: f64,
}

/// A short, stable text for a dynamics setting (tables and reports).
pub fn dynamics_label(dynamics: &ActivationDynamics) -> String {
    match *dynamics {
        ActivationDynamics::None => "none".into(),
        ActivationDynamics::SecondOrder { c1, c2, rate_hz } => {
            format!("second_order(c1={c1}, c2={c2}, rate_hz={rate_hz})")
        }
        ActivationDynamics::FirstOrder { time_constant_s } => {
            format!("first_order(time_constant_s={time_constant_s})")
        }
    }
}

/// Which rows of which trial a sample set takes.
#[derive(Debug, Clone, Copy)]
enum Rows {
    All,
    /// Only fold `f` of `k`.
    Fold(usize, usize),
    /// All but fold `f` of `k`.
    AllBut(usize, usize),
}

/// The inputs of one subject's calibration, with the geometry of its units.
pub struct SubjectInputs<'a> {
    /// The subject's calibration trials.
    pub trials: &'a [TrialInputs],
    /// The model's units, in order.
    pub muscles: &'a [Muscle],
    /// Each unit's geometry beyond Eq. 6's quadratic.
    pub geometry: Vec<crate::timing::UnitGeometry>,
    /// The nominal parameter set.
    pub nominal: &'a ParameterSet,
    /// The calibration's settings.
    pub config: &'a CalibrateConfig,
}

impl SubjectInputs<'_> {
    fn samples(
        &self,
        delay_s: f64,
        dynamics: &ActivationDynamics,
        rows: Rows,
    ) -> CalibrationSamples {
        let mut samples = CalibrationSamples::new(self.muscles.len());
        // Folds are cut over the analysis windows' rows; history rows belong to none.
        let total: usize = self.trials.iter().map(|t| t.window().len()).sum();
        let mut start = 0;
        for (index, trial) in self.trials.iter().enumerate() {
            let excitations = model_excitations(trial, delay_s, dynamics);
            let decimate = decimation(&trial.time_s, self.config.residual_rate_hz);
            let window = trial.window();
            let length = window.len();
            let fold_range = |f: usize, k: usize| {
                let (a, b) = (f * total / k, (f + 1) * total / k);
                window.start + a.saturating_sub(start).min(length)
                    ..window.start + b.saturating_sub(start).min(length)
            };
            let ranges: Vec<std::ops::Range<usize>> = match rows {
                Rows::All => std::iter::once(window.clone()).collect(),
                Rows::Fold(f, k) => std::iter::once(fold_range(f, k)).collect(),
                Rows::AllBut(f, k) => {
                    let r = fold_range(f, k);
                    vec![window.start..r.start, r.end..window.end]
                }
            };
            for range in ranges.into_iter().filter(|r| !r.is_empty()) {
                append_samples(
                    &mut samples,
                    trial,
                    index as u32,
                    &excitations,
                    &self.geometry,
                    decimate,
                    Some(range),
                );
            }
            start += length;
        }
        samples
    }

    fn layout(
        &self,
        samples: &CalibrationSamples,
        prior_weight: f64,
    ) -> Result<ParameterLayout, String> {
        let mut layout = build_layout(self.nominal, self.muscles, self.config, 0.0)?;
        set_prior(&mut layout, prior_weight, samples.weight.iter().sum());
        Ok(layout)
    }

    /// Calibrates (one start, from `x0` or nominal) at every delay of the grid on `rows`,
    /// warm-starting each delay from the previous one; returns the best delay, its solution and
    /// the profile of mean squared residuals.
    fn delay_search(
        &self,
        settings: &Hyperparameters,
        rows: Rows,
    ) -> Result<(f64, StartResult, Vec<DelayPoint>), String> {
        let mut best: Option<(f64, StartResult, f64)> = None;
        let mut profile = Vec::new();
        let mut warm: Option<DVector<f64>> = None;
        let search = self.config.delay;
        let grid = search.grid();
        let mut k = 0;
        loop {
            // The grid, then on past its edge while the best delay is the last one tried.
            let delay_s = match grid.get(k) {
                Some(&d) => d,
                None => {
                    let last = search.min_s + k as f64 * search.step_s;
                    let at_edge = best.as_ref().is_some_and(|b| {
                        b.0 == profile.last().map_or(f64::NAN, |p: &DelayPoint| p.delay_s)
                    });
                    if !(at_edge && last <= search.limit_s + 1e-9) {
                        break;
                    }
                    last
                }
            };
            k += 1;
            let samples = self.samples(delay_s, &settings.dynamics, rows);
            let layout = self.layout(&samples, settings.prior_weight)?;
            if samples.len() <= layout.columns.len() {
                return Err(format!(
                    "{} samples for {} free parameters at delay {delay_s} s",
                    samples.len(),
                    layout.columns.len()
                ));
            }
            let (lower, upper) = layout.normalized_bounds();
            let x0 = warm
                .clone()
                .unwrap_or_else(|| DVector::from_element(layout.columns.len(), 1.0));
            let result = run_start(0, x0, &samples, &layout, self.config, &lower, &upper)?;
            let weight_sum: f64 = samples.weight.iter().sum();
            let data_cost = result.final_cost - layout.prior_cost(&result.normalized);
            let mse = 2.0 * data_cost / weight_sum;
            profile.push(DelayPoint {
                delay_s,
                mean_squared_residual: mse,
            });
            warm = Some(result.normalized.clone());
            // Compared per unit weight: a longer delay drops the trials' first rows.
            let objective = result.final_cost / weight_sum;
            if best.as_ref().is_none_or(|b| objective < b.2) {
                best = Some((delay_s, result, objective));
            }
        }
        let (delay_s, result, _) = best.ok_or("the delay grid is empty")?;
        Ok((delay_s, result, profile))
    }

    /// NRMSE (Eq. 14: RMSE over the range of the measured torque) of `x` on `rows`.
    fn nrmse(
        &self,
        x: &DVector<f64>,
        delay_s: f64,
        settings: &Hyperparameters,
        rows: Rows,
    ) -> Result<f64, String> {
        let samples = self.samples(delay_s, &settings.dynamics, rows);
        let layout = self.layout(&samples, settings.prior_weight)?;
        let problem = KneeCalibrationProblem::new(&samples, &layout, self.config.model);
        let model = problem.model_torque(x);
        let measured = &samples.measured_torque_nm;
        if measured.is_empty() {
            return Err("an empty cross-validation fold".into());
        }
        let squares: f64 = model
            .iter()
            .zip(measured)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let (lo, hi) = measured
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        Ok((squares / measured.len() as f64).sqrt() / (hi - lo))
    }

    /// These inputs under another configuration (a candidate C0 box).
    fn with_config<'c>(&'c self, config: &'c CalibrateConfig) -> SubjectInputs<'c> {
        SubjectInputs {
            trials: self.trials,
            muscles: self.muscles,
            geometry: self.geometry.clone(),
            nominal: self.nominal,
            config,
        }
    }

    /// The configuration with C0's box at `fraction` of the slack length (`None`: as is).
    fn boxed(&self, fraction: Option<f64>) -> CalibrateConfig {
        let mut config = self.config.clone();
        if fraction.is_some() {
            config.c0_slack_fraction = fraction;
        }
        config
    }

    /// Chooses the prior weight, the activation dynamics and C0's box by cross-validation
    /// (when the configuration lists more than one candidate), then the delay on all
    /// calibration rows.
    pub fn choose(&self) -> Result<(Timing, Vec<FoldScore>, Vec<DelayPoint>), String> {
        let config = self.config;
        let boxes: Vec<Option<f64>> = if config.selection.c0_slack_fractions.is_empty() {
            vec![config.c0_slack_fraction]
        } else {
            config
                .selection
                .c0_slack_fractions
                .iter()
                .map(|&f| Some(f))
                .collect()
        };
        let weights = if config.selection.prior_weights.is_empty() {
            vec![config.prior.weight]
        } else {
            config.selection.prior_weights.clone()
        };
        let dynamics_list = if config.selection.activation_dynamics.is_empty() {
            vec![config.activation_dynamics]
        } else {
            config.selection.activation_dynamics.clone()
        };
        let mut scores = Vec::new();
        let mut chosen = Hyperparameters {
            prior_weight: weights[0],
            dynamics: dynamics_list[0],
            c0_slack_fraction: boxes[0],
        };
        if weights.len() * dynamics_list.len() * boxes.len() > 1 {
            let k = config.selection.folds;
            let mut candidates = Vec::new();
            for &c0_slack_fraction in &boxes {
                let boxed = self.boxed(c0_slack_fraction);
                let inputs = self.with_config(&boxed);
                for &dynamics in &dynamics_list {
                    for &prior_weight in &weights {
                        let settings = Hyperparameters {
                            prior_weight,
                            dynamics,
                            c0_slack_fraction,
                        };
                        let mut folds = Vec::with_capacity(k);
                        for f in 0..k {
                            let (delay_s, fit, _) =
                                inputs.delay_search(&settings, Rows::AllBut(f, k))?;
                            let held_out = inputs.nrmse(
                                &fit.normalized,
                                delay_s,
                                &settings,
                                Rows::Fold(f, k),
                            )?;
                            folds.push(held_out);
                            scores.push(FoldScore {
                                settings,
                                fold: f,
                                delay_s,
                                held_out_nrmse: held_out,
                            });
                        }
                        candidates.push(Candidate {
                            settings,
                            fold_nrmse: folds,
                        });
                    }
                }
            }
            chosen = candidates[select(&candidates, config.selection.rule)].settings;
        }
        let boxed = self.boxed(chosen.c0_slack_fraction);
        let (delay_s, _, profile) = self.with_config(&boxed).delay_search(&chosen, Rows::All)?;
        let settings = Hyperparameters {
            c0_slack_fraction: boxed.c0_slack_fraction,
            ..chosen
        };
        Ok((Timing { delay_s, settings }, scores, profile))
    }

    /// The samples and layout of the final calibration under `timing`.
    pub fn final_problem(
        &self,
        timing: &Timing,
    ) -> Result<(CalibrationSamples, ParameterLayout), String> {
        let boxed = self.boxed(timing.settings.c0_slack_fraction);
        let inputs = self.with_config(&boxed);
        let samples = inputs.samples(timing.delay_s, &timing.settings.dynamics, Rows::All);
        let layout = inputs.layout(&samples, timing.settings.prior_weight)?;
        Ok((samples, layout))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(prior_weight: f64, fold_nrmse: [f64; 4]) -> Candidate {
        Candidate {
            settings: Hyperparameters {
                prior_weight,
                dynamics: ActivationDynamics::None,
                c0_slack_fraction: None,
            },
            fold_nrmse: fold_nrmse.to_vec(),
        }
    }

    #[test]
    fn the_one_standard_error_rule_keeps_the_heaviest_prior_within_reach_of_the_best() {
        // Means 0.1125, 0.115, 0.125, 0.15; the best's folds have a sample standard deviation
        // of 0.0155, so its standard error over four folds is 0.0078: λ = 0.1 is within
        // 0.1203, λ = 1 and 10 are not.
        let candidates = [
            candidate(0.01, [0.095, 0.105, 0.12, 0.13]),
            candidate(0.1, [0.10, 0.11, 0.12, 0.13]),
            candidate(1.0, [0.11, 0.12, 0.13, 0.14]),
            candidate(10.0, [0.14, 0.15, 0.15, 0.16]),
        ];
        assert_eq!(select(&candidates, SelectionRule::LowestMean), 0);
        assert_eq!(select(&candidates, SelectionRule::OneStandardError), 1);
        // A tighter best (standard error 0.0010) leaves only itself.
        let tight = [
            candidate(0.01, [0.110, 0.112, 0.113, 0.115]),
            candidate(0.1, [0.10, 0.11, 0.12, 0.13]),
        ];
        assert_eq!(select(&tight, SelectionRule::OneStandardError), 0);
        // Equal weights, two dynamics, both within 0.1191 of the best (0.11): the lower mean.
        let mut twins = [
            candidate(1.0, [0.115, 0.118, 0.118, 0.117]),
            candidate(1.0, [0.10, 0.11, 0.12, 0.13]),
            candidate(0.1, [0.09, 0.10, 0.12, 0.13]),
        ];
        twins[0].settings.dynamics = ActivationDynamics::SecondOrder {
            c1: -0.5,
            c2: -0.5,
            rate_hz: 100.0,
        };
        assert_eq!(select(&twins, SelectionRule::OneStandardError), 1);
        assert_eq!(select(&twins, SelectionRule::LowestMean), 2);
    }

    #[test]
    fn within_one_standard_error_a_heavier_prior_then_a_narrower_box_wins() {
        let boxed = |w: f64, b: f64, folds: [f64; 4]| {
            let mut c = candidate(w, folds);
            c.settings.c0_slack_fraction = Some(b);
            c
        };
        // Best: 0.15 at λ = 0.01 (mean 0.09, SE 0.0065). Within reach: 0.10 at λ = 0.01 and
        // 0.15 at λ = 0.1; the heavier prior wins over the narrower box.
        let candidates = [
            boxed(0.01, 0.05, [0.10, 0.11, 0.12, 0.13]),
            boxed(0.01, 0.10, [0.085, 0.09, 0.095, 0.10]),
            boxed(0.01, 0.15, [0.08, 0.085, 0.095, 0.10]),
            boxed(0.1, 0.15, [0.085, 0.09, 0.095, 0.10]),
        ];
        assert_eq!(select(&candidates, SelectionRule::LowestMean), 2);
        assert_eq!(select(&candidates, SelectionRule::OneStandardError), 3);
        // At equal priors the narrower of two boxes within reach.
        assert_eq!(select(&candidates[..3], SelectionRule::OneStandardError), 1);
    }
}
