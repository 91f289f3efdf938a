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

use emgpipe_io::columns::{f64_values, read_table};
use emgpipe_io::{sha256_file, write_parquet, IoError, Provenance};
use rayon::prelude::*;

pub use recorded::RecordedTrial;
pub use study::{plan_and_run, ReplayConfig, Run};

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{0}")]
    Config(String),
}

/// A recorded trial that could not be replayed, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectedTrial {
    pub path: String,
    pub reason: String,
}

#[derive(Debug, Clone)]
pub struct ReplaySummary {
    pub runs: Vec<Run>,
    pub rejected: Vec<RejectedTrial>,
    pub out_dir: PathBuf,
    pub series_written: usize,
}

/// The validated trials under `<root>/validate/series`, sorted by path.
fn series_files(root: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let Ok(subjects) = std::fs::read_dir(root.join("validate/series")) else {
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
    let origin = path.display().to_string();
    let batch = read_table(path).map_err(|e| e.to_string())?;
    let subject = partition_value(path, "subject").ok_or("no subject= in the path")?;
    let trial = partition_value(path, "trial").ok_or("no trial= in the path")?;
    RecordedTrial::new(
        subject,
        trial,
        f64_values(&batch, "time_s", &origin)?,
        f64_values(&batch, "knee_angle_rad", &origin)?,
        f64_values(&batch, "model_torque_nm", &origin)?,
        f64_values(&batch, "stiffness_trend_index_nm", &origin)?,
    )
    .map_err(|e| format!("{origin}: {e}"))
}

/// Runs the configured studies (recorded inputs from `<root>/validate/series`, when present) and
/// writes `<root>/replay/`.
pub fn replay_dataset(
    root: &Path,
    config: &ReplayConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ReplaySummary, ReplayError> {
    config.validate().map_err(ReplayError::Config)?;
    let out_dir = root.join("replay");
    let files = if config.recorded.enabled {
        series_files(root)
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
    for (path, result) in loaded {
        let relative = path
            .strip_prefix(root)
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
    let series_dir = out_dir.join("series");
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
            &out_dir
                .join("series")
                .join(format!("run={}.parquet", run.run_id)),
            &[tables::series_table(run)?],
            &provenance,
        )
    })?;
    write_parquet(
        &out_dir.join("replay_summary.parquet"),
        &[tables::summary_table(&runs)?],
        &provenance,
    )?;
    Ok(ReplaySummary {
        series_written: written.len(),
        runs,
        rejected,
        out_dir,
    })
}
