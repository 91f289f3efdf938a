//! Analyze: the controllers' frequency responses, stability and robust design — the analyses
//! that are the main results of paper 000 §6 and paper 001 §3–7, for a plant and a set of
//! readings of the papers that a configuration names.
//!
//! The pure core:
//! - [`poly`]: polynomials and transfer functions, Bode data, roots (Aberth–Ehrlich);
//! - [`teleimpedance`]: paper 000 Eq. 19–23 (re-derived; where Eq. 23 as printed differs, both
//!   are selectable) and the state matrices of Eq. 29–36, with the gravity and damping signs the
//!   paper leaves open;
//! - [`lmi`]: quadratic stability (Eq. 24–27) as an SDP solved by Clarabel, every answer
//!   certified by eigenvalues, and the largest stable K_c range by bisection;
//! - [`mu`]: structured singular values, exact for the paper's uncertainty structure (Eq. 9,
//!   Eq. 13), with general D-scaling upper and search lower bounds;
//! - [`ofac`]: paper 001 Eq. 4–6, 14 and 32: assistance, comfort, passivity, stability, the
//!   design map and the optimum.
//!
//! [`config`] holds what a run is given (the papers' values as defaults); [`analyze`]
//! ([`studies`]) runs the configured studies into typed rows ([`Analysis`]);
//! [`analyze_dataset`], the I/O edge, writes them to `<root>/analyze/` through [`tables`]
//! (schemas in `schemas/analysis_*.json`).
//!
//! ```
//! use emgpipe_analyze::ofac::{evaluate, OfacDesign};
//! use emgpipe_replay::vswing::{VSwing, VSwingParameters};
//! let plant = VSwing::new(VSwingParameters::default()).linearized();
//! let point = evaluate(&plant, &OfacDesign::default(), 1.078, 0.024);
//! assert!((point.mean_assistance - 0.420).abs() < 1e-3);
//! ```

pub mod config;
pub mod lmi;
pub mod mu;
pub mod ofac;
pub mod poly;
pub mod studies;
pub mod tables;
pub mod teleimpedance;

use std::path::PathBuf;

use emgpipe_io::{IoError, OutputLayout, Provenance, Stage};

pub use config::{
    AnalyzeConfig, LinearPlant, OfacAnalysis, OfacCase, Published, TeleImpedanceAnalysis,
};
pub use studies::{
    analyze, Analysis, DesignRow, MuRow, PeakRow, PoleRow, ResponseRow, StabilityRow,
};

/// Why the analysis could not run.
#[derive(Debug, thiserror::Error)]
pub enum AnalyzeError {
    /// Writing a table failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The configuration is invalid; the message names the field.
    #[error("{0}")]
    Config(String),
    /// The SDP solver failed on an LMI.
    #[error("the quadratic-stability SDP failed: {0}")]
    Solver(String),
}

/// What [`analyze_dataset`] wrote.
#[derive(Debug, Clone)]
pub struct AnalyzeSummary {
    /// What was computed.
    pub analysis: Analysis,
    /// The `analyze/` folder written.
    pub out_dir: PathBuf,
    /// Tables written.
    pub tables: usize,
}

/// Runs [`analyze`] and writes `<root>/analyze/analysis_*.parquet`.
pub fn analyze_dataset(
    layout: &OutputLayout,
    config: &AnalyzeConfig,
) -> Result<AnalyzeSummary, AnalyzeError> {
    let analysis = analyze(config)?;
    let out_dir = layout.stage_dir(Stage::Analyze);
    let provenance = Provenance::new("analyze", serde_json::json!({ "analyze": config }));
    let tables = [
        (
            "analysis_frequency_response",
            tables::responses(&analysis.responses)?,
        ),
        ("analysis_peaks", tables::peaks(&analysis.peaks)?),
        ("analysis_poles", tables::poles(&analysis.poles)?),
        (
            "analysis_stability",
            tables::stability(&analysis.stability)?,
        ),
        ("analysis_mu", tables::mu(&analysis.mu)?),
        (
            "analysis_design_map",
            tables::design_map(&analysis.design_map)?,
        ),
        ("analysis_design", tables::designs(&analysis.designs)?),
    ];
    for (name, table) in &tables {
        layout.write_table(Stage::Analyze, name, table, &provenance)?;
    }
    Ok(AnalyzeSummary {
        analysis,
        out_dir,
        tables: tables.len(),
    })
}
