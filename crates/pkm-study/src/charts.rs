//! The report's figures, drawn with plotters as PNG and SVG (each written atomically): a
//! metric against an axis (one line per controller, with the spread of the draws as a band),
//! a heat map over two axes, box plots of distributions, and a histogram.
//!
//! Each controller has the colour of its place in the study (`pkm_sim::plots::run_color`, as in
//! the simulator's figures and replays); legends are drawn beside the data, never over it.
//!
//! Text uses the simulator's font lookup and tick formatting (`pkm_sim::plots`); without a
//! font, the figures are drawn without text.

use std::path::Path;

use pkm_sim::plots::{
    draw_legend, font_available, legend_width, render_png_with, run_color, tick_formatter, KeyStyle, LegendEntry,
};
use plotters::coord::ranged1d::{IntoSegmentedCoord, SegmentValue};
use plotters::coord::Shift;
use plotters::prelude::*;

use pkm_sim::error::DrawError;

/// One line of a [`Chart::Lines`]: points `(x, mean, low, high)`.
#[derive(Clone, Debug)]
pub struct Line {
    /// Legend.
    pub name: String,
    /// `(x, y, low, high)`; a band is drawn where low < high.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// A figure.
#[derive(Clone, Debug)]
pub enum Chart {
    /// A metric against an axis.
    Lines {
        /// X label.
        x_label: String,
        /// Y label.
        y_label: String,
        /// Logarithmic x axis.
        log_x: bool,
        /// The lines.
        lines: Vec<Line>,
    },
    /// A metric over two axes.
    Heat {
        /// X label.
        x_label: String,
        /// Y label.
        y_label: String,
        /// X tick labels (columns).
        x_ticks: Vec<String>,
        /// Y tick labels (rows).
        y_ticks: Vec<String>,
        /// `values[row][column]`; `None` where nothing was measured.
        values: Vec<Vec<Option<f64>>>,
    },
    /// Box plots (median, quartiles, whiskers at the extremes).
    Boxes {
        /// Y label.
        y_label: String,
        /// `(name, values)`.
        groups: Vec<(String, Vec<f64>)>,
    },
    /// A histogram.
    Histogram {
        /// X label.
        x_label: String,
        /// The values.
        values: Vec<f64>,
    },
}

fn finite_range(it: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in it.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo <= hi).then_some((lo, hi))
}

fn padded((lo, hi): (f64, f64)) -> (f64, f64) {
    let pad =
        ((hi - lo) * 0.08)
            .max(1e-12 * hi.abs().max(1.0))
            .max(if hi == lo { 0.5 * hi.abs().max(1e-9) } else { 0.0 });
    (lo - pad, hi + pad)
}

/// Quantile `q` (0..1) of sorted values, linearly interpolated.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos - pos.floor());
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[i]
    }
}

/// A colour of a perceptually ordered map (dark blue → green → yellow) for `t ∈ [0, 1]`.
fn colormap(t: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let pos = t * (ANCHORS.len() - 1) as f64;
    let i = (pos.floor() as usize).min(ANCHORS.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn short(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-3 {
        format!("{v:.2e}")
    } else {
        let d = (3 - v.abs().log10().floor() as i32).clamp(0, 6) as usize;
        format!("{v:.d$}")
    }
}

impl Chart {
    /// The legend of a [`Chart::Lines`]: one entry per line (the colour of its place), and the
    /// band's meaning when a line has one.
    pub fn lines_legend(lines: &[Line]) -> Vec<LegendEntry> {
        let mut out: Vec<LegendEntry> = lines
            .iter()
            .enumerate()
            .map(|(i, l)| LegendEntry {
                label: l.name.clone(),
                color: run_color(i),
                style: KeyStyle::Line,
            })
            .collect();
        if lines.iter().any(|l| l.points.iter().any(|p| p.2 < p.3)) {
            out.push(LegendEntry {
                label: "band: min to max of the draws".into(),
                color: RGBColor(120, 120, 120),
                style: KeyStyle::Band,
            });
        }
        out
    }

    /// The pixel size of the figure: 900 × 460, and the legend's column beside a line chart.
    pub fn size(&self, text: bool) -> (u32, u32) {
        match self {
            Chart::Lines { lines, .. } if text => (900 + legend_width(&Chart::lines_legend(lines)), 460),
            _ => (900, 460),
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>, title: &str, text: bool) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        let e = DrawError::plot::<DB::ErrorType>;
        root.fill(&WHITE).map_err(e)?;
        let root = if text {
            root.titled(title, ("sans-serif", if title.chars().count() > 70 { 15 } else { 19 }))
                .map_err(e)?
        } else {
            root
        };
        match self {
            Chart::Lines {
                x_label,
                y_label,
                log_x,
                lines,
            } => draw_lines(&root, text, x_label, y_label, log_x, lines)?,
            Chart::Heat {
                x_label,
                y_label,
                x_ticks,
                y_ticks,
                values,
            } => draw_heat(&root, text, x_label, y_label, x_ticks, y_ticks, values)?,
            Chart::Boxes { y_label, groups } => draw_boxes(&root, text, y_label, groups)?,
            Chart::Histogram { x_label, values } => draw_histogram(&root, text, x_label, values)?,
        }
        root.present().map_err(e)
    }
}

/// A metric against an axis: a line per controller, its band, the legend beside.
fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    text: bool,
    x_label: &str,
    y_label: &str,
    log_x: &bool,
    lines: &[Line],
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    let tx = |x: f64| if *log_x { x.log10() } else { x };
    let Some(xr) = finite_range(lines.iter().flat_map(|l| l.points.iter().map(|p| tx(p.0)))) else {
        return Ok(());
    };
    let Some(yr) = finite_range(lines.iter().flat_map(|l| l.points.iter().flat_map(|p| [p.1, p.2, p.3]))) else {
        return Ok(());
    };
    let (x0, x1) = padded(xr);
    let (y0, y1) = padded(yr);
    let legend = Chart::lines_legend(lines);
    let (w, _) = root.dim_in_pixel();
    let (body, side) = root.split_horizontally(w - if text { legend_width(&legend) } else { 0 });
    let mut cb = ChartBuilder::on(&body);
    cb.margin(10);
    if text {
        cb.x_label_area_size(40).y_label_area_size(80);
    }
    let mut chart = cb.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
    let yfmt = tick_formatter(y0, y1, 6);
    let xfmt_lin = tick_formatter(x0, x1, 8);
    let xfmt = |v: &f64| {
        if *log_x {
            // two significant digits: 0.25, 0.40, 1.0, 16
            let x = 10f64.powf(*v);
            let d = (1 - x.log10().floor() as i32).max(0) as usize;
            format!("{x:.d$}")
        } else {
            xfmt_lin(v)
        }
    };
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&xfmt)
            .y_label_formatter(&yfmt)
            .label_style(("sans-serif", 13));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    for (i, l) in lines.iter().enumerate() {
        let c = run_color(i);
        let pts: Vec<&(f64, f64, f64, f64)> = l.points.iter().filter(|p| p.1.is_finite()).collect();
        if pts.iter().any(|p| p.2 < p.3) {
            let mut poly: Vec<(f64, f64)> = pts.iter().map(|p| (tx(p.0), p.3)).collect();
            poly.extend(pts.iter().rev().map(|p| (tx(p.0), p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))
                .map_err(e)?;
        }
        chart
            .draw_series(LineSeries::new(pts.iter().map(|p| (tx(p.0), p.1)), c.stroke_width(2)))
            .map_err(e)?;
        chart
            .draw_series(pts.iter().map(|p| Circle::new((tx(p.0), p.1), 3, c.filled())))
            .map_err(e)?;
    }
    if text {
        draw_legend(&side, &legend, 4)?;
    }
    Ok(())
}

/// A metric over two axes, with its colour bar.
fn draw_heat<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    text: bool,
    x_label: &str,
    y_label: &str,
    x_ticks: &[String],
    y_ticks: &[String],
    values: &[Vec<Option<f64>>],
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    let (nx, ny) = (x_ticks.len(), y_ticks.len());
    if nx == 0 || ny == 0 {
        return Ok(());
    }
    let (lo, hi) = finite_range(values.iter().flatten().flatten().copied()).unwrap_or((0.0, 1.0));
    let (body, bar) = root.split_horizontally(root.dim_in_pixel().0.saturating_sub(120));
    let mut cb = ChartBuilder::on(&body);
    cb.margin(10);
    if text {
        cb.x_label_area_size(40).y_label_area_size(90);
    }
    let mut chart = cb
        .build_cartesian_2d((0..nx - 1).into_segmented(), (0..ny - 1).into_segmented())
        .map_err(e)?;
    let xl = |v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => x_ticks.get(*i).cloned().unwrap_or_default(),
        SegmentValue::Last => String::new(),
    };
    let yl = |v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => y_ticks.get(*i).cloned().unwrap_or_default(),
        SegmentValue::Last => String::new(),
    };
    let mut mesh = chart.configure_mesh();
    mesh.disable_mesh();
    if text {
        mesh.x_desc(x_label)
            .y_desc(y_label)
            .x_labels(nx)
            .y_labels(ny)
            .x_label_formatter(&xl)
            .y_label_formatter(&yl)
            .label_style(("sans-serif", 12));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    for (j, row) in values.iter().enumerate() {
        for (i, v) in row.iter().enumerate() {
            let c = match v {
                Some(v) if hi > lo => colormap((v - lo) / (hi - lo)),
                Some(_) => colormap(0.5),
                None => RGBColor(220, 220, 220),
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (SegmentValue::Exact(i), SegmentValue::Exact(j)),
                        (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1)),
                    ],
                    c.filled(),
                )))
                .map_err(e)?;
            if text {
                let label = v.map(short).unwrap_or_else(|| "n/a".into());
                let light = v.is_some_and(|v| hi > lo && (v - lo) / (hi - lo) < 0.6);
                chart
                    .draw_series(std::iter::once(Text::new(
                        label,
                        (SegmentValue::CenterOf(i), SegmentValue::CenterOf(j)),
                        ("sans-serif", 12)
                            .into_font()
                            .color(if light { &WHITE } else { &BLACK })
                            .pos(plotters::style::text_anchor::Pos::new(
                                plotters::style::text_anchor::HPos::Center,
                                plotters::style::text_anchor::VPos::Center,
                            )),
                    )))
                    .map_err(e)?;
            }
        }
    }
    // the colour bar
    let mut cb = ChartBuilder::on(&bar);
    cb.margin_top(10).margin_bottom(50).margin_right(10);
    if text {
        cb.y_label_area_size(75);
    }
    let (b0, b1) = if hi > lo { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
    let mut c2 = cb.build_cartesian_2d(0.0..1.0, b0..b1).map_err(e)?;
    let bfmt = tick_formatter(b0, b1, 5);
    let mut mesh = c2.configure_mesh();
    mesh.disable_mesh().x_labels(0);
    if text {
        mesh.y_label_formatter(&bfmt).label_style(("sans-serif", 11));
    } else {
        mesh.y_labels(0);
    }
    mesh.draw().map_err(e)?;
    let n = 64;
    c2.draw_series((0..n).map(|k| {
        let a = b0 + (b1 - b0) * k as f64 / n as f64;
        let b = b0 + (b1 - b0) * (k + 1) as f64 / n as f64;
        Rectangle::new([(0.0, a), (1.0, b)], colormap(k as f64 / (n - 1) as f64).filled())
    }))
    .map_err(e)?;
    Ok(())
}

/// Box plots with the values beside each box.
fn draw_boxes<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    text: bool,
    y_label: &str,
    groups: &[(String, Vec<f64>)],
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    let n = groups.len();
    let Some(yr) = finite_range(groups.iter().flat_map(|(_, v)| v.iter().copied())) else {
        return Ok(());
    };
    let (y0, y1) = padded(yr);
    let mut cb = ChartBuilder::on(root);
    cb.margin(10);
    if text {
        cb.x_label_area_size(40).y_label_area_size(80);
    }
    let mut chart = cb.build_cartesian_2d(0.0..n as f64, y0..y1).map_err(e)?;
    let yfmt = tick_formatter(y0, y1, 6);
    let xl = |v: &f64| {
        let i = v.floor() as usize;
        if (v - (i as f64 + 0.5)).abs() < 1e-6 {
            groups.get(i).map(|g| g.0.clone()).unwrap_or_default()
        } else {
            String::new()
        }
    };
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh();
    if text {
        mesh.y_desc(y_label)
            .x_labels(2 * n + 1)
            .x_label_formatter(&xl)
            .y_label_formatter(&yfmt)
            .label_style(("sans-serif", 13));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    for (i, (_, v)) in groups.iter().enumerate() {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if s.is_empty() {
            continue;
        }
        s.sort_by(|a, b| a.total_cmp(b));
        let c = run_color(i);
        let x = i as f64 + 0.5;
        let (q1, q2, q3) = (quantile(&s, 0.25), quantile(&s, 0.5), quantile(&s, 0.75));
        let (lo, hi) = (s[0], s[s.len() - 1]);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x - 0.25, q1), (x + 0.25, q3)],
                c.mix(0.3).filled(),
            )))
            .map_err(e)?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x - 0.25, q1), (x + 0.25, q3)],
                c.stroke_width(1),
            )))
            .map_err(e)?;
        for seg in [
            vec![(x - 0.25, q2), (x + 0.25, q2)],
            vec![(x, q3), (x, hi)],
            vec![(x, q1), (x, lo)],
            vec![(x - 0.1, hi), (x + 0.1, hi)],
            vec![(x - 0.1, lo), (x + 0.1, lo)],
        ] {
            chart
                .draw_series(std::iter::once(PathElement::new(seg, c.stroke_width(2))))
                .map_err(e)?;
        }
        // the values themselves, spread sideways deterministically
        chart
            .draw_series(v.iter().enumerate().filter(|(_, y)| y.is_finite()).map(|(k, y)| {
                let dx = ((k as f64 * 0.618_034) % 1.0 - 0.5) * 0.3;
                Circle::new((x + dx, *y), 2, c.mix(0.6).filled())
            }))
            .map_err(e)?;
    }
    Ok(())
}

/// A histogram of the finite values (√n bins, 5 to 40).
fn draw_histogram<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    text: bool,
    x_label: &str,
    values: &[f64],
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    let mut s: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if s.is_empty() {
        return Ok(());
    }
    s.sort_by(|a, b| a.total_cmp(b));
    let bins = ((s.len() as f64).sqrt().ceil() as usize).clamp(5, 40);
    let (lo, hi) = (s[0], s[s.len() - 1]);
    let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for v in &s {
        counts[(((v - lo) / w) as usize).min(bins - 1)] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let mut cb = ChartBuilder::on(root);
    cb.margin(10);
    if text {
        cb.x_label_area_size(40).y_label_area_size(60);
    }
    let mut chart = cb.build_cartesian_2d(lo..hi, 0.0..top * 1.1).map_err(e)?;
    let xfmt = tick_formatter(lo, hi, 8);
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(x_label)
            .y_desc("runs")
            .x_label_formatter(&xfmt)
            .label_style(("sans-serif", 13));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, c)| {
            let a = lo + w * i as f64;
            Rectangle::new([(a, 0.0), (a + w, *c as f64)], run_color(0).mix(0.6).filled())
        }))
        .map_err(e)?;
    if lo < 0.0 && hi > 0.0 {
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, 0.0), (0.0, top * 1.1)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(e)?;
    }
    Ok(())
}

/// Draws `chart` as `dir/stem.png` and `dir/stem.svg`; returns the PNG's file name, or pushes
/// the failures (path, error in words).
pub fn save(
    dir: &Path,
    stem: &str,
    title: &str,
    chart: &Chart,
    failures: &mut Vec<(String, String)>,
) -> Option<String> {
    let text = font_available();
    let size = chart.size(text);
    let png = dir.join(format!("{stem}.png"));
    let mut ok = false;
    match render_png_with(size, |root| chart.draw(root, title, text)) {
        Ok(bytes) => match pkm_sim::output::write_atomic(&png, &bytes) {
            Ok(()) => ok = true,
            Err(e) => failures.extend(crate::error::write_failures(e)),
        },
        Err(e) => failures.push((png.display().to_string(), format!("could not draw the figure: {e}"))),
    }
    let mut svg = String::new();
    let drawn = {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        chart.draw(root, title, text)
    };
    let svg_path = dir.join(format!("{stem}.svg"));
    match drawn {
        Ok(()) => {
            if let Err(e) = pkm_sim::output::write_atomic(&svg_path, svg.as_bytes()) {
                failures.extend(crate::error::write_failures(e));
            }
        }
        Err(e) => failures.push((
            svg_path.display().to_string(),
            format!("could not draw the figure: {e}"),
        )),
    }
    ok.then(|| format!("{stem}.png"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_chart_has_its_legend_beside_the_data_and_one_colour_per_line() {
        // the payload study's chart: the legend used to sit over the 2 kg point
        let line = |name: &str, slope: f64| Line {
            name: name.into(),
            points: (0..=20)
                .map(|k| {
                    let x = k as f64 * 0.1;
                    (x, 0.06 + slope * x, 0.06 + slope * x, 0.06 + slope * x)
                })
                .collect(),
        };
        let chart = Chart::Lines {
            x_label: "payload mass [kg]".into(),
            y_label: "RMSE_c [mm]".into(),
            log_x: false,
            lines: vec![line("TSM", 0.22), line("Adaptive TSM", 0.11)],
        };
        let Chart::Lines { lines, .. } = &chart else {
            unreachable!()
        };
        let legend = Chart::lines_legend(lines);
        assert_eq!(legend.len(), 2);
        assert_ne!(legend[0].color, legend[1].color);
        let dir = tempfile::tempdir().unwrap();
        let mut failures = Vec::new();
        assert!(
            save(dir.path(), "c", "payload", &chart, &mut failures).is_some(),
            "{failures:?}"
        );
        if !font_available() {
            return;
        }
        let svg = std::fs::read_to_string(dir.path().join("c.svg")).unwrap();
        let data_right = svg
            .split("<circle")
            .skip(1)
            .filter_map(|c| c.split("cx=\"").nth(1)?.split('"').next()?.parse::<f64>().ok())
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(data_right.is_finite());
        for e in &legend {
            let at = svg
                .find(&format!(">\n{}\n</text>", e.label))
                .unwrap_or_else(|| panic!("{} not drawn", e.label));
            let open = svg[..at].rfind("<text").unwrap();
            let x: f64 = svg[open..at]
                .split("x=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .parse()
                .unwrap();
            assert!(
                x > data_right,
                "legend entry {} at x = {x}, over the data (the 2 kg point is at x = {data_right})",
                e.label
            );
        }
    }

    #[test]
    fn quantiles_interpolate_and_the_colormap_is_ordered() {
        let s = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&s, 0.0), 1.0);
        assert_eq!(quantile(&s, 1.0), 4.0);
        assert!((quantile(&s, 0.5) - 2.5).abs() < 1e-12);
        let lum = |c: RGBColor| 0.3 * c.0 as f64 + 0.59 * c.1 as f64 + 0.11 * c.2 as f64;
        let mut prev = -1.0;
        for k in 0..=10 {
            let l = lum(colormap(k as f64 / 10.0));
            assert!(l > prev, "luminance must grow along the map");
            prev = l;
        }
    }
}
