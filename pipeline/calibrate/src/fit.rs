//! One subject's calibration: parameter boxes, the seeded starts, the solver runs, and the
//! uncertainty of the winner. Pure: samples in, [`SubjectCalibration`] out.

use std::time::Instant;

use argmin::core::{Executor, State};
use emgpipe_model::{Muscle, MuscleParameters, ParameterSet};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{entry_matches, parameter_key, CalibrateConfig, StrengthTying};
use crate::identifiability::{gauss_newton_uncertainty, lag1_autocorrelation, Uncertainty};
use crate::problem::{CalibrationSamples, KneeCalibrationProblem, ParameterLayout};
use crate::solver::{TraceRow, TrustRegionReflective};

/// Activation shape A must stay inside (−3, 0) (paper 000, under Eq. 1), whatever the box says.
const SHAPE_LIMITS: (f64, f64) = (-3.0 + 1e-6, -1e-6);
const SHAPE_INDEX: usize = 3;
const FMAX_INDEX: usize = 0;
const C0_INDEX: usize = 4;

/// The boxes and columns of the 7·units parameters of `muscles` (each in `nominal`) for a
/// configuration. The prior's precisions are those of `config.prior`, for `weight_sum` = Σw of
/// the samples the layout will be fitted to.
pub fn build_layout(
    nominal: &ParameterSet,
    muscles: &[Muscle],
    config: &CalibrateConfig,
    weight_sum: f64,
) -> Result<ParameterLayout, String> {
    let records: Vec<&emgpipe_model::params::MuscleRecord> = muscles
        .iter()
        .map(|&m| {
            nominal.record(m).ok_or_else(|| {
                format!(
                    "the nominal parameter set {} has no {} (add it, or drop its channel)",
                    nominal.name,
                    m.name()
                )
            })
        })
        .collect::<Result<_, _>>()?;
    let nominal_values: Vec<f64> = records
        .iter()
        .flat_map(|r| r.parameters().to_array())
        .collect();
    let units = muscles.len();
    let mut lower = vec![0.0; 7 * units];
    let mut upper = vec![0.0; 7 * units];
    let mut free = Vec::new();
    for (u, &m) in muscles.iter().enumerate() {
        for k in 0..7 {
            let j = 7 * u + k;
            let value = nominal_values[j];
            let half = if k == C0_INDEX {
                config
                    .c0_slack_fraction
                    .map_or(config.bound_fraction * value.abs(), |f| {
                        f * records[u].tendon_slack_length_m
                    })
            } else {
                config.bound_fraction * value.abs()
            };
            let (mut lo, mut hi) = (value - half, value + half);
            if let Some((_, &[a, b])) = config
                .relative_bounds
                .iter()
                .find(|(entry, _)| entry_matches(entry, m, k))
            {
                (lo, hi) = ((value * a).min(value * b), (value * a).max(value * b));
            }
            if let Some((_, &[l, h])) = config
                .bounds
                .iter()
                .find(|(entry, _)| entry_matches(entry, m, k))
            {
                if !(l <= value && value <= h) {
                    return Err(format!(
                        "bounds of {}: [{l}, {h}] does not contain the nominal {value}",
                        parameter_key(m, k)
                    ));
                }
                (lo, hi) = (l, h);
            }
            if k == SHAPE_INDEX {
                lo = lo.max(SHAPE_LIMITS.0);
                hi = hi.min(SHAPE_LIMITS.1);
            }
            lower[j] = lo;
            upper[j] = hi;
            let fixed_by_config = config.fixed.iter().any(|e| entry_matches(e, m, k));
            // A zero nominal has an empty relative box and no normalized form.
            if !fixed_by_config && value != 0.0 && hi > lo {
                free.push(j);
            }
        }
    }
    let mut columns: Vec<Vec<usize>> = Vec::new();
    for &j in &free {
        let (u, k) = (j / 7, j % 7);
        if k == FMAX_INDEX && config.strength == StrengthTying::PerGroup {
            let group = muscles[u].strength_group();
            if let Some(column) = columns
                .iter_mut()
                .find(|c| c[0] % 7 == FMAX_INDEX && muscles[c[0] / 7].strength_group() == group)
            {
                column.push(j);
                // One factor moves them all, so they share the first member's relative box.
                let first = column[0];
                lower[j] = nominal_values[j] * lower[first] / nominal_values[first];
                upper[j] = nominal_values[j] * upper[first] / nominal_values[first];
                continue;
            }
        }
        columns.push(vec![j]);
    }
    let mut layout = ParameterLayout {
        muscles: muscles.to_vec(),
        nominal: nominal_values,
        lower,
        upper,
        prior_precision: vec![0.0; columns.len()],
        columns,
        tendon_slack_lengths_m: records.iter().map(|r| r.tendon_slack_length_m).collect(),
    };
    set_prior(&mut layout, config.prior.weight, weight_sum);
    Ok(layout)
}

/// The Gaussian prior of [`crate::config::PriorConfig`]: precision λ·Σw / s² per column, s a
/// quarter of its normalized box width.
pub fn set_prior(layout: &mut ParameterLayout, weight: f64, weight_sum: f64) {
    let (lower, upper) = layout.normalized_bounds();
    layout.prior_precision = (0..layout.columns.len())
        .map(|c| {
            let sd = 0.25 * (upper[c] - lower[c]);
            if weight > 0.0 && sd > 0.0 {
                weight * weight_sum / (sd * sd)
            } else {
                0.0
            }
        })
        .collect();
}

/// One solver run from one start.
#[derive(Debug, Clone, PartialEq)]
pub struct StartResult {
    /// Which start (0 is the nominal values).
    pub start: usize,
    /// Cost ½‖r‖² (prior included) at the start.
    pub initial_cost: f64,
    /// Cost at the solution.
    pub final_cost: f64,
    /// Unweighted torque RMSE at this start's solution.
    pub rmse_nm: f64,
    /// Solver iterations.
    pub iterations: u64,
    /// Cost evaluations.
    pub cost_evaluations: u64,
    /// Jacobian (normal equations) evaluations.
    pub jacobian_evaluations: u64,
    /// Why the solver stopped.
    pub termination: String,
    /// Wall time of this start [s].
    pub wall_time_s: f64,
    /// The solution in normalized free parameters.
    pub normalized: DVector<f64>,
    /// Cost and step per iteration.
    pub trace: Vec<TraceRow>,
}

/// One parameter's row of the calibration result.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterEstimate {
    /// The unit.
    pub muscle: Muscle,
    /// Position in `PARAMETER_NAMES`.
    pub index: usize,
    /// Nominal value, in physical units.
    pub nominal: f64,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// Calibrated value.
    pub fitted: f64,
    /// Whether the solver moved it (not held at nominal).
    pub free: bool,
    /// The solver column that moves it (shared by the units of a tied strength factor).
    pub column: Option<usize>,
    /// Within a millionth of its box's width of a bound.
    pub at_bound: bool,
    /// Physical units; None for fixed parameters, infinite for unidentifiable ones.
    pub standard_error: Option<f64>,
    /// Whether the data pin it down (standard error and correlations within the configured limits).
    pub identifiable: bool,
    /// Why a parameter is fixed or poorly identified, in words.
    pub note: Option<String>,
}

/// Distinct solver columns among `rows` (a strength factor shared by a group counts once).
pub fn distinct_columns<'a>(rows: impl IntoIterator<Item = &'a ParameterEstimate>) -> usize {
    let mut columns: Vec<usize> = rows.into_iter().filter_map(|p| p.column).collect();
    columns.sort_unstable();
    columns.dedup();
    columns.len()
}

/// Everything the calibration of one subject produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SubjectCalibration {
    /// The subject.
    pub subject_id: String,
    /// The calibration trials used.
    pub trials: Vec<String>,
    /// Residuals fitted.
    pub samples: usize,
    /// One result per start.
    pub starts: Vec<StartResult>,
    /// Index into `starts` of the lowest final cost.
    pub selected: usize,
    /// Every parameter of every unit.
    pub parameters: Vec<ParameterEstimate>,
    /// (parameter key, parameter key, correlation) for every pair of free parameters.
    pub correlations: Vec<(String, String, f64)>,
    /// Standard errors and correlations of the free parameters.
    pub uncertainty: Uncertainty,
    /// Unweighted RMSE of model against measured torque over the calibration samples.
    pub rmse_nm: f64,
    /// The model's units, in order, and their calibrated parameters.
    pub muscles: Vec<Muscle>,
    /// See `muscles`.
    pub fitted: Vec<MuscleParameters>,
    /// ½·Σ precision·(x̃ − 1)² of the selected start: the prior's share of its final cost.
    pub prior_cost: f64,
    /// The delay, activation dynamics and prior weight the samples were built and fitted with.
    pub timing: crate::search::Timing,
    /// The cross-validation scores that chose them (empty when nothing was chosen).
    pub cross_validation: Vec<crate::search::FoldScore>,
    /// The final delay search's profile (one point without a search).
    pub delay_profile: Vec<crate::search::DelayPoint>,
}

/// The name of solver column `c`: its parameter's key, or `<group>.max_isometric_force_n` for a
/// strength factor shared by a muscle group.
pub fn column_key(layout: &ParameterLayout, c: usize) -> String {
    let members = &layout.columns[c];
    let j = members[0];
    if members.len() > 1 {
        format!(
            "{}.{}",
            layout.muscles[j / 7].strength_group(),
            emgpipe_model::PARAMETER_NAMES[j % 7]
        )
    } else {
        parameter_key(layout.muscles[j / 7], j % 7)
    }
}

fn subject_seed(seed: u64, subject_id: &str) -> u64 {
    // FNV-1a of the id: stable across runs and platforms, unlike std's hasher.
    subject_id
        .bytes()
        .fold(seed ^ 0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
}

/// Calibrates one subject on its samples.
pub fn calibrate_subject(
    subject_id: &str,
    trials: Vec<String>,
    samples: &CalibrationSamples,
    layout: &ParameterLayout,
    config: &CalibrateConfig,
) -> Result<SubjectCalibration, String> {
    let n = layout.columns.len();
    if n == 0 {
        return Err("every parameter is fixed: nothing to calibrate".into());
    }
    if samples.len() <= n {
        return Err(format!(
            "{} calibration samples for {n} free parameters",
            samples.len()
        ));
    }
    let (lower, upper) = layout.normalized_bounds();
    let mut rng = ChaCha8Rng::seed_from_u64(subject_seed(config.seed, subject_id));
    let mut starts = Vec::with_capacity(config.starts);
    for start in 0..config.starts {
        let x0 = if start == 0 {
            DVector::from_element(n, 1.0)
        } else {
            DVector::from_iterator(n, (0..n).map(|c| rng.random_range(lower[c]..upper[c])))
        };
        starts.push(run_start(
            start, x0, samples, layout, config, &lower, &upper,
        )?);
    }
    let selected = (0..starts.len())
        .min_by(|&a, &b| starts[a].final_cost.total_cmp(&starts[b].final_cost))
        .expect("at least one start");
    let best = &starts[selected];
    let problem = KneeCalibrationProblem::new(samples, layout, config.model);
    let equations =
        crate::solver::BoundedLeastSquares::normal_equations(&problem, &best.normalized)
            .map_err(|e| e.to_string())?;
    let residuals = problem.residuals(&best.normalized);
    let rho = lag1_autocorrelation(&residuals, &samples.trial);
    // Identifiability is the data's: the prior's diagonal would make every parameter look
    // determined. So JᵀJ and the residual cost without it (a MAP fit's posterior would add it).
    let mut data_gram = equations.gram.clone();
    for (c, precision) in layout.prior_precision.iter().enumerate() {
        data_gram[(c, c)] -= precision;
    }
    let data_cost = equations.cost - layout.prior_cost(&best.normalized);
    let uncertainty = gauss_newton_uncertainty(&data_gram, data_cost, samples.len(), rho);
    let rmse_nm = best.rmse_nm;
    let physical = layout.physical(&best.normalized);
    let symmetric = scaling_symmetry(layout, &physical, &equations.gram);
    let parameters = estimates(
        layout,
        &physical,
        &best.normalized,
        &uncertainty,
        &symmetric,
        config,
    );
    let mut correlations = Vec::with_capacity(n * (n - 1) / 2);
    for a in 0..n {
        for b in (a + 1)..n {
            correlations.push((
                column_key(layout, a),
                column_key(layout, b),
                uncertainty.correlation[(a, b)],
            ));
        }
    }
    let fitted = (0..layout.units())
        .map(|m| MuscleParameters::from_array(std::array::from_fn(|k| physical[7 * m + k])))
        .collect();
    let prior_cost = layout.prior_cost(&best.normalized);
    Ok(SubjectCalibration {
        subject_id: subject_id.to_string(),
        trials,
        samples: samples.len(),
        starts,
        selected,
        parameters,
        correlations,
        uncertainty,
        rmse_nm,
        muscles: layout.muscles.clone(),
        fitted,
        prior_cost,
        timing: crate::search::Timing {
            delay_s: 0.0,
            settings: crate::search::Hyperparameters {
                prior_weight: config.prior.weight,
                dynamics: config.activation_dynamics,
                c0_slack_fraction: config.c0_slack_fraction,
            },
        },
        cross_validation: Vec::new(),
        delay_profile: Vec::new(),
    })
}

/// One solver run from `x0` (normalized columns).
pub fn run_start(
    start: usize,
    x0: DVector<f64>,
    samples: &CalibrationSamples,
    layout: &ParameterLayout,
    config: &CalibrateConfig,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
) -> Result<StartResult, String> {
    let s = &config.solver;
    let solver = TrustRegionReflective::new(lower.clone(), upper.clone())
        .and_then(|t| t.with_cost_tolerance(s.cost_tolerance))
        .and_then(|t| t.with_step_tolerance(s.step_tolerance))
        .and_then(|t| t.with_gradient_tolerance(s.gradient_tolerance))
        .map(|t| t.with_jacobian_scaling(s.jacobian_scaling))
        .map_err(|e| format!("solver settings: {e}"))?;
    let problem = KneeCalibrationProblem::new(samples, layout, config.model);
    let started = Instant::now();
    let result = Executor::new(problem, solver)
        .configure(|state| state.param(x0).max_iters(s.max_iterations))
        .run()
        .map_err(|e| format!("start {start}: {e}"))?;
    let wall_time_s = started.elapsed().as_secs_f64();
    let state = &result.state;
    let normalized = state
        .get_best_param()
        .cloned()
        .ok_or_else(|| format!("start {start}: the solver returned no parameters"))?;
    let trace = result.solver.trace().to_vec();
    let rmse_nm = unweighted_rmse(
        &KneeCalibrationProblem::new(samples, layout, config.model),
        &normalized,
    );
    Ok(StartResult {
        rmse_nm,
        start,
        initial_cost: trace.first().map_or(f64::NAN, |t| t.cost),
        final_cost: state.get_best_cost(),
        iterations: state.get_iter(),
        cost_evaluations: result.solver.cost_evaluations(),
        jacobian_evaluations: result
            .problem
            .counts
            .get("normal_equations")
            .copied()
            .unwrap_or(0),
        termination: state
            .get_termination_reason()
            .map(|r| match r {
                argmin::core::TerminationReason::SolverExit(text) => text.clone(),
                other => other.text().to_string(),
            })
            .unwrap_or_else(|| "not terminated".into()),
        wall_time_s,
        normalized,
        trace,
    })
}

/// RMSE of the model torque against the measured torque [N·m], without weights or prior.
pub fn unweighted_rmse(problem: &KneeCalibrationProblem, normalized: &DVector<f64>) -> f64 {
    let measured = &problem.samples.measured_torque_nm;
    let squares: f64 = problem
        .model_torque(normalized)
        .iter()
        .zip(measured)
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    (squares / measured.len() as f64).sqrt()
}

/// The parameters of the rigid-tendon scaling symmetry, in `PARAMETER_NAMES` positions:
/// Fmax, lo_m, C0, C1, C2.
pub const SYMMETRY_PARAMETERS: [usize; 5] = [0, 2, 4, 5, 6];

/// For each muscle, whether the model's exact scaling symmetry is free to act and lies in the
/// null space of `JᵀJ`.
///
/// With a rigid tendon of fixed slack length l_s, scaling the fiber-length quantities lo_m,
/// C0 − l_s, C1, C2 by λ and Fmax by 1/λ leaves every muscle's torque unchanged: the
/// normalized fiber length and velocity are ratios of lengths, the pennation width scales with
/// lo_m, and the moment arm's factor λ cancels Fmax's 1/λ. So the torque data determine only
/// Fmax·lo_m, C1/lo_m, C2/lo_m and (C0 − l_s)/lo_m of each muscle, not the five separately.
/// Fixing any one of the five (e.g. `fixed = ["lo_m"]`) removes the symmetry.
pub fn scaling_symmetry(
    layout: &ParameterLayout,
    physical: &[f64],
    gram: &nalgebra::DMatrix<f64>,
) -> Vec<bool> {
    (0..layout.units())
        .map(|m| {
            let columns: Vec<Option<usize>> = SYMMETRY_PARAMETERS
                .iter()
                .map(|&k| layout.column_of(7 * m + k))
                .collect();
            // A column shared with other units (a group's strength) cannot move this unit alone.
            if columns
                .iter()
                .any(|c| c.is_none_or(|c| layout.columns[c].len() > 1))
            {
                return false;
            }
            let p = |k: usize| physical[7 * m + k];
            let relative_change = [
                -p(0),
                p(2),
                p(4) - layout.tendon_slack_lengths_m[m],
                p(5),
                p(6),
            ];
            let mut delta = DVector::zeros(layout.columns.len());
            for (i, c) in columns.iter().enumerate() {
                let j = 7 * m + SYMMETRY_PARAMETERS[i];
                delta[c.expect("checked")] = relative_change[i] / layout.nominal[j];
            }
            let curvature = delta.dot(&(gram * &delta));
            let scale: f64 = (0..delta.len())
                .map(|i| delta[i] * delta[i] * gram[(i, i)])
                .sum();
            // J·δ vanishes up to rounding: its square is ~ε² of the columns' scale.
            scale > 0.0 && curvature <= 1e-12 * scale
        })
        .collect()
}

fn estimates(
    layout: &ParameterLayout,
    physical: &[f64],
    normalized: &DVector<f64>,
    uncertainty: &Uncertainty,
    symmetric: &[bool],
    config: &CalibrateConfig,
) -> Vec<ParameterEstimate> {
    let (lower_n, upper_n) = layout.normalized_bounds();
    let n = layout.columns.len();
    let mut rows = Vec::with_capacity(7 * layout.units());
    for (u, &m) in layout.muscles.iter().enumerate() {
        for k in 0..7 {
            let j = 7 * u + k;
            let column = layout.column_of(j);
            let mut row = ParameterEstimate {
                muscle: m,
                index: k,
                nominal: layout.nominal[j],
                lower: layout.lower[j],
                upper: layout.upper[j],
                fitted: physical[j],
                free: column.is_some(),
                column,
                at_bound: false,
                standard_error: None,
                identifiable: false,
                note: None,
            };
            let Some(c) = column else {
                row.note = Some(if layout.nominal[j] == 0.0 {
                    "fixed: nominal 0 has no relative box".into()
                } else {
                    "fixed by configuration".into()
                });
                rows.push(row);
                continue;
            };
            let width = upper_n[c] - lower_n[c];
            row.at_bound = (normalized[c] - lower_n[c]) <= 1e-6 * width
                || (upper_n[c] - normalized[c]) <= 1e-6 * width;
            let se = uncertainty.normalized_standard_error[c] * layout.nominal[j].abs();
            row.standard_error = Some(se);
            let half_width = 0.5 * (layout.upper[j] - layout.lower[j]);
            let mut reasons = Vec::new();
            if layout.columns[c].len() > 1 {
                reasons.push(format!(
                    "shared: the {} strength factor",
                    column_key(layout, c)
                ));
            }
            if symmetric[u] && SYMMETRY_PARAMETERS.contains(&k) {
                reasons.push(
                    "rigid-tendon scaling symmetry: only Fmax·lo_m, C1/lo_m, C2/lo_m and (C0 − l_s)/lo_m are determined"
                        .into(),
                );
            }
            if !se.is_finite() {
                reasons.push(format!(
                    "in the null space of JᵀJ ({:.0} % of it)",
                    100.0 * uncertainty.null_space_loading[c]
                ));
            } else if se > config.max_relative_standard_error * half_width {
                reasons.push(format!(
                    "standard error {se:.3e} is {:.0} % of the box half-width {half_width:.3e}",
                    100.0 * se / half_width
                ));
            }
            let partner = (0..n)
                .filter(|&o| o != c)
                .map(|o| (o, uncertainty.correlation[(c, o)]))
                .filter(|(_, r)| r.is_finite())
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
            if let Some((o, r)) = partner {
                if r.abs() > config.max_correlation {
                    reasons.push(format!(
                        "correlation {r:+.3} with {}",
                        column_key(layout, o)
                    ));
                }
            }
            // Being shared is information, not a flaw of identification.
            row.identifiable = reasons.iter().all(|r| r.starts_with("shared:"));
            if !reasons.is_empty() {
                row.note = Some(reasons.join("; "));
            }
            rows.push(row);
        }
    }
    rows
}
