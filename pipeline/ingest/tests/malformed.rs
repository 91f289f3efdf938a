//! The malformed-input corpus: each kind of bad input gets its specific error (or warning) with
//! its location (file, channel, line or time), never a panic; and a bad trial does not stop the
//! others in a dataset run.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Cursor;

use emgpipe_ingest::delimited_reader::read_delimited_trial;
use emgpipe_ingest::mcap_reader::read_mcap_trial;
use emgpipe_ingest::opensim_reader::{read_opensim_trial, OpenSimTexts};
use emgpipe_ingest::{ingest_dataset, RawTrial};
use emgpipe_io::manifest::Manifest;
use emgpipe_io::msgs::{EmgBatch, Header, JointState, Time};

// ---------------------------------------------------------------- OpenSim storage

const OPENSIM_MANIFEST: &str = include_str!("fixtures/manifests/opensim.toml");

fn manifest(text: &str) -> Manifest {
    Manifest::from_toml(text, "test.toml".as_ref()).unwrap()
}

/// A storage file of `rows` samples at 100 Hz with the given columns, each a function of k.
/// A column label and its value at row k.
type Column<'a> = (&'a str, fn(usize) -> f64);

fn storage(name: &str, header: &str, columns: &[Column], rows: usize) -> String {
    let mut text = format!(
        "{name}\nversion=1\nnRows={rows}\nnColumns={}\n{header}endheader\ntime",
        columns.len() + 1
    );
    for (label, _) in columns {
        text.push('\t');
        text.push_str(label);
    }
    text.push('\n');
    for k in 0..rows {
        text.push_str(&format!("{:.2}", k as f64 * 0.01));
        for (_, f) in columns {
            text.push_str(&format!("\t{:.6}", f(k)));
        }
        text.push('\n');
    }
    text
}

struct OsimFiles {
    emg: String,
    ik: String,
    id: String,
}

fn good_osim() -> OsimFiles {
    OsimFiles {
        emg: storage(
            "Normalized EMG Linear Envelopes",
            "",
            &[
                ("rect_fem_r", |k| 0.1 + 0.001 * k as f64),
                ("bifemlh_r", |k| 0.2 - 0.001 * k as f64),
            ],
            50,
        ),
        ik: storage(
            "Coordinates",
            "inDegrees=yes\n",
            &[("knee_angle_r", |k| -(k as f64))],
            50,
        ),
        id: storage(
            "Inverse Dynamics",
            "inDegrees=no\n",
            &[("knee_angle_r_moment", |k| 10.0 - k as f64)],
            50,
        ),
    }
}

fn read_osim(files: &OsimFiles) -> Result<RawTrial, String> {
    let m = manifest(OPENSIM_MANIFEST);
    read_opensim_trial(
        &OpenSimTexts {
            envelope: ("walk/emg.sto", &files.emg),
            kinematics: ("walk/ik.sto", &files.ik),
            dynamics: Some(("walk/id.sto", &files.id)),
            muscle_analysis: None,
        },
        &m,
        &m.trials[0],
    )
    .map_err(|e| e.to_string())
}

fn osim_error(edit: impl FnOnce(&mut OsimFiles)) -> String {
    let mut files = good_osim();
    edit(&mut files);
    read_osim(&files).expect_err("the malformed input must be rejected")
}

/// Replaces the `line`-th line (1-based) of `text`.
fn with_line(text: &str, line: usize, replacement: &str) -> String {
    text.split('\n')
        .enumerate()
        .map(|(i, l)| if i + 1 == line { replacement } else { l })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The OpenSim manifest with MuscleAnalysis files for two units.
fn analysis_manifest() -> Manifest {
    manifest(&OPENSIM_MANIFEST.replace(
        "knee_moment_sign = -1.0\n",
        "knee_moment_sign = -1.0\n[opensim.muscle_analysis]\nlength_file = \"walk_MuscleAnalysis_Length.sto\"\nknee_moment_arm_file = \"walk_MuscleAnalysis_MomentArm_knee_angle_r.sto\"\nunits = { rect_fem_r = \"rectus_femoris\", bifemlh_r = \"biceps_femoris\" }\n",
    ))
}

fn analysis_files(rows: usize) -> (String, String) {
    (
        storage(
            "Length",
            "inDegrees=no\n",
            &[
                ("rect_fem_r", |k| 0.40 + 0.0005 * k as f64),
                ("bifemlh_r", |k| 0.42 - 0.0004 * k as f64),
            ],
            rows,
        ),
        storage(
            "MomentArm_knee_angle_r",
            "inDegrees=no\n",
            &[("rect_fem_r", |_| 0.045), ("bifemlh_r", |_| -0.03)],
            rows,
        ),
    )
}

/// The error a reader gave, failing unless it contains every one of `needles`.
#[track_caller]
fn expect_error(result: Result<RawTrial, String>, needles: &[&str]) -> String {
    let e = result.expect_err("the reader accepted the input");
    for needle in needles {
        assert!(e.contains(needle), "{needle:?} not in: {e}");
    }
    e
}

fn read_with_analysis(lengths: &str, arms: &str) -> Result<RawTrial, String> {
    let m = analysis_manifest();
    let files = good_osim();
    read_opensim_trial(
        &OpenSimTexts {
            envelope: ("walk/emg.sto", &files.emg),
            kinematics: ("walk/ik.sto", &files.ik),
            dynamics: Some(("walk/id.sto", &files.id)),
            muscle_analysis: Some((
                ("walk/walk_MuscleAnalysis_Length.sto", lengths),
                ("walk/walk_MuscleAnalysis_MomentArm_knee_angle_r.sto", arms),
            )),
        },
        &m,
        &m.trials[0],
    )
    .map_err(|e| e.to_string())
}

#[test]
fn muscle_analysis_lengths_and_moment_arms_read_per_unit_on_the_kinematics_clock() {
    let (lengths, arms) = analysis_files(50);
    let raw = read_with_analysis(&lengths, &arms).unwrap();
    let g = &raw.encoder.geometry;
    // The manifest's map is ordered by column name.
    assert_eq!(g.len(), 2);
    assert_eq!(
        (g[0].unit.as_str(), g[0].muscle.as_str()),
        ("bifemlh_r", "biceps_femoris")
    );
    assert_eq!(
        (g[1].unit.as_str(), g[1].muscle.as_str()),
        ("rect_fem_r", "rectus_femoris")
    );
    assert_eq!(g[1].mtu_length_m.len(), 50);
    assert_eq!(g[1].mtu_length_m[10], 0.405);
    assert_eq!(g[0].knee_moment_arm_m[3], -0.03);
    // The table round trip keeps them.
    let table = raw.geometry_table().unwrap().unwrap();
    let encoder = raw.encoder_table().unwrap();
    let back = RawTrial::from_tables(None, None, Some(&table), &encoder, Some(100.0), Some(100.0))
        .unwrap();
    assert_eq!(back.encoder.geometry, raw.encoder.geometry);
}

#[test]
fn muscle_analysis_faults_name_the_file_unit_and_line() {
    let (lengths, arms) = analysis_files(50);
    expect_error(
        read_with_analysis(&lengths.replace("bifemlh_r", "semimem_r"), &arms),
        &["walk_MuscleAnalysis_Length.sto", "missing column bifemlh_r"],
    );
    expect_error(
        read_with_analysis(&lengths, &arms.replace("rect_fem_r", "vas_lat_r")),
        &["MomentArm_knee_angle_r.sto", "rect_fem_r"],
    );
    let bad = with_line(&lengths, 8 + 5, "0.05\t-0.1\t0.42");
    expect_error(
        read_with_analysis(&bad, &arms),
        &["Length.sto", "unit rect_fem_r", "line 13"],
    );
    // Files that cover less than the kinematics narrow the analysis window to their span.
    let (short, short_arms) = analysis_files(40);
    let raw = read_with_analysis(&short, &short_arms).unwrap();
    assert_eq!(raw.encoder.clock.len(), 40);
    assert!(raw
        .encoder
        .geometry
        .iter()
        .all(|g| g.mtu_length_m.len() == 40));
    assert_eq!(raw.encoder.clock.time_s.last(), Some(&0.39));
}

// Line numbers in the generated files: 1 name, 2 version, 3 nRows, 4 nColumns, (5 extra header),
// then endheader, labels, and the rows; the envelope file's first row is line 7.
const EMG_FIRST_ROW: usize = 7;

#[test]
fn the_well_formed_opensim_trial_reads_with_its_conventions() {
    let raw = read_osim(&good_osim()).unwrap();
    let env = raw.envelope.as_ref().unwrap();
    assert_eq!(env.channels, ["rect_fem_r", "bifemlh_r"]);
    assert_eq!(env.values[0][3], 0.103);
    assert_eq!(env.clock.sample_index[49], 49);
    // knee_angle_r = −k degrees → flexion-positive k degrees; moment sign flipped.
    assert!((raw.encoder.knee_angle_rad[10].unwrap() - 10f64.to_radians()).abs() < 1e-15);
    assert_eq!(raw.encoder.knee_moment_nm[3], Some(-7.0));
    assert!(
        raw.findings.warnings.is_empty(),
        "{:?}",
        raw.findings.warnings
    );
}

#[test]
fn corpus_01_storage_without_endheader() {
    let e = osim_error(|f| f.ik = "Coordinates\nversion=1\nnRows=3\n".into());
    assert!(e.starts_with("walk/ik.sto (trial walk): line 4:"), "{e}");
    assert!(e.contains("no `endheader` line"), "{e}");
}

#[test]
fn corpus_02_non_numeric_field() {
    let e = osim_error(|f| f.emg = with_line(&f.emg, EMG_FIRST_ROW + 4, "0.04\t0.1\tn/a"));
    assert!(
        e.contains("walk/emg.sto")
            && e.contains("line 11, column bifemlh_r: \"n/a\" is not a number"),
        "{e}"
    );
}

#[test]
fn corpus_03_row_with_missing_fields() {
    let e = osim_error(|f| f.emg = with_line(&f.emg, EMG_FIRST_ROW + 2, "0.02\t0.1"));
    assert!(
        e.contains("line 9: 2 fields, the label line names 3 columns"),
        "{e}"
    );
}

#[test]
fn corpus_04_missing_channel_column() {
    let e = osim_error(|f| f.emg = f.emg.replace("bifemlh_r", "semimem_r"));
    assert!(
        e.contains("walk/emg.sto")
            && e.contains("missing column bifemlh_r (the file has rect_fem_r, semimem_r)"),
        "{e}"
    );
}

#[test]
fn corpus_05_time_going_back() {
    let e = osim_error(|f| f.ik = with_line(&f.ik, 8 + 20, "0.15\t-20.0"));
    assert!(
        e.contains("walk/ik.sto") && e.contains("time goes back from 0.19 s to 0.15 s at line 28"),
        "{e}"
    );
}

#[test]
fn corpus_06_duplicate_timestamp() {
    let e = osim_error(|f| f.emg = with_line(&f.emg, EMG_FIRST_ROW + 5, "0.04\t0.1\t0.2"));
    assert!(e.contains("duplicate timestamp 0.04 s at line 12"), "{e}");
}

#[test]
fn corpus_07_sample_rate_off_the_manifest() {
    let e = osim_error(|f| {
        f.emg = f
            .emg
            .lines()
            .enumerate()
            .map(|(i, l)| {
                if i + 1 >= EMG_FIRST_ROW {
                    let (t, rest) = l.split_once('\t').unwrap();
                    format!("{}\t{rest}", t.parse::<f64>().unwrap() * 2.0)
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
            + "\n";
    });
    assert!(
        e.contains("walk/emg.sto")
            && e.contains("own rate 50.0000 Hz")
            && e.contains("50.00 % off the declared 100 Hz"),
        "{e}"
    );
}

#[test]
fn corpus_08_nan_in_an_envelope() {
    let e = osim_error(|f| f.emg = with_line(&f.emg, EMG_FIRST_ROW + 30, "0.30\tNaN\t0.2"));
    assert!(
        e.contains("walk/emg.sto")
            && e.contains("channel rect_fem_r: NaN at line 37 (t = 0.3000 s)"),
        "{e}"
    );
}

#[test]
fn corpus_09_unit_mismatch() {
    let e = osim_error(|f| f.ik = f.ik.replace("inDegrees=yes", "inDegrees=no"));
    assert!(
        e.contains("walk/ik.sto") && e.contains("unit mismatch: the header says inDegrees=no but the manifest reads knee_angle_r in deg"),
        "{e}"
    );
}

#[test]
fn corpus_10_empty_file() {
    let e = osim_error(|f| f.id = String::new());
    assert_eq!(e, "walk/id.sto (trial walk): line 1: empty file");
}

#[test]
fn corpus_11_truncated_file_is_kept_with_warnings() {
    let mut files = good_osim();
    // Cut the envelope file in the middle of row 40: the header still declares 50 rows.
    let cut = files
        .emg
        .match_indices('\n')
        .nth(EMG_FIRST_ROW + 38)
        .unwrap()
        .0
        + 4;
    files.emg.truncate(cut);
    files.ik = files.ik.lines().take(8 + 40).collect::<Vec<_>>().join("\n") + "\n";
    files.id = files.id.lines().take(8 + 40).collect::<Vec<_>>().join("\n") + "\n";
    let raw = read_osim(&files).unwrap();
    let w = raw.findings.warnings.join("\n");
    assert!(
        w.contains(
            "walk/emg.sto: line 47: the last row is cut off (1 of 3 fields) and was dropped"
        ),
        "{w}"
    );
    assert!(
        w.contains("walk/emg.sto: the header declares 50 rows, the file holds 40 (truncated?)"),
        "{w}"
    );
    assert!(
        w.contains("walk/ik.sto: the header declares 50 rows, the file holds 41"),
        "{w}"
    );
    assert_eq!(raw.envelope.unwrap().clock.len(), 40);
}

#[test]
fn corpus_12_kinematics_and_dynamics_on_different_clocks() {
    // A dynamics file at 50 Hz beside 100 Hz kinematics: not one clock, whatever it covers.
    let e = osim_error(|f| {
        f.id =
            f.id.lines()
                .map(|l| match l.split_once('\t') {
                    Some((t, v)) if t.parse::<f64>().is_ok() => {
                        format!("{:.2}\t{v}", 2.0 * t.parse::<f64>().unwrap())
                    }
                    _ => l.to_string(),
                })
                .collect::<Vec<_>>()
                .join("\n")
    });
    assert!(
        e.contains("walk/id.sto")
            && e.contains("rate 50.0000 Hz is 50.00 % off walk/ik.sto's 100.0000 Hz")
            && e.contains("not on one clock"),
        "{e}"
    );
}

// ---------------------------------------------------------------- delimited text

const DELIMITED_MANIFEST: &str = include_str!("fixtures/manifests/delimited.toml");

/// A DataLOG-style file: 4 header lines, 100 rows of RF, BF [mV] and FX [deg], CR LF.
fn good_text() -> String {
    let mut t = String::from(
        "File Name: 1Nmar.log\r\nChannel 1: 'RF', 100 values, engineering units: mV, no filters.\r\nChannel 2: 'BF', 100 values, engineering units: mV, no filters.\r\n\r\n",
    );
    for k in 0..100 {
        let x = k as f64;
        t.push_str(&format!(
            "{:.4}\t{:.4}\t{:.1}\r\n",
            (x * 0.3).sin() * 0.1,
            (x * 0.7).cos() * 0.05,
            x * 0.5
        ));
    }
    t.push_str("\t\t50.0\r\n\t\t\r\n");
    t
}

fn read_text(text: &str, manifest_text: &str) -> Result<RawTrial, String> {
    let m = manifest(manifest_text);
    read_delimited_trial(text, &m, &m.trials[0]).map_err(|e| e.to_string())
}

const TEXT_FIRST_ROW: usize = 5;

#[test]
fn the_well_formed_text_trial_reads_with_its_units() {
    let raw = read_text(&good_text(), DELIMITED_MANIFEST).unwrap();
    assert_eq!(raw.emg.clock.len(), 100);
    assert_eq!(
        raw.encoder.clock.len(),
        101,
        "FX runs one row longer than the EMG"
    );
    assert!((raw.emg.values_v[0][1] - 0.0296e-3).abs() < 1e-12);
    assert!((raw.encoder.knee_angle_rad[100].unwrap() - 50f64.to_radians()).abs() < 1e-15);
    assert!(
        raw.findings.warnings.is_empty(),
        "{:?}",
        raw.findings.warnings
    );
}

#[test]
fn a_slower_knee_column_is_read_at_its_own_rate() {
    let m = DELIMITED_MANIFEST.replace(
        "emg_rate_hz = 1000.0",
        "emg_rate_hz = 1000.0\nencoder_rate_hz = 100.0",
    );
    let raw = read_text(&good_text(), &m).unwrap();
    assert_eq!(raw.encoder.clock.rate_hz, 100.0);
    assert_eq!(raw.encoder.clock.len(), 11);
    assert_eq!(raw.encoder.clock.sample_index[3], 3);
    assert!((raw.encoder.knee_angle_rad[1].unwrap() - 5f64.to_radians()).abs() < 1e-15);
    assert_eq!(raw.emg.clock.len(), 100);
    let bad = DELIMITED_MANIFEST.replace(
        "emg_rate_hz = 1000.0",
        "emg_rate_hz = 1000.0\nencoder_rate_hz = 300.0",
    );
    expect_error(
        read_text(&good_text(), &bad),
        &["must divide the 1000 Hz row clock"],
    );
}

#[test]
fn corpus_13_bad_field_rejected_by_default() {
    let text = with_line(&good_text(), TEXT_FIRST_ROW + 7, "0.1\t0.2\t7.5V\r");
    let e = read_text(&text, DELIMITED_MANIFEST).unwrap_err();
    assert_eq!(
        e,
        "1Nmar.txt (trial mar): line 12, column FX: \"7.5V\" is not a number"
    );
}

#[test]
fn corpus_14_a_channel_without_a_value_where_the_others_have_one() {
    let text = with_line(&good_text(), TEXT_FIRST_ROW + 9, "0.1\t\t3.0\r");
    expect_error(
        read_text(&text, DELIMITED_MANIFEST),
        &["line 14: channel BF has no value where channel RF has one"],
    );
}

#[test]
fn corpus_15_extra_field() {
    let text = with_line(&good_text(), TEXT_FIRST_ROW + 2, "0.1\t0.2\t3.0\t9.9\r");
    expect_error(
        read_text(&text, DELIMITED_MANIFEST),
        &["line 7: 4 fields, 3 columns are named (extra field \"9.9\")"],
    );
}

#[test]
fn corpus_16_declared_unit_mismatch() {
    let text = good_text().replacen("engineering units: mV", "engineering units: uV", 1);
    expect_error(
        read_text(&text, DELIMITED_MANIFEST),
        &["unit mismatch: the header declares channel RF in uV, the manifest reads it in mV"],
    );
}

#[test]
fn corpus_17_infinite_emg_sample() {
    let text = with_line(&good_text(), TEXT_FIRST_ROW + 20, "inf\t0.2\t3.0\r");
    expect_error(
        read_text(&text, DELIMITED_MANIFEST),
        &["channel RF: inf at line 25 (t = 0.0200 s)"],
    );
}

#[test]
fn corpus_18_missing_rows_are_a_gap_and_a_short_file_a_warning() {
    // Rows 30..40 removed from a file with a time column: a gap of 10 samples; the header still
    // declares 100 values per channel.
    let mut m = DELIMITED_MANIFEST.replace(
        r#"columns = ["RF", "BF", "FX"]"#,
        r#"columns = ["t", "RF", "BF", "FX"]"#,
    );
    m = m.replace(
        "header_style = \"datalog\"",
        "header_style = \"datalog\"\ntime_column = \"t\"",
    );
    let mut text = String::from("File Name: x\r\nChannel 1: 'RF', 100 values, engineering units: mV\r\nChannel 2: 'BF', 100 values, engineering units: mV\r\n\r\n");
    for k in (0..100).filter(|k| !(30..40).contains(k)) {
        text.push_str(&format!("{:.3}\t0.01\t0.02\t1.0\r\n", k as f64 / 1000.0));
    }
    let raw = read_text(&text, &m).unwrap();
    assert_eq!(raw.findings.gaps, 2, "one gap on each clock");
    assert_eq!(raw.emg.clock.sample_index[30], 40);
    let w = raw.findings.warnings.join("\n");
    assert!(
        w.contains("channel RF: the header declares 100 values, the file holds 90 (truncated?)"),
        "{w}"
    );
    assert!(
        w.contains("EMG: 1 gap (0.010 s missing in all, longest 0.010 s after t = 0.029 s)"),
        "{w}"
    );
}

#[test]
fn corpus_19_clipping_at_the_adc_rails_is_a_warning() {
    // 14 bits at 0.5 µV per count: rails at −8192 and 8191 counts = −4.096 mV and 4.0955 mV.
    let mut text = good_text();
    for line in [
        TEXT_FIRST_ROW + 50,
        TEXT_FIRST_ROW + 51,
        TEXT_FIRST_ROW + 60,
    ] {
        text = with_line(&text, line, "-4.0960\t0.01\t3.0\r");
    }
    let raw = read_text(&text, DELIMITED_MANIFEST).unwrap();
    let w = raw.findings.warnings.join("\n");
    assert!(
        w.contains("channel RF: 3 samples (3.00 %) at the ADC rails")
            && w.contains("first at t = 0.0500 s"),
        "{w}"
    );
}

// ---------------------------------------------------------------- MCAP

const MCAP_MANIFEST: &str = include_str!("fixtures/manifests/mcap.toml");

/// An MCAP file of 20 EMG batches (10 samples each) and 20 joint states, JSON encoded, written
/// with the `mcap` crate; `emg_encoding` and `emg_payload` let a case break one thing.
fn mcap_file(
    emg_encoding: &str,
    emg_payload: &dyn Fn(usize) -> Vec<u8>,
    with_joints: bool,
) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(2048))
            .create(&mut out)
            .unwrap();
        let schema = w
            .add_schema("emgpipe_msgs/msg/EmgBatch", "jsonschema", b"{}")
            .unwrap();
        let emg = w
            .add_channel(schema, "/emg/raw", emg_encoding, &BTreeMap::new())
            .unwrap();
        let js_schema = w
            .add_schema("sensor_msgs/msg/JointState", "jsonschema", b"{}")
            .unwrap();
        let joints = w
            .add_channel(js_schema, "/joint_states", "json", &BTreeMap::new())
            .unwrap();
        for k in 0..20usize {
            let t = 1_000_000_000 + k as u64 * 10_000_000;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: emg,
                    sequence: k as u32,
                    log_time: t,
                    publish_time: t,
                },
                &emg_payload(k),
            )
            .unwrap();
            if with_joints {
                let state = JointState {
                    header: Header {
                        stamp: Time::from_nanos(t),
                        frame_id: String::new(),
                    },
                    name: vec!["knee".into()],
                    position: vec![0.01 * k as f64],
                    velocity: vec![],
                    effort: vec![],
                };
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: joints,
                        sequence: k as u32,
                        log_time: t,
                        publish_time: t,
                    },
                    &serde_json::to_vec(&state).unwrap(),
                )
                .unwrap();
            }
        }
        w.finish().unwrap();
    }
    out.into_inner()
}

fn batch_json(k: usize) -> Vec<u8> {
    let t = 1_000_000_000 + k as u64 * 10_000_000;
    serde_json::to_vec(&EmgBatch {
        header: Header {
            stamp: Time::from_nanos(t),
            frame_id: String::new(),
        },
        sample_rate_hz: 1000.0,
        channel_names: vec!["emg_rf".into()],
        volts_per_count: 1e-4,
        counts: (0..10).map(|j| (j as i16 - 5) * 100).collect(),
    })
    .unwrap()
}

fn read_mcap(bytes: &[u8]) -> Result<RawTrial, String> {
    let m = manifest(MCAP_MANIFEST);
    read_mcap_trial(bytes, &m, &m.trials[0]).map_err(|e| e.to_string())
}

#[test]
fn the_well_formed_mcap_trial_reads() {
    let raw = read_mcap(&mcap_file("json", &batch_json, true)).unwrap();
    assert_eq!(raw.emg.clock.len(), 200);
    assert_eq!(raw.encoder.clock.len(), 20);
    assert!(
        raw.findings.warnings.is_empty(),
        "{:?}",
        raw.findings.warnings
    );
}

#[test]
fn corpus_20_not_an_mcap_file() {
    let e = read_mcap(b"time,knee\n0,1\n").unwrap_err();
    assert!(
        e.starts_with("T01.mcap (trial T01): no readable MCAP message:"),
        "{e}"
    );
}

#[test]
fn corpus_21_unknown_message_encoding() {
    expect_error(
        read_mcap(&mcap_file("protobuf", &batch_json, true)),
        &["topic /emg/raw: unsupported message encoding \"protobuf\""],
    );
}

#[test]
fn corpus_22_missing_topic() {
    expect_error(
        read_mcap(&mcap_file("json", &batch_json, false)),
        &["no messages on the joint-state topic /joint_states"],
    );
}

#[test]
fn corpus_23_undecodable_message() {
    let payload = |k: usize| {
        if k == 7 {
            b"{\"header\": 3}".to_vec()
        } else {
            batch_json(k)
        }
    };
    expect_error(
        read_mcap(&mcap_file("json", &payload, true)),
        &["topic /emg/raw, message 7 (log time 1070000000 ns)"],
    );
}

#[test]
fn corpus_24_cut_off_mcap_keeps_the_complete_chunks() {
    let bytes = mcap_file("json", &batch_json, true);
    let raw = read_mcap(&bytes[..bytes.len() * 2 / 3]).unwrap();
    assert!(raw.emg.clock.len() < 200 && !raw.emg.clock.time_s.is_empty());
    let w = raw.findings.warnings.join("\n");
    assert!(
        w.contains("T01.mcap: the file breaks off after message"),
        "{w}"
    );
}

#[test]
fn corpus_25_channel_names_change_mid_file() {
    let payload = |k: usize| {
        let mut v: serde_json::Value = serde_json::from_slice(&batch_json(k)).unwrap();
        if k == 12 {
            v["channel_names"] = serde_json::json!(["emg_vm"]);
        }
        serde_json::to_vec(&v).unwrap()
    };
    expect_error(
        read_mcap(&mcap_file("json", &payload, true)),
        &["EMG message 12 has channels [\"emg_vm\"], the first had [\"emg_rf\"]"],
    );
}

// ---------------------------------------------------------------- a dataset with bad trials

#[test]
fn bad_trials_are_quarantined_and_the_rest_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir_all(&data).unwrap();
    let mut m = DELIMITED_MANIFEST.to_string();
    for (id, path) in [
        ("sen", "1Nsen.txt"),
        ("pie", "1Npie.txt"),
        ("gone", "missing.txt"),
    ] {
        m.push_str(&format!(
            "[[trials]]\nsubject = \"N01\"\nid = \"{id}\"\ntask = \"other\"\nrole = \"unassigned\"\npath = \"{path}\"\n"
        ));
    }
    let manifest = manifest(&m);
    std::fs::write(data.join("1Nmar.txt"), good_text()).unwrap();
    std::fs::write(
        data.join("1Nsen.txt"),
        with_line(&good_text(), 9, "0.1\t0.2\tx\r"),
    )
    .unwrap();
    let mut binary = good_text().into_bytes();
    binary[200] = 0xff;
    std::fs::write(data.join("1Npie.txt"), binary).unwrap();
    let layout = emgpipe_io::OutputLayout::new(dir.path().join("out"));
    let summary = ingest_dataset(&manifest, &data, &layout, &|_| {}).unwrap();
    assert_eq!(summary.accepted, 1);
    let reasons: BTreeMap<&str, Cow<str>> = summary
        .rejected
        .iter()
        .map(|r| (r.trial_id.as_str(), Cow::from(r.reason.as_str())))
        .collect();
    assert_eq!(reasons.len(), 3, "{reasons:?}");
    assert!(
        reasons["sen"].contains("1Nsen.txt (trial sen): line 9, column FX"),
        "{reasons:?}"
    );
    assert!(
        reasons["pie"].contains("1Npie.txt: line 7: not UTF-8 text (byte 200)"),
        "{reasons:?}"
    );
    assert!(reasons["gone"].contains("missing.txt"), "{reasons:?}");
    let report = emgpipe_io::columns::TableColumns::read(
        &layout.table_path(emgpipe_io::Stage::Ingest, "ingest_report"),
    )
    .unwrap();
    let status = report.text("status").unwrap();
    assert_eq!(status, ["accepted", "rejected", "rejected", "rejected"]);
    assert!(layout
        .trial_table_path(emgpipe_io::Stage::Ingest, "raw_emg", "N01", "mar")
        .exists());
    assert!(!layout
        .trial_table_path(emgpipe_io::Stage::Ingest, "raw_emg", "N01", "sen")
        .exists());
}

// ---------------------------------------------------------------- inputs the fuzzer found

/// Every input the fuzz targets crashed on (`fuzz/README.md`), kept as regression tests: each
/// must now give an error or a trial, never a panic.
#[test]
fn fuzzer_findings_no_longer_panic() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/fuzz");
    let mut seen = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let outcome = std::panic::catch_unwind(|| {
            if name.starts_with("mcap_") {
                let _ = read_mcap(&bytes);
            }
        });
        assert!(outcome.is_ok(), "{name} panics");
        seen += 1;
    }
    assert!(seen >= 1);
}
