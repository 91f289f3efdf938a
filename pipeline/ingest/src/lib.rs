//! Ingest: raw logs into canonical trial tables (`raw_emg`, `raw_encoder`, `trial_manifest`).
//!
//! The pure core turns one file's bytes into a typed [`RawTrial`]
//! ([`mcap_reader::read_mcap_trial`]); [`ingest_dataset`] is the thin I/O edge that runs every
//! trial of a manifest in parallel, writes one Parquet file per trial and table, and lists every
//! trial it rejected with the reason instead of stopping at the first bad file.
//!
//! Readers, chosen by the manifest's `format`: [`mcap_reader`] (the exoskeleton logger's MCAP,
//! JSON or ROS 2 CDR), [`opensim_reader`] (OpenSim `.sto`/`.mot`: processed envelopes, inverse
//! kinematics and dynamics) and [`delimited_reader`] (CSV/TSV). Each validates as it reads
//! ([`checks`]): a problem that makes the data untrustworthy rejects the trial with the file,
//! channel and line or time; one that does not is a warning in `ingest_report.parquet`.
//! ```no_run
//! use emgpipe_io::{Manifest, OutputLayout};
//! let manifest = Manifest::from_path("datasets/sample/manifest.toml".as_ref())?;
//! let layout = OutputLayout::new("outputs/sample");
//! let summary =
//!     emgpipe_ingest::ingest_dataset(&manifest, "datasets/sample".as_ref(), &layout, &|_| {})?;
//! for r in &summary.rejected { eprintln!("{}/{}: {}", r.subject_id, r.trial_id, r.reason); }
//! # Ok::<(), emgpipe_ingest::IngestError>(())
//! ```

pub mod checks;
pub mod delimited_reader;
mod mcap_decode;
mod mcap_guard;
mod mcap_json;
pub mod mcap_reader;
pub mod opensim_reader;
pub mod text;
pub mod trial;

use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use emgpipe_io::manifest::{Manifest, Trial};
use emgpipe_io::{
    sha256_hex, write_parquet, IoError, OutputLayout, Provenance, Rejected, Stage, TableBuilder,
};
use rayon::prelude::*;

pub use trial::{Clock, Findings, RawEmg, RawEncoder, RawEnvelope, RawGeometry, RawTrial};

/// Why ingest could not run at all (a bad trial is listed in [`IngestSummary::rejected`] instead).
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The manifest does not fit its format; the message names the field.
    #[error("manifest: {message}")]
    Manifest {
        /// What is wrong.
        message: String,
    },
    /// A trial's file cannot be read as its format says.
    #[error("{file} (trial {trial}): {message}")]
    Trial {
        /// The file, relative to the data root.
        file: String,
        /// The manifest's trial id.
        trial: String,
        /// What is wrong and where (channel, line, time).
        message: String,
    },
    /// Writing a table failed.
    #[error(transparent)]
    Io(#[from] IoError),
}

impl IngestError {
    /// The manifest's `[<format>]` section, which a reader of that format cannot do without.
    pub(crate) fn section<'m, T>(section: Option<&'m T>, format: &str) -> Result<&'m T, Self> {
        section.ok_or_else(|| Self::Manifest {
            message: format!("format is {format} but the manifest has no [{format}] section"),
        })
    }

    /// A finding that stops `trial`, located in its `file`.
    pub(crate) fn trial(file: &str, trial: &str, message: String) -> Self {
        Self::Trial {
            file: file.to_string(),
            trial: trial.to_string(),
            message,
        }
    }
}

/// What [`ingest_dataset`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct IngestSummary {
    /// Trials read and written.
    pub accepted: usize,
    /// Trials rejected, with the reason.
    pub rejected: Vec<Rejected>,
    /// Findings that did not stop a trial (listed per trial in `ingest_report.parquet`).
    pub warnings: usize,
    /// Samples over all EMG (or envelope) channels.
    pub emg_samples: usize,
    /// Kinematics (encoder) samples.
    pub encoder_samples: usize,
    /// The `ingest/` folder written.
    pub out_dir: PathBuf,
}

/// What [`ingest_dataset`] reports to its progress callback.
pub enum IngestProgress {
    /// The number of trials it will read.
    Planned {
        /// Trials in the manifest.
        trials: usize,
    },
    /// One trial finished, accepted or not.
    TrialDone,
}

/// The files a trial is read from, relative to the data root, in the order ingest reads them
/// (one for MCAP and delimited text; the OpenSim layout's set for OpenSim). What a cohort run
/// hashes to decide whether a subject's ingest is up to date.
pub fn trial_input_files(manifest: &Manifest, trial: &Trial) -> Vec<String> {
    match (manifest.dataset.format.as_str(), &manifest.opensim) {
        ("opensim", Some(layout)) => opensim_reader::trial_files(layout, trial),
        _ => vec![trial.path.clone()],
    }
}

/// One trial's inputs (path relative to the data root, SHA-256) and what reading them gave.
type Loaded = (Vec<(String, String)>, Result<RawTrial, String>);

/// A file as UTF-8 text; a binary or mis-encoded file is named with the line it breaks on.
fn utf8_text(bytes: Vec<u8>, file: &str) -> Result<String, String> {
    String::from_utf8(bytes).map_err(|e| {
        let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = good.iter().filter(|b| **b == b'\n').count() + 1;
        format!(
            "{file}: line {line}: not UTF-8 text (byte {}): binary or mis-encoded file",
            good.len()
        )
    })
}

/// Reads and decodes one trial with the manifest's reader (the I/O edge of each pure reader).
fn load_trial(manifest: &Manifest, data_root: &Path, trial: &Trial) -> Loaded {
    let mut inputs = Vec::new();
    let mut read = |relative: &str| -> Result<Vec<u8>, String> {
        let path = data_root.join(relative);
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        inputs.push((relative.to_string(), sha256_hex(&bytes)));
        Ok(bytes)
    };
    let result = (|| -> Result<RawTrial, String> {
        match manifest.dataset.format.as_str() {
            "mcap" => {
                let bytes = read(&trial.path)?;
                mcap_reader::read_mcap_trial(&bytes, manifest, trial).map_err(|e| e.to_string())
            }
            "opensim" => {
                let layout = manifest
                    .opensim
                    .as_ref()
                    .ok_or("format is opensim but the manifest has no [opensim] section")?;
                let files = opensim_reader::trial_files(layout, trial);
                let mut texts = Vec::with_capacity(files.len());
                for file in &files {
                    texts.push(utf8_text(read(file)?, file)?);
                }
                let pair = |i: usize| (files[i].as_str(), texts[i].as_str());
                // The file order of `trial_files`: envelopes, kinematics, then the optional
                // dynamics and the two MuscleAnalysis files.
                let mut next = 2;
                let mut optional = |present: bool| {
                    present.then(|| {
                        next += 1;
                        pair(next - 1)
                    })
                };
                let dynamics = optional(layout.dynamics_file.is_some());
                let analysis = layout.muscle_analysis.is_some();
                let muscle_lengths = optional(analysis);
                let knee_moment_arms = optional(analysis);
                let sources = opensim_reader::OpenSimTexts {
                    envelope: pair(0),
                    kinematics: pair(1),
                    dynamics,
                    muscle_analysis: muscle_lengths.zip(knee_moment_arms),
                };
                opensim_reader::read_opensim_trial(&sources, manifest, trial)
                    .map_err(|e| e.to_string())
            }
            "delimited" => {
                let text = utf8_text(read(&trial.path)?, &trial.path)?;
                delimited_reader::read_delimited_trial(&text, manifest, trial)
                    .map_err(|e| e.to_string())
            }
            other => Err(format!(
                "dataset format {other:?} is not one of mcap, opensim, delimited"
            )),
        }
    })();
    (inputs, result)
}

/// What `check_dataset` found in one trial: its files and either what the reader measured or
/// why it would be rejected.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialCheck {
    /// The manifest's subject id.
    pub subject_id: String,
    /// The manifest's trial id.
    pub trial_id: String,
    /// The files read, relative to the data root.
    pub files: Vec<String>,
    /// What the reader measured, or why it would reject the trial.
    pub result: Result<TrialFindings, String>,
}

/// A readable trial's channels, samples, rates and warnings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialFindings {
    /// EMG (or envelope) channels.
    pub channels: usize,
    /// Samples per channel.
    pub emg_samples: usize,
    /// Kinematics samples (for OpenSim trials, those of the analysis window).
    pub kinematics_samples: usize,
    /// The first and last kinematics time [s]: for OpenSim trials, the analysis window in the
    /// files' own time.
    pub kinematics_span_s: Option<(f64, f64)>,
    /// Rates, gaps and warnings.
    pub findings: Findings,
}

/// Reads and validates every trial of `manifest` exactly as [`ingest_dataset`] would (the same
/// readers and checks: files present, format, topics, channels, columns, clocks, rates, units),
/// in parallel, and writes nothing: what a lab runs on a new dataset before a long batch.
pub fn check_dataset(
    manifest: &Manifest,
    data_root: &Path,
    progress: &(dyn Fn() + Sync),
) -> Vec<TrialCheck> {
    manifest
        .trials
        .par_iter()
        .map(|trial| {
            let (inputs, raw) = load_trial(manifest, data_root, trial);
            progress();
            let result = raw.map(|raw| {
                let (channels, emg_samples) = match &raw.envelope {
                    Some(env) if raw.emg.channels.is_empty() => {
                        (env.channels.len(), env.clock.len())
                    }
                    _ => (raw.emg.channels.len(), raw.emg.clock.len()),
                };
                TrialFindings {
                    channels,
                    emg_samples,
                    kinematics_samples: raw.encoder.clock.len(),
                    kinematics_span_s: raw
                        .encoder
                        .clock
                        .time_s
                        .first()
                        .zip(raw.encoder.clock.time_s.last())
                        .map(|(a, b)| (*a, *b)),
                    findings: raw.findings,
                }
            });
            TrialCheck {
                subject_id: trial.subject.clone(),
                trial_id: trial.id.clone(),
                files: inputs.into_iter().map(|(path, _)| path).collect(),
                result,
            }
        })
        .collect()
}

/// What became of one trial, for the summary and the ingest report.
struct Outcome {
    inputs: Vec<(String, String)>,
    result: Result<(usize, usize, usize, Findings), String>,
}

/// Ingests every trial of `manifest` (files relative to `data_root`) into the layout's
/// `ingest/`: per-trial tables, `trial_manifest.parquet` and `ingest_report.parquet`.
pub fn ingest_dataset(
    manifest: &Manifest,
    data_root: &Path,
    layout: &OutputLayout,
    progress: &(dyn Fn(IngestProgress) + Sync),
) -> Result<IngestSummary, IngestError> {
    if !["mcap", "opensim", "delimited"].contains(&manifest.dataset.format.as_str()) {
        return Err(IngestError::Manifest {
            message: format!(
                "format {:?} is not one of mcap, opensim, delimited",
                manifest.dataset.format
            ),
        });
    }
    progress(IngestProgress::Planned {
        trials: manifest.trials.len(),
    });
    let out_dir = &layout.stage_dir(Stage::Ingest);
    let config = serde_json::json!({
        "dataset": manifest.dataset.name,
        "format": manifest.dataset.format,
        "mcap": manifest.mcap,
        "opensim": manifest.opensim,
        "delimited": manifest.delimited,
    });
    let outcomes: Vec<Outcome> = manifest
        .trials
        .par_iter()
        .map(|trial| {
            let (inputs, raw) = load_trial(manifest, data_root, trial);
            let result = raw.and_then(|raw| {
                let mut provenance = Provenance::new("ingest", config.clone());
                for (path, digest) in &inputs {
                    provenance = provenance.with_input(path.clone(), digest.clone());
                }
                let write = |table: &str, batch: Result<RecordBatch, IoError>| {
                    write_parquet(
                        &layout.trial_table_path(Stage::Ingest, table, &trial.subject, &trial.id),
                        &[batch.map_err(|e| e.to_string())?],
                        &provenance,
                    )
                    .map_err(|e| e.to_string())
                };
                if !raw.emg.channels.is_empty() {
                    write("raw_emg", raw.emg_table())?;
                }
                if let Some(table) = raw.envelope_table() {
                    write("raw_envelope", table)?;
                }
                if let Some(table) = raw.geometry_table() {
                    write("raw_geometry", table)?;
                }
                write("raw_encoder", raw.encoder_table())?;
                let (channels, samples) = match &raw.envelope {
                    Some(env) if raw.emg.channels.is_empty() => {
                        (env.channels.len(), env.clock.len())
                    }
                    _ => (raw.emg.channels.len(), raw.emg.clock.len()),
                };
                Ok((channels, samples, raw.encoder.clock.len(), raw.findings))
            });
            progress(IngestProgress::TrialDone);
            Outcome { inputs, result }
        })
        .collect();

    let mut summary = IngestSummary {
        accepted: 0,
        rejected: Vec::new(),
        warnings: 0,
        emg_samples: 0,
        encoder_samples: 0,
        out_dir: out_dir.to_path_buf(),
    };
    let mut provenance = Provenance::new("ingest", config);
    for (trial, outcome) in manifest.trials.iter().zip(&outcomes) {
        match &outcome.result {
            Ok((channels, samples, encoder, findings)) => {
                summary.accepted += 1;
                summary.emg_samples += channels * samples;
                summary.encoder_samples += encoder;
                summary.warnings += findings.warnings.len();
            }
            Err(reason) => summary
                .rejected
                .push(Rejected::trial(trial, reason.clone())),
        }
        for (path, digest) in &outcome.inputs {
            provenance = provenance.with_input(path.clone(), digest.clone());
        }
    }
    // A trial's first input stands for it in the trial manifest (MCAP and delimited trials have one).
    let digests: Vec<Option<String>> = outcomes
        .iter()
        .map(|o| o.inputs.first().map(|(_, d)| d.clone()))
        .collect();
    let trials = trial_manifest_table(manifest, &digests)?;
    layout.write_table(Stage::Ingest, "trial_manifest", &trials, &provenance)?;
    let report = ingest_report_table(manifest, &outcomes)?;
    layout.write_table(Stage::Ingest, "ingest_report", &report, &provenance)?;
    Ok(summary)
}

/// The `ingest_report` table: one row per manifest trial, accepted or not.
fn ingest_report_table(manifest: &Manifest, outcomes: &[Outcome]) -> Result<RecordBatch, IoError> {
    let t = &manifest.trials;
    let ok = |o: &Outcome| o.result.as_ref().ok().cloned();
    let results: Vec<_> = outcomes.iter().map(ok).collect();
    let findings = |f: fn(&Findings) -> Option<f64>| -> Vec<Option<f64>> {
        results
            .iter()
            .map(|r| r.as_ref().and_then(|r| f(&r.3)))
            .collect()
    };
    let count = |f: fn(&(usize, usize, usize, Findings)) -> i64| -> Vec<i64> {
        results.iter().map(|r| r.as_ref().map_or(0, f)).collect()
    };
    TableBuilder::new("ingest_report")
        .utf8("subject_id", t.iter().map(|x| x.subject.as_str()))
        .utf8("trial_id", t.iter().map(|x| x.id.as_str()))
        .utf8("source_path", t.iter().map(|x| x.path.as_str()))
        .utf8(
            "source_format",
            t.iter().map(|_| manifest.dataset.format.as_str()),
        )
        .utf8(
            "status",
            results
                .iter()
                .map(|r| if r.is_some() { "accepted" } else { "rejected" }),
        )
        .opt_utf8(
            "reason",
            outcomes
                .iter()
                .map(|o| o.result.as_ref().err().map(String::as_str)),
        )
        .i64("emg_channels", count(|r| r.0 as i64))
        .i64("emg_samples", count(|r| r.1 as i64))
        .opt_f64("emg_rate_hz", findings(|f| f.emg_rate_hz))
        .i64("kinematics_samples", count(|r| r.2 as i64))
        .opt_f64("kinematics_rate_hz", findings(|f| f.kinematics_rate_hz))
        .opt_f64("duration_s", findings(|f| f.duration_s))
        .i64("gaps", count(|r| r.3.gaps as i64))
        .f64(
            "gap_duration_s",
            results
                .iter()
                .map(|r| r.as_ref().map_or(0.0, |r| r.3.gap_duration_s))
                .collect(),
        )
        .utf8(
            "warnings",
            results.iter().map(|r| {
                r.as_ref()
                    .map(|r| r.3.warnings.join("; "))
                    .unwrap_or_default()
            }),
        )
        .finish()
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
