//! Moving channels into and out of the lanes of [`super::lanes`]: [`interleave`] turns up to
//! eight channel slices into samples of eight lanes (subtracting a per-lane offset on the
//! way) and [`deinterleave`] writes each lane of a run of samples into its channel's output.
//! The lane layout itself ([`Lane`], [`LANES`]) is defined here, so that this module depends on
//! nothing else of the filters.
//!
//! Why a module of its own: one value at a time, each value is a separate strided load or store.
//! Eight samples of eight lanes are an 8×8 block, so with AVX-512 each block is eight full-width
//! loads, a 24-shuffle transpose and eight full-width stores. The long way in runs through
//! [`super::lanes::sosfilt_columns`], which transposes inside the band-pass's first pass (with
//! this module's `transpose`), so [`interleave`] only moves the few samples kept for the
//! padding and the remainders, one value at a time; the way out ([`deinterleave`]) carries
//! every output. Pure data movement plus one subtraction per value, so every path gives the
//! same bits.

use std::mem::MaybeUninit;

use super::kernel::Kernel;

/// Channels per lane group.
pub const LANES: usize = 8;
/// One sample of eight channels.
pub type Lane = [f64; LANES];

/// Appends `columns[l][k] − offset[l]` as lane `l` of sample `k` to `dst`; lanes without a
/// column read zero (and get `0 − offset`). All columns must have the same length.
pub(crate) fn interleave(columns: &[&[f64]], offset: &Lane, dst: &mut Vec<Lane>) {
    assert!(columns.len() <= LANES, "at most {LANES} columns");
    let len = columns.first().map_or(0, |c| c.len());
    assert!(
        columns.iter().all(|c| c.len() == len),
        "columns of one length"
    );
    dst.extend((0..len).map(|k| -> Lane {
        std::array::from_fn(|l| columns.get(l).map_or(0.0, |c| c[k]) - offset[l])
    }));
}

/// Writes lane `l` of every sample of `src` into `dests[l]` (each as long as `src`), for the
/// lanes that have a destination. `streaming` is for long outputs that nobody reads again
/// soon: the AVX-512 path then writes with streaming (non-temporal) stores, which do not read
/// each line in before overwriting it and do not push the chain's working buffers out of cache
/// (the whole chain ~8 % faster on 10-minute channels on Intel; on AMD Zen with AVX they were
/// slower, see [`avx::deinterleave`]); the values are the same either way.
pub(crate) fn deinterleave(
    kernel: Kernel,
    src: &[Lane],
    dests: &mut [Option<&mut [MaybeUninit<f64>]>],
    streaming: bool,
) {
    assert!(dests.len() <= LANES, "at most {LANES} destinations");
    assert!(
        dests.iter().flatten().all(|d| d.len() == src.len()),
        "destinations as long as the source"
    );
    #[cfg(target_arch = "x86_64")]
    {
        use super::kernel::KernelKind;
        match kernel.kind() {
            // SAFETY: a Kernel of this kind exists only where the CPU supports AVX-512F.
            KernelKind::Avx512 => return unsafe { avx512::deinterleave(src, dests, streaming) },
            // SAFETY: a Kernel of this kind exists only where the CPU supports AVX (and FMA).
            KernelKind::Avx => return unsafe { avx::deinterleave(src, dests) },
            KernelKind::Portable => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (kernel, streaming);
    deinterleave_portable(src, dests);
}

/// [`deinterleave`] one value at a time.
fn deinterleave_portable(src: &[Lane], dests: &mut [Option<&mut [MaybeUninit<f64>]>]) {
    for (l, dest) in dests.iter_mut().enumerate() {
        if let Some(dest) = dest {
            for (d, v) in dest.iter_mut().zip(src) {
                d.write(v[l]);
            }
        }
    }
}

/// Each lane's column and its step per `step` samples (at most eight), for kernels that load
/// `step` samples of a column at once: lanes without a column read the same eight zeros over
/// and over (step 0).
#[cfg(target_arch = "x86_64")]
pub(super) fn sources(columns: &[&[f64]], step: usize) -> [(*const f64, usize); LANES] {
    static ZEROS: [f64; LANES] = [0.0; LANES];
    debug_assert!(step <= LANES);
    std::array::from_fn(|l| {
        columns
            .get(l)
            .map_or((ZEROS.as_ptr(), 0), |c| (c.as_ptr(), step))
    })
}

/// The AVX (256-bit, four f64) moves: a lane sample is two registers, and four samples of four
/// lanes are a 4×4 block.
#[cfg(target_arch = "x86_64")]
pub(super) mod avx {
    use super::{Lane, MaybeUninit};
    use std::arch::x86_64::{
        __m256d, _mm256_loadu_pd, _mm256_permute2f128_pd, _mm256_storeu_pd, _mm256_unpackhi_pd,
        _mm256_unpacklo_pd,
    };

    /// `out[j][i] = rows[i][j]` for four rows of four: pairs of rows interleaved, then 128-bit
    /// halves exchanged.
    #[inline]
    #[target_feature(enable = "avx")]
    pub(crate) fn transpose(r: [__m256d; 4]) -> [__m256d; 4] {
        // t0 = [r0₀ r1₀ r0₂ r1₂], t1 = [r0₁ r1₁ r0₃ r1₃], t2, t3 likewise from rows 2 and 3.
        let t = [
            _mm256_unpacklo_pd(r[0], r[1]),
            _mm256_unpackhi_pd(r[0], r[1]),
            _mm256_unpacklo_pd(r[2], r[3]),
            _mm256_unpackhi_pd(r[2], r[3]),
        ];
        [
            _mm256_permute2f128_pd::<0x20>(t[0], t[2]),
            _mm256_permute2f128_pd::<0x20>(t[1], t[3]),
            _mm256_permute2f128_pd::<0x31>(t[0], t[2]),
            _mm256_permute2f128_pd::<0x31>(t[1], t[3]),
        ]
    }

    /// [`super::deinterleave`] with AVX: each four samples are two 4×4 blocks (one per half
    /// of the lanes), transposed and stored four values per lane with plain unaligned stores,
    /// whatever `streaming` asks. Measured on AMD EPYC (Zen, AVX2), the whole chain: storing
    /// on 32-byte boundaries (shifting each lane's values across blocks, as the AVX-512 path
    /// does) was 3–7 % slower, and streaming stores on those boundaries 4–5 % slower still.
    #[target_feature(enable = "avx")]
    pub(super) fn deinterleave(src: &[Lane], dests: &mut [Option<&mut [MaybeUninit<f64>]>]) {
        let n = src.len();
        let whole = n - n % 4;
        // SAFETY: each half of a `Lane` is the 32 contiguous bytes an unaligned 256-bit load
        // reads.
        let load = |v: &Lane, h: usize| unsafe { _mm256_loadu_pd(v.as_ptr().add(4 * h)) };
        for k in (0..whole).step_by(4) {
            for h in 0..2 {
                let columns = transpose(std::array::from_fn(|j| load(&src[k + j], h)));
                for (i, v) in columns.into_iter().enumerate() {
                    if let Some(Some(dest)) = dests.get_mut(4 * h + i) {
                        let four = &mut dest[k..k + 4];
                        // SAFETY: `four` is four f64 slots (MaybeUninit<f64> has f64's
                        // layout), the 32 bytes an unaligned 256-bit store writes.
                        unsafe { _mm256_storeu_pd(four.as_mut_ptr().cast(), v) };
                    }
                }
            }
        }
        for (l, dest) in dests.iter_mut().enumerate() {
            if let Some(dest) = dest {
                for i in whole..n {
                    dest[i].write(src[i][l]);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) mod avx512 {
    use super::{Lane, MaybeUninit, LANES};
    use std::arch::x86_64::{
        __m512d, __m512i, _mm512_loadu_pd, _mm512_permutex2var_pd, _mm512_set_epi64,
        _mm512_storeu_pd, _mm512_stream_pd, _mm512_unpackhi_pd, _mm512_unpacklo_pd, _mm_sfence,
    };

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn index(i: [i64; 8]) -> __m512i {
        _mm512_set_epi64(i[7], i[6], i[5], i[4], i[3], i[2], i[1], i[0])
    }

    /// `out[j][i] = rows[i][j]`: pairs of rows interleaved, then 128-bit and 256-bit halves
    /// exchanged.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn transpose(r: [__m512d; 8]) -> [__m512d; 8] {
        let t: [__m512d; 8] = std::array::from_fn(|k| {
            let (a, b) = (r[k & !1], r[k | 1]);
            if k % 2 == 0 {
                _mm512_unpacklo_pd(a, b)
            } else {
                _mm512_unpackhi_pd(a, b)
            }
        });
        // u[0..4] from rows 0–3, u[4..8] from rows 4–7: elements j and j + 4 of four rows.
        let (low_pairs, high_pairs) = (
            index([0, 1, 8, 9, 4, 5, 12, 13]),
            index([2, 3, 10, 11, 6, 7, 14, 15]),
        );
        let u: [__m512d; 8] = std::array::from_fn(|k| {
            let base = 4 * (k / 4);
            let (a, b) = (t[base + (k % 2)], t[base + 2 + (k % 2)]);
            let pick = if (k % 4) < 2 { low_pairs } else { high_pairs };
            _mm512_permutex2var_pd(a, pick, b)
        });
        let (low_halves, high_halves) = (
            index([0, 1, 2, 3, 8, 9, 10, 11]),
            index([4, 5, 6, 7, 12, 13, 14, 15]),
        );
        // Column j: elements j of rows 0–3 sit in u[j % 4], of rows 4–7 in u[4 + j % 4]; the
        // low halves hold elements 0–3, the high halves 4–7.
        std::array::from_fn(|j| {
            let pick = if j < 4 { low_halves } else { high_halves };
            _mm512_permutex2var_pd(u[j % 4], pick, u[4 + j % 4])
        })
    }

    /// Every lane's 64-byte stores land on 64-byte boundaries of its destination: eight values
    /// that straddle two cache lines cost two line writes (alone, writing six 10-minute
    /// channels took 5.6 instead of 8–9 ms; the whole chain ~3 % less). A lane whose
    /// destination starts `head` values before a boundary stores, from consecutive transposed
    /// blocks `a` and `b`, the eight values `a[head..] ++ b[..head]` (one two-source permute);
    /// the `head` values before the first boundary and the last few are written one by one.
    #[target_feature(enable = "avx512f")]
    pub(super) fn deinterleave(
        src: &[Lane],
        dests: &mut [Option<&mut [MaybeUninit<f64>]>],
        streaming: bool,
    ) {
        let n = src.len();
        let blocks = n / 8;
        let heads: [usize; LANES] = std::array::from_fn(|l| {
            dests.get(l).and_then(|d| d.as_ref()).map_or(0, |d| {
                let misaligned = d.as_ptr() as usize % 64 / 8;
                (8 - misaligned) % 8
            })
        });
        let picks: [__m512i; LANES] = std::array::from_fn(|l| {
            let h = heads[l] as i64;
            index(std::array::from_fn(|j| h + j as i64))
        });
        // Chunks of eight that each lane stores whole: chunk m is values head + 8m.., built
        // from blocks m and m + 1.
        let chunks: [usize; LANES] =
            std::array::from_fn(|l| blocks.saturating_sub(1).min(n.saturating_sub(heads[l]) / 8));
        let load = |k: usize| -> [__m512d; 8] {
            // SAFETY: 8k + 8 <= n; each sample is the 64 bytes a 512-bit load reads.
            transpose(std::array::from_fn(|j| unsafe {
                _mm512_loadu_pd(src[8 * k + j].as_ptr())
            }))
        };
        if blocks > 0 {
            let mut previous = load(0);
            for k in 1..blocks {
                let current = load(k);
                for (l, dest) in dests.iter_mut().enumerate() {
                    if let Some(dest) = dest {
                        let m = k - 1;
                        if m < chunks[l] {
                            let v = _mm512_permutex2var_pd(previous[l], picks[l], current[l]);
                            let column = &mut dest[heads[l] + 8 * m..heads[l] + 8 * m + 8];
                            // SAFETY: `column` is eight f64 slots (MaybeUninit<f64> has f64's
                            // layout), the 64 bytes a 512-bit store writes, on a 64-byte boundary
                            // (the head), as a streaming store needs.
                            unsafe {
                                if streaming {
                                    _mm512_stream_pd(column.as_mut_ptr().cast(), v)
                                } else {
                                    _mm512_storeu_pd(column.as_mut_ptr().cast(), v)
                                }
                            };
                        }
                    }
                }
                previous = current;
            }
            if streaming {
                // Streaming stores are weakly ordered: fence them before anyone reads.
                _mm_sfence();
            }
        }
        for (l, dest) in dests.iter_mut().enumerate() {
            if let Some(dest) = dest {
                let stored_end = heads[l] + 8 * chunks[l];
                let head = heads[l].min(n);
                for i in (0..head).chain(stored_end.max(head)..n) {
                    dest[i].write(src[i][l]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn columns(n: usize, count: usize) -> Vec<Vec<f64>> {
        (0..count)
            .map(|c| (0..n).map(|k| (c * 1000 + k) as f64 * 0.37 - 5.0).collect())
            .collect()
    }

    #[test]
    fn interleave_is_the_elementwise_definition() {
        let offset: Lane = std::array::from_fn(|l| l as f64 * 0.25 - 1.0);
        for (n, count) in [(0, 3), (5, 8), (64, 8), (131, 6), (200, 1)] {
            let cols = columns(n, count);
            let views: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
            let mut dst = vec![[9.0; LANES]];
            interleave(&views, &offset, &mut dst);
            assert_eq!(dst.len(), n + 1);
            assert_eq!(dst[0], [9.0; LANES], "appends");
            for (k, sample) in dst[1..].iter().enumerate() {
                for l in 0..LANES {
                    let x = if l < count { cols[l][k] } else { 0.0 };
                    assert_eq!(
                        sample[l].to_bits(),
                        (x - offset[l]).to_bits(),
                        "{n} {k} {l}"
                    );
                }
            }
        }
    }

    #[test]
    fn deinterleave_writes_each_lane_whatever_its_alignment() {
        // Destinations starting at every offset within a cache line, one per lane, so the
        // lanes' heads differ.
        for ((n, streaming), kernel) in [0, 3, 8, 15, 16, 17, 64, 130]
            .into_iter()
            .flat_map(|n| [(n, false), (n, true)])
            .flat_map(|case| Kernel::available().into_iter().map(move |k| (case, k)))
        {
            let src: Vec<Lane> = (0..n)
                .map(|k| std::array::from_fn(|l| (k * 10 + l) as f64))
                .collect();
            let mut outs: Vec<Vec<MaybeUninit<f64>>> = (0..LANES)
                .map(|_| vec![MaybeUninit::new(-1.0); n + 16])
                .collect();
            let mut dests: Vec<Option<&mut [MaybeUninit<f64>]>> = outs
                .iter_mut()
                .enumerate()
                .map(|(l, o)| Some(&mut o[l..l + n]))
                .collect();
            deinterleave(kernel, &src, &mut dests, streaming);
            for (l, out) in outs.iter().enumerate() {
                // SAFETY: every slot was initialised (to −1, or written).
                let got: Vec<f64> = out.iter().map(|v| unsafe { v.assume_init() }).collect();
                for (i, v) in got.iter().enumerate() {
                    let want = if (l..l + n).contains(&i) {
                        src[i - l][l]
                    } else {
                        -1.0
                    };
                    assert_eq!(
                        *v,
                        want,
                        "{}: {n} samples, lane {l}, slot {i}",
                        kernel.name()
                    );
                }
            }
        }
    }

    #[test]
    fn deinterleave_takes_each_lane_back_in_order() {
        for ((n, count), kernel) in [(0, 2), (7, 8), (64, 8), (133, 5)]
            .into_iter()
            .flat_map(|case| Kernel::available().into_iter().map(move |k| (case, k)))
        {
            let src: Vec<Lane> = (0..n)
                .map(|k| std::array::from_fn(|l| (k * 10 + l) as f64))
                .collect();
            let mut outs: Vec<Vec<MaybeUninit<f64>>> = (0..count)
                .map(|_| vec![MaybeUninit::new(-1.0); n])
                .collect();
            // Every other lane has a destination; the others are skipped.
            let mut dests: Vec<Option<&mut [MaybeUninit<f64>]>> = outs
                .iter_mut()
                .enumerate()
                .map(|(l, o)| (l % 2 == 0).then_some(o.as_mut_slice()))
                .collect();
            deinterleave(kernel, &src, &mut dests, false);
            for (l, out) in outs.iter().enumerate() {
                // SAFETY: every slot was initialised (to −1, or written).
                let got: Vec<f64> = out.iter().map(|v| unsafe { v.assume_init() }).collect();
                let expected: Vec<f64> = if l % 2 == 0 {
                    src.iter().map(|v| v[l]).collect()
                } else {
                    vec![-1.0; n]
                };
                assert_eq!(got, expected, "{}: {n} samples, lane {l}", kernel.name());
            }
        }
    }
}
