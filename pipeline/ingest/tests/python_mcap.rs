//! MCAP files written by an independent writer (the official Python `mcap` and
//! `mcap-ros2-support` packages; `tests/fixtures/mcap/make_fixtures.py` made them) ingest to
//! exactly the values of the same signals written by the project's own encoders.

use std::collections::BTreeMap;
use std::io::Cursor;

use emgpipe_ingest::mcap_reader::read_mcap_trial;
use emgpipe_ingest::RawTrial;
use emgpipe_io::manifest::Manifest;
use emgpipe_io::msgs::{
    encode, EmgBatch, Float32MultiArray, Float64MultiArray, Header, JointState, MessageEncoding,
    MultiArrayDimension, MultiArrayLayout, Time, EMG_BATCH, FLOAT64_MULTI_ARRAY, JOINT_STATE,
};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/mcap");

// The signals of make_fixtures.py.
const T0_NS: u64 = 1_700_000_000 * 1_000_000_000;
const LATENCY_NS: u64 = 2_000_000;
const BLOCK: usize = 25;
const BLOCKS: usize = 40;
const DROPPED: usize = 17;
const VOLTS_PER_COUNT: f64 = 0.0001;
const CHANNELS: [&str; 2] = ["emg_rf", "emg_bf"];
const FREQS: [f64; 2] = [7.0, 12.0];

fn manifest(time_source: &str) -> Manifest {
    manifest_with(time_source, "")
}

fn manifest_with(time_source: &str, knee_convention: &str) -> Manifest {
    let text = format!(
        r#"
manifest_version = 1
[dataset]
name = "python"
format = "mcap"
[sensors]
emg_rate_hz = 1000.0
encoder_rate_hz = 100.0
[mcap]
emg_topic = "/emg/raw"
joint_state_topic = "/joint_states"
time_source = "{time_source}"
knee_joint = "knee"
motor_joint = "exo_motor"
spring_joint = "exo_spring"
{knee_convention}
[[channels]]
name = "emg_rf"
muscle = "rectus_femoris"
[[channels]]
name = "emg_bf"
muscle = "biceps_femoris"
[[subjects]]
id = "S"
[[trials]]
subject = "S"
id = "T"
task = "flexion"
role = "calibration"
path = "T.mcap"
"#
    );
    Manifest::from_toml(&text, "python.toml".as_ref()).unwrap()
}

fn stamp(ns: u64) -> Header {
    Header {
        stamp: Time::from_nanos(ns),
        frame_id: String::new(),
    }
}

fn blocks() -> Vec<(u64, Vec<i16>)> {
    (0..BLOCKS)
        .filter(|b| *b != DROPPED)
        .map(|b| {
            let counts = (0..BLOCK)
                .flat_map(|j| {
                    let k = (b * BLOCK + j) as f64;
                    FREQS.map(|f| {
                        (3000.0 * (2.0 * std::f64::consts::PI * f * k / 1000.0).sin()).round()
                            as i16
                    })
                })
                .collect();
            (T0_NS + (b * BLOCK) as u64 * 1_000_000, counts)
        })
        .collect()
}

fn hip(t: f64) -> f64 {
    0.4 * (2.0 * std::f64::consts::PI * 0.8 * t).cos()
}

fn ankle(t: f64) -> f64 {
    -0.1 + 0.05 * t
}

fn joint_states() -> Vec<(u64, JointState)> {
    (0..100)
        .map(|k| {
            let t = k as f64 / 100.0;
            let knee = 0.6 * (2.0 * std::f64::consts::PI * 0.8 * t).sin();
            let spring = 0.02 * (2.0 * std::f64::consts::PI * 0.8 * t).cos();
            let ns = T0_NS + k * 10_000_000;
            (
                ns,
                JointState {
                    header: stamp(ns),
                    // Hip and ankle too, which only a manifest that names them reads (the
                    // Python fixtures have none).
                    name: vec![
                        "knee".into(),
                        "exo_motor".into(),
                        "exo_spring".into(),
                        "hip_flexion".into(),
                        "ankle".into(),
                    ],
                    position: vec![knee, 100.0 * (knee - spring), spring, hip(t), ankle(t)],
                    velocity: vec![],
                    effort: vec![],
                },
            )
        })
        .collect()
}

/// The same signals through the project's encoders and the Rust `mcap` writer.
/// How the EMG blocks are carried.
#[derive(Clone, Copy, PartialEq)]
enum EmgCarrier {
    Batch,
    Float32Array,
    Float64Array,
}

fn array_layout() -> MultiArrayLayout {
    MultiArrayLayout {
        dim: vec![
            MultiArrayDimension {
                label: "samples".into(),
                size: BLOCK as u32,
                stride: 2 * BLOCK as u32,
            },
            MultiArrayDimension {
                label: "channels".into(),
                size: 2,
                stride: 2,
            },
        ],
        data_offset: 0,
    }
}

fn project_file(encoding: MessageEncoding, carrier: EmgCarrier) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .create(&mut out)
            .unwrap();
        let schema = |w: &mut mcap::Writer<_>, name: &str, data: &str| {
            w.add_schema(name, encoding.schema_encoding(), data.as_bytes())
                .unwrap()
        };
        let emg_schema = match carrier {
            EmgCarrier::Float32Array => schema(&mut w, "std_msgs/msg/Float32MultiArray", ""),
            EmgCarrier::Float64Array => schema(
                &mut w,
                FLOAT64_MULTI_ARRAY.name,
                FLOAT64_MULTI_ARRAY.data(encoding),
            ),
            EmgCarrier::Batch => schema(&mut w, EMG_BATCH.name, EMG_BATCH.data(encoding)),
        };
        let js_schema = schema(&mut w, JOINT_STATE.name, JOINT_STATE.data(encoding));
        let enc = encoding.message_encoding();
        let emg = w
            .add_channel(emg_schema, "/emg/raw", enc, &BTreeMap::new())
            .unwrap();
        let js = w
            .add_channel(js_schema, "/joint_states", enc, &BTreeMap::new())
            .unwrap();
        let mut events: Vec<(u64, &str, Vec<u8>)> = Vec::new();
        for (ns, counts) in blocks() {
            let volts = counts.iter().map(|c| *c as f64 * VOLTS_PER_COUNT);
            let payload = match carrier {
                EmgCarrier::Float32Array => encode(
                    &Float32MultiArray {
                        layout: array_layout(),
                        data: volts.map(|v| v as f32).collect(),
                    },
                    encoding,
                ),
                EmgCarrier::Float64Array => encode(
                    &Float64MultiArray {
                        layout: array_layout(),
                        data: volts.collect(),
                    },
                    encoding,
                ),
                EmgCarrier::Batch => encode(
                    &EmgBatch {
                        header: stamp(ns),
                        sample_rate_hz: 1000.0,
                        channel_names: CHANNELS.map(String::from).to_vec(),
                        volts_per_count: VOLTS_PER_COUNT,
                        counts,
                    },
                    encoding,
                ),
            };
            events.push((ns + LATENCY_NS, "/emg/raw", payload.unwrap()));
        }
        for (ns, state) in joint_states() {
            events.push((
                ns + LATENCY_NS,
                "/joint_states",
                encode(&state, encoding).unwrap(),
            ));
        }
        events.sort_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)));
        for (seq, (log_time, topic, payload)) in events.iter().enumerate() {
            let channel_id = if *topic == "/emg/raw" { emg } else { js };
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence: seq as u32,
                    log_time: *log_time,
                    publish_time: *log_time,
                },
                payload,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
    out.into_inner()
}

fn ingest(bytes: &[u8], time_source: &str) -> RawTrial {
    let m = manifest(time_source);
    read_mcap_trial(bytes, &m, &m.trials[0]).unwrap()
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!("{FIXTURES}/{name}")).unwrap()
}

fn compressions(bytes: &[u8]) -> Vec<String> {
    mcap::Summary::read(bytes)
        .unwrap()
        .map(|s| {
            s.chunk_indexes
                .iter()
                .map(|c| c.compression.clone())
                .collect()
        })
        .unwrap_or_default()
}

fn assert_signals(raw: &RawTrial) {
    assert_eq!(raw.emg.channels, CHANNELS);
    assert_eq!(raw.emg.clock.len(), (BLOCKS - 1) * BLOCK);
    // The dropped block is a jump in the sample index, and a gap in the findings.
    assert_eq!(
        raw.emg.clock.sample_index[DROPPED * BLOCK],
        ((DROPPED + 1) * BLOCK) as i64
    );
    assert_eq!(raw.findings.gaps, 1);
    let k = 3 * BLOCK + 4;
    let expected = (3000.0 * (2.0 * std::f64::consts::PI * 12.0 * k as f64 / 1000.0).sin()).round();
    assert!((raw.emg.values_v[1][k] - expected * VOLTS_PER_COUNT).abs() < 1e-7);
    assert_eq!(raw.encoder.clock.len(), 100);
    let knee = 0.6 * (2.0 * std::f64::consts::PI * 0.8 * 0.37).sin();
    assert_eq!(raw.encoder.knee_angle_rad[37], Some(knee));
}

/// Each Python fixture with the time source it is read by, the project's encoding and EMG
/// carrier of the same signals, and the chunk compression the file has ("" for a file without
/// chunk indexes).
const PYTHON_FIXTURES: [(&str, &str, MessageEncoding, EmgCarrier, &str); 3] = [
    (
        "python_json_lz4.mcap",
        "header_stamp",
        MessageEncoding::Json,
        EmgCarrier::Batch,
        "lz4",
    ),
    (
        "python_cdr_zstd.mcap",
        "header_stamp",
        MessageEncoding::Cdr,
        EmgCarrier::Batch,
        "zstd",
    ),
    (
        "python_cdr_float32_unindexed.mcap",
        "log_time",
        MessageEncoding::Cdr,
        EmgCarrier::Float32Array,
        "",
    ),
];

#[test]
fn every_python_fixture_equals_the_project_writer() {
    for (name, time_source, encoding, carrier, compression) in PYTHON_FIXTURES {
        let python = fixture(name);
        let chunks = compressions(&python);
        // Every chunk in the expected compression, and chunks exactly when one is expected.
        assert!(
            chunks.iter().all(|c| c == compression) && chunks.is_empty() == compression.is_empty(),
            "{name}: chunks {chunks:?}"
        );
        let a = ingest(&python, time_source);
        let b = ingest(&project_file(encoding, carrier), time_source);
        assert_signals(&a);
        assert_eq!(a.emg, b.emg, "{name}");
        assert_eq!(a.encoder, b.encoder, "{name}");
        assert_eq!(a.findings, b.findings, "{name}");
    }
}

#[test]
fn the_time_source_and_the_knee_convention_are_honoured() {
    let python = fixture("python_cdr_zstd.mcap");
    let a = ingest(&python, "header_stamp");
    // Log time instead of the header stamp: every time moves by the same 2 ms latency, so the
    // trial's relative times are unchanged here, but the choice is honoured.
    let c = ingest(&python, "log_time");
    assert_eq!(c.emg.clock.sample_index, a.emg.clock.sample_index);
    // The knee encoder's sign and offset per manifest.
    let m = manifest_with(
        "header_stamp",
        "knee_angle_sign = -1.0\nknee_angle_offset_deg = 10.0",
    );
    let d = read_mcap_trial(&python, &m, &m.trials[0]).unwrap();
    let knee = a.encoder.knee_angle_rad[37].unwrap();
    assert_eq!(
        d.encoder.knee_angle_rad[37],
        Some(-knee + 10f64.to_radians())
    );
    assert_eq!(d.encoder.motor_position_rad, a.encoder.motor_position_rad);
}

#[test]
fn float32_arrays_have_no_header_stamp_to_time_them_by() {
    let python = fixture("python_cdr_float32_unindexed.mcap");
    let m = manifest("header_stamp");
    let e = read_mcap_trial(&python, &m, &m.trials[0])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("which have no header stamp: set time_source = \"log_time\""),
        "{e}"
    );
}

#[test]
fn float64_arrays_carry_the_same_emg_in_both_encodings() {
    // No independent writer for this one: the project's encoders, CDR and JSON, against the
    // EmgBatch reading of the same signals (the arrays hold volts, so values agree to rounding).
    let reference = ingest(
        &project_file(MessageEncoding::Cdr, EmgCarrier::Batch),
        "log_time",
    );
    for encoding in [MessageEncoding::Cdr, MessageEncoding::Json] {
        let raw = ingest(
            &project_file(encoding, EmgCarrier::Float64Array),
            "log_time",
        );
        assert_signals(&raw);
        assert_eq!(raw.emg.clock.sample_index, reference.emg.clock.sample_index);
        let same = raw.emg.values_v == reference.emg.values_v;
        assert!(
            same,
            "{encoding:?}: Float64MultiArray volts differ from the EmgBatch reading"
        );
    }
}

#[test]
fn hip_and_ankle_joints_named_by_the_manifest_become_the_second_joint_angles() {
    let bytes = project_file(MessageEncoding::Cdr, EmgCarrier::Batch);
    // Not named: no second-joint angles, whatever the messages carry.
    assert!(ingest(&bytes, "header_stamp")
        .encoder
        .second_joint_rad
        .iter()
        .all(Vec::is_empty));
    let named = manifest_with(
        "header_stamp",
        "hip_flexion_joint = \"hip_flexion\"\nankle_angle_joint = \"ankle\"",
    );
    let raw = read_mcap_trial(&bytes, &named, &named.trials[0]).unwrap();
    let [hips, ankles] = &raw.encoder.second_joint_rad;
    assert_eq!(hips.len(), 100);
    assert_eq!(hips[37], Some(hip(0.37)));
    assert_eq!(ankles[99], Some(ankle(0.99)));
    // A name the messages lack is refused, naming the key.
    let wrong = manifest_with("header_stamp", "ankle_angle_joint = \"ankle_r\"");
    let error = read_mcap_trial(&bytes, &wrong, &wrong.trials[0]).unwrap_err();
    let message = error.to_string();
    assert!(
        message.contains("\"ankle_r\" (mcap.ankle_angle_joint)"),
        "{message}"
    );
}
