//! The analysis page: paper 000 Fig. 11 (Bode of X_h/X_eq over K_c) and Fig. 12 (the dominant
//! pair's ω_n and ζ), the quadratic-stability results of §6.3, paper 001 Fig. 17 (μ curves) and
//! Fig. 15 (the α–β map), each design beside the published one. Read from `analyze/`.

use std::path::Path;

use emgpipe_io::{OutputLayout, Stage};
use plotters::style::RGBColor;

use crate::html::escape;
use crate::plots::{design_map_figure, xy_figure, Line, MapCell, Panel};
use emgpipe_io::columns::TableColumns;

use crate::number;

use crate::palette::{BLACK, GREY, TAB10};

/// `tab10`'s first seven, then black.
const PALETTE: [RGBColor; 8] = {
    let t = TAB10;
    [t[0], t[1], t[2], t[3], t[4], t[5], t[6], BLACK]
};

/// K_c values drawn on the Bode figure (those of the table that are in this list).
const BODE_STIFFNESSES: [f64; 7] = [1.0, 5.0, 10.0, 20.0, 35.0, 100.0, 200.0];

/// The readings and case whose μ curves and map are drawn: the one that reproduces paper 001
/// Simulation I (docs/analysis.md), and the real-parameter reading beside it.
const DRAWN: [(&str, &str); 2] = [
    ("simulation_1", "complex_repeated"),
    ("simulation_1", "real_repeated"),
];

fn figure(svg: String, caption: &str) -> String {
    format!(
        "<figure>{svg}<figcaption>{}</figcaption></figure>",
        escape(caption)
    )
}

/// Writes `<out>/analysis.html` when `<root>/analyze/` holds the analysis; returns the number
/// of figures drawn, or None when there is no analysis.
pub fn write_analysis_page(layout: &OutputLayout, out: &Path) -> Result<Option<usize>, String> {
    if !layout
        .table_path(Stage::Analyze, "analysis_design")
        .exists()
    {
        return Ok(None);
    }
    let mut figures = 0;
    let mut body = String::from(
        "<p><a href=\"index.html\">← cohort</a> · <a href=\"replay.html\">replay</a></p><h1>Controller analysis</h1><p>Frequency responses, poles and quadratic stability of the tele-impedance loop (paper 000 §6.2–6.3), and the robust OFAC design (paper 001 §3–7), from <code>analyze/</code> (<code>emgpipe analyze</code>; the readings of the papers are explained in docs/analysis.md).</p>",
    );

    // §6.3 first: it is the headline.
    let s = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_stability"))?;
    let (gravity, damping, side) = (
        s.text("gravity")?,
        s.text("damping_sign")?,
        s.text("gain_side")?,
    );
    let (k_min, k_max) = (
        s.f64("min_stiffness_nm_per_rad")?,
        s.f64("max_stiffness_nm_per_rad")?,
    );
    let feasible = s.bool("feasible")?;
    let certificate = s.bool("infeasibility_certificate")?;
    let vertex = s.f64("max_vertex_real_part")?;
    let largest = s.f64("largest_stable_max_nm_per_rad")?;
    let switching = s.f64("switching_spectral_radius")?;
    let (t1, t2) = (
        s.f64("switching_dwell_min_s")?,
        s.f64("switching_dwell_max_s")?,
    );
    body += "<h2>Quadratic stability of a time-varying K_c (paper 000 Eq. 24–36)</h2><p>Paper 000 claims a common Lyapunov matrix for K_c ∈ [1, 1000] N·m/rad. Each row is one reading of its printed gravity and damping signs; a switching radius above 1 is a periodic switch of K_c that makes the state grow, which no quadratically stable system allows.</p><table><tr><th>gravity</th><th>damping</th><th>gain</th><th>range [N·m/rad]</th><th>quadratically stable</th><th>SDP certificate of infeasibility</th><th>largest vertex Re λ [1/s]</th><th>switching radius (dwell at K_min / K_max)</th><th>largest stable K_max from K_min</th></tr>";
    for i in 0..gravity.len() {
        body += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td><td>{} ({} s / {} s)</td><td>{}</td></tr>",
            escape(&gravity[i]),
            escape(&damping[i]),
            escape(&side[i]),
            number(k_min[i]),
            number(k_max[i]),
            if feasible[i] { "yes" } else { "no" },
            if certificate[i] { "yes" } else { "no" },
            number(vertex[i]),
            number(switching[i]),
            number(t1[i]),
            number(t2[i]),
            number(largest[i]),
        );
    }
    body += "</table>";

    // Fig. 11.
    let r = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_frequency_response"))?;
    let (study, transfer) = (r.text("study")?, r.text("transfer")?);
    let k_c = r.f64("active_stiffness_nm_per_rad")?;
    let (omega, magnitude, phase) = (
        r.f64("omega_rad_per_s")?,
        r.f64("magnitude_db")?,
        r.f64("phase_deg")?,
    );
    let curve = |pick: &dyn Fn(usize) -> bool, values: &[f64]| -> Vec<(f64, f64)> {
        (0..study.len())
            .filter(|&i| pick(i))
            .map(|i| (omega[i].log10(), values[i]))
            .collect()
    };
    let span = |lines: &[Line]| {
        let xs = lines.iter().flat_map(|l| l.points.iter().map(|p| p.0));
        let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (0.0, 1.0)
        }
    };
    let labels: Vec<String> = BODE_STIFFNESSES
        .iter()
        .map(|k| format!("K_c = {k} N·m/rad"))
        .collect();
    let bode = |values: &[f64]| -> Vec<Line> {
        BODE_STIFFNESSES
            .iter()
            .enumerate()
            .map(|(n, &k)| Line {
                label: labels[n].as_str(),
                points: curve(
                    &|i| {
                        study[i] == "tele_impedance"
                            && transfer[i] == "x_h_over_x_eq"
                            && k_c[i] == k
                    },
                    values,
                ),
                color: PALETTE[n % PALETTE.len()],
            })
            .filter(|l| !l.points.is_empty())
            .collect()
    };
    let (mag_lines, phase_lines) = (bode(&magnitude), bode(&phase));
    if !mag_lines.is_empty() {
        let x = span(&mag_lines);
        let svg = xy_figure(
            "X_h/X_eq (paper 000 Eq. 23, the paper's X_h/X_e) over K_c",
            "log10 ω [rad/s]",
            x,
            &[
                Panel {
                    y_desc: "magnitude [dB]",
                    lines: mag_lines,
                },
                Panel {
                    y_desc: "phase [deg]",
                    lines: phase_lines,
                },
            ],
        )?;
        body += "<h2>Frequency response (paper 000 Fig. 11)</h2>";
        body += &figure(svg, "Bode plot of the knee's response to the equilibrium set by the EMG, for several active stiffnesses (K_s = 200 N·m/rad, link-side gain unless configured otherwise).");
        figures += 1;
    }
    let p = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_peaks"))?;
    let (pk, pw, pdb) = (
        p.f64("active_stiffness_nm_per_rad")?,
        p.f64("peak_omega_rad_per_s")?,
        p.f64("peak_db")?,
    );
    body +=
        "<table><tr><th>K_c [N·m/rad]</th><th>resonant peak [dB]</th><th>at ω [rad/s]</th></tr>";
    for i in 0..pk.len() {
        body += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td></tr>",
            number(pk[i]),
            number(pdb[i]),
            number(pw[i])
        );
    }
    body += "</table>";

    // Fig. 12.
    let poles = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_poles"))?;
    let (pole_kc, pole_ks, dominant, wn, zeta) = (
        poles.f64("active_stiffness_nm_per_rad")?,
        poles.f64("series_stiffness_nm_per_rad")?,
        poles.bool("dominant")?,
        poles.f64("natural_frequency_rad_per_s")?,
        poles.f64("damping_ratio")?,
    );
    let mut series_stiffnesses: Vec<f64> = pole_ks.clone();
    series_stiffnesses.sort_by(f64::total_cmp);
    series_stiffnesses.dedup();
    let ks_labels: Vec<String> = series_stiffnesses
        .iter()
        .map(|k| format!("K_s = {k} N·m/rad"))
        .collect();
    let pair_lines = |values: &[f64]| -> Vec<Line> {
        series_stiffnesses
            .iter()
            .enumerate()
            .map(|(n, &ks)| {
                let mut points: Vec<(f64, f64)> = (0..pole_kc.len())
                    .filter(|&i| pole_ks[i] == ks && dominant[i])
                    .map(|i| (pole_kc[i].log10(), values[i]))
                    .collect();
                points.dedup();
                Line {
                    label: ks_labels[n].as_str(),
                    points,
                    color: PALETTE[n % PALETTE.len()],
                }
            })
            .collect()
    };
    let (wn_lines, zeta_lines) = (pair_lines(&wn), pair_lines(&zeta));
    if wn_lines.iter().any(|l| !l.points.is_empty()) {
        let x = span(&wn_lines);
        let svg = xy_figure(
            "The dominant pole pair against K_c and K_s",
            "log10 K_c [N·m/rad]",
            x,
            &[
                Panel {
                    y_desc: "ω_n [rad/s]",
                    lines: wn_lines,
                },
                Panel {
                    y_desc: "ζ",
                    lines: zeta_lines,
                },
            ],
        )?;
        body += "<h2>Dominant poles (paper 000 Fig. 12)</h2>";
        body += &figure(svg, "Natural frequency and damping ratio of the two poles nearest the imaginary axis (ω_n² = p₁p₂, 2ζω_n = −(p₁ + p₂)).");
        figures += 1;
    }

    // Paper 001: designs, μ curves, maps.
    let d = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_design"))?;
    let (d_case, d_reading, found) = (d.text("case")?, d.text("reading")?, d.bool("found")?);
    let (alpha, beta, a) = (d.f64("alpha")?, d.f64("beta_s")?, d.f64("mean_assistance")?);
    let (rs, rp) = (
        d.f64("mu_robust_stability")?,
        d.f64("mu_robust_performance")?,
    );
    let (pa, pb, pm, pat) = (
        d.f64("published_alpha")?,
        d.f64("published_beta_s")?,
        d.f64("published_mean_assistance")?,
        d.f64("mean_assistance_at_published")?,
    );
    body += "<h2>Robust OFAC design (paper 001 Eq. 14)</h2><p>The optimum of each case under each reading of the uncertainty Δ (real or complex δ; one Δ_h shared by the unassisted and assisted copies, or two), beside the published design and A(ω_f) of the published α, β under the same case.</p><table><tr><th>case</th><th>reading</th><th>α</th><th>β [s]</th><th>A(ω_f)</th><th>max μ RS</th><th>max μ RP</th><th>published α</th><th>published β [s]</th><th>published A</th><th>A at the published α, β</th></tr>";
    for i in 0..d_case.len() {
        let cell = |v: f64| {
            if found[i] {
                number(v)
            } else {
                "none feasible".into()
            }
        };
        body += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&d_case[i]),
            escape(&d_reading[i]),
            cell(alpha[i]),
            cell(beta[i]),
            cell(a[i]),
            cell(rs[i]),
            cell(rp[i]),
            number(pa[i]),
            number(pb[i]),
            number(pm[i]),
            number(pat[i]),
        );
    }
    body += "</table>";

    let mu = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_mu"))?;
    let (m_case, m_reading) = (mu.text("case")?, mu.text("reading")?);
    let (m_omega, m_rs, m_rp) = (
        mu.f64("omega_rad_per_s")?,
        mu.f64("mu_robust_stability")?,
        mu.f64("mu_robust_performance")?,
    );
    let map = TableColumns::read(&layout.table_path(Stage::Analyze, "analysis_design_map"))?;
    let (g_case, g_reading) = (map.text("case")?, map.text("reading")?);
    let (g_alpha, g_beta, g_a, g_feasible) = (
        map.f64("alpha")?,
        map.f64("beta_s")?,
        map.f64("mean_assistance")?,
        map.bool("feasible")?,
    );
    for (case_name, reading) in DRAWN {
        let pick = |i: usize| m_case[i] == case_name && m_reading[i] == reading;
        let line = |label: &'static str, values: &[f64], color| Line {
            label,
            points: (0..m_case.len())
                .filter(|&i| pick(i))
                .map(|i| (m_omega[i].log10(), values[i]))
                .collect(),
            color,
        };
        let lines = vec![
            line("μ robust stability (Eq. 9)", &m_rs, PALETTE[0]),
            line("μ robust performance (Eq. 13)", &m_rp, PALETTE[3]),
            Line {
                label: "1",
                points: vec![(-2.0, 1.0), (3.0, 1.0)],
                color: GREY,
            },
        ];
        if lines[0].points.is_empty() {
            continue;
        }
        let x = span(&lines[..1]);
        let svg = xy_figure(
            &format!("μ at the optimum: {case_name}, {reading} Δ"),
            "log10 ω [rad/s]",
            x,
            &[Panel {
                y_desc: "μ", lines
            }],
        )?;
        body += &format!("<h3>{} — {} Δ</h3>", escape(case_name), escape(reading));
        body += &figure(svg, "Structured singular values at the optimum (paper 001 Fig. 17); both must stay at or below 1.");
        figures += 1;
        let cells: Vec<MapCell> = (0..g_case.len())
            .filter(|&i| g_case[i] == case_name && g_reading[i] == reading)
            .map(|i| (g_alpha[i], g_beta[i], g_a[i], g_feasible[i]))
            .collect();
        let row = (0..d_case.len()).find(|&i| d_case[i] == case_name && d_reading[i] == reading);
        if !cells.is_empty() {
            let optimum = row.filter(|&i| found[i]).map(|i| (alpha[i], beta[i]));
            let published = row
                .filter(|&i| pa[i].is_finite() && pb[i].is_finite())
                .map(|i| (pa[i], pb[i]));
            let svg = design_map_figure(
                &format!("A(ω_f) over α, β: {case_name}, {reading} Δ"),
                &cells,
                optimum,
                published,
            )?;
            body += &figure(svg, "The design map (paper 001 Fig. 15): blue cells satisfy every hard constraint of Eq. 14, darker for a larger mean assistance ratio; grey cells fail one.");
            figures += 1;
        }
    }
    crate::write_page(
        &out.join("analysis.html"),
        "emgpipe — controller analysis",
        &body,
    )?;
    Ok(Some(figures))
}
