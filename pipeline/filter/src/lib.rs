//! IIR filter design and zero-phase application, numerically equal to `scipy.signal`
//! (`butter(..., output='sos')`, `iirnotch`, `sosfilt`, `sosfilt_zi`, `sosfiltfilt`,
//! `savgol_filter`), and numpy's mean bit for bit: the filters of emgpipe's conditioning
//! stage (paper 000 §2.1), usable on their own.
//!
//! ```
//! use emgpipe_filter::{butter, sosfiltfilt, Band};
//! // A 4th-order 20–450 Hz band-pass at 2 kHz, as second-order sections, run forward and back.
//! let sos = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
//! let x: Vec<f64> = (0..4000).map(|k| (k as f64 * 0.05).sin()).collect();
//! let y = sosfiltfilt(&sos, &x, None).unwrap();
//! assert_eq!(y.len(), x.len());
//! ```
//!
//! Written here rather than taken from a crate because the contract is agreement with scipy to
//! 1e-9 (`tests/scipy_golden.rs` compares against vectors scipy produced; the script that made
//! them is beside them), which needs scipy's exact algorithms: the bilinear transform with
//! prewarping in zero–pole–gain form, scipy's `zpk2sos` pole–zero pairing ('nearest'), odd
//! extension and the steady-state initial conditions of `sosfilt_zi`. [`savgol`] is
//! `savgol_filter` with scipy's `interp` edges; [`mean`] is numpy's pairwise summation.
//!
//! Many channels at once: [`lanes`] runs up to eight channels per instruction with the SIMD
//! [`kernel`] it is given (every kernel gives the same bits as the scalar recursion),
//! [`packing`] cuts long channels into overlapping windows that fill the lanes, [`stream`] runs
//! a chain of zero-phase filters over a long segment in cache-sized blocks, and [`batch`] puts
//! these together: channels in, filtered channels out. `interleave` moves samples into and out
//! of the lanes and `hugepages` backs long outputs with huge pages. Every `unsafe` block of
//! those modules states why it is sound; the portable paths also run under Miri
//! (`docs/condition.md` of the repository has the command). [`signals`] holds the deterministic
//! test signals and the comparison measure those tests use, for crates built on these filters.
//!
//! Imports run one way: `interleave` (the lane layout) ← `lanes` ← `stream` ← `batch`.

// The module docs explain the engine by linking to its private items; `cargo doc
// --document-private-items` renders those links.
#![allow(rustdoc::private_intra_doc_links)]

mod apply;
pub mod batch;
mod design;
pub(crate) mod hugepages;
pub(crate) mod interleave;
pub mod kernel;
pub mod lanes;
pub mod mean;
pub mod packing;
pub mod savgol;
pub mod signals;
pub mod stream;

pub use apply::{
    sosfilt, sosfilt_zi, sosfiltfilt, sosfiltfilt_in_place, sosfiltfilt_padded, sosfiltfilt_padlen,
    PadType,
};
pub use design::{butter, iirnotch, Band};
pub use savgol::SavitzkyGolay;

/// Second-order sections `[b0, b1, b2, a0, a1, a2]` with `a0 = 1`, applied in order.
pub type Sos = Vec<[f64; 6]>;

/// Why a filter could not be designed or applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// A filter order of zero.
    #[error("filter order must be at least 1")]
    Order,
    /// A cutoff outside (0, Nyquist), or band edges out of order.
    #[error("critical frequencies must satisfy 0 < f < fs/2 = {nyquist_hz} Hz (and low < high); got {given}")]
    Frequency {
        /// The frequencies given.
        given: String,
        /// Half the sample rate \[Hz\].
        nyquist_hz: f64,
    },
    /// A notch quality factor that is not positive.
    #[error("notch quality factor must be positive, got {0}")]
    Quality(f64),
    /// A signal not longer than the zero-phase padding.
    #[error("a signal of {len} samples is too short for zero-phase filtering with padlen {padlen} (it needs more than padlen samples)")]
    TooShort {
        /// The signal's samples.
        len: usize,
        /// The padding's samples.
        padlen: usize,
    },
    /// A signal shorter than the Savitzky–Golay window.
    #[error("a signal of {len} samples is shorter than the {window}-sample Savitzky–Golay window")]
    ShorterThanWindow {
        /// The signal's samples.
        len: usize,
        /// The window's samples.
        window: usize,
    },
    /// Any other design failure, described.
    #[error("{0}")]
    Design(String),
}
