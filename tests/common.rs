//! Helpers shared by the end-to-end tests of the `emgpipe` binary.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use arrow_array::RecordBatch;
use arrow_array::{Array, Float64Array, Int64Array, StringArray};

pub fn emgpipe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_emgpipe"))
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs the binary and returns stdout, failing the test with stderr on a non-zero exit.
pub fn run_ok(args: &[&str]) -> String {
    run_expecting(args, 0)
}

/// `command --dataset <dataset> --out <out>` and then `more`: how every stage command, `run`,
/// `merge` and `slurm` start.
pub fn stage_args<'a>(
    command: &'a str,
    dataset: &'a Path,
    out: &'a Path,
    more: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        command,
        "--dataset",
        dataset.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(more);
    args
}

/// The README's main job, `emgpipe run --dataset datasets/sample`, into `out`; returns stdout.
pub fn run_sample(out: &Path) -> String {
    run_ok(&stage_args("run", Path::new("datasets/sample"), out, &[]))
}

/// Runs the binary and returns stdout, failing the test unless it exits with `code`
/// (2 = some trial or subject was rejected).
pub fn run_expecting(args: &[&str], code: i32) -> String {
    let output = emgpipe()
        .args(args)
        .current_dir(repo_root())
        .output()
        .expect("emgpipe runs");
    assert_eq!(
        output.status.code(),
        Some(code),
        "emgpipe {args:?} ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Every file below `dir`, sorted.
pub fn all_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

pub fn files_with_extension(dir: &Path, extension: &str) -> Vec<PathBuf> {
    all_files(dir)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == extension))
        .collect()
}

pub fn read_one(path: &Path) -> RecordBatch {
    let batches = emgpipe_io::read_parquet(path).unwrap();
    arrow_select::concat::concat_batches(&batches[0].schema(), &batches).unwrap()
}

/// The simulated cohort's ground truth (`ground_truth/signals`) of one trial.
pub fn ground_truth(cohort: &Path, subject: &str, trial: &str) -> RecordBatch {
    read_one(&cohort.join(format!(
        "ground_truth/signals/subject={subject}/trial={trial}.parquet"
    )))
}

/// The per-muscle columns `<prefix><muscle>` (`excitation_`, `emg_`), in `Muscle::PAPER` order.
pub fn muscle_columns(batch: &RecordBatch, prefix: &str) -> Vec<Vec<f64>> {
    emgpipe_model::Muscle::PAPER
        .iter()
        .map(|m| f64_column(batch, &format!("{prefix}{}", m.name())))
        .collect()
}

pub fn f64_column(batch: &RecordBatch, name: &str) -> Vec<f64> {
    let a = batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"));
    a.as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect()
}

pub fn i64_column(batch: &RecordBatch, name: &str) -> Vec<i64> {
    let a = batch.column_by_name(name).unwrap();
    a.as_any()
        .downcast_ref::<Int64Array>()
        .unwrap()
        .values()
        .to_vec()
}

pub fn str_column(batch: &RecordBatch, name: &str) -> Vec<String> {
    let a = batch.column_by_name(name).unwrap();
    let s = a.as_any().downcast_ref::<StringArray>().unwrap();
    (0..s.len()).map(|i| s.value(i).to_string()).collect()
}

/// A freshly simulated one-subject cohort (with ground-truth signals) and the output root of
/// `emgpipe <stage>` on it; the temporary folder lives as long as the returned guard.
pub fn simulated_cohort(seed: u64, stage: &str) -> (tempfile::TempDir, PathBuf, PathBuf, String) {
    let dir = tempfile::tempdir().unwrap();
    let cohort = dir.path().join("cohort");
    let out = dir.path().join("out");
    run_ok(&[
        "simulate",
        "--subjects",
        "1",
        "--seed",
        &seed.to_string(),
        "--out",
        cohort.to_str().unwrap(),
    ]);
    let stdout = run_ok(&stage_args(stage, &cohort, &out, &[]));
    (dir, cohort, out, stdout)
}

/// The ground-truth row of each logged encoder sample. Sample indices count from the first
/// logged message, so when the logger dropped the very first ones the truth is a few samples
/// ahead; the offset is the one that best matches the logged knee angle over the whole trial.
pub fn truth_rows(sample_index: &[i64], logged_knee: &[f64], truth_knee: &[f64]) -> Vec<usize> {
    let row = |i: i64, offset: i64| (i + offset).clamp(0, truth_knee.len() as i64 - 1) as usize;
    let error = |offset: i64| -> f64 {
        sample_index
            .iter()
            .zip(logged_knee)
            .map(|(&i, q)| (q - truth_knee[row(i, offset)]).abs())
            .sum()
    };
    let offset = (0i64..=40)
        .min_by(|a, b| error(*a).total_cmp(&error(*b)))
        .expect("a non-empty range");
    sample_index.iter().map(|&i| row(i, offset)).collect()
}

/// The sample with, per subject, its normalization trials, four calibration and two validation
/// trials of each task; the trial files are copied so a test may change them.
pub fn small_cohort(dir: &Path) -> PathBuf {
    let sample = repo_root().join("datasets/sample");
    let text = std::fs::read_to_string(sample.join("manifest.toml")).unwrap();
    let mut manifest: toml::Table = toml::from_str(&text).unwrap();
    let trials = manifest["trials"].as_array().unwrap().clone();
    let mut counts: BTreeMap<(String, String, String), usize> = BTreeMap::new();
    let mut kept = Vec::new();
    for trial in trials {
        let t = trial.as_table().unwrap();
        let field = |k: &str| t[k].as_str().unwrap().to_string();
        let (subject, role, task) = (field("subject"), field("role"), field("task"));
        let n = counts.entry((subject, role.clone(), task)).or_default();
        *n += 1;
        let keep = match role.as_str() {
            "calibration" => *n <= 4,
            "validation" => *n <= 2,
            _ => true,
        };
        if keep {
            let path = field("path");
            let to = dir.join(&path);
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            std::fs::copy(sample.join(&path), &to).unwrap();
            kept.push(trial);
        }
    }
    manifest.insert("trials".into(), toml::Value::Array(kept));
    manifest["dataset"]
        .as_table_mut()
        .unwrap()
        .insert("name".into(), "small".into());
    std::fs::write(
        dir.join("manifest.toml"),
        toml::to_string(&manifest).unwrap(),
    )
    .unwrap();
    dir.to_path_buf()
}

/// Every file under `root` and its bytes, but the lock files (empty, there to be locked).
pub fn tree(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    all_files(root)
        .into_iter()
        .filter(|p| !p.to_string_lossy().ends_with(".lock"))
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (p.strip_prefix(root).unwrap().to_path_buf(), bytes)
        })
        .collect()
}

pub fn assert_same_tree(a: &Path, b: &Path, what: &str) {
    let (ta, tb) = (tree(a), tree(b));
    let (ka, kb): (Vec<_>, Vec<_>) = (ta.keys().collect(), tb.keys().collect());
    assert_eq!(ka, kb, "{what}: different files");
    for (path, bytes) in &ta {
        assert!(bytes == &tb[path], "{what}: {} differs", path.display());
    }
}

/// Fails, showing the whole text, unless `text` contains `needle`.
#[track_caller]
pub fn assert_contains(text: &str, needle: &str) {
    assert!(text.contains(needle), "{needle:?} not in:\n{text}");
}
