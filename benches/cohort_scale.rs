//! Cohort scale: synthetic cohorts of 10, 25 and 100 subjects through `emgpipe run`, with wall
//! time per stage and the whole run's peak resident memory (GNU time's maximum RSS).
//!
//! ```sh
//! cargo bench --bench cohort_scale                     # 10, 25 and 100 subjects
//! EMGPIPE_SCALE_SUBJECTS=10,25 cargo bench --bench cohort_scale
//! ```
//! A cohort run takes one subject at a time through the stages, so its memory should not grow
//! with the cohort: the benchmark prints the peak RSS of the largest cohort over the smallest's
//! (the target is ≤ 1.5). Simulation is timed too but is not part of the run's time. Needs GNU
//! time at /usr/bin/time (Debian: `apt-get install time`). The cohorts go to a temporary folder
//! (about 16 MB of MCAP and 20 MB of outputs per subject) that is removed after each size.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

const EMGPIPE: &str = env!("CARGO_BIN_EXE_emgpipe");

/// Runs `emgpipe args` under GNU time; returns (stdout, wall seconds, peak RSS in MB).
fn timed(args: &[&str]) -> (String, f64, f64) {
    let report = tempfile::NamedTempFile::new().unwrap();
    let started = Instant::now();
    let output = Command::new("/usr/bin/time")
        .args(["-f", "%M", "-o", report.path().to_str().unwrap(), EMGPIPE])
        .args(args)
        .output()
        .expect("GNU time at /usr/bin/time (apt-get install time)");
    let wall = started.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "emgpipe {args:?}: {}\n{stdout}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    let kb: f64 = std::fs::read_to_string(report.path())
        .unwrap()
        .lines()
        .last()
        .and_then(|l| l.trim().parse().ok())
        .expect("GNU time's %M");
    (stdout, wall, kb / 1024.0)
}

/// `stage times: ingest 1.0 s, condition 2.0 s, …` and `merge: … in 0.3 s` of a run's summary.
fn stage_times(stdout: &str) -> String {
    let stages = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("stage times: "))
        .unwrap_or("?")
        .to_string();
    let merge = stdout
        .lines()
        .find(|l| l.starts_with("merge:"))
        .and_then(|l| l.rsplit(" in ").next())
        .unwrap_or("?");
    format!("{stages}, merge and report {merge}")
}

fn main() {
    // `cargo bench` passes --bench; a filter argument is not used.
    let sizes: Vec<usize> = std::env::var("EMGPIPE_SCALE_SUBJECTS")
        .unwrap_or_else(|_| "10,25,100".into())
        .split(',')
        .map(|s| {
            s.trim()
                .parse()
                .expect("EMGPIPE_SCALE_SUBJECTS: comma-separated counts")
        })
        .collect();
    println!(
        "cohort_scale: `emgpipe run` on synthetic cohorts (emgpipe simulate --no-truth-signals)"
    );
    println!("{}", emgpipe_io::machine::describe());
    println!(
        "threads: {} (RAYON_NUM_THREADS or the cores)",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| std::thread::available_parallelism()
            .map(|n| n.get().to_string())
            .unwrap_or_default())
    );
    let mut results = Vec::new();
    for &n in &sizes {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join(format!("cohort{n}"));
        let out = dir.path().join("out");
        let (_, simulate_s, _) = timed(&[
            "simulate",
            "--subjects",
            &n.to_string(),
            "--no-truth-signals",
            "--out",
            data.to_str().unwrap(),
        ]);
        let run = || {
            timed(&[
                "run",
                "--dataset",
                data.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
        };
        let (stdout, run_s, rss_mb) = run();
        let bytes = folder_bytes(&data);
        println!(
            "{n:>4} subjects: run {run_s:6.1} s ({:.2} s per subject), peak RSS {rss_mb:7.1} MB; simulate {simulate_s:.1} s ({:.0} MB of MCAP)\n      {}",
            run_s / n as f64,
            bytes as f64 / 1e6,
            stage_times(&stdout)
        );
        // A second run finds every stamp up to date.
        let (again, rerun_s, _) = run();
        assert!(again.contains(&format!("0 done, {n} skipped")), "{again}");
        println!("      rerun with nothing to do: {rerun_s:.1} s");
        results.push((n, run_s, rss_mb));
    }
    if let (Some(first), Some(last)) = (results.first(), results.last()) {
        if last.0 > first.0 {
            println!(
                "peak RSS at {} subjects / at {}: {:.2} (target ≤ 1.5); run time per subject {:.2} s / {:.2} s",
                last.0,
                first.0,
                last.2 / first.2,
                last.1 / last.0 as f64,
                first.1 / first.0 as f64
            );
        }
    }
}

fn folder_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        total += if path.is_dir() {
            folder_bytes(&path)
        } else {
            entry.metadata().map(|m| m.len()).unwrap_or(0)
        };
    }
    total
}
