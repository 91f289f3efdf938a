//! Ingest: raw logs into canonical trial tables (`raw_emg`, `raw_encoder`, `trial_manifest`).
//!
//! The pure core turns one file's bytes into a typed [`RawTrial`]
//! ([`mcap_reader::read_mcap_trial`]); [`ingest_dataset`] is the thin I/O edge that runs every
//! trial of a manifest in parallel, writes one Parquet file per trial and table, and lists every
//! trial it rejected with the reason instead of stopping at the first bad file.
//!
//! Today it reads the MCAP layout of the project's exoskeleton logger (JSON and ROS 2 CDR);
//! OpenSim storage and delimited text, and the full validation suite, are issue 3's.
//! ```no_run
//! use emgpipe_io::Manifest;
//! let manifest = Manifest::from_path("datasets/sample/manifest.toml".as_ref())?;
//! let summary = emgpipe_ingest::ingest_dataset(&manifest, "datasets/sample".as_ref(),
//!                                              "outputs/sample/ingest".as_ref(), &|_| {})?;
//! for r in &summary.rejected { eprintln!("{}/{}: {}", r.subject_id, r.trial_id, r.reason); }
//! # Ok::<(), emgpipe_ingest::IngestError>(())
//! ```

pub mod mcap_reader;
pub mod trial;

use std::path::{Path, PathBuf};

use arrow::record_batch::RecordBatch;
use emgpipe_io::manifest::Manifest;
use emgpipe_io::{sha256_hex, write_parquet, IoError, Provenance, TableBuilder};
use rayon::prelude::*;

pub use trial::{RawEmg, RawEncoder, RawTrial};

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("manifest: {message}")]
    Manifest { message: String },
    #[error("{file} (trial {trial}): {message}")]
    Trial {
        file: String,
        trial: String,
        message: String,
    },
    #[error(transparent)]
    Io(#[from] IoError),
}

/// A trial that did not make it, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejected {
    pub subject_id: String,
    pub trial_id: String,
    pub reason: String,
}

impl Rejected {
    /// A rejected manifest trial.
    pub fn trial(trial: &emgpipe_io::manifest::Trial, reason: String) -> Self {
        Self {
            subject_id: trial.subject.clone(),
            trial_id: trial.id.clone(),
            reason,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct IngestSummary {
    pub accepted: usize,
    pub rejected: Vec<Rejected>,
    pub emg_samples: usize,
    pub encoder_samples: usize,
    pub out_dir: PathBuf,
}

pub enum IngestProgress {
    Planned { trials: usize },
    TrialDone,
}

/// A trial's source digest (when the file could be read) and its sample counts or the reason it failed.
type TrialOutcome = (Option<String>, Result<(usize, usize), String>);

/// Hive-style location of a per-trial table: `<out>/<table>/subject=<id>/trial=<id>.parquet`.
pub fn trial_table_path(out_dir: &Path, table: &str, subject_id: &str, trial_id: &str) -> PathBuf {
    out_dir
        .join(table)
        .join(format!("subject={subject_id}"))
        .join(format!("trial={trial_id}.parquet"))
}

/// Ingests every trial of `manifest` (files relative to `data_root`) into `out_dir`.
pub fn ingest_dataset(
    manifest: &Manifest,
    data_root: &Path,
    out_dir: &Path,
    progress: &(dyn Fn(IngestProgress) + Sync),
) -> Result<IngestSummary, IngestError> {
    if manifest.dataset.format != "mcap" {
        return Err(IngestError::Manifest {
            message: format!(
                "format {:?} is not supported yet (only mcap)",
                manifest.dataset.format
            ),
        });
    }
    progress(IngestProgress::Planned {
        trials: manifest.trials.len(),
    });
    let config = serde_json::json!({ "dataset": manifest.dataset.name, "time_source": manifest.mcap.as_ref().map(|m| m.time_source) });
    let results: Vec<TrialOutcome> = manifest
        .trials
        .par_iter()
        .map(|trial| {
            let path = manifest.trial_path(data_root, trial);
            let outcome = (|| -> Result<(String, usize, usize), String> {
                let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                let digest = sha256_hex(&bytes);
                let raw = mcap_reader::read_mcap_trial(&bytes, manifest, trial)
                    .map_err(|e| e.to_string())?;
                let provenance = Provenance::new("ingest", config.clone())
                    .with_input(trial.path.clone(), digest.clone());
                let write = |table: &str, batch: RecordBatch| {
                    write_parquet(
                        &trial_table_path(out_dir, table, &trial.subject, &trial.id),
                        &[batch],
                        &provenance,
                    )
                    .map_err(|e| e.to_string())
                };
                write("raw_emg", raw.emg_table().map_err(|e| e.to_string())?)?;
                write(
                    "raw_encoder",
                    raw.encoder_table().map_err(|e| e.to_string())?,
                )?;
                Ok((digest, raw.emg.time_s.len(), raw.encoder.time_s.len()))
            })();
            progress(IngestProgress::TrialDone);
            match outcome {
                Ok((digest, emg, enc)) => (Some(digest), Ok((emg, enc))),
                Err(reason) => (None, Err(reason)),
            }
        })
        .collect();

    let mut summary = IngestSummary {
        accepted: 0,
        rejected: Vec::new(),
        emg_samples: 0,
        encoder_samples: 0,
        out_dir: out_dir.to_path_buf(),
    };
    let mut digests = Vec::with_capacity(results.len());
    for (trial, (digest, result)) in manifest.trials.iter().zip(results) {
        match result {
            Ok((emg, enc)) => {
                summary.accepted += 1;
                summary.emg_samples += emg;
                summary.encoder_samples += enc;
            }
            Err(reason) => summary.rejected.push(Rejected::trial(trial, reason)),
        }
        digests.push(digest);
    }
    let mut provenance = Provenance::new("ingest", config);
    for (trial, digest) in manifest.trials.iter().zip(&digests) {
        if let Some(d) = digest {
            provenance = provenance.with_input(trial.path.clone(), d.clone());
        }
    }
    write_parquet(
        &out_dir.join("trial_manifest.parquet"),
        &[trial_manifest_table(manifest, &digests)?],
        &provenance,
    )?;
    Ok(summary)
}

/// The `trial_manifest` table: one row per trial of the manifest.
pub fn trial_manifest_table(
    manifest: &Manifest,
    digests: &[Option<String>],
) -> Result<RecordBatch, IoError> {
    let t = &manifest.trials;
    let rad = |v: Option<f64>| v.map(f64::to_radians);
    TableBuilder::new("trial_manifest")
        .utf8("subject_id", t.iter().map(|x| x.subject.as_str()))
        .utf8("trial_id", t.iter().map(|x| x.id.as_str()))
        .opt_i32("trial_number", t.iter().map(|x| x.number).collect())
        .utf8("task", t.iter().map(|x| x.task.as_str()))
        .utf8("role", t.iter().map(|x| x.role.as_str()))
        .utf8("posture", t.iter().map(|x| x.posture.as_str()))
        .opt_f64(
            "shank_vertical_knee_angle_rad",
            t.iter()
                .map(|x| rad(x.shank_vertical_knee_angle_deg))
                .collect(),
        )
        .opt_f64(
            "exo_equilibrium_rad",
            t.iter().map(|x| rad(x.exo_equilibrium_deg)).collect(),
        )
        .opt_f64(
            "exo_stiffness_nm_per_rad",
            t.iter().map(|x| x.exo_stiffness_nm_per_rad).collect(),
        )
        .utf8(
            "source_format",
            t.iter().map(|_| manifest.dataset.format.as_str()),
        )
        .opt_utf8(
            "message_encoding",
            t.iter().map(|x| x.encoding.map(|e| e.message_encoding())),
        )
        .utf8("source_path", t.iter().map(|x| x.path.as_str()))
        .opt_utf8("source_sha256", digests.iter().map(|d| d.as_deref()))
        .finish()
}
