//! Muscle excitations that make the true model produce a required knee torque, by static
//! optimization with a co-contraction floor.
//!
//! At each instant the agonists' activations minimize Σ a_i² subject to the model torque
//! (paper 000 Eq. 9) equalling the required torque, with every activation bounded below by a
//! floor and above by 1. With each muscle's torque nearly linear in its activation, the optimum
//! is `a_i = clamp(s·w_i, floor_i, 1)` with `w_i` the muscle's torque per unit activation, and
//! the scalar drive `s` is found by a bracketed root search on the exact model. The antagonists'
//! floor grows with the torque magnitude, as measured co-contraction does (e.g. Kellis 1998,
//! "Quantification of quadriceps and hamstring antagonist activity", Sports Med.).

use emgpipe_model::{excitation_from_activation, KneeModel, Muscle, MuscleGroup};

/// Tonic and torque-proportional co-contraction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoContraction {
    /// Minimum activation of every muscle during the trial.
    pub tonic: [f64; 6],
    /// Extra antagonist activation per N·m of required torque.
    pub antagonist_per_nm: f64,
}

impl CoContraction {
    /// Each muscle's lowest excitation while the knee needs `required_torque_nm`: the tonic level, plus the antagonists' share (at most 0.5).
    pub fn floors(&self, required_torque_nm: f64) -> [f64; 6] {
        let mut floors = self.tonic;
        for m in Muscle::PAPER {
            let antagonist = match m.group() {
                MuscleGroup::Flexor => required_torque_nm < 0.0,
                MuscleGroup::Extensor => required_torque_nm > 0.0,
            };
            if antagonist {
                floors[m.index()] = (floors[m.index()]
                    + self.antagonist_per_nm * required_torque_nm.abs())
                .min(0.5);
            }
        }
        floors
    }
}

/// The required torque lies outside what the muscles can produce at this angle and velocity.
#[derive(Debug, Clone, PartialEq)]
pub struct Infeasible {
    /// The torque asked for [N·m].
    pub required_nm: f64,
    /// The lowest torque the muscles can give here [N·m].
    pub achievable_min_nm: f64,
    /// The highest torque the muscles can give here [N·m].
    pub achievable_max_nm: f64,
}

/// Excitations u_i (processed EMG, 0–1) that produce `required_torque_nm`.
pub fn solve_excitations(
    model: &KneeModel,
    required_torque_nm: f64,
    knee_angle_rad: f64,
    knee_velocity_rad_per_s: f64,
    floors: &[f64; 6],
) -> Result<[f64; 6], Infeasible> {
    let weights = torque_per_activation(model, knee_angle_rad, knee_velocity_rad_per_s);
    let excitations_for = |drive: f64| -> [f64; 6] {
        let mut activation = *floors;
        for m in Muscle::PAPER {
            let i = m.index();
            let driven = match m.group() {
                MuscleGroup::Flexor => drive > 0.0,
                MuscleGroup::Extensor => drive < 0.0,
            };
            if driven {
                activation[i] = (drive.abs() * weights[i]).clamp(floors[i], 1.0);
            }
        }
        Muscle::PAPER.map(|m| {
            excitation_from_activation(
                activation[m.index()],
                model.unit(m).parameters.activation_shape,
            )
        })
    };
    let torque_at = |drive: f64| {
        model
            .evaluate(
                &excitations_for(drive),
                knee_angle_rad,
                knee_velocity_rad_per_s,
            )
            .torque_nm
            - required_torque_nm
    };
    let min_weight = weights
        .iter()
        .cloned()
        .filter(|w| *w > 0.0)
        .fold(f64::INFINITY, f64::min);
    let saturation = if min_weight.is_finite() {
        1.0 / min_weight
    } else {
        1.0
    };
    let (mut low, mut high) = (-saturation, saturation);
    let (mut f_low, mut f_high) = (torque_at(low), torque_at(high));
    if f_low > 0.0 || f_high < 0.0 {
        return Err(Infeasible {
            required_nm: required_torque_nm,
            achievable_min_nm: f_low + required_torque_nm,
            achievable_max_nm: f_high + required_torque_nm,
        });
    }
    // Illinois regula falsi: superlinear on this smooth monotone function, never leaves the bracket.
    let mut side = 0;
    for _ in 0..200 {
        let drive = (low * f_high - high * f_low) / (f_high - f_low);
        let f = torque_at(drive);
        if f.abs() < 1e-10 || (high - low) < 1e-15 {
            return Ok(excitations_for(drive));
        }
        if f < 0.0 {
            low = drive;
            f_low = f;
            if side == -1 {
                f_high *= 0.5;
            }
            side = -1;
        } else {
            high = drive;
            f_high = f;
            if side == 1 {
                f_low *= 0.5;
            }
            side = 1;
        }
    }
    let drive = 0.5 * (low + high);
    Ok(excitations_for(drive))
}

/// |∂τ_i/∂a_i| around half activation: each muscle's torque capacity at this posture.
fn torque_per_activation(
    model: &KneeModel,
    knee_angle_rad: f64,
    knee_velocity_rad_per_s: f64,
) -> [f64; 6] {
    Muscle::PAPER.map(|m| {
        let unit = model.unit(m);
        let shape = unit.parameters.activation_shape;
        let torque = |a: f64| {
            unit.evaluate(
                &model.options,
                excitation_from_activation(a, shape),
                knee_angle_rad,
                knee_velocity_rad_per_s,
            )
            .flexion_torque_nm
        };
        // Floor the weight so a slack muscle still gets a (useless) share instead of a division by 0.
        ((torque(0.75) - torque(0.25)) / 0.5).abs().max(1e-6)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use emgpipe_model::{ModelOptions, ParameterSet};

    #[test]
    fn solution_meets_the_torque_and_respects_floors() {
        let model = ParameterSet::gait2392().model(ModelOptions::default());
        let co = CoContraction {
            tonic: [0.02; 6],
            antagonist_per_nm: 0.002,
        };
        for &(torque, angle_deg) in &[(25.0, 40.0), (-30.0, 60.0), (0.5, 10.0), (-5.0, 85.0)] {
            let floors = co.floors(torque);
            let q = f64::to_radians(angle_deg);
            let u = solve_excitations(&model, torque, q, 0.1, &floors).unwrap();
            let state = model.evaluate(&u, q, 0.1);
            assert!(
                (state.torque_nm - torque).abs() < 1e-8,
                "{torque} at {angle_deg}°: {}",
                state.torque_nm
            );
            for m in Muscle::PAPER {
                assert!(state.muscles[m.index()].activation >= floors[m.index()] - 1e-12);
                assert!(state.muscles[m.index()].activation <= 1.0 + 1e-12);
            }
            // Co-contraction: antagonists above the tonic floor.
            let antagonist = if torque > 0.0 {
                Muscle::VastusLateralis
            } else {
                Muscle::BicepsFemoris
            };
            assert!(state.muscles[antagonist.index()].activation > 0.02);
        }
    }

    #[test]
    fn impossible_torque_is_reported() {
        let model = ParameterSet::gait2392().model(ModelOptions::default());
        let err = solve_excitations(&model, 5000.0, 0.5, 0.0, &[0.01; 6]).unwrap_err();
        assert!(err.achievable_max_nm < 5000.0);
    }
}
