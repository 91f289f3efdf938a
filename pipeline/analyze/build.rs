//! Links the system OpenBLAS, whose BLAS and LAPACK routines clarabel's SDP cones call (through
//! the declarations of blas-sys and lapack-sys).
//!
//! Written here rather than taken from `openblas-src` with its `system` feature, which does the
//! same two steps: that crate's build script always compiles an HTTP client and a TLS stack (to
//! be able to download OpenBLAS sources): 69 s of a cold test build's wall time on two cores
//! (docs/benchmarks.md#build-time) for a library that is only linked.

fn main() {
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    // pkg-config knows where the library is (Debian: libopenblas-dev's openblas.pc; macOS: add
    // Homebrew's `$(brew --prefix openblas)/lib/pkgconfig` to PKG_CONFIG_PATH) and prints the
    // link line itself.
    if pkg_config::Config::new().probe("openblas").is_ok() {
        return;
    }
    // No pkg-config file: the library in the linker's default path, as -lopenblas.
    println!("cargo:rustc-link-lib=dylib=openblas");
}
