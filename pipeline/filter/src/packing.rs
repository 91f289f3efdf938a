//! Cutting channels of one length into overlapping windows that fill the eight lanes of
//! [`super::lanes`]: [`plan`].
//!
//! Why: a lane kernel costs the same whether it carries one channel or eight, so six channels
//! leave a quarter of every instruction idle, and one long channel seven eighths. A window of a
//! channel filtered as a signal of its own differs from the whole-signal result only near its
//! cut ends, where the filters start from (or end at) a made-up edge; that start is forgotten
//! after each filter's warm-up ([`super::stream::warm_up_samples`]: its zero-input response has
//! fallen below 1e-17). So windows that overlap by `context` = the chain's summed warm-ups on each
//! cut side, and keep only the outputs at least that far from a cut, give the whole-signal
//! outputs to rounding. True signal ends are never cut: windows there start or end at the
//! signal's own end, with `sosfiltfilt`'s padding. The overlap costs work, so the plan picks
//! the number of pieces per channel that minimises lane groups × window length, and cuts
//! nothing when that does not pay (short signals, long warm-ups).

use std::ops::Range;

use super::lanes::LANES;

/// One lane's share: filter samples `window` of channel `channel`, keep the outputs `kept`
/// (a sub-range of `window`, in the channel's sample indices).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Piece {
    /// The channel the window is cut from.
    pub channel: usize,
    /// The samples filtered, in channel coordinates (the kept range plus the overlap on cut sides).
    pub window: Range<usize>,
    /// The samples whose outputs are kept, in channel coordinates.
    pub kept: Range<usize>,
}

/// The pieces of `channels` channels of `n` samples each, for lanes of [`LANES`]: every window
/// has the same length (so a group of up to [`LANES`] pieces runs as one segment), the kept
/// ranges of each channel tile `0..n` in order, and every kept sample lies at least `context`
/// samples inside its window unless the window ends at the signal's own end there. Pieces come
/// channel by channel, in time order within a channel.
pub fn plan(channels: usize, n: usize, context: usize) -> Vec<Piece> {
    let cost = |k: usize| -> Option<usize> {
        let window = window_length(n, k, context)?;
        Some(channels.saturating_mul(k).div_ceil(LANES) * window)
    };
    // The cheapest count; on a tie the fewer pieces (k = 1 always fits).
    let (_, k) = (1..=LANES)
        .filter_map(|k| cost(k).map(|c| (c, k)))
        .min()
        .expect("one piece always fits");
    let window = window_length(n, k, context).expect("one piece always fits");
    (0..channels)
        .flat_map(|channel| {
            (0..k).map(move |j| {
                let kept = j * n / k..(j + 1) * n / k;
                let start = kept.start.saturating_sub(context).min(n - window);
                Piece {
                    channel,
                    window: start..start + window,
                    kept,
                }
            })
        })
        .collect()
}

/// One piece per channel, uncut.
pub fn whole(channels: usize, n: usize) -> Vec<Piece> {
    (0..channels)
        .map(|channel| Piece {
            channel,
            window: 0..n,
            kept: 0..n,
        })
        .collect()
}

/// Window length for `k` pieces: a piece's share plus `context` on both sides; `None` when
/// that is no shorter than the signal (cutting would only add work).
fn window_length(n: usize, k: usize, context: usize) -> Option<usize> {
    if k == 1 {
        return Some(n);
    }
    let window = n.div_ceil(k) + 2 * context;
    (window < n).then_some(window)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(channels: usize, n: usize, context: usize) -> Vec<Piece> {
        let pieces = plan(channels, n, context);
        let window = pieces[0].window.len();
        for c in 0..channels {
            let mine: Vec<&Piece> = pieces.iter().filter(|p| p.channel == c).collect();
            let mut next = 0;
            for p in &mine {
                assert_eq!(p.window.len(), window, "one window length");
                assert!(p.window.end <= n);
                assert_eq!(p.kept.start, next, "kept ranges tile the channel in order");
                next = p.kept.end;
                assert!(p.window.start <= p.kept.start && p.kept.end <= p.window.end);
                if p.window.start > 0 {
                    assert!(p.kept.start - p.window.start >= context, "{p:?}");
                }
                if p.window.end < n {
                    assert!(p.window.end - p.kept.end >= context, "{p:?}");
                }
            }
            assert_eq!(next, n);
        }
        pieces
    }

    #[test]
    fn six_long_channels_are_cut_into_four_pieces_each() {
        // 24 pieces fill three groups of eight lanes: 3 × (300 000 + 2 × 9 200) lane-steps
        // against one group of 1 200 000 with two lanes idle.
        let pieces = check(6, 1_200_000, 9_200);
        assert_eq!(pieces.len(), 24);
        assert_eq!(pieces[0].window.len(), 300_000 + 2 * 9_200);
    }

    #[test]
    fn one_long_channel_fills_all_lanes() {
        let pieces = check(1, 1_200_000, 9_200);
        assert_eq!(pieces.len(), LANES);
    }

    #[test]
    fn nothing_is_cut_when_it_does_not_pay() {
        // Eight channels already fill the lanes; a short signal or a long warm-up makes the
        // overlap cost more than the idle lanes.
        for (channels, n, context) in [
            (8, 1_200_000, 9_200),
            (6, 20_000, 9_200),
            (6, 100_000, 60_000),
        ] {
            let pieces = check(channels, n, context);
            assert_eq!(pieces.len(), channels, "{channels} {n} {context}");
            assert!(pieces
                .iter()
                .all(|p| p.window == (0..n) && p.kept == (0..n)));
        }
    }

    #[test]
    fn awkward_lengths_still_tile() {
        for (channels, n, context) in [
            (3, 1_000_003, 777),
            (5, 99_999, 1_000),
            (11, 500_001, 9_200),
        ] {
            check(channels, n, context);
        }
    }
}
