//! What machine a benchmark ran on, in one line: the CPU model, its vector extensions, its
//! cache sizes and the kernel release. Speed differs in kind between machines (AVX-512 on
//! Intel, AVX2 only on many AMD EPYC nodes, 512 KiB or 2 MiB of L2), so every benchmark prints
//! this beside its ratios and the docs keep one table per kind. Linux only (`/proc`, `/sys`);
//! elsewhere the fields say `unknown`.

use std::fs;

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
}
