//! The MCAP reader decodes the chunks of an indexed file in parallel and merges them in file
//! order; these tests hold it to the same trial, bit for bit, on one thread, on several, and
//! through the linear scan of the same messages without an index, and to the same values when
//! one recording is split across files.

use std::collections::BTreeMap;
use std::io::Cursor;

use emgpipe_ingest::mcap_reader::read_mcap_trial;
use emgpipe_ingest::trial::RawTrial;
use emgpipe_io::msgs::{
    encode, EmgBatch, Header, JointState, MessageEncoding, Time, EMG_BATCH, JOINT_STATE,
};
use emgpipe_io::Manifest;

const CHANNELS: [&str; 3] = ["emg_rf", "emg_vm", "emg_bf"];

fn manifest() -> Manifest {
    let mut text = String::from(include_str!("fixtures/manifests/mcap_2khz.toml"));
    for name in CHANNELS {
        text.push_str(&format!("[[channels]]\nname = \"{name}\"\n"));
    }
    Manifest::from_toml(&text, "parallel.toml".as_ref()).unwrap()
}

fn header(ns: u64) -> Header {
    Header {
        stamp: Time::from_nanos(ns),
        frame_id: "exo".into(),
    }
}

/// EMG in 40-sample CDR blocks at 2 kHz and joint states at 1 kHz (the knee alone in every
/// tenth message, a changing layout), from `from_s` for `seconds`, in small zstd chunks.
fn recording(from_s: u64, seconds: u64, index: bool) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(16 * 1024))
            .emit_chunk_indexes(index)
            .create(&mut out)
            .unwrap();
        let emg_schema = w
            .add_schema(EMG_BATCH.name, "ros2msg", EMG_BATCH.ros2msg.as_bytes())
            .unwrap();
        let js_schema = w
            .add_schema(JOINT_STATE.name, "ros2msg", JOINT_STATE.ros2msg.as_bytes())
            .unwrap();
        let emg = w
            .add_channel(emg_schema, "/emg/raw", "cdr", &BTreeMap::new())
            .unwrap();
        let js = w
            .add_channel(js_schema, "/joint_states", "cdr", &BTreeMap::new())
            .unwrap();
        let names: Vec<String> = CHANNELS.map(String::from).to_vec();
        let (first_block, blocks) = (from_s * 50, seconds * 50);
        for b in first_block..first_block + blocks {
            let ns = b * 20_000_000;
            let counts: Vec<i16> = (0..40 * CHANNELS.len() as u64)
                .map(|k| (((b * 40 * 3 + k) * 7919) % 4001) as i16 - 2000)
                .collect();
            let batch = EmgBatch {
                header: header(ns),
                sample_rate_hz: 2000.0,
                channel_names: names.clone(),
                volts_per_count: 0.000152587890625,
                counts,
            };
            let message = |channel_id, sequence, data: Vec<u8>| {
                (
                    mcap::records::MessageHeader {
                        channel_id,
                        sequence,
                        log_time: ns,
                        publish_time: ns,
                    },
                    data,
                )
            };
            let (h, data) = message(emg, b as u32, encode(&batch, MessageEncoding::Cdr).unwrap());
            w.write_to_known_channel(&h, &data).unwrap();
            for s in 0..20 {
                let state_ns = ns + s * 1_000_000;
                let k = b * 20 + s;
                let knee_only = k % 10 == 3;
                let state = JointState {
                    header: header(state_ns),
                    name: if knee_only {
                        vec!["knee".into()]
                    } else {
                        vec!["knee".into(), "exo_motor".into(), "exo_spring".into()]
                    },
                    position: if knee_only {
                        vec![(k as f64 * 1e-3).sin()]
                    } else {
                        vec![(k as f64 * 1e-3).sin(), 0.5, -0.01]
                    },
                    velocity: vec![],
                    effort: vec![],
                };
                let header = mcap::records::MessageHeader {
                    channel_id: js,
                    sequence: k as u32,
                    log_time: state_ns,
                    publish_time: state_ns,
                };
                w.write_to_known_channel(&header, &encode(&state, MessageEncoding::Cdr).unwrap())
                    .unwrap();
            }
        }
        w.finish().unwrap();
    }
    out.into_inner()
}

fn read(bytes: &[u8], threads: usize) -> RawTrial {
    let m = manifest();
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| read_mcap_trial(bytes, &m, &m.trials[0]).unwrap())
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn parallel_sequential_and_linear_decodes_give_the_same_trial() {
    let indexed = recording(0, 20, true);
    let unindexed = recording(0, 20, false);
    let one = read(&indexed, 1);
    assert!(
        one.findings.warnings.is_empty(),
        "{:?}",
        one.findings.warnings
    );
    assert_eq!(one.emg.clock.len(), 40_000);
    assert_eq!(one.encoder.clock.len(), 20_000);
    // Each knee-only message leaves the motor column empty there.
    assert_eq!(
        one.encoder
            .motor_position_rad
            .iter()
            .filter(|v| v.is_none())
            .count(),
        2_000
    );
    for other in [read(&indexed, 4), read(&indexed, 3), read(&unindexed, 2)] {
        assert_eq!(other, one);
        for (a, b) in other.emg.values_v.iter().zip(&one.emg.values_v) {
            assert_eq!(bits(a), bits(b));
        }
        assert_eq!(bits(&other.emg.clock.time_s), bits(&one.emg.clock.time_s));
    }
}

/// Seconds per piece of [`a_recording_split_into_six_files_reads_as_the_whole`]: 10 by default;
/// `EMGPIPE_SCALE_PIECE_S=600` runs it at full size, six ten-minute files against one hour
/// (`cargo test --release -p emgpipe-ingest --test parallel_decode`; about a minute).
fn piece_seconds() -> u64 {
    std::env::var("EMGPIPE_SCALE_PIECE_S")
        .ok()
        .map(|v| v.parse().expect("EMGPIPE_SCALE_PIECE_S: whole seconds"))
        .unwrap_or(10)
}

#[test]
fn a_recording_split_into_six_files_reads_as_the_whole() {
    let piece_s = piece_seconds();
    let samples = (piece_s * 2000) as usize;
    let whole = read(&recording(0, 6 * piece_s, true), 2);
    let mut emg: Vec<Vec<f64>> = vec![Vec::new(); CHANNELS.len()];
    let mut knee = Vec::new();
    for part in 0..6 {
        let piece = read(&recording(part * piece_s, piece_s, true), 2);
        assert_eq!(piece.emg.clock.len(), samples);
        for (all, values) in emg.iter_mut().zip(&piece.emg.values_v) {
            all.extend_from_slice(values);
        }
        knee.extend_from_slice(&piece.encoder.knee_angle_rad);
        // Each file's clock starts at its own first sample.
        assert_eq!(piece.emg.clock.time_s[0], 0.0);
        assert_eq!(
            piece.emg.clock.sample_index[samples - 1],
            samples as i64 - 1
        );
    }
    for (a, b) in whole.emg.values_v.iter().zip(&emg) {
        assert_eq!(bits(a), bits(b));
    }
    assert_eq!(whole.encoder.knee_angle_rad, knee);
    assert_eq!(
        whole.emg.clock.sample_index.last(),
        Some(&(6 * samples as i64 - 1))
    );
}
