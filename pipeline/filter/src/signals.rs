//! Deterministic test signals and the comparison the tests of the filter paths use, public so
//! that a crate built on these filters (the conditioning stage's chain) tests against the same
//! signals by the same measure.

/// max |got − want| over paired values, relative to the largest |want|: how the tests compare a
/// filter path with its reference.
pub fn worst_relative_difference<'a>(
    got: impl IntoIterator<Item = &'a f64>,
    want: impl IntoIterator<Item = &'a f64> + Clone,
) -> f64 {
    let peak = want.clone().into_iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = got
        .into_iter()
        .zip(want)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    worst / peak
}

/// Uniform noise in [−0.5, 0.5) times `amplitude(k)`, from a fixed 64-bit LCG: test signals
/// that are the same on every machine.
pub fn test_noise(seed: u64, n: usize, amplitude: impl Fn(usize) -> f64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|k| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            amplitude(k) * ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
        })
        .collect()
}
