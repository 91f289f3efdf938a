//! The least-squares problem of paper 000 §3.1: model torque (Eq. 9 with Eq. 1–8 per muscle)
//! against the measured human torque τ̂_h (Eq. 13) over the calibration samples.
//!
//! The solver works in **normalized parameters** `x̃ = p / p_nominal` (so every free parameter
//! is 1 at nominal and its ±10 % box is [0.9, 1.1]): Fmax (~10³ N) and C2 (~10⁻² m/rad) differ
//! by five orders of magnitude, and the normalization makes the trust region and the
//! tolerances mean the same for all of them.
//!
//! The Jacobian uses the model's structure: a muscle's seven parameters enter the torque only
//! through that muscle's own τ_i, so each sample needs six 7-component gradients
//! ([`rigid_tendon_flexion_torque_gradient`], the chain rule by hand, held in the model crate's
//! tests to the exact dual-number derivative of [`rigid_tendon_flexion_torque`]), not a
//! 42-component one. The
//! Jacobian is never held whole: rows are formed in chunks of [`CHUNK`] samples, each chunk's
//! `JᵀJ` and `Jᵀr` are accumulated in parallel, and the partial sums are added in chunk order,
//! so the result does not depend on the thread count.

use emgpipe_model::{
    rigid_tendon_flexion_torque, rigid_tendon_flexion_torque_gradient_with, GeometryOffset,
    GradientConstants, ModelOptions, Muscle, MuscleGroup,
};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::solver::{BoundedLeastSquares, NormalEquations};

/// Samples per parallel work item: large enough for an efficient `JᵀJ` product, small enough
/// that the chunk's rows (CHUNK × 70 f64 = 560 kB for ten units) stay in cache.
pub const CHUNK: usize = 1024;

/// The calibration samples of one subject, column-wise; per-unit inputs sample-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CalibrationSamples {
    /// Units per sample (the model's muscles, in [`ParameterLayout::muscles`] order).
    pub units: usize,
    /// u_i(t): `excitations[units·i + m]`, after any delay and activation dynamics.
    pub excitations: Vec<f64>,
    /// What the fixed multi-joint terms of Eq. 6 add at each sample, same layout; empty when
    /// every unit has the paper's knee-only form.
    pub offsets: Vec<GeometryOffset>,
    pub knee_angle_rad: Vec<f64>,
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// τ̂_h, the measured human torque (flexion positive).
    pub measured_torque_nm: Vec<f64>,
    /// Residual weight (the trial's), squared-residual scale.
    pub weight: Vec<f64>,
    /// Index of the sample's trial in the subject's list of calibration trials.
    pub trial: Vec<u32>,
}

impl CalibrationSamples {
    pub fn new(units: usize) -> Self {
        Self {
            units,
            ..Self::default()
        }
    }

    pub fn len(&self) -> usize {
        self.measured_torque_nm.len()
    }

    pub fn is_empty(&self) -> bool {
        self.measured_torque_nm.is_empty()
    }

    /// Sample `i`'s excitations, one per unit.
    pub fn excitations_at(&self, i: usize) -> &[f64] {
        &self.excitations[self.units * i..self.units * (i + 1)]
    }

    /// The geometry offset of unit `m` at sample `i`.
    pub fn offset(&self, i: usize, m: usize) -> GeometryOffset {
        if self.offsets.is_empty() {
            GeometryOffset::NONE
        } else {
            self.offsets[self.units * i + m]
        }
    }

    /// Appends one sample; `offsets` empty for the paper's form (then it must stay so).
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        excitations: &[f64],
        offsets: &[GeometryOffset],
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
        measured_torque_nm: f64,
        weight: f64,
        trial: u32,
    ) {
        debug_assert_eq!(excitations.len(), self.units);
        self.excitations.extend_from_slice(excitations);
        self.offsets.extend_from_slice(offsets);
        self.knee_angle_rad.push(knee_angle_rad);
        self.knee_velocity_rad_per_s.push(knee_velocity_rad_per_s);
        self.measured_torque_nm.push(measured_torque_nm);
        self.weight.push(weight);
        self.trial.push(trial);
    }
}

/// Where the 7·units parameters stand: nominal values, boxes, which are free, and how the
/// solver's columns move them.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterLayout {
    /// The model's units, in order.
    pub muscles: Vec<Muscle>,
    /// Muscle-major: index `7·unit + k` with k in `PARAMETER_NAMES` order.
    pub nominal: Vec<f64>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// The solver's columns: each moves the parameters it lists by one common factor of their
    /// nominal values (one parameter, or e.g. a muscle group's Fmax as one strength factor).
    pub columns: Vec<Vec<usize>>,
    pub tendon_slack_lengths_m: Vec<f64>,
    /// Precision of the Gaussian prior on each column's normalized value (mean 1, the nominal;
    /// 0 without a prior), in cost units: the cost gains ½·Σ precision·(x̃ − 1)².
    pub prior_precision: Vec<f64>,
}

impl ParameterLayout {
    pub fn units(&self) -> usize {
        self.muscles.len()
    }

    /// The column that moves parameter `j`, if it is free.
    pub fn column_of(&self, j: usize) -> Option<usize> {
        self.columns.iter().position(|c| c.contains(&j))
    }

    /// Physical parameters for normalized column values `x̃` (fixed ones at nominal).
    pub fn physical(&self, normalized_free: &DVector<f64>) -> Vec<f64> {
        let mut p = self.nominal.clone();
        for (column, members) in self.columns.iter().enumerate() {
            for &j in members {
                p[j] = self.nominal[j] * normalized_free[column];
            }
        }
        p
    }

    /// The columns' boxes in normalized units (members of a column share one relative box).
    pub fn normalized_bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let pairs: Vec<(f64, f64)> = self
            .columns
            .iter()
            .map(|members| {
                let j = members[0];
                let (a, b) = (
                    self.lower[j] / self.nominal[j],
                    self.upper[j] / self.nominal[j],
                );
                (a.min(b), a.max(b))
            })
            .collect();
        (
            DVector::from_iterator(pairs.len(), pairs.iter().map(|p| p.0)),
            DVector::from_iterator(pairs.len(), pairs.iter().map(|p| p.1)),
        )
    }

    /// ½·Σ precision·(x̃ − 1)², the prior's part of the cost.
    pub fn prior_cost(&self, normalized_free: &DVector<f64>) -> f64 {
        0.5 * self
            .prior_precision
            .iter()
            .zip(normalized_free.iter())
            .map(|(p, x)| p * (x - 1.0) * (x - 1.0))
            .sum::<f64>()
    }
}

/// The problem handed to the solver.
pub struct KneeCalibrationProblem<'a> {
    pub samples: &'a CalibrationSamples,
    pub layout: &'a ParameterLayout,
    pub options: ModelOptions,
    /// For each unit: (k, column) of its free parameters.
    columns: Vec<Vec<(usize, usize)>>,
    groups: Vec<MuscleGroup>,
}

fn muscle_parameters<T: Copy>(p: &[T], unit: usize) -> [T; 7] {
    std::array::from_fn(|k| p[7 * unit + k])
}

impl<'a> KneeCalibrationProblem<'a> {
    pub fn new(
        samples: &'a CalibrationSamples,
        layout: &'a ParameterLayout,
        options: ModelOptions,
    ) -> Self {
        assert_eq!(
            samples.units,
            layout.units(),
            "samples and layout must have the same units"
        );
        let mut columns: Vec<Vec<(usize, usize)>> = vec![Vec::new(); layout.units()];
        for (column, members) in layout.columns.iter().enumerate() {
            for &j in members {
                columns[j / 7].push((j % 7, column));
            }
        }
        Self {
            samples,
            layout,
            options,
            columns,
            groups: layout.muscles.iter().map(|m| m.group()).collect(),
        }
    }

    /// Model torque (Eq. 9) at sample `i` for physical parameters `p`.
    fn torque_at(&self, p: &[f64], i: usize) -> f64 {
        let s = self.samples;
        let u = s.excitations_at(i);
        let (mut flexor, mut extensor) = (0.0, 0.0);
        for (m, group) in self.groups.iter().enumerate() {
            let tau = rigid_tendon_flexion_torque(
                &muscle_parameters(p, m),
                self.layout.tendon_slack_lengths_m[m],
                &self.options,
                u[m],
                s.knee_angle_rad[i],
                s.knee_velocity_rad_per_s[i],
                s.offset(i, m),
            );
            match group {
                MuscleGroup::Flexor => flexor += tau,
                MuscleGroup::Extensor => extensor += tau,
            }
        }
        // Eq. 9: τ = |Σ flexor τ_i| − |Σ extensor τ_i|.
        flexor.abs() - extensor.abs()
    }

    /// Model torque of every sample.
    pub fn model_torque(&self, normalized_free: &DVector<f64>) -> Vec<f64> {
        let p = self.layout.physical(normalized_free);
        (0..self.samples.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|i| self.torque_at(&p, i))
            .collect()
    }

    /// Weighted residuals `√w·(τ_model − τ̂_h)` (the data term; the prior is not a residual here).
    pub fn residuals(&self, normalized_free: &DVector<f64>) -> Vec<f64> {
        let s = self.samples;
        self.model_torque(normalized_free)
            .into_iter()
            .enumerate()
            .map(|(i, tau)| s.weight[i].sqrt() * (tau - s.measured_torque_nm[i]))
            .collect()
    }

    /// Rows `start..end` of the Jacobian (w.r.t. the normalized free parameters) and of the
    /// residual vector.
    pub fn jacobian_rows(
        &self,
        normalized_free: &DVector<f64>,
        start: usize,
        end: usize,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.layout.columns.len();
        let mut jacobian = DMatrix::zeros(end - start, n);
        let mut residual = DVector::zeros(end - start);
        self.for_each_row(normalized_free, start, end, |row, derivatives, r| {
            jacobian.row_mut(row).copy_from_slice(derivatives);
            residual[row] = r;
        });
        (jacobian, residual)
    }

    /// `JᵀJ`, `Jᵀr` and `rᵀr` over samples `start..end`, accumulated row by row in sample
    /// order. Written out rather than handed to a BLAS-style gemm: matrixmultiply picks its
    /// kernel (FMA or not, block order) by CPU, which would make the calibration's last bits,
    /// and along flat valleys its iteration path, depend on the machine. Here every machine
    /// does the same operations in the same order.
    fn chunk_equations(
        &self,
        normalized_free: &DVector<f64>,
        start: usize,
        end: usize,
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (detected).
            return unsafe { self.chunk_equations_avx2(normalized_free, start, end) };
        }
        self.chunk_equations_portable(normalized_free, start, end)
    }

    /// The same code compiled for AVX2: the seven derivative lanes of each muscle in 256-bit
    /// registers (measured 1.15× the baseline SSE2 build on the calibration benchmark; an
    /// AVX-512 build of the model was slower; the `JᵀJ` update picks AVX-512 on its own). Without FMA (Rust
    /// never contracts a·b + c), so the results are bit for bit those of the baseline build.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn chunk_equations_avx2(
        &self,
        normalized_free: &DVector<f64>,
        start: usize,
        end: usize,
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        self.chunk_equations_portable(normalized_free, start, end)
    }

    #[inline(always)]
    fn chunk_equations_portable(
        &self,
        normalized_free: &DVector<f64>,
        start: usize,
        end: usize,
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        let n = self.layout.columns.len();
        // Upper triangle, row-major with rows padded to a multiple of eight: row a holds
        // (a, a..n), contiguous for the update. Rows of J are added four at a time,
        // ((j₀ₐ·j₀ + j₁ₐ·j₁) + j₂ₐ·j₂) + j₃ₐ·j₃ per element, so each element of the triangle
        // is loaded and stored once per four samples.
        let stride = n.next_multiple_of(8);
        let mut upper = vec![0.0; stride * stride];
        let mut gradient = vec![0.0; n];
        let mut squares = 0.0;
        let mut block = vec![0.0; 4 * stride];
        let mut held = 0;
        let width = TriangleWidth::detect();
        self.for_each_row(normalized_free, start, end, |_, jacobian, r| {
            block[held * stride..held * stride + n].copy_from_slice(jacobian);
            held += 1;
            if held == 4 {
                add_rows(&mut upper, &block, (n, stride), 4, width);
                held = 0;
            }
            for (g, &j) in gradient.iter_mut().zip(jacobian) {
                *g += j * r;
            }
            squares += r * r;
        });
        add_rows(&mut upper, &block, (n, stride), held, width);
        let gram = DMatrix::from_fn(n, n, |i, j| upper[i.min(j) * stride + i.max(j)]);
        (gram, DVector::from_vec(gradient), squares)
    }

    /// Calls `f(row, jacobian_row, residual)` for samples `start..end` in order, the Jacobian
    /// row w.r.t. the normalized free parameters.
    #[inline(always)]
    fn for_each_row(
        &self,
        normalized_free: &DVector<f64>,
        start: usize,
        end: usize,
        mut f: impl FnMut(usize, &[f64], f64),
    ) {
        let p = self.layout.physical(normalized_free);
        let s = self.samples;
        let units = self.layout.units();
        let n = self.layout.columns.len();
        let mut jacobian = vec![0.0; n];
        let parameters: Vec<[f64; 7]> = (0..units).map(|m| muscle_parameters(&p, m)).collect();
        let constants: Vec<GradientConstants> = parameters
            .iter()
            .map(|q| GradientConstants::new(q, &self.options))
            .collect();
        let tied = self.layout.columns.iter().any(|c| c.len() > 1);
        let mut gradients = vec![[0.0; 7]; units];
        for (row, i) in (start..end).enumerate() {
            let mut sums = [0.0; 2];
            let u = s.excitations_at(i);
            for m in 0..units {
                let (tau, gradient) = rigid_tendon_flexion_torque_gradient_with(
                    &parameters[m],
                    &constants[m],
                    self.layout.tendon_slack_lengths_m[m],
                    &self.options,
                    u[m],
                    s.knee_angle_rad[i],
                    s.knee_velocity_rad_per_s[i],
                    s.offset(i, m),
                );
                sums[usize::from(self.groups[m] == MuscleGroup::Extensor)] += tau;
                gradients[m] = gradient;
            }
            let (flexor, extensor) = (sums[0], sums[1]);
            let torque = flexor.abs() - extensor.abs();
            let root_weight = s.weight[i].sqrt();
            let residual = root_weight * (torque - s.measured_torque_nm[i]);
            // ∂|F|/∂F = sign F (sign 0 taken as +), and τ = |F| − |E|.
            let flexor_sign = if flexor >= 0.0 { 1.0 } else { -1.0 };
            let extensor_sign = if extensor > 0.0 { -1.0 } else { 1.0 };
            if tied {
                jacobian.fill(0.0);
            }
            for (m, gradient) in gradients.iter().enumerate() {
                let sign = match self.groups[m] {
                    MuscleGroup::Flexor => flexor_sign,
                    MuscleGroup::Extensor => extensor_sign,
                };
                for &(k, column) in &self.columns[m] {
                    let j = 7 * m + k;
                    let d = root_weight * sign * gradient[k] * self.layout.nominal[j];
                    // A tied column sums its members' derivatives; an untied one is set, so
                    // the paper's layout computes exactly what it always did.
                    if tied {
                        jacobian[column] += d;
                    } else {
                        jacobian[column] = d;
                    }
                }
            }
            f(row, &jacobian, residual);
        }
    }

    /// The chunk boundaries over the samples.
    fn chunks(&self) -> Vec<(usize, usize)> {
        let m = self.samples.len();
        (0..m.div_ceil(CHUNK))
            .map(|c| (c * CHUNK, ((c + 1) * CHUNK).min(m)))
            .collect()
    }
}

/// Adds the first `rows` (≤ 4) rows of `block` (row-major, `stride` columns, zero beyond the
/// `n` parameters) to the row-major upper triangle of `JᵀJ` (same stride). Each row of the
/// triangle is updated from the multiple of eight at or below its diagonal to the padded end,
/// so the vector loop has no scalar remainder; the few elements left of the diagonal are
/// computed and never read. A function of its own, always inlined: a closure would be
/// compiled on its own, without the vector width of the loop that calls it.
#[inline(always)]
fn add_rows_portable(upper: &mut [f64], block: &[f64], n: usize, stride: usize, rows: usize) {
    for a in 0..n {
        let from = a & !7;
        let g = &mut upper[a * stride + from..a * stride + stride];
        let row = |r: usize| &block[r * stride + from..r * stride + stride];
        let scale = |r: usize| block[r * stride + a];
        if rows == 4 {
            let (c0, c1, c2, c3) = (scale(0), scale(1), scale(2), scale(3));
            let (j0, j1, j2, j3) = (row(0), row(1), row(2), row(3));
            let rows = j0.iter().zip(j1).zip(j2).zip(j3);
            for (gv, (((&b0, &b1), &b2), &b3)) in g.iter_mut().zip(rows) {
                *gv += ((c0 * b0 + c1 * b1) + c2 * b2) + c3 * b3;
            }
        } else {
            for r in 0..rows {
                let c = scale(r);
                for (gv, &jb) in g.iter_mut().zip(row(r)) {
                    *gv += c * jb;
                }
            }
        }
    }
}

/// Which vector width [`add_rows`] compiles the triangle update for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
enum TriangleWidth {
    Avx512,
    Avx2,
    Baseline,
}

impl TriangleWidth {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Self::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Self::Avx2;
            }
        }
        Self::Baseline
    }
}

/// [`add_rows_portable`] in 512-bit registers where the CPU has them, else 256-bit ones: eight
/// or four elements of the triangle per instruction, with the same separate multiplies and
/// adds per element (no FMA), so the values do not depend on which version ran. The row
/// callback of [`KneeCalibrationProblem::for_each_row`] that calls this is a closure, compiled
/// as a function of its own without the AVX2 of the loop around it, so the width has to be
/// chosen here: without the AVX2 arm an AVX2-only CPU (AMD EPYC) ran this update, a third of
/// the calibration's time, two elements at a time.
#[inline(always)]
fn add_rows(
    upper: &mut [f64],
    block: &[f64],
    (n, stride): (usize, usize),
    rows: usize,
    width: TriangleWidth,
) {
    #[cfg(target_arch = "x86_64")]
    match width {
        TriangleWidth::Avx512 => {
            #[target_feature(enable = "avx512f")]
            fn wide(upper: &mut [f64], block: &[f64], n: usize, stride: usize, rows: usize) {
                add_rows_portable(upper, block, n, stride, rows);
            }
            // SAFETY: the CPU supports AVX-512F (detected).
            return unsafe { wide(upper, block, n, stride, rows) };
        }
        TriangleWidth::Avx2 => {
            #[target_feature(enable = "avx2")]
            fn wide(upper: &mut [f64], block: &[f64], n: usize, stride: usize, rows: usize) {
                add_rows_portable(upper, block, n, stride, rows);
            }
            // SAFETY: the CPU supports AVX2 (detected).
            return unsafe { wide(upper, block, n, stride, rows) };
        }
        TriangleWidth::Baseline => {}
    }
    let _ = width;
    add_rows_portable(upper, block, n, stride, rows);
}

impl BoundedLeastSquares for KneeCalibrationProblem<'_> {
    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        let p = self.layout.physical(x);
        let s = self.samples;
        let partial: Vec<f64> = self
            .chunks()
            .into_par_iter()
            .map(|(start, end)| {
                (start..end)
                    .map(|i| {
                        let r = self.torque_at(&p, i) - s.measured_torque_nm[i];
                        s.weight[i] * r * r
                    })
                    .sum::<f64>()
            })
            .collect();
        Ok(0.5 * partial.iter().sum::<f64>() + self.layout.prior_cost(x))
    }

    fn normal_equations(&self, x: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let n = self.layout.columns.len();
        let partial: Vec<(DMatrix<f64>, DVector<f64>, f64)> = self
            .chunks()
            .into_par_iter()
            .map(|(start, end)| self.chunk_equations(x, start, end))
            .collect();
        let mut gram = DMatrix::zeros(n, n);
        let mut gradient = DVector::zeros(n);
        let mut squares = 0.0;
        for (g, v, s) in partial {
            gram += g;
            gradient += v;
            squares += s;
        }
        // The Gaussian prior as n extra residuals √precision·(x̃ − 1): diagonal in JᵀJ.
        for (c, &precision) in self.layout.prior_precision.iter().enumerate() {
            if precision > 0.0 {
                gram[(c, c)] += precision;
                gradient[c] += precision * (x[c] - 1.0);
            }
        }
        Ok(NormalEquations {
            cost: 0.5 * squares + self.layout.prior_cost(x),
            gram,
            gradient,
            residuals: self.samples.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emgpipe_model::ParameterSet;

    /// A small problem: nominal gait2392, samples over a grid of angles, velocities and
    /// co-contraction levels, torques from a perturbed model.
    fn fixture() -> (CalibrationSamples, ParameterLayout) {
        fixture_with(false)
    }

    /// Every Jacobian entry against central differences of its residual (h = 1e-6 in
    /// normalized units; the tolerance covers O(h²) and rounding, kinks are rare at h).
    fn assert_jacobian_is_central_differences(
        problem: &KneeCalibrationProblem,
        layout: &ParameterLayout,
        x: &DVector<f64>,
        jacobian: &DMatrix<f64>,
    ) {
        let h = 1e-6;
        for c in 0..x.len() {
            let mut plus = x.clone();
            plus[c] += h;
            let mut minus = x.clone();
            minus[c] -= h;
            let (rp, rm) = (problem.residuals(&plus), problem.residuals(&minus));
            for i in 0..rp.len() {
                let fd = (rp[i] - rm[i]) / (2.0 * h);
                let analytic = jacobian[(i, c)];
                let tolerance = 1e-6 * fd.abs().max(analytic.abs()) + 1e-7;
                assert!(
                    (fd - analytic).abs() <= tolerance,
                    "column {c} (parameters {:?}), sample {i}: {analytic} vs {fd}",
                    layout.columns[c]
                );
            }
        }
    }

    /// With `geometry`, every sample carries a multi-joint offset for each unit.
    fn fixture_with(geometry: bool) -> (CalibrationSamples, ParameterLayout) {
        let set = ParameterSet::gait2392();
        let nominal: Vec<f64> = set
            .paper_parameters()
            .unwrap()
            .iter()
            .flat_map(|p| p.to_array())
            .collect();
        let mut samples = CalibrationSamples::new(6);
        // More than two chunks, the last one partial.
        for k in 0..2500 {
            let t = k as f64 * 0.0012;
            let u = [
                0.3 + 0.2 * (3.0 * t).sin(),
                0.25 + 0.1 * t.cos(),
                0.2 + 0.1 * (2.0 * t).sin(),
                0.1 + 0.05 * t.sin().abs(),
                0.15,
                0.12 + 0.05 * (5.0 * t).cos(),
            ];
            let offsets: Vec<GeometryOffset> = if geometry {
                (0..6)
                    .map(|m| GeometryOffset {
                        length_m: 0.01 * (t + m as f64).sin(),
                        moment_arm_m: 0.004 * (2.0 * t + m as f64).cos(),
                        length_rate_m_per_s: 0.05 * (3.0 * t + m as f64).sin(),
                    })
                    .collect()
            } else {
                Vec::new()
            };
            samples.push(
                &u,
                &offsets,
                0.2 + 1.5 * (0.7 * t).sin().abs(),
                0.8 * (1.3 * t).cos(),
                5.0 * (t * 2.0).sin(),
                if k < 1200 { 1.0 } else { 2.0 },
                u32::from(k >= 1200),
            );
        }
        let columns: Vec<Vec<usize>> = (0..42)
            .filter(|&j| nominal[j] != 0.0)
            .map(|j| vec![j])
            .collect();
        let layout = ParameterLayout {
            muscles: Muscle::PAPER.to_vec(),
            lower: nominal.iter().map(|v| v - 0.1 * v.abs()).collect(),
            upper: nominal.iter().map(|v| v + 0.1 * v.abs()).collect(),
            prior_precision: vec![0.0; columns.len()],
            columns,
            nominal,
            tendon_slack_lengths_m: set.paper_tendon_slack_lengths_m().unwrap().to_vec(),
        };
        (samples, layout)
    }

    #[test]
    fn geometry_offsets_tied_columns_and_the_prior_have_exact_derivatives() {
        let (samples, mut layout) = fixture_with(true);
        // Tie the three extensors' Fmax (one strength factor) and put a prior on every column.
        let fmax: Vec<usize> = (0..3).map(|m| 7 * m).collect();
        layout.columns.retain(|c| !fmax.contains(&c[0]));
        layout.columns.insert(0, fmax);
        layout.prior_precision = (0..layout.columns.len()).map(|c| 50.0 + c as f64).collect();
        let problem = KneeCalibrationProblem::new(&samples, &layout, ModelOptions::default());
        let n = layout.columns.len();
        let x = DVector::from_iterator(n, (0..n).map(|c| 1.0 + 0.03 * ((c as f64) * 1.3).cos()));
        // Per residual, the Jacobian (offsets and the tied column included) equals central
        // differences, with the tolerance of the paper-form test above.
        let (jacobian, residual) = problem.jacobian_rows(&x, 0, samples.len());
        assert_jacobian_is_central_differences(&problem, &layout, &x, &jacobian);
        // The normal equations are the data's JᵀJ, Jᵀr, ½‖r‖² plus the prior's diagonal terms.
        let equations = problem.normal_equations(&x).unwrap();
        let mut gram = jacobian.tr_mul(&jacobian);
        let mut gradient = jacobian.tr_mul(&residual);
        for c in 0..n {
            gram[(c, c)] += layout.prior_precision[c];
            gradient[c] += layout.prior_precision[c] * (x[c] - 1.0);
        }
        let cost = 0.5 * residual.norm_squared() + layout.prior_cost(&x);
        assert!((&equations.gram - &gram).amax() <= 1e-9 * gram.amax());
        assert!((&equations.gradient - &gradient).amax() <= 1e-9 * gradient.amax());
        assert!((equations.cost - cost).abs() <= 1e-12 * cost);
        assert!((problem.cost(&x).unwrap() - cost).abs() <= 1e-12 * cost);
        // The tie moves all three extensors' Fmax: its column is the sum of theirs.
        let mut untied = layout.clone();
        untied.columns.remove(0);
        for j in [0, 7, 14] {
            untied.columns.insert(0, vec![j]);
        }
        untied.prior_precision = vec![0.0; untied.columns.len()];
        let separate = KneeCalibrationProblem::new(&samples, &untied, ModelOptions::default());
        let mut y = DVector::from_element(untied.columns.len(), 0.0);
        for (c, members) in untied.columns.iter().enumerate() {
            let source = layout.column_of(members[0]).unwrap();
            y[c] = x[source];
        }
        let (split, _) = separate.jacobian_rows(&y, 0, samples.len());
        for i in 0..samples.len() {
            let sum = split[(i, 0)] + split[(i, 1)] + split[(i, 2)];
            assert!((jacobian[(i, 0)] - sum).abs() <= 1e-12 * sum.abs().max(1.0));
        }
        // The offsets matter: without them the same parameters give other torques.
        let (plain, _) = fixture_with(false);
        let without = KneeCalibrationProblem::new(&plain, &layout, ModelOptions::default());
        let (a, b) = (problem.model_torque(&x), without.model_torque(&x));
        assert!(a.iter().zip(&b).any(|(p, q)| (p - q).abs() > 0.1));
    }

    #[test]
    fn jacobian_equals_central_differences_of_the_residuals() {
        let (samples, layout) = fixture();
        let problem = KneeCalibrationProblem::new(&samples, &layout, ModelOptions::default());
        let n = layout.columns.len();
        assert_eq!(n, 41, "all but the zero biceps femoris pennation");
        let x = DVector::from_iterator(n, (0..n).map(|c| 1.0 + 0.03 * ((c as f64) * 1.7).sin()));
        let (jacobian, residual) = problem.jacobian_rows(&x, 0, samples.len());
        let direct = problem.residuals(&x);
        for i in 0..samples.len() {
            assert!((residual[i] - direct[i]).abs() <= 1e-12 * direct[i].abs().max(1.0));
        }
        assert_jacobian_is_central_differences(&problem, &layout, &x, &jacobian);
    }

    #[test]
    fn every_wide_triangle_update_on_this_cpu_is_bit_for_bit_the_portable_one() {
        let (n, stride) = (35, 40);
        let block: Vec<f64> = (0..4 * stride)
            .map(|k| {
                if k % stride < n {
                    ((k * 37 % 101) as f64 - 50.0) / 7.0
                } else {
                    0.0
                }
            })
            .collect();
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
        let mut widths = vec![];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                widths.push(TriangleWidth::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                widths.push(TriangleWidth::Avx2);
            }
        }
        if widths.is_empty() {
            println!("no AVX2 or AVX-512F here: only the portable update runs");
        }
        for width in widths {
            for rows in 1..=4 {
                let (mut a, mut b) = (vec![0.5; stride * stride], vec![0.5; stride * stride]);
                add_rows(&mut a, &block, (n, stride), rows, width);
                add_rows(&mut b, &block, (n, stride), rows, TriangleWidth::Baseline);
                assert!(
                    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{width:?}, {rows} rows"
                );
            }
        }
    }

    #[test]
    fn the_avx2_normal_equations_are_bit_for_bit_the_portable_ones() {
        let (samples, layout) = fixture();
        let problem = KneeCalibrationProblem::new(&samples, &layout, ModelOptions::default());
        let x = DVector::from_element(layout.columns.len(), 0.97);
        let portable = problem.chunk_equations_portable(&x, 0, samples.len());
        let dispatched = problem.chunk_equations(&x, 0, samples.len());
        let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(portable.0.as_slice()), bits(dispatched.0.as_slice()));
        assert_eq!(bits(portable.1.as_slice()), bits(dispatched.1.as_slice()));
        assert_eq!(portable.2.to_bits(), dispatched.2.to_bits());
    }

    #[test]
    fn chunked_normal_equations_equal_the_dense_product() {
        let (samples, layout) = fixture();
        let problem = KneeCalibrationProblem::new(&samples, &layout, ModelOptions::default());
        let n = layout.columns.len();
        let x = DVector::from_element(n, 1.02);
        let (jacobian, residual) = problem.jacobian_rows(&x, 0, samples.len());
        let equations = problem.normal_equations(&x).unwrap();
        let gram = jacobian.tr_mul(&jacobian);
        let gradient = jacobian.tr_mul(&residual);
        assert!((&equations.gram - &gram).amax() <= 1e-9 * gram.amax());
        assert!((&equations.gradient - &gradient).amax() <= 1e-9 * gradient.amax());
        assert!((equations.cost - 0.5 * residual.norm_squared()).abs() <= 1e-12 * equations.cost);
        assert!((problem.cost(&x).unwrap() - equations.cost).abs() <= 1e-12 * equations.cost);
    }

    #[test]
    fn rigid_tendon_scaling_symmetry_leaves_the_torque_unchanged() {
        // The finding behind fit::scaling_symmetry: lo_m, C0 − l_s, C1, C2 × λ and Fmax / λ.
        let (samples, layout) = fixture();
        let problem = KneeCalibrationProblem::new(&samples, &layout, ModelOptions::default());
        let n = layout.columns.len();
        let base = DVector::from_element(n, 1.0);
        let mut scaled = base.clone();
        let lambda = 1.07;
        for m in 0..6 {
            for (k, factor) in [(0, 1.0 / lambda), (2, lambda), (5, lambda), (6, lambda)] {
                let c = layout.column_of(7 * m + k).unwrap();
                scaled[c] *= factor;
            }
            let c0 = layout.nominal[7 * m + 4];
            let slack = layout.tendon_slack_lengths_m[m];
            let c = layout.column_of(7 * m + 4).unwrap();
            scaled[c] = (slack + lambda * (c0 - slack)) / c0;
        }
        let (a, b) = (problem.model_torque(&base), problem.model_torque(&scaled));
        for i in 0..a.len() {
            assert!(
                (a[i] - b[i]).abs() <= 1e-9 * a[i].abs().max(1.0),
                "sample {i}: {} vs {}",
                a[i],
                b[i]
            );
        }
        // And the detector in fit.rs sees it in JᵀJ.
        let gram = problem.normal_equations(&base).unwrap().gram;
        let physical = layout.physical(&base);
        assert_eq!(
            crate::fit::scaling_symmetry(&layout, &physical, &gram),
            vec![true; 6]
        );
    }
}
