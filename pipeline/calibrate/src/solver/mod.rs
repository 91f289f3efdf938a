//! Bounded nonlinear least squares: [`TrustRegionReflective`], an argmin [`Solver`] for
//! `min ½‖r(x)‖²` subject to `lower ≤ x ≤ upper`.
//!
//! argmin 0.11 has Gauss–Newton and trust-region methods but none that respects bounds, and
//! clamping an unconstrained step stalls at the bounds, so the method is written here. The
//! problem hands the solver the normal equations (`JᵀJ`, `Jᵀr`, cost) rather than the m×n
//! Jacobian: the calibration problem accumulates them chunk by chunk in parallel, and every
//! step of the method can be expressed with `JᵀJ` alone. The price is the squared condition
//! number of `JᵀJ`; Jacobian column scaling (on by default, scipy's `x_scale='jac'`) keeps the
//! relevant range well inside f64 for this problem.
//!
//! [`Solver`]: argmin::core::Solver

pub mod bounds;
pub mod subproblem;
mod trf;

use nalgebra::{DMatrix, DVector};

pub use trf::{TraceRow, TrfState, TrustRegionReflective};

/// `½‖r‖²`, `JᵀJ` and `Jᵀr` of a least-squares problem at one point.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalEquations {
    /// `½‖r‖²`.
    pub cost: f64,
    /// `JᵀJ`, n×n.
    pub gram: DMatrix<f64>,
    /// `Jᵀr`, the gradient of the cost.
    pub gradient: DVector<f64>,
    /// m, the number of residuals.
    pub residuals: usize,
}

/// A least-squares problem as the solver sees it.
pub trait BoundedLeastSquares {
    /// `½‖r(x)‖²`; a non-finite value tells the solver the point is unusable (it shrinks the
    /// trust region and tries again).
    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error>;
    /// The normal equations at `x`.
    fn normal_equations(&self, x: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error>;
}

/// A problem given by its residual vector and dense Jacobian: the form of small test problems
/// and of `scipy.optimize.least_squares`.
pub struct DenseProblem<R, J> {
    /// `x ↦ r(x)`.
    pub residuals: R,
    /// `x ↦ J(x)`, m×n.
    pub jacobian: J,
}

impl<R, J> BoundedLeastSquares for DenseProblem<R, J>
where
    R: Fn(&DVector<f64>) -> DVector<f64>,
    J: Fn(&DVector<f64>) -> DMatrix<f64>,
{
    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        Ok(0.5 * (self.residuals)(x).norm_squared())
    }

    fn normal_equations(&self, x: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let r = (self.residuals)(x);
        let j = (self.jacobian)(x);
        Ok(NormalEquations {
            cost: 0.5 * r.norm_squared(),
            gram: j.tr_mul(&j),
            gradient: j.tr_mul(&r),
            residuals: r.len(),
        })
    }
}
