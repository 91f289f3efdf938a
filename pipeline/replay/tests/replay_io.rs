//! The replay stage's I/O edge: recorded trials from `validate/series`, a bad one rejected with
//! its reason while the rest run, tables written to their schemas.

use std::path::Path;

use emgpipe_io::columns::TableColumns;
use emgpipe_io::{write_parquet, Provenance, TableBuilder};
use emgpipe_replay::{replay_dataset, ReplayConfig};

fn write_series(root: &Path, subject: &str, trial: &str, torque: Vec<Option<f64>>) {
    let n = torque.len();
    let time: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
    let angle: Vec<f64> = time.iter().map(|t| 1.2 - 0.4 * t).collect();
    let sti: Vec<Option<f64>> = (0..n).map(|k| Some(10.0 + (k % 50) as f64)).collect();
    let mut b = TableBuilder::new("validation_series")
        .utf8_repeat("subject_id", subject, n)
        .utf8_repeat("trial_id", trial, n)
        .f64("time_s", time)
        .f64("knee_angle_rad", angle)
        .opt_f64("measured_torque_nm", vec![None; n])
        .opt_f64("model_torque_nm", torque)
        .opt_f64("nominal_model_torque_nm", vec![None; n])
        .opt_f64("stiffness_trend_index_nm", sti)
        .opt_f64("baseline_torque_nm", vec![None; n]);
    for m in emgpipe_model::Muscle::KNOWN {
        b = b.opt_f64(&format!("emg_{}", m.name()), vec![Some(0.1); n]);
    }
    let path = root
        .join("validate/series")
        .join(format!("subject={subject}"))
        .join(format!("trial={trial}.parquet"));
    write_parquet(
        &path,
        &[b.finish().unwrap()],
        &Provenance::new("validate", serde_json::json!({})),
    )
    .unwrap();
}

#[test]
fn recorded_trials_replay_and_a_bad_one_is_rejected_with_its_sample() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    write_series(
        root,
        "S01",
        "T01",
        (0..1500)
            .map(|k| Some(-20.0 * (k as f64 * 2e-3).sin()))
            .collect(),
    );
    let mut broken: Vec<Option<f64>> = vec![Some(-5.0); 1500];
    broken[700] = None;
    write_series(root, "S01", "T03", broken);
    // A previous sweep's series must not survive beside this one's.
    let stale = root.join("replay/series/run=old_sweep.parquet");
    std::fs::create_dir_all(stale.parent().unwrap()).unwrap();
    std::fs::write(&stale, b"old").unwrap();
    let mut config = ReplayConfig::default();
    config.sit_to_stand.enabled = false;
    config.vswing.enabled = false;
    let summary =
        replay_dataset(&emgpipe_io::OutputLayout::new(root), &config, &|_, _| {}).unwrap();
    assert!(!stale.exists(), "a stale series file survived");
    assert_eq!(summary.rejected.len(), 1);
    let reason = &summary.rejected[0].reason;
    assert!(
        summary.rejected[0].path.contains("trial=T03"),
        "{:?}",
        summary.rejected
    );
    assert!(
        reason.contains("model_torque_nm") && reason.contains("sample 700"),
        "{reason}"
    );
    // The good trial ran with every controller.
    assert_eq!(summary.runs.len(), 4);
    assert!(summary
        .runs
        .iter()
        .all(|r| r.trial_id.as_deref() == Some("T01")));
    let table = TableColumns::read(&root.join("replay/replay_summary.parquet")).unwrap();
    let controllers = table.text("controller").unwrap();
    assert_eq!(controllers.len(), 4);
    // Series files follow the schema and carry the controller's references.
    let ti = summary
        .runs
        .iter()
        .find(|r| r.controller == emgpipe_replay::controller::ControllerKind::TeleImpedance)
        .unwrap();
    let series = TableColumns::read(
        &root
            .join("replay/series")
            .join(format!("run={}.parquet", ti.run_id)),
    )
    .unwrap();
    let k_ref = series.f64("stiffness_reference_nm_per_rad").unwrap();
    assert_eq!(
        k_ref.len(),
        1500,
        "one row per controller step over the 1.499 s recording"
    );
    // The STI extremes are the subject's own (10 and 59): K_ref spans K_min..K_max.
    let (lo, hi) = k_ref
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    assert!(lo.abs() < 1e-12 && (hi - 60.0).abs() < 1e-9, "{lo} {hi}");
    let stroke = series.f64("actuator_stroke_m").unwrap();
    assert!(
        stroke.iter().all(|v| v.is_nan()),
        "VSwing columns are null here"
    );
}
