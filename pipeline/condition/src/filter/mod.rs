//! IIR filter design and zero-phase application, numerically equal to `scipy.signal`
//! (`butter(..., output='sos')`, `iirnotch`, `sosfilt`, `sosfilt_zi`, `sosfiltfilt`).
//!
//! Written here rather than taken from a crate because the pipeline's contract is agreement with
//! scipy to 1e-9 (the tests compare against vectors scipy produced), which needs scipy's exact
//! algorithms: the bilinear transform with prewarping in zero–pole–gain form, scipy's
//! `zpk2sos` pole–zero pairing ('nearest'), odd extension and the steady-state initial
//! conditions of `sosfilt_zi`. [`savgol`] is `savgol_filter` with scipy's `interp` edges.
//! [`lanes`] runs up to eight channels per instruction with the SIMD [`kernel`] it is given,
//! [`packing`] cuts long channels into overlapping windows that fill the lanes, [`stream`] runs
//! a chain of zero-phase filters over a long segment in cache-sized blocks, and [`batch`] puts
//! these together: channels in, filtered channels out. `interleave` moves samples into and out
//! of the lanes and `hugepages` backs long outputs with huge pages.
//!
//! Imports run one way: `interleave` (the lane layout) ← `lanes` ← `stream` ← `batch`.

mod apply;
pub mod batch;
mod design;
pub(crate) mod hugepages;
pub(crate) mod interleave;
pub mod kernel;
pub mod lanes;
pub mod packing;
pub mod savgol;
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
        /// Half the sample rate [Hz].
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
