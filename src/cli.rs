//! The command line: [`main`] parses the words ([`args`]) and hands each command to its edge:
//! the stage commands on a whole dataset ([`stages`]), the runs of many stages or subjects
//! ([`batch`]: `run`, the cohort mode, `slurm`, `merge`), `export` ([`export`]) and the
//! parameter-set commands ([`nominal`]). What is shared stays here: the progress of a command
//! at work ([`Working`]), the default output root and the upstream files each command needs.
//! No science of its own: every number comes from a stage crate.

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

// Declared after `say!`, which their code uses: a macro is in scope in the modules declared
// after it.
mod args;
mod batch;
mod export;
mod nominal;
mod stages;

use args::*;
use batch::*;
use export::*;
use nominal::*;
use stages::*;

use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use emgpipe_simulate::{EncodingChoice, Progress, SimulateConfig};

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
        Command::Nominal(args) => nominal_command(&args),
        Command::CeinmsSubject(args) => ceinms_subject_command(&args),
        Command::Simulate(args) => simulate(&args),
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
            .resolve(None)
            .and_then(|d| conditioning.load(&d.manifest))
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
                let (calibration, nominal) = calibration.load(&dataset.resolve(None)?.manifest)?;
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
        Command::Run(args) => run(&args),
        Command::Slurm(args) => slurm_command(&args),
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
    let Resolved { manifest, root, .. } = dataset.resolve(out)?;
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

/// The nominal parameter set shipped with the model crate.
fn gait2392() -> emgpipe_model::ParameterSet {
    emgpipe_model::ParameterSet::gait2392()
}

/// A subject's verdict in words, for the run's one-line notes: loud where the model is not a
/// usable result.
pub(crate) fn verdict_phrase(verdict: emgpipe_validate::aggregate::Verdict) -> &'static str {
    use emgpipe_validate::aggregate::Verdict;
    match verdict {
        Verdict::BeatsBoth => "beats the baseline and the nominal model",
        Verdict::LosesToBaseline => "NOT USABLE: loses to the linear baseline",
        Verdict::LosesToNominal => "NOT USABLE: loses to the nominal model",
        Verdict::Uncorrelated => {
            "NOT USABLE: does not follow the measured torque (correlation < 0.5)"
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// `emgpipe --help` teaches: the stage chain and the first command to run come from the doc
    /// comment on [`Cli`] (a comment that drifts off the struct leaves only the package's
    /// one-line description).
    #[test]
    fn the_top_level_help_shows_the_stages_and_the_first_command() {
        let help = Cli::command().render_long_help().to_string();
        for line in [
            "ingest → condition → calibrate → validate → replay → report",
            "emgpipe run --dataset datasets/sample",
            "Exit status:",
        ] {
            assert!(
                help.contains(line),
                "`emgpipe --help` lacks {line:?}:\n{help}"
            );
        }
    }

    /// A command's one-line summary in the list of commands is its doc comment's first
    /// paragraph; under `verbatim_doc_comment` a line break there would split the summary.
    #[test]
    fn every_command_summary_is_one_line() {
        for command in Cli::command().get_subcommands() {
            let about = command
                .get_about()
                .map(|a| a.to_string())
                .unwrap_or_default();
            assert!(!about.is_empty(), "{} has no summary", command.get_name());
            assert!(
                !about.contains('\n'),
                "the summary of {} breaks across lines: {about:?}",
                command.get_name()
            );
        }
    }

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
