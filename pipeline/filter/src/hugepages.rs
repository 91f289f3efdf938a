//! Output buffers of long segments backed by transparent huge pages where Linux offers them
//! ([`output_buffer`]).
//!
//! Why: a fresh 10-minute channel at 2 kHz is 9.6 MB, and the kernel maps and zeroes it in
//! 4 KiB pages on first write: ~2 300 page faults per channel. Asking for huge pages (`madvise`
//! `MADV_HUGEPAGE`, as numpy does for arrays of 4 MiB and more) turns most of those into a few
//! 2 MiB faults (the 2 MiB-aligned part of the buffer): ~9 % of the conditioning benchmark's
//! time. Only a hint: where the system's policy is `never` or the call fails nothing changes,
//! and on other systems this is plain `Vec::with_capacity`.

/// Below this a buffer is not worth a system call.
const THRESHOLD_BYTES: usize = 4 << 20;

/// An empty vector with room for `n` values.
pub(crate) fn output_buffer(n: usize) -> Vec<f64> {
    let v = Vec::with_capacity(n);
    #[cfg(target_os = "linux")]
    advise_huge_pages(&v);
    v
}

#[cfg(target_os = "linux")]
fn advise_huge_pages(v: &Vec<f64>) {
    const PAGE: usize = 4096;
    let bytes = v.capacity() * std::mem::size_of::<f64>();
    if bytes < THRESHOLD_BYTES {
        return;
    }
    let start = v.as_ptr() as usize;
    let first_page = start.next_multiple_of(PAGE);
    let length = (start + bytes - first_page) / PAGE * PAGE;
    // SAFETY: the range lies inside this vector's allocation (page-aligned inward at both
    // ends); MADV_HUGEPAGE changes how the kernel backs the pages, never their contents. The
    // result is ignored: the advice is optional.
    unsafe {
        libc::madvise(first_page as *mut libc::c_void, length, libc::MADV_HUGEPAGE);
    }
}
