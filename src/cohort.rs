//! A cohort run: subjects go through the stages one at a time, each into its own output root
//! (`<root>/subjects/subject=<id>/`), and a stage whose stamp is up to date is skipped; the
//! merge step then builds the cohort's tables and the report under `<root>/<stage>/`.
//!
//! Why one subject at a time: memory then holds one subject's trials, whatever the cohort's
//! size, and the trials of a subject (and a calibration's samples) already fill the cores.
//! The stamps, keys and locks are `emgpipe_io::cohort`'s; this module decides what each stage
//! of a subject is given and what it reports.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use emgpipe_io::cohort::{
    clear_stage, read_stamp, stage_key, subject_root, write_stamp, Stamp, SubjectLock,
};
use emgpipe_io::{sha256_file, Manifest, OutputLayout, Rejected};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::run_config::RunConfig;

/// The stages a subject goes through, in order: the subset of [`emgpipe_io::Stage`] that runs
/// per subject (analyze and report run once, at the merge). Its own enum so that the matches
/// over it stay exhaustive; folder names come from the layout's stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Ingest,
    Condition,
    Calibrate,
    Validate,
    Replay,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Ingest,
        Stage::Condition,
        Stage::Calibrate,
        Stage::Validate,
        Stage::Replay,
    ];

    /// The output folder's stage.
    pub fn output(self) -> emgpipe_io::Stage {
        use emgpipe_io::Stage as Out;
        match self {
            Stage::Ingest => Out::Ingest,
            Stage::Condition => Out::Condition,
            Stage::Calibrate => Out::Calibrate,
            Stage::Validate => Out::Validate,
            Stage::Replay => Out::Replay,
        }
    }

    /// The folder name under an output root, and the stamp's name.
    pub fn name(self) -> &'static str {
        self.output().name()
    }
}

/// Whether the dataset has an exoskeleton (a series elastic actuator's stiffness K_s): only
/// then do the controller stages (replay, the controller analysis) run by default.
pub fn has_exoskeleton(manifest: &Manifest) -> bool {
    manifest.sensors.series_stiffness_nm_per_rad.is_some()
}

/// Parses `--stages`: a range `ingest..validate` or a comma-separated list of stage names
/// (`ingest`, `condition`, `calibrate`, `validate`, `replay`, and `analyze` for the merge's
/// controller analysis). Returns the subject stages and whether the controller analysis runs.
pub fn parse_stages(text: &str) -> Result<(Vec<Stage>, bool), String> {
    const NAMES: [&str; 6] = [
        "ingest",
        "condition",
        "calibrate",
        "validate",
        "replay",
        "analyze",
    ];
    let position = |name: &str| {
        NAMES.iter().position(|n| *n == name.trim()).ok_or_else(|| {
            format!(
                "--stages: unknown stage {name:?} (stages: {})",
                NAMES.join(", ")
            )
        })
    };
    let chosen: Vec<usize> = match text.split_once("..") {
        Some((a, b)) => {
            let (a, b) = (position(a)?, position(b)?);
            if a > b {
                return Err(format!("--stages {text}: the range runs backwards"));
            }
            (a..=b).collect()
        }
        None => text.split(',').map(position).collect::<Result<_, _>>()?,
    };
    let stages = Stage::ALL
        .iter()
        .enumerate()
        .filter(|(i, _)| chosen.contains(i))
        .map(|(_, s)| *s)
        .collect();
    Ok((stages, chosen.contains(&5)))
}

/// What a cohort run is given: the dataset, where outputs go, and every stage's settings.
pub struct CohortRun<'a> {
    pub manifest: &'a Manifest,
    pub data_root: &'a Path,
    pub root: &'a Path,
    pub config: &'a RunConfig,
    pub nominal: &'a emgpipe_model::ParameterSet,
    /// Redo every stage, stamps or not.
    pub force: bool,
}

/// How one stage of one subject went.
#[derive(Debug, Clone)]
pub enum StageOutcome {
    Done { seconds: f64 },
    Skipped,
    Failed(String),
}

/// What one stage did on one subject: (trial, reason) rejected, facts for the stamp, a note.
type StageResult = (Vec<(String, String)>, serde_json::Value, String);

/// One subject's run: each stage it reached, the trials rejected on the way (with reasons,
/// stamps included, so a skipped stage still lists them) and a one-line note.
#[derive(Debug, Clone)]
pub struct SubjectRun {
    pub subject_id: String,
    pub stages: Vec<(Stage, StageOutcome)>,
    pub rejected: Vec<(String, String)>,
    pub note: String,
}

impl SubjectRun {
    pub fn skipped_all(&self) -> bool {
        self.stages
            .iter()
            .all(|(_, o)| matches!(o, StageOutcome::Skipped))
    }
    pub fn failed(&self) -> Option<&str> {
        self.stages.iter().find_map(|(_, o)| match o {
            StageOutcome::Failed(reason) => Some(reason.as_str()),
            _ => None,
        })
    }
}

/// The key of ingest's upstream: the subject's manifest (its entries and every dataset-level
/// section) and its input files' SHA-256 (a missing file hashes as `missing`, so ingest runs,
/// rejects the trial and says why).
fn ingest_upstream(manifest: &Manifest, data_root: &Path) -> Result<String> {
    let mut inputs = Vec::new();
    for trial in &manifest.trials {
        for file in emgpipe_ingest::trial_input_files(manifest, trial) {
            let digest = sha256_file(&data_root.join(&file)).unwrap_or_else(|_| "missing".into());
            inputs.push((file, digest));
        }
    }
    let text = serde_json::json!({ "manifest": manifest, "inputs": inputs }).to_string();
    Ok(emgpipe_io::sha256_hex(text.as_bytes()))
}

/// The replay a subject runs: its recorded trials only. The synthetic studies do not depend on
/// subjects; the merge runs them once for the cohort.
pub fn subject_replay(config: &emgpipe_replay::ReplayConfig) -> emgpipe_replay::ReplayConfig {
    let mut c = config.clone();
    c.sit_to_stand.enabled = false;
    c.vswing.enabled = false;
    c
}

/// The replay the merge runs for the cohort: the synthetic studies only.
pub fn cohort_replay(config: &emgpipe_replay::ReplayConfig) -> emgpipe_replay::ReplayConfig {
    let mut c = config.clone();
    c.recorded.enabled = false;
    c
}

impl CohortRun<'_> {
    /// Each stage's configuration as its key sees it.
    fn stage_config(&self, stage: Stage) -> serde_json::Value {
        match stage {
            Stage::Ingest => serde_json::Value::Null,
            Stage::Condition => serde_json::json!({ "condition": self.config.condition }),
            Stage::Calibrate => serde_json::json!({
                "calibration": self.config.calibration,
                "nominal": self.nominal,
            }),
            Stage::Validate => serde_json::json!({
                "validate": emgpipe_validate::ValidateConfig::default(),
                "nominal": self.nominal,
            }),
            Stage::Replay => serde_json::json!({ "replay": subject_replay(&self.config.replay) }),
        }
    }

    /// Runs `stages` for each subject of `subjects`, one subject at a time.
    pub fn run(&self, subjects: &[String], stages: &[Stage]) -> Vec<SubjectRun> {
        let bars = MultiProgress::new();
        let subject_bar = bars.add(ProgressBar::new(subjects.len() as u64));
        subject_bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>10} [{bar:40}] {pos}/{len} subjects {msg} ({elapsed}, eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        subject_bar.set_prefix("cohort");
        let trial_bar = bars.add(ProgressBar::new(0));
        trial_bar.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:40}] {pos}/{len} {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        let mut runs = Vec::with_capacity(subjects.len());
        for id in subjects {
            subject_bar.set_message(id.clone());
            let run = self.run_subject(id, stages, &trial_bar);
            let status = if run.failed().is_some() {
                "failed"
            } else if run.skipped_all() {
                "skipped (up to date)"
            } else {
                "done"
            };
            let line = format!("  {id}: {status}; {}", run.note);
            bars.suspend(|| crate::cli::say_line(&line));
            subject_bar.inc(1);
            runs.push(run);
        }
        trial_bar.finish_and_clear();
        subject_bar.finish_and_clear();
        runs
    }

    fn run_subject(&self, id: &str, stages: &[Stage], bar: &ProgressBar) -> SubjectRun {
        let manifest = self.manifest.only_subject(id);
        let sroot = subject_root(self.root, id);
        let mut run = SubjectRun {
            subject_id: id.to_string(),
            stages: Vec::new(),
            rejected: Vec::new(),
            note: String::new(),
        };
        let lock = SubjectLock::acquire(&sroot.join(".lock"), || {
            let line = format!("  {id}: another emgpipe process is working on it; waiting");
            bar.suspend(|| crate::cli::say_line(&line));
        });
        let _lock = match lock {
            Ok(lock) => lock,
            Err(e) => {
                run.stages
                    .push((Stage::Ingest, StageOutcome::Failed(e.to_string())));
                run.note = e.to_string();
                return run;
            }
        };
        // Hashing the inputs is only needed when ingest is among the stages.
        let mut key = if stages.contains(&Stage::Ingest) {
            match ingest_upstream(&manifest, self.data_root) {
                Ok(k) => k,
                Err(e) => {
                    run.stages
                        .push((Stage::Ingest, StageOutcome::Failed(format!("{e:#}"))));
                    return run;
                }
            }
        } else {
            String::new()
        };
        let mut notes = Vec::new();
        for &stage in Stage::ALL.iter().filter(|s| stages.contains(s)) {
            // A stage chains from its upstream's key: the one computed just now when the
            // upstream ran in this process, else the one its stamp holds (`emgpipe condition
            // --subjects …` after an earlier ingest). A missing stamp names the command to run.
            let upstream = Stage::ALL.iter().take_while(|s| **s != stage).last();
            if let Some(upstream) = upstream.filter(|s| !stages.contains(s)) {
                match read_stamp(&sroot, upstream.name()) {
                    Some(stamp) => key = stamp.key,
                    None => {
                        let reason = format!(
                            "{} reads {}, which is missing: run `emgpipe {} --subjects {id}` (or `emgpipe run`) first",
                            stage.name(),
                            sroot.join(upstream.name()).display(),
                            upstream.name()
                        );
                        run.stages
                            .push((stage, StageOutcome::Failed(reason.clone())));
                        notes.push(reason);
                        break;
                    }
                }
                if upstream == &Stage::Calibrate
                    && read_stamp(&sroot, upstream.name()).is_some_and(|s| s.facts["fitted"] == 0)
                {
                    notes.push(
                        "not calibrated (no calibration trial with a measured torque)".into(),
                    );
                    break;
                }
            }
            key = stage_key(&key, stage.name(), &self.stage_config(stage));
            let stamp = read_stamp(&sroot, stage.name());
            if let Some(stamp) =
                stamp.filter(|s| !self.force && s.key == key && sroot.join(stage.name()).is_dir())
            {
                run.rejected.extend(stamp.rejected.iter().cloned());
                run.stages.push((stage, StageOutcome::Skipped));
                notes.push(format!("{} skipped", stage.name()));
                if stage == Stage::Calibrate && stamp.facts["fitted"] == 0 {
                    notes.push("no calibration trial with a measured torque: stops here".into());
                    break;
                }
                continue;
            }
            let started = Instant::now();
            let result = clear_stage(&sroot, stage.name())
                .map_err(anyhow::Error::from)
                .and_then(|()| self.do_stage(stage, &manifest, &sroot, bar));
            match result {
                Ok((rejected, facts, note)) => {
                    let stamp = Stamp {
                        stage: stage.name().into(),
                        key: key.clone(),
                        emgpipe_version: env!("CARGO_PKG_VERSION").into(),
                        rejected: rejected.clone(),
                        facts: facts.clone(),
                    };
                    if let Err(e) = write_stamp(&sroot, &stamp) {
                        run.stages
                            .push((stage, StageOutcome::Failed(e.to_string())));
                        notes.push(e.to_string());
                        break;
                    }
                    run.stages.push((
                        stage,
                        StageOutcome::Done {
                            seconds: started.elapsed().as_secs_f64(),
                        },
                    ));
                    run.rejected.extend(rejected);
                    notes.push(note);
                    if stage == Stage::Calibrate && facts["fitted"] == 0 {
                        notes
                            .push("no calibration trial with a measured torque: stops here".into());
                        break;
                    }
                }
                Err(e) => {
                    let reason = format!("{}: {e:#}", stage.name());
                    run.stages
                        .push((stage, StageOutcome::Failed(reason.clone())));
                    notes.push(reason);
                    break;
                }
            }
        }
        run.note = notes.join(", ");
        run
    }

    /// Runs one stage on one subject's root; returns the rejected trials, the facts for the
    /// stamp and a short note.
    fn do_stage(
        &self,
        stage: Stage,
        manifest: &Manifest,
        sroot: &Path,
        bar: &ProgressBar,
    ) -> Result<StageResult> {
        let rejected = |list: &[Rejected]| -> Vec<(String, String)> {
            list.iter()
                .map(|r| (r.trial_id.clone(), r.reason.clone()))
                .collect()
        };
        let layout = OutputLayout::new(sroot);
        bar.set_prefix(stage.name());
        bar.set_position(0);
        bar.set_length(manifest.trials.len() as u64);
        bar.set_message("trials");
        Ok(match stage {
            Stage::Ingest => {
                let s =
                    emgpipe_ingest::ingest_dataset(manifest, self.data_root, &layout, &|event| {
                        if let emgpipe_ingest::IngestProgress::TrialDone = event {
                            bar.inc(1)
                        }
                    })?;
                (
                    rejected(&s.rejected),
                    serde_json::json!({ "accepted": s.accepted }),
                    format!("ingest {} trials", s.accepted),
                )
            }
            Stage::Condition => {
                let s = emgpipe_condition::condition_dataset(
                    manifest,
                    &layout,
                    &self.config.condition,
                    &|| bar.inc(1),
                )?;
                (
                    rejected(&s.rejected),
                    serde_json::json!({ "conditioned": s.conditioned }),
                    format!("condition {}", s.conditioned),
                )
            }
            Stage::Calibrate => {
                bar.set_length(1);
                bar.set_message("subject");
                let s = emgpipe_calibrate::calibrate_dataset(
                    manifest,
                    &layout,
                    self.nominal,
                    &self.config.calibration,
                    &|_| bar.inc(1),
                )?;
                let note = match s.fits.first() {
                    // Counted as the solver sees them: a group's shared strength is one.
                    Some(fit) => format!(
                        "calibrate RMSE {:.2} N·m on {} trials (of {} free parameters {} at a bound)",
                        fit.rmse_nm,
                        fit.trials.len(),
                        emgpipe_calibrate::fit::distinct_columns(&fit.parameters),
                        emgpipe_calibrate::fit::distinct_columns(
                            fit.parameters.iter().filter(|p| p.at_bound)
                        ),
                    ),
                    None if !s.rejected.is_empty() => {
                        "calibrate: nothing fitted (the reasons are listed below)".into()
                    }
                    None => "calibrate: nothing to fit".into(),
                };
                (
                    rejected(&s.rejected),
                    serde_json::json!({ "fitted": s.fits.len() }),
                    note,
                )
            }
            Stage::Validate => {
                let s = emgpipe_validate::validate_dataset(
                    manifest,
                    &layout,
                    self.nominal,
                    &emgpipe_validate::ValidateConfig::default(),
                    &|| bar.inc(1),
                )?;
                let note = match s.summary.iter().find(|r| r.level == "subject") {
                    Some(row) => format!(
                        "validate NRMSE {:.1} % over {} trials (linear baseline {:.1} %, nominal {:.1} %, correlation {:.2}): {}",
                        100.0 * row.nrmse_mean,
                        row.trials,
                        100.0 * row.baseline_nrmse_mean,
                        100.0 * row.nominal_nrmse_mean,
                        row.correlation_mean,
                        crate::cli::verdict_phrase(row.verdict)
                    ),
                    None => format!("validate {} trials", s.trials.len()),
                };
                (rejected(&s.rejected), serde_json::Value::Null, note)
            }
            Stage::Replay => {
                let s = emgpipe_replay::replay_dataset(
                    &layout,
                    &subject_replay(&self.config.replay),
                    &|done, total| {
                        bar.set_length(total as u64);
                        bar.set_position(done as u64);
                    },
                )?;
                let list = s
                    .rejected
                    .iter()
                    .map(|r| (r.path.clone(), r.reason.clone()))
                    .collect();
                (
                    list,
                    serde_json::Value::Null,
                    format!("replay {} runs", s.runs.len()),
                )
            }
        })
    }
}

/// The folders of a cohort's per-subject roots that exist, sorted by subject id.
pub fn subject_roots(root: &Path, manifest: &Manifest) -> Vec<(String, PathBuf)> {
    let mut ids: Vec<String> = manifest.subjects.iter().map(|s| s.id.clone()).collect();
    ids.sort();
    ids.into_iter()
        .map(|id| {
            let path = subject_root(root, &id);
            (id, path)
        })
        .filter(|(_, p)| p.is_dir())
        .collect()
}

/// Prints the per-stage wall time summed over the subjects done (not the skipped).
pub fn stage_times(runs: &[SubjectRun]) -> String {
    Stage::ALL
        .iter()
        // The stages this run had (a dataset without an exoskeleton has no replay).
        .filter(|stage| {
            runs.iter()
                .any(|r| r.stages.iter().any(|(s, _)| s == *stage))
        })
        .map(|stage| {
            let seconds: f64 = runs
                .iter()
                .flat_map(|r| &r.stages)
                .filter(|(s, _)| s == stage)
                .map(|(_, o)| match o {
                    StageOutcome::Done { seconds, .. } => *seconds,
                    _ => 0.0,
                })
                .sum();
            // (max: a sum of nothing is −0.0, which would print as "-0.0 s")
            format!("{} {:.1} s", stage.name(), seconds.max(0.0))
        })
        .collect::<Vec<_>>()
        .join(", ")
}
