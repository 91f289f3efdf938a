//! Controllers run at the controller rate (1 kHz, paper 000 §5): each step reads the plant and the
//! subject's signals and returns the motor torque (held until the next step).
//!
//! - [`TeleImpedance`]: paper 000 §5 — stiffness reference from the STI (Eq. 11 mapped onto
//!   [K_min, K_max]), equilibrium from the integrated estimated torque with a dead band (Eq. 16),
//!   torque reference of the virtual impedance (Eq. 15) with B_c = b·K_c, tracked by the inner
//!   torque loop of the series-elastic actuator.
//! - [`ZeroTorque`]: transparency, τ_ref = 0 through the same torque loop.
//! - [`TorqueAmplification`]: τ_ref = gain·τ̂_h.
//! - [`Off`]: the motor is unpowered (τ_e = 0): the passive exoskeleton.

use serde::{Deserialize, Serialize};

use crate::plant::{SeaKnee, State};

/// What a controller sees at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Time from the start of the replay [s].
    pub time_s: f64,
    /// The plant's state [q, q̇, θ_e, θ̇_e].
    pub state: State,
    /// τ̂_h: the EMG-driven model's estimate of the human torque (Eq. 9), flexion positive.
    pub human_torque_estimate_nm: f64,
    /// STI of Eq. 10 at this sample.
    pub stiffness_trend_index: f64,
}

/// What a controller commands, and the references behind it (for the replay tables).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// τ_e at the link side, after the actuator limit.
    pub motor_torque_nm: f64,
    /// τ_ref, the spring torque asked of the torque loop [N·m].
    pub torque_reference_nm: f64,
    /// K_ref, the stiffness of the virtual impedance [N·m/rad].
    pub stiffness_reference_nm_per_rad: f64,
    /// θ_ref, the virtual impedance's equilibrium [rad].
    pub position_reference_rad: f64,
}

/// The controllers a study runs, knee-plant and VSwing ones alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerKind {
    /// Paper 000 §5: stiffness from the STI, torque from the EMG-driven estimate.
    TeleImpedance,
    /// The measured human torque amplified by `gain` (paper 000 §7's comparison).
    TorqueAmplification {
        /// Assistance torque per unit of human torque.
        gain: f64,
    },
    /// Transparent mode: the motor tracks zero interaction torque.
    ZeroTorque,
    /// Motor off: the knee plant's unassisted baseline.
    Off,
    /// VSwing with the actuator detached: that study's unassisted baseline.
    Unassisted,
    /// Paper 001's oscillator-based adaptive controller.
    Ofac,
}

impl ControllerKind {
    /// The name in the `controller` column and in run ids.
    pub fn name(self) -> String {
        match self {
            ControllerKind::TeleImpedance => "tele_impedance".into(),
            ControllerKind::TorqueAmplification { gain } => format!("torque_amplification_{gain}"),
            ControllerKind::ZeroTorque => "zero_torque".into(),
            ControllerKind::Off => "off".into(),
            ControllerKind::Unassisted => "unassisted".into(),
            ControllerKind::Ofac => "ofac".into(),
        }
    }

    /// An unassisted run, the baseline its study's other runs are compared with.
    pub fn is_baseline(self) -> bool {
        matches!(self, ControllerKind::Off | ControllerKind::Unassisted)
    }
}

/// A knee controller run at the controller rate.
pub trait Controller {
    /// Which controller this is (its name in the tables).
    fn kind(&self) -> ControllerKind;
    /// One controller period `dt` [s].
    fn command(&mut self, plant: &SeaKnee, observation: &Observation, dt: f64) -> Command;
}

/// Limits of the CompAct-RS actuator (paper 000 Table 2): elastic torque ≤ 80 N·m, elastic
/// deflection ≤ 11° (which at K_s = 200 N·m/rad binds first, at 38.4 N·m), motor torque ≤ 1.53 N·m
/// before the 100:1 gear (153 N·m at the link).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorLimits {
    /// Largest spring torque [N·m].
    pub elastic_torque_nm: f64,
    /// Largest spring deflection [rad].
    pub elastic_deflection_rad: f64,
    /// Largest motor torque at the link, after the gear [N·m].
    pub motor_torque_link_nm: f64,
}

impl Default for ActuatorLimits {
    fn default() -> Self {
        Self {
            elastic_torque_nm: 80.0,
            elastic_deflection_rad: 11f64.to_radians(),
            motor_torque_link_nm: 1.53 * 100.0,
        }
    }
}

impl ActuatorLimits {
    /// The largest spring torque the actuator may be asked for at stiffness K_s.
    pub fn torque_reference_limit_nm(&self, series_stiffness: f64) -> f64 {
        self.elastic_torque_nm
            .min(series_stiffness * self.elastic_deflection_rad)
    }
}

/// The inner torque loop of the series-elastic actuator, which paper 000 does not specify: a PD
/// law on the spring torque, τ_e = τ_ref + k_p·(τ_ref − τ_s) − k_d·τ̇_s, saturated at the motor
/// limit. With the link held, it makes the spring torque a second-order response to τ_ref with
/// ω² = (1 + k_p)·K_s/I_e and 2ζω = (B_e + k_d·K_s)/I_e; the defaults k_p = 10, k_d = 0.19 s
/// give ω = 78 rad/s (12.4 Hz) and ζ = 0.69 at the §6.2 constants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TorqueLoop {
    /// k_p.
    pub proportional_gain: f64,
    /// k_d [s].
    pub derivative_gain_s: f64,
    /// The actuator's limits.
    pub limits: ActuatorLimits,
}

impl Default for TorqueLoop {
    fn default() -> Self {
        Self {
            proportional_gain: 10.0,
            derivative_gain_s: 0.19,
            limits: ActuatorLimits::default(),
        }
    }
}

impl TorqueLoop {
    /// (τ_e, the τ_ref actually tracked after the elastic limit).
    pub fn motor_torque(&self, plant: &SeaKnee, x: &State, torque_reference_nm: f64) -> (f64, f64) {
        let k_s = plant.parameters.series_stiffness_nm_per_rad;
        let limit = self.limits.torque_reference_limit_nm(k_s);
        let reference = torque_reference_nm.clamp(-limit, limit);
        let spring = plant.spring_torque_nm(x);
        let spring_rate = k_s * (x[3] - x[1]);
        let motor = reference + self.proportional_gain * (reference - spring)
            - self.derivative_gain_s * spring_rate;
        let motor_limit = self.limits.motor_torque_link_nm;
        (motor.clamp(-motor_limit, motor_limit), reference)
    }
}

/// What the equilibrium does while |τ̂_h| is inside the dead band of Eq. 16. The printed case
/// "0" cannot mean θ_ref = 0 (full extension would yank a seated user upright), so it is read as
/// "no update": [`DeadBand::Hold`] keeps θ_ref (the default: the assistance stays where the user
/// put it), [`DeadBand::Follow`] resets θ_ref to the exoskeleton's position, so the virtual spring
/// relaxes and the exoskeleton is transparent while the user is quiet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeadBand {
    /// Keep θ_ref.
    #[default]
    Hold,
    /// Reset θ_ref to the exoskeleton's position.
    Follow,
}

/// Settings of the tele-impedance controller (paper 000 §5, §7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleImpedanceSettings {
    /// Task stiffness range [K_min, K_max] the STI is mapped onto (§5 "stiffness mapping").
    pub min_stiffness_nm_per_rad: f64,
    /// See `min_stiffness_nm_per_rad`.
    pub max_stiffness_nm_per_rad: f64,
    /// STI extremes of the subject (from the calibration trials): STI_min ↦ K_min, STI_max ↦ K_max.
    pub sti_min: f64,
    /// See `sti_min`.
    pub sti_max: f64,
    /// b of B_c = b·K_c (0.01 s, §5).
    pub damping_ratio_s: f64,
    /// k_f of Eq. 16 [rad/(N·m·s)]: 0.034 standing up, 0.045 sitting down (§7).
    pub sensitivity: f64,
    /// a of Eq. 16 [N·m]: 1 N·m (§7).
    pub dead_band_nm: f64,
    /// What θ_ref does inside the dead band.
    pub dead_band: DeadBand,
    /// The exoskeleton's range of motion: θ_ref is kept inside it (0–120°, §4).
    pub min_angle_rad: f64,
    /// See `min_angle_rad`.
    pub max_angle_rad: f64,
    /// The inner torque loop.
    pub torque_loop: TorqueLoop,
}

impl Default for TeleImpedanceSettings {
    fn default() -> Self {
        Self {
            min_stiffness_nm_per_rad: 0.0,
            max_stiffness_nm_per_rad: 60.0,
            sti_min: 0.0,
            sti_max: 1.0,
            damping_ratio_s: 0.01,
            sensitivity: 0.034,
            dead_band_nm: 1.0,
            dead_band: DeadBand::Hold,
            min_angle_rad: 0.0,
            max_angle_rad: 120f64.to_radians(),
            torque_loop: TorqueLoop::default(),
        }
    }
}

/// Paper 000 §5: Eq. 11 (stiffness), Eq. 16 (equilibrium), Eq. 15 (torque reference).
#[derive(Debug, Clone, PartialEq)]
pub struct TeleImpedance {
    /// The controller's settings.
    pub settings: TeleImpedanceSettings,
    position_reference_rad: Option<f64>,
}

impl TeleImpedance {
    /// The controller of `settings`, or an error naming the setting out of range.
    pub fn new(settings: TeleImpedanceSettings) -> Result<Self, String> {
        let s = &settings;
        if s.sti_max.is_nan() || s.sti_min.is_nan() || s.sti_max <= s.sti_min {
            return Err(format!(
                "STI extremes must satisfy sti_min < sti_max, got {} and {}",
                s.sti_min, s.sti_max
            ));
        }
        if s.min_stiffness_nm_per_rad.is_nan()
            || s.min_stiffness_nm_per_rad < 0.0
            || s.max_stiffness_nm_per_rad < s.min_stiffness_nm_per_rad
        {
            return Err(format!(
                "stiffness range must satisfy 0 ≤ K_min ≤ K_max, got [{}, {}]",
                s.min_stiffness_nm_per_rad, s.max_stiffness_nm_per_rad
            ));
        }
        if s.sensitivity.is_nan()
            || s.sensitivity < 0.0
            || s.dead_band_nm.is_nan()
            || s.dead_band_nm < 0.0
        {
            return Err("k_f and the dead band a must be non-negative".into());
        }
        Ok(Self {
            settings,
            position_reference_rad: None,
        })
    }

    /// Eq. 11 mapped onto the task range: K_ref = K_min + (K_max − K_min)·(STI − STI_min)/(STI_max − STI_min),
    /// clamped to the range.
    pub fn stiffness_reference(&self, sti: f64) -> f64 {
        let s = &self.settings;
        let w = ((sti - s.sti_min) / (s.sti_max - s.sti_min)).clamp(0.0, 1.0);
        s.min_stiffness_nm_per_rad + w * (s.max_stiffness_nm_per_rad - s.min_stiffness_nm_per_rad)
    }
}

impl Controller for TeleImpedance {
    fn kind(&self) -> ControllerKind {
        ControllerKind::TeleImpedance
    }

    fn command(&mut self, plant: &SeaKnee, o: &Observation, dt: f64) -> Command {
        let s = self.settings;
        let x = &o.state;
        let previous = *self.position_reference_rad.get_or_insert(x[0]);
        let tau = o.human_torque_estimate_nm;
        // Eq. 16: integrate the torque outside the dead band, in the direction of the user's torque.
        let rate = if tau > s.dead_band_nm {
            s.sensitivity * (tau - s.dead_band_nm)
        } else if tau < -s.dead_band_nm {
            s.sensitivity * (tau + s.dead_band_nm)
        } else {
            0.0
        };
        let mut reference = match (rate == 0.0, s.dead_band) {
            (true, DeadBand::Follow) => x[2],
            _ => previous + rate * dt,
        };
        reference = reference.clamp(s.min_angle_rad, s.max_angle_rad);
        let reference_rate = (reference - previous) / dt;
        self.position_reference_rad = Some(reference);
        let stiffness = self.stiffness_reference(o.stiffness_trend_index);
        let damping = s.damping_ratio_s * stiffness;
        // Eq. 15.
        let torque_reference = stiffness * (reference - x[2]) + damping * (reference_rate - x[3]);
        let (motor, tracked) = s.torque_loop.motor_torque(plant, x, torque_reference);
        Command {
            motor_torque_nm: motor,
            torque_reference_nm: tracked,
            stiffness_reference_nm_per_rad: stiffness,
            position_reference_rad: reference,
        }
    }
}

/// Transparent mode: the torque loop holds the spring torque at zero.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ZeroTorque {
    /// The inner torque loop.
    pub torque_loop: TorqueLoop,
}

impl Controller for ZeroTorque {
    fn kind(&self) -> ControllerKind {
        ControllerKind::ZeroTorque
    }

    fn command(&mut self, plant: &SeaKnee, o: &Observation, _dt: f64) -> Command {
        let (motor, tracked) = self.torque_loop.motor_torque(plant, &o.state, 0.0);
        Command {
            motor_torque_nm: motor,
            torque_reference_nm: tracked,
            position_reference_rad: o.state[2],
            ..Command::default()
        }
    }
}

/// Torque amplification: τ_ref = gain·τ̂_h (the proportional EMG control paper 000 §5 contrasts
/// tele-impedance with).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueAmplification {
    /// Assistance torque per unit of τ̂_h.
    pub gain: f64,
    /// The inner torque loop.
    pub torque_loop: TorqueLoop,
}

impl Controller for TorqueAmplification {
    fn kind(&self) -> ControllerKind {
        ControllerKind::TorqueAmplification { gain: self.gain }
    }

    fn command(&mut self, plant: &SeaKnee, o: &Observation, _dt: f64) -> Command {
        let (motor, tracked) =
            self.torque_loop
                .motor_torque(plant, &o.state, self.gain * o.human_torque_estimate_nm);
        Command {
            motor_torque_nm: motor,
            torque_reference_nm: tracked,
            position_reference_rad: o.state[2],
            ..Command::default()
        }
    }
}

/// The motor unpowered: the passive exoskeleton (spring and reflected motor inertia only).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Off;

impl Controller for Off {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Off
    }

    fn command(&mut self, _plant: &SeaKnee, o: &Observation, _dt: f64) -> Command {
        Command {
            position_reference_rad: o.state[2],
            ..Command::default()
        }
    }
}
