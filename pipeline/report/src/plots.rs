//! SVG figures drawn with plotters: the validation figure in the manner of paper 000 Fig. 4,
//! the convergence trace, and the cohort NRMSE distribution.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::CoordTranslate;
use plotters::prelude::*;

/// At most this many points per drawn line: each bin keeps its minimum and maximum, so peaks
/// survive and a 10 s trial at 1 kHz does not become a 400 kB path.
const MAX_POINTS: usize = 1200;

/// Min–max decimation of (x, y) pairs, skipping non-finite values.
pub fn decimate(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let points = emgpipe_io::columns::finite_pairs(x, y);
    if points.len() <= MAX_POINTS {
        return points;
    }
    let bins = MAX_POINTS / 2;
    let per_bin = points.len().div_ceil(bins);
    let mut out = Vec::with_capacity(MAX_POINTS);
    for chunk in points.chunks(per_bin) {
        let (mut lo, mut hi) = (chunk[0], chunk[0]);
        for &p in chunk {
            if p.1 < lo.1 {
                lo = p;
            }
            if p.1 > hi.1 {
                hi = p;
            }
        }
        if lo.0 <= hi.0 {
            out.extend([lo, hi]);
        } else {
            out.extend([hi, lo]);
        }
    }
    out.dedup();
    out
}

fn range_of<'a>(series: impl IntoIterator<Item = &'a [(f64, f64)]>) -> (f64, f64) {
    let (lo, hi) = series
        .into_iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

type PlotResult = Result<String, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws each line with its legend entry.
fn draw_lines<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    lines: &[Line],
    width: u32,
) -> Result<(), String> {
    for line in lines {
        let color = line.color;
        chart
            .draw_series(LineSeries::new(
                line.points.iter().copied(),
                color.stroke_width(width),
            ))
            .map_err(err)?
            .label(line.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
    }
    Ok(())
}

fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(position)
        .draw()
        .map_err(err)
}

/// One line of a figure.
pub struct Line<'a> {
    /// The legend entry.
    pub label: &'a str,
    /// The points, in data coordinates.
    pub points: Vec<(f64, f64)>,
    /// The stroke colour.
    pub color: RGBColor,
}

/// Paper 000 Fig. 4: torque (measured τ_g + τ_e and model) with the knee angle on a second
/// axis above, the EMG envelopes of the contributing muscles below.
pub fn validation_figure(
    title: &str,
    time_span: (f64, f64),
    torques: &[Line],
    knee_angle_deg: &Line,
    emg: &[Line],
) -> PlotResult {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (top, bottom) = root.split_vertically(340);
        let (t_lo, t_hi) = range_of(torques.iter().map(|l| l.points.as_slice()));
        let (a_lo, a_hi) = range_of([knee_angle_deg.points.as_slice()]);
        let mut chart = ChartBuilder::on(&top)
            .caption(title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(60)
            .right_y_label_area_size(60)
            .build_cartesian_2d(time_span.0..time_span.1, t_lo..t_hi)
            .map_err(err)?
            .set_secondary_coord(time_span.0..time_span.1, a_lo..a_hi);
        chart
            .configure_mesh()
            .y_desc("torque [N·m]")
            .x_desc("time [s]")
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(err)?;
        chart
            .configure_secondary_axes()
            .y_desc("knee angle [deg]")
            .draw()
            .map_err(err)?;
        draw_lines(&mut chart, torques, 2)?;
        let color = knee_angle_deg.color;
        chart
            .draw_secondary_series(LineSeries::new(
                knee_angle_deg.points.iter().copied(),
                color.stroke_width(1),
            ))
            .map_err(err)?
            .label(knee_angle_deg.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;

        let (_, e_hi) = range_of(emg.iter().map(|l| l.points.as_slice()));
        let mut lower = ChartBuilder::on(&bottom)
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(60)
            .right_y_label_area_size(60)
            .build_cartesian_2d(time_span.0..time_span.1, 0.0..e_hi.max(0.05))
            .map_err(err)?;
        lower
            .configure_mesh()
            .y_desc("EMG envelope u [-]")
            .x_desc("time [s]")
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(err)?;
        draw_lines(&mut lower, emg, 1)?;
        draw_legend(&mut lower, SeriesLabelPosition::UpperLeft)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Cost per iteration of each solver start, log scale.
pub fn convergence_figure(title: &str, starts: &[Line]) -> PlotResult {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let max_iteration = starts
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.0))
            .fold(1.0_f64, f64::max);
        let positive: Vec<f64> = starts
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1))
            .filter(|c| *c > 0.0 && c.is_finite())
            .collect();
        let lo = positive.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = positive.iter().copied().fold(0.0_f64, f64::max);
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo * 0.8, hi * 1.25)
        } else {
            (1e-3, 1.0)
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..max_iteration, (lo..hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("iteration")
            .y_desc("cost ½Σr² [N²·m²]")
            .draw()
            .map_err(err)?;
        for line in starts {
            let color = line.color;
            chart
                .draw_series(LineSeries::new(
                    line.points.iter().copied().filter(|p| p.1 > 0.0),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(line.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// NRMSE of every held-out trial, one column of points per task, with each task's mean and,
/// where the protocol is the paper's, the published 12.4 % mean of paper 000 §3.2 as references.
pub fn nrmse_distribution(tasks: &[(String, Vec<f64>)], published_mean: Option<f64>) -> PlotResult {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let hi = tasks
            .iter()
            .flat_map(|t| t.1.iter().copied())
            .filter(|v| v.is_finite())
            .fold(published_mean.unwrap_or(0.0), f64::max)
            * 100.0
            * 1.15;
        let n = tasks.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "NRMSE per held-out trial (Eq. 14, RMSE / range)",
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..(n - 0.5), 0.0..hi)
            .map_err(err)?;
        let names: Vec<String> = tasks.iter().map(|t| t.0.clone()).collect();
        chart
            .configure_mesh()
            .x_labels(tasks.len().max(1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    names.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("NRMSE [%]")
            .draw()
            .map_err(err)?;
        let palette = [BLUE, RED, GREEN, MAGENTA, CYAN];
        for (i, (task, values)) in tasks.iter().enumerate() {
            let color = palette[i % palette.len()];
            let count = values.len().max(1) as f64;
            chart
                .draw_series(values.iter().enumerate().map(|(k, v)| {
                    // Spread points sideways so equal values stay visible.
                    let x = i as f64 + 0.3 * ((k as f64 + 0.5) / count - 0.5);
                    Circle::new((x, v * 100.0), 4, color.filled())
                }))
                .map_err(err)?
                .label(format!("{task} (n = {})", values.len()))
                .legend(move |(x, y)| Circle::new((x + 9, y), 4, color.filled()));
            let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
            if !finite.is_empty() {
                let mean = finite.iter().sum::<f64>() / finite.len() as f64 * 100.0;
                chart
                    .draw_series(LineSeries::new(
                        [(i as f64 - 0.3, mean), (i as f64 + 0.3, mean)],
                        BLACK.stroke_width(2),
                    ))
                    .map_err(err)?;
            }
        }
        if let Some(published_mean) = published_mean {
            chart
                .draw_series(LineSeries::new(
                    [
                        (-0.5, published_mean * 100.0),
                        (n - 0.5, published_mean * 100.0),
                    ],
                    ShapeStyle::from(&RGBColor(120, 120, 120)).stroke_width(1),
                ))
                .map_err(err)?
                .label("paper 000 mean 12.4 %")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(120, 120, 120))
                });
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperMiddle)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// One panel of a [`stacked_figure`].
pub struct Panel<'a> {
    /// The y-axis label, with its unit.
    pub y_desc: &'a str,
    /// The lines drawn in the panel.
    pub lines: Vec<Line<'a>>,
}

/// Panels stacked over a shared time axis (the replay figures, in the manner of paper 000
/// Fig. 10/15/16 and paper 001 Fig. 19).
pub fn stacked_figure(title: &str, time_span: (f64, f64), panels: &[Panel]) -> PlotResult {
    xy_figure(title, "time [s]", time_span, panels)
}

/// Panels stacked over a shared x axis named `x_desc` (Bode plots use x = log10 ω).
pub fn xy_figure(title: &str, x_desc: &str, x_span: (f64, f64), panels: &[Panel]) -> PlotResult {
    let time_span = x_span;
    let mut svg = String::new();
    {
        let height = 60 + 220 * panels.len() as u32;
        let root = SVGBackend::with_string(&mut svg, (900, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 18)).map_err(err)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, panel) in areas.iter().zip(panels) {
            let (lo, hi) = range_of(panel.lines.iter().map(|l| l.points.as_slice()));
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(60)
                .build_cartesian_2d(time_span.0..time_span.1, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .y_desc(panel.y_desc)
                .x_desc(x_desc)
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(err)?;
            draw_lines(&mut chart, &panel.lines, 2)?;
            draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// One cell of a [`design_map_figure`]: (α, β, A, feasible).
pub type MapCell = (f64, f64, f64, bool);

/// The α–β map of paper 001 Fig. 15: each grid cell shaded by A(ω_f) where every constraint
/// holds, grey where one fails; the optimum (red cross) and the published design (black
/// circle) marked.
pub fn design_map_figure(
    title: &str,
    cells: &[MapCell],
    optimum: Option<(f64, f64)>,
    published: Option<(f64, f64)>,
) -> PlotResult {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (700, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut alphas: Vec<f64> = cells.iter().map(|c| c.0).collect();
        let mut betas: Vec<f64> = cells.iter().map(|c| c.1).collect();
        alphas.sort_by(f64::total_cmp);
        alphas.dedup();
        betas.sort_by(f64::total_cmp);
        betas.dedup();
        let step = |v: &[f64]| if v.len() > 1 { v[1] - v[0] } else { 1.0 };
        let (da, db) = (step(&alphas), step(&betas));
        let (a0, a1) = (alphas[0] - da / 2.0, alphas[alphas.len() - 1] + da / 2.0);
        let (b0, b1) = (betas[0] - db / 2.0, betas[betas.len() - 1] + db / 2.0);
        let a_max = cells
            .iter()
            .filter(|c| c.3)
            .map(|c| c.2)
            .fold(f64::MIN_POSITIVE, f64::max);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(a0..a1, b0..b1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("α")
            .y_desc("β [s]")
            .disable_mesh()
            .draw()
            .map_err(err)?;
        chart
            .draw_series(cells.iter().map(|&(a, b, value, feasible)| {
                let color = if feasible {
                    let w = (value / a_max).clamp(0.0, 1.0);
                    RGBColor((230.0 - 200.0 * w) as u8, (240.0 - 140.0 * w) as u8, 255)
                } else {
                    RGBColor(225, 225, 225)
                };
                Rectangle::new(
                    [(a - da / 2.0, b - db / 2.0), (a + da / 2.0, b + db / 2.0)],
                    color.filled(),
                )
            }))
            .map_err(err)?;
        if let Some((a, b)) = optimum {
            chart
                .draw_series(std::iter::once(Cross::new((a, b), 8, RED.stroke_width(3))))
                .map_err(err)?
                .label("optimum (this analysis)")
                .legend(|(x, y)| Cross::new((x + 9, y), 5, RED.stroke_width(2)));
        }
        if let Some((a, b)) = published {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (a, b),
                    7,
                    BLACK.stroke_width(2),
                )))
                .map_err(err)?
                .label("published design")
                .legend(|(x, y)| Circle::new((x + 9, y), 5, BLACK.stroke_width(2)));
        }
        if optimum.is_some() || published.is_some() {
            draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_bounds_the_size() {
        let x: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let mut y: Vec<f64> = x.iter().map(|v| (v * 0.01).sin()).collect();
        y[5000] = 7.0;
        y[7000] = f64::NAN;
        let d = decimate(&x, &y);
        assert!(d.len() <= MAX_POINTS);
        assert!(d.iter().any(|p| p.1 == 7.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
    }

    #[test]
    fn figures_are_svg_with_their_labels() {
        let points: Vec<(f64, f64)> = (0..50)
            .map(|i| (i as f64 * 0.1, (i as f64).sin()))
            .collect();
        let line = |label| Line {
            label,
            points: points.clone(),
            color: BLUE,
        };
        let svg = validation_figure(
            "T03",
            (0.0, 5.0),
            &[line("measured τ"), line("model τ")],
            &line("knee angle"),
            &[line("biceps femoris")],
        )
        .unwrap();
        assert!(svg.starts_with("<svg"));
        for label in [
            "measured τ",
            "model τ",
            "knee angle",
            "biceps femoris",
            "T03",
        ] {
            assert!(svg.contains(label), "{label} missing");
        }
        assert!(svg.matches("<polyline").count() >= 4);
        let tasks = [("flexion".to_string(), vec![0.1, 0.2])];
        let svg = nrmse_distribution(&tasks, Some(0.124)).unwrap();
        assert!(svg.contains("flexion (n = 2)") && svg.contains("<circle"));
        assert!(svg.contains("paper 000 mean 12.4 %"));
        // Another protocol: no published reference.
        let svg = nrmse_distribution(&tasks, None).unwrap();
        assert!(svg.contains("flexion (n = 2)") && !svg.contains("paper 000 mean"));
    }
}
