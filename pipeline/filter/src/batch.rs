//! The multichannel engine: channels of one length through a chain of zero-phase filters,
//! eight at a time in lanes, into fresh output vectors; one entry point, [`filter_pieces`].
//!
//! Long channels arrive cut into overlapping windows ([`super::packing::plan`]) so that every
//! lane of a group has work; each window runs through a [`ZeroPhaseChain`] (cache-sized blocks),
//! and only its kept range (the part far enough from the cuts) is written out, straight from
//! the lanes into the output vectors ([`deinterleave`]). The outputs are allocated but not
//! zeroed first ([`output_buffer`]: huge pages, no pass of zeros the filters then overwrite), so
//! the one `unsafe` here is the `set_len` after every slot has been written, which the engine
//! counts and asserts.

use std::mem::MaybeUninit;
use std::ops::Range;

use super::hugepages::output_buffer;
use super::interleave::{deinterleave, Lane, LANES};
use super::kernel::Kernel;
use super::packing::Piece;
use super::stream::{Columns, Drain, ZeroPhaseChain, ZeroPhaseStage};
use super::FilterError;

/// Output channels from this size up are written with streaming stores.
const STREAMING_BYTES: usize = 4 << 20;

/// Runs `channels` (all of one length `n`) through `stages` with `kernel`: `pieces` (a
/// [`super::packing::plan`] or [`super::packing::whole`] of them) up to eight at a time in lanes,
/// `offsets[c]` subtracted from channel `c` on the way in. Returns one output of `n` samples
/// per channel. Spare lanes carry zeros, which filter to exact zeros, and are dropped.
pub fn filter_pieces(
    kernel: Kernel,
    stages: &[ZeroPhaseStage<'_>],
    channels: &[&[f64]],
    pieces: &[Piece],
    offsets: &[f64],
) -> Result<Vec<Vec<f64>>, FilterError> {
    let n = channels.first().map_or(0, |c| c.len());
    assert!(
        channels.iter().all(|c| c.len() == n),
        "channels of one length"
    );
    assert_eq!(offsets.len(), channels.len(), "one offset per channel");
    let mut out: Vec<Vec<f64>> = channels.iter().map(|_| output_buffer(n)).collect();
    let slots = out
        .iter_mut()
        .map(|o| &mut o.spare_capacity_mut()[..n])
        .collect();
    run_pieces(kernel, stages, channels, pieces, offsets, slots)?;
    Ok(out
        .into_iter()
        .map(|mut y| {
            // SAFETY: run_pieces wrote the first n slots of the spare capacity (it asserts
            // that the kept ranges, which tile 0..n, were written in full).
            unsafe { y.set_len(n) };
            y
        })
        .collect())
}

/// [`filter_pieces`] into `slots`, each piece's kept outputs written into its channel's slots.
fn run_pieces(
    kernel: Kernel,
    stages: &[ZeroPhaseStage<'_>],
    channels: &[&[f64]],
    pieces: &[Piece],
    offsets: &[f64],
    mut slots: Vec<&mut [MaybeUninit<f64>]>,
) -> Result<(), FilterError> {
    // Channels of megabytes are written past the caches (interleave::deinterleave).
    let streaming =
        slots.first().map_or(0, |s| s.len()) * std::mem::size_of::<f64>() >= STREAMING_BYTES;
    // Each piece's kept slots, cut from its channel's: the kept ranges of a channel tile
    // 0..n in piece order (packing::plan), so the cuts are disjoint.
    let mut dests: Vec<&mut [MaybeUninit<f64>]> = Vec::with_capacity(pieces.len());
    for piece in pieces {
        let spare = std::mem::take(&mut slots[piece.channel]);
        let (mine, later) = spare.split_at_mut(piece.kept.len());
        slots[piece.channel] = later;
        dests.push(mine);
    }
    for (group, group_dests) in pieces.chunks(LANES).zip(dests.chunks_mut(LANES)) {
        let window = group[0].window.len();
        // Without DC removal the offsets are +0, and x − 0 is x.
        let offset: Lane =
            std::array::from_fn(|l| group.get(l).map_or(0.0, |p| offsets[p.channel]));
        // Kept outputs in window coordinates.
        let kept: Vec<Range<usize>> = group
            .iter()
            .map(|p| p.kept.start - p.window.start..p.kept.end - p.window.start)
            .collect();
        let source = Columns {
            columns: group
                .iter()
                .map(|p| &channels[p.channel][p.window.clone()])
                .collect(),
            offset,
        };
        let mut written_by_lane = [0usize; LANES];
        let mut drain = KeptOutputs {
            kept: &kept,
            dests: group_dests,
            written: &mut written_by_lane,
            kernel,
            streaming,
        };
        ZeroPhaseChain::new(stages, kernel).run(window, &source, &mut drain)?;
        for (p, count) in group.iter().zip(written_by_lane) {
            assert_eq!(count, p.kept.len(), "every kept output is written");
        }
    }
    Ok(())
}

/// Where a lane group's outputs go: lane `l` keeps window samples `kept[l]` into `dests[l]`
/// (the kept range's slots), counting them in `written[l]`; written with `kernel`,
/// `streaming` as [`deinterleave`].
struct KeptOutputs<'a, 'b> {
    kept: &'a [Range<usize>],
    dests: &'a mut [&'b mut [MaybeUninit<f64>]],
    written: &'a mut [usize; LANES],
    kernel: Kernel,
    streaming: bool,
}

impl Drain for KeptOutputs<'_, '_> {
    /// Writes the outputs `i..i + block.len()` (window coordinates) of each lane that falls in
    /// its kept range.
    fn write(&mut self, i: usize, block: &[Lane]) {
        let (kernel, streaming) = (self.kernel, self.streaming);
        // Between consecutive kept-range ends every lane keeps all or nothing.
        let end = i + block.len();
        let mut cuts: Vec<usize> = self
            .kept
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
                .zip(self.dests.iter_mut().zip(self.kept))
                .enumerate()
            {
                if r.start <= a && b <= r.end {
                    *target = Some(&mut dest[a - r.start..b - r.start]);
                    self.written[l] += b - a;
                }
            }
            deinterleave(kernel, &block[a - i..b - i], &mut targets, streaming);
        }
    }

    /// The kept slots of window samples `range`, when no kept range starts or ends inside it.
    fn columns(&mut self, range: Range<usize>) -> Option<[Option<&mut [MaybeUninit<f64>]>; LANES]> {
        let inside = |r: &Range<usize>| r.start <= range.start && range.end <= r.end;
        let outside = |r: &Range<usize>| r.end <= range.start || range.end <= r.start;
        if !self.kept.iter().all(|r| inside(r) || outside(r)) {
            return None;
        }
        let mut targets: [Option<&mut [MaybeUninit<f64>]>; LANES] = Default::default();
        for (l, (target, (dest, r))) in targets
            .iter_mut()
            .zip(self.dests.iter_mut().zip(self.kept))
            .enumerate()
        {
            if inside(r) {
                *target = Some(&mut dest[range.start - r.start..range.end - r.start]);
                self.written[l] += range.len();
            }
        }
        Some(targets)
    }
}
