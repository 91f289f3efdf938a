//! The replay page: controller studies in the manner of paper 000 Fig. 15/16 (tele-impedance
//! sit-to-stand) and paper 001 Fig. 19 (OFAC on the VSwing models), with the summary tables.

use std::collections::BTreeMap;
use std::path::Path;

use emgpipe_io::{OutputLayout, Stage};
use plotters::style::RGBColor;

use crate::html::escape;
use crate::plots::{decimate, stacked_figure, Line, Panel};
use emgpipe_io::columns::TableColumns;

use crate::{number, percent};

use crate::palette::{BLACK, BLUE, GREEN, GREY, ORANGE, RED};

struct Series {
    table: TableColumns,
}

impl Series {
    fn read(layout: &OutputLayout, run_id: &str) -> Option<Self> {
        let path = layout.replay_series_path(run_id);
        TableColumns::read(&path).ok().map(|table| Self { table })
    }
    fn line<'a>(&self, label: &'a str, column: &str, scale: f64, color: RGBColor) -> Line<'a> {
        let t = self.table.f64("time_s").unwrap_or_default();
        let y: Vec<f64> = self
            .table
            .f64(column)
            .unwrap_or_default()
            .iter()
            .map(|v| v * scale)
            .collect();
        Line {
            label,
            points: decimate(&t, &y),
            color,
        }
    }
    /// The equilibrium θ_ref (labelled `reference`) and the knee angle, in degrees.
    fn angle_panel(&self, reference: &'static str) -> Panel<'static> {
        let degrees = 180.0 / std::f64::consts::PI;
        Panel {
            y_desc: "angle [deg]",
            lines: vec![
                self.line(reference, "position_reference_rad", degrees, BLUE),
                self.line("knee q", "knee_angle_rad", degrees, BLACK),
            ],
        }
    }
    fn span(&self) -> (f64, f64) {
        let t = self.table.f64("time_s").unwrap_or_default();
        (
            t.first().copied().unwrap_or(0.0),
            t.last().copied().unwrap_or(1.0).max(1e-3),
        )
    }
}

/// Writes `<out>/replay.html` when `<root>/replay/replay_summary.parquet` exists; returns the
/// number of figures drawn, or None when there is no replay.
pub fn write_replay_page(layout: &OutputLayout, out: &Path) -> Result<Option<usize>, String> {
    let summary_path = layout.table_path(Stage::Replay, "replay_summary");
    if !summary_path.exists() {
        return Ok(None);
    }
    let s = TableColumns::read(&summary_path)?;
    let run_id = s.text("run_id")?;
    let study = s.text("study")?;
    let input = s.text("input")?;
    let plant = s.text("plant")?;
    let controller = s.text("controller")?;
    let kmax = s.f64("max_stiffness_nm_per_rad")?;
    let alpha = s.f64("alpha")?;
    let beta = s.f64("beta_s")?;
    let share = s.f64("exo_impulse_share")?;
    let peak_ratio = s.f64("exo_to_human_peak_ratio")?;
    let peak_h = s.f64("peak_human_torque_nm")?;
    let rms_h = s.f64("rms_human_torque_nm")?;
    let peak_e = s.f64("peak_exo_torque_nm")?;
    let rate = s.f64("rms_exo_torque_rate_nm_per_s")?;
    let reduction = s.f64("human_rms_reduction")?;
    let reversal = s.f64("human_reversal_share")?;
    let find = |st: &str, c: &str, pred: &dyn Fn(usize) -> bool| {
        (0..run_id.len()).find(|&i| study[i] == st && controller[i] == c && pred(i))
    };
    let mut figures = 0;
    let analysis_link = if layout
        .table_path(Stage::Analyze, "analysis_design")
        .exists()
    {
        " · <a href=\"analysis.html\">controller analysis</a>"
    } else {
        ""
    };
    let mut body = format!(
        "<p><a href=\"index.html\">← cohort</a>{analysis_link}</p><h1>Replayed controller studies</h1><p>Every run is integrated by RK4 at the 1 kHz controller rate (<code>emgpipe replay</code>; tables in <code>replay/</code>). Torques are flexion positive.</p>",
    );

    // Sit-to-stand, Fig. 15 manner: the default K_max (60) if it ran, else the first.
    let sts = find("sit_to_stand", "tele_impedance", &|i| kmax[i] == 60.0)
        .or_else(|| find("sit_to_stand", "tele_impedance", &|_| true));
    if let Some(i) = sts {
        // The baselines of the same parameter set: run ids end in the same parameter tag.
        let tag = &run_id[i][run_id[i].rfind("__").unwrap_or(0)..];
        let baseline = |controller_prefix: &str| {
            (0..run_id.len()).find(|&j| {
                study[j] == "sit_to_stand"
                    && controller[j].starts_with(controller_prefix)
                    && run_id[j].ends_with(tag)
            })
        };
        if let (Some(ti), Some(off)) = (Series::read(layout, &run_id[i]), baseline("off")) {
            let off_series = Series::read(layout, &run_id[off]);
            let amp = baseline("torque_amplification");
            let amp_series = amp.and_then(|j| Series::read(layout, &run_id[j]));
            let mut torque = vec![
                ti.line(
                    "exoskeleton τ_s (tele-impedance)",
                    "exo_torque_nm",
                    1.0,
                    RED,
                ),
                ti.line("human τ_h, assisted", "human_torque_nm", 1.0, BLACK),
            ];
            if let Some(o) = &off_series {
                torque.push(o.line("human τ_h, motor off", "human_torque_nm", 1.0, GREY));
            }
            let mut compare = vec![ti.line("tele-impedance", "exo_torque_nm", 1.0, RED)];
            if let Some(a) = &amp_series {
                compare.push(a.line("torque amplification", "exo_torque_nm", 1.0, ORANGE));
            }
            let panels = [
                Panel {
                    y_desc: "K_ref [N·m/rad]",
                    lines: vec![ti.line(
                        "K_ref (Eq. 11)",
                        "stiffness_reference_nm_per_rad",
                        1.0,
                        GREEN,
                    )],
                },
                Panel {
                    y_desc: "torque [N·m]",
                    lines: torque,
                },
                ti.angle_panel("θ_ref (Eq. 16)"),
                Panel {
                    y_desc: "exoskeleton torque [N·m]",
                    lines: compare,
                },
            ];
            body += &format!(
                "<h2>Sit-to-stand with tele-impedance (paper 000 §6.2, Fig. 15)</h2><figure>{}<figcaption>K_max {:.0} N·m/rad: stiffness reference, torques (the human's with the motor off in grey), equilibrium and knee angle, and the exoskeleton torque of tele-impedance against torque amplification (RMS dτ/dt {:.0} against {} N·m/s). The exoskeleton carries {} of the torque impulse; its peak is {} of the human's (paper 000 §8: about 30 %).</figcaption></figure>",
                stacked_figure("synthetic sit-to-stand, Eq. 18 plant", ti.span(), &panels)?,
                kmax[i],
                rate[i],
                amp.map_or("—".into(), |j| format!("{:.0}", rate[j])),
                percent(share[i]),
                percent(peak_ratio[i]),
            );
            figures += 1;
        }
    }

    // VSwing, Fig. 19 manner.
    let mut vswing_panels = Vec::new();
    let mut span = (0.0, 1.0);
    let mut loaded = Vec::new();
    for model in ["vswing_linear", "vswing_nonlinear"] {
        if let Some(i) = find("vswing", "ofac", &|j| plant[j] == model) {
            if let Some(series) = Series::read(layout, &run_id[i]) {
                span = series.span();
                loaded.push((model, series, i));
            }
        }
    }
    for (model, series, _) in &loaded {
        vswing_panels.push(Panel {
            y_desc: if *model == "vswing_linear" {
                "linear: knee τ [N·m]"
            } else {
                "nonlinear: knee τ [N·m]"
            },
            lines: vec![
                series.line(
                    "unassisted (actuator detached)",
                    "unassisted_human_torque_nm",
                    1.0,
                    GREY,
                ),
                series.line("with OFAC", "human_torque_nm", 1.0, RED),
                series.line("actuator torque", "exo_torque_nm", 1.0, BLUE),
            ],
        });
    }
    if let Some((_, series, _)) = loaded.first() {
        vswing_panels.push(Panel {
            y_desc: "knee angle [deg]",
            lines: vec![series.line("θ_h", "knee_angle_rad", 180.0 / std::f64::consts::PI, BLACK)],
        });
        let captions: Vec<String> = loaded
            .iter()
            .map(|(m, _, i)| {
                let unassisted = find("vswing", "unassisted", &|j| plant[j] == *m)
                    .map_or(f64::NAN, |j| peak_h[j]);
                format!(
                    "{m}: RMS knee torque {} lower, peak {:.2} → {:.2} N·m, {} of the human's impulse spent resisting over-assistance (α {}, β {} s)",
                    percent(reduction[*i]),
                    unassisted,
                    peak_h[*i],
                    percent(reversal[*i]),
                    alpha[*i],
                    beta[*i]
                )
            })
            .collect();
        body += &format!(
            "<h2>OFAC on the VSwing motion (paper 001 §7.1, Fig. 19)</h2><figure>{}<figcaption>Required knee torque by inverse dynamics on the 20°/5 rad/s harmonic, without the actuator and with its motor placed by OFAC (Eq. 1, velocity from the high-gain observer Eq. 47). {}. The nonlinear model's actuator lever grows with flexion (−0.05 m/rad at standing, about −0.14 m/rad at 40°), so the linearization understates the assistance away from standing.</figcaption></figure>",
            stacked_figure("VSwing: unassisted and OFAC-assisted", span, &vswing_panels)?,
            captions.join("; ")
        );
        figures += 1;
    }

    // Recorded: the first trial with tele-impedance.
    if let Some(i) = find("recorded", "tele_impedance", &|_| true) {
        if let Some(series) = Series::read(layout, &run_id[i]) {
            let panels = [
                Panel {
                    y_desc: "torque [N·m]",
                    lines: vec![
                        series.line(
                            "τ̂_h, calibrated model (Eq. 9)",
                            "human_torque_estimate_nm",
                            1.0,
                            GREY,
                        ),
                        series.line("exoskeleton τ_s", "exo_torque_nm", 1.0, RED),
                    ],
                },
                Panel {
                    y_desc: "K_ref [N·m/rad]",
                    lines: vec![series.line(
                        "K_ref from the STI",
                        "stiffness_reference_nm_per_rad",
                        1.0,
                        GREEN,
                    )],
                },
                series.angle_panel("θ_ref"),
            ];
            body += &format!(
                "<h2>A recorded trial: {}</h2><figure>{}<figcaption>The calibrated model's τ̂_h and STI on this held-out trial drive tele-impedance on the Eq. 18 plant while the human follows the recorded knee angle (<code>recorded.applied</code>). A what-if: the recording was made against its own load, and the EMG cannot respond to the assistance.</figcaption></figure>",
                escape(&input[i]),
                stacked_figure(&format!("recorded {}", input[i]), series.span(), &panels)?
            );
            figures += 1;
        }
    }

    // Tables: synthetic runs one by one, recorded runs averaged per controller.
    body += "<h2>Runs</h2><table><tr><th>study</th><th>plant</th><th>controller</th><th>K_max</th><th>α</th><th>β</th><th>exo share of impulse</th><th>exo/human peak</th><th>human RMS τ reduction</th><th>peak τ_h</th><th>RMS τ_h</th><th>peak τ_exo</th><th>RMS dτ_exo/dt</th></tr>";
    let mut recorded: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for i in 0..run_id.len() {
        if study[i] == "recorded" {
            recorded.entry(controller[i].as_str()).or_default().push(i);
            continue;
        }
        body += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&study[i]), escape(&plant[i]), escape(&controller[i]),
            number(kmax[i]), number(alpha[i]), number(beta[i]),
            percent(share[i]), percent(peak_ratio[i]), percent(reduction[i]),
            number(peak_h[i]), number(rms_h[i]), number(peak_e[i]), number(rate[i])
        );
    }
    body += "</table>";
    if !recorded.is_empty() {
        body += "<h3>Recorded trials (mean over trials)</h3><table><tr><th>controller</th><th>trials</th><th>exo share of impulse</th><th>exo/human peak</th><th>human RMS τ reduction</th><th>RMS dτ_exo/dt</th></tr>";
        for (c, rows) in &recorded {
            let mean = |v: &[f64]| {
                let f: Vec<f64> = rows
                    .iter()
                    .map(|&i| v[i])
                    .filter(|x| x.is_finite())
                    .collect();
                f.iter().sum::<f64>() / f.len().max(1) as f64
            };
            body += &format!(
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                escape(c),
                rows.len(),
                percent(mean(&share)),
                percent(mean(&peak_ratio)),
                percent(mean(&reduction)),
                number(mean(&rate))
            );
        }
        body += "</table>";
    }
    crate::write_page(&out.join("replay.html"), "emgpipe — replay", &body)?;
    Ok(Some(figures))
}
