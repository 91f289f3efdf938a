//! One synthetic trial: knee motion, exoskeleton and gravity torques (paper 000 Eq. 12–13),
//! the excitations that produce the required torque, and the noise-free signals.

use emgpipe_model::{activation_from_excitation, KneeModel, Muscle};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::excitation::{solve_excitations, CoContraction};
use crate::protocol::{KneeMotion, Task, TrialSpec};
use crate::subject::SyntheticSubject;
use crate::SimulationError;

/// Noise-free signals on the encoder clock.
#[derive(Debug, Clone, Default)]
pub struct TrialSignals {
    /// The encoder rate [Hz].
    pub rate_hz: f64,
    /// Knee angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// Knee angular velocity [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// Knee angular acceleration [rad/s²].
    pub knee_acceleration_rad_per_s2: Vec<f64>,
    /// The exoskeleton's equilibrium angle [rad].
    pub exo_equilibrium_rad: Vec<f64>,
    /// The exoskeleton's stiffness [N·m/rad].
    pub exo_stiffness_nm_per_rad: Vec<f64>,
    /// τ_e = K_s θ_s: the load the exoskeleton puts on the knee.
    pub exo_torque_nm: Vec<f64>,
    /// τ_g of Eq. 13 [N·m].
    pub gravity_torque_nm: Vec<f64>,
    /// The human torque τ_h the muscles produce [N·m].
    pub human_torque_nm: Vec<f64>,
    /// The true model's torque (Eq. 9) [N·m].
    pub model_torque_nm: Vec<f64>,
    /// The stiffness trend index of Eq. 11 [N·m].
    pub stiffness_trend_index_nm: Vec<f64>,
    /// Excitations u_i, the processed EMG, per sample (0–1).
    pub excitation: Vec<[f64; 6]>,
    /// Activations a_i of Eq. 1, per sample.
    pub activation: Vec<[f64; 6]>,
    /// Times of movement onsets and stops (motion artifacts happen there).
    pub movement_events_s: Vec<f64>,
}

impl TrialSignals {
    /// Samples.
    pub fn len(&self) -> usize {
        self.knee_angle_rad.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.knee_angle_rad.is_empty()
    }

    /// τ_e + τ_g at sample k: what Eq. 13 measures when the sensors are perfect.
    pub fn quasi_static_torque_nm(&self, k: usize) -> f64 {
        self.exo_torque_nm[k] + self.gravity_torque_nm[k]
    }
}

/// Peak torque targets of a trial's excursion [N·m]: the subject is asked to move "with the
/// minimum possible contraction" (paper 000 §3.1), so the torque stays well inside capacity.
const TARGET_TORQUE_NM: std::ops::Range<f64> = 12.0..32.0;

/// Simulates one trial. Retries with a smaller excursion when the required torque would exceed
/// what the subject's muscles can produce somewhere along the path.
pub fn simulate_trial(
    subject: &SyntheticSubject,
    model: &KneeModel,
    spec: &TrialSpec,
    rate_hz: f64,
    rng: &mut ChaCha8Rng,
) -> Result<TrialSignals, SimulationError> {
    let tonic: [f64; 6] = std::array::from_fn(|_| rng.random_range(0.01..0.03));
    let co = CoContraction {
        tonic,
        antagonist_per_nm: rng.random_range(0.0015..0.003),
    };
    if spec.task.is_mvc() {
        return simulate_mvc(subject, model, spec, rate_hz, &co);
    }
    let mut target = rng.random_range(TARGET_TORQUE_NM);
    let move_s = rng.random_range(2.0..3.0);
    let hold_s = rng.random_range(0.5..1.0);
    let sway = (0..3)
        .map(|_| {
            (
                rng.random_range(0.05..0.25_f64).to_radians(),
                rng.random_range(0.3..1.5),
                rng.random_range(0.0..std::f64::consts::TAU),
            )
        })
        .collect::<Vec<_>>();
    let mut last = None;
    for _attempt in 0..6 {
        let motion = plan_motion(subject, spec, target, move_s, hold_s, sway.clone());
        match integrate(subject, model, spec, &motion, rate_hz, &co) {
            Ok(signals) => return Ok(signals),
            Err(e) => last = Some(e),
        }
        target *= 0.75;
    }
    Err(last.expect("at least one attempt"))
}

/// Start and peak angles for a quasi-static excursion that reaches about `target` N·m.
fn plan_motion(
    subject: &SyntheticSubject,
    spec: &TrialSpec,
    target_nm: f64,
    move_s: f64,
    hold_s: f64,
    sway: Vec<(f64, f64, f64)>,
) -> KneeMotion {
    let vertical = spec.task.shank_vertical_knee_angle_rad();
    let gravity = subject.gravity_moment_nm();
    let k = spec.exo_stiffness_nm_per_rad;
    // Excursion δ from the start where K·δ + m g l sin δ reaches the target (both tasks start
    // with the shank vertical at the exoskeleton equilibrium), by bisection.
    let (low, _) = emgpipe_model::roots::bisect(0.0, 1.4, 60, 0.0, |delta| {
        k * delta + gravity * delta.sin() >= target_nm
    });
    let excursion = low.clamp(8f64.to_radians(), 75f64.to_radians());
    let (start_rad, peak_rad) = match spec.task {
        Task::Flexion => (
            vertical + 2f64.to_radians(),
            vertical + 2f64.to_radians() + excursion,
        ),
        _ => (vertical, vertical - excursion),
    };
    KneeMotion {
        start_rad,
        peak_rad,
        rest_s: 0.75,
        move_s,
        hold_s,
        sway,
    }
}

fn integrate(
    subject: &SyntheticSubject,
    model: &KneeModel,
    spec: &TrialSpec,
    motion: &KneeMotion,
    rate_hz: f64,
    co: &CoContraction,
) -> Result<TrialSignals, SimulationError> {
    let n = (motion.duration_s() * rate_hz).round() as usize;
    let vertical = spec.task.shank_vertical_knee_angle_rad();
    let mut s = TrialSignals {
        rate_hz,
        ..TrialSignals::default()
    };
    let up = motion.rest_s;
    let down = motion.rest_s + motion.move_s + motion.hold_s;
    s.movement_events_s = vec![up, up + motion.move_s, down, down + motion.move_s];
    for k in 0..n {
        let t = k as f64 / rate_hz;
        let (q, qd, qdd) = motion.at(t);
        let exo = spec.exo_stiffness_nm_per_rad * (q - spec.exo_equilibrium_rad);
        let gravity = subject.gravity_moment_nm() * (q - vertical).sin(); // Eq. 13
                                                                          // Eq. 12: J q̈ + D q̇ + τ_g + τ_e.
        let human = subject.inertia_kg_m2 * qdd + subject.damping_nm_s_per_rad * qd + gravity + exo;
        let floors = co.floors(human);
        let u = solve_excitations(model, human, q, qd, &floors).map_err(|e| {
            SimulationError::Infeasible {
                subject: subject.id.clone(),
                trial: format!(
                    "{} (t = {t:.3} s needs {:.1} N·m, range {:.1}..{:.1})",
                    spec.id, e.required_nm, e.achievable_min_nm, e.achievable_max_nm
                ),
            }
        })?;
        push_sample(&mut s, model, spec, q, qd, qdd, exo, gravity, human, u);
    }
    Ok(s)
}

/// MVC: isometric against the exoskeleton's mechanical lock, which bypasses the series spring,
/// so no torque is measured: these trials only give the EMG amplitude at full excitation.
fn simulate_mvc(
    subject: &SyntheticSubject,
    model: &KneeModel,
    spec: &TrialSpec,
    rate_hz: f64,
    co: &CoContraction,
) -> Result<TrialSignals, SimulationError> {
    let (rest, ramp, hold) = (0.75, 1.0, 2.0);
    let duration = 2.0 * rest + 2.0 * ramp + hold;
    let n = (duration * rate_hz).round() as usize;
    let q = spec.exo_equilibrium_rad;
    let agonist_is_flexor = spec.task == Task::MvcFlexion;
    let mut s = TrialSignals {
        rate_hz,
        movement_events_s: vec![rest, rest + 2.0 * ramp + hold],
        ..Default::default()
    };
    for k in 0..n {
        let t = k as f64 / rate_hz;
        let effort = if t < rest {
            0.0
        } else if t < rest + ramp {
            smoothstep((t - rest) / ramp)
        } else if t < rest + ramp + hold {
            1.0
        } else if t < rest + 2.0 * ramp + hold {
            1.0 - smoothstep((t - rest - ramp - hold) / ramp)
        } else {
            0.0
        };
        let u = Muscle::PAPER.map(|m| {
            let agonist = (m.group() == emgpipe_model::MuscleGroup::Flexor) == agonist_is_flexor;
            let tonic = co.tonic[m.index()];
            if agonist {
                tonic + (1.0 - tonic) * effort
            } else {
                tonic + 0.15 * effort
            }
        });
        let gravity =
            subject.gravity_moment_nm() * (q - spec.task.shank_vertical_knee_angle_rad()).sin();
        let human = model.evaluate(&u, q, 0.0).torque_nm;
        push_sample(&mut s, model, spec, q, 0.0, 0.0, 0.0, gravity, human, u);
    }
    Ok(s)
}

fn smoothstep(x: f64) -> f64 {
    x * x * (3.0 - 2.0 * x)
}

#[allow(clippy::too_many_arguments)]
fn push_sample(
    s: &mut TrialSignals,
    model: &KneeModel,
    spec: &TrialSpec,
    q: f64,
    qd: f64,
    qdd: f64,
    exo: f64,
    gravity: f64,
    human: f64,
    u: [f64; 6],
) {
    let state = model.evaluate(&u, q, qd);
    s.knee_angle_rad.push(q);
    s.knee_velocity_rad_per_s.push(qd);
    s.knee_acceleration_rad_per_s2.push(qdd);
    s.exo_equilibrium_rad.push(spec.exo_equilibrium_rad);
    s.exo_stiffness_nm_per_rad
        .push(spec.exo_stiffness_nm_per_rad);
    s.exo_torque_nm.push(exo);
    s.gravity_torque_nm.push(gravity);
    s.human_torque_nm.push(human);
    s.model_torque_nm.push(state.torque_nm);
    s.stiffness_trend_index_nm
        .push(state.stiffness_trend_index_nm);
    s.excitation.push(u);
    s.activation.push(Muscle::PAPER.map(|m| {
        activation_from_excitation(u[m.index()], model.unit(m).parameters.activation_shape)
    }));
}
