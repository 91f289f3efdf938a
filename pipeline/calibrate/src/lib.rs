//! Calibration (placeholder while the solver lands).
pub mod solver;
