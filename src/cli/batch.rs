//! Runs of many stages or subjects: `emgpipe run` (the main job), the cohort mode of the stage
//! commands (one subject at a time, stamps, `--shard`), `emgpipe slurm` (a job array and its
//! merge job) and `emgpipe merge`.

use super::*;

pub(super) fn run(args: &RunArgs) -> Result<ExitCode> {
    let RunArgs {
        dataset,
        out,
        config: config_file,
        conditioning,
        calibration,
        replay,
        selection,
        accept_poor_fits,
        stages,
    } = args;
    let target = dataset.resolve(out.clone())?;
    let manifest = &target.manifest;
    // Every stage's configuration and the selection are read and checked before any work.
    let config = match config_file {
        Some(path) => {
            let config = run_config::RunConfig::from_path(path)?;
            config.validate_for(Some(manifest), &path.display().to_string())?;
            config
        }
        None => {
            let config = run_config::RunConfig {
                condition: conditioning.load(manifest)?,
                calibration: calibration.load(manifest)?.0,
                replay: replay.load()?,
                analyze: Default::default(),
            };
            run_config::check_design_source(&config.replay, &config.analyze)
                .map_err(anyhow::Error::msg)?;
            config
        }
    };
    let nominal = calibration.load_nominal()?;
    let (subject_stages, controllers) = match stages {
        Some(text) => cohort::parse_stages(text).map_err(anyhow::Error::msg)?,
        None if cohort::has_exoskeleton(manifest) => (cohort::Stage::ALL.to_vec(), true),
        None => {
            say!(
                "  no exoskeleton in this dataset (sensors.series_stiffness_nm_per_rad): stages ingest..validate; the controller replay and analysis are off (--stages ingest..analyze turns them on)"
            );
            (cohort::Stage::ALL[..4].to_vec(), false)
        }
    };
    let (code, all) = run_cohort(
        dataset,
        &target,
        &config,
        &nominal,
        selection,
        &subject_stages,
    )?;
    if !all {
        return Ok(code);
    }
    let (_, poor) = merge_and_say(
        &target.root,
        manifest,
        &config.replay,
        &config.analyze,
        false,
        controllers,
    )?;
    if poor > 0 && !accept_poor_fits {
        say!(
            "exit 2: {poor} subject{} without a usable model (see above); --accept-poor-fits exits 0 all the same",
            if poor == 1 { "" } else { "s" }
        );
        return Ok(ExitCode::from(2));
    }
    Ok(code)
}

/// Prints each subject's verdict from the cohort's `validation_summary` (leading with those
/// that are not usable) and returns how many are not.
fn say_verdicts(root: &std::path::Path) -> Result<usize> {
    let path = root.join("validate/validation_summary.parquet");
    if !path.exists() {
        return Ok(0);
    }
    let table = emgpipe_io::columns::TableColumns::read(&path).map_err(anyhow::Error::msg)?;
    let level = table.text("level").map_err(anyhow::Error::msg)?;
    let subject = table.opt_text("subject_id").map_err(anyhow::Error::msg)?;
    let verdict = table.text("verdict").map_err(anyhow::Error::msg)?;
    let number = |name: &str| table.f64(name).map_err(anyhow::Error::msg);
    let (nrmse, baseline, nominal, correlation) = (
        number("nrmse_mean")?,
        number("baseline_nrmse_mean")?,
        number("nominal_nrmse_mean")?,
        number("correlation_mean")?,
    );
    let mut rows: Vec<usize> = (0..level.len())
        .filter(|&i| level[i] == "subject")
        .collect();
    rows.sort_by_key(|&i| verdict[i] == "beats_both");
    let mut poor = 0;
    for i in rows {
        let usable = verdict[i] == "beats_both";
        poor += usize::from(!usable);
        say!(
            "  {} {}: held-out NRMSE {:.1} % against linear baseline {:.1} % and nominal model {:.1} %, correlation {:.2}: {}",
            if usable { "verdict" } else { "NOT USABLE" },
            subject[i].as_deref().unwrap_or("?"),
            100.0 * nrmse[i],
            100.0 * baseline[i],
            100.0 * nominal[i],
            correlation[i],
            verdict[i].replace('_', " ")
        );
    }
    Ok(poor)
}

/// A path as the jobs see it: absolute, and quoted for the shell.
pub(super) fn shell_path(path: &std::path::Path) -> Result<String> {
    let absolute =
        std::path::absolute(path).with_context(|| format!("making {} absolute", path.display()))?;
    let text = absolute.display().to_string();
    Ok(format!("'{}'", text.replace('\'', "'\\''")))
}

pub(super) fn slurm_command(args: &SlurmArgs) -> Result<ExitCode> {
    let Resolved {
        manifest,
        manifest_path,
        data_root,
        root,
    } = args.dataset.resolve(args.out.clone())?;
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
    // The split the jobs calibrate and validate on, as this command was given it.
    for (flag, names) in [
        ("--calibrate-on", &args.dataset.calibrate_on),
        ("--validate-on", &args.dataset.validate_on),
    ] {
        if !names.is_empty() {
            common += &format!(" {flag} '{}'", names.join(",").replace('\'', "'\\''"));
        }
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
pub(super) fn run_cohort(
    dataset: &DatasetArgs,
    target: &Resolved,
    config: &run_config::RunConfig,
    nominal: &emgpipe_model::ParameterSet,
    selection: &SelectionArgs,
    stages: &[cohort::Stage],
) -> Result<(ExitCode, bool)> {
    let Resolved {
        manifest,
        data_root,
        root,
        ..
    } = target;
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
    if stages.len() == 1 {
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
pub(super) fn stage_or_cohort(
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
pub(super) fn one_stage_run(
    set: impl FnOnce(&mut run_config::RunConfig),
) -> Result<(run_config::RunConfig, emgpipe_model::ParameterSet)> {
    let mut run = run_config::RunConfig::default();
    set(&mut run);
    Ok((run, gait2392()))
}

pub(super) fn stage_cohort(
    dataset: &DatasetArgs,
    out: Option<PathBuf>,
    stage: cohort::Stage,
    config: run_config::RunConfig,
    nominal: emgpipe_model::ParameterSet,
    selection: &SelectionArgs,
) -> Result<ExitCode> {
    let target = dataset.resolve(out)?;
    Ok(run_cohort(dataset, &target, &config, &nominal, selection, &[stage])?.0)
}

pub(super) fn merge_command(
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
    let (summary, _) = merge_and_say(
        &root,
        &manifest,
        replay,
        analyze,
        force,
        cohort::has_exoskeleton(&manifest),
    )?;
    Ok(if summary.missing.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}

pub(super) fn merge_and_say(
    root: &std::path::Path,
    manifest: &emgpipe_io::Manifest,
    replay: &emgpipe_replay::ReplayConfig,
    analyze: &emgpipe_analyze::AnalyzeConfig,
    force: bool,
    controllers: bool,
) -> Result<(merge::MergeSummary, usize)> {
    let started = Instant::now();
    let summary = merge::merge(root, manifest, replay, analyze, force, controllers)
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
    // The answer first: each subject's verdict, before the controller analysis.
    let poor = say_verdicts(root)?;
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
    Ok((summary, poor))
}
