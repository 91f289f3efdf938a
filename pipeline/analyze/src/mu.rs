//! Structured singular values for the OFAC robustness constraints (paper 001 §3, §6).
//!
//! μ_Δ(M) = 1 / min{σ̄(Δ) : Δ ∈ Δ-structure, det(I − MΔ) = 0} (Doyle 1982; Packard & Doyle
//! 1993, "The complex structured singular value", Automatica 29). For the paper's uncertainty,
//! M_h^u = M̄(1 + p_M δ_M) and the like (Eq. 33), every μ the design needs has a closed form or
//! an exact one-dimensional search, because the perturbation enters the admittances only through
//! the scalar z = Σᵢ δᵢ qᵢ(jω), q = [M̄ p_M s², V̄ p_V s, Ḡ p_G] (the uncertainty weights times
//! the terms they perturb):
//!
//! - **robust stability** (Eq. 9): M₁₁ is rank one (Eq. 36, Eq. 37: M₁₁ᵃ = u·w/Dᵃ), and
//!   det(I − ΔM₁₁ᵃ) = 1 + Σ δᵢ cᵢ with cᵢ = qᵢ/Dᵃ. Complex δ: μ = Σ|cᵢ|. Real δ: μ =
//!   min over x ∈ ℝ of Σ|Re cᵢ + x·Im cᵢ| (the LP dual of min ‖δ‖∞ subject to Σδᵢcᵢ = −1;
//!   Chen, Fan & Nett 1994 treat the rank-one case), a convex piecewise-linear function whose
//!   minimum sits at one of its breakpoints;
//! - **robust performance** (Eq. 13): by the main-loop theorem, with the performance block Δ_f
//!   a complex scalar, μ_Δp(Mᵒ) = 1/k* with k* the smallest k at which either the unassisted
//!   loop can be made singular (k ≥ 1/μ(M₁₁ᵘ): Mᵒ₁₁ is block-triangular with M₁₁⁻ᵃ = 0) or
//!   k·max |F(kδ)| ≥ 1, F = W_p·(Dᵃ + Σδ′q)/(Dᵘ + Σδq) the perturbed Eq. 11 ratio over ‖δ‖ ≤ 1.
//!   The inner maximum is exact for each reading of Δ_p = blkdiag(Δ_h, Δ_h, Δ_f):
//!   the set of z is a disk of radius Σ|qᵢ| (complex δ) or a zonotope Σ[−1, 1]·qᵢ (real δ);
//!   with δ′ = δ (repeated: one human perturbs both copies) F is a Möbius map of z, whose
//!   maximum modulus over a disk is that of the image disk and over a polygon lies on an edge,
//!   where |F|² is a ratio of quadratics with a closed-form maximum; with δ′ independent of δ the
//!   maximum is the largest |Dᵃ + z′| over the set over the smallest |Dᵘ + z|. k* is then found by
//!   bisection: k·max|F| grows with k.
//!
//! The general bounds, [`upper_bound_d_scaling`] (σ̄(DMD⁻¹) minimized over diagonal D, an upper
//! bound for complex and hence real μ) and [`lower_bound_search`] (ρ(MΔ) maximized over Δ on the
//! structure's boundary, a lower bound), work on any matrix and structure; the tests hold the
//! exact values between them.

use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};

/// A complex number of f64.
pub type C64 = Complex<f64>;

/// Whether the δ's are real parameters or complex (dynamic) perturbations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Field {
    /// Real parametric perturbations.
    #[default]
    Real,
    /// Complex (dynamic) perturbations.
    Complex,
}

/// Whether the two Δ_h copies of Δ_p (Eq. 13) are one perturbation or two.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Copies {
    /// The same δ's in the unassisted and the assisted system (the same human).
    #[default]
    Repeated,
    /// Independent δ's, a larger set and so a larger μ.
    Independent,
}

/// One reading of the paper's Δ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UncertaintyReading {
    /// Real or complex.
    pub field: Field,
    /// Shared by the two copies or not.
    pub copies: Copies,
}

impl UncertaintyReading {
    /// `<field>_<copies>`, e.g. `complex_repeated`.
    pub fn name(&self) -> String {
        format!(
            "{}_{}",
            match self.field {
                Field::Real => "real",
                Field::Complex => "complex",
            },
            match self.copies {
                Copies::Repeated => "repeated",
                Copies::Independent => "independent",
            }
        )
    }

    /// The four readings.
    pub fn all() -> [UncertaintyReading; 4] {
        let r = |field, copies| UncertaintyReading { field, copies };
        [
            r(Field::Real, Copies::Repeated),
            r(Field::Real, Copies::Independent),
            r(Field::Complex, Copies::Repeated),
            r(Field::Complex, Copies::Independent),
        ]
    }
}

/// μ of the rank-one matrix whose determinant is det(I − ΔM) = 1 + Σ δᵢcᵢ, δᵢ independent.
pub fn rank_one(c: &[C64], field: Field) -> f64 {
    match field {
        Field::Complex => c.iter().map(|ci| ci.norm()).sum(),
        Field::Real => {
            let f = |x: f64| c.iter().map(|ci| (ci.re + x * ci.im).abs()).sum::<f64>();
            // The minimum of a convex piecewise-linear function is at a breakpoint (or, with no
            // imaginary parts, anywhere).
            let mut best = f(0.0);
            for ci in c {
                if ci.im != 0.0 {
                    best = best.min(f(-ci.re / ci.im));
                }
            }
            best
        }
    }
}

/// The set z = Σ δᵢ qᵢ ranges over at scale k.
#[derive(Debug, Clone)]
enum PerturbationSet {
    Disk {
        radius: f64,
    },
    /// A zonotope's corners in counter-clockwise order (its convex hull).
    Polygon(Vec<C64>),
}

fn perturbation_set(q: &[C64], k: f64, field: Field) -> PerturbationSet {
    match field {
        Field::Complex => PerturbationSet::Disk {
            radius: k * q.iter().map(|x| x.norm()).sum::<f64>(),
        },
        Field::Real => {
            let n = q.len();
            let corners: Vec<C64> = (0..1usize << n)
                .map(|mask| {
                    (0..n)
                        .map(|i| {
                            if mask >> i & 1 == 1 {
                                q[i] * k
                            } else {
                                -q[i] * k
                            }
                        })
                        .sum()
                })
                .collect();
            PerturbationSet::Polygon(convex_hull(corners))
        }
    }
}

/// Andrew's monotone chain; collinear points dropped.
fn convex_hull(mut p: Vec<C64>) -> Vec<C64> {
    p.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    p.dedup_by(|a, b| (*a - *b).norm() == 0.0);
    if p.len() < 3 {
        return p;
    }
    let cross = |o: C64, a: C64, b: C64| (a - o).re * (b - o).im - (a - o).im * (b - o).re;
    let mut hull: Vec<C64> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &C64>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &pt in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], pt) <= 0.0
            {
                hull.pop();
            }
            hull.push(pt);
        }
        hull.pop();
    }
    hull
}

fn edges(poly: &[C64]) -> impl Iterator<Item = (C64, C64)> + '_ {
    (0..poly.len()).map(move |i| (poly[i], poly[(i + 1) % poly.len()]))
}

/// Whether `point` is inside (or on) a counter-clockwise convex polygon.
fn contains(poly: &[C64], point: C64) -> bool {
    if poly.len() < 3 {
        return false;
    }
    edges(poly).all(|(a, b)| (b - a).re * (point - a).im - (b - a).im * (point - a).re >= 0.0)
}

fn distance_to_segment(p: C64, a: C64, b: C64) -> f64 {
    let e = b - a;
    let t = (((p - a) * e.conj()).re / e.norm_sqr().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    (p - (a + e * t)).norm()
}

/// min over z in the set of |c + z|.
fn min_modulus(c: C64, set: &PerturbationSet) -> f64 {
    match set {
        PerturbationSet::Disk { radius } => (c.norm() - radius).max(0.0),
        PerturbationSet::Polygon(poly) => {
            if contains(poly, -c) {
                0.0
            } else if poly.len() < 3 {
                poly.iter()
                    .map(|z| (c + z).norm())
                    .fold(f64::INFINITY, f64::min)
                    .min(if poly.len() == 2 {
                        distance_to_segment(-c, poly[0], poly[1])
                    } else {
                        f64::INFINITY
                    })
            } else {
                edges(poly)
                    .map(|(a, b)| distance_to_segment(-c, a, b))
                    .fold(f64::INFINITY, f64::min)
            }
        }
    }
}

/// max over z in the set of |c + z| (a convex function: at a corner, or across the disk).
fn max_modulus(c: C64, set: &PerturbationSet) -> f64 {
    match set {
        PerturbationSet::Disk { radius } => c.norm() + radius,
        PerturbationSet::Polygon(poly) => poly.iter().map(|z| (c + z).norm()).fold(0.0, f64::max),
    }
}

/// max over z in the set of |(a + z)/(b + z)|, the set not reaching −b.
fn max_mobius(a: C64, b: C64, set: &PerturbationSet) -> f64 {
    match set {
        PerturbationSet::Disk { radius } => {
            let r = *radius;
            let gap = b.norm_sqr() - r * r;
            if gap <= 0.0 {
                return f64::INFINITY;
            }
            // w = b + z over the disk |w − b| ≤ r; 1/w is the disk with centre b̄/gap and radius
            // r/gap; F = 1 + (a − b)/w.
            let c = a - b;
            let centre = C64::new(1.0, 0.0) + c * b.conj() / gap;
            let rad = c.norm() * r / gap;
            centre.norm() + rad
        }
        PerturbationSet::Polygon(poly) => {
            if contains(poly, -b) {
                return f64::INFINITY;
            }
            // The maximum modulus of an analytic function lies on the boundary; on an edge
            // z = z₀ + t·e, |F|² = (α₂t² + α₁t + α₀)/(β₂t² + β₁t + β₀), whose stationary points
            // solve a quadratic.
            let mut best: f64 = 0.0;
            for (z0, z1) in edges(poly) {
                let e = z1 - z0;
                let (u, v) = (a + z0, b + z0);
                let (a2, a1, a0) = (e.norm_sqr(), 2.0 * (u * e.conj()).re, u.norm_sqr());
                let (b2, b1, b0) = (e.norm_sqr(), 2.0 * (v * e.conj()).re, v.norm_sqr());
                // Evaluated directly: the expanded quadratics cancel catastrophically where the
                // edge passes close to −b, which is where the maximum is.
                let ratio = |t: f64| {
                    let r = (u + e * t).norm() / (v + e * t).norm();
                    if r.is_nan() {
                        f64::INFINITY
                    } else {
                        r
                    }
                };
                best = best.max(ratio(0.0)).max(ratio(1.0));
                let (qa, qb, qc) = (
                    a2 * b1 - a1 * b2,
                    2.0 * (a2 * b0 - a0 * b2),
                    a1 * b0 - a0 * b1,
                );
                // The point of the edge nearest −b, where |F| blows up as the set reaches the
                // pole: the closed-form stationary points lose it to cancellation there.
                let mut candidates =
                    vec![(-(v * e.conj()).re / e.norm_sqr().max(f64::MIN_POSITIVE))];
                // The roots of qa·t² + qb·t + qc by the cancellation-free form (Press et al.,
                // Numerical Recipes §5.6): q = −(qb + sign(qb)·√disc)/2, t = q/qa and qc/q.
                let disc = qb * qb - 4.0 * qa * qc;
                if disc >= 0.0 {
                    let q = -0.5 * (qb + qb.signum() * disc.sqrt());
                    if q != 0.0 {
                        candidates.push(qc / q);
                    }
                    if qa != 0.0 {
                        candidates.push(q / qa);
                    }
                }
                for t in candidates {
                    if (0.0..=1.0).contains(&t) {
                        best = best.max(ratio(t));
                    }
                }
            }
            best
        }
    }
}

/// The uncertain terms at one frequency: q (the weighted perturbation directions), the nominal
/// unassisted and assisted impedances Dᵘ(jω), Dᵃ(jω), and the performance weight W_p(jω).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UncertainPair {
    /// The weighted perturbation directions.
    pub q: [C64; 3],
    /// Dᵘ(jω), the unassisted impedance.
    pub unassisted: C64,
    /// Dᵃ(jω), the assisted impedance.
    pub assisted: C64,
    /// W_p(jω).
    pub performance_weight: C64,
}

impl UncertainPair {
    /// Eq. 9: μ of M₁₁ᵃ (rank one, exact).
    pub fn robust_stability(&self, field: Field) -> f64 {
        let c: Vec<C64> = self.q.iter().map(|qi| qi / self.assisted).collect();
        rank_one(&c, field)
    }

    /// μ of M₁₁ᵘ, the unassisted system's robust stability.
    pub fn unassisted_robust_stability(&self, field: Field) -> f64 {
        let c: Vec<C64> = self.q.iter().map(|qi| qi / self.unassisted).collect();
        rank_one(&c, field)
    }

    /// max over ‖δ‖∞ ≤ k of |F|, F = W_p (Dᵃ + Σδ′q)/(Dᵘ + Σδq).
    pub fn worst_performance(&self, k: f64, reading: UncertaintyReading) -> f64 {
        let set = perturbation_set(&self.q, k, reading.field);
        let ratio = match reading.copies {
            Copies::Repeated => max_mobius(self.assisted, self.unassisted, &set),
            Copies::Independent => {
                let below = min_modulus(self.unassisted, &set);
                if below == 0.0 {
                    f64::INFINITY
                } else {
                    max_modulus(self.assisted, &set) / below
                }
            }
        };
        self.performance_weight.norm() * ratio
    }

    /// Eq. 13: μ of Mᵒ with Δ_p = blkdiag(Δ_h, Δ_h, Δ_f), exact (see the module docs), to a
    /// relative 1e-10.
    pub fn robust_performance(&self, reading: UncertaintyReading) -> f64 {
        let mu_a = self.unassisted_robust_stability(reading.field);
        let k_a = if mu_a > 0.0 {
            1.0 / mu_a
        } else {
            f64::INFINITY
        };
        let g = |k: f64| k * self.worst_performance(k, reading);
        // k_b: the smallest k with g(k) ≥ 1, below k_a. g is evaluated just inside k_a, where
        // the set has not yet reached Dᵘ's zero (at k_a itself the touching point is decided by
        // rounding).
        let mut hi = if k_a.is_finite() {
            k_a * (1.0 - 1e-9)
        } else {
            1.0
        };
        while !k_a.is_finite() && g(hi) < 1.0 {
            hi *= 2.0;
            if hi > 1e12 {
                return 0.0;
            }
        }
        if g(hi) < 1.0 {
            return mu_a;
        }
        let (_, hi) = emgpipe_model::roots::bisect(0.0, hi, 200, 1e-12, |k| g(k) >= 1.0);
        (1.0 / hi).max(mu_a)
    }

    /// Eq. 12 built from Eq. 36 and Eq. 40: the 7×7 Mᵒ with inputs and outputs ordered
    /// [Δ_h copy 1 (M, V, G), Δ_h copy 2 (M, V, G), Δ_f].
    pub fn overall_matrix(&self, nominal: [f64; 3], p: C64, s: C64) -> DMatrix<C64> {
        let [m, v, g] = nominal;
        let du = self.unassisted;
        let da = self.assisted;
        let wp = self.performance_weight;
        let u = [s * s, s * v, C64::new(g, 0.0)]; // M₁₂ᵘ·Dᵘ
        let w = [-(p * m), -p, -p]; // M₂₁ᵘ·Dᵘ
        let r = [s * s * m, s * v, C64::new(g, 0.0)]; // M₁₂⁻ᵃ
        let pr = [p, p, p]; // M₂₁⁻ᵃ
        let mut mo = DMatrix::from_element(7, 7, C64::new(0.0, 0.0));
        for i in 0..3 {
            for j in 0..3 {
                mo[(i, j)] = u[i] * w[j] / du; // M₁₁ᵘ
                mo[(3 + i, j)] = r[i] * w[j] / du; // M₁₂⁻ᵃ M₂₁ᵘ
            }
            mo[(i, 6)] = u[i] / du; // M₁₂ᵘ
            mo[(3 + i, 6)] = r[i] / du; // M₁₂⁻ᵃ M₂₂ᵘ
            mo[(6, i)] = wp * da * w[i] / du; // W_p M₂₂⁻ᵃ M₂₁ᵘ
            mo[(6, 3 + i)] = wp * pr[i]; // W_p M₂₁⁻ᵃ
        }
        mo[(6, 6)] = wp * da / du;
        mo
    }
}

/// The block structure of a Δ for the generic bounds: `groups[i]` lists the indices of the
/// matrix rows/columns that share scalar δᵢ (a repeated scalar when longer than one).
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    /// `groups[i]`: the rows and columns that share δᵢ.
    pub groups: Vec<Vec<usize>>,
    /// `field[i]`: whether δᵢ is real or complex.
    pub field: Vec<Field>,
}

fn delta_matrix(n: usize, structure: &Structure, values: &[C64]) -> DMatrix<C64> {
    let mut d = DMatrix::from_element(n, n, C64::new(0.0, 0.0));
    for (g, v) in structure.groups.iter().zip(values) {
        for &i in g {
            d[(i, i)] = *v;
        }
    }
    d
}

fn spectral_radius(m: &DMatrix<C64>) -> f64 {
    m.clone()
        .eigenvalues()
        .map(|e| e.iter().map(|x| x.norm()).fold(0.0, f64::max))
        .unwrap_or_else(|| {
            // nalgebra's complex eigenvalues need a Schur form; fall back to the power method.
            let mut x = DMatrix::from_element(m.nrows(), 1, C64::new(1.0, 0.3));
            let mut r = 0.0;
            for _ in 0..500 {
                let y = m * &x;
                r = y.norm() / x.norm();
                x = &y / C64::new(y.norm().max(f64::MIN_POSITIVE), 0.0);
            }
            r
        })
}

/// A lower bound: the largest ρ(MΔ) (complex δ on the unit circle) or largest real eigenvalue
/// modulus of MΔ (real δ = ±1) found by coordinate-wise search from several starting points.
/// For complex δ μ = max ρ(MΔ) over the unit ball (Packard & Doyle 1993, Thm 6.3), for real δ
/// every real eigenvalue λ of MΔ makes Δ/λ destabilizing; any Δ tried is thus a lower bound.
pub fn lower_bound_search(m: &DMatrix<C64>, structure: &Structure, starts: usize) -> f64 {
    let n = m.nrows();
    let groups = structure.groups.len();
    let value = |angles: &[f64]| -> f64 {
        let values: Vec<C64> = angles
            .iter()
            .zip(&structure.field)
            .map(|(a, f)| match f {
                Field::Complex => C64::from_polar(1.0, *a),
                Field::Real => C64::new(if a.cos() >= 0.0 { 1.0 } else { -1.0 }, 0.0),
            })
            .collect();
        let md = m * delta_matrix(n, structure, &values);
        if structure.field.iter().all(|f| *f == Field::Complex) {
            spectral_radius(&md)
        } else {
            md.clone()
                .eigenvalues()
                .map(|e| {
                    e.iter()
                        .filter(|x| x.im.abs() <= 1e-9 * x.norm().max(1e-300))
                        .map(|x| x.re.abs())
                        .fold(0.0, f64::max)
                })
                .unwrap_or(0.0)
        }
    };
    let mut best = 0.0f64;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..starts.max(1) {
        let mut angles: Vec<f64> = (0..groups)
            .map(|_| uniform() * std::f64::consts::TAU)
            .collect();
        let found = compass_search(
            &mut angles,
            std::f64::consts::PI / 2.0,
            1e-6,
            value,
            |v, c| v > c,
        );
        best = best.max(found);
    }
    best
}

/// An upper bound: min over positive diagonal D (constant on each group) of σ̄(D M D⁻¹), by
/// coordinate search on log D. Valid for complex μ and so for real μ (μ_real ≤ μ_complex).
pub fn upper_bound_d_scaling(m: &DMatrix<C64>, structure: &Structure) -> f64 {
    let n = m.nrows();
    let sigma = |log_d: &[f64]| -> f64 {
        let mut d = vec![1.0; n];
        for (g, &ld) in structure.groups.iter().zip(log_d) {
            for &i in g {
                d[i] = ld.exp();
            }
        }
        let scaled = DMatrix::from_fn(n, n, |i, j| m[(i, j)] * (d[i] / d[j]));
        scaled
            .singular_values()
            .iter()
            .fold(0.0f64, |a, b| a.max(*b))
    };
    let mut log_d = vec![0.0; structure.groups.len()];
    compass_search(&mut log_d, 2.0, 1e-7, sigma, |v, c| v < c)
}

/// Compass (coordinate) search (Kolda, Lewis & Torczon 2003, "Optimization by direct search",
/// SIAM Review 45(3) §3): tries `x[g] ± step` for each coordinate in turn, keeps a move whose
/// value `improves` on the current one, halves the step after a sweep without a kept move, and
/// stops once the step is at most `min_step`. Returns the value at the final `x`. Derivative-free,
/// because σ̄ and the spectral radius are not smooth where eigenvalues or singular values cross.
fn compass_search(
    x: &mut [f64],
    mut step: f64,
    min_step: f64,
    value: impl Fn(&[f64]) -> f64,
    improves: impl Fn(f64, f64) -> bool,
) -> f64 {
    let mut current = value(x);
    while step > min_step {
        let mut improved = false;
        for g in 0..x.len() {
            for dir in [1.0, -1.0] {
                let old = x[g];
                x[g] = old + dir * step;
                let v = value(x);
                if improves(v, current) {
                    current = v;
                    improved = true;
                } else {
                    x[g] = old;
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    current
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(re: f64, im: f64) -> C64 {
        C64::new(re, im)
    }

    #[test]
    fn rank_one_by_hand() {
        // 1 + δ₁·0.5 + δ₂·0.5j: real δ can only cancel the real part (μ = 0.5); complex δ can
        // align both (μ = 1).
        let cs = [c(0.5, 0.0), c(0.0, 0.5)];
        assert!((rank_one(&cs, Field::Real) - 0.5).abs() < 1e-15);
        assert!((rank_one(&cs, Field::Complex) - 1.0).abs() < 1e-15);
        // A single non-real c: no real δ makes 1 + δc vanish.
        assert_eq!(rank_one(&[c(1.0, 1.0)], Field::Real), 0.0);
    }

    #[test]
    fn the_convex_hull_of_a_square_with_an_inner_point() {
        let hull = convex_hull(vec![
            c(0.0, 0.0),
            c(1.0, 0.0),
            c(1.0, 1.0),
            c(0.0, 1.0),
            c(0.5, 0.5),
        ]);
        assert_eq!(hull.len(), 4);
        assert!(contains(&hull, c(0.2, 0.7)));
        assert!(!contains(&hull, c(1.2, 0.7)));
    }
}
