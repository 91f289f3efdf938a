//! Trust-region reflective least squares for box constraints.
//!
//! # Method
//! Coleman & Li's affine scaling turns the box-constrained problem into an unconstrained-looking
//! one near the current point: with the scaling vector `v` (distance to the bound the gradient
//! points at, 1 where it points inside) and `D = diag(√v)`, the first-order conditions
//! `v ∘ ∇f = 0` are the ones of the scaled problem. Each iteration solves the trust-region
//! subproblem of the scaled Gauss–Newton model `½‖J·D·p̂ + r‖² + ½·p̂ᵀ·diag(∇f ∘ ∂v)·p̂`,
//! then keeps the step feasible by the best of three candidates (the step cut at the first
//! bound and stepped back by θ, its reflection off that bound, and the scaled steepest-descent
//! step), so that iterates approach active bounds without stalling on them.
//!
//! # References
//! - T. F. Coleman and Y. Li, "An interior trust region approach for nonlinear minimization
//!   subject to bounds", SIAM J. Optim. 6(2):418–445, 1996.
//! - M. A. Branch, T. F. Coleman and Y. Li, "A subspace, interior, and conjugate gradient method
//!   for large-scale bound-constrained minimization problems", SIAM J. Sci. Comput.
//!   21(1):1–23, 1999 (the reflective step selection).
//! - The variant of scipy's `least_squares(method='trf')` for small dense problems (its
//!   termination tests `ftol`, `xtol`, `gtol`, radius update and `x_scale='jac'` are mirrored
//!   here so that the two can be compared on the same problem).
//! - J. J. Moré and D. C. Sorensen 1983 for the subproblem (see [`super::subproblem`]).
//!
//! # Use
//! ```
//! use argmin::core::{Executor, State};
//! use emgpipe_calibrate::solver::{DenseProblem, TrustRegionReflective};
//! use nalgebra::{DMatrix, DVector};
//! // Rosenbrock in least-squares form, r = (10(x₂ − x₁²), 1 − x₁), with x₁ ≤ 0.5: the
//! // optimum moves onto the bound.
//! let problem = DenseProblem {
//!     residuals: |x: &DVector<f64>| DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]),
//!     jacobian: |x: &DVector<f64>| DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]),
//! };
//! let solver = TrustRegionReflective::new(
//!     DVector::from_vec(vec![-2.0, -2.0]),
//!     DVector::from_vec(vec![0.5, 2.0]),
//! )
//! .unwrap();
//! let result = Executor::new(problem, solver)
//!     .configure(|state| state.param(DVector::from_vec(vec![-1.2, 1.0])).max_iters(200))
//!     .run()
//!     .unwrap();
//! let x = result.state.get_best_param().unwrap();
//! assert!((x[0] - 0.5).abs() < 1e-8 && (x[1] - 0.25).abs() < 1e-6);
//! ```

use argmin::core::{
    ArgminError, Error, IterState, Problem, Solver, State, TerminationReason, TerminationStatus, KV,
};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::bounds::{
    coleman_li_scaling, in_bounds, step_to_bound, strictly_feasible, trust_region_exit,
};
use super::subproblem::Decomposed;
use super::{BoundedLeastSquares, NormalEquations};

/// The argmin state the solver runs on: parameters and gradient as vectors, `JᵀJ` as the
/// Hessian approximation, cost in f64.
pub type TrfState = IterState<DVector<f64>, DVector<f64>, (), DMatrix<f64>, (), f64>;

/// One accepted (or final) iteration, for the convergence trace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceRow {
    /// The iteration (0 for the starting point).
    pub iteration: u64,
    /// The cost after it.
    pub cost: f64,
    /// ‖Δx‖ of the accepted step (0 for the starting point).
    pub step_norm: f64,
    /// Trust-region radius Δ after the iteration, in scaled variables.
    pub radius: f64,
    /// ‖v ∘ ∇f‖_∞, the first-order optimality measure of Coleman & Li.
    pub gradient_norm: f64,
    /// Cost evaluations so far (the starting point's included).
    pub evaluations: u64,
}

/// Trust-region reflective method for `min ½‖r(x)‖²`, `lower ≤ x ≤ upper`; see the module
/// documentation for the method and its references.
#[derive(Debug, Clone)]
pub struct TrustRegionReflective {
    lower: DVector<f64>,
    upper: DVector<f64>,
    cost_tolerance: f64,
    step_tolerance: f64,
    gradient_tolerance: f64,
    jacobian_scaling: bool,
    jacobian_at_trial_points: bool,
    jacobian_evaluations: u64,
    initial_radius: Option<f64>,
    max_evaluations: u64,
    radius: f64,
    scale_inverse: DVector<f64>,
    equations: Option<NormalEquations>,
    evaluations: u64,
    stop: Option<String>,
    trace: Vec<TraceRow>,
}

fn invalid(text: String) -> Error {
    ArgminError::InvalidParameter { text }.into()
}

impl TrustRegionReflective {
    /// A solver for the box `lower ≤ x ≤ upper` (infinite bounds allowed, `lower < upper`).
    /// Defaults: `ftol = xtol = gtol = 1e-8` and Jacobian column scaling, as scipy's
    /// `least_squares`; at most 100·(n + 1) cost evaluations.
    pub fn new(lower: DVector<f64>, upper: DVector<f64>) -> Result<Self, Error> {
        if lower.len() != upper.len() || lower.is_empty() {
            return Err(invalid(format!(
                "bounds have {} lower and {} upper entries",
                lower.len(),
                upper.len()
            )));
        }
        if let Some(i) = (0..lower.len())
            .find(|&i| lower[i].is_nan() || upper[i].is_nan() || lower[i] >= upper[i])
        {
            return Err(invalid(format!(
                "bound {i}: lower {} is not below upper {}",
                lower[i], upper[i]
            )));
        }
        let n = lower.len();
        Ok(Self {
            lower,
            upper,
            cost_tolerance: 1e-8,
            step_tolerance: 1e-8,
            gradient_tolerance: 1e-8,
            jacobian_scaling: true,
            jacobian_at_trial_points: true,
            jacobian_evaluations: 0,
            initial_radius: None,
            max_evaluations: 100 * (n as u64 + 1),
            radius: 0.0,
            scale_inverse: DVector::from_element(n, 1.0),
            equations: None,
            evaluations: 0,
            stop: None,
            trace: Vec::new(),
        })
    }

    fn tolerance(value: f64, name: &str) -> Result<f64, Error> {
        if value.is_finite() && value >= 0.0 {
            Ok(value)
        } else {
            Err(invalid(format!(
                "{name} must be finite and ≥ 0, got {value}"
            )))
        }
    }

    /// `ftol`: stop when the cost falls by less than `ftol·cost` in a step the model predicted
    /// well (ratio > 1/4).
    pub fn with_cost_tolerance(mut self, ftol: f64) -> Result<Self, Error> {
        self.cost_tolerance = Self::tolerance(ftol, "cost tolerance")?;
        Ok(self)
    }

    /// `xtol`: stop when `‖Δx‖ < xtol·(xtol + ‖x‖)`.
    pub fn with_step_tolerance(mut self, xtol: f64) -> Result<Self, Error> {
        self.step_tolerance = Self::tolerance(xtol, "step tolerance")?;
        Ok(self)
    }

    /// `gtol`: stop when `‖v ∘ ∇f‖_∞ < gtol`.
    pub fn with_gradient_tolerance(mut self, gtol: f64) -> Result<Self, Error> {
        self.gradient_tolerance = Self::tolerance(gtol, "gradient tolerance")?;
        Ok(self)
    }

    /// Scale variables by the Jacobian's column norms (scipy's `x_scale='jac'`), so that the
    /// trust region is round in the problem's own units. On by default.
    pub fn with_jacobian_scaling(mut self, on: bool) -> Self {
        self.jacobian_scaling = on;
        self
    }

    /// Evaluate the Jacobian (with the cost) at every trial point instead of the cost alone
    /// and the Jacobian only at accepted ones (scipy's order). Default on: most steps are
    /// accepted (35 of 38 on the calibration benchmark) and the model evaluation the two
    /// share is most of a Jacobian's work, so a separate cost pass is nearly all waste; a
    /// rejected step costs a Jacobian instead. Same iterates either way, up to the rounding of
    /// the cost's sum (the Jacobian pass sums (√w·r)², the cost pass w·r²).
    pub fn with_jacobian_at_trial_points(mut self, on: bool) -> Self {
        self.jacobian_at_trial_points = on;
        self
    }

    /// The first trust-region radius in scaled variables (default: scipy's `‖x₀ ∘ s⁻¹ / √v‖`).
    pub fn with_initial_radius(mut self, radius: f64) -> Result<Self, Error> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(invalid(format!(
                "initial radius must be finite and > 0, got {radius}"
            )));
        }
        self.initial_radius = Some(radius);
        Ok(self)
    }

    /// The budget of cost evaluations (each inner trial step is one).
    pub fn with_max_evaluations(mut self, evaluations: u64) -> Result<Self, Error> {
        if evaluations == 0 {
            return Err(invalid("max evaluations must be > 0".into()));
        }
        self.max_evaluations = evaluations;
        Ok(self)
    }

    /// The convergence trace: the starting point, then one row per outer iteration.
    pub fn trace(&self) -> &[TraceRow] {
        &self.trace
    }

    /// The normal equations at the last accepted point (for standard errors).
    pub fn final_equations(&self) -> Option<&NormalEquations> {
        self.equations.as_ref()
    }

    /// Jacobian (normal-equation) evaluations so far.
    pub fn jacobian_evaluations(&self) -> u64 {
        self.jacobian_evaluations
    }

    /// Cost evaluations so far.
    pub fn cost_evaluations(&self) -> u64 {
        self.evaluations
    }

    fn gradient_norm(&self, x: &DVector<f64>, gradient: &DVector<f64>) -> f64 {
        let (v, _) = coleman_li_scaling(x, gradient, &self.lower, &self.upper);
        gradient.component_mul(&v).amax()
    }

    fn update_scale(&mut self, gram: &DMatrix<f64>) {
        if !self.jacobian_scaling {
            return;
        }
        // Column norms of J are √diag(JᵀJ); like scipy, the scale only ever grows, which keeps
        // the trust region from swelling when a column fades.
        for i in 0..gram.nrows() {
            let norm = gram[(i, i)].max(0.0).sqrt();
            let norm = if norm > 0.0 { norm } else { 1.0 };
            self.scale_inverse[i] = self.scale_inverse[i].max(norm);
        }
    }
}

/// `gᵀs + ½·sᵀBs`, the model's change for the scaled step `s`.
fn model_change(b: &DMatrix<f64>, g: &DVector<f64>, s: &DVector<f64>) -> f64 {
    g.dot(s) + 0.5 * s.dot(&(b * s))
}

/// The minimum of `a·t² + b·t + c` over `[low, high]` and where it is.
fn minimize_on_interval(a: f64, b: f64, c: f64, low: f64, high: f64) -> (f64, f64) {
    let mut candidates = vec![low, high];
    if a > 0.0 {
        let vertex = -0.5 * b / a;
        if vertex > low && vertex < high {
            candidates.push(vertex);
        }
    }
    candidates
        .into_iter()
        .map(|t| (t, (a * t + b) * t + c))
        .fold((low, f64::INFINITY), |best, cur| {
            if cur.1 < best.1 {
                cur
            } else {
                best
            }
        })
}

/// The quadratic coefficients of the model along `s_hat` from `origin_hat` (scaled space).
fn along(
    b: &DMatrix<f64>,
    g: &DVector<f64>,
    s_hat: &DVector<f64>,
    origin_hat: Option<&DVector<f64>>,
) -> (f64, f64, f64) {
    let bs = b * s_hat;
    let a = 0.5 * s_hat.dot(&bs);
    let mut slope = g.dot(s_hat);
    let mut constant = 0.0;
    if let Some(o) = origin_hat {
        slope += o.dot(&bs);
        constant = model_change(b, g, o);
    }
    (a, slope, constant)
}

/// Everything the step selection needs about the current scaled model.
struct ScaledModel<'a> {
    x: &'a DVector<f64>,
    b: &'a DMatrix<f64>,
    g_hat: &'a DVector<f64>,
    d: &'a DVector<f64>,
    radius: f64,
    theta: f64,
    lower: &'a DVector<f64>,
    upper: &'a DVector<f64>,
}

impl ScaledModel<'_> {
    /// The feasible step (unscaled, scaled) and its predicted cost reduction, from the trust
    /// region step `p_hat`: the step itself if it stays in the box, otherwise the best of the
    /// cut-back step, its reflection and the scaled steepest-descent step.
    fn select(&self, p_hat: DVector<f64>) -> (DVector<f64>, DVector<f64>, f64) {
        let p = p_hat.component_mul(self.d);
        if in_bounds(&(self.x + &p), self.lower, self.upper) {
            let predicted = -model_change(self.b, self.g_hat, &p_hat);
            return (p, p_hat, predicted);
        }
        let (p_stride, hits) = step_to_bound(self.x, &p, self.lower, self.upper);
        // Reflection: the components that hit a bound change sign.
        let mut r_hat = p_hat.clone();
        for (i, &h) in hits.iter().enumerate() {
            if h != 0 {
                r_hat[i] = -r_hat[i];
            }
        }
        let r = r_hat.component_mul(self.d);
        let p_hat_cut = &p_hat * p_stride;
        let p_cut = &p * p_stride;
        let on_bound = self.x + &p_cut;

        let mut best_value = f64::INFINITY;
        let mut best: Option<(DVector<f64>, DVector<f64>)> = None;
        {
            let to_region = trust_region_exit(&p_hat_cut, &r_hat, self.radius);
            let (to_bound, _) = step_to_bound(&on_bound, &r, self.lower, self.upper);
            let reach = to_bound.min(to_region);
            if reach > 0.0 && reach.is_finite() {
                let high = if to_bound < to_region {
                    self.theta * to_bound
                } else {
                    to_region
                };
                // Leave the bound by at least a (1 − θ) share of the way in, so that the next
                // iterate is strictly interior.
                let low = ((1.0 - self.theta) * p_stride / reach).min(high);
                let (a, b, c) = along(self.b, self.g_hat, &r_hat, Some(&p_hat_cut));
                let (t, value) = minimize_on_interval(a, b, c, low, high);
                best_value = value;
                best = Some((&p_hat_cut + &r_hat * t, &p_cut + &r * t));
            }
        }
        let p_hat_back = &p_hat_cut * self.theta;
        let back_value = model_change(self.b, self.g_hat, &p_hat_back);
        if back_value < best_value {
            best_value = back_value;
            best = Some((p_hat_back.clone(), &p_cut * self.theta));
        }
        let descent_hat = -self.g_hat.clone();
        let descent = descent_hat.component_mul(self.d);
        let descent_norm = descent_hat.norm();
        if descent_norm > 0.0 {
            let to_region = self.radius / descent_norm;
            let (to_bound, _) = step_to_bound(self.x, &descent, self.lower, self.upper);
            let high = if to_bound < to_region {
                self.theta * to_bound
            } else {
                to_region
            };
            let (a, b, c) = along(self.b, self.g_hat, &descent_hat, None);
            let (t, value) = minimize_on_interval(a, b, c, 0.0, high);
            if value < best_value {
                best_value = value;
                best = Some((descent_hat * t, descent * t));
            }
        }
        let (step_hat, step) = best.unwrap_or_else(|| (p_hat_back, p_cut * self.theta));
        (step, step_hat, -best_value)
    }
}

impl<O: BoundedLeastSquares> Solver<O, TrfState> for TrustRegionReflective {
    fn name(&self) -> &str {
        "trust-region reflective"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        mut state: TrfState,
    ) -> Result<(TrfState, Option<KV>), Error> {
        let x0 = state.take_param().ok_or_else(|| {
            Error::from(ArgminError::NotInitialized {
                text: "trust-region reflective needs a starting point (state.param)".into(),
            })
        })?;
        if x0.len() != self.lower.len() {
            return Err(invalid(format!(
                "starting point has {} entries, the bounds {}",
                x0.len(),
                self.lower.len()
            )));
        }
        if !in_bounds(&x0, &self.lower, &self.upper) {
            return Err(invalid("the starting point is outside the bounds".into()));
        }
        let x = strictly_feasible(&x0, &self.lower, &self.upper);
        let equations = problem.problem("normal_equations", |p| p.normal_equations(&x))?;
        self.evaluations = 1;
        self.jacobian_evaluations = 1;
        if !equations.cost.is_finite() {
            return Err(invalid(format!(
                "the cost at the starting point is {}",
                equations.cost
            )));
        }
        self.scale_inverse = DVector::from_element(x.len(), 1.0);
        self.update_scale(&equations.gram);
        let (mut v, dv) = coleman_li_scaling(&x, &equations.gradient, &self.lower, &self.upper);
        for i in 0..v.len() {
            if dv[i] != 0.0 {
                v[i] *= self.scale_inverse[i];
            }
        }
        self.radius = self.initial_radius.unwrap_or_else(|| {
            let r = DVector::from_iterator(
                x.len(),
                (0..x.len()).map(|i| x[i] * self.scale_inverse[i] / v[i].sqrt()),
            )
            .norm();
            if r > 0.0 && r.is_finite() {
                r
            } else {
                1.0
            }
        });
        let gradient_norm = self.gradient_norm(&x, &equations.gradient);
        self.stop = (gradient_norm < self.gradient_tolerance)
            .then(|| "gradient tolerance (gtol) at the starting point".to_string());
        self.trace = vec![TraceRow {
            iteration: 0,
            cost: equations.cost,
            step_norm: 0.0,
            radius: self.radius,
            gradient_norm,
            evaluations: self.evaluations,
        }];
        let (cost, gradient, gram) = (
            equations.cost,
            equations.gradient.clone(),
            equations.gram.clone(),
        );
        self.equations = Some(equations);
        Ok((
            state.param(x).cost(cost).gradient(gradient).hessian(gram),
            None,
        ))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        mut state: TrfState,
    ) -> Result<(TrfState, Option<KV>), Error> {
        let x = state
            .take_param()
            .ok_or_else(|| invalid("state lost its parameters".into()))?;
        let equations = self
            .equations
            .clone()
            .ok_or_else(|| invalid("next_iter before init".into()))?;
        let cost = equations.cost;
        let g = &equations.gradient;
        let n = x.len();
        let (mut v, dv) = coleman_li_scaling(&x, g, &self.lower, &self.upper);
        let gradient_norm = g.component_mul(&v).amax();
        for i in 0..n {
            if dv[i] != 0.0 {
                v[i] *= self.scale_inverse[i];
            }
        }
        let scale = self.scale_inverse.map(|s| 1.0 / s);
        let d = v.map(f64::sqrt).component_mul(&scale);
        let diag_hat = g.component_mul(&dv).component_mul(&scale);
        let g_hat = d.component_mul(g);
        // B = D·JᵀJ·D + diag(∇f ∘ ∂v ∘ s): the scaled Gauss–Newton Hessian plus Coleman–Li's
        // term, which is ≥ 0 componentwise, so B stays positive semi-definite.
        let mut b = DMatrix::from_fn(n, n, |i, j| d[i] * equations.gram[(i, j)] * d[j]);
        for i in 0..n {
            b[(i, i)] += diag_hat[i];
        }
        let decomposed = Decomposed::new(&b);
        let theta = (1.0 - gradient_norm).max(0.995);

        let mut accepted: Option<(DVector<f64>, Option<NormalEquations>)> = None;
        let mut last_step_norm = 0.0;
        loop {
            if self.evaluations >= self.max_evaluations {
                self.stop = Some(format!(
                    "cost evaluation budget ({}) spent",
                    self.max_evaluations
                ));
                break;
            }
            if self.radius.is_nan() || self.radius <= f64::MIN_POSITIVE {
                self.stop = Some("trust region collapsed".into());
                break;
            }
            let (p_hat, _) = decomposed.step(&g_hat, self.radius);
            let model = ScaledModel {
                x: &x,
                b: &b,
                g_hat: &g_hat,
                d: &d,
                radius: self.radius,
                theta,
                lower: &self.lower,
                upper: &self.upper,
            };
            let (step, step_hat, predicted) = model.select(p_hat);
            let x_new = strictly_feasible(&(&x + &step), &self.lower, &self.upper);
            let (cost_new, equations_new) = if self.jacobian_at_trial_points {
                let equations =
                    problem.problem("normal_equations", |p| p.normal_equations(&x_new))?;
                self.jacobian_evaluations += 1;
                (equations.cost, Some(equations))
            } else {
                (problem.problem("cost", |p| p.cost(&x_new))?, None)
            };
            self.evaluations += 1;
            let step_hat_norm = step_hat.norm();
            if !cost_new.is_finite() {
                self.radius = 0.25 * step_hat_norm;
                continue;
            }
            let actual = cost - cost_new;
            let ratio = if predicted > 0.0 {
                actual / predicted
            } else if predicted == actual {
                1.0
            } else {
                0.0
            };
            let step_norm = step.norm();
            last_step_norm = step_norm;
            let mut radius_new = self.radius;
            if ratio < 0.25 {
                radius_new = 0.25 * step_hat_norm;
            } else if ratio > 0.75 && step_hat_norm > 0.95 * self.radius {
                radius_new *= 2.0;
            }
            let cost_converged = actual < self.cost_tolerance * cost && ratio > 0.25;
            let step_converged = step_norm < self.step_tolerance * (self.step_tolerance + x.norm());
            if cost_converged || step_converged {
                self.stop = Some(
                    if cost_converged {
                        "cost tolerance (ftol)"
                    } else {
                        "step tolerance (xtol)"
                    }
                    .into(),
                );
                if actual > 0.0 {
                    accepted = Some((x_new, equations_new));
                }
                break;
            }
            self.radius = radius_new;
            if actual > 0.0 {
                accepted = Some((x_new, equations_new));
                break;
            }
        }

        let x = match accepted {
            Some((x_new, known)) => {
                let equations = match known {
                    Some(equations) => equations,
                    None => {
                        self.jacobian_evaluations += 1;
                        problem.problem("normal_equations", |p| p.normal_equations(&x_new))?
                    }
                };
                self.update_scale(&equations.gram);
                self.equations = Some(equations);
                x_new
            }
            None => {
                last_step_norm = 0.0;
                x
            }
        };
        let equations = self.equations.as_ref().expect("set above");
        let gradient_norm_new = self.gradient_norm(&x, &equations.gradient);
        if self.stop.is_none() && gradient_norm_new < self.gradient_tolerance {
            self.stop = Some("gradient tolerance (gtol)".into());
        }
        self.trace.push(TraceRow {
            iteration: state.get_iter() + 1,
            cost: equations.cost,
            step_norm: last_step_norm,
            radius: self.radius,
            gradient_norm: gradient_norm_new,
            evaluations: self.evaluations,
        });
        Ok((
            state
                .param(x)
                .cost(equations.cost)
                .gradient(equations.gradient.clone())
                .hessian(equations.gram.clone()),
            None,
        ))
    }

    fn terminate(&mut self, _state: &TrfState) -> TerminationStatus {
        match &self.stop {
            Some(reason) => {
                TerminationStatus::Terminated(TerminationReason::SolverExit(reason.clone()))
            }
            None => TerminationStatus::NotTerminated,
        }
    }
}

#[cfg(test)]
#[path = "trf_tests.rs"]
mod tests;
