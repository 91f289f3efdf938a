//! A synthetic subject: true model parameters near nominal, and anthropometrics.

use emgpipe_model::{Muscle, MuscleParameters, ParameterSet};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Body-segment fractions of Winter, "Biomechanics and Motor Control of Human Movement"
/// (4th ed., 2009, Table 4.1): leg (shank) and foot mass as fractions of body mass, the leg's
/// centre of mass from the knee and its radius of gyration as fractions of the leg length.
const LEG_MASS_FRACTION: f64 = 0.0465;
const FOOT_MASS_FRACTION: f64 = 0.0145;
const LEG_COM_FRACTION: f64 = 0.433;
const LEG_GYRATION_FRACTION: f64 = 0.302;

/// A synthetic subject: true parameters and anthropometrics drawn around nominal.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSubject {
    /// The subject's id.
    pub id: String,
    /// The true parameters of the paper's six muscles, in [`Muscle::PAPER`] order.
    pub true_parameters: [MuscleParameters; 6],
    /// Their tendon slack lengths [m].
    pub tendon_slack_lengths_m: [f64; 6],
    /// Body mass [kg].
    pub body_mass_kg: f64,
    /// Shank and foot, m_sh of Eq. 13.
    pub shank_mass_kg: f64,
    /// m_lseg of Eq. 13.
    pub exo_lower_segment_mass_kg: f64,
    /// l_COM of Eq. 13: knee axis to the combined centre of mass.
    pub com_distance_m: f64,
    /// J of Eq. 12 about the knee axis.
    pub inertia_kg_m2: f64,
    /// D of Eq. 12.
    pub damping_nm_s_per_rad: f64,
}

impl SyntheticSubject {
    /// Draws a subject: every one of the 42 parameters uniformly within ±`spread` of nominal
    /// (a zero nominal, such as the biceps femoris pennation, stays zero).
    pub fn draw(id: String, nominal: &ParameterSet, spread: f64, rng: &mut ChaCha8Rng) -> Self {
        let true_parameters = paper_six(nominal).0.map(|p| {
            let values = p
                .to_array()
                .map(|v| v * (1.0 + rng.random_range(-spread..=spread)));
            MuscleParameters::from_array(values)
        });
        let body_mass_kg = rng.random_range(60.0..90.0);
        let leg_length_m: f64 = rng.random_range(0.40..0.46);
        let leg_mass = LEG_MASS_FRACTION * body_mass_kg;
        let foot_mass = FOOT_MASS_FRACTION * body_mass_kg;
        let shank_mass_kg = leg_mass + foot_mass;
        // The foot's centre of mass sits about 5 cm below and in front of the ankle.
        let leg_com = LEG_COM_FRACTION * leg_length_m;
        let foot_com = leg_length_m + 0.05;
        let exo_lower_segment_mass_kg = rng.random_range(1.0..1.6);
        let exo_com = rng.random_range(0.15..0.25);
        let total = shank_mass_kg + exo_lower_segment_mass_kg;
        let com_distance_m =
            (leg_mass * leg_com + foot_mass * foot_com + exo_lower_segment_mass_kg * exo_com)
                / total;
        let leg_gyration = LEG_GYRATION_FRACTION * leg_length_m;
        let inertia_kg_m2 = leg_mass * (leg_com * leg_com + leg_gyration * leg_gyration)
            + foot_mass * foot_com * foot_com
            + exo_lower_segment_mass_kg * (exo_com * exo_com + 0.1 * 0.1);
        Self {
            id,
            true_parameters,
            tendon_slack_lengths_m: paper_six(nominal).1,
            body_mass_kg,
            shank_mass_kg,
            exo_lower_segment_mass_kg,
            com_distance_m,
            inertia_kg_m2,
            damping_nm_s_per_rad: rng.random_range(0.5..1.5),
        }
    }

    /// (m_sh + m_lseg)·g·l_COM of Eq. 13 [N·m].
    pub fn gravity_moment_nm(&self) -> f64 {
        (self.shank_mass_kg + self.exo_lower_segment_mass_kg) * 9.81 * self.com_distance_m
    }

    /// The true parameters of `muscle`.
    pub fn parameters_of(&self, muscle: Muscle) -> &MuscleParameters {
        &self.true_parameters[muscle.index()]
    }
}

/// The paper's six muscles of `nominal`: the simulator generates the Table 1 protocol of
/// paper 000, whose model has exactly those (the cohort generator uses the shipped gait2392
/// set, which has them; a caller passing another set gets this panic's message).
pub fn paper_six(nominal: &ParameterSet) -> ([MuscleParameters; 6], [f64; 6]) {
    match (
        nominal.paper_parameters(),
        nominal.paper_tendon_slack_lengths_m(),
    ) {
        (Ok(p), Ok(s)) => (p, s),
        (Err(e), _) | (_, Err(e)) => {
            panic!("the synthetic cohort needs the paper's six muscles: {e}")
        }
    }
}
