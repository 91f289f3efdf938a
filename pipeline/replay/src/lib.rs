//! Replay: the controllers of paper 000 (tele-impedance, §5–6) and paper 001 (OFAC) against
//! plant models, with baselines, at the 1 kHz controller rate — "replayed controller studies".
//!
//! The pure core:
//! - plants: [`plant::SeaKnee`] (paper 000 Eq. 17–18, gravity sign read for a flexion-positive
//!   knee angle, see its docs) and [`vswing::VSwing`] (paper 001 §4: the nonlinear two-link
//!   VSwing model the paper omits, derived and documented there, and its linearization Eq. 25–31);
//! - controllers: [`controller`] (tele-impedance Eq. 11/15/16 with its inner torque loop and the
//!   limits of paper 000 Table 2; zero torque; torque amplification; motor off) and
//!   [`ofac::Ofac`] (paper 001 Eq. 1/28) with the high-gain observer [`observer`] (Eq. 47);
//! - inputs: synthetic ([`profiles::TrackingHuman`] sit-to-stand, [`ofac::Harmonic`] VSwing)
//!   or recorded ([`recorded`]: a validated trial's τ̂_h and STI);
//! - [`integrate::rk4_step`], [`replay::replay`], [`ofac::replay_vswing`];
//! - [`study`]: the runs of a configuration (controllers × inputs × sweeps), run in parallel,
//!   with their summaries.
//!
//! The I/O edge, [`replay_dataset`], reads `validate/series/` and writes
//! `replay/replay_summary.parquet` and `replay/series/run=<id>.parquet`.
//! ```
//! use emgpipe_replay::controller::{TeleImpedance, TeleImpedanceSettings};
//! use emgpipe_replay::plant::{SeaKnee, SeaKneeParameters};
//! use emgpipe_replay::profiles::{MinimumJerk, TrackingHuman};
//! use emgpipe_replay::replay::replay;
//! let plant = SeaKnee::new(SeaKneeParameters::default());
//! let seated = 90f64.to_radians();
//! let mut human = TrackingHuman {
//!     plant,
//!     trajectory: MinimumJerk { from_rad: seated, to_rad: 0.1, start_s: 0.0, duration_s: 2.0 },
//!     stiffness_nm_per_rad: 300.0,
//!     damping_nm_s_per_rad: 30.0,
//!     sti_torque_scale_nm: 200.0,
//!     weight_transfer_s: 0.3,
//! };
//! let mut controller = TeleImpedance::new(TeleImpedanceSettings::default()).unwrap();
//! let series = replay(&plant, &mut controller, &mut human, [seated, 0.0, seated, 0.0], 3.0, 1000.0, 1);
//! println!("{:?}", emgpipe_replay::study::RunSeries::from(series).summary());
//! ```

pub mod config;
pub mod controller;
/// The integrator and the observer live in the model crate (conditioning uses the observer
/// too); re-exported so the replay's own paths stay.
pub use emgpipe_model::{integrate, observer};
pub mod ofac;
pub mod plant;
pub mod profiles;
pub mod recorded;
pub mod replay;
pub mod study;
pub mod tables;
pub mod vswing;

use std::path::{Path, PathBuf};

use emgpipe_io::columns::TableColumns;
use emgpipe_io::{
    sha256_file, write_parquet, IoError, OutputLayout, Provenance, Stage, StageError,
};
use rayon::prelude::*;

pub use config::{GainSource, ReplayConfig};
pub use recorded::RecordedTrial;
pub use study::{plan_and_run, Run};

/// Why the replay could not run at all (a bad recorded trial is listed in [`ReplaySummary::rejected`] instead).
pub type ReplayError = StageError;

/// A recorded trial that could not be replayed, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectedTrial {
    /// The series file, relative to the output root.
    pub path: String,
    /// Why it could not be read.
    pub reason: String,
}

/// What [`replay_dataset`] did.
#[derive(Debug, Clone)]
pub struct ReplaySummary {
    /// Every run, sorted by id.
    pub runs: Vec<Run>,
    /// Recorded trials that could not be read.
    pub rejected: Vec<RejectedTrial>,
    /// The `replay/` folder written.
    pub out_dir: PathBuf,
    /// Runs whose time series were written (`max_series` caps it).
    pub series_written: usize,
}

/// The validated trials under `<root>/validate/series`, sorted by path.
fn series_files(layout: &OutputLayout) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let Ok(subjects) = std::fs::read_dir(layout.stage_dir(Stage::Validate).join("series")) else {
        return files;
    };
    for subject in subjects.flatten() {
        if let Ok(trials) = std::fs::read_dir(subject.path()) {
            files.extend(
                trials
                    .flatten()
                    .map(|t| t.path())
                    .filter(|p| p.extension().is_some_and(|e| e == "parquet")),
            );
        }
    }
    files.sort();
    files
}

fn partition_value(path: &Path, key: &str) -> Option<String> {
    path.iter()
        .filter_map(|c| c.to_str())
        .find_map(|c| c.strip_prefix(&format!("{key}=")))
        .map(|v| v.trim_end_matches(".parquet").to_string())
}

fn read_recorded(path: &Path) -> Result<RecordedTrial, String> {
    let table = TableColumns::read(path)?;
    let subject = partition_value(path, "subject").ok_or("no subject= in the path")?;
    let trial = partition_value(path, "trial").ok_or("no trial= in the path")?;
    RecordedTrial::new(
        subject,
        trial,
        table.f64("time_s")?,
        table.f64("knee_angle_rad")?,
        table.f64("model_torque_nm")?,
        table.f64("stiffness_trend_index_nm")?,
    )
    .map_err(|e| format!("{}: {e}", table.origin()))
}

/// Where [`replay_dataset`] reads the designed OFAC gains, relative to the output root.
pub const DESIGN_TABLE: &str = "analyze/analysis_design.parquet";

/// With `vswing.gains = "designed"`, the configuration whose `vswing.alpha`, `vswing.beta_s`
/// are the optimum of paper 001 Eq. 14 that the analyze stage wrote to `design_table` (the row
/// of `vswing.design_case` and `vswing.design_reading`), and the table's hash for the
/// provenance. Otherwise the configuration as it is and no hash.
///
/// The design is read from the analyze stage's table, not recomputed, so the replay runs the
/// very gains the analysis page reports (the analyze crate depends on this one for its plant,
/// so data flows analyze → replay through the file).
pub fn resolve_designed_gains(
    config: &ReplayConfig,
    design_table: &Path,
) -> Result<(ReplayConfig, Option<String>), ReplayError> {
    let v = &config.vswing;
    if !v.enabled || v.gains != GainSource::Designed {
        return Ok((config.clone(), None));
    }
    let origin = design_table.display().to_string();
    if !design_table.exists() {
        return Err(ReplayError::Config(format!(
            "vswing.gains = \"designed\" reads {origin}, which is missing: run `emgpipe analyze` \
             on this output root (or `emgpipe run`) first, or set vswing.gains = \"configured\""
        )));
    }
    let read = || -> Result<_, String> {
        let table = TableColumns::read(design_table)?;
        Ok((
            table.batch().num_rows(),
            table.opt_text("case")?,
            table.opt_text("reading")?,
            table.bool("found")?,
            table.opt_f64("alpha")?,
            table.opt_f64("beta_s")?,
        ))
    };
    let (rows, cases, readings, found, alpha, beta) = read().map_err(ReplayError::Config)?;
    let Some(row) = (0..rows).find(|&i| {
        cases[i].as_deref() == Some(v.design_case.as_str())
            && readings[i].as_deref() == Some(v.design_reading.as_str())
    }) else {
        let have: Vec<String> = (0..rows)
            .map(|i| {
                format!(
                    "{}/{}",
                    cases[i].as_deref().unwrap_or("?"),
                    readings[i].as_deref().unwrap_or("?")
                )
            })
            .collect();
        return Err(ReplayError::Config(format!(
            "{origin} has no design for vswing.design_case = {:?}, vswing.design_reading = {:?} \
             (it has {})",
            v.design_case,
            v.design_reading,
            have.join(", ")
        )));
    };
    let (Some(a), Some(b), true) = (alpha[row], beta[row], found[row]) else {
        return Err(ReplayError::Config(format!(
            "{origin}: design case {:?} under reading {:?} found no (α, β) meeting every \
             constraint of Eq. 14, so there is no designed gain to replay; set \
             vswing.gains = \"configured\" or relax the case in [analyze.ofac]",
            v.design_case, v.design_reading
        )));
    };
    let mut resolved = config.clone();
    resolved.vswing.alpha = a;
    resolved.vswing.beta_s = b;
    Ok((resolved, Some(sha256_file(design_table)?)))
}

/// Runs the configured studies (recorded inputs from `<root>/validate/series`, when present) and
/// writes `<root>/replay/`. With `vswing.gains = "designed"` the OFAC gains come from
/// `<root>/analyze/analysis_design.parquet` ([`resolve_designed_gains`]).
pub fn replay_dataset(
    layout: &OutputLayout,
    config: &ReplayConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ReplaySummary, ReplayError> {
    config.validate().map_err(ReplayError::Config)?;
    let (config, design_hash) = resolve_designed_gains(config, &layout.root().join(DESIGN_TABLE))?;
    let config = &config;
    let out_dir = layout.stage_dir(Stage::Replay);
    let files = if config.recorded.enabled {
        series_files(layout)
    } else {
        Vec::new()
    };
    let loaded: Vec<(PathBuf, Result<RecordedTrial, String>)> = files
        .par_iter()
        .map(|p| (p.clone(), read_recorded(p)))
        .collect();
    let mut recorded = Vec::new();
    let mut rejected = Vec::new();
    let mut provenance = Provenance::new("replay", serde_json::json!({ "replay": config }));
    if let Some(hash) = design_hash {
        provenance = provenance.with_input(DESIGN_TABLE, hash);
    }
    for (path, result) in loaded {
        let relative = path
            .strip_prefix(layout.root())
            .unwrap_or(&path)
            .display()
            .to_string();
        match result {
            Ok(trial) => {
                provenance = provenance.with_input(relative, sha256_file(&path)?);
                recorded.push(trial);
            }
            Err(reason) => rejected.push(RejectedTrial {
                path: relative,
                reason,
            }),
        }
    }
    let runs = plan_and_run(config, &recorded, progress).map_err(ReplayError::Config)?;
    // The series folder holds this run's series only: a previous sweep's files would otherwise
    // sit beside them with no summary row.
    let series_dir = layout.replay_series_dir();
    if let Ok(entries) = std::fs::read_dir(&series_dir) {
        for entry in entries.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with("run=") && name.ends_with(".parquet") {
                std::fs::remove_file(entry.path()).map_err(|e| IoError::io(&entry.path(), e))?;
            }
        }
    }
    let written: Vec<&Run> = runs.iter().take(config.max_series).collect();
    written.par_iter().try_for_each(|run| {
        write_parquet(
            &layout.replay_series_path(&run.run_id),
            &[tables::series_table(run)?],
            &provenance,
        )
    })?;
    let table = tables::summary_table(&runs)?;
    layout.write_table(Stage::Replay, "replay_summary", &table, &provenance)?;
    Ok(ReplaySummary {
        series_written: written.len(),
        runs,
        rejected,
        out_dir,
    })
}
