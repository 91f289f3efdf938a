//! How the binary reports bad input: once, naming the file, with a non-zero exit.

mod common;
use common::*;

#[test]
fn a_missing_manifest_is_named_once_with_the_os_error() {
    let out = tempfile::tempdir().unwrap();
    let output = emgpipe()
        .args([
            "condition",
            "--dataset",
            "no/such/manifest.toml",
            "--out",
            out.path().to_str().unwrap(),
        ])
        .current_dir(repo_root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no/such/manifest.toml"), "{stderr}");
    assert_eq!(stderr.matches("(os error 2)").count(), 1, "{stderr}");
}
