//! The human + series-elastic exoskeleton plant of paper 000 §6.1, Eq. 17–18:
//!
//! ```text
//! [I_h 0; 0 I_e]·[q̈; θ̈_e] + [B_h 0; 0 B_e]·[q̇; θ̇_e] + [K_s −K_s; −K_s K_s]·[q; θ_e]
//!     = [τ_h − m_h·g·l·sin q; τ_e]
//! ```
//!
//! q is the knee (link) angle, θ_e = θ_m/N the motor angle reflected through the gear, τ_e the
//! motor torque at the link side, I_h = m_h·l², I_e = N²·J_m, B_e = N²·B_m. The spring deflection
//! is θ_s = θ_e − q (paper 000 §6.2) and the torque the exoskeleton applies to the knee is
//! τ_s = K_s·θ_s. Angles in rad, torques in N·m.
//!
//! **The gravity term as printed is not physical for a knee angle.** Eq. 18 subtracts
//! m_h·g·l·sin q, which pulls towards q = 0; with the shank fixed and the lumped body on the thigh
//! (paper 000 Fig. 8), gravity pulls the body down, i.e. towards more knee flexion, with
//! m_h·g·l·sin(flexion). emgpipe therefore reads q as the knee flexion of the model (0 standing,
//! π/2 seated, flexion positive, the same convention as τ̂_h from Eq. 9) and adds the gravity
//! torque: I_h·q̈ = τ_h + m_h·g·l·sin q − B_h·q̇ + τ_s ([`Gravity::Flexion`], the default).
//! [`Gravity::AsPrinted`] keeps Eq. 18's sign for comparison with the paper's figures.

use serde::{Deserialize, Serialize};

const GRAVITY_M_PER_S2: f64 = 9.81;

/// Constants of Eq. 18. Defaults: paper 000 §6.2 (M_h = 60 kg, B_h = 2.5 N·m·s/rad,
/// I_e = 0.36 kg·m², B_e = 0.607 N·m·s/rad, K_s = 200 N·m/rad, N = 100).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeaKneeParameters {
    /// m_h: thigh, pelvis and torso lumped into one body.
    pub body_mass_kg: f64,
    /// l: knee centre to the lumped body's centre of mass. The paper does not give it; 0.35 m is
    /// the thigh length (≈ 0.245 × 1.75 m stature, Winter 2009) plus the lift of the trunk's centre
    /// of mass over the hip in a seated posture, projected on the thigh: about half a thigh again
    /// would overstate it, the bare thigh (0.43 m to the hip) would put the body's mass at the hip.
    /// With it, I_h = 7.35 kg·m² and the static gravity torque peaks at m_h·g·l = 206 N·m.
    pub com_distance_m: f64,
    /// B_h: knee damping, the middle of the 1–5 N·m·s/rad range the paper cites.
    pub human_damping_nm_s_per_rad: f64,
    /// I_e = N²·J_m.
    pub exo_inertia_kg_m2: f64,
    /// B_e = N²·B_m.
    pub exo_damping_nm_s_per_rad: f64,
    /// K_s.
    pub series_stiffness_nm_per_rad: f64,
    /// N (only for reporting motor-side quantities).
    pub gear_ratio: f64,
}

impl Default for SeaKneeParameters {
    fn default() -> Self {
        Self {
            body_mass_kg: 60.0,
            com_distance_m: 0.35,
            human_damping_nm_s_per_rad: 2.5,
            exo_inertia_kg_m2: 0.36,
            exo_damping_nm_s_per_rad: 0.607,
            series_stiffness_nm_per_rad: 200.0,
            gear_ratio: 100.0,
        }
    }
}

/// [q, q̇, θ_e, θ̇_e].
pub type State = [f64; 4];

/// How gravity enters the knee equation (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gravity {
    /// +m_h·g·l·sin q: the body's weight flexes the knee (q = flexion).
    #[default]
    Flexion,
    /// −m_h·g·l·sin q, as Eq. 18 prints it.
    AsPrinted,
    /// No gravity (a horizontal leg; for checks).
    Off,
}

/// The plant of Eq. 18.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeaKnee {
    /// Eq. 18's constants.
    pub parameters: SeaKneeParameters,
    /// Which way gravity acts on the human link.
    pub gravity: Gravity,
}

impl SeaKnee {
    /// The plant of `parameters`, gravity flexing the knee.
    pub fn new(parameters: SeaKneeParameters) -> Self {
        Self {
            parameters,
            gravity: Gravity::Flexion,
        }
    }

    fn weight_moment_nm(&self) -> f64 {
        self.parameters.body_mass_kg * GRAVITY_M_PER_S2 * self.parameters.com_distance_m
    }

    /// I_h = m_h·l².
    pub fn human_inertia_kg_m2(&self) -> f64 {
        self.parameters.body_mass_kg * self.parameters.com_distance_m.powi(2)
    }

    /// The gravity torque on the knee, in the direction of q.
    pub fn gravity_torque_nm(&self, q: f64) -> f64 {
        match self.gravity {
            Gravity::Flexion => self.weight_moment_nm() * q.sin(),
            Gravity::AsPrinted => -self.weight_moment_nm() * q.sin(),
            Gravity::Off => 0.0,
        }
    }

    /// τ_s = K_s·(θ_e − q): the torque the exoskeleton applies to the knee.
    pub fn spring_torque_nm(&self, x: &State) -> f64 {
        self.parameters.series_stiffness_nm_per_rad * (x[2] - x[0])
    }

    /// ẋ of Eq. 18 for human torque τ_h and motor torque τ_e (link side).
    pub fn derivative(&self, x: &State, human_torque_nm: f64, motor_torque_nm: f64) -> State {
        let p = &self.parameters;
        let spring = self.spring_torque_nm(x);
        let q_ddot = (human_torque_nm + self.gravity_torque_nm(x[0])
            - p.human_damping_nm_s_per_rad * x[1]
            + spring)
            / self.human_inertia_kg_m2();
        let theta_ddot =
            (motor_torque_nm - p.exo_damping_nm_s_per_rad * x[3] - spring) / p.exo_inertia_kg_m2;
        [x[1], q_ddot, x[3], theta_ddot]
    }

    /// Kinetic + spring + gravitational energy (the potential whose negative gradient is the
    /// gravity torque). With τ_h = τ_e = 0 it can only decrease: its rate is −B_h·q̇² − B_e·θ̇_e².
    pub fn energy_j(&self, x: &State) -> f64 {
        let p = &self.parameters;
        let kinetic = 0.5 * self.human_inertia_kg_m2() * x[1].powi(2)
            + 0.5 * p.exo_inertia_kg_m2 * x[3].powi(2);
        let spring = 0.5 * p.series_stiffness_nm_per_rad * (x[2] - x[0]).powi(2);
        let gravity = match self.gravity {
            Gravity::Flexion => self.weight_moment_nm() * (x[0].cos() - 1.0),
            Gravity::AsPrinted => self.weight_moment_nm() * (1.0 - x[0].cos()),
            Gravity::Off => 0.0,
        };
        kinetic + spring + gravity
    }
}
