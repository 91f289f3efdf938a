//! A profiling target for the lane path, not a benchmark (no peer; the comparison against scipy
//! is `benches/condition_vs_scipy.rs`): runs `EmgChain::envelopes` on synthetic EMG `REPS`
//! times and prints the best time, for `perf record` and for A/B runs of two builds.
//!
//! ```sh
//! cargo build --release -p emgpipe-condition --example profile_envelopes
//! CH=6 N=1200000 REPS=30 perf record target/release/examples/profile_envelopes
//! ```
//!
//! The build-to-build noise of a shared VM is ±10 %: alternate two prebuilt binaries several
//! times and compare minima and medians.

#[path = "../benches/support/chain.rs"]
mod chain;

fn setting(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let (channels, n, reps) = (
        setting("CH", 6),
        setting("N", 1_200_000),
        setting("REPS", 30),
    );
    let signals = chain::synthetic_emg(channels, n);
    let chain = chain::chain();
    let views: Vec<&[f64]> = signals.iter().map(|c| c.as_slice()).collect();
    let mut best = f64::INFINITY;
    let mut checksum = 0.0;
    // The previous repetition's envelopes stay alive while the next is computed, as in the
    // benchmark, so every repetition faults in fresh output pages.
    let mut kept: Vec<Vec<f64>> = Vec::new();
    for _ in 0..reps {
        let started = std::time::Instant::now();
        let envelopes: Vec<Vec<f64>> = chain
            .envelopes(&views)
            .into_iter()
            .map(|r| r.expect("long enough"))
            .collect();
        best = best.min(started.elapsed().as_secs_f64());
        checksum += envelopes[0][n / 2];
        kept = envelopes;
    }
    drop(kept);
    println!(
        "best {best:.4} s  {:.1} M samples/s  ({channels} channels × {n} samples, checksum {checksum:e})",
        (channels * n) as f64 / best / 1e6
    );
}
