//! The mean of a signal as numpy computes it, bit for bit: [`numpy_mean`].
//!
//! Why numpy's order: DC removal is the chain's first step, and the scipy reference subtracts
//! `x.mean()`; summing in numpy's order makes the two means equal exactly (the golden tests
//! check it) instead of to rounding. It is also the faster order: numpy's pairwise summation
//! keeps eight independent partial sums, so the sum runs at memory speed rather than at one
//! addition latency per sample.

/// numpy's pairwise summation of a contiguous float64 array (`np.add.reduce`, numpy's
/// `pairwise_sum` in `loops_utils.h`): below 8 values a plain sum from 0; up to 128 eight
/// partial sums over the unrolled stride, combined pairwise, then the remainder; longer
/// arrays split in two at a multiple of 8 near the middle, recursively.
pub fn pairwise_sum(x: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = x.len();
    if n < 8 {
        x.iter().fold(0.0, |sum, v| sum + v)
    } else if n <= BLOCK {
        let mut r: [f64; 8] = std::array::from_fn(|j| x[j]);
        let whole = n - n % 8;
        for chunk in x[8..whole].chunks_exact(8) {
            for (r, v) in r.iter_mut().zip(chunk) {
                *r += v;
            }
        }
        let mut sum = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for v in &x[whole..] {
            sum += v;
        }
        sum
    } else {
        let half = n / 2;
        let split = half - half % 8;
        pairwise_sum(&x[..split]) + pairwise_sum(&x[split..])
    }
}

/// [`pairwise_sum`] of each of several arrays of one length, bit for bit, computed side by side:
/// every array has the same summation tree, and its leaves (at most 128 values) are visited
/// for all arrays in turn, so the arrays stream from memory together (one stream at a time
/// measured slower than the filtering's own read of the same samples).
pub fn pairwise_sums(columns: &[&[f64]]) -> Vec<f64> {
    const BLOCK: usize = 128;
    /// Sums of `columns[..][range]` into `out` (one per column, at most eight).
    fn node(columns: &[&[f64]], range: std::ops::Range<usize>, out: &mut [f64; 8]) {
        let n = range.len();
        if n <= BLOCK {
            for (o, c) in out.iter_mut().zip(columns) {
                *o = pairwise_sum(&c[range.clone()]);
            }
            return;
        }
        let half = n / 2;
        let split = range.start + half - half % 8;
        let mut left = [0.0; 8];
        node(columns, range.start..split, &mut left);
        node(columns, split..range.end, out);
        for (o, l) in out.iter_mut().zip(left) {
            // left + right, as numpy adds them (IEEE addition commutes exactly).
            *o += l;
        }
    }
    let n = columns.first().map_or(0, |c| c.len());
    assert!(columns.iter().all(|c| c.len() == n), "arrays of one length");
    let mut sums = Vec::with_capacity(columns.len());
    for group in columns.chunks(8) {
        let mut out = [0.0; 8];
        node(group, 0..n, &mut out);
        sums.extend_from_slice(&out[..group.len()]);
    }
    sums
}

/// `x.mean()` of numpy: [`pairwise_sum`] divided by the length (NaN for an empty slice, as
/// numpy's).
pub fn numpy_mean(x: &[f64]) -> f64 {
    pairwise_sum(x) / x.len() as f64
}

/// [`numpy_mean`] of each of several arrays of one length, summed side by side
/// ([`pairwise_sums`]).
pub fn numpy_means(columns: &[&[f64]]) -> Vec<f64> {
    let n = columns.first().map_or(0, |c| c.len());
    pairwise_sums(columns)
        .into_iter()
        .map(|sum| sum / n as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_sums_are_exact_and_the_order_is_numpys() {
        assert_eq!(pairwise_sum(&[]), 0.0);
        assert_eq!(pairwise_sum(&[1.0, 2.0, 3.0]), 6.0);
        // 1e16 and fifteen ones: left to right every 1 is lost (doubles near 1e16 are 2
        // apart); numpy's eight partial sums add fourteen of them up apart from the big value.
        let mut x = vec![1.0; 16];
        x[0] = 1e16;
        let left_to_right = x.iter().fold(0.0, |s, v| s + v);
        assert_eq!(left_to_right, 1e16);
        assert_eq!(pairwise_sum(&x), 1e16 + 14.0);
    }

    #[test]
    fn side_by_side_sums_equal_one_at_a_time() {
        for n in [0, 3, 8, 128, 129, 1000, 70_001] {
            let columns: Vec<Vec<f64>> = (0..11)
                .map(|c| crate::signals::test_noise(c as u64, n, |k| 1.0 + (k % 7) as f64 * 1e3))
                .collect();
            let views: Vec<&[f64]> = columns.iter().map(|c| c.as_slice()).collect();
            let one: Vec<u64> = views.iter().map(|c| pairwise_sum(c).to_bits()).collect();
            let together: Vec<u64> = pairwise_sums(&views).iter().map(|s| s.to_bits()).collect();
            assert_eq!(together, one, "{n} samples");
        }
    }
}
