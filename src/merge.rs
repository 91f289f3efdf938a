//! The merge step: the cohort's tables under `<root>/<stage>/`, built from the subjects' roots
//! (`<root>/subjects/subject=<id>/`) that a run or the shards of a Slurm array left.
//!
//! - A table directly in a stage's folder (`calibrate/calibration_parameters.parquet`, …) is
//!   one table per subject: the cohort's is their rows in subject order, with provenance naming
//!   each part's SHA-256.
//! - `validate/validation_summary.parquet` has cohort rows (means over every subject's trials):
//!   it is recomputed from the merged metrics by the validate stage's own aggregation.
//! - A table under a partition folder (`ingest/raw_emg/subject=S01/…`, `validate/series/…`) is a
//!   subject's own file: it is hard-linked (copied where links do not work), so the cohort's
//!   folders read like a single process's without a second copy on disk.
//! - The replay studies that do not depend on subjects (sit-to-stand, VSwing) run here, once,
//!   and so does the analysis (`analyze/`: frequency responses, stability, the OFAC design).
//!
//! Each stage's folder is built beside the root and renamed into place; the report is then
//! written from the merged tables. A merge stamp (the subjects' stamps and the cohort replay
//! settings) makes a rerun with nothing new a no-op. A lock on `<root>/.merge.lock` keeps two
//! merges apart.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use arrow_schema::Schema;
use emgpipe_io::cohort::{read_stamp, SubjectLock};
use emgpipe_io::{
    read_parquet, sha256_file, write_bytes_atomic, write_parquet, Manifest, OutputLayout,
};

use crate::cohort::{cohort_replay, subject_roots, Stage};

/// What a merge did.
pub struct MergeSummary {
    /// Subjects whose outputs went in.
    pub subjects: Vec<String>,
    /// Subjects of the manifest without a complete ingest (never run, or failed).
    pub missing: Vec<String>,
    /// Cohort tables written.
    pub tables: usize,
    /// Per-trial files linked.
    pub linked: usize,
    /// Nothing changed since the last merge.
    pub up_to_date: bool,
    /// The report's index page, when there was something to report.
    pub report: Option<emgpipe_report::ReportSummary>,
    /// The analysis, when it ran.
    pub analysis: Option<emgpipe_analyze::Analysis>,
}

/// Every file under `dir`, relative to it, sorted; hidden files (temporaries) left out.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(relative) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(dir.join(&relative)) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name();
            if name.to_string_lossy().starts_with('.') {
                continue;
            }
            let path = relative.join(&name);
            if entry.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(path);
            } else {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

fn link_or_copy(from: &Path, to: &Path) -> Result<()> {
    if let Some(parent) = to.parent() {
        std::fs::create_dir_all(parent).with_context(|| parent.display().to_string())?;
    }
    if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to)
            .with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
    }
    Ok(())
}

/// The rows of every part, in order, as one table with the parts' column schema (the parts'
/// own file metadata, their provenance, is not carried over: the merged file has its own).
fn concatenate(parts: &[(String, PathBuf)], root: &Path, table: &str, out: &Path) -> Result<()> {
    let mut batches = Vec::new();
    let mut provenance = emgpipe_io::Provenance::new(
        "merge",
        serde_json::json!({
            "table": table,
            "subjects": parts.iter().map(|(s, _)| s).collect::<Vec<_>>(),
        }),
    );
    for (_, path) in parts {
        batches.extend(read_parquet(path)?);
        let relative = path.strip_prefix(root).unwrap_or(path);
        provenance = provenance.with_input(relative.display().to_string(), sha256_file(path)?);
    }
    let Some(first) = batches.first() else {
        return Ok(());
    };
    // The writer names a file's table from its schema metadata, which a read-back batch does
    // not carry: take the name from the first part's file metadata, the version from its
    // schema file.
    let name = emgpipe_io::read_parquet_metadata(&parts[0].1)?
        .into_iter()
        .find(|(k, _)| k == "emgpipe.table")
        .map(|(_, v)| v)
        .filter(|v| !v.is_empty())
        .with_context(|| format!("{table}: the subjects' files name no table"))?;
    let metadata: std::collections::HashMap<String, String> = [
        (
            "emgpipe.schema_version".to_string(),
            emgpipe_io::schema::table_schema(&name).version.to_string(),
        ),
        ("emgpipe.schema".to_string(), name),
    ]
    .into();
    let schema = Arc::new(Schema::new_with_metadata(
        first.schema().fields().clone(),
        metadata,
    ));
    let batches: Vec<_> = batches
        .into_iter()
        .map(|b| b.with_schema(schema.clone()))
        .collect::<Result<_, _>>()
        .with_context(|| format!("{table}: the subjects' tables differ in their columns"))?;
    let merged = arrow_select::concat::concat_batches(&schema, &batches)
        .with_context(|| format!("{table}: the subjects' tables differ in their columns"))?;
    write_parquet(out, &[merged], &provenance)?;
    Ok(())
}

/// The merge's key: every subject's stamps and the settings of the cohort's own replay.
fn merge_key(
    roots: &[(String, PathBuf)],
    replay: &emgpipe_replay::ReplayConfig,
    analyze: &emgpipe_analyze::AnalyzeConfig,
    dataset: &str,
    controllers: bool,
) -> String {
    let stamps: Vec<(String, Vec<Option<String>>)> = roots
        .iter()
        .map(|(id, path)| {
            let keys = Stage::ALL
                .iter()
                .map(|s| read_stamp(path, s.name()).map(|st| st.key))
                .collect();
            (id.clone(), keys)
        })
        .collect();
    let text = serde_json::json!({
        "dataset": dataset,
        "stamps": stamps,
        "replay": cohort_replay(replay),
        "analyze": analyze,
        "controllers": controllers,
        "emgpipe_version": env!("CARGO_PKG_VERSION"),
    })
    .to_string();
    emgpipe_io::sha256_hex(text.as_bytes())
}

/// Builds `<root>/<stage>/` and `<root>/report/` from the subjects' roots. With `controllers`
/// it also runs the controller analysis and the cohort's synthetic replay studies (the
/// exoskeleton's part: off for datasets without one, [`crate::cohort::has_exoskeleton`]).
pub fn merge(
    root: &Path,
    manifest: &Manifest,
    replay: &emgpipe_replay::ReplayConfig,
    analyze: &emgpipe_analyze::AnalyzeConfig,
    force: bool,
    controllers: bool,
) -> Result<MergeSummary> {
    let _lock = SubjectLock::acquire(&root.join(".merge.lock"), || {
        crate::cli::say_line("merge: another emgpipe process is merging this root; waiting")
    })?;
    let roots: Vec<(String, PathBuf)> = subject_roots(root, manifest)
        .into_iter()
        .filter(|(_, p)| read_stamp(p, Stage::Ingest.name()).is_some())
        .collect();
    let mut missing: Vec<String> = manifest
        .subjects
        .iter()
        .map(|s| s.id.clone())
        .filter(|id| !roots.iter().any(|(r, _)| r == id))
        .collect();
    missing.sort();
    let key = merge_key(&roots, replay, analyze, &manifest.dataset.name, controllers);
    let stamp_path = root.join(".stamps/merge.json");
    let mut summary = MergeSummary {
        subjects: roots.iter().map(|(id, _)| id.clone()).collect(),
        missing,
        tables: 0,
        linked: 0,
        up_to_date: false,
        report: None,
        analysis: None,
    };
    let report_index = root.join("report/index.html");
    if !force
        && std::fs::read_to_string(&stamp_path).is_ok_and(|k| k == key)
        && (report_index.exists() || !root.join("validate").exists())
    {
        summary.up_to_date = true;
        return Ok(summary);
    }
    let scratch = root.join(".merge-tmp");
    let old = root.join(".merge-old");
    for dir in [&scratch, &old] {
        if dir.exists() {
            std::fs::remove_dir_all(dir).with_context(|| dir.display().to_string())?;
        }
    }
    // The analysis first: the cohort's VSwing replay may take its designed OFAC gains.
    if controllers && !roots.is_empty() {
        let analyzed = emgpipe_analyze::analyze_dataset(&OutputLayout::new(&scratch), analyze)
            .with_context(|| "the analysis (frequency responses, stability, OFAC design)")?;
        summary.tables += analyzed.tables;
        summary.analysis = Some(analyzed.analysis);
    }
    for stage in Stage::ALL {
        let name = stage.name();
        let target = scratch.join(name);
        let mut tables: BTreeMap<PathBuf, Vec<(String, PathBuf)>> = BTreeMap::new();
        for (id, sroot) in &roots {
            // Only a stage that finished (its stamp is there) goes in.
            if read_stamp(sroot, name).is_none() {
                continue;
            }
            let dir = sroot.join(name);
            for relative in files_under(&dir) {
                let from = dir.join(&relative);
                if relative.parent() == Some(Path::new("")) {
                    if relative.extension().is_some_and(|e| e == "parquet") {
                        tables.entry(relative).or_default().push((id.clone(), from));
                    }
                } else {
                    link_or_copy(&from, &target.join(&relative))?;
                    summary.linked += 1;
                }
            }
        }
        if stage == Stage::Replay && controllers && !roots.is_empty() {
            // The synthetic studies, once for the cohort; their summary rows come first.
            let synthetic = scratch.join("synthetic");
            let design = scratch.join(emgpipe_replay::DESIGN_TABLE);
            if design.exists() {
                link_or_copy(&design, &synthetic.join(emgpipe_replay::DESIGN_TABLE))?;
            }
            let ran = emgpipe_replay::replay_dataset(
                &OutputLayout::new(&synthetic),
                &cohort_replay(replay),
                &|_, _| {},
            )
            .with_context(|| "the cohort's replay studies (sit-to-stand, VSwing)")?;
            for relative in files_under(&synthetic.join("replay/series")) {
                link_or_copy(
                    &synthetic.join("replay/series").join(&relative),
                    &target.join("series").join(&relative),
                )?;
            }
            if !ran.runs.is_empty() {
                tables
                    .entry(PathBuf::from("replay_summary.parquet"))
                    .or_default()
                    .insert(
                        0,
                        (
                            "cohort".into(),
                            synthetic.join("replay/replay_summary.parquet"),
                        ),
                    );
            }
        }
        for (relative, parts) in &tables {
            if stage == Stage::Validate && relative == Path::new("validation_summary.parquet") {
                continue;
            }
            concatenate(
                parts,
                root,
                &relative.display().to_string(),
                &target.join(relative),
            )?;
            summary.tables += 1;
        }
        if stage == Stage::Validate {
            let metrics = target.join("validation_metrics.parquet");
            if metrics.exists() {
                let rows = emgpipe_validate::aggregate::summarize(&metrics)
                    .with_context(|| format!("aggregating {}", metrics.display()))?;
                let provenance = emgpipe_io::Provenance::new(
                    "merge",
                    serde_json::json!({"validate": emgpipe_validate::ValidateConfig::default()}),
                )
                .with_input(
                    "validate/validation_metrics.parquet",
                    sha256_file(&metrics)?,
                );
                write_parquet(
                    &target.join("validation_summary.parquet"),
                    &[emgpipe_validate::tables::summary_table(&rows)?],
                    &provenance,
                )?;
                summary.tables += 1;
            }
        }
    }
    // Into place, one stage folder at a time; a stage no subject reached loses its old folder.
    std::fs::create_dir_all(&old).with_context(|| old.display().to_string())?;
    for stage in Stage::ALL
        .iter()
        .map(|s| s.name())
        .chain(["analyze", "report"])
    {
        let current = root.join(stage);
        if current.exists() {
            std::fs::rename(&current, old.join(stage))
                .with_context(|| format!("moving {} aside", current.display()))?;
        }
        let built = scratch.join(stage);
        if built.exists() {
            std::fs::rename(&built, &current)
                .with_context(|| format!("moving {} into place", current.display()))?;
        }
    }
    std::fs::remove_dir_all(&old).with_context(|| old.display().to_string())?;
    std::fs::remove_dir_all(&scratch).with_context(|| scratch.display().to_string())?;
    if root.join("calibrate/calibration_summary.parquet").exists()
        && root.join("validate/validation_summary.parquet").exists()
    {
        summary.report = Some(
            emgpipe_report::report_dataset(
                &OutputLayout::new(root),
                &manifest.dataset.name,
                &manifest.dataset.protocol,
            )
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("reporting {}", root.display()))?,
        );
    }
    write_bytes_atomic(&stamp_path, key.as_bytes())?;
    Ok(summary)
}
