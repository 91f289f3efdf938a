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
//! In replay the observer runs at the controller rate with the measurement held over each period
//! (what a sampled controller sees) and is integrated by RK4, which is stable there for
//! 1775 rad/s × 1 ms = 1.8 < 2.78. Conditioning (`Differentiation::HighGainObserver`) runs it
//! over recorded angles with sub-steps and the measurement interpolated between samples.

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

    /// γ of Eq. 47.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// ε of Eq. 47 [s].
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

    /// Advances by `dt` with the measurement moving linearly from `from` to `to` (a first-order
    /// hold): RK4 with the input evaluated at each stage's time, so a sampled signal is not
    /// turned into a staircase whose steps the observer would differentiate.
    pub fn step_linear(&mut self, from: f64, to: f64, dt: f64) {
        let (a, b) = (self.gamma / self.epsilon, self.gamma / self.epsilon.powi(2));
        let f = |x: [f64; 2], y: f64| [x[1] + a * (y - x[0]), b * (y - x[0])];
        let along = |x: [f64; 2], k: [f64; 2], h: f64| [x[0] + h * k[0], x[1] + h * k[1]];
        let middle = 0.5 * (from + to);
        let x = self.state;
        let k1 = f(x, from);
        let k2 = f(along(x, k1, 0.5 * dt), middle);
        let k3 = f(along(x, k2, 0.5 * dt), middle);
        let k4 = f(along(x, k3, dt), to);
        self.state =
            std::array::from_fn(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
    }

    /// The steady state for y = sin(ω·t), in closed form: (x̂₂, dx̂₂/dt) at time t, from the
    /// derivative response x̂₂ = H(jω)·ẏ with H(s) = (γ/ε²) / (s² + (γ/ε)·s + γ/ε²). For
    /// checking integrations against, and for reading the observer's lag at a frequency.
    pub fn steady_state_for_sine(&self, omega_rad_per_s: f64, t_s: f64) -> (f64, f64) {
        let (a, b) = (self.gamma / self.epsilon, self.gamma / self.epsilon.powi(2));
        let w = omega_rad_per_s;
        let (dr, di) = (b - w * w, a * w);
        let norm = dr * dr + di * di;
        let (hr, hi) = (b * dr / norm, -b * di / norm);
        let (c, s) = ((w * t_s).cos(), (w * t_s).sin());
        // ẏ = ω·cos ωt = Re{ω·e^{jωt}}, so x̂₂ = ω·Re{H·e^{jωt}}, and its rate ω²·Re{jH·e^{jωt}}.
        (w * (hr * c - hi * s), -w * w * (hr * s + hi * c))
    }

    /// |fastest pole| of Eq. 47 in rad/s: the roots of s² + (γ/ε)·s + γ/ε².
    pub fn fastest_pole_rad_per_s(&self) -> f64 {
        let (a, b) = (self.gamma / self.epsilon, self.gamma / self.epsilon.powi(2));
        let discriminant = a * a - 4.0 * b;
        if discriminant >= 0.0 {
            0.5 * (a + discriminant.sqrt())
        } else {
            b.sqrt()
        }
    }

    /// Runs the observer over a recorded signal sampled at `rate_hz`, from rest on its first
    /// sample, with `substeps` RK4 steps per sample period and the measurement interpolated
    /// linearly between samples ([`Self::step_linear`]). Returns the derivative estimate x̂₂ at
    /// every sample instant: causal, so it lags (see the module docs). Not its rate
    /// (γ/ε²)·(y − x̂₁): the interpolated signal's kinks at the samples bias that at the sample
    /// instants (3 % low on a 1 Hz sine at 1 kHz, measured, whatever the sub-steps), so a second
    /// derivative is better taken from x̂₂ itself. Refuses a sub-step that RK4 cannot integrate
    /// stably (|fastest pole|·dt above 2.5; the real-axis limit is 2.785).
    pub fn differentiate(
        mut self,
        samples: &[f64],
        rate_hz: f64,
        substeps: usize,
    ) -> Result<Vec<f64>, String> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(format!("sample rate must be positive, got {rate_hz}"));
        }
        if substeps == 0 {
            return Err("the observer needs at least one sub-step per sample".into());
        }
        let dt = 1.0 / (rate_hz * substeps as f64);
        let fastest = self.fastest_pole_rad_per_s();
        if fastest * dt > 2.5 {
            return Err(format!(
                "the observer's fastest pole ({fastest:.0} rad/s) needs RK4 steps below {:.2e} s: use at least {} sub-steps at {rate_hz} Hz",
                2.5 / fastest,
                (fastest / (2.5 * rate_hz)).ceil()
            ));
        }
        let Some(&first) = samples.first() else {
            return Ok(Vec::new());
        };
        self.reset(first);
        let mut velocity = Vec::with_capacity(samples.len());
        velocity.push(self.estimate()[1]);
        for pair in samples.windows(2) {
            let (from, to) = (pair[0], pair[1]);
            for s in 0..substeps {
                let at = |i: usize| from + (i as f64 / substeps as f64) * (to - from);
                self.step_linear(at(s), at(s + 1), dt);
            }
            velocity.push(self.estimate()[1]);
        }
        Ok(velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorded_sines_are_differentiated_as_the_transfer_function_predicts() {
        // A 1 Hz sine sampled at 1 kHz: after the start-up transient (the slow pole is
        // 225 rad/s) x̂₂ is the steady-state response of b·s/(s² + a·s + b) to the sine.
        // Measured: one sub-step per sample (RK4 at |λ|·dt = 1.8 on the fast pole) is within
        // 1.7e-4 of the amplitude, two within 4e-6; beyond that the first-order hold's own
        // difference from the sine (second order in ω·T) sets the floor (7e-6 at ten).
        let (w, rate) = (2.0 * std::f64::consts::PI, 1000.0);
        let y: Vec<f64> = (0..2000).map(|k| (w * k as f64 / rate).sin()).collect();
        let o = HighGainObserver::default();
        for substeps in [1, 2, 10] {
            let velocity = o.differentiate(&y, rate, substeps).unwrap();
            let worst = (500..2000)
                .map(|k| (velocity[k] - o.steady_state_for_sine(w, k as f64 / rate).0).abs())
                .fold(0.0f64, f64::max);
            let bound = if substeps == 1 { 2e-4 } else { 1e-5 };
            assert!(worst < bound * w, "{substeps} sub-steps: {:.2e}", worst / w);
        }
        // The lag is real: against the exact derivative the error is ~ω·(1/225 + 1/1775) ≈ 3 %.
        let velocity = o.differentiate(&y, rate, 1).unwrap();
        let exact_error = (500..2000)
            .map(|k| (velocity[k] - w * (w * k as f64 / rate).cos()).abs())
            .fold(0.0f64, f64::max);
        assert!((0.02 * w..0.05 * w).contains(&exact_error), "{exact_error}");
    }

    #[test]
    fn too_coarse_sub_steps_are_refused() {
        let o = HighGainObserver::default();
        let err = o.differentiate(&[0.0, 1.0], 100.0, 1).unwrap_err();
        assert!(err.contains("sub-steps"), "{err}");
        assert!(o.differentiate(&[0.0, 1.0], 1000.0, 1).is_ok());
    }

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
        let mut worst = 0.0f64;
        let steps = (2.0 / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            o.step((w * (t + 0.5 * dt)).sin(), dt);
            let t_next = t + dt;
            if t_next > 1.0 {
                let expected = HighGainObserver::default()
                    .steady_state_for_sine(w, t_next)
                    .0;
                worst = worst.max((o.estimate()[1] - expected).abs());
            }
        }
        assert!(worst < 1e-6, "worst error {worst}");
    }
}
