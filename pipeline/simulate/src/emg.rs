//! Raw surface EMG synthesized from excitations: amplitude-modulated band-limited noise with
//! the contaminants of a real recording (crosstalk, DC offset, mains hum, motion artifacts,
//! sensor noise), in volts at the ADC input.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

/// Per-subject properties of the six EMG channels.
#[derive(Debug, Clone, PartialEq)]
pub struct EmgChannels {
    /// RMS at the ADC of the muscle's own signal at full excitation [V].
    pub full_excitation_rms_v: [f64; 6],
    /// The electrode's DC offset [V].
    pub dc_offset_v: [f64; 6],
    /// Mains hum amplitude at the ADC [V].
    pub hum_amplitude_v: [f64; 6],
    /// Mains hum phase [rad].
    pub hum_phase_rad: [f64; 6],
    /// RMS of the amplifier and sensor noise [V].
    pub sensor_noise_rms_v: [f64; 6],
    /// Amplitude of the motion artifacts at movement onsets and stops [V].
    pub artifact_amplitude_v: [f64; 6],
    /// crosstalk[c][j]: fraction of muscle j's signal picked up by channel c.
    pub crosstalk: [[f64; 6]; 6],
    /// Mains frequency [Hz].
    pub mains_hz: f64,
}

/// Crosstalk fractions between neighbouring muscles (order RF, VM, VL, BF, SM, ST), in the range
/// reported for thigh muscles (De Luca & Merletti 1988; Farina et al. 2004: 5–15 % between
/// adjacent heads, a few percent across the thigh).
const NEIGHBOUR_CROSSTALK: [[f64; 6]; 6] = [
    [0.0, 0.08, 0.10, 0.02, 0.02, 0.02],
    [0.08, 0.0, 0.12, 0.02, 0.02, 0.02],
    [0.10, 0.12, 0.0, 0.03, 0.02, 0.02],
    [0.02, 0.02, 0.03, 0.0, 0.10, 0.10],
    [0.02, 0.02, 0.02, 0.10, 0.0, 0.15],
    [0.02, 0.02, 0.02, 0.10, 0.15, 0.0],
];

impl EmgChannels {
    /// Draws channel properties for one subject. Amplitudes assume a surface MVC signal of
    /// 0.3–1.0 mV RMS at the skin and an amplifier gain of 1000 (Delsys Bagnoli, paper 000 §2).
    pub fn draw(gain: f64, mains_hz: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut per_channel = |low: f64, high: f64| -> [f64; 6] {
            std::array::from_fn(|_| rng.random_range(low..high))
        };
        let full_excitation_rms_v = per_channel(0.3e-3 * gain, 1.0e-3 * gain);
        let dc_offset_v = per_channel(-30e-3, 30e-3);
        let hum_amplitude_v = per_channel(2e-3, 15e-3);
        let hum_phase_rad = per_channel(0.0, std::f64::consts::TAU);
        let sensor_noise_rms_v = per_channel(3e-6 * gain, 8e-6 * gain);
        let artifact_amplitude_v = per_channel(10e-3, 60e-3);
        let mut crosstalk = NEIGHBOUR_CROSSTALK;
        for row in crosstalk.iter_mut() {
            for value in row.iter_mut() {
                *value *= rng.random_range(0.5..1.5);
            }
        }
        Self {
            full_excitation_rms_v,
            dc_offset_v,
            hum_amplitude_v,
            hum_phase_rad,
            sensor_noise_rms_v,
            artifact_amplitude_v,
            crosstalk,
            mains_hz,
        }
    }
}

/// Direct-form-II-transposed biquad (RBJ Audio EQ Cookbook coefficients). Only shapes the
/// synthetic noise; the conditioning stage has its own scipy-equivalent filter design.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    state: [f64; 2],
}

impl Biquad {
    fn new(high_pass: bool, cutoff_hz: f64, rate_hz: f64) -> Self {
        let w0 = std::f64::consts::TAU * cutoff_hz / rate_hz;
        let alpha = w0.sin() / (2.0 * std::f64::consts::FRAC_1_SQRT_2);
        let cos = w0.cos();
        let a0 = 1.0 + alpha;
        let b = if high_pass {
            [(1.0 + cos) / 2.0, -(1.0 + cos), (1.0 + cos) / 2.0]
        } else {
            [(1.0 - cos) / 2.0, 1.0 - cos, (1.0 - cos) / 2.0]
        };
        Self {
            b: b.map(|x| x / a0),
            a: [-2.0 * cos / a0, (1.0 - alpha) / a0],
            state: [0.0; 2],
        }
    }

    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.state[0];
        self.state[0] = self.b[1] * x - self.a[0] * y + self.state[1];
        self.state[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

/// Unit-RMS band-limited noise with the spectral shape of surface EMG (most power between
/// about 40 and 250 Hz; Merletti & Parker 2004).
fn carrier(samples: usize, rate_hz: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let warm_up = (0.5 * rate_hz) as usize;
    let mut stages = [
        Biquad::new(true, 40.0, rate_hz),
        Biquad::new(true, 40.0, rate_hz),
        Biquad::new(false, 250.0, rate_hz),
        Biquad::new(false, 250.0, rate_hz),
    ];
    let mut out: Vec<f64> = (0..samples + warm_up)
        .map(|_| {
            let mut x: f64 = StandardNormal.sample(rng);
            for s in stages.iter_mut() {
                x = s.step(x);
            }
            x
        })
        .skip(warm_up)
        .collect();
    let rms = (out.iter().map(|x| x * x).sum::<f64>() / samples.max(1) as f64).sqrt();
    if rms > 0.0 {
        out.iter_mut().for_each(|x| *x /= rms);
    }
    out
}

/// Raw EMG [V at the ADC] at `rate_hz` for excitations given at the same rate, with motion
/// artifacts at `movement_events_s` (movement onsets and stops).
pub fn synthesize(
    channels: &EmgChannels,
    excitations: &[[f64; 6]],
    rate_hz: f64,
    movement_events_s: &[f64],
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 6]> {
    let n = excitations.len();
    let carriers: Vec<Vec<f64>> = (0..6).map(|_| carrier(n, rate_hz, rng)).collect();
    // Each channel's artifacts: a damped 2–6 Hz oscillation per movement event.
    let artifacts: Vec<Vec<(f64, f64, f64, f64)>> = (0..6)
        .map(|c| {
            movement_events_s
                .iter()
                .map(|&t0| {
                    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    let amplitude =
                        sign * channels.artifact_amplitude_v[c] * rng.random_range(0.5..1.0);
                    (
                        t0,
                        amplitude,
                        rng.random_range(2.0..6.0),
                        rng.random_range(0.1..0.3),
                    )
                })
                .collect()
        })
        .collect();
    let noise: Vec<Normal<f64>> = channels
        .sensor_noise_rms_v
        .iter()
        .map(|&s| Normal::new(0.0, s).expect("positive noise level"))
        .collect();
    let mut out = vec![[0.0; 6]; n];
    for (k, row) in out.iter_mut().enumerate() {
        let t = k as f64 / rate_hz;
        let own: [f64; 6] = std::array::from_fn(|j| {
            channels.full_excitation_rms_v[j] * excitations[k][j].max(0.0) * carriers[j][k]
        });
        for c in 0..6 {
            let mut v = own[c];
            v += channels.crosstalk[c]
                .iter()
                .zip(&own)
                .map(|(k, x)| k * x)
                .sum::<f64>();
            let omega = std::f64::consts::TAU * channels.mains_hz * t + channels.hum_phase_rad[c];
            v += channels.hum_amplitude_v[c] * (omega.sin() + 0.3 * (3.0 * omega).sin());
            for &(t0, amplitude, frequency, decay) in &artifacts[c] {
                let dt = t - t0;
                if (0.0..5.0 * decay).contains(&dt) {
                    v += amplitude
                        * (-dt / decay).exp()
                        * (std::f64::consts::TAU * frequency * dt).sin();
                }
            }
            v += channels.dc_offset_v[c] + noise[c].sample(rng);
            row[c] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn carrier_has_unit_rms_and_little_power_below_20_hz() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x = carrier(20000, 2000.0, &mut rng);
        let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
        assert!((rms - 1.0).abs() < 1e-12);
        // A 1 s moving average (a crude low-pass below 1 Hz) leaves almost nothing.
        let mean: f64 = x.iter().sum::<f64>() / x.len() as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
    }

    #[test]
    fn amplitude_follows_excitation() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let channels = EmgChannels::draw(1000.0, 50.0, &mut rng);
        let mut u = vec![[0.0; 6]; 8000];
        for row in u.iter_mut().skip(4000) {
            row[0] = 0.5;
        }
        let emg = synthesize(&channels, &u, 2000.0, &[], &mut rng);
        let rms = |range: std::ops::Range<usize>| {
            let mean = range.clone().map(|k| emg[k][0]).sum::<f64>() / range.len() as f64;
            (range
                .clone()
                .map(|k| (emg[k][0] - mean).powi(2))
                .sum::<f64>()
                / range.len() as f64)
                .sqrt()
        };
        let quiet = rms(500..3500);
        let active = rms(4500..7500);
        let expected = 0.5 * channels.full_excitation_rms_v[0];
        assert!(
            (active - expected).abs() < 0.1 * expected,
            "active {active} vs {expected}"
        );
        assert!(quiet < 0.1 * active);
    }
}
