//! The knee joint: torque (paper 000 Eq. 9), stiffness trend index (Eq. 10) and stiffness (Eq. 11).

use crate::geometry::GeometryOffset;
use crate::muscle::{ModelOptions, Muscle, MuscleGroup, MuscleState, MuscleTendonUnit};

/// The EMG-driven knee model of paper 000 §2: one unit per muscle of its parameter set (the
/// paper's six in [`Muscle::PAPER`] order by default; gait sets add the gastrocnemii and others).
#[derive(Debug, Clone, PartialEq)]
pub struct KneeModel {
    /// The muscle–tendon units spanning the knee.
    pub units: Vec<MuscleTendonUnit>,
    /// Modelling choices shared by every unit.
    pub options: ModelOptions,
}

/// The model's outputs at one instant.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct KneeState {
    /// One per unit, in the model's unit order.
    pub muscles: Vec<MuscleState>,
    /// Σ τ_i over the flexors [N·m] (flexion positive, so normally ≥ 0).
    pub flexor_torque_nm: f64,
    /// Σ τ_i over the extensors [N·m] (normally ≤ 0).
    pub extensor_torque_nm: f64,
    /// Net knee torque of Eq. 9 [N·m], flexion positive.
    pub torque_nm: f64,
    /// Stiffness trend index of Eq. 10 [N·m].
    pub stiffness_trend_index_nm: f64,
}

impl KneeModel {
    /// Evaluates the model for processed EMG values `excitations` (one per unit, in the
    /// model's unit order) at knee angle and velocity in radians (flexion positive), with every
    /// second joint at 0 (the paper's knee-only form for units without multi-joint terms).
    pub fn evaluate(
        &self,
        excitations: &[f64],
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
    ) -> KneeState {
        self.evaluate_with(
            excitations,
            knee_angle_rad,
            knee_velocity_rad_per_s,
            [0.0; 2],
        )
    }

    /// [`KneeModel::evaluate`] with the second joints' angles (radians, indexed by
    /// [`crate::SecondJoint::index`]) entering the multi-joint geometry of Eq. 6.
    pub fn evaluate_with(
        &self,
        excitations: &[f64],
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
        second_joint_rad: [f64; 2],
    ) -> KneeState {
        // Each unit's offset computed where it is used: `evaluate` runs once per simulated
        // sample, so no per-call buffer of offsets.
        self.evaluate_each(
            excitations,
            knee_angle_rad,
            knee_velocity_rad_per_s,
            |_, unit| {
                let phi = unit
                    .geometry
                    .joint
                    .map_or(0.0, |j| second_joint_rad[j.index()]);
                unit.geometry.offset(knee_angle_rad, phi)
            },
        )
    }

    /// [`KneeModel::evaluate`] with each unit's geometry offset given (one per unit, or none
    /// for the paper's form): what Eq. 6–7 add beyond C0 + C1·θ + C2·θ², from the multi-joint
    /// terms or from a measured length and moment arm (see the calibrate crate's
    /// `timing::UnitGeometry`). The units' own `geometry` terms are not added again.
    pub fn evaluate_with_offsets(
        &self,
        excitations: &[f64],
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
        offsets: &[GeometryOffset],
    ) -> KneeState {
        self.evaluate_each(
            excitations,
            knee_angle_rad,
            knee_velocity_rad_per_s,
            |i, _| offsets.get(i).copied().unwrap_or(GeometryOffset::NONE),
        )
    }

    /// Eq. 9 and 10 over the units, unit `i`'s geometry offset from `offset_of(i, unit)`.
    fn evaluate_each(
        &self,
        excitations: &[f64],
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
        offset_of: impl Fn(usize, &MuscleTendonUnit) -> GeometryOffset,
    ) -> KneeState {
        let mut muscles = Vec::with_capacity(self.units.len());
        let (mut flexor, mut extensor) = (0.0, 0.0);
        for (i, unit) in self.units.iter().enumerate() {
            let state = unit.evaluate_at(
                &self.options,
                excitations[i],
                knee_angle_rad,
                knee_velocity_rad_per_s,
                offset_of(i, unit),
            );
            match unit.muscle.group() {
                MuscleGroup::Flexor => flexor += state.flexion_torque_nm,
                MuscleGroup::Extensor => extensor += state.flexion_torque_nm,
            }
            muscles.push(state);
        }
        KneeState {
            muscles,
            flexor_torque_nm: flexor,
            extensor_torque_nm: extensor,
            // Eq. 9 with the flexors as agonists of the flexion-positive convention:
            // τ = |Σ flexor τ_i| − |Σ extensor τ_i|. While every moment arm keeps its
            // anatomical sign this equals the signed sum Σ τ_i.
            torque_nm: flexor.abs() - extensor.abs(),
            stiffness_trend_index_nm: flexor.abs() + extensor.abs(),
        }
    }

    /// The unit for one muscle. Panics if the model lacks it; see [`KneeModel::position`].
    pub fn unit(&self, muscle: Muscle) -> &MuscleTendonUnit {
        &self.units[self.position(muscle).expect("the model has this muscle")]
    }

    /// Where `muscle` stands in the unit order, if the model has it.
    pub fn position(&self, muscle: Muscle) -> Option<usize> {
        self.units.iter().position(|u| u.muscle == muscle)
    }

    /// The model's muscles in unit order.
    pub fn muscles(&self) -> Vec<Muscle> {
        self.units.iter().map(|u| u.muscle).collect()
    }
}

/// Joint stiffness of Eq. 11, `K = α·STI + β` (α in rad⁻¹, β in N·m/rad).
pub fn joint_stiffness_nm_per_rad(
    stiffness_trend_index_nm: f64,
    alpha_per_rad: f64,
    beta_nm_per_rad: f64,
) -> f64 {
    alpha_per_rad * stiffness_trend_index_nm + beta_nm_per_rad
}
