//! The knee joint: torque (paper 000 Eq. 9), stiffness trend index (Eq. 10) and stiffness (Eq. 11).

use crate::muscle::{ModelOptions, Muscle, MuscleGroup, MuscleState, MuscleTendonUnit};

/// The six-muscle EMG-driven knee model of paper 000 §2, one unit per [`Muscle::ALL`] entry.
#[derive(Debug, Clone, PartialEq)]
pub struct KneeModel {
    pub units: [MuscleTendonUnit; 6],
    pub options: ModelOptions,
}

/// The model's outputs at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KneeState {
    pub muscles: [MuscleState; 6],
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
    /// Evaluates the model for the six processed EMG values `excitations` (in [`Muscle::ALL`]
    /// order) at knee angle and velocity in radians (flexion positive).
    pub fn evaluate(
        &self,
        excitations: &[f64; 6],
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
    ) -> KneeState {
        let mut muscles = [MuscleState::default(); 6];
        let (mut flexor, mut extensor) = (0.0, 0.0);
        for (i, unit) in self.units.iter().enumerate() {
            let state = unit.evaluate(
                &self.options,
                excitations[i],
                knee_angle_rad,
                knee_velocity_rad_per_s,
            );
            match unit.muscle.group() {
                MuscleGroup::Flexor => flexor += state.flexion_torque_nm,
                MuscleGroup::Extensor => extensor += state.flexion_torque_nm,
            }
            muscles[i] = state;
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

    /// The unit for one muscle.
    pub fn unit(&self, muscle: Muscle) -> &MuscleTendonUnit {
        &self.units[muscle.index()]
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
