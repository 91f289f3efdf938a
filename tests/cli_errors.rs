//! How the binary reports bad input: once, naming the file, with a non-zero exit.

mod common;
use common::*;
use std::path::Path;

#[test]
fn a_missing_manifest_is_named_once_with_the_os_error() {
    let out = tempfile::tempdir().unwrap();
    let output = emgpipe()
        .args(stage_args(
            "condition",
            Path::new("no/such/manifest.toml"),
            out.path(),
            &[],
        ))
        .current_dir(repo_root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert_contains(&stderr, "no/such/manifest.toml");
    assert_eq!(stderr.matches("(os error 2)").count(), 1, "{stderr}");
}

/// Runs the binary; returns (exit code, stdout, stderr).
fn run_capture(args: &[&str]) -> (Option<i32>, String, String) {
    let output = emgpipe()
        .args(args)
        .current_dir(repo_root())
        .output()
        .unwrap();
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// Each stage pointed at an empty output root exits 1, names the file of its upstream that is
/// missing and the command that makes it, and writes nothing.
#[test]
fn every_stage_without_its_upstream_names_the_missing_folder_and_its_command() {
    let out = tempfile::tempdir().unwrap();
    let root = out.path().to_str().unwrap();
    for (stage, missing, command) in [
        (
            "condition",
            "ingest/trial_manifest.parquet",
            "emgpipe ingest",
        ),
        (
            "calibrate",
            "condition/normalization.parquet",
            "emgpipe condition",
        ),
        (
            "validate",
            "condition/normalization.parquet",
            "emgpipe condition",
        ),
        (
            "replay",
            "validate/validation_metrics.parquet",
            "emgpipe validate",
        ),
        (
            "report",
            "calibrate/calibration_summary.parquet",
            "emgpipe calibrate",
        ),
    ] {
        let (code, _, stderr) =
            run_capture(&[stage, "--dataset", "datasets/sample", "--out", root]);
        assert_eq!(code, Some(1), "{stage}: {stderr}");
        assert!(
            stderr.contains(&format!(
                "{stage} reads {}",
                out.path().join(missing).display()
            )) && stderr.contains(&format!("{command} --dataset datasets/sample --out {root}")),
            "{stage}: {stderr}"
        );
        assert_eq!(
            std::fs::read_dir(out.path()).unwrap().count(),
            0,
            "{stage} wrote something"
        );
    }
}

/// A bad value of a validated configuration field stops `run` before its first stage (nothing
/// is written), with one message naming the file, the field, the value and the allowed range.
#[test]
fn a_bad_configuration_value_is_one_error_naming_the_field_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "--condition-config",
            "[band_pass]\nlow_hz = 20.0\nhigh_hz = 1500.0\norder = 4\n",
            &[
                "band_pass.high_hz = 1500 Hz",
                "Nyquist frequency 1000 Hz",
                "EMG rate 2000 Hz",
            ],
        ),
        (
            "--condition-config",
            "[band_pass]\nlow_hz = 450.0\nhigh_hz = 20.0\norder = 4\n",
            &["band_pass: low_hz = 450 must be below high_hz = 20"],
        ),
        (
            "--condition-config",
            "[band_pass]\nlow_hz = 20.0\nhigh_hz = 450.0\norder = 0\n",
            &["band_pass.order = 0", "1..=8"],
        ),
        (
            "--condition-config",
            "[envelope]\nkind = \"low_pass\"\ncutoff_hz = -6.0\norder = 4\n",
            &["envelope.cutoff_hz = -6", "> 0"],
        ),
        (
            "--condition-config",
            "kinematics_cutoff_hz = 600.0\n",
            &["kinematics_cutoff_hz = 600 Hz", "kinematics rate 1000 Hz"],
        ),
        (
            "--condition-config",
            "normalization_window_s = 0.0\n",
            &["normalization_window_s = 0"],
        ),
        (
            "--condition-config",
            "max_interpolated_gap_s = -1.0\n",
            &["max_interpolated_gap_s = -1", "≥ 0"],
        ),
        (
            "--condition-config",
            "[notch]\nquality = 30.0\nharmonics = [1, 30]\n",
            &["notch.harmonics (30 × 50 Hz mains)", "Nyquist"],
        ),
        (
            "--calibration-config",
            "[prior]\nweight = -1.0\n",
            &["prior.weight must be ≥ 0, got -1"],
        ),
        (
            "--calibration-config",
            "preset = \"gait\"\n[selection]\nc0_slack_fractions = [0.05, 1.5]\n",
            &["selection.c0_slack_fractions", "(0, 1), got 1.5"],
        ),
        (
            "--replay-config",
            "controller_rate_hz = 0.0\n",
            &["controller_rate_hz = 0", "> 0"],
        ),
        (
            "--replay-config",
            "substeps = 0\n",
            &["substeps = 0", "≥ 1"],
        ),
    ];
    for (k, (flag, text, expected)) in cases.iter().enumerate() {
        let config = dir.path().join(format!("config{k}.toml"));
        std::fs::write(&config, text).unwrap();
        let out = dir.path().join(format!("out{k}"));
        let (code, _, stderr) = run_capture(&[
            "run",
            "--dataset",
            "datasets/sample",
            flag,
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, Some(1), "{text}: {stderr}");
        assert!(
            stderr.contains(config.to_str().unwrap()),
            "{text}: the file is not named: {stderr}"
        );
        for e in *expected {
            assert!(stderr.contains(e), "{text}: no {e:?} in {stderr}");
        }
        assert_eq!(stderr.matches("error:").count(), 1, "{stderr}");
        assert!(!out.exists(), "{text}: run wrote {}", out.display());
    }
}

/// A manifest with a mistyped key is refused naming the key; a trial whose file is missing is
/// rejected with its path (exit 2) while the others are ingested.
#[test]
fn a_typo_in_the_manifest_and_a_missing_trial_file_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let manifest =
        std::fs::read_to_string(repo_root().join("datasets/sample/manifest.toml")).unwrap();
    let typo = dir.path().join("typo.toml");
    std::fs::write(&typo, manifest.replace("emg_rate_hz", "emg_rate_hz_typo")).unwrap();
    let (code, _, stderr) = run_capture(&stage_args("ingest", &typo, &dir.path().join("a"), &[]));
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("typo.toml") && stderr.contains("emg_rate_hz_typo"),
        "{stderr}"
    );

    let missing = dir.path().join("manifest.toml");
    std::fs::write(&missing, &manifest).unwrap();
    let data = repo_root().join("datasets/sample");
    // The data root has every trial but one, which the manifest still lists.
    let root = dir.path().join("data");
    for entry in walk(&data) {
        let relative = entry.strip_prefix(&data).unwrap();
        if relative.to_string_lossy().ends_with("T01.mcap") && relative.starts_with("S01") {
            continue;
        }
        let target = root.join(relative);
        std::fs::create_dir_all(target.parent().unwrap()).unwrap();
        std::fs::copy(&entry, &target).unwrap();
    }
    let out = dir.path().join("b");
    let (code, stdout, stderr) = run_capture(&stage_args(
        "ingest",
        &missing,
        &out,
        &["--data-root", root.to_str().unwrap()],
    ));
    assert_eq!(code, Some(2), "{stdout}{stderr}");
    assert!(
        stdout.contains("S01/T01") && stdout.contains("T01.mcap"),
        "{stdout}"
    );
    assert!(out.join("ingest/trial_manifest.parquet").exists());
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}

/// An output root that is a file: the command fails with a message naming it, and leaves no
/// partial output (no temporary files beside it).
#[test]
fn an_output_path_that_is_a_file_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("outputs");
    std::fs::write(&blocker, "not a folder").unwrap();
    let (code, _, stderr) = run_capture(&stage_args(
        "ingest",
        Path::new("datasets/sample"),
        &blocker,
        &[],
    ));
    assert_eq!(code, Some(1), "{stderr}");
    assert_contains(&stderr, blocker.to_str().unwrap());
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "{left:?}");
    assert_eq!(std::fs::read_to_string(&blocker).unwrap(), "not a folder");
}

/// `emgpipe config --defaults` prints a run file; `run --config` reads one, checking each
/// section before any work; a run file and a per-stage file together are a usage error (1).
#[test]
fn the_run_file_is_printed_by_config_defaults_and_checked_by_run() {
    let dir = tempfile::tempdir().unwrap();
    let (code, defaults, stderr) = run_capture(&["config", "--defaults"]);
    assert_eq!(code, Some(0), "{stderr}");
    let table: toml::Table = toml::from_str(&defaults).unwrap();
    assert_eq!(
        table.keys().collect::<Vec<_>>(),
        ["analyze", "calibration", "condition", "replay"]
    );
    assert_contains(&defaults, "# [condition]");
    let bad = dir.path().join("run.toml");
    std::fs::write(
        &bad,
        defaults.replace(
            "kinematics_cutoff_hz = 10.0",
            "kinematics_cutoff_hz = 600.0",
        ),
    )
    .unwrap();
    let out = dir.path().join("out");
    let run_with_bad_config = |more: &[&str]| {
        let bad = bad.to_str().unwrap();
        let base = ["run", "--dataset", "datasets/sample", "--config", bad];
        run_capture(&[&base[..], more].concat())
    };
    let (code, _, stderr) = run_with_bad_config(&["--out", out.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{stderr}");
    assert_contains(
        &stderr,
        "run.toml: [condition] kinematics_cutoff_hz = 600 Hz",
    );
    assert!(!out.exists());
    let (code, _, stderr) = run_with_bad_config(&["--condition-config", bad.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{stderr}");
    assert_contains(&stderr, "cannot be used with");
}

/// `emgpipe check` reads every trial as ingest would and writes nothing: a missing file is a
/// rejected trial (exit 2) named with its path, the readable one is listed with its rates; a
/// muscle name the model does not know is a manifest error (exit 1).
#[test]
fn check_lists_every_problem_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = repo_root().join("tests/fixtures");
    let data = dir.path().join("ceinmsrt-excerpt");
    for file in walk(&fixture.join("ceinmsrt-excerpt")) {
        let relative = file.strip_prefix(&fixture).unwrap();
        if relative.ends_with("walk45/id.sto") {
            continue;
        }
        let target = dir.path().join(relative);
        std::fs::create_dir_all(target.parent().unwrap()).unwrap();
        std::fs::copy(&file, &target).unwrap();
    }
    let manifest = dir.path().join("manifest.toml");
    let text = std::fs::read_to_string(fixture.join("ceinmsrt-excerpt.toml")).unwrap();
    std::fs::write(&manifest, &text).unwrap();
    let before = walk(dir.path()).len();
    let (code, stdout, stderr) = run_capture(&["check", "--dataset", manifest.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{stdout}{stderr}");
    assert!(
        stdout.contains("REJECTED S06/walk45") && stdout.contains("walk45/id.sto"),
        "{stdout}"
    );
    assert_contains(
        &stdout,
        "ok       S06/walk36: 5 channels × 400 samples at 100.0 Hz",
    );
    assert_contains(&stdout, "nothing was written");
    assert_eq!(walk(dir.path()).len(), before, "check wrote files");
    assert!(!data.join("ingest").exists());

    std::fs::write(
        &manifest,
        text.replace(
            "muscle = \"vastus_lateralis\"",
            "muscle = \"vastus_lateralus\"",
        ),
    )
    .unwrap();
    let (code, _, stderr) = run_capture(&["check", "--dataset", manifest.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{stderr}");
    assert_contains(
        &stderr,
        "channel vas_lat_r: unknown muscle \"vastus_lateralus\"",
    );
}
