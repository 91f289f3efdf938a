//! Conditioning: raw trials into the model's inputs on one time base (paper 000 §2.1:
//! high-pass, rectify, low-pass, normalize) and the measured knee torque (Eq. 12–13).
//!
//! The pure core is [`trial::condition_trial`] (one raw trial in, one conditioned trial out)
//! and [`normalize::divisors`] (per-subject amplitude normalization); [`condition_dataset`] is
//! the I/O edge that reads the ingest tables, runs trials in parallel and writes
//! `conditioned/subject=<id>/trial=<id>.parquet` and `normalization.parquet`. The chain is set by
//! [`ConditionConfig`] (defaults and their justification there), recorded in every output.
//!
//! The filters are in [`filter`], equal to `scipy.signal` to 1e-9 (see `tests/scipy_golden.rs`
//! and the script that made its vectors):
//! ```
//! use emgpipe_condition::filter::{butter, sosfiltfilt, Band};
//! let sos = butter(4, Band::Bandpass(20.0, 450.0), 2000.0).unwrap();
//! let x: Vec<f64> = (0..4000).map(|k| (k as f64 * 0.05).sin()).collect();
//! let y = sosfiltfilt(&sos, &x, None).unwrap();
//! assert_eq!(y.len(), x.len());
//! ```

pub mod config;
pub mod emg;
pub mod filter;
pub mod normalize;
pub mod tables;
pub mod trial;

use std::path::{Path, PathBuf};

use emgpipe_ingest::{trial_table_path, RawTrial, Rejected};
use emgpipe_io::{read_parquet, sha256_file, write_parquet, IoError, Manifest, Provenance};
use rayon::prelude::*;

pub use config::ConditionConfig;
pub use trial::ConditionedTrial;

#[derive(Debug, thiserror::Error)]
pub enum ConditionError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("configuration: {0}")]
    Config(String),
}

#[derive(Debug, Clone, PartialEq)]
pub struct ConditionSummary {
    pub conditioned: usize,
    pub rejected: Vec<Rejected>,
    pub out_dir: PathBuf,
}

fn read_trial(
    ingest_dir: &Path,
    manifest: &Manifest,
    subject: &str,
    trial: &str,
) -> Result<RawTrial, String> {
    let read = |table: &str| -> Result<arrow::record_batch::RecordBatch, String> {
        let path = trial_table_path(ingest_dir, table, subject, trial);
        let batches = read_parquet(&path).map_err(|e| e.to_string())?;
        let schema = batches
            .first()
            .map(|b| b.schema())
            .ok_or_else(|| format!("{}: empty", path.display()))?;
        arrow::compute::concat_batches(&schema, &batches).map_err(|e| e.to_string())
    };
    let encoder_rate = manifest
        .sensors
        .encoder_rate_hz
        .ok_or("the manifest gives no encoder_rate_hz")?;
    RawTrial::from_tables(
        &read("raw_emg")?,
        &read("raw_encoder")?,
        manifest.sensors.emg_rate_hz,
        encoder_rate,
    )
}

/// Conditions every trial that ingest accepted (those with tables in `ingest_dir`).
pub fn condition_dataset(
    manifest: &Manifest,
    ingest_dir: &Path,
    out_dir: &Path,
    config: &ConditionConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<ConditionSummary, ConditionError> {
    let trials: Vec<_> = manifest
        .trials
        .iter()
        .filter(|t| trial_table_path(ingest_dir, "raw_encoder", &t.subject, &t.id).exists())
        .collect();
    let outcomes: Vec<Result<ConditionedTrial, Rejected>> = trials
        .par_iter()
        .map(|t| {
            let result = read_trial(ingest_dir, manifest, &t.subject, &t.id).and_then(|raw| {
                trial::condition_trial(
                    &raw,
                    t,
                    manifest.subject(&t.subject),
                    &manifest.sensors,
                    config,
                )
            });
            progress();
            result.map_err(|reason| Rejected {
                subject_id: t.subject.clone(),
                trial_id: t.id.clone(),
                reason,
            })
        })
        .collect();
    let mut rejected = Vec::new();
    let mut done = Vec::new();
    for o in outcomes {
        match o {
            Ok(t) => done.push(t),
            Err(r) => rejected.push(r),
        }
    }
    let config_json =
        serde_json::to_value(config).map_err(|e| ConditionError::Config(e.to_string()))?;
    let provenance = Provenance::new("condition", config_json);
    let mut all_divisors = Vec::new();
    for subject in &manifest.subjects {
        let own: Vec<&ConditionedTrial> =
            done.iter().filter(|t| t.subject_id == subject.id).collect();
        let divisors =
            normalize::divisors(&own, config.normalization, config.normalization_window_s);
        own.par_iter().try_for_each(|t| {
            // Provenance: the trial's own raw tables, and the trials the divisors came from.
            let mut inputs = vec![(t.subject_id.as_str(), t.trial_id.as_str())];
            inputs.extend(
                divisors
                    .iter()
                    .map(|d| (d.subject_id.as_str(), d.source_trial.as_str())),
            );
            inputs.sort();
            inputs.dedup();
            let mut trial_provenance = provenance.clone();
            for (subject, trial) in inputs {
                for table in ["raw_emg", "raw_encoder"] {
                    let source = trial_table_path(ingest_dir, table, subject, trial);
                    let relative = source
                        .strip_prefix(ingest_dir)
                        .unwrap_or(&source)
                        .display()
                        .to_string();
                    trial_provenance = trial_provenance
                        .with_input(format!("ingest/{relative}"), sha256_file(&source)?);
                }
            }
            let path = trial_table_path(out_dir, "conditioned", &t.subject_id, &t.trial_id);
            write_parquet(
                &path,
                &[tables::conditioned_table(t, &divisors)?],
                &trial_provenance,
            )
        })?;
        all_divisors.extend(divisors);
    }
    write_parquet(
        &out_dir.join("normalization.parquet"),
        &[tables::normalization_table(&all_divisors)?],
        &provenance,
    )?;
    Ok(ConditionSummary {
        conditioned: done.len(),
        rejected,
        out_dir: out_dir.to_path_buf(),
    })
}
