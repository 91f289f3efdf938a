//! `emgpipe analyze`: its tables, the papers' headline numbers beside ours, and a bad setting.

mod common;
use common::*;
use std::path::PathBuf;

fn bool_column(batch: &arrow_array::RecordBatch, name: &str) -> Vec<bool> {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_any()
        .downcast_ref::<arrow_array::BooleanArray>()
        .unwrap()
        .iter()
        .map(|v| v.unwrap())
        .collect()
}

#[test]
fn analyze_writes_its_tables_and_reproduces_simulation_1() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("root");
    let stdout = run_ok(&["analyze", "--out", out.to_str().unwrap()]);
    assert_contains(&stdout, "analysis tables:");
    // Every analysis table that schemas/ documents is written (seven of them).
    let tables: Vec<&str> = emgpipe_io::schema::SCHEMA_FILES
        .iter()
        .map(|(name, _)| *name)
        .filter(|name| name.starts_with("analysis_"))
        .collect();
    assert_eq!(tables.len(), 7, "{tables:?}");
    for table in tables {
        assert!(
            out.join(format!("analyze/{table}.parquet")).exists(),
            "{table}"
        );
    }

    // Paper 000 §6.3 claims [1, 1000] N·m/rad; with Eq. 30's gravity and Eq. 32's damping each
    // vertex is stable, yet a periodic switch grows and the SDP finds no common P.
    let s = read_one(&out.join("analyze/analysis_stability.parquet"));
    let (gravity, damping) = (str_column(&s, "gravity"), str_column(&s, "damping_sign"));
    let row = (0..s.num_rows())
        .find(|&i| gravity[i] == "as_printed" && damping[i] == "eq32")
        .expect("the as-printed reading");
    assert!(!bool_column(&s, "feasible")[row]);
    assert!(bool_column(&s, "infeasibility_certificate")[row]);
    assert!(f64_column(&s, "max_vertex_real_part")[row] < 0.0);
    assert!(f64_column(&s, "switching_spectral_radius")[row] > 1.0);
    let largest = f64_column(&s, "largest_stable_max_nm_per_rad")[row];
    assert!(largest > 1.0 && largest < 1000.0, "{largest}");

    // Paper 001 Simulation I: α = 1.078, β = 0.024 s, A = 0.43, under complex repeated Δ.
    let d = read_one(&out.join("analyze/analysis_design.parquet"));
    let (case, reading) = (str_column(&d, "case"), str_column(&d, "reading"));
    let row = (0..d.num_rows())
        .find(|&i| case[i] == "simulation_1" && reading[i] == "complex_repeated")
        .expect("simulation_1 under complex repeated Δ");
    let (alpha, beta, a) = (
        f64_column(&d, "alpha")[row],
        f64_column(&d, "beta_s")[row],
        f64_column(&d, "mean_assistance")[row],
    );
    assert!((alpha - 1.078).abs() < 0.01, "α = {alpha}");
    assert!((beta - 0.024).abs() < 0.001, "β = {beta}");
    assert!((a - 0.43).abs() < 0.005, "A = {a}");
    // The paper's own gains under that reading: the replay's A(20 rad/s) = 0.420, feasible.
    assert!((f64_column(&d, "mean_assistance_at_published")[row] - 0.4203).abs() < 1e-4);
}

/// `emgpipe analyze --out <root> --config run.toml` with `config` as the run file, in a fresh
/// temporary folder (returned, to keep it) holding both; the root is not made beforehand.
fn analyze_with(config: &str) -> (tempfile::TempDir, PathBuf, std::process::Output) {
    let dir = tempfile::tempdir().unwrap();
    let run_file = dir.path().join("run.toml");
    std::fs::write(&run_file, config).unwrap();
    let out = dir.path().join("root");
    let output = emgpipe()
        .arg("analyze")
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&run_file)
        .current_dir(repo_root())
        .output()
        .unwrap();
    (dir, out, output)
}

#[test]
fn a_bad_analysis_setting_is_named_before_any_work() {
    let (_dir, out, output) = analyze_with(
        "[analyze.tele_impedance]\nomega_points = 3\n[analyze.ofac]\nenabled = true\n",
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert_contains(
        &stderr,
        "analyze.tele_impedance.omega_points must be ≥ 10, got 3",
    );
    assert!(!out.exists(), "a bad setting wrote outputs");
}

/// The motor-side reading (Eq. 20's N·τ_m) makes the vertices stiff enough that e^{A·T}
/// overflows at long dwell times; the analysis still finishes and says what it found.
#[test]
fn the_motor_side_gain_reading_finishes() {
    let (_dir, out, output) = analyze_with(
        "[analyze.tele_impedance]\ngain_side = \"motor\"\n[analyze.ofac]\nenabled = false\n",
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_contains(
        &stdout,
        "gravity as_printed, damping eq32): not quadratically stable",
    );
    let s = read_one(&out.join("analyze/analysis_stability.parquet"));
    assert!(str_column(&s, "gain_side").iter().all(|g| g == "motor"));
}

/// `vswing.gains = "designed"`: the cohort's VSwing replay runs the optimum the analysis wrote
/// (Simulation I under complex repeated Δ, not the configured 1.078, 0.024 s), records the
/// design table among its inputs, and a replay whose root has no analysis says what to run.
#[test]
fn the_vswing_replay_takes_the_designed_gains() {
    let (dir, cohort, out, _) = simulated_cohort(3, "run");
    let config = dir.path().join("designed.toml");
    std::fs::write(
        &config,
        "[replay.vswing]\ngains = \"designed\"\ndesign_case = \"simulation_1\"\n\
         design_reading = \"complex_repeated\"\nmodels = [\"linear\"]\n",
    )
    .unwrap();
    let (cohort, out, config) = (
        cohort.to_str().unwrap(),
        out.to_str().unwrap(),
        config.to_str().unwrap(),
    );
    run_ok(&[
        "merge",
        "--dataset",
        cohort,
        "--out",
        out,
        "--config",
        config,
        "--force",
    ]);
    let out = std::path::Path::new(out);
    let d = read_one(&out.join("analyze/analysis_design.parquet"));
    let (case, reading) = (str_column(&d, "case"), str_column(&d, "reading"));
    let row = (0..d.num_rows())
        .find(|&i| case[i] == "simulation_1" && reading[i] == "complex_repeated")
        .unwrap();
    let (alpha, beta) = (f64_column(&d, "alpha")[row], f64_column(&d, "beta_s")[row]);
    assert!(
        (alpha - 1.078).abs() > 1e-4,
        "{alpha}: the optimum, not the paper's print"
    );

    let summary_path = out.join("replay/replay_summary.parquet");
    let s = read_one(&summary_path);
    let (study, controller) = (str_column(&s, "study"), str_column(&s, "controller"));
    let ofac: Vec<usize> = (0..s.num_rows())
        .filter(|&i| study[i] == "vswing" && controller[i] == "ofac")
        .collect();
    assert_eq!(ofac.len(), 1, "one model, one (α, β)");
    assert_eq!(f64_column(&s, "alpha")[ofac[0]], alpha);
    assert_eq!(f64_column(&s, "beta_s")[ofac[0]], beta);
    // The run's series keeps the replay's own provenance (the merged summary names its parts).
    let run_id = &str_column(&s, "run_id")[ofac[0]];
    let series = out.join(format!("replay/series/run={run_id}.parquet"));
    let kv = emgpipe_io::read_parquet_metadata(&series).unwrap();
    let inputs = &kv.iter().find(|(k, _)| k == "emgpipe.inputs").unwrap().1;
    assert!(
        inputs.contains("\"analyze/analysis_design.parquet\""),
        "the design table is an input of the replay: {inputs}"
    );
    let config = &kv.iter().find(|(k, _)| k == "emgpipe.config").unwrap().1;
    assert_contains(config, "\"gains\":\"designed\"");

    // `emgpipe replay` with a run file's [vswing] section: its exit code and stderr.
    let replay_config = dir.path().join("replay.toml");
    let replay = |vswing: &str| {
        std::fs::write(&replay_config, format!("[vswing]\n{vswing}")).unwrap();
        let output = emgpipe()
            .args(["replay", "--dataset", cohort, "--out"])
            .arg(out)
            .arg("--replay-config")
            .arg(&replay_config)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        (output.status.code(), stderr)
    };

    // A root whose analysis is gone: the missing file and the command that makes it.
    std::fs::remove_dir_all(out.join("analyze")).unwrap();
    let (code, stderr) = replay("gains = \"designed\"\nmodels = [\"linear\"]\n");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("analysis_design.parquet") && stderr.contains("emgpipe analyze"),
        "{stderr}"
    );

    // Simulation II has no feasible design: no gain to replay, and the error says which case.
    run_ok(&["analyze", "--out", out.to_str().unwrap()]);
    let (code, stderr) =
        replay("gains = \"designed\"\ndesign_case = \"simulation_2\"\nmodels = [\"linear\"]\n");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("\"simulation_2\"") && stderr.contains("found no (α, β)"),
        "{stderr}"
    );
}
