//! The EMG chain of paper 000 §2.1 on one channel: DC removal, band-pass, optional mains notch,
//! full-wave rectification, envelope. Runs on each contiguous segment separately, so a dropped
//! block never smears filter transients or interpolated samples across the trial.

use crate::config::{ConditionConfig, Envelope};
use crate::filter::lanes::{Lane, LANES};
use crate::filter::stream::{warm_up_samples, ZeroPhaseChain, ZeroPhaseStage};
use crate::filter::{butter, iirnotch, sosfiltfilt_in_place, Band, FilterError, PadType, Sos};

/// The designed filters of a chain at one sample rate.
#[derive(Debug, Clone)]
pub struct EmgChain {
    band_pass: Sos,
    /// One single-section filter per mains harmonic, each applied zero-phase on its own.
    notches: Vec<Sos>,
    envelope: Option<Sos>,
    moving_rms: Option<usize>,
    remove_dc: bool,
    envelope_padding: PadType,
    clamp_at_zero: bool,
    /// [`warm_up_samples`] of the band-pass, each notch and the envelope filter.
    warm_ups: Vec<usize>,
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
        let mut notches = Vec::new();
        if let (Some(n), Some(mains)) = (&config.notch, mains_hz) {
            for h in &n.harmonics {
                let f = mains * *h as f64;
                if f < nyquist {
                    notches.push(vec![iirnotch(f, n.quality, rate_hz)?]);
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
        let warm_ups = std::iter::once(&band_pass)
            .chain(&notches)
            .chain(&envelope)
            .map(warm_up_samples)
            .collect();
        Ok(Self {
            warm_ups,
            band_pass,
            notches,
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
            // Summed in sample order from +0 (the lane path sums the same way).
            let mean = x.iter().fold(0.0, |acc, v| acc + v) / x.len() as f64;
            x.iter_mut().for_each(|v| *v -= mean);
        }
        let mut work = Vec::new();
        sosfiltfilt_in_place(&self.band_pass, &mut x, None, PadType::Odd, &mut work)?;
        for notch in &self.notches {
            sosfiltfilt_in_place(notch, &mut x, None, PadType::Odd, &mut work)?;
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

impl EmgChain {
    /// [`EmgChain::envelope`] of several segments; segments of equal length (the channels of
    /// one contiguous run share their clock) go up to eight at a time through the lane-parallel filters
    /// of [`crate::filter::lanes`], in cache-sized blocks ([`crate::filter::stream`]): results
    /// bit-identical to one at a time for segments up to 16 384 samples, equal to rounding
    /// (~1e-13 of the envelope's peak) beyond.
    pub fn envelopes(&self, segments: &[&[f64]]) -> Vec<Result<Vec<f64>, FilterError>> {
        let mut out: Vec<Option<Result<Vec<f64>, FilterError>>> =
            (0..segments.len()).map(|_| None).collect();
        let mut pending: Vec<usize> = (0..segments.len()).collect();
        while let Some(&first) = pending.first() {
            let len = segments[first].len();
            let group: Vec<usize> = pending
                .iter()
                .copied()
                .filter(|&i| segments[i].len() == len)
                .take(LANES)
                .collect();
            pending.retain(|i| !group.contains(i));
            if group.len() == 1 {
                out[first] = Some(self.envelope(segments[first]));
                continue;
            }
            let lanes: Vec<&[f64]> = group.iter().map(|&i| segments[i]).collect();
            match self.envelope_lanes(&lanes) {
                Ok(results) => {
                    for (&i, r) in group.iter().zip(results) {
                        out[i] = Some(Ok(r));
                    }
                }
                Err(e) => {
                    for &i in &group {
                        out[i] = Some(Err(e.clone()));
                    }
                }
            }
        }
        out.into_iter()
            .map(|r| r.expect("every segment is in a group"))
            .collect()
    }

    /// Two to eight segments of one length through the chain in lanes; spare lanes carry zeros
    /// and are dropped.
    fn envelope_lanes(&self, segments: &[&[f64]]) -> Result<Vec<Vec<f64>>, FilterError> {
        let n = segments[0].len();
        let real = segments.len();
        let lanes: Vec<&[f64]> = segments.iter().map(|s| &s[..n]).collect();
        // Each lane's mean summed in sample order, as the scalar path sums, the lanes side by
        // side (eight independent chains instead of one after another).
        let mut sum: Lane = [0.0; LANES];
        if self.remove_dc {
            let padded: [&[f64]; LANES] = std::array::from_fn(|l| lanes[l.min(real - 1)]);
            for b in (0..n).step_by(4096) {
                let e = (b + 4096).min(n);
                let block: [&[f64]; LANES] = std::array::from_fn(|l| &padded[l][b..e]);
                for k in 0..e - b {
                    for (acc, column) in sum.iter_mut().zip(&block) {
                        *acc += column[k];
                    }
                }
            }
        }
        let mean: Lane = std::array::from_fn(|l| if l < real { sum[l] / n as f64 } else { 0.0 });
        // The filters in order, in cache-sized blocks (filter::stream): interleaving with the
        // mean removal feeds the first forward pass, the rectification follows the last
        // pre-envelope filter and de-interleaving takes the last filter's output, so the signal
        // passes through memory once.
        let filters: Vec<&Sos> = std::iter::once(&self.band_pass)
            .chain(&self.notches)
            .collect();
        let rectified = filters.len() - 1;
        let mut stages: Vec<ZeroPhaseStage> = filters
            .into_iter()
            .enumerate()
            .map(|(k, sos)| ZeroPhaseStage {
                sos,
                padtype: PadType::Odd,
                rectify: k == rectified,
                warm_up: self.warm_ups[k],
            })
            .collect();
        if let Some(sos) = &self.envelope {
            stages.push(ZeroPhaseStage {
                sos,
                padtype: self.envelope_padding,
                rectify: false,
                warm_up: self.warm_ups[stages.len()],
            });
        }
        // Spare lanes read zeros (which filter to exact zeros) and are dropped; without DC
        // removal the mean is +0, and x − 0 is x.
        let zeros = vec![0.0; crate::filter::stream::BLOCK.min(n)];
        let mut fill = |range: std::ops::Range<usize>, buffer: &mut Vec<Lane>| {
            let len = range.len();
            let columns: [&[f64]; LANES] = std::array::from_fn(|l| match lanes.get(l) {
                Some(lane) => &lane[range.clone()],
                None => &zeros[..len],
            });
            buffer.extend(
                (0..len).map(|k| -> Lane { std::array::from_fn(|l| columns[l][k] - mean[l]) }),
            );
        };
        let mut out: Vec<Vec<f64>> = (0..real).map(|_| Vec::with_capacity(n)).collect();
        let mut drain = |_: usize, block: &[Lane]| {
            // In L1-sized pieces, each read once per channel while it is still there.
            for piece in block.chunks(256) {
                for (l, o) in out.iter_mut().enumerate() {
                    o.extend(piece.iter().map(|v| v[l]));
                }
            }
        };
        ZeroPhaseChain::new(&stages).run(n, &mut fill, &mut drain)?;
        for y in out.iter_mut() {
            if let Some(window) = self.moving_rms {
                *y = moving_rms(y, window);
            }
            if self.clamp_at_zero {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        Ok(out)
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

    #[test]
    fn lane_parallel_envelopes_equal_one_at_a_time_bit_for_bit() {
        let mut seed = 11u64;
        let mut channel = |n: usize, dc: f64| -> Vec<f64> {
            (0..n)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-3 + dc
                })
                .collect()
        };
        // Six of one length (a group of four and one of two), one shorter, one too short.
        let mut segments: Vec<Vec<f64>> = (0..6).map(|c| channel(4000, c as f64 * 1e-4)).collect();
        segments.push(channel(2500, 0.0));
        segments.push(channel(30, 0.0));
        let views: Vec<&[f64]> = segments.iter().map(|s| s.as_slice()).collect();
        let rms = ConditionConfig {
            envelope: crate::config::Envelope::MovingRms {
                window_samples: 100,
            },
            ..ConditionConfig::default()
        };
        for config in [ConditionConfig::default(), rms] {
            let chain = EmgChain::design(&config, 2000.0, Some(50.0)).unwrap();
            let together = chain.envelopes(&views);
            for (segment, lanes) in views.iter().zip(&together) {
                match (chain.envelope(segment), lanes) {
                    (Ok(a), Ok(b)) => assert!(
                        a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "segment of {} samples differs",
                        segment.len()
                    ),
                    (Err(a), Err(b)) => assert_eq!(&a, b),
                    (a, b) => panic!("{a:?} vs {b:?}"),
                }
            }
        }
    }
}
