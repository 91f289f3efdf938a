//! Conditioning: raw trials into the model's inputs (paper 000 §2.1: high-pass, rectify,
//! low-pass, normalize) and the measured knee torque (Eq. 12–13).
//!
//! So far this crate holds the filter toolkit the chain is built from, [`filter`], equal to
//! `scipy.signal` to 1e-9 (see `tests/scipy_golden.rs` and the script that made its vectors):
//! ```
//! use emgpipe_condition::filter::{butter, sosfiltfilt, Band};
//! let sos = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
//! let x: Vec<f64> = (0..4000).map(|k| (k as f64 * 0.05).sin()).collect();
//! let y = sosfiltfilt(&sos, &x, None).unwrap();
//! assert_eq!(y.len(), x.len());
//! ```

pub mod filter;
