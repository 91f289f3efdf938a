use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use emgpipe_simulate::{EncodingChoice, Progress, SimulateConfig};

/// emgpipe turns raw EMG and knee-exoskeleton logs into calibrated subject models.
///
/// The stages follow Karavas et al. 2015 (paper 000) and run as batch jobs, each writing
/// Parquet tables whose schemas live in `schemas/`:
///
///   ingest → condition → calibrate → validate → replay
///
/// Start with the bundled synthetic cohort:
///
///   emgpipe run --dataset datasets/sample
///
/// or make a new one with known true parameters:
///
///   emgpipe simulate --subjects 10 --out outputs/cohort10
#[derive(Parser)]
#[command(name = "emgpipe", version, about, long_about, verbatim_doc_comment)]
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
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate { subjects, seed, encoding, spread, out, no_truth_signals } => {
            simulate(subjects, seed, encoding, spread, out, !no_truth_signals)
        }
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>10} [{bar:40}] {pos}/{len} {msg} ({elapsed})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

fn simulate(subjects: usize, seed: u64, encoding: Encoding, spread: f64, out: PathBuf, truth_signals: bool) -> Result<ExitCode> {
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
        dataset_name: out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "synthetic".into()),
        ..SimulateConfig::default()
    };
    let started = Instant::now();
    let progress = bar(0, "simulate");
    let summary = emgpipe_simulate::generate(&config, &out, &|event| match event {
        Progress::Planned { trials } => progress.set_length(trials as u64),
        Progress::TrialDone { subject, trial } => {
            progress.set_message(format!("{subject}/{trial}"));
            progress.inc(1);
        }
    })
    .with_context(|| format!("simulating into {}", out.display()))?;
    progress.finish_and_clear();
    println!(
        "simulated {} subjects, {} trials, {:.1} MB in {:.1} s\n  manifest:     {}\n  trials:       {}/<subject>/<trial>.mcap\n  ground truth: {}/ground_truth/",
        summary.subjects,
        summary.trials,
        summary.bytes_written as f64 / 1e6,
        started.elapsed().as_secs_f64(),
        summary.manifest_path.display(),
        out.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
