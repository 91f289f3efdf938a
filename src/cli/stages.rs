//! The stage commands on a whole dataset: simulate, check, ingest, condition, calibrate,
//! validate, replay, report and analyze, each a thin edge over its stage crate that says where
//! its outputs went.

use super::*;

pub(super) fn simulate(args: &SimulateArgs) -> Result<ExitCode> {
    let out = &args.out;
    let config = SimulateConfig {
        seed: args.seed,
        subjects: args.subjects,
        encoding: match args.encoding {
            Encoding::Cdr => EncodingChoice::Cdr,
            Encoding::Json => EncodingChoice::Json,
            Encoding::Alternate => EncodingChoice::Alternate,
        },
        parameter_spread: args.spread,
        truth_signals: !args.no_truth_signals,
        dataset_name: out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "synthetic".into()),
        ..SimulateConfig::default()
    };
    let work = Working::start("simulate", 0);
    let summary = emgpipe_simulate::generate(&config, out, &|event| match event {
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

/// The manifest's model-muscle names (channels, `also_drives`, MuscleAnalysis units) that the
/// model does not know.
pub(super) fn unknown_muscles(manifest: &emgpipe_io::Manifest) -> Vec<String> {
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

pub(super) fn check_command(
    dataset: &DatasetArgs,
    conditioning: &ConditionArgs,
) -> Result<ExitCode> {
    let Resolved {
        manifest,
        manifest_path,
        data_root,
        ..
    } = dataset.resolve(None)?;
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
                let window = match (manifest.dataset.format.as_str(), t.kinematics_span_s) {
                    ("opensim", Some((a, b))) => format!(" (analysis window {a:.3}–{b:.3} s)"),
                    _ => String::new(),
                };
                say!(
                    "  ok       {}/{}: {} channels × {} samples at {}, {} kinematics samples at {}{window}, {:.1} s, {} gaps, {} warnings",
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

pub(super) fn ingest_command(dataset: &DatasetArgs, out: Option<PathBuf>) -> Result<ExitCode> {
    let Resolved {
        manifest,
        manifest_path,
        data_root,
        root,
    } = dataset.resolve(out)?;
    let layout = OutputLayout::new(root);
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

pub(super) fn condition_command(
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

pub(super) fn calibrate_command(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    calibration: &CalibrationArgs,
) -> Result<ExitCode> {
    let (config, nominal) = calibration.load(&dataset.resolve(out.clone())?.manifest)?;
    calibrate_stage(dataset, out, &config, &nominal).map(|(code, _)| code)
}

/// Calibrates and says how many subjects were fitted.
pub(super) fn calibrate_stage(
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

pub(super) fn validate_command(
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

pub(super) fn replay_command(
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

pub(super) fn report_command(dataset: &DatasetArgs, out: Option<PathBuf>) -> Result<ExitCode> {
    let (manifest, root) = stage_inputs("report", dataset, out)?;
    let started = Instant::now();
    let summary = emgpipe_report::report_dataset(
        &OutputLayout::new(&root),
        &manifest.dataset.name,
        &manifest.dataset.protocol,
    )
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

pub(super) fn analyze_command(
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
        None => dataset.resolve(None)?.root,
    };
    let started = Instant::now();
    let summary = emgpipe_analyze::analyze_dataset(&OutputLayout::new(&root), &config)
        .with_context(|| format!("analyzing into {}", root.join("analyze").display()))?;
    say!("analyze: done in {:.1} s", started.elapsed().as_secs_f64());
    say_analysis(&summary.analysis, &summary.out_dir);
    Ok(ExitCode::SUCCESS)
}

/// The analysis' headline numbers, next to the papers'.
pub(super) fn say_analysis(analysis: &emgpipe_analyze::Analysis, out_dir: &std::path::Path) {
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

pub(super) fn config_command(defaults: bool) -> Result<ExitCode> {
    if !defaults {
        anyhow::bail!("config: nothing to do; `emgpipe config --defaults` prints the defaults");
    }
    say!("{}", run_config::RunConfig::default().to_commented_toml()?);
    Ok(ExitCode::SUCCESS)
}
