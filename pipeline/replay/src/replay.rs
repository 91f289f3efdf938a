//! The replay loop: a human (recorded or synthetic), a controller at its rate, the plant of
//! Eq. 18 integrated by RK4 between controller steps, and the series of one run (its figures of
//! merit: [`crate::study::RunSeries::summary`]).

use crate::controller::{Command, Controller, Observation};
use crate::integrate::rk4_step;
use crate::plant::{SeaKnee, State};

/// The human side of a replay at one controller step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanOutput {
    /// τ_h applied to the plant (held over the step).
    pub torque_nm: f64,
    /// τ̂_h the controller sees (the EMG-driven model's estimate).
    pub torque_estimate_nm: f64,
    /// The STI the controller sees.
    pub stiffness_trend_index: f64,
    /// Torque of the environment on the human link, not counted as the human's (the chair
    /// before seat-off); applied to the plant with `torque_nm`.
    pub environment_torque_nm: f64,
}

/// The human side of a replay: what it applies and what the controller is told.
pub trait Human {
    /// At time `t` with the plant in `state` and the exoskeleton applying `spring_torque_nm`.
    fn output(&mut self, time_s: f64, state: &State, spring_torque_nm: f64) -> HumanOutput;
}

/// Recorded input, as paper 000 §6.2 replays its experiment: τ̂_h and STI from the calibrated
/// model on a trial's EMG, τ̂_h also taken as the torque the human applied. Sample-and-hold at
/// the recording's rate.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedHuman {
    /// The recording's rate [Hz].
    pub rate_hz: f64,
    /// τ̂_h per sample [N·m].
    pub torque_nm: Vec<f64>,
    /// STI per sample.
    pub stiffness_trend_index: Vec<f64>,
}

impl Human for RecordedHuman {
    fn output(&mut self, time_s: f64, _state: &State, _spring: f64) -> HumanOutput {
        let n = self.torque_nm.len();
        let k = ((time_s * self.rate_hz).floor().max(0.0) as usize).min(n.saturating_sub(1));
        HumanOutput {
            torque_nm: self.torque_nm[k],
            torque_estimate_nm: self.torque_nm[k],
            stiffness_trend_index: self.stiffness_trend_index[k],
            environment_torque_nm: 0.0,
        }
    }
}

/// One replay's time series, one row per controller step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReplaySeries {
    /// Time [s].
    pub time_s: Vec<f64>,
    /// Human-link (knee) angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// Knee angular velocity [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// Exoskeleton-link angle [rad].
    pub exo_angle_rad: Vec<f64>,
    /// θ_ref [rad].
    pub position_reference_rad: Vec<f64>,
    /// K_ref [N·m/rad].
    pub stiffness_reference_nm_per_rad: Vec<f64>,
    /// τ_ref [N·m].
    pub torque_reference_nm: Vec<f64>,
    /// τ_e at the link side.
    pub motor_torque_nm: Vec<f64>,
    /// τ_s = K_s·θ_s, the torque the exoskeleton applies to the knee.
    pub exo_torque_nm: Vec<f64>,
    /// τ_h applied to the plant [N·m].
    pub human_torque_nm: Vec<f64>,
    /// τ̂_h and STI as the controller saw them.
    pub human_torque_estimate_nm: Vec<f64>,
    /// See `human_torque_estimate_nm`.
    pub stiffness_trend_index: Vec<f64>,
    /// θ_s, the spring's deflection [rad].
    pub spring_deflection_rad: Vec<f64>,
}

/// Runs `duration_s` at `controller_rate_hz`, integrating the plant with `substeps` RK4 steps per
/// controller period.
pub fn replay(
    plant: &SeaKnee,
    controller: &mut dyn Controller,
    human: &mut dyn Human,
    initial: State,
    duration_s: f64,
    controller_rate_hz: f64,
    substeps: usize,
) -> ReplaySeries {
    let dt = 1.0 / controller_rate_hz;
    let h = dt / substeps.max(1) as f64;
    let steps = (duration_s * controller_rate_hz).round() as usize;
    let mut out = ReplaySeries::default();
    let mut x = initial;
    for k in 0..=steps {
        let t = k as f64 * dt;
        let spring = plant.spring_torque_nm(&x);
        let person = human.output(t, &x, spring);
        let command: Command = controller.command(
            plant,
            &Observation {
                time_s: t,
                state: x,
                human_torque_estimate_nm: person.torque_estimate_nm,
                stiffness_trend_index: person.stiffness_trend_index,
            },
            dt,
        );
        out.time_s.push(t);
        out.knee_angle_rad.push(x[0]);
        out.knee_velocity_rad_per_s.push(x[1]);
        out.exo_angle_rad.push(x[2]);
        out.position_reference_rad
            .push(command.position_reference_rad);
        out.stiffness_reference_nm_per_rad
            .push(command.stiffness_reference_nm_per_rad);
        out.torque_reference_nm.push(command.torque_reference_nm);
        out.motor_torque_nm.push(command.motor_torque_nm);
        out.exo_torque_nm.push(spring);
        out.human_torque_nm.push(person.torque_nm);
        out.human_torque_estimate_nm.push(person.torque_estimate_nm);
        out.stiffness_trend_index.push(person.stiffness_trend_index);
        out.spring_deflection_rad.push(x[2] - x[0]);
        if k == steps {
            break;
        }
        for _ in 0..substeps.max(1) {
            x = rk4_step(&x, h, |s| {
                plant.derivative(
                    s,
                    person.torque_nm + person.environment_torque_nm,
                    command.motor_torque_nm,
                )
            });
        }
    }
    out
}
