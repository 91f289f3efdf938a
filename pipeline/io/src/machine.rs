//! What machine a benchmark ran on, in one line: the CPU model, its vector extensions, its
//! cache sizes and the kernel release. Speed differs in kind between machines (AVX-512 on
//! Intel, AVX2 only on many AMD EPYC nodes, 512 KiB or 2 MiB of L2), so every benchmark prints
//! this beside its ratios and the docs keep one table per kind. Linux only (`/proc`, `/sys`);
//! elsewhere the fields say `unknown`. Also the benchmarks' way of running their Python peers
//! ([`python_peer`]) and of reading their `EMGPIPE_BENCH_*` settings ([`bench_setting`]).

use std::ffi::OsStr;
use std::fs;
use std::path::Path;
use std::process::Command;

/// Runs `python3 script args…` and returns its standard output. `Err` says why there is no
/// peer result, for the benchmark to print and carry on without a ratio: python3 is missing
/// (`not run (python3: …)`), or the script failed (`failed: ` and the last line of its
/// standard error, where Python puts the exception: numpy or scipy not installed, say).
pub fn python_peer<S: AsRef<OsStr>>(script: &Path, args: &[S]) -> Result<String, String> {
    match Command::new("python3").arg(script).args(args).output() {
        Ok(o) if o.status.success() => Ok(String::from_utf8_lossy(&o.stdout).into_owned()),
        Ok(o) => Err(format!(
            "failed: {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )),
        Err(e) => Err(format!("not run (python3: {e})")),
    }
}

/// The benchmark setting `name` from the environment, `default` when it is unset. A value that
/// does not parse stops the benchmark, naming the variable: a typo must not quietly measure the
/// default instead.
pub fn bench_setting<T: std::str::FromStr>(name: &str, default: T) -> T {
    setting(name, std::env::var(name).ok(), default)
}

fn setting<T: std::str::FromStr>(name: &str, value: Option<String>, default: T) -> T {
    match value {
        Some(text) => text
            .parse()
            .unwrap_or_else(|_| panic!("{name}={text:?} does not parse")),
        None => default,
    }
}

/// `cpu: AMD EPYC (avx2 fma) · L1d 32 KiB, L2 512 KiB, L3 32 MiB · kernel 6.8.0`.
pub fn describe() -> String {
    format!(
        "cpu: {} ({}) · {} · kernel {}",
        cpu_model(),
        vector_extensions(),
        caches(),
        kernel_release()
    )
}

fn cpu_model() -> String {
    cpuinfo_field("model name").unwrap_or_else(|| "unknown".into())
}

/// The extensions that decide which kernels run: `avx512f`, `avx2`, `fma`, `neon`/`asimd`.
fn vector_extensions() -> String {
    let flags = cpuinfo_field("flags")
        .or_else(|| cpuinfo_field("Features"))
        .unwrap_or_default();
    let wanted = ["avx512f", "avx2", "fma", "asimd"];
    let present: Vec<&str> = wanted
        .into_iter()
        .filter(|w| flags.split_whitespace().any(|f| f == *w))
        .collect();
    if present.is_empty() {
        "no vector extensions listed".into()
    } else {
        present.join(" ")
    }
}

fn cpuinfo_field(name: &str) -> Option<String> {
    let text = fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines().find_map(|line| {
        let (key, value) = line.split_once(':')?;
        (key.trim() == name).then(|| value.trim().to_string())
    })
}

/// The data and unified caches of CPU 0, per core as the kernel reports them.
fn caches() -> String {
    let mut found = Vec::new();
    for index in 0..8 {
        let dir = format!("/sys/devices/system/cpu/cpu0/cache/index{index}");
        let read = |f: &str| fs::read_to_string(format!("{dir}/{f}")).map(|s| s.trim().to_string());
        let (Ok(level), Ok(kind), Ok(size)) = (read("level"), read("type"), read("size")) else {
            break;
        };
        if kind == "Instruction" {
            continue;
        }
        let suffix = if kind == "Data" { "d" } else { "" };
        found.push(format!("L{level}{suffix} {}", size.replace('K', " KiB")));
    }
    if found.is_empty() {
        "caches unknown".into()
    } else {
        found.join(", ")
    }
}

fn kernel_release() -> String {
    fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_bench_setting_is_its_default_unset_and_its_value_set() {
        assert_eq!(super::setting("N", None, 7usize), 7);
        assert_eq!(super::setting("N", Some("12".into()), 7usize), 12);
        let bad = std::panic::catch_unwind(|| super::setting("N", Some("twelve".into()), 7usize));
        assert_eq!(
            bad.unwrap_err()
                .downcast_ref::<String>()
                .map(String::as_str),
            Some("N=\"twelve\" does not parse")
        );
    }

    #[test]
    fn the_description_names_every_field() {
        let line = super::describe();
        for field in ["cpu: ", " · ", "kernel "] {
            assert!(line.contains(field), "{line}");
        }
        if cfg!(target_os = "linux") {
            assert!(!line.contains("cpu: unknown"), "{line}");
            assert!(line.contains("L1d "), "{line}");
        }
    }

    /// The peer's output on success, and on a failing script the exception's line (CI has
    /// python3; where it is missing the answer must say so instead).
    #[test]
    fn a_python_peer_gives_its_output_or_the_reason_it_has_none() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.py");
        let bad = dir.path().join("bad.py");
        std::fs::write(&good, "import sys\nprint('peer', sys.argv[1])\n").unwrap();
        std::fs::write(&bad, "raise ValueError('no scipy here')\n").unwrap();
        match super::python_peer(&good, &["42"]) {
            Ok(text) => {
                assert_eq!(text, "peer 42\n");
                assert_eq!(
                    super::python_peer(&bad, &[] as &[&str]),
                    Err("failed: ValueError: no scipy here".into())
                );
            }
            Err(why) => assert!(why.starts_with("not run (python3: "), "{why}"),
        }
    }
}
