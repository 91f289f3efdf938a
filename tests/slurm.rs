//! `emgpipe slurm` against a real Slurm: a 4-shard job array on a small cut of the sample, then
//! the merge job (`--dependency=afterok`), whose outputs must equal a single-process run's.
//!
//! It needs a running Slurm (`eval "$(scripts/slurm-local.sh start)"` as root sets it up and
//! exports SLURM_CONF). Without one it says so and passes, unless EMGPIPE_REQUIRE_SLURM=1, as in
//! `.ci/run`, which starts one: there, a missing Slurm fails the test.

mod common;
use common::*;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn slurm_is_up() -> bool {
    Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            o.status.success()
                && String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .any(|l| ["idle", "mixed", "allocated"].contains(&l.trim()))
        })
}

fn sbatch(args: &[&str]) -> String {
    let output = Command::new("sbatch").args(args).output().unwrap();
    assert!(
        output.status.success(),
        "sbatch {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).trim().to_string()
}

/// Waits until none of `jobs` is queued or running.
fn wait_for(jobs: &[&str], limit: Duration) {
    let started = Instant::now();
    loop {
        let output = Command::new("squeue")
            .args(["-h", "-o", "%i %T", "-j", &jobs.join(",")])
            .output()
            .unwrap();
        let queued = String::from_utf8_lossy(&output.stdout).trim().to_string();
        if queued.is_empty() {
            return;
        }
        assert!(
            started.elapsed() < limit,
            "jobs still queued after {limit:?}: {queued}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// The state Slurm recorded for a job (via scontrol, since no accounting database is set up).
fn exit_states(dir: &Path) -> String {
    let mut out = String::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        out += &format!(
            "== {}\n{}\n",
            path.display(),
            std::fs::read_to_string(&path).unwrap_or_default()
        );
    }
    out
}

#[test]
fn a_four_shard_array_and_its_merge_job_equal_one_process() {
    if !slurm_is_up() {
        assert!(
            std::env::var("EMGPIPE_REQUIRE_SLURM").is_err(),
            "EMGPIPE_REQUIRE_SLURM is set but no Slurm answers sinfo (SLURM_CONF={:?})",
            std::env::var("SLURM_CONF")
        );
        eprintln!("no Slurm answers sinfo: skipped (scripts/slurm-local.sh starts one)");
        return;
    }
    let data = tempfile::tempdir().unwrap();
    let dataset = small_cohort(data.path());
    let out = tempfile::tempdir().unwrap();
    let reference = out.path().join("reference");
    run_ok(&stage_args("run", &dataset, &reference, &[]));

    let root = out.path().join("slurm");
    let said = run_ok(&stage_args(
        "slurm",
        &dataset,
        &root,
        &[
            "--shards",
            "4",
            "--cpus-per-task",
            "1",
            "--time",
            "00:20:00",
        ],
    ));
    assert_contains(&said, "sbatch --parsable");
    assert_contains(&said, "--dependency=afterok:$jid");
    let array = root.join("slurm/array.sbatch");
    let merge = root.join("slurm/merge.sbatch");
    let script = std::fs::read_to_string(&array).unwrap();
    assert_contains(&script, "#SBATCH --array=0-3");
    assert_contains(&script, "--shard \"${SLURM_ARRAY_TASK_ID}/4\"");

    let array_job = sbatch(&["--parsable", array.to_str().unwrap()]);
    let merge_job = sbatch(&[
        "--parsable",
        &format!("--dependency=afterok:{array_job}"),
        merge.to_str().unwrap(),
    ]);
    wait_for(&[&array_job, &merge_job], Duration::from_secs(900));
    let logs = root.join("slurm/logs");
    let merged = std::fs::read_to_string(logs.join("merge.out")).unwrap_or_default();
    assert!(
        merged.contains("merge: 2 subjects"),
        "the merge job did not merge:\n{}",
        exit_states(&logs)
    );
    // Every shard's log: two shards had a subject, two had none.
    let shard_logs: Vec<String> = (0..4)
        .map(|i| std::fs::read_to_string(logs.join(format!("shard-{i}.out"))).unwrap())
        .collect();
    let busy = shard_logs.iter().filter(|l| l.contains("1 done")).count();
    assert_eq!(busy, 2, "{}", exit_states(&logs));

    // The outputs equal the single process's, byte for byte (the scripts and logs aside).
    std::fs::remove_dir_all(root.join("slurm")).unwrap();
    assert_same_tree(&reference, &root, "Slurm array + merge against one process");
}
