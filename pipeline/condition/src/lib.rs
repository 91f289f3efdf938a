//! Conditioning: raw trials into the model's inputs on one time base (paper 000 §2.1:
//! high-pass, rectify, low-pass, normalize) and the measured knee torque (Eq. 12–13).
//!
//! The pure core is [`trial::condition_trial`] (one raw trial in, one conditioned trial out)
//! and [`normalize::divisors`] (per-subject amplitude normalization); [`condition_dataset`] is
//! the I/O edge that reads the ingest tables, runs trials in parallel and writes
//! `conditioned/subject=<id>/trial=<id>.parquet` and `normalization.parquet`. The chain is set by
//! [`ConditionConfig`] (defaults and their justification there), recorded in every output.
//!
//! The filters are the `emgpipe-filter` crate's, equal to `scipy.signal` to 1e-9 (its
//! `tests/scipy_golden.rs` and the script that made its vectors); [`emg`] strings them into the
//! chain of §2.1, and the conditioned trial of [`trial`] holds what the later stages read.

pub mod config;
pub mod emg;
pub mod normalize;
pub mod tables;
pub mod trial;

use std::collections::HashMap;
use std::path::PathBuf;

use emgpipe_ingest::RawTrial;
use emgpipe_io::{
    read_parquet, sha256_file, write_parquet, Manifest, OutputLayout, Provenance, Rejected, Stage,
    StageError,
};
use rayon::prelude::*;

pub use config::ConditionConfig;
pub use trial::ConditionedTrial;

/// Why conditioning could not run at all (a bad trial is listed in [`ConditionSummary::rejected`] instead).
pub type ConditionError = StageError;

/// What [`condition_dataset`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionSummary {
    /// Trials conditioned and written.
    pub conditioned: usize,
    /// Trials that could not be conditioned, with the reason.
    pub rejected: Vec<Rejected>,
    /// The `condition/` folder written.
    pub out_dir: PathBuf,
}

/// The raw tables of one trial, and their provenance entries (path under the output root, SHA-256).
fn read_trial(
    layout: &OutputLayout,
    manifest: &Manifest,
    subject: &str,
    trial: &str,
) -> Result<(RawTrial, Vec<(String, String)>), String> {
    let mut digests = Vec::with_capacity(3);
    let mut read = |table: &str| -> Result<Option<arrow_array::RecordBatch>, String> {
        let path = layout.trial_table_path(Stage::Ingest, table, subject, trial);
        if !path.exists() && table != "raw_encoder" {
            return Ok(None);
        }
        let batches = read_parquet(&path).map_err(|e| e.to_string())?;
        let relative = path.strip_prefix(layout.root()).unwrap_or(&path);
        digests.push((
            relative.display().to_string(),
            sha256_file(&path).map_err(|e| e.to_string())?,
        ));
        let schema = batches
            .first()
            .map(|b| b.schema())
            .ok_or_else(|| format!("{}: empty", path.display()))?;
        arrow_select::concat::concat_batches(&schema, &batches)
            .map(Some)
            .map_err(|e| e.to_string())
    };
    // OpenSim files carry their own clocks: without a declared rate, each table's is the one
    // its samples imply, as ingest computed it.
    let emg_rate = manifest.sensors.emg_rate_hz;
    let encoder_rate = manifest.sensors.declared_encoder_rate_hz();
    let emg = read("raw_emg")?;
    let envelope = read("raw_envelope")?;
    let geometry = read("raw_geometry")?;
    let encoder = read("raw_encoder")?.ok_or("no raw_encoder table")?;
    let raw = RawTrial::from_tables(
        emg.as_ref(),
        envelope.as_ref(),
        geometry.as_ref(),
        &encoder,
        emg_rate,
        encoder_rate,
    )?;
    Ok((raw, digests))
}

/// Conditions every trial that ingest accepted (those with tables in the layout's `ingest/`)
/// into its `condition/`.
pub fn condition_dataset(
    manifest: &Manifest,
    layout: &OutputLayout,
    config: &ConditionConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<ConditionSummary, ConditionError> {
    // Once, before any trial: a bad cutoff is one configuration error, not a rejection per trial.
    config
        .validate_for(manifest)
        .map_err(ConditionError::Config)?;
    let trials: Vec<_> = manifest
        .trials
        .iter()
        .filter(|t| {
            layout
                .trial_table_path(Stage::Ingest, "raw_encoder", &t.subject, &t.id)
                .exists()
        })
        .collect();
    type Digests = Vec<(String, String)>;
    let outcomes: Vec<Result<(ConditionedTrial, Digests), Rejected>> = trials
        .par_iter()
        .map(|t| {
            let result =
                read_trial(layout, manifest, &t.subject, &t.id).and_then(|(raw, digests)| {
                    let conditioned = trial::condition_trial(
                        &raw,
                        t,
                        manifest.subject(&t.subject),
                        &manifest.sensors,
                        &manifest.channels,
                        config,
                    )?;
                    Ok((conditioned, digests))
                });
            progress();
            result.map_err(|reason| Rejected::trial(t, reason))
        })
        .collect();
    let mut rejected = Vec::new();
    let mut done = Vec::new();
    // Each raw file is hashed once, when it is read; provenance entries are looked up here.
    let mut digests: HashMap<(String, String), Digests> = HashMap::new();
    for o in outcomes {
        match o {
            Ok((t, d)) => {
                digests.insert((t.subject_id.clone(), t.trial_id.clone()), d);
                done.push(t);
            }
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
            // Provenance: the trial's own raw tables, and those of the trials the divisors came from.
            let mut sources = vec![(t.subject_id.clone(), t.trial_id.clone())];
            sources.extend(
                divisors
                    .iter()
                    .map(|d| (d.subject_id.clone(), d.source_trial.clone())),
            );
            sources.sort();
            sources.dedup();
            let mut trial_provenance = provenance.clone();
            for (path, sha256) in sources.iter().flat_map(|key| &digests[key]) {
                trial_provenance = trial_provenance.with_input(path.clone(), sha256.clone());
            }
            let path = layout.trial_table_path(
                Stage::Condition,
                "conditioned",
                &t.subject_id,
                &t.trial_id,
            );
            write_parquet(
                &path,
                &[tables::conditioned_table(t, &divisors)?],
                &trial_provenance,
            )
        })?;
        all_divisors.extend(divisors);
    }
    let table = tables::normalization_table(&all_divisors)?;
    layout.write_table(Stage::Condition, "normalization", &table, &provenance)?;
    Ok(ConditionSummary {
        conditioned: done.len(),
        rejected,
        out_dir: layout.stage_dir(Stage::Condition),
    })
}
