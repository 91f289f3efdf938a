//! The high-gain observer of paper 001 Eq. 47 (Khalil's form, the paper's ref. [40]):
//!
//! ```text
//! dx̂₁/dt = x̂₂ + (γ/ε)·(y − x̂₁)
//! dx̂₂/dt = (γ/ε²)·(y − x̂₁)
//! ```
//!
//! x̂₂ estimates ẏ without differentiating the measurement. From y to x̂₂ it is the band-limited
//! differentiator (γ/ε²)·s / (s² + (γ/ε)·s + γ/ε²); with the paper's γ = 10, ε = 0.005 its poles
//! are real, at −225 and −1775 rad/s, so the estimate lags a 5 rad/s motion by about 0.025 rad.
//! The observer runs at the controller rate with the measurement held over each period (what a
//! sampled controller sees) and is integrated by RK4, which is stable there for
//! 1775 rad/s × 1 ms = 1.8 < 2.78.

use crate::integrate::rk4_step;

/// Eq. 47 with validated gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighGainObserver {
    gamma: f64,
    epsilon: f64,
    state: [f64; 2],
}

impl Default for HighGainObserver {
    /// The gains of paper 001 §7.3: γ = 10, ε = 0.005.
    fn default() -> Self {
        Self {
            gamma: 10.0,
            epsilon: 0.005,
            state: [0.0; 2],
        }
    }
}

impl HighGainObserver {
    /// γ > 0.
    pub fn with_gamma(mut self, gamma: f64) -> Result<Self, String> {
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(format!("the observer gain γ must be positive, got {gamma}"));
        }
        self.gamma = gamma;
        Ok(self)
    }

    /// ε > 0: smaller is faster (and noisier).
    pub fn with_epsilon(mut self, epsilon: f64) -> Result<Self, String> {
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(format!(
                "the observer gain ε must be positive, got {epsilon}"
            ));
        }
        self.epsilon = epsilon;
        Ok(self)
    }

    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// Starts at rest on the measurement y.
    pub fn reset(&mut self, y: f64) {
        self.state = [y, 0.0];
    }

    /// (x̂₁, x̂₂).
    pub fn estimate(&self) -> [f64; 2] {
        self.state
    }

    /// dx̂₂/dt at the current state: the estimate's own rate, which a position-controlled motor
    /// commanded with x̂₂ follows.
    pub fn estimate_rate(&self, y: f64) -> f64 {
        self.gamma / self.epsilon.powi(2) * (y - self.state[0])
    }

    /// Advances by `dt` with the measurement `y` held.
    pub fn step(&mut self, y: f64, dt: f64) {
        let (a, b) = (self.gamma / self.epsilon, self.gamma / self.epsilon.powi(2));
        self.state = rk4_step(&self.state, dt, |x| [x[1] + a * (y - x[0]), b * (y - x[0])]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_are_validated() {
        assert!(HighGainObserver::default().with_gamma(0.0).is_err());
        assert!(HighGainObserver::default().with_epsilon(f64::NAN).is_err());
        assert!(HighGainObserver::default().with_epsilon(0.01).is_ok());
    }

    fn ramp_estimate_error(dt: f64) -> f64 {
        let mut o = HighGainObserver::default();
        o.reset(0.0);
        for k in 0..(0.2 / dt) as usize {
            o.step(0.7 * k as f64 * dt, dt);
        }
        o.estimate()[1] / 0.7 - 1.0
    }

    #[test]
    fn a_finely_sampled_ramp_is_differentiated_after_the_transient() {
        let error = ramp_estimate_error(1e-5);
        assert!(error.abs() < 1e-2, "{error}");
        // The held staircase's bias shrinks with the step.
        assert!(ramp_estimate_error(1e-6).abs() < 0.11 * error.abs());
    }

    #[test]
    fn at_one_kilohertz_the_end_of_period_estimate_of_a_ramp_is_low() {
        // The fast pole (1775 rad/s) settles within a 1 ms period, so x̂₁ catches the held sample
        // and x̂₂ decays before the next one: the estimate read at the sample instants is low by
        // several percent (its mean over the period is the slope). Paper 001 does not give its
        // sampling rate; the replay runs the observer at the controller's 1 kHz.
        let error = ramp_estimate_error(1e-3);
        println!("1 kHz ramp estimate error {:.2} %", 100.0 * error);
        assert!((-0.11..-0.04).contains(&error), "{error}");
    }

    #[test]
    fn a_sine_is_estimated_with_the_transfer_function_of_eq_47() {
        // Fine steps so that holding y over a step is negligible: the steady-state estimate of
        // d/dt sin(ωt) must be the closed-form response b·jω/(b − ω² + j·a·ω). Holding y at the
        // step's midpoint leaves a sawtooth of amplitude ω·dt/2, which the observer passes with
        // gain ≈ b/Ω_s = b·dt/2π: a ripple of b·ω·dt²/(4π) = 1.6e-7 at dt = 1 µs.
        let (w, dt) = (5.0, 1e-6);
        let mut o = HighGainObserver::default();
        o.reset(0.0);
        let (a, b) = (10.0 / 0.005, 10.0 / 0.005f64.powi(2));
        let (re, im) = {
            // b·jω / (b − ω² + jaω)
            let (dr, di) = (b - w * w, a * w);
            let norm = dr * dr + di * di;
            ((b * w * di) / norm, (b * w * dr) / norm)
        };
        let mut worst = 0.0f64;
        let steps = (2.0 / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            o.step((w * (t + 0.5 * dt)).sin(), dt);
            let t_next = t + dt;
            if t_next > 1.0 {
                let expected = re * (w * t_next).sin() + im * (w * t_next).cos();
                worst = worst.max((o.estimate()[1] - expected).abs());
            }
        }
        assert!(worst < 1e-6, "worst error {worst}");
    }
}
