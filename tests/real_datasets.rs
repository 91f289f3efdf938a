//! The real datasets: the committed excerpts (`tests/fixtures/`) always, the full data sets in
//! `../shared/datasets` when present (skipped with a message otherwise).

mod common;
use common::*;

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use emgpipe_io::{OutputLayout, Stage};

fn shared(dataset: &str) -> Option<PathBuf> {
    let path = repo_root().join("../shared/datasets").join(dataset);
    if path.is_dir() {
        Some(path)
    } else {
        eprintln!(
            "SKIPPED: {} is absent; the real-data check of {dataset} did not run",
            path.display()
        );
        None
    }
}

/// [`shared`], with a fresh output folder for the test's run.
fn shared_with_output(dataset: &str) -> Option<(PathBuf, tempfile::TempDir)> {
    Some((shared(dataset)?, tempfile::tempdir().unwrap()))
}

/// Runs the binary and returns stdout; the exit status must follow the verdicts the run wrote
/// (`validate/validation_summary.parquet` under `--out`): 0 when every subject's model beats
/// the baseline and the nominal model, 2 (and a loud line per subject) when one does not.
fn run_judged(args: &[&str]) -> String {
    let output = emgpipe()
        .args(args)
        .current_dir(repo_root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    let out = args
        .iter()
        .position(|a| *a == "--out")
        .map(|i| args[i + 1])
        .unwrap();
    let summary = read_one(&Path::new(out).join("validate/validation_summary.parquet"));
    let levels = str_column(&summary, "level");
    let verdicts = str_column(&summary, "verdict");
    let poor = levels
        .iter()
        .zip(&verdicts)
        .filter(|(l, v)| *l == "subject" && *v != "beats_both")
        .count();
    assert_eq!(
        output.status.code(),
        Some(if poor == 0 { 0 } else { 2 }),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    if poor > 0 {
        assert_contains(&stdout, "NOT USABLE");
    }
    stdout
}

/// The numeric column `label` of an OpenSim storage file, parsed independently of the project's
/// reader (split on tabs after `endheader`).
fn storage_column(path: &Path, label: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines().skip_while(|l| l.trim() != "endheader").skip(1);
    let labels: Vec<&str> = lines.next().unwrap().split('\t').map(str::trim).collect();
    let c = labels.iter().position(|l| *l == label).unwrap();
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split('\t').nth(c).unwrap().trim().parse().unwrap())
        .collect()
}

/// The four UCI muscles' normalized envelopes are all in [0, 1] (peak-over-trials normalization).
fn assert_uci_envelopes_in_unit_range(conditioned: &arrow_array::RecordBatch, what: &str) {
    for m in [
        "rectus_femoris",
        "biceps_femoris",
        "vastus_medialis",
        "semitendinosus",
    ] {
        let u = f64_column(conditioned, &format!("emg_{m}"));
        assert!(u.iter().all(|v| (0.0..=1.0).contains(v)), "{what} {m}");
    }
}

fn trial_table(root: &Path, stage: Stage, table: &str, subject: &str, trial: &str) -> PathBuf {
    OutputLayout::new(root).trial_table_path(stage, table, subject, trial)
}

/// One trial's `condition/conditioned` table under `root`.
fn conditioned(root: &Path, subject: &str, trial: &str) -> RecordBatch {
    read_one(&trial_table(
        root,
        Stage::Condition,
        "conditioned",
        subject,
        trial,
    ))
}

#[test]
fn ceinms_excerpt_keeps_its_values_conventions_and_declared_normalization() {
    let out = tempfile::tempdir().unwrap();
    let root = out.path();
    run_judged(&stage_args(
        "run",
        Path::new("tests/fixtures/ceinmsrt-excerpt.toml"),
        root,
        &[],
    ));
    let data = repo_root().join("tests/fixtures/ceinmsrt-excerpt/data/walk36");
    let knee_deg = storage_column(&data.join("ik.sto"), "knee_angle_r");
    let moment = storage_column(&data.join("id.sto"), "knee_angle_r_moment");
    let semimem = storage_column(&data.join("emgFilt.sto"), "semimem_r");
    let rect_fem = storage_column(&data.join("emgFilt.sto"), "rect_fem_r");

    let c = conditioned(root, "S06", "walk36");
    let q = f64_column(&c, "knee_angle_rad");
    let tau = f64_column(&c, "human_torque_nm");
    assert_eq!(q.len(), knee_deg.len());
    for k in 0..q.len() {
        // OpenSim flexion is negative and its moment extension-positive: both flip.
        assert!((q[k] + knee_deg[k].to_radians()).abs() < 1e-15, "row {k}");
        assert_eq!(tau[k], -moment[k], "row {k}");
    }
    // Envelopes pass through unfiltered (negative source values clamped at 0), semitendinosus
    // driven by the semimembranosus channel.
    let sm = f64_column(&c, "emg_semimembranosus");
    let st = f64_column(&c, "emg_semitendinosus");
    let rf = f64_column(&c, "emg_rectus_femoris");
    for k in 0..sm.len() {
        assert_eq!(sm[k], semimem[k].max(0.0));
        assert_eq!(st[k], sm[k]);
        assert_eq!(rf[k], rect_fem[k].max(0.0));
    }
    // The MuscleAnalysis geometry lands on the encoder clock unchanged; units the manifest
    // does not map stay null.
    let lmt = storage_column(&data.join("walk36_MuscleAnalysis_Length.sto"), "rect_fem_r");
    let arm = storage_column(
        &data.join("walk36_MuscleAnalysis_MomentArm_knee_angle_r.sto"),
        "semiten_r",
    );
    assert_eq!(f64_column(&c, "mtu_length_rectus_femoris_m"), lmt);
    assert_eq!(f64_column(&c, "knee_moment_arm_semitendinosus_m"), arm);
    assert!(f64_column(&c, "mtu_length_vastus_intermedius_m")
        .iter()
        .all(|v| v.is_nan()));
    // At nominal the model's length and moment arm are OpenSim's, frame by frame: the offset
    // calibration adds to Eq. 6's nominal quadratic is the measurement minus that quadratic.
    let nominal = emgpipe_model::ParameterSet::gait2392();
    let muscles = nominal.muscles();
    let inputs = emgpipe_calibrate::read_trial_inputs(
        &trial_table(root, Stage::Condition, "conditioned", "S06", "walk36"),
        "walk36",
        &muscles,
        1.0,
    )
    .unwrap();
    let geometry = emgpipe_calibrate::timing::UnitGeometry::of(&nominal, &muscles);
    let rf = muscles
        .iter()
        .position(|m| *m == emgpipe_model::Muscle::RectusFemoris)
        .unwrap();
    for k in (0..q.len()).step_by(37) {
        let offsets = emgpipe_calibrate::timing::offsets_at(&inputs, &geometry, k);
        let knee = &geometry[rf].nominal_knee;
        let length = knee.length_m(q[k]) + offsets[rf].length_m;
        let r = knee.moment_arm_m(q[k]) + offsets[rf].moment_arm_m;
        assert!(
            (length - lmt[k]).abs() < 1e-15,
            "row {k}: {length} vs {}",
            lmt[k]
        );
        let r_file = storage_column(
            &data.join("walk36_MuscleAnalysis_MomentArm_knee_angle_r.sto"),
            "rect_fem_r",
        )[k];
        assert!((r - r_file).abs() < 1e-15, "row {k}: {r} vs {r_file}");
    }
    let norm = read_one(&root.join("condition/normalization.parquet"));
    let methods = str_column(&norm, "method");
    assert_eq!(methods.len(), 6);
    assert!(methods.iter().all(|m| m == "declared"), "{methods:?}");
    assert_eq!(f64_column(&norm, "divisor_v"), vec![1.0; 6]);
    // Calibrated on walk36, validated on walk45.
    let metrics = read_one(&root.join("validate/validation_metrics.parquet"));
    assert_eq!(str_column(&metrics, "trial_id"), ["walk45"]);
    // The calibrated torque as OpenSim storage, in id.sto's column and sign: read back (by the
    // independent reader above) it is the validation series' model torque, sign flipped back.
    let stdout = run_ok(&stage_args(
        "export",
        Path::new("tests/fixtures/ceinmsrt-excerpt.toml"),
        root,
        &[],
    ));
    assert_contains(&stdout, "1 held-out trials as OpenSim storage");
    let sto = root.join("export/sto/S06/walk45_knee_moment.sto");
    let series = read_one(&trial_table(
        root,
        Stage::Validate,
        "series",
        "S06",
        "walk45",
    ));
    let model = f64_column(&series, "model_torque_nm");
    let written = storage_column(&sto, "knee_angle_r_moment");
    let measured = storage_column(&sto, "knee_angle_r_moment_measured");
    let id = storage_column(
        &repo_root().join("tests/fixtures/ceinmsrt-excerpt/data/walk45/id.sto"),
        "knee_angle_r_moment",
    );
    assert_eq!(written.len(), model.len());
    for k in 0..model.len() {
        assert!(
            written[k] == -model[k] || (written[k].is_nan() && model[k].is_nan()),
            "row {k}"
        );
        assert_eq!(
            measured[k], id[k],
            "row {k}: the measured column is id.sto's"
        );
    }
    assert!(root
        .join("export/mcap/conditioned/S06/walk36.mcap")
        .exists());
    let nrmse = f64_column(&metrics, "nrmse")[0];
    assert!(nrmse.is_finite() && nrmse > 0.0, "{nrmse}");
}

#[test]
fn uci_excerpt_conditions_into_envelopes_in_unit_range() {
    let out = tempfile::tempdir().unwrap();
    let root = out.path();
    let stdout = run_expecting(
        &stage_args(
            "run",
            Path::new("tests/fixtures/uci-excerpt.toml"),
            root,
            &[],
        ),
        2,
    );
    assert_contains(
        &stdout,
        "no calibration trial with a measured torque: stops here",
    );
    let report = read_one(&root.join("ingest/ingest_report.parquet"));
    let warnings = str_column(&report, "warnings");
    assert!(
        warnings[0].contains(
            "channel RF: the header declares 5681 values, the file holds 3000 (truncated?)"
        ),
        "{warnings:?}"
    );
    for (subject, trial) in [("N01", "mar"), ("N03", "pie")] {
        let c = conditioned(root, subject, trial);
        assert_uci_envelopes_in_unit_range(&c, &format!("{subject}/{trial}"));
        for m in ["vastus_lateralis", "semimembranosus"] {
            assert!(f64_column(&c, &format!("emg_{m}"))
                .iter()
                .all(|v| v.is_nan()));
        }
    }
    // 3Npie: the goniometer reads flexion negative; the manifest's per-trial sign fixes it.
    let q = f64_column(&conditioned(root, "N03", "pie"), "knee_angle_rad");
    let max_flexion = q.iter().cloned().fold(f64::MIN, f64::max).to_degrees();
    assert!(max_flexion > 20.0, "{max_flexion}");
}

#[test]
fn ceinms_full_data_calibrates_on_one_walk_and_validates_on_the_other() {
    let Some((data, out)) = shared_with_output("ceinmsrt-lowerlimb") else {
        return;
    };
    let root = out.path();
    let stdout = run_judged(&stage_args(
        "run",
        Path::new("datasets/ceinmsrt-lowerlimb.toml"),
        root,
        &["--data-root", data.to_str().unwrap()],
    ));
    println!("{stdout}");
    // No Table 1 trials: the preset follows from the gait task.
    assert_contains(&stdout, "calibration preset: gait (calibration tasks: gait");
    let report = read_one(&root.join("ingest/ingest_report.parquet"));
    assert_eq!(str_column(&report, "status"), ["accepted", "accepted"]);
    assert_eq!(i64_column(&report, "emg_samples"), [6097, 5904]);
    let summary = read_one(&root.join("calibrate/calibration_summary.parquet"));
    let rmse = f64_column(&summary, "rmse_nm")
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    let metrics = read_one(&root.join("validate/validation_metrics.parquet"));
    let nrmse = f64_column(&metrics, "nrmse")[0];
    let nominal = f64_column(&metrics, "nominal_nrmse")[0];
    println!("CEINMS-RT: calibration RMSE {rmse:.2} N·m on walk36; walk45 NRMSE {:.1} % (nominal {:.1} %)", 100.0 * nrmse, 100.0 * nominal);
    // The calibration must improve on the nominal model on the held-out walk.
    assert!(nrmse < nominal, "calibrated {nrmse} vs nominal {nominal}");
    assert!(root.join("report/S06.html").exists());
}

#[test]
fn uci_full_data_ingests_and_conditions_every_trial() {
    let Some((data, out)) = shared_with_output("uci-lowerlimb-semg") else {
        return;
    };
    let root = out.path();
    let data = data.to_str().unwrap();
    // One output root for every stage.
    for stage in ["ingest", "condition"] {
        run_ok(&stage_args(
            stage,
            Path::new("datasets/uci-lowerlimb.toml"),
            root,
            &["--data-root", data],
        ));
    }
    let report = read_one(&root.join("ingest/ingest_report.parquet"));
    assert!(str_column(&report, "status")
        .iter()
        .all(|s| s == "accepted"));
    let warnings = str_column(&report, "warnings");
    assert!(
        warnings[0].contains("line 5690, column FX: \"7.5V\" is not a number, read as missing"),
        "{}",
        warnings[0]
    );
    let conditioned = files_with_extension(&root.join("condition/conditioned"), "parquet");
    assert_eq!(conditioned.len(), 33);
    for path in &conditioned {
        assert_uci_envelopes_in_unit_range(&read_one(path), &path.display().to_string());
    }

    // With the default policy the one corrupt field rejects its trial, located, and only it.
    let strict = tempfile::tempdir().unwrap();
    let manifest = std::fs::read_to_string(repo_root().join("datasets/uci-lowerlimb.toml"))
        .unwrap()
        .replace("bad_fields = \"missing\"", "bad_fields = \"reject\"");
    let manifest_path = strict.path().join("uci.toml");
    std::fs::write(&manifest_path, manifest).unwrap();
    let stdout = run_expecting(
        &stage_args(
            "ingest",
            &manifest_path,
            strict.path(),
            &["--data-root", data],
        ),
        2,
    );
    assert_contains(&stdout, "rejected 1 trials:");
    assert_contains(&stdout, "N01/mar: SEMG_DB1/N_TXT/1Nmar.txt (trial mar): line 5690, column FX: \"7.5V\" is not a number");
}

/// A CSV of numbers with a header, read independently of the project's sweep reader.
fn csv_columns(path: &Path) -> std::collections::HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
    for line in lines.filter(|l| !l.trim().is_empty()) {
        for (c, v) in line.split(',').enumerate() {
            columns[c].push(v.trim().parse().unwrap());
        }
    }
    header.into_iter().zip(columns).collect()
}

/// The committed nominal gait set (made by `emgpipe nominal` from the OpenSim sweeps) against
/// OpenSim's own per-frame muscle–tendon lengths and knee moment arms over both walks, which
/// the fit never saw: every unit within 2.5 mm RMS in length and 2 mm RMS in moment arm.
#[test]
fn gait_geometry_matches_opensim_frame_by_frame_on_both_walks() {
    let Some(data) = shared("ceinmsrt-lowerlimb") else {
        return;
    };
    let set =
        emgpipe_model::ParameterSet::from_path(&repo_root().join("datasets/ceinmsrt-nominal.toml"))
            .unwrap();
    assert_eq!(set.muscle.len(), 10);
    for walk in ["walk36", "walk45"] {
        let frames = csv_columns(&data.join(format!("derived/{walk}_lmt_ma_knee.csv")));
        let ik = data.join(format!("data/{walk}/ik.sto"));
        let knee: Vec<f64> = frames["knee_angle_r_deg"]
            .iter()
            .map(|d| -d.to_radians())
            .collect();
        let hip: Vec<f64> = frames["hip_flexion_r_deg"]
            .iter()
            .map(|d| d.to_radians())
            .collect();
        let ankle: Vec<f64> = storage_column(&ik, "ankle_angle_r")
            .iter()
            .map(|d| d.to_radians())
            .collect();
        assert_eq!(
            ankle.len(),
            knee.len(),
            "{walk}: ik.sto and the derived frames"
        );
        for record in &set.muscle {
            let unit = record.unit();
            let name = record.source_name.clone().unwrap();
            let (mut length, mut arm) = (0.0, 0.0);
            for i in 0..knee.len() {
                let phi = match unit.geometry.joint {
                    Some(emgpipe_model::SecondJoint::HipFlexion) => hip[i],
                    Some(emgpipe_model::SecondJoint::AnkleAngle) => ankle[i],
                    None => 0.0,
                };
                let offset = unit.geometry.offset(knee[i], phi);
                let l = unit.parameters.length.length_m(knee[i]) + offset.length_m;
                let r = unit.parameters.length.moment_arm_m(knee[i]) + offset.moment_arm_m;
                length += (l - frames[&format!("lmt_{name}")][i]).powi(2);
                arm += (r - frames[&format!("ma_knee_{name}")][i]).powi(2);
            }
            let n = knee.len() as f64;
            let (length_mm, arm_mm) = (1e3 * (length / n).sqrt(), 1e3 * (arm / n).sqrt());
            println!("{walk} {name}: length {length_mm:.2} mm, moment arm {arm_mm:.2} mm RMS");
            assert!(length_mm <= 2.5, "{walk} {name}: length {length_mm} mm RMS");
            assert!(arm_mm <= 2.0, "{walk} {name}: moment arm {arm_mm} mm RMS");
        }
    }
}

/// The gait model (ten units, two-joint geometry, delay, the `gait` preset) on both splits:
/// below the linear baseline and at most 9.5 % NRMSE on walk45, 9 % on walk36 (measured: 9.2 %
/// and 8.5 %); at most 5 free parameters (solver columns) on a bound. The numbers are printed.
#[test]
fn gait_model_beats_the_linear_baseline_on_both_splits() {
    let Some(data) = shared("ceinmsrt-lowerlimb") else {
        return;
    };
    for (manifest, calibrated, held_out, limit) in [
        (
            "datasets/ceinmsrt-lowerlimb.toml",
            "walk36",
            "walk45",
            0.095,
        ),
        (
            "datasets/ceinmsrt-lowerlimb-reverse.toml",
            "walk45",
            "walk36",
            0.09,
        ),
    ] {
        let out = tempfile::tempdir().unwrap();
        let root = out.path();
        let stdout = run_ok(&[
            "run",
            "--dataset",
            manifest,
            "--data-root",
            data.to_str().unwrap(),
            "--nominal",
            "datasets/ceinmsrt-nominal.toml",
            "--calibration-config",
            "datasets/ceinmsrt-calibration.toml",
            "--out",
            root.to_str().unwrap(),
        ]);
        let metrics = read_one(&root.join("validate/validation_metrics.parquet"));
        let nrmse = f64_column(&metrics, "nrmse")[0];
        let baseline = f64_column(&metrics, "baseline_nrmse")[0];
        let summary = read_one(&root.join("calibrate/calibration_summary.parquet"));
        let delay = f64_column(&summary, "delay_s")[0];
        // "of N free parameters K at a bound", as the solver counts them.
        let at_bound: usize = stdout
            .split(" free parameters ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|k| k.parse().ok())
            .unwrap_or_else(|| panic!("no bound count in {stdout}"));
        println!(
            "{calibrated} → {held_out}: NRMSE {:.2} % (linear baseline {:.2} %), delay {:.0} ms, {at_bound} free parameters at a bound",
            100.0 * nrmse,
            100.0 * baseline,
            1e3 * delay
        );
        assert_contains(&stdout, "linear baseline");
        assert!(
            nrmse < baseline,
            "{calibrated} → {held_out}: {nrmse} vs baseline {baseline}"
        );
        assert!(nrmse < limit, "{calibrated} → {held_out}: {nrmse}");
        assert!(at_bound <= 5, "{at_bound} free parameters at a bound");
        if calibrated == "walk36" {
            calibrated_subject_goes_back_into_its_ceinms_file(&data, root);
        }
    }
}

/// `emgpipe ceinms-subject` on a real calibration: the subject's CEINMS file read back gives
/// CEINMS's force (maxIsometricForce × strengthCoefficient) equal to every calibrated Fmax,
/// the calibrated pennation, and the muscles that were not calibrated as they were.
fn calibrated_subject_goes_back_into_its_ceinms_file(data: &Path, root: &Path) {
    use emgpipe_model::nominal::read_ceinms_subject;
    let template = data.join("data/gait2392_simbody_marker_ankle_knee_hip_r.xml");
    let out = root.join("S06_ceinms_subject.xml");
    let calibration = root.join("calibrate/calibration_parameters.parquet");
    let stdout = run_ok(&[
        "ceinms-subject",
        "--calibration",
        calibration.to_str().unwrap(),
        "--subject",
        "S06",
        "--nominal",
        "datasets/ceinmsrt-nominal.toml",
        "--template",
        template.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_contains(&stdout, "10 calibrated units");
    let before = read_ceinms_subject(&std::fs::read_to_string(&template).unwrap(), "t").unwrap();
    let after = read_ceinms_subject(&std::fs::read_to_string(&out).unwrap(), "o").unwrap();
    assert_eq!(before.len(), after.len());
    let fitted = emgpipe_calibrate::read_fitted_parameters(&calibration).unwrap();
    let fit = &fitted["S06"];
    for (muscle, p) in fit.muscles.iter().zip(&fit.parameters) {
        let unit = format!("{}_r", muscle.gait2392_name());
        let written = after.iter().find(|m| m.name == unit).unwrap();
        let force = written.max_isometric_force_n * written.strength_coefficient;
        assert!(
            (force - p.max_isometric_force_n).abs() <= 1e-9 * force,
            "{unit}: {force} vs {}",
            p.max_isometric_force_n
        );
        assert!((written.pennation_deg.to_radians() - p.pennation_at_optimal_rad).abs() < 1e-12);
    }
    let calibrated: Vec<String> = fit
        .muscles
        .iter()
        .map(|m| format!("{}_r", m.gait2392_name()))
        .collect();
    for (b, a) in before.iter().zip(&after) {
        if !calibrated.contains(&b.name) {
            assert_eq!(b, a, "{} was not calibrated", b.name);
        }
    }
}

/// `emgpipe nominal --osim` on gait2392.osim: the OpenSim model holds the same muscle
/// properties as the CEINMS subject file made from it (forces before CEINMS's strength
/// coefficient), so the set differs from the subject-based one only in Fmax, by that
/// coefficient, and its geometry (fitted to the same sweeps) is identical.
#[test]
fn nominal_from_the_osim_model_matches_the_ceinms_subject_but_for_strength() {
    let Some((data, dir)) = shared_with_output("ceinmsrt-lowerlimb") else {
        return;
    };
    let make = |flag: &str, source: &str, out: &str| {
        let out = dir.path().join(out);
        run_ok(&[
            "nominal",
            flag,
            data.join(source).to_str().unwrap(),
            "--knee-hip-sweep",
            data.join("derived/sweep_knee_hip.csv").to_str().unwrap(),
            "--knee-ankle-sweep",
            data.join("derived/sweep_knee_ankle.csv").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        emgpipe_model::ParameterSet::from_path(&out).unwrap()
    };
    let osim = make("--osim", "model/gait2392.osim", "osim.toml");
    let xml = make(
        "--subject-xml",
        "data/gait2392_simbody_marker_ankle_knee_hip_r.xml",
        "xml.toml",
    );
    let subject = emgpipe_model::nominal::read_ceinms_subject(
        &std::fs::read_to_string(data.join("data/gait2392_simbody_marker_ankle_knee_hip_r.xml"))
            .unwrap(),
        "xml",
    )
    .unwrap();
    assert_eq!(osim.muscle.len(), 10);
    for (o, x) in osim.muscle.iter().zip(&xml.muscle) {
        assert_eq!(o.muscle, x.muscle);
        let s = subject
            .iter()
            .find(|c| Some(&c.name) == x.source_name.as_ref())
            .unwrap();
        let name = o.muscle.name();
        assert!(
            (o.max_isometric_force_n * s.strength_coefficient - x.max_isometric_force_n).abs()
                < 1e-9 * x.max_isometric_force_n,
            "{name}: {} × {} vs {}",
            o.max_isometric_force_n,
            s.strength_coefficient,
            x.max_isometric_force_n
        );
        assert!(
            (o.pennation_at_optimal_deg - x.pennation_at_optimal_deg).abs() < 1e-6,
            "{name}"
        );
        assert_eq!(o.optimal_fiber_length_m, x.optimal_fiber_length_m, "{name}");
        assert_eq!(o.tendon_slack_length_m, x.tendon_slack_length_m, "{name}");
        assert_eq!(o.length_c0_m, x.length_c0_m, "{name}");
        assert_eq!(o.geometry, x.geometry, "{name}");
    }
}

/// The gait calibration with OpenSim's own per-frame geometry (MuscleAnalysis storage files,
/// written here from the dataset's derived per-frame tables) instead of the fitted
/// polynomials: the full chain reads them, and the held-out result is not worse than the
/// polynomial run's (the polynomials are within 2.5 mm of these lengths) and is below the
/// linear baseline. Both run with the settings the gait preset's cross-validation chooses on
/// walk36, fixed; the check is that the measured geometry is no worse than the polynomials by
/// more than half a point (the numbers are printed).
#[test]
fn gait_model_with_muscle_analysis_geometry_validates_like_the_polynomial_one() {
    let Some((data, dir)) = shared_with_output("ceinmsrt-lowerlimb") else {
        return;
    };
    let root = dir.path();
    let units = [
        ("rect_fem_r", "rectus_femoris"),
        ("vas_med_r", "vastus_medialis"),
        ("vas_lat_r", "vastus_lateralis"),
        ("vas_int_r", "vastus_intermedius"),
        ("bifemlh_r", "biceps_femoris"),
        ("bifemsh_r", "biceps_femoris_short_head"),
        ("semimem_r", "semimembranosus"),
        ("semiten_r", "semitendinosus"),
        ("med_gas_r", "gastrocnemius_medialis"),
        ("lat_gas_r", "gastrocnemius_lateralis"),
    ];
    for trial in ["walk36", "walk45"] {
        let folder = root.join("data").join(trial);
        std::fs::create_dir_all(&folder).unwrap();
        for file in ["emgFilt.sto", "ik.sto", "id.sto"] {
            std::fs::copy(data.join("data").join(trial).join(file), folder.join(file)).unwrap();
        }
        let table = csv_columns(&data.join(format!("derived/{trial}_lmt_ma_knee.csv")));
        for (kind, prefix) in [("Length", "lmt_"), ("MomentArm_knee_angle_r", "ma_knee_")] {
            let time = &table["time"];
            let mut text = format!(
                "{kind}\nversion=1\nnRows={}\nnColumns={}\ninDegrees=no\nendheader\ntime",
                time.len(),
                units.len() + 1
            );
            for (unit, _) in units {
                text.push_str(&format!("\t{unit}"));
            }
            for (k, t) in time.iter().enumerate() {
                text.push_str(&format!("\n{t}"));
                for (unit, _) in units {
                    text.push_str(&format!("\t{}", table[&format!("{prefix}{unit}")][k]));
                }
            }
            text.push('\n');
            std::fs::write(
                folder.join(format!("{trial}_MuscleAnalysis_{kind}.sto")),
                text,
            )
            .unwrap();
        }
    }
    let map: Vec<String> = units
        .iter()
        .map(|(unit, muscle)| format!("{unit} = \"{muscle}\""))
        .collect();
    let manifest = std::fs::read_to_string(repo_root().join("datasets/ceinmsrt-lowerlimb.toml"))
        .unwrap()
        .replace(
            "knee_moment_sign = -1.0\n",
            &format!(
                "knee_moment_sign = -1.0\n[opensim.muscle_analysis]\nlength_file = \"{{trial}}_MuscleAnalysis_Length.sto\"\nknee_moment_arm_file = \"{{trial}}_MuscleAnalysis_MomentArm_knee_angle_r.sto\"\nunits = {{ {} }}\n",
                map.join(", ")
            ),
        );
    assert!(manifest.contains("[opensim.muscle_analysis]"));
    let manifest_path = root.join("manifest.toml");
    std::fs::write(&manifest_path, manifest).unwrap();
    // The settings the gait preset's cross-validation chooses on walk36, fixed, so that both
    // geometries are calibrated alike (and without the search's cost).
    let config = root.join("fixed.toml");
    std::fs::write(
        &config,
        "preset = \"gait\"\nc0_slack_fraction = 0.15\nactivation_dynamics = { kind = \"second_order\", c1 = -0.5, c2 = -0.5, rate_hz = 100.0 }\n[prior]\nweight = 0.1\n[selection]\nprior_weights = []\nactivation_dynamics = []\nc0_slack_fractions = []\n",
    )
    .unwrap();
    let run = |manifest: &Path, data_root: &Path, out: &Path| {
        run_ok(&stage_args(
            "run",
            manifest,
            out,
            &[
                "--data-root",
                data_root.to_str().unwrap(),
                "--nominal",
                "datasets/ceinmsrt-nominal.toml",
                "--calibration-config",
                config.to_str().unwrap(),
            ],
        ));
        let metrics = read_one(&out.join("validate/validation_metrics.parquet"));
        (
            f64_column(&metrics, "nrmse")[0],
            f64_column(&metrics, "baseline_nrmse")[0],
        )
    };
    let out = root.join("out");
    let (nrmse, baseline) = run(&manifest_path, root, &out);
    let (polynomial, _) = run(
        &repo_root().join("datasets/ceinmsrt-lowerlimb.toml"),
        &data,
        &root.join("polynomial"),
    );
    let c = conditioned(&out, "S06", "walk45");
    assert_eq!(
        f64_column(&c, "mtu_length_gastrocnemius_lateralis_m"),
        csv_columns(&data.join("derived/walk45_lmt_ma_knee.csv"))["lmt_lat_gas_r"]
    );
    // The velocities the fiber velocity needs: the hip's and each measured length's, by the
    // knee's differentiator (a 6 Hz zero-phase low-pass, then central differences), close to
    // plain central differences of these smooth 100 Hz series.
    for (series, rate) in [
        ("hip_flexion_rad", "hip_flexion_velocity_rad_per_s"),
        (
            "mtu_length_semitendinosus_m",
            "mtu_velocity_semitendinosus_m_per_s",
        ),
    ] {
        let x = f64_column(&c, series);
        let v = f64_column(&c, rate);
        let central: Vec<f64> = (1..x.len() - 1)
            .map(|k| (x[k + 1] - x[k - 1]) * 50.0)
            .collect();
        let rms = |a: &[f64]| (a.iter().map(|v| v * v).sum::<f64>() / a.len() as f64).sqrt();
        let difference: Vec<f64> = central.iter().zip(&v[1..]).map(|(a, b)| a - b).collect();
        assert!(
            rms(&difference) < 0.1 * rms(&central),
            "{rate}: RMS difference {} of {}",
            rms(&difference),
            rms(&central)
        );
    }
    println!(
        "walk36 → walk45 with MuscleAnalysis geometry: NRMSE {:.2} % (polynomials {:.2} %, linear baseline {:.2} %)",
        100.0 * nrmse,
        100.0 * polynomial,
        100.0 * baseline
    );
    assert!(nrmse < baseline, "{nrmse} vs baseline {baseline}");
    assert!(nrmse < polynomial + 0.005, "{nrmse} vs {polynomial}");

    // Deliberately wrong inputs of the same data are refused before calibration, each with the
    // field to fix, not fitted to a number.
    let refused = |manifest_text: &str, nominal: &str, name: &str| {
        let path = root.join(format!("{name}.toml"));
        std::fs::write(&path, manifest_text).unwrap();
        run_expecting(
            &stage_args(
                "run",
                &path,
                &root.join(name),
                &[
                    "--data-root",
                    root.to_str().unwrap(),
                    "--nominal",
                    nominal,
                    "--calibration-config",
                    config.to_str().unwrap(),
                ],
            ),
            2,
        )
    };
    let manifest_text = std::fs::read_to_string(&manifest_path).unwrap();
    // A flipped moment-arm sign (Eq. 9 takes magnitudes: it would fit to the same NRMSE).
    let flipped = manifest_text.replace(
        "[opensim.muscle_analysis]\n",
        "[opensim.muscle_analysis]\nmoment_arm_sign = -1.0\n",
    );
    let out = refused(&flipped, "datasets/ceinmsrt-nominal.toml", "flipped_arms");
    assert_contains(
        &out,
        "set opensim.muscle_analysis.moment_arm_sign to the opposite sign",
    );
    // Another model's tendon slack lengths beside these lengths (mixed sources).
    let nominal =
        std::fs::read_to_string(repo_root().join("datasets/ceinmsrt-nominal.toml")).unwrap();
    let mixed: String = nominal
        .lines()
        .map(|l| match l.strip_prefix("tendon_slack_length_m = ") {
            Some(v) => format!(
                "tendon_slack_length_m = {}",
                1.3 * v.parse::<f64>().unwrap()
            ),
            None => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mixed_path = root.join("mixed-nominal.toml");
    std::fs::write(&mixed_path, mixed).unwrap();
    let out = refused(&manifest_text, mixed_path.to_str().unwrap(), "mixed");
    assert_contains(&out, "normalised fibre length at the nominal parameters");
    assert_contains(&out, "are not of one model");
    // A flipped knee moment: the nominal model of this subject hardly correlates with the
    // measured moment either way (NRMSE 27.7 % with the right sign, 24.6 % flipped), so the
    // torque-sign check cannot call it here; the verdict does (exit 2, loudly).
    let out = refused(
        &manifest_text.replace("knee_moment_sign = -1.0", "knee_moment_sign = 1.0"),
        "datasets/ceinmsrt-nominal.toml",
        "flipped_moment",
    );
    assert!(
        out.contains("knee_moment_sign") || out.contains("NOT USABLE S06"),
        "{out}"
    );
    // A flipped knee angle.
    let out = refused(
        &manifest_text.replace(
            "knee_angle = { column = \"knee_angle_r\", unit = \"deg\", sign = -1.0 }",
            "knee_angle = { column = \"knee_angle_r\", unit = \"deg\", sign = 1.0 }",
        ),
        "datasets/ceinmsrt-nominal.toml",
        "flipped_knee",
    );
    assert_contains(&out, "is the knee_angle column's sign right");
}

/// Another lab's OpenSim layout from its files as distributed, with a manifest only: envelopes
/// at 1 kHz beside 100 Hz kinematics (no rate declared), inverse dynamics over a shorter span
/// than the kinematics, two strides as declared windows, and envelopes before each window kept
/// as history. No exoskeleton, so the run stops after validation; its verdict decides the exit
/// status.
#[test]
fn mrs_walking_runs_from_its_own_layout_with_windows_history_and_a_verdict() {
    let Some((data, out)) = shared_with_output("mrs-emg-walking") else {
        return;
    };
    let root = out.path();
    let args = stage_args(
        "run",
        Path::new("datasets/mrs-emg-walking.toml"),
        root,
        &["--data-root", data.to_str().unwrap()],
    );
    let output = emgpipe()
        .args(&args)
        .current_dir(repo_root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    println!("{stdout}");
    assert_contains(&stdout, "no exoskeleton in this dataset");
    assert!(!root.join("replay").exists() && !root.join("analyze").exists());

    // Stride 1: the window is the declared one, on the files' own times, after a second of
    // envelope history.
    let conditioned = conditioned(root, "MRS", "stride1");
    let time = f64_column(&conditioned, "time_s");
    let in_window = conditioned
        .column_by_name("in_window")
        .unwrap()
        .as_any()
        .downcast_ref::<arrow_array::BooleanArray>()
        .unwrap()
        .iter()
        .map(|v| v.unwrap())
        .collect::<Vec<bool>>();
    let first = in_window.iter().position(|w| *w).unwrap();
    assert_eq!(first, 100, "1 s of history at 100 Hz");
    assert!(in_window[first..].iter().all(|w| *w));
    assert!((time[first] - 1.06).abs() < 1e-9 && (time[time.len() - 1] - 2.27).abs() < 1e-9);
    let knee = f64_column(&conditioned, "knee_angle_rad");
    assert!(
        knee[..first].iter().all(|q| q.is_nan()) && knee[first..].iter().all(|q| q.is_finite())
    );
    // The envelopes are in the history too (the delay reaches into it).
    let rf = f64_column(&conditioned, "emg_rectus_femoris");
    assert!(rf.iter().all(|v| v.is_finite()));

    // Stride 2 is scored on its whole window: the model, the baseline and the nominal model on
    // the same rows.
    let metrics = read_one(&root.join("validate/validation_metrics.parquet"));
    assert_eq!(str_column(&metrics, "trial_id"), ["stride2"]);
    assert_eq!(i64_column(&metrics, "samples"), [97]);
    let summary = read_one(&root.join("validate/validation_summary.parquet"));
    let verdict = str_column(&summary, "verdict")[0].clone();
    let (nrmse, baseline) = (
        f64_column(&summary, "nrmse_mean")[0],
        f64_column(&summary, "baseline_nrmse_mean")[0],
    );
    println!(
        "mrs-emg-walking stride1 → stride2: NRMSE {:.1} %, linear baseline {:.1} %: {verdict}",
        100.0 * nrmse,
        100.0 * baseline
    );
    // The figures datasets/README.md gives (to their printed 0.1 point).
    for (value, documented) in [(nrmse, 0.390), (baseline, 0.389)] {
        assert!(
            (value - documented).abs() < 5e-4,
            "{value} vs the documented {documented}"
        );
    }
    // Not a usable model (it loses to the linear baseline, as the figures above say), and the
    // run says so loudly and exits 2.
    assert_eq!(verdict, "loses_to_baseline");
    assert_eq!(output.status.code(), Some(2), "{stdout}");
    assert_contains(&stdout, "NOT USABLE MRS");
    assert_contains(&stdout, "--accept-poor-fits");
    // The export overlays the lab's own ID_gait.sto row for row: the same times, and its
    // measured column is the source's knee_angle_l_moment in the source's sign.
    run_ok(&stage_args(
        "export",
        Path::new("datasets/mrs-emg-walking.toml"),
        root,
        &["--data-root", data.to_str().unwrap()],
    ));
    let exported = root.join("export/sto/MRS/stride2_knee_moment.sto");
    let exported_time = storage_column(&exported, "time");
    let exported_moment = storage_column(&exported, "knee_angle_l_moment_measured");
    let id_time = storage_column(&data.join("ID_gait.sto"), "time");
    let source_moment = storage_column(&data.join("ID_gait.sto"), "knee_angle_l_moment");
    let first = id_time
        .iter()
        .position(|t| (t - exported_time[0]).abs() < 1e-9)
        .unwrap();
    assert_eq!(exported_time.len(), 97);
    for k in 0..exported_time.len() {
        assert!(
            (exported_time[k] - id_time[first + k]).abs() < 1e-9,
            "row {k}"
        );
        assert!(
            (exported_moment[k] - source_moment[first + k]).abs() < 1e-6,
            "row {k}: {} vs {}",
            exported_moment[k],
            source_moment[first + k]
        );
    }

    // The reverse split from the command line, with no second manifest.
    let reverse = root.join("reverse");
    run_expecting(
        &stage_args(
            "run",
            Path::new("datasets/mrs-emg-walking.toml"),
            &reverse,
            &[
                "--data-root",
                data.to_str().unwrap(),
                "--calibrate-on",
                "stride2",
                "--validate-on",
                "stride1",
                "--accept-poor-fits",
            ],
        ),
        0,
    );
    let metrics = read_one(&reverse.join("validate/validation_metrics.parquet"));
    assert_eq!(str_column(&metrics, "trial_id"), ["stride1"]);
    let (nrmse, baseline) = (
        f64_column(&metrics, "nrmse")[0],
        f64_column(&metrics, "baseline_nrmse")[0],
    );
    println!(
        "mrs-emg-walking stride2 → stride1: NRMSE {:.1} %, linear baseline {:.1} %",
        100.0 * nrmse,
        100.0 * baseline
    );
    for (value, documented) in [(nrmse, 0.365), (baseline, 0.356)] {
        assert!(
            (value - documented).abs() < 5e-4,
            "{value} vs the documented {documented}"
        );
    }

    // The same files with the knee moment's sign flipped: refused before calibration, naming
    // the field (the nominal torque correlates −0.56 with the flipped moment).
    let manifest = std::fs::read_to_string(repo_root().join("datasets/mrs-emg-walking.toml"))
        .unwrap()
        .replace("knee_moment_sign = -1.0", "knee_moment_sign = 1.0");
    let flipped = root.join("flipped.toml");
    std::fs::write(&flipped, manifest).unwrap();
    let stdout = run_expecting(
        &stage_args(
            "run",
            &flipped,
            &root.join("flipped"),
            &["--data-root", data.to_str().unwrap()],
        ),
        2,
    );
    assert_contains(&stdout, "the nominal model's torque correlates");
    assert_contains(&stdout, "knee_moment_sign");
}
