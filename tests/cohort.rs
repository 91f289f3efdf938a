//! Cohort runs: subjects as the unit of work. Shards, the merge, skipping what is up to date,
//! kills at random points and two processes on one root, on a small cut of the bundled sample
//! (two subjects, fourteen trials each).

mod common;
use common::*;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Each row of a Parquet table as text (f64 by its bits, so equal text is equal bits), in file
/// order.
fn rows(path: &Path) -> Vec<String> {
    use arrow_array::{Array, BooleanArray, Float64Array, Int32Array, Int64Array, StringArray};
    let batch = read_one(path);
    let text = |c: &dyn Array, i: usize| -> String {
        if c.is_null(i) {
            return "null".into();
        }
        let any = c.as_any();
        if let Some(a) = any.downcast_ref::<Float64Array>() {
            format!("{:016x}", a.value(i).to_bits())
        } else if let Some(a) = any.downcast_ref::<Int64Array>() {
            a.value(i).to_string()
        } else if let Some(a) = any.downcast_ref::<Int32Array>() {
            a.value(i).to_string()
        } else if let Some(a) = any.downcast_ref::<StringArray>() {
            a.value(i).to_string()
        } else if let Some(a) = any.downcast_ref::<BooleanArray>() {
            a.value(i).to_string()
        } else {
            panic!("{}: a column of type {}", path.display(), c.data_type())
        }
    };
    (0..batch.num_rows())
        .map(|i| {
            batch
                .columns()
                .iter()
                .map(|c| text(c.as_ref(), i))
                .collect::<Vec<_>>()
                .join("|")
        })
        .collect()
}

fn run_in(args: &[&str]) -> String {
    run_ok(args)
}

/// `emgpipe run --dataset … --out …`, to spawn.
fn run_command(dataset: &Path, root: &Path) -> Command {
    let mut command = emgpipe();
    command
        .args(stage_args("run", dataset, root, &[]))
        .current_dir(repo_root());
    command
}

fn cohort_run(dataset: &Path, root: &Path, extra: &[&str]) -> String {
    run_in(&stage_args("run", dataset, root, extra))
}

/// The subject lines of a run: `S01` → the stages it did and skipped.
fn subject_lines(stdout: &str) -> BTreeMap<String, String> {
    stdout
        .lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let (id, rest) = l.split_once(": ")?;
            (id.starts_with('S') && id.len() == 3).then(|| (id.to_string(), rest.to_string()))
        })
        .collect()
}

/// The small cohort in a temporary folder (kept alive by the first value) and an empty
/// temporary output folder.
fn cohort_dirs() -> (tempfile::TempDir, PathBuf, tempfile::TempDir) {
    let data = tempfile::tempdir().unwrap();
    let dataset = small_cohort(data.path());
    (data, dataset, tempfile::tempdir().unwrap())
}

#[test]
fn shards_then_merge_equal_one_process_and_the_stage_by_stage_run() {
    let (_data, dataset, out) = cohort_dirs();
    let whole = out.path().join("whole");
    let sharded = out.path().join("sharded");
    let staged = out.path().join("staged");

    let stdout = cohort_run(&dataset, &whole, &[]);
    assert_contains(&stdout, "2 done, 0 skipped");
    assert!(whole.join("report/index.html").exists(), "{stdout}");

    // Three shards of two subjects: one has nothing to do; none merges on its own.
    for shard in ["0/3", "1/3", "2/3"] {
        let stdout = cohort_run(&dataset, &sharded, &["--shard", shard]);
        assert_contains(&stdout, "emgpipe merge");
    }
    assert!(!sharded.join("calibrate").exists());
    let merged = run_in(&stage_args("merge", &dataset, &sharded, &[]));
    assert_contains(&merged, "merge: 2 subjects");
    assert_same_tree(&whole, &sharded, "three shards + merge against one process");

    // The stage commands on the whole root, as before cohort runs: the same values in every
    // table (the provenance differs: its inputs are the cohort's files, not the subjects').
    let d = dataset.to_str().unwrap();
    let s = staged.to_str().unwrap();
    for stage in [
        "ingest",
        "condition",
        "calibrate",
        "validate",
        "replay",
        "analyze",
        "report",
    ] {
        run_in(&[stage, "--dataset", d, "--out", s]);
    }
    let mut compared = 0;
    for file in files_with_extension(&staged, "parquet") {
        let relative = file.strip_prefix(&staged).unwrap();
        let other = whole.join(relative);
        assert!(
            other.exists(),
            "the cohort run lacks {}",
            relative.display()
        );
        let (mut a, mut b) = (rows(&file), rows(&other));
        // A cohort table's rows come subject by subject; a single process's in manifest or
        // plan order. Per-trial tables keep their order.
        if relative.components().count() == 2 {
            a.sort();
            b.sort();
        }
        assert_eq!(a, b, "{}", relative.display());
        compared += 1;
    }
    assert!(compared > 50, "only {compared} tables compared");
    let cohort_tables: Vec<_> = files_with_extension(&whole, "parquet")
        .into_iter()
        .filter(|p| !p.starts_with(whole.join("subjects")))
        .collect();
    assert_eq!(
        cohort_tables.len(),
        compared,
        "the cohort run wrote tables the stage-by-stage run did not"
    );
}

#[test]
fn a_rerun_skips_and_a_change_redoes_exactly_what_depends_on_it() {
    let (_data, dataset, out) = cohort_dirs();
    let root = out.path().join("root");
    cohort_run(&dataset, &root, &[]);
    let before = tree(&root);

    let again = cohort_run(&dataset, &root, &[]);
    assert_contains(&again, "0 done, 2 skipped");
    assert_contains(&again, "merge: up to date");
    for (id, line) in subject_lines(&again) {
        assert!(line.starts_with("skipped (up to date)"), "{id}: {line}");
    }
    assert!(before == tree(&root), "a skipping rerun changed files");

    // A replay setting: only replay is redone, for every subject.
    let config = out.path().join("replay.toml");
    std::fs::write(&config, "max_series = 150\n").unwrap();
    let replayed = cohort_run(
        &dataset,
        &root,
        &["--replay-config", config.to_str().unwrap()],
    );
    for (id, line) in subject_lines(&replayed) {
        for stage in ["ingest", "condition", "calibrate", "validate"] {
            assert!(line.contains(&format!("{stage} skipped")), "{id}: {line}");
        }
        assert!(
            line.contains("replay ") && !line.contains("replay skipped"),
            "{id}: {line}"
        );
    }

    // One input file of S02 changes: S02 is redone from ingest on, S01 not at all.
    let manifest = std::fs::read_to_string(dataset.join("manifest.toml")).unwrap();
    let s02: Vec<&str> = manifest
        .lines()
        .filter_map(|l| l.strip_prefix("path = \"S02/"))
        .map(|l| l.trim_end_matches('"'))
        .collect();
    let (a, b) = (
        dataset.join("S02").join(s02[0]),
        dataset.join("S02").join(s02[1]),
    );
    std::fs::copy(&b, &a).unwrap();
    let replay = ["--replay-config", config.to_str().unwrap()];
    let touched = cohort_run(&dataset, &root, &replay);
    let lines = subject_lines(&touched);
    assert!(
        lines["S01"].starts_with("skipped (up to date)"),
        "{touched}"
    );
    assert!(
        lines["S02"].starts_with("done")
            && lines["S02"].contains("ingest ")
            && !lines["S02"].contains("skipped"),
        "{touched}"
    );
    assert_contains(&touched, "merge: 2 subjects");

    // --force redoes everything and gives the same bytes.
    let settled = tree(&root);
    let forced = cohort_run(&dataset, &root, &[&replay[..], &["--force"]].concat());
    assert_contains(&forced, "2 done, 0 skipped");
    assert!(settled == tree(&root), "--force changed bytes");
}

/// A small pseudo-random sequence with its seed in every failure message.
fn next(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state >> 33
}

#[test]
fn a_kill_at_random_points_then_a_rerun_gives_the_uninterrupted_bytes() {
    let (_data, dataset, out) = cohort_dirs();
    let reference = out.path().join("reference");
    let started = Instant::now();
    cohort_run(&dataset, &reference, &[]);
    let full = started.elapsed();

    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let mut state = seed;
    let root = out.path().join("killed");
    let mut kills = Vec::new();
    for _ in 0..4 {
        // Anywhere in the run: early (ingest), in a stage, between subjects, in the merge.
        let at = Duration::from_millis(next(&mut state) % (full.as_millis() as u64).max(1));
        let mut child = run_command(&dataset, &root)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(at);
        let finished = child.try_wait().unwrap().is_some();
        let _ = child.kill(); // SIGKILL
        child.wait().unwrap();
        kills.push((at, finished));
    }
    let stdout = cohort_run(&dataset, &root, &[]);
    assert!(
        !tree(&root)
            .keys()
            .any(|p| p.to_string_lossy().contains(".tmp")),
        "seed {seed}, kills {kills:?}: temporary files left\n{stdout}"
    );
    assert_same_tree(&reference, &root, &format!("seed {seed}, kills {kills:?}"));
}

#[test]
fn two_runs_on_one_root_both_finish_with_the_bytes_of_one() {
    let (_data, dataset, out) = cohort_dirs();
    let reference = out.path().join("reference");
    cohort_run(&dataset, &reference, &[]);
    let root = out.path().join("shared");
    let spawn = || {
        run_command(&dataset, &root)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (first, second) = (spawn(), spawn());
    let outputs = [
        first.wait_with_output().unwrap(),
        second.wait_with_output().unwrap(),
    ];
    for o in &outputs {
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let said: String = outputs
        .iter()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .collect();
    // One of them did each subject; the other waited for it and skipped it.
    assert_contains(&said, "waiting");
    assert_same_tree(&reference, &root, "two concurrent runs against one");
}

#[test]
fn a_bad_selection_is_named_before_any_work() {
    let (_data, dataset, out) = cohort_dirs();
    let root = out.path().join("root");
    for (args, needle) in [
        (vec!["--subjects", "S01,S09"], "\"S09\" is not a subject"),
        (vec!["--shard", "2/2"], "must be below the count"),
        (vec!["--shard", "x"], "expected index/count"),
    ] {
        let full = stage_args("run", &dataset, &root, &args);
        let output = Command::new(env!("CARGO_BIN_EXE_emgpipe"))
            .args(&full)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(1), "{full:?}: {stderr}");
        assert!(stderr.contains(needle), "{full:?}: {stderr}");
        assert!(!root.exists(), "{full:?} wrote outputs");
    }
}

#[test]
fn stage_commands_on_subjects_chain_and_merge_to_the_run() {
    let (_data, dataset, out) = cohort_dirs();
    let whole = out.path().join("whole");
    let staged = out.path().join("staged");
    cohort_run(&dataset, &whole, &[]);

    let stage = |command: &str, subjects: &str, code: i32| {
        let output = emgpipe()
            .args([
                command,
                "--dataset",
                dataset.to_str().unwrap(),
                "--out",
                staged.to_str().unwrap(),
                "--subjects",
                subjects,
            ])
            .current_dir(repo_root())
            .output()
            .unwrap();
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
        assert_eq!(
            output.status.code(),
            Some(code),
            "{command} {subjects}: {said}"
        );
        said
    };

    // A stage whose upstream a subject lacks fails that subject, naming the command to run.
    stage("ingest", "S01", 0);
    let said = stage("condition", "S01,S02", 2);
    assert_contains(&said, "run `emgpipe ingest --subjects S02`");
    assert!(
        staged.join("subjects/subject=S01/condition").is_dir(),
        "{said}"
    );
    assert!(
        !staged.join("subjects/subject=S02/condition").exists(),
        "{said}"
    );

    // Done again, a stage that is up to date is skipped; the rest chain from the stamps.
    let said = stage("ingest", "S01,S02", 0);
    assert_contains(&said, "S01: skipped (up to date)");
    for command in ["condition", "calibrate", "validate", "replay"] {
        stage(command, "S01,S02", 0);
    }
    assert!(
        !staged.join("report").exists(),
        "a stage command merged on its own"
    );
    run_ok(&stage_args("merge", &dataset, &staged, &[]));
    assert_same_tree(
        &whole,
        &staged,
        "stage commands on subjects then merge against run",
    );
}
