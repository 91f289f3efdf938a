//! A chain of zero-phase filters over one long segment in cache-sized blocks, the channels in
//! lanes: [`ZeroPhaseChain::run`].
//!
//! Why: `sosfiltfilt` runs each filter forward over the whole (padded) signal and then
//! backward, so a chain of two filters streams the data through memory four times; for a trial
//! of minutes the interleaved signal is tens of megabytes and the sweeps, not the arithmetic,
//! set the speed. Here every filter's forward pass runs block by block and carries its state
//! exactly; its backward pass (once it can finish [`WARM_UPS_PER_PASS`] warm-ups' worth of
//! outputs, a block or a few) starts a little *after* them, at the end of the forward output
//! computed so far, from the steady state of the sample there (as
//! `sosfiltfilt` starts at a signal's end) instead of from the state the far future would have
//! left. That start is forgotten geometrically: after [`warm_up_samples`] samples, chosen from
//! the cascade's own zero-input response, its effect is below 1e-17 of the signal's local
//! magnitude, under f64 rounding. Only outputs past that warm-up are kept (the pass over the
//! warm-up updates the state and stores nothing), and they are written straight into the next
//! filter's buffer, so a block moves from filter to filter without copies, the blocks stay
//! close to L2 and each sample leaves memory once. The first filter's forward pass reads the
//! input itself ([`LaneSource::append_filtered`]: on AVX-512 straight from the channels, while
//! it computes), and the last filter's backward pass hands its outputs over in short runs
//! ([`DRAIN_CHUNK`]), so reading and writing memory overlap with the arithmetic.
//!
//! The last block runs from the true end with `sosfiltfilt`'s own padding and initial
//! conditions, so a segment of at most one block is filtered exactly as
//! [`super::sosfiltfilt_in_place`] filters each channel, bit for bit; longer segments agree with it
//! to rounding: the two paths' rounding noise, which a 6 Hz envelope filter amplifies to
//! ~1e-13 of the peak (the whole-signal path differs from scipy by as much; the tests bound
//! the difference at 1e-12 and check that too short a warm-up fails that bound).

use super::apply::{section_step, sosfilt_zi, sosfiltfilt_padlen};
use super::interleave::{interleave, Lane, LANES};
use super::kernel::Kernel;
use super::lanes::{
    direct_to_columns, sosfilt_columns, sosfilt_lanes, sosfilt_lanes_into, sosfilt_lanes_state,
    sosfilt_lanes_to_columns,
};
use super::{FilterError, PadType, Sos};
use std::mem::MaybeUninit;
use std::ops::Range;

/// Samples per block: 24 576 samples of eight lanes are 1.5 MiB, so a filter's window (block,
/// the band-pass's warm-up and padding) stays within a 2 MiB L2 (Intel); on AMD Zen 4/5 (1 MiB
/// of L2) it spills to L3, which costs less than more warm-ups per sample would. Measured on
/// AMD EPYC (Zen 5), the whole chain: 3 % faster with AVX and 4 % with AVX-512 than 16 384
/// (alternated runs), 32 768 and 40 960 alike, 65 536 slower. A constant, so the outputs are
/// the same on every machine.
pub const BLOCK: usize = 24_576;

/// Samples the last filter hands to `drain` at a time: 128 KiB, so its output buffer stays
/// small beside the blocks, and writing the outputs (streaming stores, bound by memory)
/// alternates with filtering in short bursts instead of one long one; 3–7 % faster than a whole
/// block at a time (alternated runs; 1 024 to 8 192 all alike, 256 slower).
const DRAIN_CHUNK: usize = 2048;

/// How many samples a backward pass started from an approximate state must run before the
/// start no longer shows: the first index after which the cascade's zero-input response from
/// unit states (all sections, both states, either sign pattern) stays below 1e-17, with 10 %
/// added. Measured on the cascade itself rather than bounded from its pole radius, because
/// close poles of several sections make the decay slower than the slowest pole alone predicts.
pub fn warm_up_samples(sos: &Sos) -> usize {
    const LIMIT: usize = 10_000_000;
    let mut worst = 0;
    for alternate in [false, true] {
        let mut z: Vec<[f64; 2]> = (0..sos.len())
            .map(|s| {
                let sign = if alternate && s % 2 == 1 { -1.0 } else { 1.0 };
                [sign, -sign]
            })
            .collect();
        let mut last_large = 0;
        for k in 0..LIMIT {
            let mut input = 0.0;
            let mut largest: f64 = 0.0;
            for (section, state) in sos.iter().zip(z.iter_mut()) {
                let y = section_step(section, state, input);
                largest = largest.max(y.abs()).max(state[0].abs()).max(state[1].abs());
                input = y;
            }
            if largest > 1e-17 {
                last_large = k;
            } else if k > 2 * last_large + 1000 {
                break;
            }
        }
        worst = worst.max(last_large + 1);
    }
    worst + worst / 10
}

/// A filter's backward pass over a long segment waits until it can finish at least this many
/// warm-ups' worth of outputs ([`warm_up_samples`]), so that the warm-up, which it runs and
/// throws away, costs at most a quarter of the pass. Why: the 6 Hz envelope filter's warm-up at
/// 2 kHz (~7 300 samples) ran behind every block, +45 % on that pass with blocks of 16 384
/// samples. Measured on AMD EPYC (Zen 5) with such blocks, the whole chain: 4 warm-ups 4 % faster
/// with AVX and 7 % with AVX-512 than a pass per block, 6 or 8 no faster than 4 (alternated
/// runs). The forward output it waits on lives in L3, not L2; that cost less than the warm-ups.
/// A constant, so the outputs are the same on every machine.
const WARM_UPS_PER_PASS: usize = 4;

/// Where a chain's input comes from, sample by sample in lanes.
pub trait LaneSource {
    /// Appends input samples `range` to `buffer`.
    fn append(&self, range: Range<usize>, buffer: &mut Vec<Lane>);

    /// Appends input samples `range` run forward through `sos` from (and updating) `z`: the
    /// same values as [`LaneSource::append`] then `sosfilt_lanes` over them. A source that
    /// gathers its samples from elsewhere can do both in one pass.
    fn append_filtered(
        &self,
        kernel: Kernel,
        sos: &Sos,
        range: Range<usize>,
        z: &mut [[Lane; 2]],
        buffer: &mut Vec<Lane>,
    ) {
        let start = buffer.len();
        self.append(range, buffer);
        sosfilt_lanes(kernel, sos, &mut buffer[start..], z, false, false);
    }
}

/// Samples already in lanes.
impl LaneSource for &[Lane] {
    fn append(&self, range: Range<usize>, buffer: &mut Vec<Lane>) {
        buffer.extend_from_slice(&self[range]);
    }
}

/// Up to eight columns of one length as a chain's input: sample `k` of lane `l` is
/// `columns[l][k] − offset[l]`, zeros where there is no column. Its filtered appends gather
/// the columns inside the first pass ([`sosfilt_columns`]).
pub struct Columns<'a> {
    /// One channel per lane, all of one length.
    pub columns: Vec<&'a [f64]>,
    /// Subtracted from each lane's samples on the way in (a channel's DC offset).
    pub offset: Lane,
}

impl Columns<'_> {
    fn range(&self, range: Range<usize>) -> Vec<&[f64]> {
        self.columns.iter().map(|c| &c[range.clone()]).collect()
    }
}

impl LaneSource for Columns<'_> {
    fn append(&self, range: Range<usize>, buffer: &mut Vec<Lane>) {
        interleave(&self.range(range), &self.offset, buffer);
    }

    fn append_filtered(
        &self,
        kernel: Kernel,
        sos: &Sos,
        range: Range<usize>,
        z: &mut [[Lane; 2]],
        buffer: &mut Vec<Lane>,
    ) {
        sosfilt_columns(kernel, sos, &self.range(range), &self.offset, z, buffer);
    }
}

/// Where a chain's outputs go ([`ZeroPhaseChain::run`]).
pub trait Drain {
    /// Receives the chain's output samples `i..i + block.len()`.
    fn write(&mut self, i: usize, block: &[Lane]);

    /// Where output samples `range` go, lane by lane (`None` for a lane that keeps none of
    /// them), when every lane keeps either all of them or none. The last filter then writes
    /// them there itself, where its kernel can ([`direct_to_columns`]), instead of handing
    /// them to [`Drain::write`]. The default: `None`, always through `write`.
    fn columns(&mut self, range: Range<usize>) -> Option<[Option<&mut [MaybeUninit<f64>]>; LANES]> {
        let _ = range;
        None
    }
}

/// A closure receives every output through [`Drain::write`].
impl<F: FnMut(usize, &[Lane])> Drain for F {
    fn write(&mut self, i: usize, block: &[Lane]) {
        self(i, block);
    }
}

/// One filter of a chain: zero-phase with the given padding, the output optionally rectified
/// (full-wave) before the next filter.
pub struct ZeroPhaseStage<'a> {
    /// The second-order sections.
    pub sos: &'a Sos,
    /// The edge extension, as `sosfiltfilt`'s `padtype`.
    pub padtype: PadType,
    /// Full-wave rectify the output before the next stage.
    pub rectify: bool,
    /// [`warm_up_samples`] of `sos` (computed once per design, not per segment).
    pub warm_up: usize,
}

/// The filters of a chain, applied in order to up to eight channels in lanes.
pub struct ZeroPhaseChain<'a> {
    stages: Vec<Stage<'a>>,
    kernel: Kernel,
    /// The last filter's output for `drain`.
    out: Vec<Lane>,
}

struct Stage<'a> {
    sos: &'a Sos,
    padtype: PadType,
    rectify: bool,
    edge: usize,
    zi: Vec<[f64; 2]>,
    warm_up: usize,
    /// The fewest outputs a backward pass finishes before the end ([`WARM_UPS_PER_PASS`]).
    batch: usize,
    /// The first edge + 1 input samples, for the left padding.
    head: Vec<Lane>,
    /// The last edge + 1 input samples seen, for the right padding.
    tail: Vec<Lane>,
    /// Forward-pass state, once the left padding has run.
    forward: Option<Vec<[Lane; 2]>>,
    /// Input samples consumed by the forward pass.
    consumed: usize,
    /// Forward output for signal indices `emitted..emitted + fwd.len()` (the right padding's
    /// past n).
    fwd: Vec<Lane>,
    finished: bool,
    /// Output samples emitted.
    emitted: usize,
}

thread_local! {
    // Buffers kept per thread between segments: allocating megabytes afresh for each segment
    // costs more in page faults than filtering them.
    static POOL: std::cell::RefCell<Vec<Vec<Lane>>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn pooled() -> Vec<Lane> {
    let mut v = POOL.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    v.clear();
    v
}

fn give_back(v: Vec<Lane>) {
    POOL.with(|p| p.borrow_mut().push(v));
}

/// `sosfiltfilt`'s extension beyond an end: `end` is the end sample, `inner` the sample as far
/// inside the signal as the padded one lies outside it.
fn extension(padtype: PadType, end: &Lane, inner: &Lane) -> Lane {
    match padtype {
        PadType::Odd => std::array::from_fn(|l| 2.0 * end[l] - inner[l]),
        PadType::Even => *inner,
        PadType::Constant => *end,
    }
}

fn scaled(zi: &[[f64; 2]], by: &Lane) -> Vec<[Lane; 2]> {
    zi.iter()
        .map(|z| {
            [
                std::array::from_fn(|l| z[0] * by[l]),
                std::array::from_fn(|l| z[1] * by[l]),
            ]
        })
        .collect()
}

impl<'a> ZeroPhaseChain<'a> {
    /// The chain of `stages`, run with `kernel` (every kernel gives the same bits).
    pub fn new(stages: &[ZeroPhaseStage<'a>], kernel: Kernel) -> Self {
        let stages = stages
            .iter()
            .map(|s| Stage {
                sos: s.sos,
                padtype: s.padtype,
                rectify: s.rectify,
                edge: sosfiltfilt_padlen(s.sos),
                zi: sosfilt_zi(s.sos),
                warm_up: s.warm_up,
                batch: WARM_UPS_PER_PASS * s.warm_up,
                head: pooled(),
                tail: pooled(),
                forward: None,
                consumed: 0,
                fwd: pooled(),
                finished: false,
                emitted: 0,
            })
            .collect();
        Self {
            stages,
            kernel,
            out: pooled(),
        }
    }

    /// Filters a segment of the `n` samples of `source` (read in order, each once, up to the
    /// last few of each block, which are read twice); `drain(i, block)` receives the chain's
    /// output samples `i..i + block.len()`, each once, in runs that go backward within a block
    /// (`drain` must not assume any order). The same error as `sosfiltfilt` when the segment
    /// is not longer than a filter's padlen. A [`Drain`] that names its destinations
    /// ([`Drain::columns`]) gets the same values written there directly.
    pub fn run(
        mut self,
        n: usize,
        source: &dyn LaneSource,
        drain: &mut dyn Drain,
    ) -> Result<(), FilterError> {
        if let Some(s) = self.stages.iter().find(|s| n <= s.edge) {
            return Err(FilterError::TooShort {
                len: n,
                padlen: s.edge,
            });
        }
        let (first, rest) = self
            .stages
            .split_first_mut()
            .expect("a chain has at least one filter");
        let mut start = 0;
        while start < n {
            let end = (start + BLOCK).min(n);
            first.forward_from(self.kernel, source, n, start..end);
            first.pass_on(self.kernel, rest, n, &mut self.out, drain);
            start = end;
        }
        for stage in self.stages {
            for v in [stage.head, stage.tail, stage.fwd] {
                give_back(v);
            }
        }
        give_back(self.out);
        Ok(())
    }
}

impl Stage<'_> {
    /// Whatever the backward pass can finish goes straight into the next filter's buffer and
    /// through its forward pass, or, after the last filter, to `drain` (through `out`).
    fn pass_on(
        &mut self,
        kernel: Kernel,
        rest: &mut [Stage<'_>],
        n: usize,
        out: &mut Vec<Lane>,
        drain: &mut dyn Drain,
    ) {
        match rest.split_first_mut() {
            Some((next, later)) => {
                if let Some((from, count)) = self.backward_pass(kernel, n, &mut next.fwd) {
                    debug_assert_eq!(from, next.consumed);
                    next.forward_pass(kernel, n, count);
                    next.pass_on(kernel, later, n, out, drain);
                }
            }
            None => self.backward_pass_to(kernel, n, out, drain),
        }
    }

    /// Runs the forward pass over the last `len` samples of `fwd`, the newest input.
    fn forward_pass(&mut self, kernel: Kernel, n: usize, len: usize) {
        let end = self.consumed + len;
        let x = &self.fwd[self.fwd.len() - len..];
        if self.head.len() <= self.edge {
            let wanted = (self.edge + 1 - self.head.len()).min(x.len());
            self.head.extend_from_slice(&x[..wanted]);
        }
        let kept = x.len().min(self.edge + 1);
        self.tail.extend_from_slice(&x[x.len() - kept..]);
        if self.tail.len() > self.edge + 1 {
            self.tail.drain(..self.tail.len() - (self.edge + 1));
        }
        let edge = self.edge;
        // Inputs wait (in fwd) until the left padding can be built from the first edge + 1.
        if let Some(state) = self.forward.as_mut() {
            let fresh = self.fwd.len() - len;
            sosfilt_lanes(
                kernel,
                self.sos,
                &mut self.fwd[fresh..],
                state,
                false,
                false,
            );
        } else {
            if self.head.len() <= edge {
                self.consumed = end;
                return;
            }
            let head = &self.head;
            let mut left: Vec<Lane> = (0..edge)
                .map(|j| extension(self.padtype, &head[0], &head[edge - j]))
                .collect();
            let mut state = scaled(&self.zi, &left[0]);
            sosfilt_lanes(kernel, self.sos, &mut left, &mut state, false, false);
            // Everything received so far (from signal index 0) now runs forward.
            let pending = &mut self.fwd[..];
            sosfilt_lanes(kernel, self.sos, pending, &mut state, false, false);
            self.forward = Some(state);
        }
        self.consumed = end;
        if end == n {
            self.pad_right(kernel);
        }
    }

    /// The first filter's forward pass over input samples `range` of `source`. Until the left
    /// padding can be built (from the first edge + 1 samples), the input waits in `fwd` as for
    /// later filters; after that it goes from the source through the filter in one pass
    /// ([`LaneSource::append_filtered`]), only its last edge + 1 samples copied aside for the
    /// right padding.
    fn forward_from(
        &mut self,
        kernel: Kernel,
        source: &dyn LaneSource,
        n: usize,
        range: Range<usize>,
    ) {
        let mut range = range;
        if self.forward.is_none() {
            let wanted = self.edge + 1 - self.head.len();
            let split = range.end.min(range.start + wanted);
            source.append(range.start..split, &mut self.fwd);
            self.forward_pass(kernel, n, split - range.start);
            range.start = split;
        }
        if range.is_empty() {
            return;
        }
        let from = range.end - range.len().min(self.edge + 1);
        source.append(from..range.end, &mut self.tail);
        if self.tail.len() > self.edge + 1 {
            self.tail.drain(..self.tail.len() - (self.edge + 1));
        }
        let state = self.forward.as_mut().expect("the left padding is built");
        source.append_filtered(kernel, self.sos, range.clone(), state, &mut self.fwd);
        self.consumed = range.end;
        if range.end == n {
            self.pad_right(kernel);
        }
    }

    /// The forward pass over the right padding, once the input has run out.
    fn pad_right(&mut self, kernel: Kernel) {
        let edge = self.edge;
        // tail[edge] is sample n − 1, tail[edge − i] is sample n − 1 − i.
        let tail = &self.tail;
        let mut right: Vec<Lane> = (0..edge)
            .map(|j| extension(self.padtype, &tail[edge], &tail[edge - (j + 1)]))
            .collect();
        let state = self.forward.as_mut().expect("n > edge, so started");
        sosfilt_lanes(kernel, self.sos, &mut right, state, false, false);
        self.fwd.extend_from_slice(&right);
        self.finished = true;
    }

    /// [`Stage::backward_pass`] of the last filter, its final outputs handed to `drain` through
    /// `out` [`DRAIN_CHUNK`] samples at a time, last chunk first (the pass runs backward).
    fn backward_pass_to(
        &mut self,
        kernel: Kernel,
        n: usize,
        out: &mut Vec<Lane>,
        drain: &mut dyn Drain,
    ) {
        let Some((from, count, mut state)) = self.backward_warm_up(kernel, n) else {
            return;
        };
        let final_part = &self.fwd[..count];
        let direct = direct_to_columns(kernel, self.sos);
        let mut end = count;
        while end > 0 {
            let start = end.saturating_sub(DRAIN_CHUNK);
            if direct {
                if let Some(mut columns) = drain.columns(from + start..from + end) {
                    sosfilt_lanes_to_columns(
                        kernel,
                        self.sos,
                        &final_part[start..end],
                        &mut columns,
                        &mut state,
                        self.rectify,
                    );
                    end = start;
                    continue;
                }
            }
            out.clear();
            out.reserve(end - start);
            let spare = &mut out.spare_capacity_mut()[..end - start];
            sosfilt_lanes_into(
                kernel,
                self.sos,
                &final_part[start..end],
                spare,
                &mut state,
                true,
                self.rectify,
            );
            // SAFETY: sosfilt_lanes_into wrote all of them.
            unsafe { out.set_len(end - start) };
            drain.write(from + start, out);
            end = start;
        }
        self.fwd.drain(..count);
        self.emitted = from + count;
    }

    /// The start of a backward pass: which outputs are final (signal index and count) and the
    /// state after running over the warm-up behind them; `None` when nothing is final yet.
    fn backward_warm_up(
        &mut self,
        kernel: Kernel,
        n: usize,
    ) -> Option<(usize, usize, Vec<[Lane; 2]>)> {
        self.forward.as_ref()?;
        let from = self.emitted;
        let keep_end = if self.finished {
            n
        } else {
            self.consumed.saturating_sub(self.warm_up)
        };
        if keep_end <= from || (!self.finished && keep_end - from < self.batch) {
            return None;
        }
        let count = keep_end - from;
        let start_value = self.fwd[self.fwd.len() - 1];
        let mut state = scaled(&self.zi, &start_value);
        sosfilt_lanes_state(kernel, self.sos, &self.fwd[count..], &mut state, true);
        Some((from, count, state))
    }

    /// Runs backward over the forward output held and appends to `dst` the outputs that are
    /// final: all of them once the forward pass has reached the end, else those at least a
    /// warm-up before its frontier. The pass over the samples behind them only warms the state
    /// up (their outputs are not final and not kept), so the forward output there stays for the
    /// next block; the rest of `fwd` is dropped. Returns the signal index and count appended.
    fn backward_pass(
        &mut self,
        kernel: Kernel,
        n: usize,
        dst: &mut Vec<Lane>,
    ) -> Option<(usize, usize)> {
        let (from, count, mut state) = self.backward_warm_up(kernel, n)?;
        dst.reserve(count);
        let spare = &mut dst.spare_capacity_mut()[..count];
        sosfilt_lanes_into(
            kernel,
            self.sos,
            &self.fwd[..count],
            spare,
            &mut state,
            true,
            self.rectify,
        );
        // SAFETY: sosfilt_lanes_into wrote all `count` samples after the old length.
        unsafe { dst.set_len(dst.len() + count) };
        self.fwd.drain(..count);
        self.emitted = from + count;
        Some((from, count))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::LANES;
    use crate::{butter, iirnotch, sosfiltfilt_padded, Band};

    fn noise(seed: u64, n: usize) -> Vec<f64> {
        crate::signals::test_noise(seed, n, |k| 1.0 + (k as f64 * 1e-3).sin().powi(2) * 20.0)
    }

    /// The chain one channel at a time through the scalar whole-signal `sosfiltfilt`.
    fn exact(stages: &[ZeroPhaseStage], x: &[Lane]) -> Vec<Lane> {
        let channels: Vec<Vec<f64>> = (0..LANES)
            .map(|l| {
                let mut y: Vec<f64> = x.iter().map(|v| v[l]).collect();
                for stage in stages {
                    y = sosfiltfilt_padded(stage.sos, &y, None, stage.padtype).unwrap();
                    if stage.rectify {
                        y.iter_mut().for_each(|v| *v = v.abs());
                    }
                }
                y
            })
            .collect();
        (0..x.len())
            .map(|k| std::array::from_fn(|l| channels[l][k]))
            .collect()
    }

    fn streamed(stages: &[ZeroPhaseStage], x: &[Lane], kernel: Kernel) -> Vec<Lane> {
        let mut out: Vec<Option<Lane>> = vec![None; x.len()];
        ZeroPhaseChain::new(stages, kernel)
            .run(x.len(), &x, &mut |i: usize, block: &[Lane]| {
                for (slot, v) in out[i..i + block.len()].iter_mut().zip(block) {
                    assert!(slot.replace(*v).is_none(), "each output arrives once");
                }
            })
            .unwrap();
        out.into_iter()
            .map(|v| v.expect("every output arrives"))
            .collect()
    }

    fn worst_difference(a: &[Lane], b: &[Lane]) -> f64 {
        crate::signals::worst_relative_difference(a.iter().flatten(), b.iter().flatten())
    }

    fn emg_chain() -> (Sos, Sos, Sos) {
        (
            butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap(),
            vec![iirnotch(50.0, 30.0, 2000.0).unwrap()],
            butter(4, Band::Lowpass(6.0), 2000.0).unwrap(),
        )
    }

    fn stages<'a>(
        bp: &'a Sos,
        notch: &'a Sos,
        lp: &'a Sos,
        warm_up: Option<usize>,
    ) -> Vec<ZeroPhaseStage<'a>> {
        [
            (bp, PadType::Odd, false),
            (notch, PadType::Odd, true),
            (lp, PadType::Even, false),
        ]
        .into_iter()
        .map(|(sos, padtype, rectify)| ZeroPhaseStage {
            sos,
            padtype,
            rectify,
            // Under Miri the warm-up is not measured (millions of interpreted steps): these
            // tests' segments fit in one block, where the warm-up length does not matter.
            warm_up: warm_up.unwrap_or_else(|| {
                if cfg!(miri) {
                    100
                } else {
                    warm_up_samples(sos)
                }
            }),
        })
        .collect()
    }

    fn lanes_of(n: usize) -> Vec<Lane> {
        let channels: Vec<Vec<f64>> = (0..LANES).map(|c| noise(c as u64 + 11, n)).collect();
        (0..n)
            .map(|k| std::array::from_fn(|c| channels[c][k]))
            .collect()
    }

    #[test]
    fn every_kernel_and_padding_is_bit_for_bit_the_scalar_path() {
        // One filter at a time, one block: every lane kernel this CPU has (AVX-512, AVX,
        // portable) against the scalar cascade, including the section-by-section fallback of a
        // 10-section cascade.
        let designs: Vec<Sos> = vec![
            butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap(),
            butter(4, Band::Lowpass(6.0), 2000.0).unwrap(),
            butter(3, Band::Highpass(10.0), 1000.0).unwrap(),
            vec![iirnotch(50.0, 30.0, 2000.0).unwrap()],
            butter(10, Band::Bandpass(5.0, 300.0), 2000.0).unwrap(),
        ];
        // Under Miri (which interprets every operation) fewer samples, still past every padlen.
        let x = lanes_of(if cfg!(miri) { 301 } else { 3001 });
        for sos in &designs {
            for padtype in [PadType::Odd, PadType::Even, PadType::Constant] {
                // One block: the warm-up length does not change the result (not measured
                // under Miri, where it would take millions of interpreted steps).
                let warm_up = if cfg!(miri) {
                    100
                } else {
                    warm_up_samples(sos)
                };
                let stage = [ZeroPhaseStage {
                    sos,
                    padtype,
                    rectify: false,
                    warm_up,
                }];
                let want = exact(&stage, &x);
                for kernel in Kernel::available() {
                    let got = streamed(&stage, &x, kernel);
                    assert!(
                        got == want,
                        "{} kernel, {} sections, {padtype:?}",
                        kernel.name(),
                        sos.len()
                    );
                }
            }
        }
    }

    #[test]
    fn short_segments_are_filtered_bit_for_bit_as_whole_signal_passes() {
        let (bp, notch, lp) = emg_chain();
        let chain = stages(&bp, &notch, &lp, None);
        // Within one block everything runs from the true end.
        for n in [100, 5_000, BLOCK] {
            let x = lanes_of(n);
            let want = exact(&chain, &x);
            for kernel in Kernel::available() {
                let got = streamed(&chain, &x, kernel);
                assert!(got == want, "{} kernel, {n} samples", kernel.name());
            }
        }
    }

    #[test]
    fn long_segments_agree_with_whole_signal_passes_to_rounding() {
        let (bp, notch, lp) = emg_chain();
        let x = lanes_of(6 * BLOCK + 1234);
        let reference = exact(&stages(&bp, &notch, &lp, None), &x);
        let blocked = streamed(&stages(&bp, &notch, &lp, None), &x, Kernel::PORTABLE);
        let difference = worst_difference(&blocked, &reference);
        // The two differ only in rounding: the 6 Hz envelope filter amplifies rounding noise
        // to ~1e-13 of the peak (the whole-signal path differs from scipy by as much).
        assert!(difference < 1e-12, "{difference:e}");
        // Blocked, every kernel computes the portable kernel's bits.
        for kernel in Kernel::available() {
            let got = streamed(&stages(&bp, &notch, &lp, None), &x, kernel);
            assert!(got == blocked, "{} kernel", kernel.name());
        }
        // Too short a warm-up shows: the check can fail.
        let hasty = streamed(&stages(&bp, &notch, &lp, Some(200)), &x, Kernel::best());
        let difference = worst_difference(&hasty, &reference);
        assert!(difference > 1e-6, "{difference:e}");
    }

    /// A drain that names its destinations: lanes `0..kept` of every sample into columns,
    /// the rest dropped.
    struct ToColumns {
        columns: Vec<Vec<MaybeUninit<f64>>>,
        direct: usize,
    }

    impl Drain for ToColumns {
        fn write(&mut self, i: usize, block: &[Lane]) {
            for (column, l) in self.columns.iter_mut().zip(0..) {
                for (slot, v) in column[i..i + block.len()].iter_mut().zip(block) {
                    slot.write(v[l]);
                }
            }
        }

        fn columns(
            &mut self,
            range: Range<usize>,
        ) -> Option<[Option<&mut [MaybeUninit<f64>]>; LANES]> {
            self.direct += range.len();
            let mut columns = self.columns.iter_mut();
            Some(std::array::from_fn(|_| {
                columns.next().map(|c| &mut c[range.clone()])
            }))
        }
    }

    #[test]
    fn a_drain_that_names_its_columns_gets_the_same_bits() {
        // Several blocks and a length off the four-sample step; six of the eight lanes kept.
        let (bp, notch, lp) = emg_chain();
        let chain = stages(&bp, &notch, &lp, None);
        let n = if cfg!(miri) { 1001 } else { 3 * BLOCK + 1003 };
        let x = lanes_of(n);
        for kernel in Kernel::available() {
            let want = streamed(&chain, &x, kernel);
            let mut drain = ToColumns {
                columns: vec![vec![MaybeUninit::new(f64::NAN); n]; 6],
                direct: 0,
            };
            ZeroPhaseChain::new(&chain, kernel)
                .run(n, &&x[..], &mut drain)
                .unwrap();
            // The envelope filter (two sections) runs straight into the columns with AVX.
            assert_eq!(
                drain.direct > 0,
                direct_to_columns(kernel, &lp),
                "{}",
                kernel.name()
            );
            for (l, column) in drain.columns.iter().enumerate() {
                for (k, v) in column.iter().enumerate() {
                    // SAFETY: every slot was initialised (NaN) and then written.
                    let got = unsafe { v.assume_init() };
                    assert_eq!(
                        got.to_bits(),
                        want[k][l].to_bits(),
                        "{} kernel, lane {l}, sample {k}",
                        kernel.name()
                    );
                }
            }
        }
    }

    #[test]
    fn warm_ups_follow_the_slowest_poles() {
        let (bp, notch, lp) = emg_chain();
        let (bp, notch, lp) = (
            warm_up_samples(&bp),
            warm_up_samples(&notch),
            warm_up_samples(&lp),
        );
        // The 6 Hz pole pair closest to the unit circle decays as exp(−2π·6·sin(22.5°)·t):
        // 1e-17 after ln(1e17)/(2π·6·0.383/2000) ≈ 5 400 samples; the cascade needs a little more.
        assert!((5_400..12_000).contains(&lp), "{lp}");
        assert!(bp < lp, "{bp} {lp}");
        // The Q = 30 notch's poles decay as exp(−π·(50/30)·t): ≈ 15 000 samples.
        assert!((14_900..20_000).contains(&notch), "{notch}");
    }

    #[test]
    fn too_short_segments_are_refused() {
        let (bp, notch, lp) = emg_chain();
        let chain = stages(&bp, &notch, &lp, None);
        let x = lanes_of(20);
        let result = ZeroPhaseChain::new(&chain, Kernel::best()).run(
            x.len(),
            &&x[..],
            &mut |_: usize, _: &[Lane]| {},
        );
        assert!(matches!(result, Err(FilterError::TooShort { len: 20, .. })));
        // Two sections: padlen 3·(2·2 + 1) = 15, so 15 samples are too few and 16 enough, as
        // in the scalar path.
        let lp = [ZeroPhaseStage {
            sos: &lp,
            padtype: PadType::Odd,
            rectify: false,
            warm_up: 100,
        }];
        let run = |n: usize| {
            let zeros = vec![[0.0; LANES]; n];
            ZeroPhaseChain::new(&lp, Kernel::best()).run(
                n,
                &&zeros[..],
                &mut |_: usize, _: &[Lane]| {},
            )
        };
        assert!(matches!(
            run(15),
            Err(FilterError::TooShort {
                len: 15,
                padlen: 15
            })
        ));
        assert!(sosfiltfilt_padded(lp[0].sos, &[0.0; 15], None, PadType::Odd).is_err());
        assert!(run(16).is_ok());
    }
}
