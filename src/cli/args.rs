//! The command line's words: every command, its arguments and their help (clap derive), and
//! how each stage's configuration file is loaded and checked before any work.

use super::*;

/// What `--help` says after the commands: the output root and the exit codes.
pub(super) const AFTER_HELP: &str = "\
Every stage command takes the same --out: the output root (default outputs/<dataset name>),
which holds one folder per stage (ingest/, condition/, calibrate/, validate/, replay/, report/).
A stage reads its upstream's folder there; if it is missing, the command says which command
makes it.

Exit status:
  0  every trial and subject went through
  2  some trials or subjects were rejected (each is listed with its reason; the others'
     outputs are written)
  1  an error: a bad command line, configuration or manifest, missing inputs, a write
     that failed (the message names the file, field or folder)";

/// emgpipe turns raw EMG and knee-exoskeleton logs into calibrated subject models.
///
/// The stages follow Karavas et al. 2015 (paper 000) and run as batch jobs, each writing
/// Parquet tables whose schemas live in `schemas/`:
///
///   ingest → condition → calibrate → validate → replay → report
///
/// Start with the bundled synthetic cohort (it ends by printing where the HTML report is):
///
///   emgpipe run --dataset datasets/sample
///
/// or make a new one with known true parameters:
///
///   emgpipe simulate --subjects 10 --out outputs/cohort10
#[derive(Parser)]
#[command(
    name = "emgpipe",
    version,
    about,
    long_about,
    verbatim_doc_comment,
    after_help = AFTER_HELP
)]
pub(super) struct Cli {
    #[command(subcommand)]
    pub(super) command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
pub(super) enum Encoding {
    /// ROS 2 CDR messages (ros2msg schemas), as `ros2 bag record` writes them.
    Cdr,
    /// JSON messages (jsonschema schemas).
    Json,
    /// CDR for S01, S03, …; JSON for S02, S04, …
    Alternate,
}

#[derive(Subcommand)]
pub(super) enum Command {
    /// Build a nominal parameter set from a CEINMS subject XML or an OpenSim model, and sweeps.
    ///
    /// Muscle properties come from the subject file (Fmax × strength coefficient, pennation,
    /// optimal fiber and tendon slack lengths) or, with --osim instead, from the model's muscles
    /// (Thelen2003Muscle and the other OpenSim muscle classes: max_isometric_force,
    /// pennation_angle_at_optimal, optimal_fiber_length, tendon_slack_length); Eq. 6's knee
    /// terms C0–C2 and its fixed multi-joint terms (hip flexion for rectus femoris and the long
    /// hamstrings, ankle angle for the gastrocnemii) are fitted by least squares to the sweeps'
    /// lengths and knee moment arms.
    /// Prints each unit's fit RMS. Example (the CEINMS-RT gait data):
    ///   emgpipe nominal --subject-xml ../shared/datasets/ceinmsrt-lowerlimb/data/gait2392_simbody_marker_ankle_knee_hip_r.xml \
    ///     --knee-hip-sweep ../shared/datasets/ceinmsrt-lowerlimb/derived/sweep_knee_hip.csv \
    ///     --knee-ankle-sweep ../shared/datasets/ceinmsrt-lowerlimb/derived/sweep_knee_ankle.csv \
    ///     --out datasets/ceinmsrt-nominal.toml
    #[command(verbatim_doc_comment)]
    Nominal(NominalArgs),
    /// Write a calibrated subject back out as a CEINMS subject XML.
    ///
    /// The subject's own CEINMS file (the one `emgpipe nominal` read) is the template: every
    /// byte stays as it is except, for each calibrated unit, strengthCoefficient (calibrated
    /// Fmax ÷ the template's maxIsometricForce: CEINMS multiplies the two), pennationAngle [deg],
    /// optimalFiberLength and tendonSlackLength. The last carries Eq. 6's calibrated C0: with a
    /// rigid tendon the fiber path is l_mt − l_s, so raising C0 by Δ from nominal is lowering
    /// l_s by Δ. Not representable in the subject file, and listed: C1, C2 of Eq. 6 (CEINMS
    /// takes the moment arms from OpenSim), A of Eq. 1 (CEINMS's shapeFactor is another
    /// convention), the electromechanical delay and the activation dynamics.
    /// Example, after `emgpipe run` on the CEINMS-RT data:
    ///   emgpipe ceinms-subject --calibration outputs/calibrate/calibration_parameters.parquet \
    ///     --subject S06 --nominal datasets/ceinmsrt-nominal.toml \
    ///     --template ../shared/datasets/ceinmsrt-lowerlimb/data/gait2392_simbody_marker_ankle_knee_hip_r.xml \
    ///     --out outputs/S06_ceinms_subject.xml
    #[command(verbatim_doc_comment)]
    CeinmsSubject(CeinmsSubjectArgs),
    /// Generate a synthetic cohort in the protocol of paper 000 Table 1, with ground truth.
    ///
    /// Each subject gets true model parameters within ±spread of nominal, 40 quasi-static trials
    /// (20 flexion standing, 20 extension seated, exoskeleton stiffness 0–200 N·m/rad) and two
    /// MVC trials. Output: <out>/manifest.toml, <out>/<subject>/<trial>.mcap (raw EMG at 2 kHz,
    /// encoders at 1 kHz) and <out>/ground_truth/*.parquet. Same seed, same bytes.
    #[command(verbatim_doc_comment)]
    Simulate(SimulateArgs),
    /// Read a dataset's raw logs into canonical, validated tables.
    ///
    /// The manifest's format picks the reader: mcap (the exoskeleton logger: JSON or ROS 2 CDR,
    /// zstd/lz4 chunks, indexed or scanned, EmgBatch or Float32/64MultiArray EMG), opensim
    /// (.sto/.mot: processed envelopes, inverse kinematics and dynamics) or delimited (CSV/TSV).
    /// Examples:
    ///   emgpipe ingest --dataset datasets/sample
    ///   emgpipe ingest --dataset datasets/ceinmsrt-lowerlimb.toml --data-root ../shared/datasets/ceinmsrt-lowerlimb
    ///   emgpipe ingest --dataset datasets/uci-lowerlimb.toml --data-root ../shared/datasets/uci-lowerlimb-semg
    /// Output: <out>/ingest/{raw_emg,raw_envelope,raw_geometry,raw_encoder}/subject=<id>/trial=<id>.parquet,
    /// <out>/ingest/trial_manifest.parquet and <out>/ingest/ingest_report.parquet (per trial: rows, rates,
    /// gaps, warnings, accepted or rejected with the reason). Validation rejects a trial for
    /// non-monotonic or duplicate time, a rate off the manifest, NaN/Inf, missing topics,
    /// columns or channels, unit mismatch, undecodable fields or messages; it warns for gaps,
    /// clipping at the ADC rails, truncated files (what was readable is kept). A rejected trial
    /// does not stop the others; the exit code is then 2.
    #[command(verbatim_doc_comment)]
    Ingest {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root; the tables go to <out>/ingest (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        selection: SelectionArgs,
    },
    /// Check a dataset before a batch: the manifest, every trial's files, and the configuration.
    ///
    /// Reads and validates every trial exactly as ingest would (files present, format, topics,
    /// channels and columns, clocks and rates against the manifest, units, values), checks the
    /// manifest's muscle names and the conditioning configuration against the dataset's rates,
    /// and writes nothing. Lists every problem with its location (file, trial, channel, line or
    /// time) and each trial's rates and warnings. Exit 0 when everything would go through, 2
    /// when some trials would be rejected, 1 for a bad manifest or configuration.
    ///   emgpipe check --dataset datasets/ceinmsrt-lowerlimb.toml --data-root ../shared/datasets/ceinmsrt-lowerlimb
    #[command(verbatim_doc_comment)]
    Check {
        #[command(flatten)]
        dataset: DatasetArgs,
        #[command(flatten)]
        conditioning: ConditionArgs,
    },
    /// Filter, rectify, envelope and normalize EMG; knee kinematics and Eq. 12-13 torques.
    ///
    /// Everything lands on the encoder clock.
    ///
    /// Reads <root>/ingest, writes <root>/condition/conditioned/subject=<id>/trial=<id>.parquet and
    /// <root>/condition/normalization.parquet. Chain: DC removal, 20-450 Hz 4th-order band-pass,
    /// 50 Hz (manifest mains) notch and 3rd harmonic, full-wave rectification, 6 Hz 4th-order
    /// low-pass, all zero-phase; normalization by the highest 0.5 s mean in each group's MVC trial
    /// (or the highest sample over all trials without one). Envelopes a dataset provides already
    /// processed (CEINMS-RT) pass through with their declared normalization. An external knee
    /// moment (inverse dynamics) is the measured torque. --condition-config changes any of it.
    #[command(verbatim_doc_comment)]
    Condition {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root holding ingest/ (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        conditioning: ConditionArgs,
        #[command(flatten)]
        selection: SelectionArgs,
    },
    /// Fit each muscle's parameters per subject (paper 000 §3.1, Eq. 1-9).
    ///
    /// The paper's seven per muscle (Fmax, ψo, lo_m, A, C0, C1, C2), except lo_m, which is held at
    /// nominal by default: with a rigid tendon, torque data cannot separate it from Fmax and
    /// C0-C2 (an exact scaling symmetry; `fixed = []` in --calibration-config frees it).
    /// Bounded nonlinear least squares (trust-region reflective, each parameter within ±10 % of
    /// the nominal gait2392 value) of the model torque against the measured torque of Eq. 13 over
    /// each subject's calibration trials (manifest role "calibration": the even-numbered trials of
    /// the Table 1 protocol). Subjects run in parallel.
    ///
    /// Reads <root>/condition, writes <root>/calibrate/calibration_{parameters,correlations,trace,summary}.parquet:
    /// fitted values, bound hits, standard errors and identifiability per parameter; the
    /// convergence trace and fit summary per solver start.
    #[command(verbatim_doc_comment)]
    Calibrate {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root holding condition/ (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        calibration: CalibrationArgs,
        #[command(flatten)]
        selection: SelectionArgs,
    },
    /// Score each calibrated model on its subject's held-out trials (paper 000 §3.2, Eq. 14).
    ///
    /// Held out: manifest role "validation" (the odd-numbered Table 1 trials). Per trial: NRMSE
    /// (RMSE / range of τ_measured = τ_g + τ_e), RMSE, R², peak error, lag-optimal correlation,
    /// and the nominal model's NRMSE as a baseline; aggregates per subject, task and cohort by
    /// polars lazy queries. Reads <root>/condition and <root>/calibrate, writes
    /// <root>/validate/{validation_metrics,validation_summary}.parquet and validate/series/.
    #[command(verbatim_doc_comment)]
    Validate {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root holding condition/ and calibrate/ (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Nominal parameter set the calibration started from (default: built-in gait2392).
        #[arg(long)]
        nominal: Option<PathBuf>,
        #[command(flatten)]
        selection: SelectionArgs,
    },
    /// Draw the reports: <root>/report/index.html (cohort), <subject>.html, summary.md.
    ///
    /// Self-contained HTML with SVG figures: per subject the calibration (parameters, bound
    /// hits, standard errors, identifiability, convergence) and every validation trial in the
    /// manner of paper 000 Fig. 4; the cohort's NRMSE distribution per task.
    #[command(verbatim_doc_comment)]
    Report {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root holding calibrate/ and validate/ (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Replay the controllers against plant models: "replayed controller studies".
    ///
    /// Three studies (each can be switched off or swept in the config):
    ///   sit_to_stand  paper 000 §6.2: a synthetic sit-to-stand on the human + series-elastic
    ///                 exoskeleton of Eq. 17-18, tele-impedance (Eq. 11/15/16) against torque
    ///                 amplification, zero torque and the motor off; K_max 30/60/120 N·m/rad.
    ///   vswing        paper 001 §7: the 20°, 5 rad/s VSwing harmonic on the linear (Eq. 26) and
    ///                 nonlinear two-link models, unassisted and with OFAC (Eq. 1, α 1.078,
    ///                 β 0.024, velocity from the high-gain observer of Eq. 47).
    ///   recorded      each validated trial's model torque τ̂_h and STI (validate/series) drive
    ///                 the tele-impedance controller and the baselines.
    /// Every run is integrated by RK4 at the 1 kHz controller rate; runs go in parallel.
    /// Output: <root>/replay/replay_summary.parquet (per run: peak/RMS torques, exoskeleton
    /// share of the torque impulse, smoothness, reduction against the unassisted baseline) and
    /// <root>/replay/series/run=<id>.parquet (q, θ_e, θ_ref, K_ref, τ_ref, τ_e, τ_h, ...).
    /// Example, with a sweep:
    ///   printf '[sit_to_stand.sweep]\nsensitivity = [0.02, 0.034, 0.05]\n' > sweep.toml
    ///   emgpipe replay --dataset datasets/sample --replay-config sweep.toml
    #[command(verbatim_doc_comment)]
    Replay {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root holding validate/ (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        replay: ReplayArgs,
        #[command(flatten)]
        selection: SelectionArgs,
    },
    /// The main job: ingest → condition → calibrate → validate → replay → report on one dataset.
    ///
    /// Outputs go to <out>/<stage>/; the report's path is printed at the end. Every stage's
    /// configuration is read and checked before the first stage starts. Settings come from
    /// one run file (--config, sections [condition], [calibration], [replay]; print the
    /// defaults with `emgpipe config --defaults`) or from the per-stage files.
    #[command(verbatim_doc_comment)]
    Run(RunArgs),
    /// Build the cohort's tables and report from the subjects' folders.
    ///
    /// `emgpipe run` works subject by subject, each into <out>/subjects/subject=<id>/; this step
    /// (also the end of a `run` over the whole cohort) writes <out>/<stage>/ for the cohort: a
    /// stage's tables are the subjects' rows in subject order, the validation summary is
    /// recomputed over every subject's trials, per-trial files are hard-linked, and the replay
    /// studies that do not depend on subjects (sit-to-stand, VSwing) run once. Then the report.
    /// It is what the merge job of `emgpipe slurm` runs after the array's shards. A rerun with
    /// nothing new does nothing.
    #[command(verbatim_doc_comment)]
    Merge {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run configuration (its [replay] section sets the cohort's replay studies); instead
        /// of --replay-config.
        #[arg(long, conflicts_with = "replay_config")]
        config: Option<PathBuf>,
        #[command(flatten)]
        replay: ReplayArgs,
        /// Rebuild even if nothing changed.
        #[arg(long)]
        force: bool,
    },
    /// Frequency responses, stability and the robust OFAC design of the controllers.
    ///
    /// Paper 000 §6.2–6.3: the Bode data of Eq. 23 over a K_c grid (Fig. 11) and its resonant
    /// peaks, the dominant poles' ω_n and ζ against K_c and K_s (Fig. 12), and quadratic
    /// stability of K_c ∈ [K_min, K_max] (Eq. 24–36) as an SDP (Clarabel), for each reading of
    /// the printed gravity and damping signs, with the largest stable K_max by bisection and a
    /// destabilizing periodic switch when there is one. Paper 001: A(ω_f), point assistance,
    /// comfort, passivity, Eq. 32, exact μ for robust stability and performance (Eq. 9, 13) and
    /// the optimum of Eq. 14 (grid, then compass search), for each reading of Δ, beside the
    /// published design. Writes <out>/analyze/analysis_*.parquet; `emgpipe run` runs it too.
    /// Settings: the [analyze] section of a run file (`emgpipe config --defaults`).
    ///   emgpipe analyze --dataset datasets/sample --config run.toml
    #[command(verbatim_doc_comment)]
    Analyze {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run configuration whose [analyze] section to use (default: the papers' settings).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Write a Slurm job array that runs a cohort in shards, and the merge job after it.
    ///
    /// Writes <out>/slurm/array.sbatch (one shard of the subjects per array task:
    /// `emgpipe run --shard $SLURM_ARRAY_TASK_ID/N` with this command's settings) and
    /// <out>/slurm/merge.sbatch (`emgpipe merge`, submitted with --dependency=afterok on the
    /// array), and prints the two sbatch commands. Paths in the scripts are absolute, so the
    /// dataset, the output root and this emgpipe binary must be on a file system every node
    /// sees. Shards write different subjects' folders and never the same file; a shard that is
    /// resubmitted skips its finished subjects. Example:
    ///   emgpipe slurm --dataset datasets/sample --shards 4 --partition short --time 00:30:00
    #[command(verbatim_doc_comment)]
    Slurm(SlurmArgs),
    /// Export outputs for other tools: MCAP for Foxglove, OpenSim storage for OpenSim.
    ///
    /// Writes under <out>/export/:
    ///   mcap/conditioned/<subject>/<trial>.mcap  each conditioned trial, topic /emgpipe/conditioned
    ///   mcap/replay/<run>.mcap                   each replayed run, topic /emgpipe/replay
    ///   sto/<subject>/<trial>_knee_moment.sto    each held-out trial's calibrated model torque,
    ///                                            with the measured, nominal-model and baseline
    ///                                            torques, in the dataset's own column name and
    ///                                            sign (opensim.knee_moment_column and _sign;
    ///                                            else flexion positive), to overlay its id.sto
    /// MCAP messages are JSON, one per table row, with the JSON Schema in the file and log time
    /// = the row's time_s. Reads <out>/condition, <out>/replay and <out>/validate, whichever exist.
    #[command(verbatim_doc_comment)]
    Export {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print the complete default run configuration as commented TOML (`--defaults`).
    ///
    /// Its format is that of `emgpipe run --config`: save it, edit what you need, pass it back.
    #[command(verbatim_doc_comment)]
    Config {
        /// Print the defaults.
        #[arg(long)]
        defaults: bool,
    },
}

// The arguments of `emgpipe run`.
#[derive(clap::Args)]
pub(super) struct RunArgs {
    #[command(flatten)]
    pub(super) dataset: DatasetArgs,
    /// Output root (default: outputs/<dataset name>).
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// Run configuration (TOML with [condition], [calibration], [replay]); instead of
    /// --condition-config, --calibration-config and --replay-config.
    #[arg(
        long,
        conflicts_with_all = ["condition_config", "calibration_config", "replay_config"]
    )]
    pub(super) config: Option<PathBuf>,
    #[command(flatten)]
    pub(super) conditioning: ConditionArgs,
    #[command(flatten)]
    pub(super) calibration: CalibrationArgs,
    #[command(flatten)]
    pub(super) replay: ReplayArgs,
    #[command(flatten)]
    pub(super) selection: SelectionArgs,
    /// Exit 0 even when a subject's calibrated model is not a usable result (it loses to the
    /// linear baseline or the nominal model on its held-out trials, or its correlation with the
    /// measured torque is below 0.5). Without it such a run exits 2; the verdict is printed
    /// and written to validation_summary.verdict either way.
    #[arg(long)]
    pub(super) accept_poor_fits: bool,
    /// Which stages to run: a range (`ingest..validate`) or a comma-separated list of
    /// ingest, condition, calibrate, validate, replay and analyze (the merge's controller
    /// analysis). Default: all of them for a dataset with an exoskeleton (a declared
    /// sensors.series_stiffness_nm_per_rad), ingest..validate for one without.
    #[arg(long, value_name = "STAGES")]
    pub(super) stages: Option<String>,
}

// The arguments of `emgpipe nominal` (its help is the doc comment of `Command::Nominal`).
#[derive(clap::Args)]
pub(super) struct NominalArgs {
    /// CEINMS subject XML with the muscle properties.
    #[arg(long, required_unless_present = "osim", conflicts_with = "osim")]
    pub(super) subject_xml: Option<PathBuf>,
    /// OpenSim model (.osim) with the muscle properties, instead of --subject-xml.
    #[arg(long)]
    pub(super) osim: Option<PathBuf>,
    /// Knee × hip sweep (CSV: knee_angle_r_deg, hip_flexion_r_deg, lmt_<unit>_r, ma_knee_<unit>_r).
    #[arg(long)]
    pub(super) knee_hip_sweep: PathBuf,
    /// Knee × ankle sweep (CSV with ankle_angle_r_deg).
    #[arg(long)]
    pub(super) knee_ankle_sweep: PathBuf,
    /// Units, comma-separated (default: all ten knee-spanning units the model knows).
    #[arg(long, value_delimiter = ',')]
    pub(super) muscles: Vec<String>,
    /// Side suffix of the subject's muscle names.
    #[arg(long, default_value = "_r")]
    pub(super) side: String,
    /// Total degree of the length polynomial in (knee, second joint).
    #[arg(long, default_value_t = 4)]
    pub(super) degree: u8,
    /// Name of the set.
    #[arg(long, default_value = "ceinms-gait2392")]
    pub(super) name: String,
    /// Where the parameter set is written (TOML, as `--nominal` reads it).
    #[arg(long)]
    pub(super) out: PathBuf,
}

// The arguments of `emgpipe ceinms-subject`.
#[derive(clap::Args)]
pub(super) struct CeinmsSubjectArgs {
    /// calibration_parameters.parquet of a calibration run.
    #[arg(long)]
    pub(super) calibration: PathBuf,
    /// The subject to write out, as the manifest names it.
    #[arg(long)]
    pub(super) subject: String,
    /// The nominal set the calibration started from (for C0's shift).
    #[arg(long)]
    pub(super) nominal: PathBuf,
    /// The subject's CEINMS XML.
    #[arg(long)]
    pub(super) template: PathBuf,
    /// Side suffix of the subject's muscle names.
    #[arg(long, default_value = "_r")]
    pub(super) side: String,
    /// Where the calibrated subject file is written.
    #[arg(long)]
    pub(super) out: PathBuf,
}

// The arguments of `emgpipe simulate`.
#[derive(clap::Args)]
pub(super) struct SimulateArgs {
    /// Number of subjects.
    #[arg(long, default_value_t = 2)]
    pub(super) subjects: usize,
    /// Random seed; the whole cohort is a pure function of it.
    #[arg(long, default_value_t = 2015)]
    pub(super) seed: u64,
    /// MCAP message encoding.
    #[arg(long, value_enum, default_value_t = Encoding::Alternate)]
    pub(super) encoding: Encoding,
    /// Half-width of the uniform draw of true parameters around nominal (0.08 = ±8 %).
    #[arg(long, default_value_t = 0.08)]
    pub(super) spread: f64,
    /// Output folder (a dataset: manifest.toml and the trial files).
    #[arg(long, default_value = "outputs/synthetic")]
    pub(super) out: PathBuf,
    /// Skip ground_truth/signals/ (noise-free signals, ~30 MB per subject); the parameter
    /// and subject tables are always written. The same seed regenerates the signals.
    #[arg(long)]
    pub(super) no_truth_signals: bool,
}

// The arguments of `emgpipe slurm`.
#[derive(clap::Args)]
pub(super) struct SlurmArgs {
    #[command(flatten)]
    pub(super) dataset: DatasetArgs,
    /// Output root (default: outputs/<dataset name>).
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// Array tasks: the cohort is split into this many shards.
    #[arg(long)]
    pub(super) shards: usize,
    /// Slurm partition (default: the cluster's default partition).
    #[arg(long)]
    pub(super) partition: Option<String>,
    /// Wall-time limit per array task (Slurm's --time, e.g. 01:00:00).
    #[arg(long)]
    pub(super) time: Option<String>,
    /// Cores per array task; emgpipe's threads follow it.
    #[arg(long, default_value_t = 2)]
    pub(super) cpus_per_task: usize,
    /// Memory per array task (Slurm's --mem, e.g. 4G).
    #[arg(long)]
    pub(super) mem: Option<String>,
    /// The emgpipe binary the jobs run (default: this one).
    #[arg(long)]
    pub(super) emgpipe: Option<PathBuf>,
    /// Run configuration passed on to every shard (see `emgpipe run --config`).
    #[arg(long)]
    pub(super) config: Option<PathBuf>,
}

/// How to replay: a configuration file.
#[derive(clap::Args)]
pub(super) struct ReplayArgs {
    /// Replay settings (TOML, fields of ReplayConfig: controller_rate_hz, substeps, max_series,
    /// [sit_to_stand] (plant, tele_impedance, sweep, ...), [vswing] (parameters, trajectory,
    /// models, gains (configured, or designed: the analysis' optimum), alpha, beta_s, velocity,
    /// sweep), [recorded] (plant, applied, tele_impedance, sweep)); defaults otherwise.
    #[arg(long)]
    pub(super) replay_config: Option<PathBuf>,
}

impl ReplayArgs {
    pub(super) fn load(&self) -> Result<emgpipe_replay::ReplayConfig> {
        let config: emgpipe_replay::ReplayConfig = toml_or_default(self.replay_config.as_deref())?;
        config
            .validate()
            .map_err(|e| config_error(self.replay_config.as_deref(), "replay", e))?;
        Ok(config)
    }
}

/// A configuration check's error, named by its file (or as the stage's defaults).
pub(super) fn config_error(
    path: Option<&std::path::Path>,
    stage: &str,
    error: String,
) -> anyhow::Error {
    match path {
        Some(p) => anyhow::anyhow!("{}: {error}", p.display()),
        None => anyhow::anyhow!("the default {stage} configuration: {error}"),
    }
}

/// A stage configuration from a TOML file, or its defaults without one.
pub(super) fn toml_or_default<T: Default + serde::de::DeserializeOwned>(
    path: Option<&std::path::Path>,
) -> Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// How to condition: a configuration file.
#[derive(clap::Args)]
pub(super) struct ConditionArgs {
    /// Conditioning settings (TOML, fields of ConditionConfig: remove_dc, [band_pass],
    /// [notch], [envelope], envelope_padding, clamp_envelope_at_zero, normalization,
    /// normalization_window_s, max_interpolated_gap_s, kinematics_cutoff_hz, inertia_kg_m2,
    /// damping_nm_s_per_rad); defaults otherwise.
    #[arg(long)]
    pub(super) condition_config: Option<PathBuf>,
}

impl ConditionArgs {
    /// The configuration, checked against the dataset's rates (Nyquist) before any work.
    pub(super) fn load(
        &self,
        manifest: &emgpipe_io::Manifest,
    ) -> Result<emgpipe_condition::ConditionConfig> {
        let config: emgpipe_condition::ConditionConfig =
            toml_or_default(self.condition_config.as_deref())?;
        config
            .validate_for(manifest)
            .map_err(|e| config_error(self.condition_config.as_deref(), "conditioning", e))?;
        Ok(config)
    }
}

/// How to calibrate: configuration file and nominal parameters.
#[derive(clap::Args)]
pub(super) struct CalibrationArgs {
    /// Calibration settings (TOML, fields of CalibrateConfig). `preset = "gait"` starts from
    /// the preset for walking data (per-group strength 0.5–2.5, A in (−3, 0), a Gaussian
    /// prior, delay search 0–150 ms; prior weight, activation dynamics and the tendon slack
    /// box ±5/10/15 % chosen by cross-validation inside the calibration trials); the file's other keys
    /// override the preset's. Default: the karavas2015 preset (paper 000 §3.1, ±10 %).
    ///
    /// Without a file the preset follows from the calibration trials' tasks: karavas2015 when
    /// all are Table 1 tasks (flexion, extension, MVC), gait otherwise; the run says which.
    #[arg(long)]
    pub(super) calibration_config: Option<PathBuf>,
    /// Nominal parameter set (TOML in the format of pipeline/model/data/nominal_gait2392.toml);
    /// default: the built-in gait2392 set.
    #[arg(long)]
    pub(super) nominal: Option<PathBuf>,
}

impl CalibrationArgs {
    /// The calibration settings for `manifest` and the nominal set. Without a file, the preset
    /// that fits the calibration trials' tasks ([`emgpipe_calibrate::config::preset_for_tasks`]);
    /// a file whose preset does not fit them is used as given, with a warning naming the one
    /// that does. Either way the choice is printed in one line, for `run` and `calibrate` alike.
    pub(super) fn load(
        &self,
        manifest: &emgpipe_io::Manifest,
    ) -> Result<(
        emgpipe_calibrate::CalibrateConfig,
        emgpipe_model::ParameterSet,
    )> {
        let tasks: std::collections::BTreeSet<&str> = manifest
            .trials
            .iter()
            .filter(|t| t.role == "calibration")
            .map(|t| t.task.as_str())
            .collect();
        let fits = emgpipe_calibrate::config::preset_for_tasks(tasks.iter().copied());
        let kinds = if tasks.is_empty() {
            "none: no calibration trials".to_string()
        } else {
            tasks.into_iter().collect::<Vec<_>>().join(", ")
        };
        let config = match self.calibration_config.as_deref() {
            None => {
                say!(
                    "  calibration preset: {fits} (calibration tasks: {kinds}; --calibration-config overrides)"
                );
                emgpipe_calibrate::CalibrateConfig::preset(fits).map_err(anyhow::Error::msg)?
            }
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                let config = emgpipe_calibrate::CalibrateConfig::from_toml_str(&text)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                if config.preset != fits {
                    say!(
                        "  warning: {} uses preset {:?}, made for {}, but the calibration tasks are {kinds}: preset = {fits:?} fits them",
                        path.display(),
                        config.preset,
                        if config.preset == "karavas2015" {
                            "paper 000's Table 1 protocol"
                        } else {
                            "walking and other dynamic tasks"
                        }
                    );
                } else {
                    say!(
                        "  calibration preset: {} ({})",
                        config.preset,
                        path.display()
                    );
                }
                config
            }
        };
        Ok((config, self.load_nominal()?))
    }

    pub(super) fn load_nominal(&self) -> Result<emgpipe_model::ParameterSet> {
        Ok(match &self.nominal {
            Some(path) => emgpipe_model::ParameterSet::from_path(path)?,
            None => emgpipe_model::ParameterSet::gait2392(),
        })
    }
}

/// Which subjects a run takes, and whether to redo what is up to date. On a stage command, any
/// of these makes it work like `run`, subject by subject in <out>/subjects/, skipping what is
/// up to date; without them a stage command works on the whole output root at once.
#[derive(clap::Args)]
pub(super) struct SelectionArgs {
    /// Only these subjects (comma-separated ids of the manifest).
    #[arg(long, value_delimiter = ',')]
    pub(super) subjects: Vec<String>,
    /// Only shard INDEX of COUNT: the subjects whose position among the sorted ids is INDEX
    /// modulo COUNT (INDEX counts from 0, like SLURM_ARRAY_TASK_ID). The same manifest gives the
    /// same split on every machine. A run with a shard or a list does not merge: run
    /// `emgpipe merge` when every shard is done.
    #[arg(long, value_name = "INDEX/COUNT", value_parser = parse_shard)]
    pub(super) shard: Option<(usize, usize)>,
    /// Redo every stage of the selected subjects even where their stamps are up to date.
    #[arg(long)]
    pub(super) force: bool,
}

pub(super) fn parse_shard(text: &str) -> std::result::Result<(usize, usize), String> {
    emgpipe_io::cohort::SubjectSelection::parse_shard(text)
}

impl SelectionArgs {
    /// A stage command works on the subjects' roots (like `run`) when any of these is given,
    /// else on the whole output root as one.
    pub(super) fn cohort_mode(&self) -> bool {
        !self.subjects.is_empty() || self.shard.is_some() || self.force
    }

    pub(super) fn selection(&self) -> emgpipe_io::cohort::SubjectSelection {
        emgpipe_io::cohort::SubjectSelection {
            subjects: (!self.subjects.is_empty()).then(|| self.subjects.clone()),
            shard: self.shard,
        }
    }
}

/// Where a dataset lives: a folder with `manifest.toml`, or a manifest file plus a data root.
#[derive(clap::Args)]
pub(super) struct DatasetArgs {
    /// Dataset folder (containing manifest.toml) or a manifest file.
    #[arg(long, default_value = "datasets/sample")]
    pub(super) dataset: PathBuf,
    /// Folder the manifest's trial paths are relative to (default: the manifest's folder).
    #[arg(long)]
    pub(super) data_root: Option<PathBuf>,
    /// Calibrate on these trials instead of the manifest's `role = "calibration"` ones:
    /// comma-separated trial ids or tasks (e.g. `--calibrate-on crouch`). The manifest's other
    /// calibration trials are left out.
    #[arg(long, value_delimiter = ',', value_name = "TRIALS_OR_TASKS")]
    pub(super) calibrate_on: Vec<String>,
    /// Validate on these trials instead of the manifest's `role = "validation"` ones: trial
    /// ids or tasks, as --calibrate-on.
    #[arg(long, value_delimiter = ',', value_name = "TRIALS_OR_TASKS")]
    pub(super) validate_on: Vec<String>,
}

/// A dataset as a command runs it: its manifest, where its files are, and the output root.
pub(super) struct Resolved {
    /// The manifest as read.
    pub(super) manifest: emgpipe_io::Manifest,
    /// The manifest file.
    pub(super) manifest_path: PathBuf,
    /// The folder the manifest's trial paths are relative to.
    pub(super) data_root: PathBuf,
    /// `--out`, or `outputs/<dataset name>` without it.
    pub(super) root: PathBuf,
}

impl DatasetArgs {
    /// Reads the manifest; `out` is the command's `--out`.
    pub(super) fn resolve(&self, out: Option<PathBuf>) -> Result<Resolved> {
        let manifest_path = if self.dataset.is_dir() {
            self.dataset.join("manifest.toml")
        } else {
            self.dataset.clone()
        };
        let mut manifest = emgpipe_io::Manifest::from_path(&manifest_path)
            .with_context(|| format!("reading the dataset manifest {}", manifest_path.display()))?;
        manifest
            .override_split(&self.calibrate_on, &self.validate_on)
            .map_err(anyhow::Error::msg)?;
        let data_root = self.data_root.clone().unwrap_or_else(|| {
            manifest_path
                .parent()
                .map(PathBuf::from)
                .unwrap_or_default()
        });
        let root = out.unwrap_or_else(|| default_root(&manifest));
        Ok(Resolved {
            manifest,
            manifest_path,
            data_root,
            root,
        })
    }
}
