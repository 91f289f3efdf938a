//! OFAC, the output-feedback assistive control of paper 001 (Eq. 1 and, linearized, Eq. 28),
//! replayed on the VSwing motion as the paper's §7.1 does for Fig. 19: the knee follows a
//! prescribed trajectory and the required human torque is found by inverse dynamics, without
//! the actuator (unassisted) and with it, its motor placed by OFAC.
//!
//! The motor is an ideal position source (§2: "the internal dynamics of the actuator are
//! neglected"): x_m = α·x_h + β·x̂̇_h, with x_h the measured actuator stroke (Eq. 46) and its rate
//! from the high-gain observer (Eq. 47) or, for checks, exact. The motor's rate, which the spring
//! damper B_s sees, is the derivative of that command (α·ẋ_h + β·dx̂₂/dt).

use serde::{Deserialize, Serialize};

use crate::observer::HighGainObserver;
use crate::vswing::VSwing;

/// Which VSwing equations the replay uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VSwingModel {
    /// Eq. 26–27 (linearized about standing).
    Linear,
    /// The two-link model of [`crate::vswing`].
    Nonlinear,
}

impl VSwingModel {
    /// The model's name in the `plant` column.
    pub fn name(self) -> &'static str {
        match self {
            Self::Linear => "vswing_linear",
            Self::Nonlinear => "vswing_nonlinear",
        }
    }
}

/// Where OFAC's ẋ_h comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VelocitySource {
    /// The true stroke rate (for checks against Eq. 29–30).
    Exact,
    /// Eq. 47, as the experiment of §7.3.
    Observer(HighGainObserver),
}

/// Eq. 1: x_md = α·x_h + β·ẋ_h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ofac {
    alpha: f64,
    beta_s: f64,
    velocity: VelocitySource,
}

impl Default for Ofac {
    /// The robust optimum of §7.1 (α = 1.078, β = 0.024 s) with the observer of §7.3.
    fn default() -> Self {
        Self {
            alpha: 1.078,
            beta_s: 0.024,
            velocity: VelocitySource::Observer(HighGainObserver::default()),
        }
    }
}

impl Ofac {
    /// With α (finite).
    pub fn with_alpha(mut self, alpha: f64) -> Result<Self, String> {
        if !alpha.is_finite() {
            return Err(format!("OFAC α must be finite, got {alpha}"));
        }
        self.alpha = alpha;
        Ok(self)
    }

    /// With β [s] (finite).
    pub fn with_beta(mut self, beta_s: f64) -> Result<Self, String> {
        if !beta_s.is_finite() {
            return Err(format!("OFAC β must be finite, got {beta_s}"));
        }
        self.beta_s = beta_s;
        Ok(self)
    }

    /// With the source of the stroke rate.
    pub fn with_velocity(mut self, velocity: VelocitySource) -> Self {
        self.velocity = velocity;
        self
    }

    /// α.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// β [s].
    pub fn beta_s(&self) -> f64 {
        self.beta_s
    }
}

/// The VSwing knee trajectory of §7.3: θ_h(t) = mean − amplitude·cos(ωt), so the motion starts
/// at rest at its most extended point. The paper gives "amplitude 20°, 5 rad/s"; a harmonic
/// about standing would hyperextend, so the default swings 0–40° about a 20° mean.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Harmonic {
    /// The mean knee angle [deg].
    pub mean_deg: f64,
    /// The amplitude [deg].
    pub amplitude_deg: f64,
    /// ω [rad/s].
    pub angular_frequency_rad_per_s: f64,
}

impl Default for Harmonic {
    fn default() -> Self {
        Self {
            mean_deg: 20.0,
            amplitude_deg: 20.0,
            angular_frequency_rad_per_s: 5.0,
        }
    }
}

impl Harmonic {
    /// [θ, θ̇, θ̈] in rad, rad/s, rad/s².
    pub fn at(&self, t: f64) -> [f64; 3] {
        let (a, w) = (
            self.amplitude_deg.to_radians(),
            self.angular_frequency_rad_per_s,
        );
        let (s, c) = (w * t).sin_cos();
        [self.mean_deg.to_radians() - a * c, a * w * s, a * w * w * c]
    }

    /// One period [s].
    pub fn period_s(&self) -> f64 {
        std::f64::consts::TAU / self.angular_frequency_rad_per_s
    }
}

/// One VSwing replay, one row per controller step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VSwingSeries {
    /// Time [s].
    pub time_s: Vec<f64>,
    /// Knee angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// Knee angular velocity [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// x_h: actuator stroke from its length at standing.
    pub stroke_m: Vec<f64>,
    /// The stroke rate OFAC used (observer estimate or exact).
    pub stroke_rate_estimate_m_per_s: Vec<f64>,
    /// x_m.
    pub motor_position_m: Vec<f64>,
    /// x_s = x_h − x_m.
    pub spring_deflection_m: Vec<f64>,
    /// F = K_s·x_s + B_s·ẋ_s.
    pub spring_force_n: Vec<f64>,
    /// The actuator's torque on the knee, flexion positive.
    pub exo_torque_nm: Vec<f64>,
    /// The knee torque the human must supply.
    pub human_torque_nm: Vec<f64>,
    /// The same without the actuator (Eq. 31's system).
    pub unassisted_torque_nm: Vec<f64>,
}

/// Runs `duration_s` of `trajectory` at `rate_hz`; `controller = None` is the actuator detached.
pub fn replay_vswing(
    plant: &VSwing,
    model: VSwingModel,
    controller: Option<&Ofac>,
    trajectory: &Harmonic,
    duration_s: f64,
    rate_hz: f64,
) -> VSwingSeries {
    let dt = 1.0 / rate_hz;
    let steps = (duration_s * rate_hz).round() as usize;
    let linear = plant.linearized();
    let p = &plant.parameters;
    let (k_s, b_s) = (p.spring_stiffness_n_per_m, p.spring_damping_n_s_per_m);
    // Inverse dynamics without the actuator, and the stroke with its lever dx_h/dθ_h.
    let dynamics = |knee: [f64; 3]| match model {
        VSwingModel::Linear => {
            linear.inertia * knee[2] + linear.damping * knee[1] + linear.stiffness * knee[0]
        }
        VSwingModel::Nonlinear => plant.knee_torque_nm(knee),
    };
    let stroke = |knee: [f64; 3]| match model {
        VSwingModel::Linear => {
            let l = linear.lever_m_per_rad;
            ([l * knee[0], l * knee[1], l * knee[2]], l)
        }
        VSwingModel::Nonlinear => plant.actuator_stroke(knee),
    };
    let mut observer = match controller.map(|c| c.velocity) {
        Some(VelocitySource::Observer(o)) => {
            let mut o = o;
            o.reset(stroke(trajectory.at(0.0)).0[0]);
            Some(o)
        }
        _ => None,
    };
    let mut out = VSwingSeries::default();
    for k in 0..=steps {
        let t = k as f64 * dt;
        let knee = trajectory.at(t);
        let unassisted = dynamics(knee);
        let (x_h, lever) = stroke(knee);
        let (rate_estimate, motor, motor_rate) = match controller {
            None => (f64::NAN, f64::NAN, f64::NAN),
            Some(c) => {
                let (v, v_dot) = match &observer {
                    Some(o) => (o.estimate()[1], o.estimate_rate(x_h[0])),
                    None => (x_h[1], x_h[2]),
                };
                (
                    v,
                    c.alpha * x_h[0] + c.beta_s * v,
                    c.alpha * x_h[1] + c.beta_s * v_dot,
                )
            }
        };
        let (deflection, force) = if controller.is_some() {
            let x_s = x_h[0] - motor;
            (x_s, k_s * x_s + b_s * (x_h[1] - motor_rate))
        } else {
            (f64::NAN, 0.0)
        };
        // The spring pushes the two attachments apart with F; its knee torque is −F·dL_a/dθ_h.
        let exo = -force * lever;
        out.time_s.push(t);
        out.knee_angle_rad.push(knee[0]);
        out.knee_velocity_rad_per_s.push(knee[1]);
        out.stroke_m.push(x_h[0]);
        out.stroke_rate_estimate_m_per_s.push(rate_estimate);
        out.motor_position_m.push(motor);
        out.spring_deflection_m.push(deflection);
        out.spring_force_n.push(force);
        out.exo_torque_nm.push(exo);
        out.human_torque_nm.push(unassisted - exo);
        out.unassisted_torque_nm.push(unassisted);
        if let Some(o) = observer.as_mut() {
            o.step(x_h[0], dt);
        }
    }
    out
}
