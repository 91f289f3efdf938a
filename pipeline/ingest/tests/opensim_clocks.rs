//! OpenSim trials as labs lay them out: every file on its own clock (envelopes at 1 kHz beside
//! kinematics at 100 Hz, a resampled gait cycle at its own rate), dynamics covering less than
//! the kinematics, a declared analysis window, and envelopes that start long before the
//! kinematics (kept whole, as history for the delay).

use emgpipe_ingest::opensim_reader::{read_opensim_trial, OpenSimTexts};
use emgpipe_ingest::RawTrial;
use emgpipe_io::Manifest;

/// A storage file whose row `k` is at `times[k]`, with columns computed from the time.
fn storage(
    name: &str,
    header: &str,
    labels: &[&str],
    times: &[f64],
    f: fn(usize, f64) -> f64,
) -> String {
    let mut text = format!(
        "{name}\nversion=1\nnRows={}\nnColumns={}\n{header}endheader\ntime",
        times.len(),
        labels.len() + 1
    );
    for label in labels {
        text.push('\t');
        text.push_str(label);
    }
    text.push('\n');
    for &t in times {
        text.push_str(&format!("{t:.6}"));
        for c in 0..labels.len() {
            text.push_str(&format!("\t{:.9}", f(c, t)));
        }
        text.push('\n');
    }
    text
}

fn grid(t0: f64, rate_hz: f64, n: usize) -> Vec<f64> {
    (0..n).map(|k| t0 + k as f64 / rate_hz).collect()
}

const MANIFEST: &str = r#"
manifest_version = 1
[dataset]
name = "lab"
format = "opensim"
[sensors]
[opensim]
envelope_file = "emg.mot"
envelope_normalization = "peak of the trial"
kinematics_file = "ik.mot"
knee_angle = { column = "knee_angle_l", unit = "deg", sign = -1.0 }
dynamics_file = "id.sto"
knee_moment_column = "knee_angle_l_moment"
knee_moment_sign = -1.0
[[channels]]
name = "LRF"
muscle = "rectus_femoris"
[[channels]]
name = "LST"
muscle = "semitendinosus"
[[subjects]]
id = "TD"
[[trials]]
subject = "TD"
id = "normal"
task = "gait"
role = "calibration"
path = "normal"
"#;

struct Files {
    emg: String,
    ik: String,
    id: String,
}

/// Envelopes at 1 kHz over 0–2.5 s; kinematics at 100 Hz over 0.70–1.25 s; dynamics at 100 Hz
/// over 0.84–1.29 s (a stance window, as a clinical lab exports it).
fn lab_files() -> Files {
    Files {
        emg: storage(
            "emg",
            "",
            &["LRF", "LST"],
            &grid(0.0, 1000.0, 2500),
            |c, t| 0.5 + 0.4 * (t * (2.0 + c as f64)).sin(),
        ),
        ik: storage(
            "Coordinates",
            "inDegrees=yes\n",
            &["knee_angle_l"],
            &grid(0.70, 100.0, 56),
            |_, t| -20.0 - 30.0 * t,
        ),
        id: storage(
            "Inverse Dynamics",
            "inDegrees=no\n",
            &["knee_angle_l_moment"],
            &grid(0.84, 100.0, 46),
            |_, t| 5.0 * t,
        ),
    }
}

fn read(files: &Files, manifest_text: &str) -> Result<RawTrial, String> {
    let m = Manifest::from_toml(manifest_text, "lab.toml".as_ref()).map_err(|e| e.to_string())?;
    read_opensim_trial(
        &OpenSimTexts {
            envelope: ("normal/emg.mot", &files.emg),
            kinematics: ("normal/ik.mot", &files.ik),
            dynamics: Some(("normal/id.sto", &files.id)),
            muscle_analysis: None,
        },
        &m,
        &m.trials[0],
    )
    .map_err(|e| e.to_string())
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn each_file_has_its_own_rate_and_the_window_is_where_all_have_samples() {
    let raw = read(&lab_files(), MANIFEST).unwrap();
    let env = raw.envelope.as_ref().unwrap();
    // The envelopes are whole, at their own rate, on their own times (no new origin).
    assert!(close(env.clock.rate_hz, 1000.0), "{}", env.clock.rate_hz);
    assert_eq!(env.clock.len(), 2500);
    assert_eq!(env.clock.time_s[0], 0.0);
    // The encoder rows are the window: the dynamics' span inside the kinematics'.
    let enc = &raw.encoder;
    assert!(close(enc.clock.rate_hz, 100.0), "{}", enc.clock.rate_hz);
    assert_eq!(
        enc.clock.len(),
        1.25f64.mul_add(100.0, -84.0).round() as usize + 1
    );
    assert!(close(enc.clock.time_s[0], 0.84) && close(*enc.clock.time_s.last().unwrap(), 1.25));
    // Its sample numbers are the kinematics file's rows.
    assert_eq!(enc.clock.sample_index[0], 14);
    assert!(enc.knee_moment_nm.iter().all(Option::is_some));
    assert!(close(enc.knee_moment_nm[0].unwrap(), -5.0 * 0.84));
    assert!(close(
        enc.knee_angle_rad[0].unwrap(),
        (20.0 + 30.0 * 0.84f64).to_radians()
    ));
    assert_eq!(raw.findings.emg_rate_hz, Some(env.clock.rate_hz));
    // The rates a table read back implies are the ones ingest used.
    let envelope = raw.envelope_table().unwrap().unwrap();
    let back = RawTrial::from_tables(
        None,
        Some(&envelope),
        None,
        &raw.encoder_table().unwrap(),
        None,
        None,
    )
    .unwrap();
    assert_eq!(back.encoder.clock.rate_hz, enc.clock.rate_hz);
    assert_eq!(back.envelope.unwrap().clock.rate_hz, env.clock.rate_hz);
}

#[test]
fn a_declared_window_narrows_it_and_one_outside_the_data_is_named() {
    let with_window = |w: &str| {
        MANIFEST.replace(
            "path = \"normal\"",
            &format!("path = \"normal\"\nwindow_s = {w}"),
        )
    };
    let raw = read(&lab_files(), &with_window("[0.9, 1.1]")).unwrap();
    let t = &raw.encoder.clock.time_s;
    assert!(
        close(t[0], 0.9) && close(*t.last().unwrap(), 1.1) && t.len() == 21,
        "{t:?}"
    );
    let e = read(&lab_files(), &with_window("[0.5, 1.1]")).unwrap_err();
    assert!(
        e.contains("window_s [0.5, 1.1] is not covered by the data")
            && e.contains("normal/ik.mot 0.7–1.25 s")
            && e.contains("normal/id.sto 0.84–1.29 s"),
        "{e}"
    );
    let e = read(&lab_files(), &with_window("[3.0, 4.0]")).unwrap_err();
    assert!(e.contains("no analysis window"), "{e}");
    let e = read(&lab_files(), &with_window("[1.1, 0.9]")).unwrap_err();
    assert!(
        e.contains("window_s = [1.1, 0.9]") && e.contains("first before the second"),
        "{e}"
    );
}

#[test]
fn a_declared_rate_is_a_check_never_a_licence_to_invent_gaps() {
    // A rate that matches is the clock.
    let declared = MANIFEST.replace(
        "[sensors]",
        "[sensors]\nemg_rate_hz = 1000.0\nencoder_rate_hz = 100.0",
    );
    let raw = read(&lab_files(), &declared).unwrap();
    assert_eq!(raw.envelope.unwrap().clock.rate_hz, 1000.0);
    assert_eq!(raw.encoder.clock.rate_hz, 100.0);
    // One that does not is an error naming the file and both rates, not a trial full of gaps.
    let wrong = MANIFEST.replace("[sensors]", "[sensors]\nemg_rate_hz = 100.0");
    let e = read(&lab_files(), &wrong).unwrap_err();
    assert!(
        e.contains("normal/emg.mot")
            && e.contains("own rate 1000.0000 Hz")
            && e.contains("declared 100 Hz")
            && e.contains("not the same clock"),
        "{e}"
    );
}

#[test]
fn a_resampled_cycle_runs_at_its_own_rate_and_a_jittered_file_is_put_on_one_grid() {
    // 101 frames per cycle of 1.2 s: 83.33 Hz, uniform.
    let rate = 100.0 / 1.2;
    let mut files = lab_files();
    files.ik = storage(
        "Coordinates",
        "inDegrees=yes\n",
        &["knee_angle_l"],
        &grid(0.80, rate, 101),
        |_, t| -30.0 * t,
    );
    files.id = storage(
        "id",
        "",
        &["knee_angle_l_moment"],
        &grid(0.80, rate, 101),
        |_, t| t,
    );
    let raw = read(&files, MANIFEST).unwrap();
    assert!(
        (raw.encoder.clock.rate_hz - rate).abs() < 1e-6,
        "{}",
        raw.encoder.clock.rate_hz
    );
    assert_eq!(raw.encoder.clock.len(), 101);
    assert!(!raw
        .findings
        .warnings
        .iter()
        .any(|w| w.contains("uniform grid")));
    // Times that wander off one grid by a third of a period: interpolated onto the uniform grid
    // of the file's mean rate, with a warning that names the file.
    let mut jittered = grid(0.70, 100.0, 56);
    for (k, t) in jittered.iter_mut().enumerate() {
        if k % 2 == 1 {
            *t += 0.0033;
        }
    }
    files = lab_files();
    files.ik = storage(
        "Coordinates",
        "inDegrees=yes\n",
        &["knee_angle_l"],
        &jittered,
        |_, t| -30.0 * t,
    );
    let raw = read(&files, MANIFEST).unwrap();
    let w = raw.findings.warnings.join("\n");
    assert!(
        w.contains("normal/ik.mot: kinematics clock: samples are not on one uniform grid"),
        "{w}"
    );
    // A linear knee angle stays exactly linear through the interpolation.
    for (t, q) in raw
        .encoder
        .clock
        .time_s
        .iter()
        .zip(&raw.encoder.knee_angle_rad)
    {
        assert!((q.unwrap() - (30.0 * t).to_radians()).abs() < 1e-9);
    }
    // Time going back is still an error with its line.
    files = lab_files();
    files.ik = files.ik.replacen("0.730000", "0.710000", 1);
    let e = read(&files, MANIFEST).unwrap_err();
    assert!(
        e.contains("normal/ik.mot") && e.contains("time goes back") && e.contains("line 11"),
        "{e}"
    );
}

#[test]
fn a_negative_envelope_warns_only_beyond_rounding() {
    let mut files = lab_files();
    files.emg = storage(
        "emg",
        "",
        &["LRF", "LST"],
        &grid(0.0, 1000.0, 2500),
        |c, t| {
            if c == 0 && t > 0.5 && t < 0.501 {
                -3.3e-28
            } else if c == 1 && t > 1.0005 && t < 1.0015 {
                -0.02
            } else {
                0.5
            }
        },
    );
    let raw = read(&files, MANIFEST).unwrap();
    let w: Vec<&String> = raw
        .findings
        .warnings
        .iter()
        .filter(|w| w.contains("negative"))
        .collect();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("channel LST: 1 negative envelope sample (the lowest -0.02), the first -0.02 at line 1008 (t = 1.0010 s)"), "{}", w[0]);
}
