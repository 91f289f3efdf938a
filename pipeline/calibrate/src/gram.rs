//! `JᵀJ` of a block of Jacobian rows, added to the upper triangle of the normal equations: the
//! other half of the calibration's time besides the model (35–52 parameters give 630–1 380
//! products per sample).
//!
//! The triangle is covered by tiles of 4 rows × `V::LANES` columns whose accumulators stay in
//! registers while the tile passes over all rows of the block (a symmetric rank-k update in the
//! manner of a GEMM micro-kernel): per sample and tile, four broadcasts and one load feed
//! 4·`V::LANES` products, and the triangle itself is loaded and stored once per block instead
//! of once per sample.
//!
//! Written by hand rather than handed to a BLAS (matrixmultiply, OpenBLAS): those pick their
//! kernel and summation order by CPU (FMA or not, block sizes), which would make the last bits
//! of a calibration, and along flat valleys its iteration path, depend on the machine. Here
//! every element is Σ_k j_ka·j_kb summed in sample order with separate multiplies and adds,
//! then added to the triangle: the same on every machine and for every [`Lanes`] type.

use emgpipe_model::lanes::Lanes;

/// Adds `JᵀJ` of the first `rows` rows of `block` (row-major, `stride` columns, zero beyond
/// the `n` parameters) to `upper`, the row-major upper triangle (same stride; row a is updated
/// from the multiple of `V::LANES` at or below its diagonal to the padded end, so the few
/// elements left of the diagonal are computed and never read). `stride` is a multiple of
/// `V::LANES`.
#[inline(always)]
pub(crate) fn add_gram<V: Lanes>(
    upper: &mut [f64],
    block: &[f64],
    rows: usize,
    (n, stride): (usize, usize),
) {
    debug_assert_eq!(stride % V::LANES, 0);
    debug_assert!(stride % 4 == 0 && n <= stride);
    let block = &block[..rows * stride];
    for a0 in (0..n).step_by(4) {
        let from = a0 / V::LANES * V::LANES;
        for b0 in (from..stride).step_by(V::LANES) {
            let mut sums = [V::splat(0.0); 4];
            for row in block.chunks_exact(stride) {
                let b = V::load(&row[b0..b0 + V::LANES]);
                for (i, sum) in sums.iter_mut().enumerate() {
                    *sum = *sum + V::splat(row[a0 + i]) * b;
                }
            }
            for (i, sum) in sums.iter().enumerate() {
                let cell = &mut upper[(a0 + i) * stride + b0..(a0 + i) * stride + b0 + V::LANES];
                (V::load(cell) + *sum).store(cell);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emgpipe_model::lanes::{with_widest_lanes, LaneTask};

    struct Gram<'a> {
        block: &'a [f64],
        rows: usize,
        n: usize,
        stride: usize,
    }

    impl LaneTask for Gram<'_> {
        type Output = Vec<f64>;
        #[inline(always)]
        fn run<V: Lanes>(self) -> Vec<f64> {
            let mut upper = vec![0.25; self.stride * self.stride];
            add_gram::<V>(&mut upper, self.block, self.rows, (self.n, self.stride));
            upper
        }
    }

    /// Every element of the triangle is 0.25 + Σ_k j_ka·j_kb in sample order, bit for bit, on
    /// the widest lanes of this CPU and on the portable ones.
    #[test]
    fn tiles_give_the_sample_order_sums_bit_for_bit_on_every_lane_type() {
        for (n, rows) in [(35_usize, 64), (52, 64), (41, 7), (8, 1)] {
            let stride = n.next_multiple_of(8);
            let block: Vec<f64> = (0..64 * stride)
                .map(|k| {
                    if k % stride < n {
                        ((k * 37 % 101) as f64 - 50.0) / 7.0 + (k as f64).sin() * 1e-3
                    } else {
                        0.0
                    }
                })
                .collect();
            let task = || Gram {
                block: &block,
                rows,
                n,
                stride,
            };
            let widest = with_widest_lanes(false, task());
            let portable = with_widest_lanes(true, task());
            for a in 0..n {
                for b in a..n {
                    let mut sum = 0.0;
                    for k in 0..rows {
                        sum += block[k * stride + a] * block[k * stride + b];
                    }
                    let expected = 0.25 + sum;
                    let at = a * stride + b;
                    assert_eq!(
                        widest[at].to_bits(),
                        expected.to_bits(),
                        "n {n}: ({a}, {b})"
                    );
                    assert_eq!(
                        portable[at].to_bits(),
                        expected.to_bits(),
                        "n {n}: ({a}, {b})"
                    );
                }
            }
        }
    }
}
