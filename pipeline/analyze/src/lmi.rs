//! Quadratic stability of a polytope of state matrices (paper 000 §6.3, Eq. 24–27) as a linear
//! matrix inequality, solved by the interior-point SDP solver Clarabel (Goulart & Chen 2024,
//! "Clarabel: an interior-point solver for conic programs with quadratic objectives",
//! arXiv:2405.12762). MATLAB's `quadstab`, which the paper used, solves the same LMIs.
//!
//! The system ż = (Σ ξᵢAᵢ)·z, ξ in the simplex, is quadratically stable iff some P ≻ 0 has
//! AᵢᵀP + PAᵢ ≺ 0 at every vertex (Eq. 27; Boyd et al. 1994, "Linear Matrix Inequalities in
//! System and Control Theory", §5.1). The LMIs are homogeneous in P, so their strict
//! feasibility is that of
//!
//! ```text
//! minimize κ   subject to   P − I ⪰ 0,   κ·I − P ⪰ 0,   −(AᵢᵀP + PAᵢ)/‖Aᵢ‖ − I ⪰ 0  (every i)
//! ```
//!
//! (any strictly feasible P, scaled up, satisfies the first and third; κ* bounds the condition
//! number of the best P, and dividing by ‖Aᵢ‖ keeps the vertices comparable). Clarabel returns
//! either a P or a certificate of primal infeasibility (a dual ray: Z₀, Zᵢ ⪰ 0 with
//! Z₀ = Σᵢ (AᵢZᵢ + ZᵢAᵢᵀ)/‖Aᵢ‖ and trace Z₀ + Σ trace Zᵢ > 0, which no P can satisfy). The states are first
//! balanced by a diagonal similarity (Osborne 1960), which leaves feasibility unchanged but keeps
//! the SDP well scaled when the vertices' entries span six decades (K_c/I_e against B_h/I_h).
//! The answer is not taken on the solver's word: a P is reported feasible only when its
//! eigenvalues and those of −(AᵢᵀP + PAᵢ), computed afresh in the original coordinates, are all
//! positive.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, SymmetricEigen};

/// Why a polytope is or is not quadratically stable, with the evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticStabilityResult {
    /// A common P exists (checked by its eigenvalues, see the module docs).
    pub feasible: bool,
    /// κ*, the bound on the condition number of P the SDP reached (NaN: no P).
    pub condition_bound: f64,
    /// The solver proved infeasibility (a dual certificate).
    pub infeasibility_certificate: bool,
    /// The solver's status, as Clarabel names it.
    pub solver_status: String,
    /// P in the original coordinates (row-major), when the solver returned one.
    pub lyapunov_matrix: Option<DMatrix<f64>>,
    /// The smallest eigenvalue of P.
    pub min_eigenvalue_p: f64,
    /// The smallest eigenvalue of −(AᵢᵀP + PAᵢ) over the vertices.
    pub min_eigenvalue_lyapunov: f64,
    /// The largest real part of the vertices' eigenvalues (≥ 0: a vertex is not even stable,
    /// which alone proves infeasibility).
    pub max_vertex_real_part: f64,
}

/// The LMI feasibility test of Eq. 27. Built with validated `with_*` setters like the other
/// solvers of emgpipe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadraticStability {
    max_iterations: u32,
}

impl Default for QuadraticStability {
    fn default() -> Self {
        Self {
            max_iterations: 200,
        }
    }
}

impl QuadraticStability {
    /// With at most `iterations` solver iterations (≥ 1).
    pub fn with_max_iterations(mut self, iterations: u32) -> Result<Self, String> {
        if iterations == 0 {
            return Err("max iterations must be ≥ 1".into());
        }
        self.max_iterations = iterations;
        Ok(self)
    }

    /// Solves Eq. 27 for the vertices (all n×n, n ≥ 1).
    pub fn solve(&self, vertices: &[DMatrix<f64>]) -> Result<QuadraticStabilityResult, String> {
        let n = vertices.first().ok_or("no vertices")?.nrows();
        if vertices
            .iter()
            .any(|a| a.nrows() != n || a.ncols() != n || a.iter().any(|x| !x.is_finite()))
        {
            return Err("vertices must be finite square matrices of one size".into());
        }
        let max_vertex_real_part = vertices
            .iter()
            .flat_map(|a| {
                a.complex_eigenvalues()
                    .iter()
                    .map(|e| e.re)
                    .collect::<Vec<_>>()
            })
            .fold(f64::NEG_INFINITY, f64::max);
        let d = balancing(vertices);
        let scaled: Vec<DMatrix<f64>> = vertices
            .iter()
            .map(|a| DMatrix::from_fn(n, n, |i, j| a[(i, j)] * d[i] / d[j]))
            .collect();
        let (p_scaled, condition_bound, status, certificate) = self.sdp(&scaled)?;
        let lyapunov_matrix =
            p_scaled.map(|p| DMatrix::from_fn(n, n, |i, j| d[i] * p[(i, j)] * d[j]));
        let (min_eigenvalue_p, min_eigenvalue_lyapunov) = match &lyapunov_matrix {
            Some(p) => certify(p, vertices),
            None => (f64::NAN, f64::NAN),
        };
        let feasible = min_eigenvalue_p > 0.0 && min_eigenvalue_lyapunov > 0.0;
        Ok(QuadraticStabilityResult {
            feasible,
            condition_bound,
            infeasibility_certificate: certificate,
            solver_status: status,
            lyapunov_matrix,
            min_eigenvalue_p,
            min_eigenvalue_lyapunov,
            max_vertex_real_part,
        })
    }

    /// (P, κ*, status, infeasibility certified).
    #[allow(clippy::type_complexity)]
    fn sdp(
        &self,
        vertices: &[DMatrix<f64>],
    ) -> Result<(Option<DMatrix<f64>>, f64, String, bool), String> {
        let n = vertices[0].nrows();
        let nvec = n * (n + 1) / 2;
        let unknowns = nvec + 1; // the entries of P (upper triangle), then κ
        let basis: Vec<DMatrix<f64>> = (0..n)
            .flat_map(|j| (0..=j).map(move |i| (i, j)))
            .map(|(i, j)| {
                let mut e = DMatrix::zeros(n, n);
                e[(i, j)] = 1.0;
                e[(j, i)] = 1.0;
                e
            })
            .collect();
        let identity = DMatrix::<f64>::identity(n, n);
        let zero = DMatrix::<f64>::zeros(n, n);
        // Each block: M(x) = M0 + Σ x_k M_k ⪰ 0, written as s = b − A·x with s = svec(M(x)).
        let mut blocks: Vec<(DMatrix<f64>, Vec<DMatrix<f64>>)> = Vec::new();
        let mut block = |m0: DMatrix<f64>, mut mk: Vec<DMatrix<f64>>, kappa: DMatrix<f64>| {
            mk.push(kappa);
            blocks.push((m0, mk));
        };
        // P − I ⪰ 0
        block(-identity.clone(), basis.clone(), zero.clone());
        // κI − P ⪰ 0
        block(
            zero.clone(),
            basis.iter().map(|e| -e).collect(),
            identity.clone(),
        );
        // −(AᵀP + PA)/‖A‖ − I ⪰ 0
        for a in vertices {
            let scale = a.norm().max(f64::MIN_POSITIVE);
            block(
                -identity.clone(),
                basis
                    .iter()
                    .map(|e| -(a.transpose() * e + e * a) / scale)
                    .collect(),
                zero.clone(),
            );
        }
        let rows = blocks.len() * nvec;
        let mut dense = vec![vec![0.0; unknowns]; rows];
        let mut b = vec![0.0; rows];
        for (block, (m0, mk)) in blocks.iter().enumerate() {
            let offset = block * nvec;
            for (r, value) in svec(m0).into_iter().enumerate() {
                b[offset + r] = value;
            }
            for (k, m) in mk.iter().enumerate() {
                for (r, value) in svec(m).into_iter().enumerate() {
                    dense[offset + r][k] = -value;
                }
            }
        }
        let a = csc(&dense, unknowns);
        let p = CscMatrix::zeros((unknowns, unknowns));
        let mut q = vec![0.0; unknowns];
        q[nvec] = 1.0;
        let cones: Vec<SupportedConeT<f64>> = (0..blocks.len())
            .map(|_| SupportedConeT::PSDTriangleConeT(n))
            .collect();
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(self.max_iterations)
            .build()
            .map_err(|e| e.to_string())?;
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| format!("the SDP could not be set up: {e:?}"))?;
        solver.solve();
        let status = format!("{:?}", solver.solution.status);
        let certificate = matches!(
            solver.solution.status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        );
        let solved = matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        );
        if !solved {
            return Ok((None, f64::NAN, status, certificate));
        }
        let x = &solver.solution.x;
        let mut pm = DMatrix::zeros(n, n);
        for (k, e) in basis.iter().enumerate() {
            pm += e * x[k];
        }
        // (P is Σ x_k E_k exactly as the constraints saw it: its diagonal coordinates are half
        // the diagonal entries, E_ii = 2·e_i e_iᵀ.)
        Ok((Some(pm), x[nvec], status, false))
    }
}

/// Clarabel's scaled upper triangle, column by column, off-diagonals times √2.
fn svec(m: &DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut out = Vec::with_capacity(n * (n + 1) / 2);
    for j in 0..n {
        for i in 0..=j {
            out.push(if i == j {
                m[(i, j)]
            } else {
                m[(i, j)] * std::f64::consts::SQRT_2
            });
        }
    }
    out
}

fn csc(dense: &[Vec<f64>], cols: usize) -> CscMatrix<f64> {
    let rows = dense.len();
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in 0..cols {
        for (r, row) in dense.iter().enumerate() {
            if row[c] != 0.0 {
                rowval.push(r);
                nzval.push(row[c]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, cols, colptr, rowval, nzval)
}

/// Osborne's iteration on Σ|Aᵢ|: a diagonal d with d_i·a_ij/d_j having equal row and column
/// sums, so that no state dominates the SDP's numerics.
fn balancing(vertices: &[DMatrix<f64>]) -> Vec<f64> {
    let n = vertices[0].nrows();
    let sum = vertices
        .iter()
        .fold(DMatrix::<f64>::zeros(n, n), |acc, a| acc + a.abs());
    let mut d = vec![1.0; n];
    for _ in 0..50 {
        let mut changed = false;
        for k in 0..n {
            let (mut row, mut col) = (0.0, 0.0);
            for j in 0..n {
                if j != k {
                    row += sum[(k, j)] * d[k] / d[j];
                    col += sum[(j, k)] * d[j] / d[k];
                }
            }
            if row > 0.0 && col > 0.0 {
                let f = (col / row).sqrt();
                if (f - 1.0).abs() > 1e-3 {
                    d[k] *= f;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    d
}

/// (λ_min(P), min over vertices of λ_min(−(AᵢᵀP + PAᵢ))), from symmetric eigen-decompositions.
pub fn certify(p: &DMatrix<f64>, vertices: &[DMatrix<f64>]) -> (f64, f64) {
    let sym = |m: DMatrix<f64>| (m.clone() + m.transpose()) * 0.5;
    let min_eig = |m: DMatrix<f64>| SymmetricEigen::new(m).eigenvalues.min();
    let p_min = min_eig(sym(p.clone()));
    let lyap_min = vertices
        .iter()
        .map(|a| min_eig(sym(-(a.transpose() * p + p * a))))
        .fold(f64::INFINITY, f64::min);
    (p_min, lyap_min)
}

/// A periodic switch between two vertices that makes the state grow: the largest spectral
/// radius of the monodromy e^{A₂T₂}·e^{A₁T₁} over a log grid of dwell times. Quadratic stability
/// implies stability under every switching signal (Liberzon 2003, "Switching in Systems and
/// Control", §2.1), so a radius above 1 proves the LMIs infeasible without the SDP; below 1 it
/// proves nothing (a lower bound on the worst switching). Returns (radius, T₁, T₂).
pub fn periodic_switching_growth(
    a1: &nalgebra::Matrix4<f64>,
    a2: &nalgebra::Matrix4<f64>,
    min_dwell_s: f64,
    max_dwell_s: f64,
    points: usize,
) -> (f64, f64, f64) {
    // Dwell times beyond which e^{A·T} would overflow are left out (the exponential's scaling
    // and squaring does not terminate on an infinite norm): ‖A·T‖₁ ≤ 500 keeps every entry
    // below e^500. An unstable vertex grows within that span anyway.
    let norm = |a: &nalgebra::Matrix4<f64>| {
        (0..4)
            .map(|j| (0..4).map(|i| a[(i, j)].abs()).sum::<f64>())
            .fold(0.0, f64::max)
    };
    let limit = 500.0 / norm(a1).max(norm(a2)).max(f64::MIN_POSITIVE);
    let dwell: Vec<f64> = crate::poly::log_grid(min_dwell_s, max_dwell_s, points)
        .into_iter()
        .filter(|&t| t <= limit)
        .collect();
    if dwell.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let exp1: Vec<_> = dwell.iter().map(|&t| (a1 * t).exp()).collect();
    let exp2: Vec<_> = dwell.iter().map(|&t| (a2 * t).exp()).collect();
    let mut best = (0.0, dwell[0], dwell[0]);
    for (i, e1) in exp1.iter().enumerate() {
        for (j, e2) in exp2.iter().enumerate() {
            let r = (e2 * e1)
                .complex_eigenvalues()
                .iter()
                .map(|e| e.norm())
                .fold(0.0, f64::max);
            if r > best.0 {
                best = (r, dwell[i], dwell[j]);
            }
        }
    }
    best
}

/// The largest K_max in [k_min, k_limit] for which the polytope {A(K_c): K_c ∈ [k_min, K_max]}
/// is quadratically stable, by bisection in log K (feasibility is monotone: a sub-polytope of a
/// stable one is stable). `None` when even the single point k_min is not. The second value is
/// the test at the bracket's feasible end.
pub fn largest_stable_range(
    solver: &QuadraticStability,
    state_matrix: &dyn Fn(f64) -> DMatrix<f64>,
    k_min: f64,
    k_limit: f64,
    steps: usize,
) -> Result<Option<(f64, QuadraticStabilityResult)>, String> {
    let test = |k_max: f64| solver.solve(&[state_matrix(k_min), state_matrix(k_max)]);
    let at_min = test(k_min)?;
    if !at_min.feasible {
        return Ok(None);
    }
    let at_limit = test(k_limit)?;
    if at_limit.feasible {
        return Ok(Some((k_limit, at_limit)));
    }
    let (mut lo, mut hi) = (k_min.max(f64::MIN_POSITIVE).ln(), k_limit.ln());
    let mut best = (k_min, at_min);
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        let r = test(mid.exp())?;
        if r.feasible {
            lo = mid;
            best = (mid.exp(), r);
        } else {
            hi = mid;
        }
    }
    Ok(Some(best))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: &[&[f64]]) -> DMatrix<f64> {
        DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    #[test]
    fn stable_matrices_with_a_known_common_p_are_feasible() {
        // Both vertices are −I + skew: P = I gives AᵀP + PA = −2I for each.
        let a1 = m(&[&[-1.0, 3.0], &[-3.0, -1.0]]);
        let a2 = m(&[&[-1.0, -7.0], &[7.0, -1.0]]);
        let r = QuadraticStability::default().solve(&[a1, a2]).unwrap();
        assert!(r.feasible, "{r:?}");
        assert!(r.min_eigenvalue_p > 0.0 && r.min_eigenvalue_lyapunov > 0.0);
    }

    /// The midpoint example, switched: each vertex rotates the state a quarter turn while it
    /// stretches it along its unstable diagonal, so some periodic switch grows.
    #[test]
    fn switching_between_the_unstable_midpoint_vertices_grows() {
        let a1 = nalgebra::Matrix4::from_fn(|i, j| match (i, j) {
            (0, 0) | (1, 1) => -0.1,
            (0, 1) => 5.0,
            (1, 0) => -0.2,
            (2, 2) | (3, 3) => -1.0,
            _ => 0.0,
        });
        let a2 = nalgebra::Matrix4::from_fn(|i, j| match (i, j) {
            (0, 0) | (1, 1) => -0.1,
            (0, 1) => -0.2,
            (1, 0) => 5.0,
            (2, 2) | (3, 3) => -1.0,
            _ => 0.0,
        });
        let (r, _, _) = periodic_switching_growth(&a1, &a2, 0.01, 10.0, 60);
        assert!(r > 1.0, "{r}");
        // One vertex with itself: e^{A(T₁+T₂)} of a stable A contracts.
        let (r, _, _) = periodic_switching_growth(&a1, &a1, 0.01, 10.0, 30);
        assert!(r < 1.0, "{r}");
    }

    #[test]
    fn an_unstable_vertex_is_infeasible() {
        let a1 = m(&[&[-1.0, 0.0], &[0.0, -2.0]]);
        let a2 = m(&[&[0.5, 1.0], &[0.0, -1.0]]);
        let r = QuadraticStability::default().solve(&[a1, a2]).unwrap();
        assert!(!r.feasible, "{r:?}");
        assert!(r.max_vertex_real_part > 0.0);
        assert!(r.infeasibility_certificate, "{r:?}");
    }

    /// Two stable vertices whose convex combination is unstable: no common P can exist
    /// (the midpoint's eigenvalues have a positive real part), though each vertex alone is fine.
    #[test]
    fn stable_vertices_with_an_unstable_midpoint_are_infeasible() {
        let a1 = m(&[&[-0.1, 5.0], &[-0.2, -0.1]]);
        let a2 = m(&[&[-0.1, -0.2], &[5.0, -0.1]]);
        let mid = (&a1 + &a2) * 0.5;
        assert!(mid.complex_eigenvalues().iter().any(|e| e.re > 0.0));
        let r = QuadraticStability::default().solve(&[a1, a2]).unwrap();
        assert!(r.max_vertex_real_part < 0.0);
        assert!(!r.feasible && r.infeasibility_certificate, "{r:?}");
    }
}
