use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::{cohort, merge, run_config};
use emgpipe_calibrate::fit::distinct_columns;
use emgpipe_io::{OutputLayout, Rejected, Stage};

/// `println!` that tolerates a closed stdout (`emgpipe run | head`): the summary is a courtesy,
/// the outputs are already written, so a broken pipe must not turn into a panic.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}
/// [`say!`] for other modules: one line to stdout, a closed stdout tolerated.
pub fn say_line(line: &str) {
    say!("{line}");
}

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use emgpipe_simulate::{EncodingChoice, Progress, SimulateConfig};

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
/// What `--help` says after the commands: the output root and the exit codes.
const AFTER_HELP: &str = "\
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

#[derive(Parser)]
#[command(
    name = "emgpipe",
    version,
    about,
    long_about,
    verbatim_doc_comment,
    after_help = AFTER_HELP
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Encoding {
    /// ROS 2 CDR messages (ros2msg schemas), as `ros2 bag record` writes them.
    Cdr,
    /// JSON messages (jsonschema schemas).
    Json,
    /// CDR for S01, S03, …; JSON for S02, S04, …
    Alternate,
}

#[derive(Subcommand)]
enum Command {
    /// Build a nominal parameter set from a CEINMS subject XML (or an OpenSim model) and OpenSim
    /// sweep tables.
    ///
    /// Muscle properties come from the subject file (Fmax × strength coefficient, pennation,
    /// optimal fiber and tendon slack lengths) or, with --osim instead, from the model's muscles
    /// (Thelen2003Muscle and the other OpenSim muscle classes: max_isometric_force,
    /// pennation_angle_at_optimal, optimal_fiber_length, tendon_slack_length); Eq. 6's knee terms C0–C2 and its fixed
    /// multi-joint terms (hip flexion for rectus femoris and the long hamstrings, ankle angle for
    /// the gastrocnemii) are fitted by least squares to the sweeps' lengths and knee moment arms.
    /// Prints each unit's fit RMS. Example (the CEINMS-RT gait data):
    ///   emgpipe nominal --subject-xml ../shared/datasets/ceinmsrt-lowerlimb/data/gait2392_simbody_marker_ankle_knee_hip_r.xml \
    ///     --knee-hip-sweep ../shared/datasets/ceinmsrt-lowerlimb/derived/sweep_knee_hip.csv \
    ///     --knee-ankle-sweep ../shared/datasets/ceinmsrt-lowerlimb/derived/sweep_knee_ankle.csv \
    ///     --out datasets/ceinmsrt-nominal.toml
    #[command(verbatim_doc_comment)]
    Nominal {
        /// CEINMS subject XML with the muscle properties.
        #[arg(long, required_unless_present = "osim", conflicts_with = "osim")]
        subject_xml: Option<PathBuf>,
        /// OpenSim model (.osim) with the muscle properties, instead of --subject-xml.
        #[arg(long)]
        osim: Option<PathBuf>,
        /// Knee × hip sweep (CSV: knee_angle_r_deg, hip_flexion_r_deg, lmt_<unit>_r, ma_knee_<unit>_r).
        #[arg(long)]
        knee_hip_sweep: PathBuf,
        /// Knee × ankle sweep (CSV with ankle_angle_r_deg).
        #[arg(long)]
        knee_ankle_sweep: PathBuf,
        /// Units, comma-separated (default: all ten knee-spanning units the model knows).
        #[arg(long, value_delimiter = ',')]
        muscles: Vec<String>,
        /// Side suffix of the subject's muscle names.
        #[arg(long, default_value = "_r")]
        side: String,
        /// Total degree of the length polynomial in (knee, second joint).
        #[arg(long, default_value_t = 4)]
        degree: u8,
        /// Name of the set.
        #[arg(long, default_value = "ceinms-gait2392")]
        name: String,
        #[arg(long)]
        out: PathBuf,
    },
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
    CeinmsSubject {
        /// calibration_parameters.parquet of a calibration run.
        #[arg(long)]
        calibration: PathBuf,
        #[arg(long)]
        subject: String,
        /// The nominal set the calibration started from (for C0's shift).
        #[arg(long)]
        nominal: PathBuf,
        /// The subject's CEINMS XML.
        #[arg(long)]
        template: PathBuf,
        /// Side suffix of the subject's muscle names.
        #[arg(long, default_value = "_r")]
        side: String,
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate a synthetic cohort in the protocol of paper 000 Table 1, with ground truth.
    ///
    /// Each subject gets true model parameters within ±spread of nominal, 40 quasi-static trials
    /// (20 flexion standing, 20 extension seated, exoskeleton stiffness 0–200 N·m/rad) and two
    /// MVC trials. Output: <out>/manifest.toml, <out>/<subject>/<trial>.mcap (raw EMG at 2 kHz,
    /// encoders at 1 kHz) and <out>/ground_truth/*.parquet. Same seed, same bytes.
    #[command(verbatim_doc_comment)]
    Simulate {
        /// Number of subjects.
        #[arg(long, default_value_t = 2)]
        subjects: usize,
        /// Random seed; the whole cohort is a pure function of it.
        #[arg(long, default_value_t = 2015)]
        seed: u64,
        /// MCAP message encoding.
        #[arg(long, value_enum, default_value_t = Encoding::Alternate)]
        encoding: Encoding,
        /// Half-width of the uniform draw of true parameters around nominal (0.08 = ±8 %).
        #[arg(long, default_value_t = 0.08)]
        spread: f64,
        /// Output folder (a dataset: manifest.toml and the trial files).
        #[arg(long, default_value = "outputs/synthetic")]
        out: PathBuf,
        /// Skip ground_truth/signals/ (noise-free signals, ~30 MB per subject); the parameter
        /// and subject tables are always written. The same seed regenerates the signals.
        #[arg(long)]
        no_truth_signals: bool,
    },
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
    Run {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run configuration (TOML with [condition], [calibration], [replay]); instead of
        /// --condition-config, --calibration-config and --replay-config.
        #[arg(
            long,
            conflicts_with_all = ["condition_config", "calibration_config", "replay_config"]
        )]
        config: Option<PathBuf>,
        #[command(flatten)]
        conditioning: ConditionArgs,
        #[command(flatten)]
        calibration: CalibrationArgs,
        #[command(flatten)]
        replay: ReplayArgs,
        #[command(flatten)]
        selection: SelectionArgs,
    },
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
    Slurm {
        #[command(flatten)]
        dataset: DatasetArgs,
        /// Output root (default: outputs/<dataset name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Array tasks: the cohort is split into this many shards.
        #[arg(long)]
        shards: usize,
        /// Slurm partition (default: the cluster's default partition).
        #[arg(long)]
        partition: Option<String>,
        /// Wall-time limit per array task (Slurm's --time, e.g. 01:00:00).
        #[arg(long)]
        time: Option<String>,
        /// Cores per array task; emgpipe's threads follow it.
        #[arg(long, default_value_t = 2)]
        cpus_per_task: usize,
        /// Memory per array task (Slurm's --mem, e.g. 4G).
        #[arg(long)]
        mem: Option<String>,
        /// The emgpipe binary the jobs run (default: this one).
        #[arg(long)]
        emgpipe: Option<PathBuf>,
        /// Run configuration passed on to every shard (see `emgpipe run --config`).
        #[arg(long)]
        config: Option<PathBuf>,
    },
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
    /// Print configuration: `emgpipe config --defaults` writes the complete default run
    /// configuration as commented TOML (the file format of `emgpipe run --config`).
    #[command(verbatim_doc_comment)]
    Config {
        /// Print the defaults.
        #[arg(long)]
        defaults: bool,
    },
}

/// How to replay: a configuration file.
#[derive(clap::Args)]
struct ReplayArgs {
    /// Replay settings (TOML, fields of ReplayConfig: controller_rate_hz, substeps, max_series,
    /// [sit_to_stand] (plant, tele_impedance, sweep, ...), [vswing] (parameters, trajectory,
    /// models, gains (configured, or designed: the analysis' optimum), alpha, beta_s, velocity,
    /// sweep), [recorded] (plant, applied, tele_impedance, sweep)); defaults otherwise.
    #[arg(long)]
    replay_config: Option<PathBuf>,
}

impl ReplayArgs {
    fn load(&self) -> Result<emgpipe_replay::ReplayConfig> {
        let config: emgpipe_replay::ReplayConfig = toml_or_default(self.replay_config.as_deref())?;
        config
            .validate()
            .map_err(|e| config_error(self.replay_config.as_deref(), "replay", e))?;
        Ok(config)
    }
}

/// A configuration check's error, named by its file (or as the stage's defaults).
fn config_error(path: Option<&std::path::Path>, stage: &str, error: String) -> anyhow::Error {
    match path {
        Some(p) => anyhow::anyhow!("{}: {error}", p.display()),
        None => anyhow::anyhow!("the default {stage} configuration: {error}"),
    }
}

/// A stage configuration from a TOML file, or its defaults without one.
fn toml_or_default<T: Default + serde::de::DeserializeOwned>(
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
struct ConditionArgs {
    /// Conditioning settings (TOML, fields of ConditionConfig: remove_dc, [band_pass],
    /// [notch], [envelope], envelope_padding, clamp_envelope_at_zero, normalization,
    /// normalization_window_s, max_interpolated_gap_s, kinematics_cutoff_hz, inertia_kg_m2,
    /// damping_nm_s_per_rad); defaults otherwise.
    #[arg(long)]
    condition_config: Option<PathBuf>,
}

impl ConditionArgs {
    /// The configuration, checked against the dataset's rates (Nyquist) before any work.
    fn load(&self, manifest: &emgpipe_io::Manifest) -> Result<emgpipe_condition::ConditionConfig> {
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
struct CalibrationArgs {
    /// Calibration settings (TOML, fields of CalibrateConfig). `preset = "gait"` starts from
    /// the preset for walking data (per-group strength 0.5–2.5, A in (−3, 0), a Gaussian
    /// prior, delay search 0–150 ms; prior weight, activation dynamics and the tendon slack
    /// box ±5/10/15 % chosen by cross-validation inside the calibration trials); the file's other keys
    /// override the preset's. Default: the karavas2015 preset (paper 000 §3.1, ±10 %).
    #[arg(long)]
    calibration_config: Option<PathBuf>,
    /// Nominal parameter set (TOML in the format of pipeline/model/data/nominal_gait2392.toml);
    /// default: the built-in gait2392 set.
    #[arg(long)]
    nominal: Option<PathBuf>,
}

impl CalibrationArgs {
    fn load(
        &self,
    ) -> Result<(
        emgpipe_calibrate::CalibrateConfig,
        emgpipe_model::ParameterSet,
    )> {
        let config = match self.calibration_config.as_deref() {
            None => emgpipe_calibrate::CalibrateConfig::default(),
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                emgpipe_calibrate::CalibrateConfig::from_toml_str(&text)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
            }
        };
        Ok((config, self.load_nominal()?))
    }

    fn load_nominal(&self) -> Result<emgpipe_model::ParameterSet> {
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
struct SelectionArgs {
    /// Only these subjects (comma-separated ids of the manifest).
    #[arg(long, value_delimiter = ',')]
    subjects: Vec<String>,
    /// Only shard INDEX of COUNT: the subjects whose position among the sorted ids is INDEX
    /// modulo COUNT (INDEX counts from 0, like SLURM_ARRAY_TASK_ID). The same manifest gives the
    /// same split on every machine. A run with a shard or a list does not merge: run
    /// `emgpipe merge` when every shard is done.
    #[arg(long, value_name = "INDEX/COUNT", value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Redo every stage of the selected subjects even where their stamps are up to date.
    #[arg(long)]
    force: bool,
}

fn parse_shard(text: &str) -> std::result::Result<(usize, usize), String> {
    emgpipe_io::cohort::SubjectSelection::parse_shard(text)
}

impl SelectionArgs {
    /// A stage command works on the subjects' roots (like `run`) when any of these is given,
    /// else on the whole output root as one.
    fn cohort_mode(&self) -> bool {
        !self.subjects.is_empty() || self.shard.is_some() || self.force
    }

    fn selection(&self) -> emgpipe_io::cohort::SubjectSelection {
        emgpipe_io::cohort::SubjectSelection {
            subjects: (!self.subjects.is_empty()).then(|| self.subjects.clone()),
            shard: self.shard,
        }
    }
}

/// Where a dataset lives: a folder with `manifest.toml`, or a manifest file plus a data root.
#[derive(clap::Args)]
struct DatasetArgs {
    /// Dataset folder (containing manifest.toml) or a manifest file.
    #[arg(long, default_value = "datasets/sample")]
    dataset: PathBuf,
    /// Folder the manifest's trial paths are relative to (default: the manifest's folder).
    #[arg(long)]
    data_root: Option<PathBuf>,
}

impl DatasetArgs {
    fn resolve(&self) -> Result<(emgpipe_io::Manifest, PathBuf, PathBuf)> {
        let manifest_path = if self.dataset.is_dir() {
            self.dataset.join("manifest.toml")
        } else {
            self.dataset.clone()
        };
        let manifest = emgpipe_io::Manifest::from_path(&manifest_path)
            .with_context(|| format!("reading the dataset manifest {}", manifest_path.display()))?;
        let data_root = self.data_root.clone().unwrap_or_else(|| {
            manifest_path
                .parent()
                .map(PathBuf::from)
                .unwrap_or_default()
        });
        Ok((manifest, manifest_path, data_root))
    }
}

pub fn main() -> ExitCode {
    // Usage errors exit 1 like every other error (clap's own default, 2, means "some trials
    // were rejected" here); --help and --version exit 0.
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        Command::Nominal {
            subject_xml,
            osim,
            knee_hip_sweep,
            knee_ankle_sweep,
            muscles,
            side,
            degree,
            name,
            out,
        } => nominal_command(
            match (&subject_xml, &osim) {
                (Some(xml), _) => PropertySource::CeinmsSubject(xml),
                (None, Some(osim)) => PropertySource::Osim(osim),
                (None, None) => unreachable!("clap requires one of --subject-xml and --osim"),
            },
            &knee_hip_sweep,
            &knee_ankle_sweep,
            &muscles,
            &side,
            degree,
            &name,
            &out,
        ),
        Command::CeinmsSubject {
            calibration,
            subject,
            nominal,
            template,
            side,
            out,
        } => ceinms_subject_command(&calibration, &subject, &nominal, &template, &side, &out),
        Command::Simulate {
            subjects,
            seed,
            encoding,
            spread,
            out,
            no_truth_signals,
        } => simulate(subjects, seed, encoding, spread, out, !no_truth_signals),
        Command::Ingest {
            dataset,
            out,
            selection,
        } => stage_or_cohort(
            (&dataset, out, &selection),
            cohort::Stage::Ingest,
            || one_stage_run(|_| ()),
            ingest_command,
        ),
        Command::Check {
            dataset,
            conditioning,
        } => check_command(&dataset, &conditioning),
        Command::Condition {
            dataset,
            out,
            conditioning,
            selection,
        } => dataset
            .resolve()
            .and_then(|(manifest, _, _)| conditioning.load(&manifest))
            .and_then(|config| {
                stage_or_cohort(
                    (&dataset, out, &selection),
                    cohort::Stage::Condition,
                    || one_stage_run(|run| run.condition = config.clone()),
                    |dataset, out| condition_command(dataset, out, &config),
                )
            }),
        Command::Calibrate {
            dataset,
            out,
            calibration,
            selection,
        } => stage_or_cohort(
            (&dataset, out, &selection),
            cohort::Stage::Calibrate,
            || {
                let (calibration, nominal) = calibration.load()?;
                let run = run_config::RunConfig {
                    calibration,
                    ..Default::default()
                };
                Ok((run, nominal))
            },
            |dataset, out| calibrate_command(dataset, out, &calibration),
        ),
        Command::Validate {
            dataset,
            out,
            nominal,
            selection,
        } => stage_or_cohort(
            (&dataset, out, &selection),
            cohort::Stage::Validate,
            || {
                let set = match &nominal {
                    Some(path) => emgpipe_model::ParameterSet::from_path(path)?,
                    None => gait2392(),
                };
                Ok((run_config::RunConfig::default(), set))
            },
            |dataset, out| validate_command(dataset, out, nominal.as_deref()),
        ),
        Command::Report { dataset, out } => report_command(&dataset, out),
        Command::Replay {
            dataset,
            out,
            replay,
            selection,
        } => replay.load().and_then(|config| {
            stage_or_cohort(
                (&dataset, out, &selection),
                cohort::Stage::Replay,
                || one_stage_run(|run| run.replay = config.clone()),
                |dataset, out| replay_command(dataset, out, &config),
            )
        }),
        Command::Run {
            dataset,
            out,
            config,
            conditioning,
            calibration,
            replay,
            selection,
        } => run(
            &dataset,
            out,
            config.as_deref(),
            &conditioning,
            &calibration,
            &replay,
            &selection,
        ),
        Command::Slurm {
            dataset,
            out,
            shards,
            partition,
            time,
            cpus_per_task,
            mem,
            emgpipe,
            config,
        } => slurm_command(&SlurmArgs {
            dataset,
            out,
            shards,
            partition,
            time,
            cpus_per_task,
            mem,
            emgpipe,
            config,
        }),
        Command::Merge {
            dataset,
            out,
            config,
            replay,
            force,
        } => match config {
            Some(path) => run_config::RunConfig::from_path(&path).and_then(|c| {
                c.validate_for(None, &path.display().to_string())?;
                Ok((c.replay, c.analyze))
            }),
            None => replay.load().and_then(|r| {
                let analyze = emgpipe_analyze::AnalyzeConfig::default();
                run_config::check_design_source(&r, &analyze).map_err(anyhow::Error::msg)?;
                Ok((r, analyze))
            }),
        }
        .and_then(|(replay, analyze)| merge_command(&dataset, out, &replay, &analyze, force)),
        Command::Analyze {
            dataset,
            out,
            config,
        } => analyze_command(&dataset, out, config.as_deref()),
        Command::Config { defaults } => config_command(defaults),
        Command::Export { dataset, out } => export_command(&dataset, out),
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

/// A command at work on the terminal: its progress bar (`len` steps, or 0 until the stage says
/// how many) and its wall time.
struct Working {
    bar: ProgressBar,
    started: Instant,
}

impl Working {
    fn start(what: &str, len: u64) -> Self {
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:40}] {pos}/{len} {msg} ({elapsed})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        Self {
            bar,
            started: Instant::now(),
        }
    }

    /// Clears the bar; the seconds since the start.
    fn done(&self) -> f64 {
        self.bar.finish_and_clear();
        self.started.elapsed().as_secs_f64()
    }
}

fn simulate(
    subjects: usize,
    seed: u64,
    encoding: Encoding,
    spread: f64,
    out: PathBuf,
    truth_signals: bool,
) -> Result<ExitCode> {
    let config = SimulateConfig {
        seed,
        subjects,
        encoding: match encoding {
            Encoding::Cdr => EncodingChoice::Cdr,
            Encoding::Json => EncodingChoice::Json,
            Encoding::Alternate => EncodingChoice::Alternate,
        },
        parameter_spread: spread,
        truth_signals,
        dataset_name: out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "synthetic".into()),
        ..SimulateConfig::default()
    };
    let work = Working::start("simulate", 0);
    let summary = emgpipe_simulate::generate(&config, &out, &|event| match event {
        Progress::Planned { trials } => work.bar.set_length(trials as u64),
        Progress::TrialDone { subject, trial } => {
            work.bar.set_message(format!("{subject}/{trial}"));
            work.bar.inc(1);
        }
    })
    .with_context(|| format!("simulating into {}", out.display()))?;
    let seconds = work.done();
    say!(
        "simulated {} subjects, {} trials, {:.1} MB in {:.1} s\n  manifest:     {}\n  trials:       {}/<subject>/<trial>.mcap\n  ground truth: {}/ground_truth/",
        summary.subjects,
        summary.trials,
        summary.bytes_written as f64 / 1e6,
        seconds,
        summary.manifest_path.display(),
        out.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn default_root(manifest: &emgpipe_io::Manifest) -> PathBuf {
    PathBuf::from("outputs").join(&manifest.dataset.name)
}

/// What a command reads from earlier stages: each a file under the output root and the command
/// that writes it. Commands not listed read nothing there (merge checks its subjects' folder
/// itself, with its own advice).
const UPSTREAM: &[(&str, &[(&str, &str)])] = &[
    ("condition", &[("ingest/trial_manifest.parquet", "ingest")]),
    (
        "calibrate",
        &[("condition/normalization.parquet", "condition")],
    ),
    (
        "validate",
        &[
            ("condition/normalization.parquet", "condition"),
            ("calibrate/calibration_parameters.parquet", "calibrate"),
        ],
    ),
    (
        "replay",
        &[("validate/validation_metrics.parquet", "validate")],
    ),
    (
        "report",
        &[
            ("calibrate/calibration_summary.parquet", "calibrate"),
            ("validate/validation_summary.parquet", "validate"),
        ],
    ),
];

/// A stage command's manifest and output root (`--out`, or the manifest's default), once the
/// upstream outputs it reads ([`UPSTREAM`]) are there. A missing one is an error (exit 1) that
/// names the file and the command that writes it.
fn stage_inputs(
    stage: &str,
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
) -> Result<(emgpipe_io::Manifest, PathBuf)> {
    let (manifest, _, _) = dataset.resolve()?;
    let root = out.unwrap_or_else(|| default_root(&manifest));
    let needs = UPSTREAM
        .iter()
        .find(|(command, _)| *command == stage)
        .map_or(&[][..], |(_, needs)| needs);
    for (file, command) in needs {
        let path = root.join(file);
        if !path.exists() {
            anyhow::bail!(
                "{stage} reads {}, which is missing: run `emgpipe {command} --dataset {}{} --out {}` first, or `emgpipe run`, which runs every stage",
                path.display(),
                dataset.dataset.display(),
                dataset
                    .data_root
                    .as_ref()
                    .map(|d| format!(" --data-root {}", d.display()))
                    .unwrap_or_default(),
                root.display()
            );
        }
    }
    Ok((manifest, root))
}

/// The manifest's model-muscle names (channels, `also_drives`, MuscleAnalysis units) that the
/// model does not know.
fn unknown_muscles(manifest: &emgpipe_io::Manifest) -> Vec<String> {
    let known = |m: &str| emgpipe_model::Muscle::from_name(m).is_some();
    let mut problems = Vec::new();
    for c in &manifest.channels {
        for m in c.muscle.iter().chain(&c.also_drives) {
            if !known(m) {
                problems.push(format!("channel {}: unknown muscle {m:?}", c.name));
            }
        }
    }
    if let Some(analysis) = manifest
        .opensim
        .as_ref()
        .and_then(|o| o.muscle_analysis.as_ref())
    {
        for (unit, m) in &analysis.units {
            if !known(m) {
                problems.push(format!(
                    "opensim.muscle_analysis.units.{unit}: unknown muscle {m:?}"
                ));
            }
        }
    }
    problems
}

fn check_command(dataset: &DatasetArgs, conditioning: &ConditionArgs) -> Result<ExitCode> {
    let (manifest, manifest_path, data_root) = dataset.resolve()?;
    let muscles = unknown_muscles(&manifest);
    if !muscles.is_empty() {
        anyhow::bail!(
            "{}: {} (known: {})",
            manifest_path.display(),
            muscles.join("; "),
            emgpipe_model::Muscle::KNOWN.map(|m| m.name()).join(", ")
        );
    }
    conditioning.load(&manifest)?;
    let work = Working::start("check", manifest.trials.len() as u64);
    let checks = emgpipe_ingest::check_dataset(&manifest, &data_root, &|| work.bar.inc(1));
    work.done();
    let rejected = checks.iter().filter(|c| c.result.is_err()).count();
    say!(
        "check: {} ({} format, {} subjects, {} trials, data root {}): {} trials would be ingested, {rejected} rejected; nothing was written",
        manifest_path.display(),
        manifest.dataset.format,
        manifest.subjects.len(),
        manifest.trials.len(),
        data_root.display(),
        checks.len() - rejected
    );
    for c in &checks {
        match &c.result {
            Ok(t) => {
                let rate = |r: Option<f64>| r.map_or("—".to_string(), |r| format!("{r:.1} Hz"));
                say!(
                    "  ok       {}/{}: {} channels × {} samples at {}, {} kinematics samples at {}, {:.1} s, {} gaps, {} warnings",
                    c.subject_id,
                    c.trial_id,
                    t.channels,
                    t.emg_samples,
                    rate(t.findings.emg_rate_hz),
                    t.kinematics_samples,
                    rate(t.findings.kinematics_rate_hz),
                    t.findings.duration_s.unwrap_or(0.0),
                    t.findings.gaps,
                    t.findings.warnings.len()
                );
                for w in &t.findings.warnings {
                    say!("             warning: {w}");
                }
            }
            Err(reason) => say!("  REJECTED {}/{}: {reason}", c.subject_id, c.trial_id),
        }
    }
    Ok(if rejected > 0 {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

fn ingest_command(dataset: &DatasetArgs, out: Option<PathBuf>) -> Result<ExitCode> {
    let (manifest, manifest_path, data_root) = dataset.resolve()?;
    let layout = OutputLayout::new(out.unwrap_or_else(|| default_root(&manifest)));
    let out = layout.stage_dir(Stage::Ingest);
    let work = Working::start("ingest", 0);
    let summary =
        emgpipe_ingest::ingest_dataset(&manifest, &data_root, &layout, &|event| match event {
            emgpipe_ingest::IngestProgress::Planned { trials } => {
                work.bar.set_length(trials as u64)
            }
            emgpipe_ingest::IngestProgress::TrialDone => work.bar.inc(1),
        })
        .with_context(|| format!("ingesting {}", manifest_path.display()))?;
    say!(
        "ingest: {} of {} trials in {:.1} s ({} EMG samples over all channels, {} kinematics samples, {} warnings)\n  tables: {}\n  report: {}",
        summary.accepted,
        manifest.trials.len(),
        work.done(),
        summary.emg_samples,
        summary.encoder_samples,
        summary.warnings,
        out.display(),
        out.join("ingest_report.parquet").display()
    );
    Ok(report_rejected(&summary.rejected))
}

/// Every `.parquet` file under `dir` (recursively), sorted.
fn parquet_files(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                out.extend(parquet_files(&path));
            } else if path.extension().is_some_and(|e| e == "parquet") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// `subject=S01/trial=T01.parquet` → ("S01", "T01").
fn partition_ids(path: &std::path::Path) -> (String, String) {
    let strip = |s: &str, prefix: &str| s.strip_prefix(prefix).unwrap_or(s).to_string();
    let trial = path
        .file_stem()
        .map(|s| strip(&s.to_string_lossy(), "trial="))
        .unwrap_or_default();
    let subject = path
        .parent()
        .and_then(|p| p.file_name())
        .map(|s| strip(&s.to_string_lossy(), "subject="))
        .unwrap_or_default();
    (subject, trial)
}

fn export_command(dataset: &DatasetArgs, out: Option<PathBuf>) -> Result<ExitCode> {
    use emgpipe_io::columns::TableColumns;
    use emgpipe_io::export::{storage_text, table_to_mcap};
    let (manifest, root) = stage_inputs("export", dataset, out)?;
    let export = root.join("export");
    let read = |path: &std::path::Path| TableColumns::read(path).map_err(anyhow::Error::msg);
    let write = |path: PathBuf, bytes: &[u8]| -> Result<()> {
        emgpipe_io::parquet_io::write_bytes_atomic(&path, bytes).map_err(anyhow::Error::msg)
    };
    let metadata = |table: &str, source: &std::path::Path| {
        std::collections::BTreeMap::from([
            ("dataset".to_string(), manifest.dataset.name.clone()),
            ("table".to_string(), table.to_string()),
            ("source".to_string(), source.display().to_string()),
            (
                "emgpipe_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
        ])
    };
    // One table file as one MCAP file: a topic, its schema's name, the table's name.
    let to_mcap =
        |path: &std::path::Path, target: PathBuf, topic: &str, schema: &str, table: &str| {
            let bytes = table_to_mcap(
                read(path)?.batch(),
                "time_s",
                topic,
                schema,
                metadata(table, path),
            )
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            write(target, &bytes)
        };
    let mut storage = 0;
    let conditioned = parquet_files(&root.join("condition/conditioned"));
    for path in &conditioned {
        let (subject, trial) = partition_ids(path);
        to_mcap(
            path,
            export.join(format!("mcap/conditioned/{subject}/{trial}.mcap")),
            "/emgpipe/conditioned",
            "emgpipe.Conditioned",
            "conditioned",
        )?;
    }
    let replayed = parquet_files(&root.join("replay/series"));
    for path in &replayed {
        let run = path
            .file_stem()
            .map(|s| s.to_string_lossy().trim_start_matches("run=").to_string())
            .unwrap_or_default();
        to_mcap(
            path,
            export.join(format!("mcap/replay/{run}.mcap")),
            "/emgpipe/replay",
            "emgpipe.ReplaySeries",
            "replay_series",
        )?;
    }
    // The dataset's own moment column and sign, so the file overlays its inverse dynamics.
    let (label, sign) = manifest
        .opensim
        .as_ref()
        .and_then(|o| {
            o.knee_moment_column
                .clone()
                .map(|c| (c, o.knee_moment_sign))
        })
        .unwrap_or_else(|| ("knee_flexion_moment".to_string(), 1.0));
    for path in parquet_files(&root.join("validate/series")) {
        let (subject, trial) = partition_ids(&path);
        let table = read(&path)?;
        let column = |name: &str| -> Result<Vec<f64>> {
            Ok(table
                .f64(name)
                .map_err(anyhow::Error::msg)?
                .into_iter()
                .map(|v| v / sign)
                .collect())
        };
        let time = table.f64("time_s").map_err(anyhow::Error::msg)?;
        let text = storage_text(
            &format!("emgpipe calibrated knee moment ({subject} {trial})"),
            &time,
            &[
                (label.clone(), column("model_torque_nm")?),
                (format!("{label}_measured"), column("measured_torque_nm")?),
                (
                    format!("{label}_nominal_model"),
                    column("nominal_model_torque_nm")?,
                ),
                (
                    format!("{label}_linear_baseline"),
                    column("baseline_torque_nm")?,
                ),
            ],
        );
        write(
            export.join(format!("sto/{subject}/{trial}_knee_moment.sto")),
            text.as_bytes(),
        )?;
        storage += 1;
    }
    let (conditioned, replayed) = (conditioned.len(), replayed.len());
    if conditioned + replayed + storage == 0 {
        anyhow::bail!(
            "export: nothing to export under {} (no condition/conditioned, replay/series or validate/series): run `emgpipe run --dataset {} --out {}` first",
            root.display(),
            dataset.dataset.display(),
            root.display()
        );
    }
    say!(
        "export: {conditioned} conditioned trials and {replayed} replayed runs as MCAP, {storage} held-out trials as OpenSim storage\n  files: {}",
        export.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn config_command(defaults: bool) -> Result<ExitCode> {
    if !defaults {
        anyhow::bail!("config: nothing to do; `emgpipe config --defaults` prints the defaults");
    }
    say!("{}", run_config::RunConfig::default().to_commented_toml()?);
    Ok(ExitCode::SUCCESS)
}

fn run(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    config_file: Option<&std::path::Path>,
    conditioning: &ConditionArgs,
    calibration: &CalibrationArgs,
    replay: &ReplayArgs,
    selection: &SelectionArgs,
) -> Result<ExitCode> {
    let (manifest, _, data_root) = dataset.resolve()?;
    let root = out.unwrap_or_else(|| default_root(&manifest));
    // Every stage's configuration and the selection are read and checked before any work.
    let config = match config_file {
        Some(path) => {
            let config = run_config::RunConfig::from_path(path)?;
            config.validate_for(Some(&manifest), &path.display().to_string())?;
            config
        }
        None => {
            let config = run_config::RunConfig {
                condition: conditioning.load(&manifest)?,
                calibration: calibration.load()?.0,
                replay: replay.load()?,
                analyze: Default::default(),
            };
            run_config::check_design_source(&config.replay, &config.analyze)
                .map_err(anyhow::Error::msg)?;
            config
        }
    };
    let nominal = calibration.load_nominal()?;
    let (code, all) = run_cohort(
        dataset,
        &root,
        &manifest,
        &data_root,
        &config,
        &nominal,
        selection,
        &cohort::Stage::ALL,
    )?;
    if !all {
        return Ok(code);
    }
    merge_and_say(&root, &manifest, &config.replay, &config.analyze, false)?;
    Ok(code)
}

struct SlurmArgs {
    dataset: DatasetArgs,
    out: Option<PathBuf>,
    shards: usize,
    partition: Option<String>,
    time: Option<String>,
    cpus_per_task: usize,
    mem: Option<String>,
    emgpipe: Option<PathBuf>,
    config: Option<PathBuf>,
}

/// A path as the jobs see it: absolute, and quoted for the shell.
fn shell_path(path: &std::path::Path) -> Result<String> {
    let absolute =
        std::path::absolute(path).with_context(|| format!("making {} absolute", path.display()))?;
    let text = absolute.display().to_string();
    Ok(format!("'{}'", text.replace('\'', "'\\''")))
}

fn slurm_command(args: &SlurmArgs) -> Result<ExitCode> {
    let (manifest, manifest_path, data_root) = args.dataset.resolve()?;
    if args.shards == 0 {
        anyhow::bail!("--shards 0: the cohort needs at least one shard");
    }
    if args.cpus_per_task == 0 {
        anyhow::bail!("--cpus-per-task 0: a task needs at least one core");
    }
    // The settings are checked here, once, not by every array task.
    if let Some(path) = &args.config {
        run_config::RunConfig::from_path(path)?
            .validate_for(Some(&manifest), &path.display().to_string())?;
    }
    let root = args.out.clone().unwrap_or_else(|| default_root(&manifest));
    let dir = root.join("slurm");
    let exe = match &args.emgpipe {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("finding this emgpipe binary")?,
    };
    let mut common = format!(
        "--dataset {} --data-root {} --out {}",
        shell_path(&manifest_path)?,
        shell_path(&data_root)?,
        shell_path(&root)?
    );
    if let Some(config) = &args.config {
        common += &format!(" --config {}", shell_path(config)?);
    }
    let mut header = format!(
        "#!/bin/bash\n#SBATCH --cpus-per-task={}\n",
        args.cpus_per_task
    );
    if let Some(p) = &args.partition {
        header += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &args.time {
        header += &format!("#SBATCH --time={t}\n");
    }
    if let Some(m) = &args.mem {
        header += &format!("#SBATCH --mem={m}\n");
    }
    let logs = std::path::absolute(dir.join("logs")).context("the log folder")?;
    std::fs::create_dir_all(&logs).with_context(|| logs.display().to_string())?;
    let name = &manifest.dataset.name;
    let array = format!(
        "{header}#SBATCH --job-name=emgpipe-{name}\n#SBATCH --array=0-{last}\n#SBATCH --output={logs}/shard-%a.out\n\
# One shard of the cohort per array task (written by `emgpipe slurm`).\n\
set -euo pipefail\n\
export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
{exe} run {common} --shard \"${{SLURM_ARRAY_TASK_ID}}/{shards}\"\n",
        last = args.shards - 1,
        logs = logs.display(),
        exe = shell_path(&exe)?,
        shards = args.shards,
    );
    let merge_flags = match &args.config {
        Some(config) => format!(" --config {}", shell_path(config)?),
        None => String::new(),
    };
    let merge = format!(
        "{header}#SBATCH --job-name=emgpipe-{name}-merge\n#SBATCH --output={logs}/merge.out\n\
# The cohort's tables and report, after every shard (written by `emgpipe slurm`).\n\
set -euo pipefail\n\
export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
{exe} merge --dataset {dataset} --data-root {data_root} --out {out}{merge_flags}\n",
        logs = logs.display(),
        exe = shell_path(&exe)?,
        dataset = shell_path(&manifest_path)?,
        data_root = shell_path(&data_root)?,
        out = shell_path(&root)?,
    );
    let array_path = dir.join("array.sbatch");
    let merge_path = dir.join("merge.sbatch");
    emgpipe_io::write_bytes_atomic(&array_path, array.as_bytes())?;
    emgpipe_io::write_bytes_atomic(&merge_path, merge.as_bytes())?;
    let subjects = manifest.subjects.len();
    say!(
        "slurm: {} subjects in {} shards ({}{} per task) of dataset {name}\n  array: {}\n  merge: {}\nsubmit with:\n  jid=$(sbatch --parsable {})\n  sbatch --dependency=afterok:$jid {}",
        subjects,
        args.shards,
        args.cpus_per_task,
        if args.cpus_per_task == 1 { " core" } else { " cores" },
        array_path.display(),
        merge_path.display(),
        shell_path(&array_path)?,
        shell_path(&merge_path)?,
    );
    if args.shards > subjects {
        say!(
            "  note: {} shards for {subjects} subjects: {} tasks will have nothing to do",
            args.shards,
            args.shards - subjects
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `stages` for the selected subjects, each in its own root under `<root>/subjects/`,
/// and prints what each did; returns the exit code and whether the whole cohort was selected.
#[allow(clippy::too_many_arguments)]
fn run_cohort(
    dataset: &DatasetArgs,
    root: &std::path::Path,
    manifest: &emgpipe_io::Manifest,
    data_root: &std::path::Path,
    config: &run_config::RunConfig,
    nominal: &emgpipe_model::ParameterSet,
    selection: &SelectionArgs,
    stages: &[cohort::Stage],
) -> Result<(ExitCode, bool)> {
    let chosen = selection.selection();
    let subjects = chosen.apply(manifest).map_err(anyhow::Error::msg)?;
    let trials = manifest
        .trials
        .iter()
        .filter(|t| subjects.contains(&t.subject))
        .count();
    say!(
        "emgpipe {}: dataset {} ({} of {} subjects{}, {} trials) -> {}",
        if stages.len() == 1 {
            stages[0].name()
        } else {
            "run"
        },
        manifest.dataset.name,
        subjects.len(),
        manifest.subjects.len(),
        chosen
            .shard
            .map(|(i, n)| format!(", shard {i}/{n}"))
            .unwrap_or_default(),
        trials,
        root.display()
    );
    let started = Instant::now();
    let cohort = cohort::CohortRun {
        manifest,
        data_root,
        root,
        config,
        nominal,
        force: selection.force,
    };
    let runs = cohort.run(&subjects, stages);
    let skipped = runs.iter().filter(|r| r.skipped_all()).count();
    let failed: Vec<_> = runs
        .iter()
        .filter_map(|r| r.failed().map(|f| (r, f)))
        .collect();
    let rejected: Vec<(&str, &(String, String))> = runs
        .iter()
        .flat_map(|r| r.rejected.iter().map(move |x| (r.subject_id.as_str(), x)))
        .collect();
    say!(
        "subjects: {} done, {} skipped (up to date), {} failed, in {:.1} s\n  stage times: {}\n  subjects' outputs: {}",
        runs.len() - skipped - failed.len(),
        skipped,
        failed.len(),
        started.elapsed().as_secs_f64(),
        cohort::stage_times(&runs),
        emgpipe_io::cohort::subjects_dir(root).display()
    );
    for (run, reason) in &failed {
        say!("  failed {}: {reason}", run.subject_id);
    }
    if !rejected.is_empty() {
        say!("  rejected {} trials:", rejected.len());
        for (subject, (trial, reason)) in &rejected {
            say!("    {subject}/{trial}: {reason}");
        }
    }
    let code = if failed.is_empty() && rejected.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    };
    if !chosen.is_all() {
        say!(
            "done with this selection; when every shard is done: emgpipe merge --dataset {} --out {}",
            dataset.dataset.display(),
            root.display()
        );
        return Ok((code, false));
    }
    if stages != cohort::Stage::ALL {
        say!(
            "done with {}; `emgpipe merge --dataset {} --out {}` builds the cohort tables and the report",
            stages.iter().map(|s| s.name()).collect::<Vec<_>>().join(", "),
            dataset.dataset.display(),
            root.display()
        );
    }
    Ok((code, true))
}

/// One stage for the selected subjects, in their roots under `<root>/subjects/`.
/// A stage command on the whole output root (`whole`), or, with `--subjects`, `--shard` or
/// `--force`, subject by subject through the cohort machinery with the settings `cohort`
/// loads (only then: the single-root path loads its own, in its own order).
fn stage_or_cohort(
    (dataset, out, selection): (&DatasetArgs, Option<PathBuf>, &SelectionArgs),
    stage: cohort::Stage,
    cohort: impl FnOnce() -> Result<(run_config::RunConfig, emgpipe_model::ParameterSet)>,
    whole: impl FnOnce(&DatasetArgs, Option<PathBuf>) -> Result<ExitCode>,
) -> Result<ExitCode> {
    if selection.cohort_mode() {
        let (config, nominal) = cohort()?;
        stage_cohort(dataset, out, stage, config, nominal, selection)
    } else {
        whole(dataset, out)
    }
}

/// A cohort run's settings when a stage command was given only its own stage's configuration
/// (`set` puts it in): the defaults for every other stage and the shipped nominal set.
fn one_stage_run(
    set: impl FnOnce(&mut run_config::RunConfig),
) -> Result<(run_config::RunConfig, emgpipe_model::ParameterSet)> {
    let mut run = run_config::RunConfig::default();
    set(&mut run);
    Ok((run, gait2392()))
}

/// The nominal parameter set shipped with the model crate.
fn gait2392() -> emgpipe_model::ParameterSet {
    emgpipe_model::ParameterSet::gait2392()
}

fn stage_cohort(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    stage: cohort::Stage,
    config: run_config::RunConfig,
    nominal: emgpipe_model::ParameterSet,
    selection: &SelectionArgs,
) -> Result<ExitCode> {
    let (manifest, _, data_root) = dataset.resolve()?;
    let root = out.unwrap_or_else(|| default_root(&manifest));
    let (code, _) = run_cohort(
        dataset,
        &root,
        &manifest,
        &data_root,
        &config,
        &nominal,
        selection,
        &[stage],
    )?;
    Ok(code)
}

fn merge_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    replay: &emgpipe_replay::ReplayConfig,
    analyze: &emgpipe_analyze::AnalyzeConfig,
    force: bool,
) -> Result<ExitCode> {
    // Its upstream is a folder of subjects, checked below with its own advice.
    let (manifest, root) = stage_inputs("merge", dataset, out)?;
    if !emgpipe_io::cohort::subjects_dir(&root).is_dir() {
        anyhow::bail!(
            "merge reads {}, which is missing: run `emgpipe run --dataset {} --out {}` (or its shards) first",
            emgpipe_io::cohort::subjects_dir(&root).display(),
            dataset.dataset.display(),
            root.display()
        );
    }
    let summary = merge_and_say(&root, &manifest, replay, analyze, force)?;
    Ok(if summary.missing.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}

fn analyze_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    config: Option<&std::path::Path>,
) -> Result<ExitCode> {
    let config = match config {
        Some(path) => {
            let c = run_config::RunConfig::from_path(path)?;
            c.analyze
                .validate()
                .map_err(|e| anyhow::anyhow!("{}: [analyze] {e}", path.display()))?;
            c.analyze
        }
        None => emgpipe_analyze::AnalyzeConfig::default(),
    };
    // The analysis reads no dataset: the manifest only names the default output root.
    let root = match out {
        Some(root) => root,
        None => default_root(&dataset.resolve()?.0),
    };
    let started = Instant::now();
    let summary = emgpipe_analyze::analyze_dataset(&OutputLayout::new(&root), &config)
        .with_context(|| format!("analyzing into {}", root.join("analyze").display()))?;
    say!("analyze: done in {:.1} s", started.elapsed().as_secs_f64());
    say_analysis(&summary.analysis, &summary.out_dir);
    Ok(ExitCode::SUCCESS)
}

/// The analysis' headline numbers, next to the papers'.
fn say_analysis(analysis: &emgpipe_analyze::Analysis, out_dir: &std::path::Path) {
    use emgpipe_analyze::tables::{damping_name, gravity_name};
    for s in &analysis.stability {
        let r = &s.result;
        let verdict = if r.feasible {
            "quadratically stable".to_string()
        } else if r.max_vertex_real_part >= 0.0 {
            "not stable (a vertex is unstable)".to_string()
        } else if s.switching.0 > 1.0 {
            format!(
                "not quadratically stable (a switch {:.3} s / {:.3} s grows ×{:.2} per period)",
                s.switching.1, s.switching.2, s.switching.0
            )
        } else {
            "not quadratically stable (SDP certificate)".to_string()
        };
        let largest = match s.largest_stable_max_nm_per_rad {
            Some(k) => format!("stable up to K_max = {k:.3}"),
            None => "not even K_min alone".to_string(),
        };
        say!(
            "  tele-impedance K_c ∈ [{}, {}] N·m/rad (gravity {}, damping {}): {verdict}; {largest} (paper 000: [1, 1000])",
            s.min_stiffness_nm_per_rad,
            s.max_stiffness_nm_per_rad,
            gravity_name(s.gravity),
            damping_name(s.damping_sign)
        );
    }
    for d in &analysis.designs {
        let published = d.published.map(|p| {
            let f = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v}"));
            format!(
                " (paper 001: α = {}, β = {} s, A = {})",
                f(p.alpha),
                f(p.beta_s),
                p.mean_assistance
            )
        });
        match &d.optimum {
            Some(p) => say!(
                "  OFAC {} ({}): α = {:.4}, β = {:.4} s, A(ω_f) = {:.3}{}",
                d.case,
                d.reading.name(),
                p.alpha,
                p.beta_s,
                p.mean_assistance,
                published.unwrap_or_default()
            ),
            None => say!(
                "  OFAC {} ({}): no feasible (α, β) on the grid{}",
                d.case,
                d.reading.name(),
                published.unwrap_or_default()
            ),
        }
        if let Some(p) = &d.at_published {
            say!(
                "    the paper's (α, β) here: A = {:.3}, {}; PA margin {:.3}, comfort margin {:.3}, stable {}, passive {}, μ_RS {:.3}, μ_RP {:.3}",
                p.mean_assistance,
                if p.feasible { "feasible" } else { "infeasible" },
                p.point_assistance_margin,
                p.comfort_margin,
                p.stable,
                p.passive,
                p.robust_stability_mu,
                p.robust_performance_mu
            );
        }
    }
    say!("  analysis tables: {}", out_dir.display());
}

fn merge_and_say(
    root: &std::path::Path,
    manifest: &emgpipe_io::Manifest,
    replay: &emgpipe_replay::ReplayConfig,
    analyze: &emgpipe_analyze::AnalyzeConfig,
    force: bool,
) -> Result<merge::MergeSummary> {
    let started = Instant::now();
    let summary = merge::merge(root, manifest, replay, analyze, force)
        .with_context(|| format!("merging the cohort in {}", root.display()))?;
    if summary.up_to_date {
        say!(
            "merge: up to date ({} subjects), nothing to do",
            summary.subjects.len()
        );
    } else {
        say!(
            "merge: {} subjects, {} cohort tables, {} per-trial files linked, in {:.1} s",
            summary.subjects.len(),
            summary.tables,
            summary.linked,
            started.elapsed().as_secs_f64()
        );
    }
    if !summary.missing.is_empty() {
        say!(
            "  not in the merge (no finished ingest): {}",
            summary.missing.join(", ")
        );
    }
    if let Some(analysis) = &summary.analysis {
        say_analysis(analysis, &root.join("analyze"));
        let v = &replay.vswing;
        if v.enabled && v.gains == emgpipe_replay::GainSource::Designed {
            if let Some(best) = analysis
                .designs
                .iter()
                .find(|d| d.case == v.design_case && d.reading.name() == v.design_reading)
                .and_then(|d| d.optimum.as_ref())
            {
                say!(
                    "  VSwing replay: OFAC at the designed α = {:.4}, β = {:.4} s ({}/{})",
                    best.alpha,
                    best.beta_s,
                    v.design_case,
                    v.design_reading
                );
            }
        }
    }
    let index = root.join("report/index.html");
    if index.exists() {
        say!(
            "done: outputs in {}\n  open: {}",
            root.display(),
            index.display()
        );
    } else {
        say!(
            "done: no subject was calibrated and validated (no calibration trial with a measured torque?), so there is no report; outputs in {}",
            root.display()
        );
    }
    Ok(summary)
}

fn calibrate_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    calibration: &CalibrationArgs,
) -> Result<ExitCode> {
    let (config, nominal) = calibration.load()?;
    calibrate_stage(dataset, out, &config, &nominal).map(|(code, _)| code)
}

/// Calibrates and says how many subjects were fitted.
fn calibrate_stage(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    config: &emgpipe_calibrate::CalibrateConfig,
    nominal: &emgpipe_model::ParameterSet,
) -> Result<(ExitCode, usize)> {
    let (manifest, root) = stage_inputs("calibrate", dataset, out)?;
    let work = Working::start("calibrate", manifest.subjects.len() as u64);
    work.bar
        .enable_steady_tick(std::time::Duration::from_millis(200));
    let summary = emgpipe_calibrate::calibrate_dataset(
        &manifest,
        &OutputLayout::new(&root),
        nominal,
        config,
        &|subject| {
            work.bar.set_message(subject.to_string());
            work.bar.inc(1);
        },
    )
    .with_context(|| format!("calibrating {}", root.join("condition").display()))?;
    say!(
        "calibrate: {} subjects in {:.1} s",
        summary.fits.len(),
        work.done()
    );
    for fit in &summary.fits {
        let best = &fit.starts[fit.selected];
        // Counted as the solver sees them: a group's shared strength factor is one parameter.
        let poorly = distinct_columns(fit.parameters.iter().filter(|p| p.free && !p.identifiable));
        say!(
            "  {}: RMSE {:.2} N·m on {} samples of {} trials, {} iterations ({}); of {} free parameters {} at a bound, {} poorly identified (the note column says why)",
            fit.subject_id,
            fit.rmse_nm,
            fit.samples,
            fit.trials.len(),
            best.iterations,
            best.termination,
            distinct_columns(&fit.parameters),
            distinct_columns(fit.parameters.iter().filter(|p| p.at_bound)),
            poorly,
        );
    }
    say!("  tables: {}", summary.out_dir.display());
    Ok((report_rejected(&summary.rejected), summary.fits.len()))
}

fn condition_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    config: &emgpipe_condition::ConditionConfig,
) -> Result<ExitCode> {
    let (manifest, root) = stage_inputs("condition", dataset, out)?;
    let work = Working::start("condition", manifest.trials.len() as u64);
    let summary =
        emgpipe_condition::condition_dataset(&manifest, &OutputLayout::new(&root), config, &|| {
            work.bar.inc(1)
        })
        .with_context(|| format!("conditioning {}", root.join("ingest").display()))?;
    say!(
        "condition: {} trials in {:.1} s\n  tables: {}",
        summary.conditioned,
        work.done(),
        summary.out_dir.display()
    );
    Ok(report_rejected(&summary.rejected))
}

/// Lists rejected trials with their reasons; exit code 2 when there are any.
fn report_rejected(rejected: &[Rejected]) -> ExitCode {
    if rejected.is_empty() {
        return ExitCode::SUCCESS;
    }
    say!("  rejected {} trials:", rejected.len());
    for r in rejected {
        say!("    {}/{}: {}", r.subject_id, r.trial_id, r.reason);
    }
    ExitCode::from(2)
}

fn validate_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    nominal: Option<&std::path::Path>,
) -> Result<ExitCode> {
    let (manifest, root) = stage_inputs("validate", dataset, out)?;
    let nominal = match nominal {
        Some(path) => emgpipe_model::ParameterSet::from_path(path)?,
        None => emgpipe_model::ParameterSet::gait2392(),
    };
    let config = emgpipe_validate::ValidateConfig::default();
    let work = Working::start("validate", 0);
    let layout = OutputLayout::new(&root);
    let summary =
        emgpipe_validate::validate_dataset(&manifest, &layout, &nominal, &config, &|| {
            work.bar.inc(1)
        })
        .with_context(|| format!("validating {}", root.display()))?;
    say!(
        "validate: {} held-out trials in {:.1} s",
        summary.trials.len(),
        work.done()
    );
    for row in summary.summary.iter().filter(|r| r.level != "subject_task") {
        say!(
            "  {:<8} {:<6} {:<10} NRMSE {:5.1} % ± {:>4} (nominal model {:5.1} %, linear baseline {:5.1} %) over {} trials",
            row.level,
            row.subject_id.as_deref().unwrap_or("all"),
            row.task.as_deref().unwrap_or("all"),
            100.0 * row.nrmse_mean,
            // One trial has no spread.
            row.nrmse_sd
                .filter(|sd| sd.is_finite())
                .map_or("—".to_string(), |sd| format!("{:.1}", 100.0 * sd)),
            100.0 * row.nominal_nrmse_mean,
            100.0 * row.baseline_nrmse_mean,
            row.trials
        );
    }
    say!(
        "  (paper 000 §3.2 reports a 12.4 % mean; the baseline is a sign-constrained regression of torque on delayed envelopes fitted on the same calibration trials)\n  tables: {}",
        summary.out_dir.display()
    );
    Ok(report_rejected(&summary.rejected))
}

fn replay_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    config: &emgpipe_replay::ReplayConfig,
) -> Result<ExitCode> {
    let (_, root) = stage_inputs("replay", dataset, out)?;
    let work = Working::start("replay", 0);
    let summary =
        emgpipe_replay::replay_dataset(&OutputLayout::new(&root), config, &|done, total| {
            work.bar.set_length(total as u64);
            work.bar.set_position(done as u64);
        })
        .with_context(|| format!("replaying {}", root.display()))?;
    say!(
        "replay: {} runs in {:.1} s ({} series written)",
        summary.runs.len(),
        work.done(),
        summary.series_written
    );
    use emgpipe_replay::controller::ControllerKind;
    use emgpipe_replay::study::Study;
    for r in summary.runs.iter().filter(|r| {
        matches!(
            (r.study, r.controller),
            (Study::SitToStand, ControllerKind::TeleImpedance)
                | (Study::VSwing, ControllerKind::Ofac)
        )
    }) {
        let setting = match (r.parameters.max_stiffness_nm_per_rad, r.parameters.alpha) {
            (Some(k), _) => format!(
                "K_max {k} N·m/rad, k_f {}",
                r.parameters.sensitivity.unwrap_or(f64::NAN)
            ),
            (_, Some(a)) => format!("α {a}, β {}", r.parameters.beta_s.unwrap_or(0.0)),
            _ => String::new(),
        };
        say!(
            "  {:<12} {:<16} {:<16} {:<28} exoskeleton share {:5.1} %, human RMS torque {:+6.1} %",
            r.study.name(),
            r.plant,
            r.controller.name(),
            setting,
            100.0 * r.summary.exo_impulse_share,
            -100.0 * r.summary.human_rms_reduction.unwrap_or(0.0)
        );
    }
    let recorded = summary
        .runs
        .iter()
        .filter(|r| r.study == Study::Recorded && r.controller == ControllerKind::TeleImpedance)
        .count();
    if recorded > 0 {
        say!("  recorded: {recorded} validated trials replayed with tele-impedance and baselines");
    }
    say!(
        "  (paper 000 §8: about 30 % of the user's torque)\n  tables: {}",
        summary.out_dir.display()
    );
    if summary.rejected.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    say!("  rejected {} recorded trials:", summary.rejected.len());
    for r in &summary.rejected {
        say!("    {}: {}", r.path, r.reason);
    }
    Ok(ExitCode::from(2))
}

fn report_command(dataset: &DatasetArgs, out: Option<PathBuf>) -> Result<ExitCode> {
    let (manifest, root) = stage_inputs("report", dataset, out)?;
    let started = Instant::now();
    let summary = emgpipe_report::report_dataset(&OutputLayout::new(&root), &manifest.dataset.name)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("reporting {}", root.display()))?;
    say!(
        "report: {} subject pages, {} validation figures in {:.1} s\n  open: {}\n  summary: {}",
        summary.subject_pages.len(),
        summary.figures,
        started.elapsed().as_secs_f64(),
        summary.index.display(),
        summary.markdown.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn ceinms_subject_command(
    calibration: &std::path::Path,
    subject: &str,
    nominal: &std::path::Path,
    template: &std::path::Path,
    side: &str,
    out: &std::path::Path,
) -> Result<ExitCode> {
    use emgpipe_model::nominal::{write_ceinms_subject, CeinmsUpdate};
    let read = |p: &std::path::Path| {
        std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
    };
    let fitted =
        emgpipe_calibrate::read_fitted_parameters(calibration).map_err(anyhow::Error::msg)?;
    let fit = fitted.get(subject).ok_or_else(|| {
        let mut known: Vec<&String> = fitted.keys().collect();
        known.sort();
        anyhow::anyhow!(
            "{}: no subject {subject:?} (it has {known:?})",
            calibration.display()
        )
    })?;
    let set =
        emgpipe_model::ParameterSet::from_toml(&read(nominal)?, &nominal.display().to_string())
            .map_err(anyhow::Error::msg)?;
    let mut updates = Vec::new();
    let mut not_written = Vec::new();
    for (&muscle, p) in fit.muscles.iter().zip(&fit.parameters) {
        let record = set.record(muscle).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no unit {} (the calibration has it)",
                nominal.display(),
                muscle.name()
            )
        })?;
        let unit = record
            .source_name
            .clone()
            .unwrap_or_else(|| format!("{}{side}", muscle.gait2392_name()));
        let c0_shift_m = p.length.c0_m - record.length_c0_m;
        updates.push(CeinmsUpdate {
            unit: unit.clone(),
            max_force_n: p.max_isometric_force_n,
            pennation_deg: p.pennation_at_optimal_rad.to_degrees(),
            optimal_fiber_length_m: p.optimal_fiber_length_m,
            tendon_slack_length_m: record.tendon_slack_length_m - c0_shift_m,
        });
        not_written.push(format!(
            "{unit}: C1 {:+.2} mm/rad, C2 {:+.2} mm/rad² from nominal, A {:.3}",
            1e3 * (p.length.c1_m_per_rad - record.length_c1_m_per_rad),
            1e3 * (p.length.c2_m_per_rad2 - record.length_c2_m_per_rad2),
            p.activation_shape
        ));
    }
    let text = write_ceinms_subject(&read(template)?, &template.display().to_string(), &updates)
        .map_err(anyhow::Error::msg)?;
    emgpipe_io::parquet_io::write_bytes_atomic(out, text.as_bytes()).map_err(anyhow::Error::msg)?;
    println!(
        "CEINMS subject with {} calibrated units: {}",
        updates.len(),
        out.display()
    );
    println!(
        "not representable in a CEINMS subject file (kept out): delay {:.0} ms, activation dynamics {:?}, and per unit:",
        1e3 * fit.timing.delay_s,
        fit.timing.dynamics
    );
    for line in not_written {
        println!("  {line}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Where `emgpipe nominal` takes the muscle properties from.
enum PropertySource<'a> {
    CeinmsSubject(&'a std::path::Path),
    Osim(&'a std::path::Path),
}

#[allow(clippy::too_many_arguments)]
fn nominal_command(
    properties: PropertySource<'_>,
    knee_hip: &std::path::Path,
    knee_ankle: &std::path::Path,
    muscles: &[String],
    side: &str,
    degree: u8,
    name: &str,
    out: &std::path::Path,
) -> Result<ExitCode> {
    use emgpipe_model::nominal::{
        nominal_from_ceinms, read_ceinms_subject, read_osim_muscles, SweepTable,
    };
    let read = |p: &std::path::Path| {
        std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
    };
    let (source_flag, source_path) = match properties {
        PropertySource::CeinmsSubject(p) => ("--subject-xml", p),
        PropertySource::Osim(p) => ("--osim", p),
    };
    let origin = source_path.display().to_string();
    let subject = match properties {
        PropertySource::CeinmsSubject(_) => read_ceinms_subject(&read(source_path)?, &origin),
        PropertySource::Osim(_) => read_osim_muscles(&read(source_path)?, &origin),
    }
    .map_err(anyhow::Error::msg)?;
    let sweep = |p: &std::path::Path| {
        SweepTable::parse(&read(p)?, &p.display().to_string()).map_err(anyhow::Error::msg)
    };
    let units: Vec<emgpipe_model::Muscle> = if muscles.is_empty() {
        emgpipe_model::Muscle::KNOWN.to_vec()
    } else {
        muscles
            .iter()
            .map(|m| {
                emgpipe_model::Muscle::from_name(m)
                    .ok_or_else(|| anyhow::anyhow!("--muscles: unknown muscle {m:?}"))
            })
            .collect::<Result<_>>()?
    };
    let (set, reports) = nominal_from_ceinms(
        name,
        &subject,
        side,
        &units,
        &sweep(knee_hip)?,
        &sweep(knee_ankle)?,
        degree,
    )
    .map_err(anyhow::Error::msg)?;
    let mut text = format!(
        "# Made by: emgpipe nominal {source_flag} {} --knee-hip-sweep {} --knee-ankle-sweep {} --degree {degree} --out {}\n",
        source_path.display(),
        knee_hip.display(),
        knee_ankle.display(),
        out.display()
    );
    text.push_str("# Fit RMS over each sweep (length / knee moment arm, mm):\n");
    for r in &reports {
        text.push_str(&format!(
            "#   {}: {:.2} / {:.2}\n",
            r.muscle.name(),
            1e3 * r.length_rms_m,
            1e3 * r.moment_arm_rms_m
        ));
        println!(
            "{:<28} length RMS {:.2} mm, moment arm RMS {:.2} mm",
            r.muscle.name(),
            1e3 * r.length_rms_m,
            1e3 * r.moment_arm_rms_m
        );
    }
    text.push_str(&toml::to_string(&set).context("writing the set as TOML")?);
    emgpipe_model::ParameterSet::from_toml(&text, &out.display().to_string())
        .map_err(anyhow::Error::msg)?;
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "nominal parameter set with {} units: {}",
        set.muscle.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// A misspelt command in [`UPSTREAM`] would silently check nothing, and a file under another
    /// stage's folder would send the user to the wrong command.
    #[test]
    fn upstream_names_real_commands_and_their_own_files() {
        let cli = Cli::command();
        let known: Vec<&str> = cli.get_subcommands().map(|c| c.get_name()).collect();
        for (command, needs) in UPSTREAM {
            assert!(known.contains(command), "{command} is not a command");
            for (file, writer) in *needs {
                assert!(known.contains(writer), "{writer} is not a command");
                assert!(
                    file.starts_with(&format!("{writer}/")),
                    "{file} is not under {writer}/"
                );
            }
        }
    }
}
