//! Reports a scientist would rather look at than read: for each subject a self-contained HTML
//! page (inline SVG, no scripts, no external files) with the calibration summary (parameters,
//! bound hits, standard errors, identifiability findings, convergence plot) and, for every
//! held-out trial, the validation figure in the manner of paper 000 Fig. 4; a cohort page with
//! the NRMSE distribution per task; and a short Markdown summary for the terminal or a lab log.
//!
//! Everything is read back from the stages' Parquet outputs, so a report can be regenerated
//! without recomputing anything: [`report_dataset`] takes the output root of `emgpipe run`.
//!
//! ```no_run
//! let layout = emgpipe_io::OutputLayout::new("outputs/sample");
//! let summary = emgpipe_report::report_dataset(&layout, "sample", "karavas2015_table1")?;
//! println!("open {}", summary.index.display());
//! # Ok::<(), String>(())
//! ```

mod analysis_page;
pub mod html;
mod palette;
pub mod plots;
mod replay_page;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use emgpipe_io::columns::TableColumns;
use emgpipe_io::{write_bytes_atomic, OutputLayout, Stage};
use emgpipe_model::{Muscle, MuscleGroup};
use plotters::style::RGBColor;

use html::{escape, page};
use plots::{decimate, Line};

/// The published mean NRMSE over the test trials, paper 000 §3.2.
pub const PUBLISHED_MEAN_NRMSE: f64 = 0.124;

/// Where [`report_dataset`] wrote the report.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// The cohort page, `report/index.html`.
    pub index: PathBuf,
    /// The short Markdown summary, `report/summary.md`.
    pub markdown: PathBuf,
    /// One page per calibrated subject, `report/<subject>.html`.
    pub subject_pages: Vec<PathBuf>,
    /// Validation figures drawn.
    pub figures: usize,
}

/// The torque series of a validation figure: legend label and `validation_series` column.
const TORQUE_SERIES: [(&str, &str); 4] = [
    ("measured τ", "measured_torque_nm"),
    ("calibrated model τ (Eq. 9)", "model_torque_nm"),
    ("nominal model τ", "nominal_model_torque_nm"),
    ("linear baseline τ", "baseline_torque_nm"),
];
/// Trials longer than this also get a zoomed figure of `ZOOM_S` from their middle.
const LONG_TRIAL_S: f64 = 15.0;
const ZOOM_S: f64 = 10.0;

const TORQUE_COLORS: [RGBColor; 4] = [palette::BLACK, palette::RED, palette::GREY, palette::GREEN];
const ANGLE_COLOR: RGBColor = palette::BLUE;
/// One per known muscle, by `Muscle::index` (the paper's six keep their colors).
const MUSCLE_COLORS: [RGBColor; 10] = {
    let t = palette::TAB10;
    [t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[7], t[3]]
};

fn write_page(path: &Path, title: &str, body: &str) -> Result<(), String> {
    write_bytes_atomic(path, page(title, body).as_bytes()).map_err(|e| e.to_string())
}

fn percent(v: f64) -> String {
    if v.is_finite() {
        format!("{:.1} %", 100.0 * v)
    } else {
        "–".into()
    }
}

fn number(v: f64) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "–".into()
        } else {
            "∞".into()
        };
    }
    if v == 0.0 {
        return "0".into();
    }
    let magnitude = v.abs().log10();
    if (-2.0..4.0).contains(&magnitude) {
        format!("{v:.4}")
    } else {
        format!("{v:.3e}")
    }
}

/// The muscles whose envelopes the figure shows: the agonists of the task (flexors in flexion,
/// extensors in extension), every known muscle otherwise.
fn contributing(task: &str) -> Vec<Muscle> {
    let group = match task {
        "flexion" => Some(MuscleGroup::Flexor),
        "extension" => Some(MuscleGroup::Extensor),
        _ => None,
    };
    Muscle::KNOWN
        .into_iter()
        .filter(|m| group.is_none_or(|g| m.group() == g))
        .collect()
}

/// The subject page's first block: whether its calibrated model is a usable result, with the
/// held-out NRMSE against the linear baseline and the nominal model (`validation_summary`'s
/// subject row; docs/validate.md has the rule).
fn verdict_banner(subject: &str, cohort: &TableColumns) -> Result<String, String> {
    let level = cohort.text("level")?;
    let subjects = cohort.opt_text("subject_id")?;
    let Some(i) = (0..level.len())
        .find(|&i| level[i] == "subject" && subjects[i].as_deref() == Some(subject))
    else {
        return Ok(String::new());
    };
    let verdict = cohort.text("verdict")?[i].clone();
    let (nrmse, baseline, nominal, correlation, trials) = (
        cohort.f64("nrmse_mean")?[i],
        cohort.f64("baseline_nrmse_mean")?[i],
        cohort.f64("nominal_nrmse_mean")?[i],
        cohort.f64("correlation_mean")?[i],
        cohort.i64("trials")?[i],
    );
    let usable = verdict == "beats_both";
    let headline = match verdict.as_str() {
        "beats_both" => {
            "Usable: the calibrated model beats the linear baseline and the nominal model"
        }
        "loses_to_baseline" => "Not usable: the calibrated model loses to the linear baseline",
        "loses_to_nominal" => "Not usable: the calibrated model loses to the nominal model",
        _ => "Not usable: the calibrated model does not follow the measured torque",
    };
    Ok(format!(
        "<p class=\"verdict {}\" id=\"verdict\" data-verdict=\"{}\"><strong>{headline}.</strong> Held-out NRMSE {} over {trials} trial{} against {} for the linear baseline and {} for the nominal model; correlation with the measured torque {}.</p>",
        if usable { "usable" } else { "poor" },
        escape(&verdict),
        percent(nrmse),
        if trials == 1 { "" } else { "s" },
        percent(baseline),
        percent(nominal),
        number(correlation)
    ))
}

/// Whether a dataset's protocol (the manifest's `dataset.protocol`) is paper 000's Table 1
/// protocol, the only one its published 12.4 % mean is a reference for.
pub fn is_paper_protocol(protocol: &str) -> bool {
    protocol.starts_with("karavas2015")
}

/// Writes `<root>/report/`: `index.html`, one `<subject>.html` per calibrated subject and
/// `summary.md`, from the Parquet outputs under `root`. `protocol` is the manifest's: the
/// paper's published mean is drawn as a reference only for its own protocol.
pub fn report_dataset(
    layout: &OutputLayout,
    dataset_name: &str,
    protocol: &str,
) -> Result<ReportSummary, String> {
    let out = layout.stage_dir(Stage::Report);
    let read = |stage, table| TableColumns::read(&layout.table_path(stage, table));
    let parameters = read(Stage::Calibrate, "calibration_parameters")?;
    let summary = read(Stage::Calibrate, "calibration_summary")?;
    let trace = read(Stage::Calibrate, "calibration_trace")?;
    let metrics = read(Stage::Validate, "validation_metrics")?;
    let cohort = read(Stage::Validate, "validation_summary")?;

    let metric_subjects = metrics.text("subject_id")?;
    let metric_trials = metrics.text("trial_id")?;
    let metric_tasks = metrics.text("task")?;
    let nrmse = metrics.f64("nrmse")?;
    let nominal_nrmse = metrics.f64("nominal_nrmse")?;
    let baseline_nrmse = metrics.f64("baseline_nrmse")?;
    let rmse = metrics.f64("rmse_nm")?;
    let r2 = metrics.f64("r_squared")?;
    let lag = metrics.f64("best_lag_s")?;
    let lag_r = metrics.f64("best_lag_correlation")?;

    let mut subjects: Vec<String> = summary.text("subject_id")?;
    subjects.dedup();
    let mut pages = Vec::new();
    let mut figures = 0;
    for subject in &subjects {
        let mut body = String::new();
        body += &format!(
            "<p><a href=\"index.html\">← cohort</a></p><h1>Subject {} <small>{}</small></h1>",
            escape(subject),
            escape(dataset_name)
        );
        body += &verdict_banner(subject, &cohort)?;
        body += "<h2>Validation on held-out trials (paper 000 Fig. 4)</h2>";
        body += "<p>Upper panel: measured torque τ<sub>measured</sub> = τ<sub>g</sub> + τ<sub>e</sub> (Eq. 13), the calibrated model torque (Eq. 9), the nominal model and the linear baseline (a sign-constrained regression of torque on delayed envelopes, fitted on the same calibration trials: the model adds something only where it beats it), with the knee angle on the right axis. Lower panel: the normalized EMG envelopes u<sub>i</sub> of the task's agonists (the model inputs).</p>";
        body += "<table><tr><th>trial</th><th>task</th><th>NRMSE</th><th>nominal NRMSE</th><th>baseline NRMSE</th><th>RMSE [N·m]</th><th>R²</th><th>best lag [ms]</th><th>r at lag</th></tr>";
        let rows: Vec<usize> = (0..metric_subjects.len())
            .filter(|&i| &metric_subjects[i] == subject)
            .collect();
        for &i in &rows {
            body += &format!(
                "<tr><td><a href=\"#trial-{t}\">{t}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.0}</td><td>{}</td></tr>",
                escape(&metric_tasks[i]),
                percent(nrmse[i]),
                percent(nominal_nrmse[i]),
                percent(baseline_nrmse[i]),
                number(rmse[i]),
                number(r2[i]),
                1000.0 * lag[i],
                number(lag_r[i]),
                t = escape(&metric_trials[i]),
            );
        }
        body += "</table>";
        for &i in &rows {
            let series = TableColumns::read(&layout.trial_table_path(
                Stage::Validate,
                "series",
                subject,
                &metric_trials[i],
            ))?;
            let time = series.f64("time_s")?;
            let columns: Vec<Vec<f64>> = TORQUE_SERIES
                .iter()
                .map(|(_, column)| series.f64(column))
                .collect::<Result<_, String>>()?;
            let angle_deg: Vec<f64> = series
                .f64("knee_angle_rad")?
                .iter()
                .map(|a| a.to_degrees())
                .collect();
            // The model's units among the task's agonists: a unit the model lacks is all null.
            let mut muscles = Vec::new();
            let mut emg_columns: Vec<Vec<f64>> = Vec::new();
            for m in contributing(&metric_tasks[i]) {
                let values = series.f64(&format!("emg_{}", m.name()))?;
                if values.iter().any(|v| v.is_finite()) {
                    muscles.push(m);
                    emg_columns.push(values);
                }
            }
            let title = format!(
                "{subject} {} ({}): NRMSE {}",
                metric_trials[i],
                metric_tasks[i],
                percent(nrmse[i])
            );
            // The whole trial, and for a long one (a minute of gait is ~50 strides) a 10 s
            // window from its middle, where the strides can be read.
            let n = time.len();
            let mut windows = vec![(0, n, title.clone())];
            if let (Some(&t0), Some(&t1)) = (time.first(), time.last()) {
                if t1 - t0 > LONG_TRIAL_S {
                    let centre = 0.5 * (t0 + t1);
                    let from = time.partition_point(|t| *t < centre - 0.5 * ZOOM_S);
                    let to = time.partition_point(|t| *t < centre + 0.5 * ZOOM_S);
                    windows.push((
                        from,
                        to,
                        format!("{title}, {:.0}–{:.0} s", time[from], time[to - 1]),
                    ));
                }
            }
            let mut svgs = String::new();
            for (from, to, caption) in &windows {
                let t = &time[*from..*to];
                let span = (
                    t.first().copied().unwrap_or(0.0),
                    t.last().copied().unwrap_or(1.0),
                );
                let torque_lines: Vec<Line> = TORQUE_SERIES
                    .iter()
                    .zip(&columns)
                    .enumerate()
                    .map(|(k, ((label, _), values))| Line {
                        label,
                        points: decimate(t, &values[*from..*to]),
                        color: TORQUE_COLORS[k],
                    })
                    .collect();
                let angle = Line {
                    label: "knee angle",
                    points: decimate(t, &angle_deg[*from..*to]),
                    color: ANGLE_COLOR,
                };
                let emg: Vec<Line> = muscles
                    .iter()
                    .zip(&emg_columns)
                    .map(|(m, values)| Line {
                        label: m.name(),
                        points: decimate(t, &values[*from..*to]),
                        color: MUSCLE_COLORS[m.index()],
                    })
                    .collect();
                svgs += &plots::validation_figure(caption, span, &torque_lines, &angle, &emg)?;
            }
            body += &format!(
                "<figure id=\"trial-{t}\" data-trial=\"{t}\">{svgs}<figcaption>{}</figcaption></figure>",
                escape(&title),
                t = escape(&metric_trials[i])
            );
            figures += 1;
        }
        // The calibration after the answer it led to.
        body += &calibration_section(subject, &parameters, &summary, &trace)?;
        let path = out.join(format!("{subject}.html"));
        write_bytes_atomic(
            &path,
            page(&format!("emgpipe — {subject}"), &body).as_bytes(),
        )
        .map_err(|e| e.to_string())?;
        pages.push(path);
    }

    // Cohort page.
    let mut by_task: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for i in 0..nrmse.len() {
        by_task
            .entry(metric_tasks[i].clone())
            .or_default()
            .push(nrmse[i]);
    }
    let tasks: Vec<(String, Vec<f64>)> = by_task.into_iter().collect();
    let paper_protocol = is_paper_protocol(protocol);
    let distribution =
        plots::nrmse_distribution(&tasks, paper_protocol.then_some(PUBLISHED_MEAN_NRMSE))?;
    let level = cohort.text("level")?;
    let c_subject = cohort.opt_text("subject_id")?;
    let c_task = cohort.opt_text("task")?;
    let c_trials = cohort.i64("trials")?;
    let c_mean = cohort.f64("nrmse_mean")?;
    let c_sd = cohort.f64("nrmse_sd")?;
    let c_nominal = cohort.f64("nominal_nrmse_mean")?;
    let c_baseline = cohort.f64("baseline_nrmse_mean")?;
    let c_r2 = cohort.f64("r_squared_mean")?;
    let reference = if paper_protocol {
        "The paper reports a mean NRMSE of 12.4 % over its test trials of this protocol."
            .to_string()
    } else {
        format!(
            "The paper's 12.4 % comes from its own Table 1 protocol; this dataset's is {}, so it is not a reference here: the linear baseline and the nominal model are.",
            escape(if protocol.is_empty() { "not stated" } else { protocol })
        )
    };
    let mut body = format!(
        "<h1>emgpipe report — {}</h1><p>Calibrated EMG-driven knee models (paper 000 §3.1) validated on held-out trials (§3.2). {reference}</p>",
        escape(dataset_name)
    );
    body += &format!(
        "<figure id=\"nrmse-distribution\">{distribution}<figcaption>NRMSE of every held-out trial by task; bars: task means{}.</figcaption></figure>",
        if paper_protocol { "; grey line: the published mean" } else { "" }
    );
    let c_verdict = cohort.text("verdict")?;
    body += "<table><tr><th>level</th><th>subject</th><th>task</th><th>trials</th><th>NRMSE mean</th><th>NRMSE sd</th><th>nominal model NRMSE</th><th>linear baseline NRMSE</th><th>R² mean</th><th>verdict</th></tr>";
    for i in 0..level.len() {
        let subject_cell = match &c_subject[i] {
            Some(s) => format!("<a href=\"{0}.html\">{0}</a>", escape(s)),
            None => "all".into(),
        };
        body += &format!(
            "<tr><td>{}</td><td>{subject_cell}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&level[i]),
            escape(c_task[i].as_deref().unwrap_or("all")),
            c_trials[i],
            percent(c_mean[i]),
            percent(c_sd[i]),
            percent(c_nominal[i]),
            percent(c_baseline[i]),
            number(c_r2[i]),
            escape(&c_verdict[i].replace('_', " "))
        );
    }
    body += "</table><h2>Subjects</h2><ul>";
    for subject in &subjects {
        body += &format!("<li><a href=\"{0}.html\">{0}</a></li>", escape(subject));
    }
    body += "</ul>";
    let replay_figures = replay_page::write_replay_page(layout, &out)?;
    if let Some(n) = replay_figures {
        figures += n;
        body += "<h2>Replay</h2><p><a href=\"replay.html\">Replayed controller studies</a>: tele-impedance sit-to-stand (paper 000 Fig. 15), OFAC on the VSwing models (paper 001 Fig. 19), recorded trials.</p>";
    }
    if let Some(n) = analysis_page::write_analysis_page(layout, &out)? {
        figures += n;
        body += "<h2>Analysis</h2><p><a href=\"analysis.html\">Controller analysis</a>: Bode plots and dominant poles of the tele-impedance loop (paper 000 Fig. 11–12), quadratic stability of a time-varying K_c (§6.3), μ curves and the α–β design map of the robust OFAC (paper 001 Fig. 15, 17).</p>";
    }
    let index = out.join("index.html");
    write_bytes_atomic(
        &index,
        page(&format!("emgpipe — {dataset_name}"), &body).as_bytes(),
    )
    .map_err(|e| e.to_string())?;

    // Markdown summary.
    let mut md = format!("# emgpipe: {dataset_name}\n\n| level | subject | task | trials | NRMSE mean | sd | nominal NRMSE | linear baseline NRMSE |\n|---|---|---|---|---|---|---|---|\n");
    for i in 0..level.len() {
        md += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            level[i],
            c_subject[i].as_deref().unwrap_or("all"),
            c_task[i].as_deref().unwrap_or("all"),
            c_trials[i],
            percent(c_mean[i]),
            percent(c_sd[i]),
            percent(c_nominal[i]),
            percent(c_baseline[i])
        );
    }
    md += "\nPublished (paper 000 §3.2): 12.4 % mean NRMSE. NRMSE here is RMSE / range (Eq. 14 with the mean; see the validate crate).\nReport: [index.html](index.html), beside this file.\n";
    let markdown = out.join("summary.md");
    write_bytes_atomic(&markdown, md.as_bytes()).map_err(|e| e.to_string())?;
    Ok(ReportSummary {
        index,
        markdown,
        subject_pages: pages,
        figures,
    })
}

fn calibration_section(
    subject: &str,
    parameters: &TableColumns,
    summary: &TableColumns,
    trace: &TableColumns,
) -> Result<String, String> {
    let mut s = String::from("<h2>Calibration (paper 000 §3.1)</h2>");
    let subjects = summary.text("subject_id")?;
    let selected = summary.bool("selected")?;
    let start = summary.i64("start")?;
    let final_cost = summary.f64("final_cost")?;
    let rmse = summary.f64("rmse_nm")?;
    let iterations = summary.i64("iterations")?;
    let termination = summary.text("termination")?;
    let evaluations = summary.i64("cost_evaluations")?;
    let samples = summary.i64("samples")?;
    let trials = summary.text("trials")?;
    let inflation = summary.f64("standard_error_inflation")?;
    let rank = summary.i64("jtj_rank")?;
    let free = summary.i64("free_parameters")?;
    let preset = summary.text("preset")?;
    let units = summary.text("muscles")?;
    let delay = summary.f64("delay_s")?;
    let dynamics = summary.text("activation_dynamics")?;
    let prior = summary.f64("prior_weight")?;
    let c0_box = summary.f64("c0_slack_fraction")?;
    s += "<table><tr><th>start</th><th>selected</th><th>final cost [N²·m²]</th><th>RMSE [N·m]</th><th>iterations</th><th>termination</th><th>cost evaluations</th></tr>";
    let mut info = String::new();
    for i in (0..subjects.len()).filter(|&i| subjects[i] == subject) {
        s += &format!(
            "<tr{}><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            if selected[i] { " class=\"selected\"" } else { "" },
            start[i],
            if selected[i] { "✔" } else { "" },
            number(final_cost[i]),
            number(rmse[i]),
            iterations[i],
            escape(&termination[i]),
            evaluations[i]
        );
        if selected[i] {
            info = format!(
                "<p>{} calibration samples from trials {}; {} free parameters; JᵀJ numerical rank {}; standard errors inflated ×{:.2} for the serial correlation of the residuals.</p>",
                samples[i],
                escape(&trials[i]),
                free[i],
                rank[i],
                inflation[i]
            ) + &format!(
                "<p>Preset <code>{}</code>; units {}; electromechanical delay {:.0} ms; activation dynamics {}; prior weight λ = {} (N·m)²; C0 box {} (settings chosen inside the calibration trials: <code>calibration_selection.parquet</code>).</p>",
                escape(&preset[i]),
                escape(&units[i].replace(',', ", ")),
                1000.0 * delay[i],
                escape(&dynamics[i]),
                number(prior[i]),
                if c0_box[i].is_nan() {
                    "as configured".to_string()
                } else {
                    format!("±{:.0} % of the tendon slack length", 100.0 * c0_box[i])
                }
            );
        }
    }
    s += "</table>";
    s += &info;
    // Convergence plot.
    let t_subject = trace.text("subject_id")?;
    let t_start = trace.i64("start")?;
    let t_iteration = trace.i64("iteration")?;
    let t_cost = trace.f64("cost")?;
    let mut lines = Vec::new();
    let mut starts: Vec<i64> = (0..t_subject.len())
        .filter(|&i| t_subject[i] == subject)
        .map(|i| t_start[i])
        .collect();
    starts.dedup();
    let labels: Vec<String> = starts.iter().map(|k| format!("start {k}")).collect();
    for (n, k) in starts.iter().enumerate() {
        let points = (0..t_subject.len())
            .filter(|&i| t_subject[i] == subject && t_start[i] == *k)
            .map(|i| (t_iteration[i] as f64, t_cost[i]))
            .collect();
        lines.push(Line {
            label: &labels[n],
            points,
            color: MUSCLE_COLORS[n % MUSCLE_COLORS.len()],
        });
    }
    let svg = plots::convergence_figure(&format!("{subject}: convergence"), &lines)?;
    s += &format!("<figure id=\"convergence\">{svg}<figcaption>Cost per outer iteration of the trust-region reflective solver, each start.</figcaption></figure>");
    // Parameter table and findings.
    let p_subject = parameters.text("subject_id")?;
    let muscle = parameters.text("muscle")?;
    let symbol = parameters.text("symbol")?;
    let nominal = parameters.f64("nominal")?;
    let lower = parameters.f64("lower")?;
    let upper = parameters.f64("upper")?;
    let fitted = parameters.f64("fitted")?;
    let is_free = parameters.bool("free")?;
    let at_bound = parameters.bool("at_bound")?;
    let se = parameters.f64("standard_error")?;
    let identifiable = parameters.bool("identifiable")?;
    let note = parameters.opt_text("note")?;
    let rows: Vec<usize> = (0..p_subject.len())
        .filter(|&i| p_subject[i] == subject)
        .collect();
    let poorly: Vec<usize> = rows
        .iter()
        .copied()
        .filter(|&i| is_free[i] && !identifiable[i])
        .collect();
    s += &format!(
        "<h3>Identifiability</h3><p>{} of {} free parameter rows (a muscle group's shared strength factor appears once per unit) are not pinned down by the calibration data (standard error above half the box, correlation above 0.95, or a direction the torque does not see; judged without the prior). Their fitted values are one of many that fit equally well; do not interpret them individually.</p><ul>",
        poorly.len(),
        rows.iter().filter(|&&i| is_free[i]).count()
    );
    for &i in &poorly {
        s += &format!(
            "<li><b>{} {}</b>: {}</li>",
            escape(&muscle[i]),
            escape(&symbol[i]),
            escape(note[i].as_deref().unwrap_or(""))
        );
    }
    s += "</ul><h3>Parameters</h3><table><tr><th>muscle</th><th>parameter</th><th>nominal</th><th>box</th><th>fitted</th><th>change</th><th>standard error</th><th>status</th></tr>";
    for &i in &rows {
        let status = if !is_free[i] {
            "fixed".to_string()
        } else if at_bound[i] {
            "at bound".to_string()
        } else if identifiable[i] {
            "identified".to_string()
        } else {
            "poorly identified".to_string()
        };
        let change = if nominal[i] != 0.0 {
            format!("{:+.1} %", 100.0 * (fitted[i] / nominal[i] - 1.0))
        } else {
            "–".into()
        };
        s += &format!(
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{change}</td><td>{}</td><td title=\"{}\">{status}</td></tr>",
            status.replace(' ', "-"),
            escape(&muscle[i]),
            escape(&symbol[i]),
            number(nominal[i]),
            number(lower[i]),
            number(upper[i]),
            number(fitted[i]),
            number(se[i]),
            escape(note[i].as_deref().unwrap_or("")),
        );
    }
    s += "</table>";
    Ok(s)
}
