//! serde_json (with `float_roundtrip`, as emgpipe uses it) against sonic-rs and simd-json on
//! the JSON messages of ten minutes of exoskeleton logging (ROS JointState at 1 kHz with three
//! joints, EmgBatch of 6 channels × 40 samples at 50 Hz), each parsed into borrowed structs;
//! checks that every position parses back to the very double that was written.
//!
//! Its own crate, outside the workspace, so that the candidate parsers never enter emgpipe's
//! build: `cargo run --release --manifest-path pipeline/ingest/benches/json_parsers/Cargo.toml`
//! (`SECONDS_OF_LOG=3600` for an hour). Results: docs/benchmarks.md, "JSON messages".
use serde::Deserialize;
use std::time::Instant;

#[derive(Deserialize)]
struct Stamp {
    sec: i64,
    nanosec: u32,
}
#[derive(Deserialize)]
struct Header<'a> {
    stamp: Stamp,
    #[serde(borrow)]
    frame_id: &'a str,
}
#[derive(Deserialize)]
struct JointState<'a> {
    #[serde(borrow)]
    header: Header<'a>,
    #[serde(borrow)]
    name: Vec<&'a str>,
    position: Vec<f64>,
    velocity: Vec<f64>,
    effort: Vec<f64>,
}
#[derive(Deserialize)]
struct EmgBatch<'a> {
    #[serde(borrow)]
    #[allow(dead_code)]
    header: Header<'a>,
    sample_rate_hz: f64,
    #[serde(borrow)]
    channel_names: Vec<&'a str>,
    volts_per_count: f64,
    counts: Vec<i16>,
}

fn messages(seconds: u64) -> (Vec<Vec<u8>>, Vec<Vec<u8>>, Vec<f64>) {
    let mut js = Vec::new();
    let mut emg = Vec::new();
    let mut truth = Vec::new();
    for k in 0..seconds * 1000 {
        let q = (k as f64 * 1e-3).sin() * 1.2345678901234567;
        truth.push(q);
        let v = serde_json::json!({"header":{"stamp":{"sec":k/1000,"nanosec":(k%1000)*1_000_000},"frame_id":"exo"},
            "name":["knee","exo_motor","exo_spring"],"position":[q, q*0.5, -q*1e-3],"velocity":[],"effort":[]});
        js.push(serde_json::to_vec(&v).unwrap());
    }
    for b in 0..seconds * 50 {
        let counts: Vec<i64> = (0..240)
            .map(|k| (((b * 240 + k) * 7919) % 4001) as i64 - 2000)
            .collect();
        let v = serde_json::json!({"header":{"stamp":{"sec":b/50,"nanosec":(b%50)*20_000_000},"frame_id":"exo"},
            "sample_rate_hz":2000.0,"channel_names":["emg_rf","emg_vm","emg_vl","emg_bf","emg_st","emg_gm"],
            "volts_per_count":0.000152587890625,"counts":counts});
        emg.push(serde_json::to_vec(&v).unwrap());
    }
    (js, emg, truth)
}

/// The first position when all three are the very doubles written, else NaN.
fn check(position: &[f64], q: f64) -> f64 {
    let want = [q, q * 0.5, -q * 1e-3];
    if position.len() == 3
        && position
            .iter()
            .zip(want)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    {
        position[0]
    } else {
        f64::NAN
    }
}

fn main() {
    let seconds: u64 = std::env::var("SECONDS_OF_LOG")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    let (js, emg, truth) = messages(seconds);
    let bytes: usize = js.iter().chain(&emg).map(|m| m.len()).sum();
    println!(
        "{} joint-state + {} EMG messages, {:.1} MB of JSON",
        js.len(),
        emg.len(),
        bytes as f64 / 1e6
    );
    let cpu = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpu
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .map_or("?", |l| l.trim_start_matches([' ', '\t', ':']));
    let flags = cpu
        .lines()
        .find_map(|l| l.strip_prefix("flags"))
        .unwrap_or("");
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    println!(
        "cpu: {model} (avx2: {}, avx512f: {}) · kernel {}",
        flags.contains(" avx2"),
        flags.contains(" avx512f"),
        kernel.trim()
    );
    for round in 0..5 {
        let mut row = Vec::new();
        for parser in ["serde_json", "sonic-rs", "simd-json"] {
            let t = Instant::now();
            let mut sum = 0.0f64;
            let mut exact = true;
            let mut scratch = Vec::new();
            for (m, q) in js.iter().zip(&truth) {
                let p: f64 = match parser {
                    "serde_json" => {
                        let s: JointState = serde_json::from_slice(m).unwrap();
                        assert_eq!(s.name.len(), 3);
                        check(&s.position, *q)
                            + 0.0
                                * (s.header.stamp.sec as f64
                                    + s.header.stamp.nanosec as f64
                                    + s.velocity.len() as f64
                                    + s.effort.len() as f64
                                    + s.header.frame_id.len() as f64)
                    }
                    "sonic-rs" => {
                        let s: JointState = sonic_rs::from_slice(m).unwrap();
                        assert_eq!(s.name.len(), 3);
                        check(&s.position, *q)
                    }
                    _ => {
                        scratch.clear();
                        scratch.extend_from_slice(m);
                        let s: JointState = simd_json::serde::from_slice(&mut scratch).unwrap();
                        check(&s.position, *q)
                    }
                };
                exact &= !p.is_nan();
                if p.is_finite() {
                    sum += p;
                }
            }
            for m in &emg {
                let c: i64 = match parser {
                    "serde_json" => {
                        let s: EmgBatch = serde_json::from_slice(m).unwrap();
                        s.counts.iter().map(|&c| c as i64).sum::<i64>()
                            + (s.sample_rate_hz + s.volts_per_count) as i64
                            + s.channel_names.len() as i64
                    }
                    "sonic-rs" => {
                        let s: EmgBatch = sonic_rs::from_slice(m).unwrap();
                        s.counts.iter().map(|&c| c as i64).sum::<i64>()
                            + (s.sample_rate_hz + s.volts_per_count) as i64
                            + s.channel_names.len() as i64
                    }
                    _ => {
                        scratch.clear();
                        scratch.extend_from_slice(m);
                        let s: EmgBatch = simd_json::serde::from_slice(&mut scratch).unwrap();
                        s.counts.iter().map(|&c| c as i64).sum::<i64>()
                            + (s.sample_rate_hz + s.volts_per_count) as i64
                            + s.channel_names.len() as i64
                    }
                };
                sum += c as f64;
            }
            let secs = t.elapsed().as_secs_f64();
            row.push((parser, secs, exact, sum));
        }
        let base = row[0].1;
        println!("round {round}: {}", row.iter().map(|(p, s, e, sum)| format!("{p} {:.3} s ({:.0} MB/s, ×{:.2} vs serde_json, floats exact: {e}, checksum {sum:.6e})", s, bytes as f64 / 1e6 / s, base / s)).collect::<Vec<_>>().join(" | "));
    }
}
