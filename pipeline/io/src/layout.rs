//! Where every stage's tables live: one output root, one folder per stage, Hive-style
//! per-trial tables. Every stage's I/O edge takes an [`OutputLayout`] (with the manifest when
//! it reads the dataset's trials) and asks it for paths, so no stage spells another's folder
//! names, and a cohort's per-subject roots are laid out exactly like a whole run's.
//!
//! ```text
//! <root>/ingest/raw_emg/subject=<id>/trial=<id>.parquet      trial tables (Hive-style)
//! <root>/ingest/trial_manifest.parquet                       stage tables
//! <root>/validate/series/subject=<id>/trial=<id>.parquet
//! <root>/replay/series/run=<id>.parquet
//! <root>/report/index.html
//! ```

use std::path::{Path, PathBuf};

/// A trial that a stage could not take, and why. Every stage lists these instead of stopping at
/// the first bad trial; `trial_id` is `*` when the whole subject was rejected.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejected {
    /// The manifest's subject id.
    pub subject_id: String,
    /// The manifest's trial id (`*` for the whole subject).
    pub trial_id: String,
    /// What was wrong, naming the file, channel and sample or time where there is one.
    pub reason: String,
}

impl Rejected {
    /// A rejected manifest trial.
    pub fn trial(trial: &crate::manifest::Trial, reason: String) -> Self {
        Self {
            subject_id: trial.subject.clone(),
            trial_id: trial.id.clone(),
            reason,
        }
    }
}

/// The stages that write under an output root, in the order a run does them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Raw logs into canonical trial tables.
    Ingest,
    /// Filtered, rectified, normalized envelopes and knee torques.
    Condition,
    /// The fitted per-muscle parameters.
    Calibrate,
    /// NRMSE on the held-out trials (paper 000 Eq. 14).
    Validate,
    /// The controllers replayed against plant models.
    Replay,
    /// Frequency responses, stability and robust design of the controllers.
    Analyze,
    /// HTML pages and the Markdown summary.
    Report,
    /// Tables converted for other tools (`emgpipe export`).
    Export,
}

impl Stage {
    /// The stage's folder name under the output root.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Ingest => "ingest",
            Stage::Condition => "condition",
            Stage::Calibrate => "calibrate",
            Stage::Validate => "validate",
            Stage::Replay => "replay",
            Stage::Analyze => "analyze",
            Stage::Report => "report",
            Stage::Export => "export",
        }
    }
}

/// The paths of one output root (a whole run's, or one subject's in a cohort).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputLayout {
    root: PathBuf,
}

impl OutputLayout {
    /// The layout under `root`; nothing is created.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The output root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `<root>/<stage>`.
    pub fn stage_dir(&self, stage: Stage) -> PathBuf {
        self.root.join(stage.name())
    }

    /// `<root>/<stage>/<table>.parquet`: a stage-level table.
    pub fn table_path(&self, stage: Stage, table: &str) -> PathBuf {
        self.stage_dir(stage).join(format!("{table}.parquet"))
    }

    /// Writes a stage-level table to [`table_path`](Self::table_path), atomically and with its
    /// provenance (see [`write_parquet`](crate::write_parquet)).
    pub fn write_table(
        &self,
        stage: Stage,
        table: &str,
        batch: &arrow_array::RecordBatch,
        provenance: &crate::Provenance,
    ) -> Result<(), crate::IoError> {
        crate::write_parquet(
            &self.table_path(stage, table),
            std::slice::from_ref(batch),
            provenance,
        )
    }

    /// `<root>/<stage>/<table>/subject=<id>/trial=<id>.parquet`: one trial's table.
    pub fn trial_table_path(
        &self,
        stage: Stage,
        table: &str,
        subject_id: &str,
        trial_id: &str,
    ) -> PathBuf {
        self.stage_dir(stage)
            .join(table)
            .join(format!("subject={subject_id}"))
            .join(format!("trial={trial_id}.parquet"))
    }

    /// `<root>/replay/series`: the folder of the replayed runs' time series.
    pub fn replay_series_dir(&self) -> PathBuf {
        self.stage_dir(Stage::Replay).join("series")
    }

    /// `<root>/replay/series/run=<id>.parquet`: one replayed run's time series.
    pub fn replay_series_path(&self, run_id: &str) -> PathBuf {
        self.replay_series_dir()
            .join(format!("run={run_id}.parquet"))
    }

    /// `<root>/report/<file>`: a page (or the summary) of the report.
    pub fn report_file(&self, file: &str) -> PathBuf {
        self.stage_dir(Stage::Report).join(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_follow_the_documented_layout() {
        let layout = OutputLayout::new("out");
        assert_eq!(
            layout.trial_table_path(Stage::Ingest, "raw_emg", "S01", "T02"),
            Path::new("out/ingest/raw_emg/subject=S01/trial=T02.parquet")
        );
        assert_eq!(
            layout.table_path(Stage::Validate, "validation_summary"),
            Path::new("out/validate/validation_summary.parquet")
        );
        assert_eq!(
            layout.replay_series_path("r7"),
            Path::new("out/replay/series/run=r7.parquet")
        );
        assert_eq!(
            layout.report_file("index.html"),
            Path::new("out/report/index.html")
        );
    }
}
