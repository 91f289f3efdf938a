//! The EMG chain of paper 000 §2.1 on one channel: DC removal, band-pass, optional mains notch,
//! full-wave rectification, envelope. Runs on each contiguous segment separately, so a dropped
//! block never smears filter transients or interpolated samples across the trial.

use crate::config::{ConditionConfig, Envelope};
use crate::filter::{butter, iirnotch, sosfiltfilt_in_place, Band, FilterError, PadType, Sos};

/// The designed filters of a chain at one sample rate.
#[derive(Debug, Clone)]
pub struct EmgChain {
    band_pass: Sos,
    notch: Sos,
    envelope: Option<Sos>,
    moving_rms: Option<usize>,
    remove_dc: bool,
    envelope_padding: PadType,
    clamp_at_zero: bool,
}

impl EmgChain {
    pub fn design(
        config: &ConditionConfig,
        rate_hz: f64,
        mains_hz: Option<f64>,
    ) -> Result<Self, FilterError> {
        let nyquist = rate_hz / 2.0;
        // A band edge at or above Nyquist (e.g. 450 Hz on 800 Hz data) becomes a high-pass.
        let bp = &config.band_pass;
        let band_pass = if bp.high_hz < nyquist {
            butter(bp.order, Band::Bandpass(bp.low_hz, bp.high_hz), rate_hz)?
        } else {
            butter(bp.order, Band::Highpass(bp.low_hz), rate_hz)?
        };
        let mut notch = Vec::new();
        if let (Some(n), Some(mains)) = (&config.notch, mains_hz) {
            for h in &n.harmonics {
                let f = mains * *h as f64;
                if f < nyquist {
                    notch.push(iirnotch(f, n.quality, rate_hz)?);
                }
            }
        }
        let (envelope, moving_rms) = match config.envelope {
            Envelope::LowPass { cutoff_hz, order } => (
                Some(butter(order, Band::Lowpass(cutoff_hz), rate_hz)?),
                None,
            ),
            Envelope::MovingRms { window_samples } => (None, Some(window_samples.max(1))),
        };
        Ok(Self {
            band_pass,
            notch,
            envelope,
            moving_rms,
            remove_dc: config.remove_dc,
            envelope_padding: config.envelope_padding,
            clamp_at_zero: config.clamp_envelope_at_zero,
        })
    }

    /// The envelope of one contiguous segment of raw EMG [V], in volts.
    pub fn envelope(&self, raw: &[f64]) -> Result<Vec<f64>, FilterError> {
        let mut x = raw.to_vec();
        if self.remove_dc && !x.is_empty() {
            let mean = x.iter().sum::<f64>() / x.len() as f64;
            x.iter_mut().for_each(|v| *v -= mean);
        }
        let mut work = Vec::new();
        sosfiltfilt_in_place(&self.band_pass, &mut x, None, PadType::Odd, &mut work)?;
        for section in &self.notch {
            sosfiltfilt_in_place(&vec![*section], &mut x, None, PadType::Odd, &mut work)?;
        }
        x.iter_mut().for_each(|v| *v = v.abs());
        if let Some(sos) = &self.envelope {
            sosfiltfilt_in_place(sos, &mut x, None, self.envelope_padding, &mut work)?;
        }
        if let Some(window) = self.moving_rms {
            x = moving_rms(&x, window);
        }
        if self.clamp_at_zero {
            x.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        Ok(x)
    }
}

/// Paper 001 Eq. 45: E(n) = sqrt(mean of the squares of the last N samples), with the window
/// shortened at the start of the segment.
pub fn moving_rms(x: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(x.len());
    let mut sum = 0.0;
    for (n, v) in x.iter().enumerate() {
        sum += v * v;
        if n >= window {
            sum -= x[n - window] * x[n - window];
        }
        let count = (n + 1).min(window) as f64;
        out.push((sum.max(0.0) / count).sqrt());
    }
    out
}

/// Splits sample indices into runs without jumps: `[start, end)` positions into the arrays.
pub fn contiguous_runs(sample_index: &[i64]) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=sample_index.len() {
        if i == sample_index.len() || sample_index[i] != sample_index[i - 1] + 1 {
            if i > start {
                runs.push((start, i));
            }
            start = i;
        }
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_rms_of_a_constant_is_its_magnitude() {
        let y = moving_rms(&[-2.0; 50], 10);
        assert!(y.iter().all(|v| (v - 2.0).abs() < 1e-12));
    }

    #[test]
    fn runs_split_at_jumps() {
        assert_eq!(
            contiguous_runs(&[0, 1, 2, 5, 6, 9]),
            vec![(0, 3), (3, 5), (5, 6)]
        );
        assert!(contiguous_runs(&[]).is_empty());
    }

    #[test]
    fn envelope_of_modulated_noise_tracks_the_modulation() {
        let config = ConditionConfig::default();
        let chain = EmgChain::design(&config, 2000.0, Some(50.0)).unwrap();
        let mut seed = 7u64;
        let raw: Vec<f64> = (0..8000)
            .map(|k| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let noise = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0;
                let amplitude = if k < 4000 { 0.1 } else { 0.5 };
                amplitude * noise + 0.2 // with a DC offset the chain must remove
            })
            .collect();
        let env = chain.envelope(&raw).unwrap();
        let mean = |r: std::ops::Range<usize>| env[r.clone()].iter().sum::<f64>() / r.len() as f64;
        let ratio = mean(5000..7500) / mean(500..3500);
        assert!((ratio - 5.0).abs() < 0.5, "envelope ratio {ratio}");
    }
}
