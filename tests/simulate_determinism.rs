//! `emgpipe simulate` is a pure function of its arguments, and the committed sample is exactly
//! what the generator makes.

mod common;
use common::*;

/// `emgpipe simulate <args> --out <out>`.
fn simulate(out: &std::path::Path, args: &[&str]) {
    let mut all = vec!["simulate"];
    all.extend_from_slice(args);
    all.extend(["--out", out.to_str().unwrap()]);
    run_ok(&all);
}

#[test]
fn same_seed_gives_byte_identical_outputs_and_another_seed_does_not() {
    // The dataset is named after its folder, so each run writes a folder of the same name.
    let run = |seed: &str| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("cohort");
        simulate(&out, &["--subjects", "1", "--seed", seed]);
        tree(&out)
    };
    let a = run("11");
    let b = run("11");
    let c = run("12");
    assert_eq!(
        a.len(),
        42 + 2 + 42 + 1,
        "42 MCAP files, 2 truth tables, 42 truth signal files, 1 manifest"
    );
    assert!(a == b, "two runs with the same seed differ");
    let differing = a.iter().zip(&c).filter(|(x, y)| x.1 != y.1).count();
    assert!(
        differing > 80,
        "only {differing} files changed with the seed"
    );
}

#[test]
fn the_committed_sample_is_reproduced_by_its_documented_command() {
    let sample = repo_root().join("datasets/sample");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sample");
    // The command datasets/README.md gives for the sample.
    simulate(
        &out,
        &["--subjects", "2", "--seed", "2015", "--no-truth-signals"],
    );
    let regenerated = tree(&out);
    let committed = tree(&sample);
    assert!(
        regenerated.keys().eq(committed.keys()),
        "the regenerated sample has other files than the committed one"
    );
    for ((path, new), (_, old)) in regenerated.iter().zip(&committed) {
        if path.file_name().unwrap() == "manifest.toml" {
            // The dataset name comes from the output folder name, which is the same here.
            assert_eq!(String::from_utf8_lossy(new), String::from_utf8_lossy(old));
        } else {
            assert!(
                new == old,
                "{} differs from the committed sample",
                path.display()
            );
        }
    }
}
