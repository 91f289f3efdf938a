//! Conditioning throughput against scipy on the same data, in one run: the EMG chain (mean
//! removal, 20–450 Hz 4th-order band-pass, rectification, 6 Hz 4th-order envelope, all
//! zero-phase) over 6 channels × 2 kHz × 10 min of synthetic EMG (7.2 M samples).
//!
//! emgpipe runs it one channel at a time on one thread (the scalar path), then through the
//! lane-parallel path (`EmgChain::envelopes`: eight lanes per instruction, the six 10-minute
//! channels cut into 24 overlapping windows that fill them, `filter::packing`) on one thread,
//! and two such trials on one thread and on all threads (trials in parallel, rayon, as the
//! pipeline runs them); scipy (`benches/condition_scipy.py`, one core) runs the same chain.
//! Every run of either side allocates its outputs afresh. The peer then runs in rounds
//! (`EMGPIPE_BENCH_ROUNDS`, default 5), each after a fresh timing of the lane path, and the
//! last line gives the per-core ratio's median and range over the rounds. The lane and scalar
//! outputs must agree to 1e-12 of the envelope's peak (they differ by rounding only: the lane
//! path runs long segments in windows and cache-sized blocks, `filter::stream`, and takes its
//! offset from the first block, `EmgChain::envelopes`) and scipy's to 1e-9 before the ratios
//! are printed.
//!
//! ```sh
//! cargo bench -p emgpipe-condition --bench condition_vs_scipy
//! ```

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

#[path = "support/chain.rs"]
mod chain;
use chain::{synthetic_emg, RATE};

const CHANNELS: usize = 6;

/// max |a − b| over all channels, relative to the largest |b|.
fn max_difference(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    worst / scale
}

fn main() {
    let seconds: usize = emgpipe_io::machine::bench_setting("EMGPIPE_BENCH_SECONDS", 600);
    let samples = seconds * RATE as usize;
    let x = synthetic_emg(CHANNELS, samples);
    let chain = chain::chain();
    let total = (CHANNELS * samples) as f64;
    println!("{}", emgpipe_io::machine::describe());
    println!(
        "{CHANNELS} channels × {samples} samples ({seconds} s at {RATE} Hz) = {:.1} M samples",
        total / 1e6
    );

    let views: Vec<&[f64]> = x.iter().map(|c| c.as_slice()).collect();
    // Best of at least three runs and one second (the first run also faults in the output
    // pages); the scipy peer times itself the same way.
    let best = |f: &dyn Fn() -> Vec<Vec<f64>>| -> (f64, Vec<Vec<f64>>) {
        let mut best = f64::INFINITY;
        let mut out = Vec::new();
        let (mut runs, started) = (0, Instant::now());
        while runs < 3 || started.elapsed().as_secs_f64() < 1.0 {
            let t = Instant::now();
            out = f();
            best = best.min(t.elapsed().as_secs_f64());
            runs += 1;
        }
        (best, out)
    };
    let pool = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (scalar, scalar_out) = best(&|| views.iter().map(|c| chain.envelope(c).unwrap()).collect());
    let single = pool(1);
    let lanes = || -> Vec<Vec<f64>> {
        single.install(|| {
            chain
                .envelopes(&views)
                .into_iter()
                .map(|r| r.unwrap())
                .collect()
        })
    };
    let (one, envelopes) = best(&lanes);
    // Segments longer than a block run blocked (filter::stream): equal to the scalar path to
    // rounding (the 6 Hz filter's rounding noise, ~1e-13 of the peak), not bit for bit.
    let lane_vs_scalar = max_difference(&envelopes, &scalar_out);
    assert!(
        lane_vs_scalar <= 1e-12,
        "lane-parallel and scalar envelopes differ by {lane_vs_scalar:e} of the peak"
    );
    // Cores: the pipeline runs trials in parallel (a trial's channels already share one core's
    // lanes), so scaling is measured on two trials of these six channels.
    let trials = |threads: usize| {
        let p = pool(threads);
        best(&|| {
            p.install(|| {
                [&views, &views]
                    .par_iter()
                    .flat_map_iter(|trial| {
                        chain
                            .envelopes(trial)
                            .into_iter()
                            .map(|r| r.unwrap())
                            .collect::<Vec<_>>()
                    })
                    .collect()
            })
        })
    };
    let (two_trials_one, _) = trials(1);
    let (two_trials_all, all_out) = trials(threads);
    assert!(
        all_out[..CHANNELS] == envelopes[..],
        "parallel envelopes differ from one thread's"
    );
    let all = two_trials_all / 2.0;
    println!("lanes vs scalar: max difference {lane_vs_scalar:.2e} of the envelope's peak");
    println!(
        "emgpipe, scalar, 1 thread: {scalar:7.3} s  {:6.1} M samples/s",
        total / scalar / 1e6
    );
    println!(
        "emgpipe, lanes ({}), 1 thread: {one:7.3} s  {:6.1} M samples/s  ({:.2}× the scalar path)",
        chain::kernel().name(),
        total / one / 1e6,
        scalar / one
    );
    println!(
        "emgpipe, lanes, 2 trials on {threads} threads: {two_trials_all:7.3} s  {:6.1} M samples/s  (scaling {:.2}× over 1 thread)",
        2.0 * total / two_trials_all / 1e6,
        two_trials_one / two_trials_all
    );

    // The peer runs in rounds that alternate with the lane path's timing: a shared VM's slow
    // minutes then hit both sides of a round, and the rounds' spread shows in one run.
    let rounds: usize = emgpipe_io::machine::bench_setting("EMGPIPE_BENCH_ROUNDS", 5usize).max(1);
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("emg.f64");
    let output = dir.path().join("env.f64");
    let bytes: Vec<u8> = x.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&input, bytes).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/condition_scipy.py");
    let mut ratios = Vec::new();
    let mut lanes_seconds = one;
    for round in 1..=rounds {
        if round > 1 {
            lanes_seconds = best(&lanes).0;
        }
        let args = [
            input.clone().into_os_string(),
            CHANNELS.to_string().into(),
            samples.to_string().into(),
            RATE.to_string().into(),
            output.clone().into_os_string(),
        ];
        let text = match emgpipe_io::machine::python_peer(&script, &args) {
            Ok(text) => text,
            Err(why) => {
                println!("scipy peer {why}");
                return;
            }
        };
        let scipy: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("scipy_seconds "))
            .and_then(|s| s.trim().parse().ok())
            .expect("scipy_seconds");
        if round == 1 {
            if let Some(versions) = text.lines().find(|l| l.starts_with("scipy ")) {
                println!("{versions}");
            }
            let theirs: Vec<f64> = std::fs::read(&output)
                .unwrap()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect();
            let scale = theirs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = envelopes
                .iter()
                .flatten()
                .zip(&theirs)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f64, f64::max);
            println!(
                "agreement: max |emgpipe − scipy| = {:.2e} of the envelope's peak",
                worst / scale
            );
            assert!(worst <= 1e-9 * scale, "outputs differ: {worst}");
            println!(
                "scipy, 1 core     : {scipy:7.3} s  {:6.1} M samples/s",
                total / scipy / 1e6
            );
            println!(
                "ratio: {:.1}× scipy per core (lanes, 1 thread; scalar {:.1}×), {:.1}× with {threads} threads",
                scipy / one,
                scipy / scalar,
                scipy / all
            );
        }
        ratios.push(scipy / lanes_seconds);
        println!(
            "round {round}/{rounds}: lanes {:6.1} M samples/s, scipy {:5.1} M samples/s: {:.1}× per core",
            total / lanes_seconds / 1e6,
            total / scipy / 1e6,
            scipy / lanes_seconds
        );
    }
    ratios.sort_by(f64::total_cmp);
    println!(
        "per core over {rounds} alternated rounds: median {:.1}×, {:.1}–{:.1}×",
        ratios[(ratios.len() - 1) / 2].midpoint(ratios[ratios.len() / 2]),
        ratios[0],
        ratios[ratios.len() - 1]
    );
}
