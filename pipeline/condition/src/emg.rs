//! The EMG chain of paper 000 §2.1 on one channel: DC removal, band-pass, optional mains notch,
//! full-wave rectification, envelope. Runs on each contiguous segment separately, so a dropped
//! block never smears filter transients or interpolated samples across the trial.

use emgpipe_filter::batch;
use emgpipe_filter::kernel::Kernel;
use emgpipe_filter::mean::{numpy_mean, numpy_means};
use emgpipe_filter::packing::{self, Piece};
use emgpipe_filter::stream::{warm_up_samples, ZeroPhaseStage, BLOCK};
use emgpipe_filter::{butter, iirnotch, sosfiltfilt_in_place, Band, FilterError, PadType, Sos};

use crate::config::{ConditionConfig, Envelope};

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
    /// The lane kernel of [`EmgChain::envelopes`] (every kernel gives the same bits).
    kernel: Kernel,
}

impl EmgChain {
    /// Designs the chain of `config` for EMG sampled at `rate_hz`, with notches when `mains_hz` is given.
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
            kernel: Kernel::best(),
            band_pass,
            notches,
            envelope,
            moving_rms,
            remove_dc: config.remove_dc,
            envelope_padding: config.envelope_padding,
            clamp_at_zero: config.clamp_envelope_at_zero,
        })
    }

    /// The chain with the lane kernel `kernel` instead of the CPU's widest
    /// ([`Kernel::best`]): for tests and benchmarks that compare kernels.
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// The envelope of one contiguous segment of raw EMG [V], in volts.
    pub fn envelope(&self, raw: &[f64]) -> Result<Vec<f64>, FilterError> {
        let mut x = raw.to_vec();
        if self.remove_dc && !x.is_empty() {
            // numpy's x.mean(), bit for bit (the lane path takes the same up to a block, see
            // EmgChain::offsets).
            let mean = numpy_mean(&x);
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
        Ok(self.finish(x))
    }

    /// The steps after the filters, on a whole segment: the moving RMS envelope (when chosen)
    /// and the clamp at zero.
    fn finish(&self, mut y: Vec<f64>) -> Vec<f64> {
        if let Some(window) = self.moving_rms {
            y = moving_rms(&y, window);
        }
        if self.clamp_at_zero {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        y
    }
}

impl EmgChain {
    /// [`EmgChain::envelope`] of several segments. Segments of equal length (the channels of
    /// one contiguous run share their clock) go through the lane-parallel filters of
    /// [`emgpipe_filter::lanes`] together, in cache-sized blocks ([`emgpipe_filter::stream`]);
    /// long ones are first cut into overlapping windows that fill all eight lanes
    /// ([`emgpipe_filter::packing`]). Results are bit-identical to one at a time for segments up
    /// to 16 384 samples and equal to rounding (~1e-13 of the envelope's peak) beyond.
    pub fn envelopes(&self, segments: &[&[f64]]) -> Vec<Result<Vec<f64>, FilterError>> {
        let mut out: Vec<Option<Result<Vec<f64>, FilterError>>> =
            (0..segments.len()).map(|_| None).collect();
        for group in equal_lengths(segments.iter().map(|s| s.len())) {
            let channels: Vec<&[f64]> = group.iter().map(|&i| segments[i]).collect();
            let n = channels[0].len();
            let results = if n <= BLOCK && channels.len() == 1 {
                self.envelope(channels[0]).map(|e| vec![e])
            } else {
                self.envelope_pieces(&channels, &self.pieces(channels.len(), n))
            };
            match results {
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

    /// How `channels` segments of `n` samples share the lanes: long ones cut into windows that
    /// fill them, short ones whole, eight at a time.
    fn pieces(&self, channels: usize, n: usize) -> Vec<Piece> {
        if n > BLOCK {
            packing::plan(channels, n, self.context())
        } else {
            packing::whole(channels, n)
        }
    }

    /// The overlap a cut window needs on each side: the chain's warm-ups summed, since a cut's
    /// transient passes through every filter in turn.
    fn context(&self) -> usize {
        self.warm_ups.iter().sum()
    }

    /// What the lane path subtracts from each channel before the band-pass. Up to a block, and
    /// whenever the band-pass lets DC through, numpy's `x.mean()` of each channel, as the
    /// scalar path. Beyond a block, a band-pass that blocks DC (a section whose numerator sums
    /// to exactly zero: Butterworth high- and band-passes have zeros at z = 1) makes the mean
    /// removal a no-op in exact arithmetic: `sosfiltfilt` is linear in its input (odd
    /// extension and initial conditions included), and a constant, started from its steady
    /// state, filters to exactly zero. Then any offset will do, so the mean of the first block
    /// (which brings the samples near zero, as the whole mean does, for the same rounding)
    /// spares a pass over the whole segment; the outputs differ from the scalar path's by
    /// rounding only, as blocked segments already do.
    fn offsets(&self, channels: &[&[f64]]) -> Vec<f64> {
        let n = channels.first().map_or(0, |c| c.len());
        if !self.remove_dc {
            vec![0.0; channels.len()]
        } else if n > BLOCK && self.band_pass_blocks_dc() {
            channels.iter().map(|c| numpy_mean(&c[..BLOCK])).collect()
        } else {
            numpy_means(channels)
        }
    }

    /// A band-pass section's numerator sums to exactly zero: the cascade's DC gain is zero.
    fn band_pass_blocks_dc(&self) -> bool {
        self.band_pass.iter().any(|s| s[0] + s[1] + s[2] == 0.0)
    }

    /// The filters of the chain as stages of a [`ZeroPhaseChain`].
    fn stages(&self) -> Vec<ZeroPhaseStage<'_>> {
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
        stages
    }

    /// Channels of one length through the chain, `pieces` (a [`packing::plan`] of them) up to
    /// eight at a time in lanes ([`batch::filter_pieces`]), then the steps after the filters.
    fn envelope_pieces(
        &self,
        channels: &[&[f64]],
        pieces: &[Piece],
    ) -> Result<Vec<Vec<f64>>, FilterError> {
        let offsets = self.offsets(channels);
        let filtered =
            batch::filter_pieces(self.kernel, &self.stages(), channels, pieces, &offsets)?;
        Ok(filtered.into_iter().map(|y| self.finish(y)).collect())
    }
}

/// Indices of equal-length items grouped, in order of first appearance.
fn equal_lengths(lengths: impl Iterator<Item = usize>) -> Vec<Vec<usize>> {
    let mut groups: Vec<(usize, Vec<usize>)> = Vec::new();
    for (i, n) in lengths.enumerate() {
        match groups.iter_mut().find(|(m, _)| *m == n) {
            Some((_, g)) => g.push(i),
            None => groups.push((n, vec![i])),
        }
    }
    groups.into_iter().map(|(_, g)| g).collect()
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
        let raw: Vec<f64> =
            emgpipe_filter::signals::test_noise(7, 8000, |k| if k < 4000 { 0.2 } else { 1.0 })
                .into_iter()
                .map(|v| v + 0.2) // with a DC offset the chain must remove
                .collect();
        let env = chain.envelope(&raw).unwrap();
        let mean = |r: std::ops::Range<usize>| env[r.clone()].iter().sum::<f64>() / r.len() as f64;
        let ratio = mean(5000..7500) / mean(500..3500);
        assert!((ratio - 5.0).abs() < 0.5, "envelope ratio {ratio}");
    }

    #[test]
    fn cut_windows_give_the_whole_signal_envelopes_to_rounding() {
        // Long enough that cutting into overlapping windows pays: one channel fills all eight
        // lanes, three channels 24 pieces, eleven (more than a group) 88.
        let n = 12 * BLOCK + 321;
        let noisy = |seed: u64| -> Vec<f64> {
            let burst = |k: usize| (0.2 + (k as f64 * 4e-4).sin().powi(2)) * 1e-3;
            emgpipe_filter::signals::test_noise(seed, n, burst)
                .into_iter()
                .map(|v| v + 2e-4)
                .collect()
        };
        let signals: Vec<Vec<f64>> = (0..11).map(|c| noisy(40 + c)).collect();
        let views: Vec<&[f64]> = signals.iter().map(|s| s.as_slice()).collect();
        let worst = |got: &[Vec<f64>], want: &[Vec<f64>]| {
            emgpipe_filter::signals::worst_relative_difference(
                got.iter().flatten(),
                want.iter().flatten(),
            )
        };
        let low_pass = ConditionConfig {
            notch: None,
            ..ConditionConfig::default()
        };
        // The moving RMS runs on the reassembled channels, after the cut filters.
        let rms = ConditionConfig {
            envelope: crate::config::Envelope::MovingRms {
                window_samples: 100,
            },
            ..low_pass.clone()
        };
        for config in [low_pass, rms] {
            let chain = EmgChain::design(&config, 2000.0, None).unwrap();
            let whole: Vec<Vec<f64>> = views.iter().map(|v| chain.envelope(v).unwrap()).collect();
            for count in [1, 3, 11] {
                let pieces = packing::plan(count, n, chain.context());
                assert!(pieces.len() > count, "{count} channels are cut");
                let got: Vec<Vec<f64>> = chain
                    .envelopes(&views[..count])
                    .into_iter()
                    .map(|r| r.unwrap())
                    .collect();
                let difference = worst(&got, &whole[..count]);
                assert!(difference < 1e-12, "{count} channels: {difference:e}");
                // Cut or not, every kernel computes the same bits.
                for kernel in Kernel::available() {
                    let other: Vec<Vec<f64>> = chain
                        .clone()
                        .with_kernel(kernel)
                        .envelopes(&views[..count])
                        .into_iter()
                        .map(|r| r.unwrap())
                        .collect();
                    assert!(other == got, "{} kernel, {count} channels", kernel.name());
                }
            }
            // Windows overlapping by too little show their cut ends: the check can fail.
            let hasty = chain
                .envelope_pieces(&views[..3], &packing::plan(3, n, 200))
                .unwrap();
            let difference = worst(&hasty, &whole[..3]);
            assert!(difference > 1e-6, "{difference:e}");
        }
    }

    #[test]
    fn butterworth_band_and_high_passes_block_dc_exactly() {
        for (low, high) in [(20.0, 450.0), (10.0, 2000.0)] {
            let config = ConditionConfig {
                band_pass: crate::config::BandPass {
                    low_hz: low,
                    high_hz: high,
                    order: 4,
                },
                ..ConditionConfig::default()
            };
            // 2000 Hz at 2 kHz is past Nyquist: a high-pass.
            let chain = EmgChain::design(&config, 2000.0, Some(50.0)).unwrap();
            assert!(chain.band_pass_blocks_dc(), "{low}–{high} Hz");
        }
    }

    #[test]
    fn long_segments_remove_an_offset_from_their_first_block_to_rounding() {
        // An offset a hundred times the EMG's amplitude that drifts by twice the amplitude over
        // the segment: the first block's mean is not the segment's, and the envelopes still
        // equal the scalar path's (which subtracts numpy's mean of the whole) to rounding.
        let n = 5 * BLOCK + 77;
        let channels: Vec<Vec<f64>> = (0..3)
            .map(|c| {
                emgpipe_filter::signals::test_noise(90 + c, n, |_| 1e-3)
                    .into_iter()
                    .enumerate()
                    .map(|(k, v)| v + 0.1 + 2e-3 * k as f64 / n as f64)
                    .collect()
            })
            .collect();
        let views: Vec<&[f64]> = channels.iter().map(|c| c.as_slice()).collect();
        let chain = EmgChain::design(&ConditionConfig::default(), 2000.0, Some(50.0)).unwrap();
        let offsets = chain.offsets(&views);
        for (offset, c) in offsets.iter().zip(&views) {
            assert_eq!(offset.to_bits(), numpy_mean(&c[..BLOCK]).to_bits());
            assert!((offset - numpy_mean(c)).abs() > 5e-4, "the offsets differ");
        }
        let got: Vec<Vec<f64>> = chain
            .envelopes(&views)
            .into_iter()
            .map(|r| r.unwrap())
            .collect();
        for (g, c) in got.iter().zip(&views) {
            let want = chain.envelope(c).unwrap();
            let difference = emgpipe_filter::signals::worst_relative_difference(g, &want);
            assert!(difference < 1e-12, "{difference:e}");
        }
    }

    #[test]
    fn lane_parallel_envelopes_equal_one_at_a_time_bit_for_bit() {
        let channel = |seed: u64, n: usize, dc: f64| -> Vec<f64> {
            emgpipe_filter::signals::test_noise(seed, n, |_| 1e-3)
                .into_iter()
                .map(|v| v + dc)
                .collect()
        };
        // Six of one length (one group, two spare lanes), one shorter (alone: the scalar path),
        // one too short.
        // Under Miri (which interprets every operation) a tenth of the samples.
        let (long, shorter) = if cfg!(miri) { (400, 250) } else { (4000, 2500) };
        let mut segments: Vec<Vec<f64>> = (0..6)
            .map(|c| channel(11 + c, long, c as f64 * 1e-4))
            .collect();
        segments.push(channel(20, shorter, 0.0));
        segments.push(channel(21, 30, 0.0));
        let views: Vec<&[f64]> = segments.iter().map(|s| s.as_slice()).collect();
        let rms = ConditionConfig {
            envelope: crate::config::Envelope::MovingRms {
                window_samples: 100,
            },
            ..ConditionConfig::default()
        };
        let configs = [ConditionConfig::default(), rms];
        for (config, kernel) in configs
            .iter()
            .flat_map(|c| Kernel::available().into_iter().map(move |k| (c, k)))
        {
            let chain = EmgChain::design(config, 2000.0, Some(50.0))
                .unwrap()
                .with_kernel(kernel);
            let together = chain.envelopes(&views);
            for (segment, lanes) in views.iter().zip(&together) {
                match (chain.envelope(segment), lanes) {
                    (Ok(a), Ok(b)) => assert!(
                        a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{} kernel: segment of {} samples differs",
                        kernel.name(),
                        segment.len()
                    ),
                    (Err(a), Err(b)) => assert_eq!(&a, b),
                    (a, b) => panic!("{a:?} vs {b:?}"),
                }
            }
        }
    }
}
