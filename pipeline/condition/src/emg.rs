//! The EMG chain of paper 000 §2.1 on one channel: DC removal, band-pass, optional mains notch,
//! full-wave rectification, envelope. Runs on each contiguous segment separately, so a dropped
//! block never smears filter transients or interpolated samples across the trial.

use crate::config::{ConditionConfig, Envelope};
use crate::filter::interleave::{deinterleave, interleave};
use std::mem::MaybeUninit;

use crate::filter::hugepages::output_buffer;
use crate::filter::lanes::{Lane, LANES};
use crate::filter::packing::{self, Piece};
use crate::filter::stream::{warm_up_samples, ZeroPhaseChain, ZeroPhaseStage, BLOCK};
use crate::filter::{butter, iirnotch, sosfiltfilt_in_place, Band, FilterError, PadType, Sos};
use crate::mean::{numpy_mean, numpy_means};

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
            // numpy's x.mean(), bit for bit (the lane path takes the same).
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
    /// [`crate::filter::lanes`] together, in cache-sized blocks ([`crate::filter::stream`]);
    /// long ones are first cut into overlapping windows that fill all eight lanes
    /// ([`crate::filter::packing`]). Results are bit-identical to one at a time for segments up
    /// to 16 384 samples and equal to rounding (~1e-13 of the envelope's peak) beyond.
    pub fn envelopes(&self, segments: &[&[f64]]) -> Vec<Result<Vec<f64>, FilterError>> {
        let mut out: Vec<Option<Result<Vec<f64>, FilterError>>> =
            (0..segments.len()).map(|_| None).collect();
        let mut pending: Vec<usize> = (0..segments.len()).collect();
        while let Some(&first) = pending.first() {
            let n = segments[first].len();
            let group: Vec<usize> = pending
                .iter()
                .copied()
                .filter(|&i| segments[i].len() == n)
                .collect();
            pending.retain(|i| !group.contains(i));
            let channels: Vec<&[f64]> = group.iter().map(|&i| segments[i]).collect();
            let results = if n > BLOCK {
                let pieces = packing::plan(channels.len(), n, self.context());
                self.envelope_pieces(&channels, &pieces)
            } else if channels.len() == 1 {
                self.envelope(channels[0]).map(|e| vec![e])
            } else {
                // Short segments: whole, eight at a time.
                let pieces = packing::whole(channels.len(), n);
                self.envelope_pieces(&channels, &pieces)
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

    /// The overlap a cut window needs on each side: the chain's warm-ups summed, since a cut's
    /// transient passes through every filter in turn.
    fn context(&self) -> usize {
        self.warm_ups.iter().sum()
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
    /// eight at a time in lanes; spare lanes carry zeros and are dropped.
    fn envelope_pieces(
        &self,
        channels: &[&[f64]],
        pieces: &[Piece],
    ) -> Result<Vec<Vec<f64>>, FilterError> {
        let n = channels[0].len();
        // numpy's x.mean() of each channel (as the scalar path), the channels summed side by side.
        let means: Vec<f64> = if self.remove_dc {
            numpy_means(channels)
        } else {
            vec![0.0; channels.len()]
        };
        let stages = self.stages();
        let mut out: Vec<Vec<f64>> = channels.iter().map(|_| output_buffer(n)).collect();
        let mut written = vec![0usize; channels.len()];
        {
            // Each piece's kept outputs, cut from its channel's spare capacity: the kept ranges
            // of a channel tile 0..n in piece order (packing::plan), so the cuts are disjoint.
            let mut dests: Vec<&mut [MaybeUninit<f64>]> = Vec::with_capacity(pieces.len());
            let mut rest: Vec<&mut [MaybeUninit<f64>]> = out
                .iter_mut()
                .map(|o| &mut o.spare_capacity_mut()[..n])
                .collect();
            for piece in pieces {
                let spare = std::mem::take(&mut rest[piece.channel]);
                let (mine, later) = spare.split_at_mut(piece.kept.len());
                rest[piece.channel] = later;
                dests.push(mine);
            }
            for (group, group_dests) in pieces.chunks(LANES).zip(dests.chunks_mut(LANES)) {
                let window = group[0].window.len();
                // Spare lanes read zeros (which filter to exact zeros); without DC removal the
                // means are +0, and x − 0 is x.
                let offset: Lane =
                    std::array::from_fn(|l| group.get(l).map_or(0.0, |p| means[p.channel]));
                let mut fill = |range: std::ops::Range<usize>, buffer: &mut Vec<Lane>| {
                    let columns: Vec<&[f64]> = group
                        .iter()
                        .map(|p| {
                            let start = p.window.start;
                            &channels[p.channel][start + range.start..start + range.end]
                        })
                        .collect();
                    interleave(&columns, &offset, buffer);
                };
                // Kept outputs in window coordinates.
                let kept: Vec<std::ops::Range<usize>> = group
                    .iter()
                    .map(|p| p.kept.start - p.window.start..p.kept.end - p.window.start)
                    .collect();
                let mut written_by_lane = [0usize; LANES];
                let mut drain = |i: usize, block: &[Lane]| {
                    write_kept(i, block, &kept, group_dests, &mut written_by_lane);
                };
                ZeroPhaseChain::new(&stages).run(window, &mut fill, &mut drain)?;
                for (p, count) in group.iter().zip(written_by_lane) {
                    written[p.channel] += count;
                }
            }
        }
        Ok(out
            .into_iter()
            .zip(written)
            .map(|(mut y, count)| {
                assert_eq!(count, n, "the kept ranges tile every channel");
                // SAFETY: the first n slots of the spare capacity were all written (counted
                // above: the kept ranges are disjoint and n samples were written into them).
                unsafe { y.set_len(n) };
                self.finish(y)
            })
            .collect())
    }
}

/// Writes the outputs `i..i + block.len()` (window coordinates) of each lane that falls in its
/// kept range `kept[l]` into `dests[l]` (the kept range's slots), counting them in `written`.
fn write_kept(
    i: usize,
    block: &[Lane],
    kept: &[std::ops::Range<usize>],
    dests: &mut [&mut [MaybeUninit<f64>]],
    written: &mut [usize; LANES],
) {
    // Between consecutive kept-range ends every lane keeps all or nothing.
    let end = i + block.len();
    let mut cuts: Vec<usize> = kept
        .iter()
        .flat_map(|r| [r.start, r.end])
        .filter(|&c| c > i && c < end)
        .chain([i, end])
        .collect();
    cuts.sort_unstable();
    cuts.dedup();
    for span in cuts.windows(2) {
        let (a, b) = (span[0], span[1]);
        let mut targets: [Option<&mut [MaybeUninit<f64>]>; LANES] = Default::default();
        for (l, (target, (dest, r))) in targets
            .iter_mut()
            .zip(dests.iter_mut().zip(kept))
            .enumerate()
        {
            if r.start <= a && b <= r.end {
                *target = Some(&mut dest[a - r.start..b - r.start]);
                written[l] += b - a;
            }
        }
        deinterleave(&block[a - i..b - i], &mut targets);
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
        let raw: Vec<f64> = crate::test_noise(7, 8000, |k| if k < 4000 { 0.2 } else { 1.0 })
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
            crate::test_noise(seed, n, burst)
                .into_iter()
                .map(|v| v + 2e-4)
                .collect()
        };
        let signals: Vec<Vec<f64>> = (0..11).map(|c| noisy(40 + c)).collect();
        let views: Vec<&[f64]> = signals.iter().map(|s| s.as_slice()).collect();
        let worst = |got: &[Vec<f64>], want: &[Vec<f64>]| {
            crate::worst_relative_difference(got.iter().flatten(), want.iter().flatten())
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
    fn lane_parallel_envelopes_equal_one_at_a_time_bit_for_bit() {
        let channel = |seed: u64, n: usize, dc: f64| -> Vec<f64> {
            crate::test_noise(seed, n, |_| 1e-3)
                .into_iter()
                .map(|v| v + dc)
                .collect()
        };
        // Six of one length (one group, two spare lanes), one shorter (alone: the scalar path),
        // one too short.
        let mut segments: Vec<Vec<f64>> = (0..6)
            .map(|c| channel(11 + c, 4000, c as f64 * 1e-4))
            .collect();
        segments.push(channel(20, 2500, 0.0));
        segments.push(channel(21, 30, 0.0));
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
