//! The least-squares problem of paper 000 §3.1: model torque (Eq. 9 with Eq. 1–8 per muscle)
//! against the measured human torque τ̂_h (Eq. 13) over the calibration samples.
//!
//! The solver works in **normalized parameters** `x̃ = p / p_nominal` (so every free parameter
//! is 1 at nominal and its ±10 % box is [0.9, 1.1]): Fmax (~10³ N) and C2 (~10⁻² m/rad) differ
//! by five orders of magnitude, and the normalization makes the trust region and the
//! tolerances mean the same for all of them.
//!
//! The Jacobian uses the model's structure: a muscle's seven parameters enter the torque only
//! through that muscle's own τ_i, so each sample needs one 7-component gradient per unit
//! ([`emgpipe_model::rigid_tendon_flexion_torque_gradient`], the chain rule by hand, held in the
//! model crate's tests to the exact dual-number derivative of
//! [`emgpipe_model::rigid_tendon_flexion_torque`]),
//! not a 7·units-component one. They are evaluated eight samples at a time
//! ([`rigid_tendon_flexion_torque_gradient_x4`] over [`emgpipe_model::lanes`]), and the rows'
//! `JᵀJ` is added by register tiles ([`crate::gram`]). The Jacobian is never held whole: rows
//! are formed in chunks of [`CHUNK`] samples, each chunk's `JᵀJ` and `Jᵀr` are accumulated in
//! parallel, and the partial sums are added in chunk order, so the result does not depend on
//! the thread count; no operation is fused or reordered by CPU, so it does not depend on the
//! machine either.

use emgpipe_model::batch::{rigid_tendon_flexion_torque_gradient_x4, SampleLanes};
use emgpipe_model::lanes::{with_widest_lanes, LaneTask, Lanes, MAX_LANES};
use emgpipe_model::{GeometryOffset, GradientConstants, ModelOptions, Muscle, MuscleGroup};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::gram::add_gram;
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
    /// θ per sample [rad].
    pub knee_angle_rad: Vec<f64>,
    /// dθ/dt per sample [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// τ̂_h, the measured human torque (flexion positive).
    pub measured_torque_nm: Vec<f64>,
    /// Residual weight (the trial's), squared-residual scale.
    pub weight: Vec<f64>,
    /// Index of the sample's trial in the subject's list of calibration trials.
    pub trial: Vec<u32>,
}

impl CalibrationSamples {
    /// No samples yet, for a model of `units` units.
    pub fn new(units: usize) -> Self {
        Self {
            units,
            ..Self::default()
        }
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.measured_torque_nm.len()
    }

    /// No samples.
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
    /// Lower bounds, same layout.
    pub lower: Vec<f64>,
    /// Upper bounds, same layout.
    pub upper: Vec<f64>,
    /// The solver's columns: each moves the parameters it lists by one common factor of their
    /// nominal values (one parameter, or e.g. a muscle group's Fmax as one strength factor).
    pub columns: Vec<Vec<usize>>,
    /// l_s^t of each unit [m].
    pub tendon_slack_lengths_m: Vec<f64>,
    /// Precision of the Gaussian prior on each column's normalized value (mean 1, the nominal;
    /// 0 without a prior), in cost units: the cost gains ½·Σ precision·(x̃ − 1)².
    pub prior_precision: Vec<f64>,
}

impl ParameterLayout {
    /// The model's units.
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
    /// The residuals' inputs.
    pub samples: &'a CalibrationSamples,
    /// Which parameters are free, their boxes and prior.
    pub layout: &'a ParameterLayout,
    /// The model's options.
    pub options: ModelOptions,
    /// For each unit: (k, column) of its free parameters.
    columns: Vec<Vec<(usize, usize)>>,
    groups: Vec<MuscleGroup>,
}

fn muscle_parameters<T: Copy>(p: &[T], unit: usize) -> [T; 7] {
    std::array::from_fn(|k| p[7 * unit + k])
}

impl<'a> KneeCalibrationProblem<'a> {
    /// The problem of `samples` with `layout`; panics if their unit counts differ.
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
        assert!(
            layout.units() <= MAX_UNITS,
            "a model has at most one unit per known muscle"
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

    /// Model torque (Eq. 9) of every sample.
    pub fn model_torque(&self, normalized_free: &DVector<f64>) -> Vec<f64> {
        self.torques(normalized_free)
            .into_iter()
            .flat_map(|(torques, _)| torques)
            .collect()
    }

    /// Weighted residuals `√w·(τ_model − τ̂_h)` (the data term; the prior is not a residual here).
    pub fn residuals(&self, normalized_free: &DVector<f64>) -> Vec<f64> {
        self.torques(normalized_free)
            .into_iter()
            .flat_map(|(_, residuals)| residuals)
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
        with_widest_lanes(
            false,
            Chunk::<Rows>::new(self, normalized_free, (start, end)),
        )
    }

    /// `JᵀJ`, `Jᵀr` and `rᵀr` over samples `start..end`, accumulated row by row in sample
    /// order, with the model evaluated four samples per instruction (AVX2 where the CPU has
    /// it; `portable` forces the plain lanes, which give the same bits). Written out rather
    /// than handed to a BLAS-style gemm: matrixmultiply picks its kernel (FMA or not, block
    /// order) by CPU, which would make the calibration's last bits, and along flat valleys
    /// its iteration path, depend on the machine. Here every machine does the same
    /// operations in the same order.
    fn chunk_equations(
        &self,
        normalized_free: &DVector<f64>,
        (start, end): (usize, usize),
        portable: bool,
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        with_widest_lanes(
            portable,
            Chunk::<Equations>::new(self, normalized_free, (start, end)),
        )
    }

    #[inline(always)]
    fn chunk_equations_in<V: Lanes>(
        &self,
        normalized_free: &DVector<f64>,
        start: usize,
        end: usize,
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        let n = self.layout.columns.len();
        // Upper triangle, row-major with rows padded to a multiple of eight (the lane count):
        // row a holds (a, a..n), contiguous for the update.
        let stride = n.next_multiple_of(MAX_LANES);
        let mut upper = vec![0.0; stride * stride];
        let mut gradient = vec![0.0; n];
        let mut squares = 0.0;
        let context = self.row_context(normalized_free);
        let mut rows = vec![0.0; BLOCK_ROWS * stride];
        let mut residuals = vec![0.0; BLOCK_ROWS];
        for block_start in (start..end).step_by(BLOCK_ROWS) {
            let held = (end - block_start).min(BLOCK_ROWS);
            for offset in (0..held).step_by(V::LANES) {
                let count = (held - offset).min(V::LANES);
                self.rows_at::<V>(
                    &context,
                    (block_start + offset, count),
                    stride,
                    &mut rows[offset * stride..(offset + count) * stride],
                    &mut residuals[offset..offset + count],
                );
            }
            add_gram::<V>(&mut upper, &rows, held, (n, stride));
            for (row, &r) in rows.chunks_exact(stride).zip(&residuals[..held]) {
                for (g, &j) in gradient.iter_mut().zip(&row[..n]) {
                    *g += j * r;
                }
                squares += r * r;
            }
        }
        let gram = DMatrix::from_fn(n, n, |i, j| upper[i.min(j) * stride + i.max(j)]);
        (gram, DVector::from_vec(gradient), squares)
    }

    /// What every row of the Jacobian at `normalized_free` shares: the physical parameters,
    /// their gradient constants, and where each free parameter's derivative goes.
    fn row_context(&self, normalized_free: &DVector<f64>) -> RowContext {
        let p = self.layout.physical(normalized_free);
        let units = self.layout.units();
        let parameters: Vec<[f64; 7]> = (0..units).map(|m| muscle_parameters(&p, m)).collect();
        let constants = parameters
            .iter()
            .map(|q| GradientConstants::new(q, &self.options))
            .collect();
        // The chain rule from a normalized column to its physical parameter is a factor of
        // the nominal value.
        let entries = (0..units)
            .flat_map(|m| {
                self.columns[m]
                    .iter()
                    .map(move |&(k, column)| (m, k, column, self.layout.nominal[7 * m + k]))
            })
            .collect();
        RowContext {
            parameters,
            constants,
            entries,
            tied: self.layout.columns.iter().any(|c| c.len() > 1),
        }
    }

    /// The flexor and extensor sums of Eq. 9 and each unit's τ_i gradient at the `count` ≤
    /// `V::LANES` samples from `first`, one sample per lane (unused lanes repeat the last).
    #[inline(always)]
    fn evaluate_at<V: Lanes>(
        &self,
        context: &RowContext,
        (first, count): (usize, usize),
    ) -> ([V; 2], [[V; 7]; MAX_UNITS]) {
        let s = self.samples;
        let units = self.layout.units();
        let zero = V::splat(0.0);
        let index = |lane: usize| first + lane.min(count - 1);
        let gather = |values: &[f64]| V::gather(|l| values[index(l)]);
        let knee_angle_rad = gather(&s.knee_angle_rad);
        let knee_velocity_rad_per_s = gather(&s.knee_velocity_rad_per_s);
        let mut sums = [zero; 2];
        let mut gradients = [[zero; 7]; MAX_UNITS];
        for (m, unit_gradient) in gradients.iter_mut().enumerate().take(units) {
            let offset = |l: usize| s.offset(index(l), m);
            let inputs = SampleLanes {
                excitation: V::gather(|l| s.excitations[units * index(l) + m]),
                knee_angle_rad,
                knee_velocity_rad_per_s,
                offset_length_m: V::gather(|l| offset(l).length_m),
                offset_moment_arm_m: V::gather(|l| offset(l).moment_arm_m),
                offset_length_rate_m_per_s: V::gather(|l| offset(l).length_rate_m_per_s),
            };
            let (tau, gradient) = rigid_tendon_flexion_torque_gradient_x4(
                &context.parameters[m],
                &context.constants[m],
                self.layout.tendon_slack_lengths_m[m],
                &self.options,
                &inputs,
            );
            let group = usize::from(self.groups[m] == MuscleGroup::Extensor);
            sums[group] = sums[group] + tau;
            *unit_gradient = gradient;
        }
        (sums, gradients)
    }

    /// Model torques (Eq. 9) and weighted residuals `√w·(τ − τ̂_h)` of samples `start..end`,
    /// computed exactly as the Jacobian rows compute them (the gradients, unused here, are
    /// dropped by the optimizer).
    #[inline(always)]
    fn torques_in<V: Lanes>(
        &self,
        normalized_free: &DVector<f64>,
        (start, end): (usize, usize),
    ) -> (Vec<f64>, Vec<f64>) {
        let s = self.samples;
        let context = self.row_context(normalized_free);
        let (mut torques, mut residuals) = (Vec::with_capacity(end - start), Vec::new());
        residuals.reserve(end - start);
        let mut lanes = [0.0; MAX_LANES];
        for first in (start..end).step_by(V::LANES) {
            let count = (end - first).min(V::LANES);
            let index = |lane: usize| first + lane.min(count - 1);
            let gather = |values: &[f64]| V::gather(|l| values[index(l)]);
            let ([flexor, extensor], _) = self.evaluate_at::<V>(&context, (first, count));
            let torque = flexor.abs() - extensor.abs();
            torque.store(&mut lanes);
            torques.extend_from_slice(&lanes[..count]);
            let root_weight = gather(&s.weight).sqrt();
            (root_weight * (torque - gather(&s.measured_torque_nm))).store(&mut lanes);
            residuals.extend_from_slice(&lanes[..count]);
        }
        (torques, residuals)
    }

    /// [`Self::torques_in`] over every chunk in parallel, concatenated in sample order.
    fn torques(&self, normalized_free: &DVector<f64>) -> Vec<(Vec<f64>, Vec<f64>)> {
        self.chunks()
            .into_par_iter()
            .map(|range| {
                with_widest_lanes(false, Chunk::<Torques>::new(self, normalized_free, range))
            })
            .collect()
    }

    /// The Jacobian rows (w.r.t. the normalized free parameters) and weighted residuals of
    /// the `count` ≤ `V::LANES` samples from `first`, one sample per lane: `rows` holds them
    /// row-major with `stride` ≥ n columns (columns beyond n are left as they are). The unused
    /// lanes of a short group repeat its last sample and are not written.
    #[inline(always)]
    fn rows_at<V: Lanes>(
        &self,
        context: &RowContext,
        (first, count): (usize, usize),
        stride: usize,
        rows: &mut [f64],
        residuals: &mut [f64],
    ) {
        let s = self.samples;
        let zero = V::splat(0.0);
        let one = V::splat(1.0);
        let index = |lane: usize| first + lane.min(count - 1);
        let gather = |values: &[f64]| V::gather(|l| values[index(l)]);
        let (sums, gradients) = self.evaluate_at::<V>(context, (first, count));
        let [flexor, extensor] = sums;
        // Eq. 9: τ = |F| − |E|; ∂|F|/∂F = sign F (sign 0 taken as +).
        let torque = flexor.abs() - extensor.abs();
        let root_weight = gather(&s.weight).sqrt();
        let mut lanes = [0.0; MAX_LANES];
        (root_weight * (torque - gather(&s.measured_torque_nm))).store(&mut lanes);
        residuals[..count].copy_from_slice(&lanes[..count]);
        let flexor_scale = root_weight * V::select(flexor.ge(zero), one, -one);
        let extensor_scale = root_weight * V::select(extensor.gt(zero), -one, one);
        let n = self.layout.columns.len();
        if context.tied {
            for row in rows.chunks_mut(stride).take(count) {
                row[..n].fill(0.0);
            }
        }
        for &(m, k, column, nominal) in &context.entries {
            let scale = match self.groups[m] {
                MuscleGroup::Flexor => flexor_scale,
                MuscleGroup::Extensor => extensor_scale,
            };
            ((scale * gradients[m][k]) * nominal).store(&mut lanes);
            // A tied column sums its members' derivatives; an untied one is set.
            for (lane, &value) in lanes[..count].iter().enumerate() {
                let cell = &mut rows[lane * stride + column];
                if context.tied {
                    *cell += value;
                } else {
                    *cell = value;
                }
            }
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

/// One chunk of samples under one parameter vector, as a task for [`with_widest_lanes`]:
/// `J` names what is computed of it ([`Equations`], [`Torques`] or [`Rows`]).
struct Chunk<'p, 'a, J> {
    problem: &'p KneeCalibrationProblem<'a>,
    normalized_free: &'p DVector<f64>,
    range: (usize, usize),
    job: std::marker::PhantomData<J>,
}

impl<'p, 'a, J> Chunk<'p, 'a, J> {
    fn new(
        problem: &'p KneeCalibrationProblem<'a>,
        normalized_free: &'p DVector<f64>,
        range: (usize, usize),
    ) -> Self {
        Self {
            problem,
            normalized_free,
            range,
            job: std::marker::PhantomData,
        }
    }
}

/// [`KneeCalibrationProblem::chunk_equations`]: `JᵀJ`, `Jᵀr` and `rᵀr` of the chunk.
struct Equations;
/// [`KneeCalibrationProblem::torques_in`]: the model's and the measured torques.
struct Torques;
/// [`KneeCalibrationProblem::jacobian_rows`]: the Jacobian rows and residuals themselves.
struct Rows;

impl LaneTask for Chunk<'_, '_, Equations> {
    type Output = (DMatrix<f64>, DVector<f64>, f64);
    #[inline(always)]
    fn run<V: Lanes>(self) -> Self::Output {
        let (start, end) = self.range;
        self.problem
            .chunk_equations_in::<V>(self.normalized_free, start, end)
    }
}

impl LaneTask for Chunk<'_, '_, Torques> {
    type Output = (Vec<f64>, Vec<f64>);
    #[inline(always)]
    fn run<V: Lanes>(self) -> Self::Output {
        self.problem
            .torques_in::<V>(self.normalized_free, self.range)
    }
}

impl LaneTask for Chunk<'_, '_, Rows> {
    type Output = (DMatrix<f64>, DVector<f64>);
    #[inline(always)]
    fn run<V: Lanes>(self) -> Self::Output {
        let (start, end) = self.range;
        let n = self.problem.layout.columns.len();
        let mut jacobian = DMatrix::zeros(end - start, n);
        let mut residual = DVector::zeros(end - start);
        let context = self.problem.row_context(self.normalized_free);
        let mut rows = vec![0.0; MAX_LANES * n];
        let mut residuals = [0.0; MAX_LANES];
        for first in (start..end).step_by(V::LANES) {
            let count = (end - first).min(V::LANES);
            self.problem.rows_at::<V>(
                &context,
                (first, count),
                n,
                &mut rows[..count * n],
                &mut residuals[..count],
            );
            for lane in 0..count {
                let row = first - start + lane;
                jacobian
                    .row_mut(row)
                    .copy_from_slice(&rows[lane * n..(lane + 1) * n]);
                residual[row] = residuals[lane];
            }
        }
        (jacobian, residual)
    }
}

/// What [`KneeCalibrationProblem::rows_at`] needs of one parameter vector.
struct RowContext {
    parameters: Vec<[f64; 7]>,
    constants: Vec<GradientConstants>,
    /// Each free parameter's (unit, k, column, nominal value).
    entries: Vec<(usize, usize, usize, f64)>,
    tied: bool,
}

/// Samples per `JᵀJ` update: 64 rows of 40 columns are 20 kB, held in L1 while the tiles of
/// [`add_gram`] pass over them.
const BLOCK_ROWS: usize = 64;

/// The most units a model has ([`Muscle::KNOWN`]): the size of the per-unit stack buffers.
const MAX_UNITS: usize = Muscle::KNOWN.len();

impl BoundedLeastSquares for KneeCalibrationProblem<'_> {
    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        // The residuals and their sums in the order of the normal equations, so that both give
        // the same cost bit for bit.
        let mut squares = 0.0;
        for (_, residuals) in self.torques(x) {
            squares += residuals.iter().fold(0.0, |sum, r| sum + r * r);
        }
        Ok(0.5 * squares + self.layout.prior_cost(x))
    }

    fn normal_equations(&self, x: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let n = self.layout.columns.len();
        let partial: Vec<(DMatrix<f64>, DVector<f64>, f64)> = self
            .chunks()
            .into_par_iter()
            .map(|range| self.chunk_equations(x, range, false))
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
        assert_eq!(
            problem.cost(&x).unwrap().to_bits(),
            equations.cost.to_bits()
        );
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
    fn the_avx2_normal_equations_are_bit_for_bit_the_portable_ones() {
        let (samples, layout) = fixture_with(true);
        let problem = KneeCalibrationProblem::new(&samples, &layout, ModelOptions::default());
        let x = DVector::from_element(layout.columns.len(), 0.97);
        let portable = problem.chunk_equations(&x, (0, samples.len()), true);
        let dispatched = problem.chunk_equations(&x, (0, samples.len()), false);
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
        // The cost alone is the normal equations' cost bit for bit (same residuals, same order).
        assert_eq!(
            problem.cost(&x).unwrap().to_bits(),
            equations.cost.to_bits()
        );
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
