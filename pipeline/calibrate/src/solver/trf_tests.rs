use argmin::core::{Executor, State, TerminationReason};
use nalgebra::{DMatrix, DVector};

use super::*;
use crate::solver::DenseProblem;

fn v(values: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(values)
}

type Dense = DenseProblem<fn(&DVector<f64>) -> DVector<f64>, fn(&DVector<f64>) -> DMatrix<f64>>;

fn rosenbrock() -> Dense {
    DenseProblem {
        residuals: |x| v(&[10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]),
        jacobian: |x| DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]),
    }
}

fn solve<O: BoundedLeastSquares>(
    problem: O,
    solver: TrustRegionReflective,
    x0: &[f64],
) -> (DVector<f64>, f64, TerminationReason, TrustRegionReflective) {
    let result = Executor::new(problem, solver)
        .configure(|s| s.param(v(x0)).max_iters(500))
        .run()
        .unwrap();
    let x = result.state.get_best_param().unwrap().clone();
    let cost = result.state.get_best_cost();
    let reason = result.state.get_termination_reason().unwrap().clone();
    (x, cost, reason, result.solver)
}

#[test]
fn unbounded_rosenbrock_reaches_its_minimum() {
    let inf = f64::INFINITY;
    let solver = TrustRegionReflective::new(v(&[-inf, -inf]), v(&[inf, inf])).unwrap();
    let (x, cost, reason, _) = solve(rosenbrock(), solver, &[-1.2, 1.0]);
    assert!(
        (x[0] - 1.0).abs() < 1e-7 && (x[1] - 1.0).abs() < 1e-7,
        "{x}"
    );
    assert!(cost < 1e-14, "{cost}");
    assert!(
        matches!(reason, TerminationReason::SolverExit(_)),
        "{reason:?}"
    );
}

#[test]
fn bounded_rosenbrock_matches_the_scipy_documentation() {
    // scipy.optimize.least_squares documentation, "bounded Rosenbrock" example:
    // least_squares(fun_rosenbrock, [2, 2], bounds=([-np.inf, 1.5], np.inf))
    // gives x = [1.22437075, 1.5] and cost 0.025213093946805685.
    let inf = f64::INFINITY;
    let solver = TrustRegionReflective::new(v(&[-inf, 1.5]), v(&[inf, inf])).unwrap();
    let (x, cost, _, solver) = solve(rosenbrock(), solver, &[2.0, 2.0]);
    assert!((x[0] - 1.22437075).abs() < 1e-7, "{x}");
    assert!((x[1] - 1.5).abs() < 1e-9, "{x}");
    assert!(
        (cost - 0.025213093946805685).abs() < 1e-9 * 0.0252,
        "{cost}"
    );
    // The trace starts at the starting point and its costs never increase.
    let trace = solver.trace();
    assert_eq!(trace[0].iteration, 0);
    assert!(trace.windows(2).all(|w| w[1].cost <= w[0].cost));
}

/// A linear least-squares problem `‖A·x − y‖` whose unconstrained optimum is outside the box:
/// the constrained optimum, found by enumerating the active sets, has two bounds active.
#[test]
fn linear_problem_with_active_bounds_finds_the_active_set_optimum() {
    let a = DMatrix::from_row_slice(
        4,
        3,
        &[1.0, 0.2, 0.0, 0.3, 1.0, 0.1, 0.0, 0.4, 1.0, 0.5, 0.5, 0.5],
    );
    let y = v(&[2.0, -1.5, -0.1, 0.3]);
    let (lower, upper) = (v(&[-0.5, -0.5, -0.5]), v(&[0.5, 0.5, 0.5]));
    // Reference: every assignment of each variable to {free, lower, upper}; solve the free
    // ones by least squares; keep the feasible candidate of least cost.
    let mut reference = (f64::INFINITY, v(&[0.0; 3]));
    for code in 0..27 {
        let states = [code % 3, (code / 3) % 3, code / 9];
        let free: Vec<usize> = (0..3).filter(|&i| states[i] == 0).collect();
        let mut x = DVector::from_iterator(
            3,
            (0..3).map(|i| match states[i] {
                1 => lower[i],
                2 => upper[i],
                _ => 0.0,
            }),
        );
        if !free.is_empty() {
            let af = DMatrix::from_fn(4, free.len(), |r, c| a[(r, free[c])]);
            let rhs = &y - &a * &x;
            let solution = af.svd(true, true).solve(&rhs, 1e-14).unwrap();
            for (c, &i) in free.iter().enumerate() {
                x[i] = solution[c];
            }
        }
        if (0..3).all(|i| x[i] >= lower[i] - 1e-12 && x[i] <= upper[i] + 1e-12) {
            let cost = 0.5 * (&a * &x - &y).norm_squared();
            if cost < reference.0 {
                reference = (cost, x);
            }
        }
    }
    let problem = DenseProblem {
        residuals: move |x: &DVector<f64>| &a * x - &y,
        jacobian: {
            let a = DMatrix::from_row_slice(
                4,
                3,
                &[1.0, 0.2, 0.0, 0.3, 1.0, 0.1, 0.0, 0.4, 1.0, 0.5, 0.5, 0.5],
            );
            move |_: &DVector<f64>| a.clone()
        },
    };
    let solver = TrustRegionReflective::new(lower.clone(), upper.clone())
        .unwrap()
        .with_cost_tolerance(1e-15)
        .unwrap()
        .with_step_tolerance(1e-15)
        .unwrap()
        .with_gradient_tolerance(1e-12)
        .unwrap();
    let (x, cost, _, _) = solve(problem, solver, &[0.0, 0.0, 0.0]);
    let active = (0..3)
        .filter(|&i| {
            (reference.1[i] - lower[i]).abs() < 1e-12 || (reference.1[i] - upper[i]).abs() < 1e-12
        })
        .count();
    assert_eq!(
        active, 2,
        "the reference should have two active bounds: {}",
        reference.1
    );
    assert!((&x - &reference.1).amax() < 1e-7, "{x} vs {}", reference.1);
    assert!(
        cost <= reference.0 * (1.0 + 1e-10),
        "{cost} vs {}",
        reference.0
    );
    // scipy.optimize.lsq_linear(A, y, bounds=(-0.5, 0.5), tol=1e-14) gives the same point:
    // x = [0.5, -0.5, 0.10714286], cost 1.9840178571428573.
    assert!(
        (reference.1[2] - 0.10714286).abs() < 1e-8
            && (reference.0 - 1.9840178571428573).abs() < 1e-12
    );
}

#[test]
fn rank_deficient_problem_converges_to_zero_cost() {
    // Both residuals depend on x₁ + x₂ only: JᵀJ has rank 1 everywhere.
    let problem = DenseProblem {
        residuals: |x: &DVector<f64>| {
            let s = x[0] + x[1];
            v(&[s * s - 4.0, 2.0 * (s - 2.0)])
        },
        jacobian: |x: &DVector<f64>| {
            let s = x[0] + x[1];
            DMatrix::from_row_slice(2, 2, &[2.0 * s, 2.0 * s, 2.0, 2.0])
        },
    };
    let solver = TrustRegionReflective::new(v(&[-5.0, -5.0]), v(&[5.0, 5.0])).unwrap();
    let (x, cost, _, _) = solve(problem, solver, &[0.3, 0.1]);
    assert!(cost < 1e-16, "{cost}");
    assert!((x[0] + x[1] - 2.0).abs() < 1e-8, "{x}");
}

#[test]
fn optimum_exactly_on_a_bound_is_approached_not_stalled() {
    // min ½(x − 3)² on [0, 1]: the optimum is the upper bound; a clamped Newton step would sit
    // on the bound with a non-zero gradient, the reflective method converges to it.
    let problem = DenseProblem {
        residuals: |x: &DVector<f64>| v(&[x[0] - 3.0, 0.1 * x[1]]),
        jacobian: |_: &DVector<f64>| DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.1]),
    };
    let solver = TrustRegionReflective::new(v(&[0.0, -1.0]), v(&[1.0, 1.0])).unwrap();
    let (x, _, _, _) = solve(problem, solver, &[0.2, 0.7]);
    assert!((x[0] - 1.0).abs() < 1e-7, "{x}");
    assert!(x[1].abs() < 1e-6, "{x}");
}

#[test]
fn builders_refuse_bad_settings() {
    let ok = || TrustRegionReflective::new(v(&[0.0]), v(&[1.0])).unwrap();
    assert!(TrustRegionReflective::new(v(&[1.0]), v(&[1.0])).is_err());
    assert!(TrustRegionReflective::new(v(&[f64::NAN]), v(&[1.0])).is_err());
    assert!(TrustRegionReflective::new(v(&[0.0, 0.0]), v(&[1.0])).is_err());
    assert!(ok().with_cost_tolerance(-1.0).is_err());
    assert!(ok().with_step_tolerance(f64::NAN).is_err());
    assert!(ok().with_gradient_tolerance(f64::INFINITY).is_err());
    assert!(ok().with_initial_radius(0.0).is_err());
    assert!(ok().with_max_evaluations(0).is_err());
}

#[test]
fn starting_point_outside_the_box_is_an_error_not_a_panic() {
    let solver = TrustRegionReflective::new(v(&[0.0, 0.0]), v(&[1.0, 1.0])).unwrap();
    let result = Executor::new(rosenbrock(), solver)
        .configure(|s| s.param(v(&[2.0, 0.5])))
        .run();
    assert!(result.is_err());
}

#[test]
fn evaluation_budget_is_a_termination_reason() {
    let inf = f64::INFINITY;
    let solver = TrustRegionReflective::new(v(&[-inf, -inf]), v(&[inf, inf]))
        .unwrap()
        .with_max_evaluations(3)
        .unwrap();
    let (_, _, reason, solver) = solve(rosenbrock(), solver, &[-1.2, 1.0]);
    assert_eq!(
        reason,
        TerminationReason::SolverExit("cost evaluation budget (3) spent".into())
    );
    assert!(solver.cost_evaluations() <= 3);
}

#[test]
fn jacobians_at_trial_points_leave_the_iterates_unchanged() {
    // r(x) = atan x from x = 2: the Gauss–Newton step −atan(x)·(1 + x²) overshoots to
    // x ≈ −3.5, so with a wide first trust region the first trial is rejected. The Dense
    // problem's cost and normal equations round identically, so both orders of evaluation
    // must walk the same path; the speculative one spends a Jacobian per rejected step and
    // saves the separate cost pass of every accepted one.
    let inf = f64::INFINITY;
    let atan = || -> Dense {
        DenseProblem {
            residuals: |x| v(&[x[0].atan()]),
            jacobian: |x| DMatrix::from_element(1, 1, 1.0 / (1.0 + x[0] * x[0])),
        }
    };
    let make = |speculative: bool| {
        TrustRegionReflective::new(v(&[-inf]), v(&[inf]))
            .unwrap()
            .with_initial_radius(1e3)
            .unwrap()
            .with_jacobian_at_trial_points(speculative)
    };
    let (x_scipy_order, cost_a, _, a) = solve(atan(), make(false), &[2.0]);
    let (x_speculative, cost_b, _, b) = solve(atan(), make(true), &[2.0]);
    assert!(x_speculative[0].abs() < 1e-6, "{x_speculative}");
    assert_eq!(x_scipy_order, x_speculative);
    assert_eq!(cost_a, cost_b);
    assert_eq!(a.trace(), b.trace());
    assert_eq!(a.cost_evaluations(), b.cost_evaluations());
    let rejected = a.cost_evaluations() - a.jacobian_evaluations();
    assert!(rejected > 0, "the path should include a rejected step");
    assert_eq!(b.jacobian_evaluations(), b.cost_evaluations());
}
