//! Ingest throughput on a large generated MCAP: 6 EMG channels at 2 kHz for an hour (43.2 M
//! samples, in 40-sample ROS 2 CDR blocks) and joint states at 1 kHz, zstd chunks.
//!
//! Measured in one run, on the same file:
//! - `raw scan`: the `mcap` crate's linear `MessageStream` over every message, touching each
//!   payload's length and nothing else, on one thread (the floor of a sequential reader:
//!   decompression and record parsing);
//! - `chunk check`: the safety check of every chunk alone (in parallel);
//! - `decode`: [`read_mcap_trial`] (chunks checked and decoded in parallel, validation, the
//!   typed trial);
//! - `ingest`: [`ingest_dataset`] on a one-trial manifest (the above plus the Parquet tables,
//!   zstd, atomic rename);
//! - the two layouts of `raw_emg` (long v1, wide v2) built, written and read back;
//! - `python`: the official Python `mcap` + `mcap-ros2-support` reader decoding every message
//!   (`benches/ingest_python.py`), when python3 has those packages.
//!
//! ```sh
//! cargo bench -p emgpipe-ingest --bench ingest_throughput          # one hour
//! EMGPIPE_BENCH_SECONDS=600 cargo bench -p emgpipe-ingest --bench ingest_throughput
//! # the same messages as JSON (foxglove-style `json` channels with `jsonschema` schemas)
//! EMGPIPE_BENCH_ENCODING=json EMGPIPE_BENCH_SECONDS=600 cargo bench -p emgpipe-ingest --bench ingest_throughput
//! ```

use std::io::BufWriter;
use std::path::Path;
use std::time::Instant;

use emgpipe_ingest::ingest_dataset;
use emgpipe_ingest::mcap_reader::read_mcap_trial;
use emgpipe_io::msgs::{
    encode, EmgBatch, Header, JointState, MessageEncoding, Time, EMG_BATCH, JOINT_STATE,
};
use emgpipe_io::Manifest;

const EMG_RATE: u64 = 2000;
const ENCODER_RATE: u64 = 1000;
const BLOCK: u64 = 40;
const CHANNELS: [&str; 6] = ["emg_rf", "emg_vm", "emg_vl", "emg_bf", "emg_sm", "emg_st"];

fn manifest() -> Manifest {
    let mut text = String::from(include_str!("../tests/fixtures/manifests/mcap_2khz.toml"));
    for (name, muscle) in CHANNELS.iter().zip([
        "rectus_femoris",
        "vastus_medialis",
        "vastus_lateralis",
        "biceps_femoris",
        "semimembranosus",
        "semitendinosus",
    ]) {
        text.push_str(&format!(
            "[[channels]]\nname = \"{name}\"\nmuscle = \"{muscle}\"\n"
        ));
    }
    Manifest::from_toml(&text, "bench.toml".as_ref()).unwrap()
}

fn header(ns: u64) -> Header {
    Header {
        stamp: Time::from_nanos(ns),
        frame_id: String::new(),
    }
}

/// Writes the file and returns (EMG samples over all channels, joint-state messages).
fn generate(path: &Path, seconds: u64, enc: MessageEncoding) -> (u64, u64) {
    let file = BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("ros2")
        .create(file)
        .unwrap();
    let emg = EMG_BATCH.add_channel(&mut w, enc, "/emg/raw").unwrap();
    let js = JOINT_STATE
        .add_channel(&mut w, enc, "/joint_states")
        .unwrap();
    let mut seed = 0x2015u64;
    let mut noise = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) as i64 % 2000 - 1000) as i16
    };
    let (blocks, states) = (seconds * EMG_RATE / BLOCK, seconds * ENCODER_RATE);
    let (mut b, mut s, mut seq) = (0u64, 0u64, 0u32);
    let names: Vec<String> = CHANNELS.map(String::from).to_vec();
    while b < blocks || s < states {
        let block_ns = b * BLOCK * 1_000_000_000 / EMG_RATE;
        let state_ns = s * 1_000_000_000 / ENCODER_RATE;
        let (channel_id, ns, payload) = if b < blocks && (s >= states || block_ns <= state_ns) {
            b += 1;
            let batch = EmgBatch {
                header: header(block_ns),
                sample_rate_hz: EMG_RATE as f64,
                channel_names: names.clone(),
                volts_per_count: 0.000152587890625,
                counts: (0..BLOCK as usize * CHANNELS.len())
                    .map(|_| noise())
                    .collect(),
            };
            (emg, block_ns, encode(&batch, enc).unwrap())
        } else {
            s += 1;
            let t = state_ns as f64 * 1e-9;
            let knee = 0.6 * (t * 1.3).sin();
            let state = JointState {
                header: header(state_ns),
                name: vec!["knee".into(), "exo_motor".into(), "exo_spring".into()],
                position: vec![knee, 100.0 * (knee - 0.01), 0.01],
                velocity: vec![],
                effort: vec![],
            };
            (js, state_ns, encode(&state, enc).unwrap())
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: seq,
                log_time: ns,
                publish_time: ns,
            },
            &payload,
        )
        .unwrap();
        seq += 1;
    }
    w.finish().unwrap();
    (blocks * BLOCK * CHANNELS.len() as u64, states)
}

/// JSON messages on one thread: emgpipe's decode (its serde visitors, straight into flat
/// buffers) against the same file read message by message into the serde-derived structs of
/// `emgpipe_io::msgs` (a struct, its vectors and a `String` per name for every message), their
/// values then copied into flat buffers as before. Both include decompression and record
/// parsing; the peer skips validation, so the ratio understates the decoder's gain.
fn json_against_derived(bytes: &[u8], m: &Manifest, trial: &emgpipe_ingest::trial::RawTrial) {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let t = Instant::now();
    let ours = one.install(|| read_mcap_trial(bytes, m, &m.trials[0]).unwrap());
    let visitors = t.elapsed().as_secs_f64();
    assert_eq!(ours.emg.clock.len(), trial.emg.clock.len());
    let t = Instant::now();
    let (mut volts, mut knee, mut names) = (Vec::new(), Vec::new(), 0usize);
    for message in mcap::MessageStream::new(bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.topic == "/emg/raw" {
            let b: EmgBatch =
                emgpipe_io::msgs::decode(&message.data, MessageEncoding::Json).unwrap();
            volts.extend(b.counts.iter().map(|c| *c as f64 * b.volts_per_count));
            names += b.channel_names.len();
        } else {
            let s: JointState =
                emgpipe_io::msgs::decode(&message.data, MessageEncoding::Json).unwrap();
            knee.extend_from_slice(&s.position);
            names += s.name.len();
        }
    }
    let derived = t.elapsed().as_secs_f64();
    assert_eq!(volts.len(), ours.emg.clock.len() * CHANNELS.len());
    assert!(names > 0 && !knee.is_empty());
    println!(
        "json, 1 thread: emgpipe decode {visitors:.2} s, serde-derived structs {derived:.2} s: ratio {:.2}",
        derived / visitors
    );
}

/// The two layouts of `raw_emg` for the same trial: the long v1 (one row per channel and
/// sample, channel and muscle strings on every row, built here) and the wide v2 that ingest
/// writes (one row per sample, one column per channel): build, write (zstd, the same writer),
/// file size, and read back.
fn compare_layouts(trial: &emgpipe_ingest::trial::RawTrial, dir: &Path) -> String {
    use arrow_array::{ArrayRef, Float64Array, Int64Array, StringArray};
    use std::sync::Arc;
    let provenance = emgpipe_io::Provenance::new("bench", serde_json::json!({}));
    let measure = |name: &str, build: &dyn Fn() -> arrow_array::RecordBatch| {
        let t = Instant::now();
        let batch = build();
        let built = t.elapsed().as_secs_f64();
        let path = dir.join(format!("{name}.parquet"));
        let t = Instant::now();
        emgpipe_io::write_parquet(&path, &[batch], &provenance).unwrap();
        let written = t.elapsed().as_secs_f64();
        let size = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
        let t = Instant::now();
        let rows: usize = emgpipe_io::read_parquet(&path)
            .unwrap()
            .iter()
            .map(|b| b.num_rows())
            .sum();
        let read = t.elapsed().as_secs_f64();
        format!("{name:<5} {rows:>10} rows: build {built:6.2} s, write {written:6.2} s, {size:7.1} MB, read back {read:5.2} s")
    };
    // v1, long: one row per channel and sample, the channel and muscle strings on every row.
    let long = measure("long", &|| {
        let e = &trial.emg;
        let (n, c) = (e.clock.len(), e.channels.len());
        let repeat =
            |s: &str| Arc::new(StringArray::from_iter_values(std::iter::repeat_n(s, n * c)));
        let per_channel = |names: &[String]| {
            Arc::new(StringArray::from_iter_values(
                names
                    .iter()
                    .flat_map(|s| std::iter::repeat_n(s.as_str(), n)),
            ))
        };
        let muscles: Vec<String> = e
            .muscles
            .iter()
            .map(|m| m.clone().unwrap_or_default())
            .collect();
        let columns: Vec<(String, ArrayRef)> = vec![
            ("subject_id".into(), repeat(&trial.subject_id)),
            ("trial_id".into(), repeat(&trial.trial_id)),
            ("channel".into(), per_channel(&e.channels)),
            ("muscle".into(), per_channel(&muscles)),
            (
                "sample_index".into(),
                Arc::new(Int64Array::from_iter_values(
                    (0..c).flat_map(|_| e.clock.sample_index.iter().copied()),
                )),
            ),
            (
                "time_s".into(),
                Arc::new(Float64Array::from_iter_values(
                    (0..c).flat_map(|_| e.clock.time_s.iter().copied()),
                )),
            ),
            (
                "value_v".into(),
                Arc::new(Float64Array::from_iter_values(
                    e.values_v.iter().flatten().copied(),
                )),
            ),
        ];
        arrow_array::RecordBatch::try_from_iter(columns).unwrap()
    });
    // v2, wide: what ingest writes.
    let wide = measure("wide", &|| trial.emg_table().unwrap());
    format!("raw_emg layout, same trial, same writer:\n  {long}\n  {wide}")
}

fn main() {
    println!("{}", emgpipe_io::machine::describe());
    let seconds: u64 = emgpipe_io::machine::bench_setting("EMGPIPE_BENCH_SECONDS", 3600);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("T01.mcap");
    let encoding = match std::env::var("EMGPIPE_BENCH_ENCODING").as_deref() {
        Ok("json") => MessageEncoding::Json,
        Ok("cdr") | Err(_) => MessageEncoding::Cdr,
        Ok(other) => panic!("EMGPIPE_BENCH_ENCODING={other}: cdr or json"),
    };
    let started = Instant::now();
    let (emg_samples, states) = generate(&path, seconds, encoding);
    let mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
    println!(
        "generated {seconds} s: {emg_samples} EMG samples (6 ch × 2 kHz), {states} joint states (1 kHz), {} messages, {mb:.1} MB zstd MCAP in {:.1} s",
        encoding.message_encoding(),
        started.elapsed().as_secs_f64()
    );
    println!(
        "machine: {} threads available (rayon); file in the page cache after generation",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let samples = (emg_samples + states) as f64;
    let report = |what: &str, seconds: f64| {
        println!(
            "{what:<10} {seconds:8.2} s  {:8.1} MB/s  {:6.1} M samples/s",
            mb / seconds,
            samples / seconds / 1e6
        );
        seconds
    };

    let bytes = std::fs::read(&path).unwrap();
    let t = Instant::now();
    let mut payload = 0usize;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        payload += m.unwrap().data.len();
    }
    let raw = report("raw scan", t.elapsed().as_secs_f64());
    assert!(payload > 0);

    let t = Instant::now();
    let chunks = emgpipe_ingest::mcap_reader::verify_chunks(&bytes).unwrap();
    report("chunk check", t.elapsed().as_secs_f64());
    println!("({chunks} chunks checked alone: decompressed, CRC-32, records walked; the decode below does this in the same parallel pass)");

    let m = manifest();
    let t = Instant::now();
    let trial = read_mcap_trial(&bytes, &m, &m.trials[0]).unwrap();
    let decode = report("decode", t.elapsed().as_secs_f64());
    assert_eq!((trial.emg.clock.len() * CHANNELS.len()) as u64, emg_samples);
    if encoding == MessageEncoding::Json {
        json_against_derived(&bytes, &m, &trial);
    }
    drop(bytes);
    let layouts = compare_layouts(&trial, dir.path());
    drop(trial);

    let out = emgpipe_io::OutputLayout::new(dir.path().join("out"));
    let t = Instant::now();
    let summary = ingest_dataset(&m, dir.path(), &out, &|_| {}).unwrap();
    let ingest = report("ingest", t.elapsed().as_secs_f64());
    assert_eq!(summary.accepted, 1);
    println!(
        "decode / raw scan = {:.2} (cost of decoding and validating over reading the records)",
        decode / raw
    );
    println!(
        "ingest / decode = {:.2} (cost of the Parquet tables)",
        ingest / decode
    );
    println!("{layouts}");

    if std::env::var_os("EMGPIPE_BENCH_NO_PYTHON").is_some() {
        println!("python peer skipped (EMGPIPE_BENCH_NO_PYTHON)");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/ingest_python.py");
    match emgpipe_io::machine::python_peer(&script, &[&path]) {
        Ok(text) => {
            print!("{text}");
            if let Some(seconds) = text
                .lines()
                .find_map(|l| l.strip_prefix("python_decode_seconds "))
                .and_then(|s| s.trim().parse::<f64>().ok())
            {
                report("python", seconds);
                println!(
                    "ratio: emgpipe decode is {:.1}× faster than the official Python mcap-ros2 reader on the same file",
                    seconds / decode
                );
            }
        }
        Err(why) => println!("python peer {why}"),
    }
}
