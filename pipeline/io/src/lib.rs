//! Shared I/O of emgpipe: the table schemas of `schemas/`, Parquet writing with provenance,
//! dataset manifests, and the MCAP message types every stage reads or writes.
//!
//! Every table the project writes goes through [`TableBuilder`] (which checks the columns
//! against the schema file) and [`write_parquet`] (zstd, atomic rename, provenance metadata).
//! [`series_columns!`] and [`field_columns!`] add the columns named as the fields they come from:
//! ```
//! use emgpipe_io::{series_columns, write_parquet, Provenance, TableBuilder};
//! struct Encoder {
//!     sample_index: Vec<i64>,
//!     time_s: Vec<f64>,
//! }
//! let encoder = Encoder { sample_index: vec![0, 1], time_s: vec![0.0, 0.001] };
//! let batch = TableBuilder::new("raw_encoder")
//!     .utf8_repeat("subject_id", "S01", 2)
//!     .utf8_repeat("trial_id", "T01", 2);
//! let batch = series_columns!(batch, encoder; i64: sample_index; f64: time_s)
//!     .opt_f64("knee_angle_rad", vec![Some(0.1), Some(0.1)])
//!     .opt_f64("motor_position_rad", vec![None, None])
//!     .opt_f64("spring_deflection_rad", vec![None, None])
//!     .opt_f64("knee_moment_nm", vec![None, None])
//!     .opt_f64("hip_flexion_rad", vec![None, None])
//!     .opt_f64("ankle_angle_rad", vec![None, None])
//!     .finish()?;
//! let dir = tempfile::tempdir().unwrap();
//! let provenance = Provenance::new("ingest", serde_json::json!({}));
//! write_parquet(&dir.path().join("raw_encoder.parquet"), &[batch], &provenance)?;
//! # Ok::<(), emgpipe_io::IoError>(())
//! ```

pub mod cdr;
pub mod check;
pub mod cohort;
pub mod columns;
pub mod export;
pub mod layout;
pub mod machine;
pub mod manifest;
pub mod msgs;
pub mod parquet_io;
pub mod schema;
pub mod table;

use std::path::Path;

pub use layout::{OutputLayout, Rejected, Stage};
pub use manifest::Manifest;
pub use parquet_io::{
    read_parquet, read_parquet_metadata, sha256_file, sha256_hex, write_bytes_atomic,
    write_parquet, Provenance,
};
pub use schema::{arrow_schema, table_schema};
pub use table::TableBuilder;

/// Errors of the I/O layer; each names the file it concerns. The underlying error is part of
/// the message and deliberately not a `source()`: a chain printer (anyhow's `{:#}`) would
/// print it a second time.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// A file could not be read, written or renamed.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// What the system reported.
        error: std::io::Error,
    },
    /// A Parquet file could not be read or written.
    #[error("{path}: Parquet: {error}")]
    Parquet {
        /// The file.
        path: String,
        /// What the Parquet library reported.
        error: parquet::errors::ParquetError,
    },
    /// A file's content is unusable; the message says why.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// A table's columns differ from its schema file.
    #[error("table {table} does not match schemas/{table}.json: {message}")]
    SchemaDrift {
        /// The table.
        table: String,
        /// Which columns differ, and how.
        message: String,
    },
}

/// Why a stage could not run at all: a table could not be read or written, or its
/// configuration is unusable. The stages that fail only these two ways (condition, calibrate,
/// replay) share it; a trial or subject that fails is listed among the stage's rejected
/// instead, and the others still run.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// Reading or writing a table failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The configuration does not suit the data (or a table it names is unusable); the message
    /// names the field.
    #[error("configuration: {0}")]
    Config(String),
}

impl IoError {
    /// [`IoError::Io`] naming `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        IoError::Io {
            path: path.display().to_string(),
            error: source,
        }
    }

    /// [`IoError::Parquet`] naming `path`.
    pub fn parquet(path: &Path, source: parquet::errors::ParquetError) -> Self {
        IoError::Parquet {
            path: path.display().to_string(),
            error: source,
        }
    }
}
