//! Drawing a figure on any plotters backend: its size, its panels, its legend.

use plotters::prelude::*;

use crate::error::DrawError;

use crate::plots::figure::{tick_formatter, Figure, KeyStyle, Layout, LegendEntry, Panel, Trace, DROPPED, PICKED};

/// Size of the legend's and the row names' text (px).
const LEGEND_FONT: u32 = 13;
/// Width of a stacked figure's panels (px), y labels included.
const STACK_W: u32 = 820;
/// Height of one stacked panel (px).
const STACK_PANEL_H: u32 = 180;
/// Size of one panel of small multiples (px), y tick labels included.
const CELL: (u32, u32) = (235, 92);
/// Height of the column titles of small multiples (px).
const GRID_HEAD_H: u32 = 22;
/// Room below the last row of panels for the time axis' labels (px).
const X_AXIS_H: u32 = 38;
/// Height of the figure's title (px).
const TITLE_H: u32 = 36;

/// Width of `text` at `size` px in the registered font (an estimate without one).
fn text_width(text: &str, size: u32) -> u32 {
    ("sans-serif", size as f64)
        .into_font()
        .box_size(text)
        .map(|(w, _)| w)
        .unwrap_or((text.chars().count() as u32) * size * 6 / 10)
}

fn title_size(title: &str) -> u32 {
    if title.chars().count() > 80 {
        15
    } else {
        19
    }
}

/// The pixel size of a figure.
pub(crate) fn figure_size(fig: &Figure, text: bool) -> (u32, u32) {
    let legend = fig.legend();
    let widest = legend
        .iter()
        .map(|e| text_width(&e.label, LEGEND_FONT))
        .max()
        .unwrap_or(0);
    match &fig.layout {
        Layout::Stack => {
            let legend_w = if text && !legend.is_empty() {
                legend_width(&legend)
            } else {
                0
            };
            let panels = fig.panels.len().max(1) as u32;
            (STACK_W + legend_w, STACK_PANEL_H * panels + TITLE_H + 24)
        }
        Layout::Grid { rows, columns } => {
            let head_w = if text { (widest + 20).clamp(60, 280) } else { 0 };
            let cols = columns.len().max(1) as u32;
            let rows = rows.len().max(1) as u32;
            (
                head_w + cols * CELL.0 + 12,
                TITLE_H + GRID_HEAD_H + rows * CELL.1 + X_AXIS_H + 4,
            )
        }
    }
}

fn padded_range((lo, hi): (f64, f64)) -> (f64, f64) {
    let pad = ((hi - lo) * 0.08).max(1e-12 * hi.abs().max(lo.abs()).max(1.0));
    (lo - pad, hi + pad)
}

/// What of a panel's axes is labelled.
struct AxisText<'s> {
    ylabel: Option<&'s str>,
    /// About how many tick labels on (x, y).
    ticks: (usize, usize),
    x_ticks: bool,
    x_desc: bool,
    y_area: u32,
    x_area: u32,
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    (xmin, xmax): (f64, f64),
    (ymin, ymax): (f64, f64),
    axes: &AxisText,
    text: bool,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let mut cb = ChartBuilder::on(area);
    // room on the right for the last tick label, centred on the axis' end
    cb.margin_top(6).margin_bottom(4).margin_left(4).margin_right(22);
    if text {
        cb.x_label_area_size(axes.x_area).y_label_area_size(axes.y_area);
    }
    let mut chart = cb.build_cartesian_2d(xmin..xmax, ymin..ymax).map_err(DrawError::plot)?;
    let (nx, ny) = axes.ticks;
    let yfmt = tick_formatter(ymin, ymax, ny);
    let xfmt = tick_formatter(xmin, xmax, nx);
    let no_label = |_: &f64| String::new();
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.y_labels(ny)
            .x_labels(nx)
            .y_label_formatter(&yfmt)
            .label_style(("sans-serif", 13));
        if axes.x_ticks {
            mesh.x_label_formatter(&xfmt);
        } else {
            mesh.x_label_formatter(&no_label);
        }
        if let Some(l) = axes.ylabel {
            mesh.y_desc(l);
        }
        if axes.x_desc {
            mesh.x_desc("Time [s]");
        }
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(DrawError::plot)?;
    let inside = |t: &f64| *t >= xmin && *t <= xmax;
    for tr in &panel.series {
        let color = tr.color();
        match tr {
            Trace::Line { t, y, .. } => {
                chart
                    .draw_series(LineSeries::new(
                        t.iter().copied().zip(y.iter().copied()).filter(|p| inside(&p.0)),
                        color.stroke_width(1),
                    ))
                    .map_err(DrawError::plot)?;
            }
            Trace::Band { t, lo, hi, .. } => {
                let mut poly: Vec<(f64, f64)> = t.iter().copied().zip(hi.iter().copied()).collect();
                poly.extend(t.iter().copied().zip(lo.iter().copied()).rev());
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, color.mix(0.3).filled())))
                    .map_err(DrawError::plot)?;
                for edge in [lo, hi] {
                    chart
                        .draw_series(LineSeries::new(
                            t.iter().copied().zip(edge.iter().copied()),
                            color.stroke_width(1),
                        ))
                        .map_err(DrawError::plot)?;
                }
            }
        }
    }
    for (_, v) in &panel.hlines {
        chart
            .draw_series(DashedLineSeries::new(
                [(xmin, *v), (xmax, *v)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(DrawError::plot)?;
    }
    for (t, picked) in panel.vlines.iter().filter(|(t, _)| inside(t)) {
        let color = if *picked { PICKED } else { DROPPED };
        chart
            .draw_series(DashedLineSeries::new(
                [(*t, ymin), (*t, ymax)],
                4,
                3,
                color.stroke_width(1),
            ))
            .map_err(DrawError::plot)?;
    }
    Ok(())
}

fn left_text(size: u32, color: &RGBColor) -> TextStyle<'static> {
    ("sans-serif", size as f64)
        .into_font()
        .color(color)
        .pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Left,
            plotters::style::text_anchor::VPos::Center,
        ))
}

/// The width (px) of a legend column that holds `entries` (keys, text and margins).
pub fn legend_width(entries: &[LegendEntry]) -> u32 {
    let widest = entries
        .iter()
        .map(|e| text_width(&e.label, LEGEND_FONT))
        .max()
        .unwrap_or(0);
    (widest + 52).clamp(150, 380)
}

/// Draws a legend's entries one per line from `top` (px) in `area` (a column beside the data,
/// [`legend_width`] wide).
pub fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[LegendEntry],
    top: i32,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    for (k, entry) in entries.iter().enumerate() {
        let y = top + 10 + 21 * k as i32;
        let c = entry.color;
        match entry.style {
            KeyStyle::Line => area
                .draw(&PathElement::new(vec![(8, y), (32, y)], c.stroke_width(2)))
                .map_err(e)?,
            KeyStyle::Band => {
                area.draw(&Rectangle::new([(8, y - 5), (32, y + 5)], c.mix(0.3).filled()))
                    .map_err(e)?;
                for yy in [y - 5, y + 5] {
                    area.draw(&PathElement::new(vec![(8, yy), (32, yy)], c.stroke_width(1)))
                        .map_err(e)?;
                }
            }
            KeyStyle::Dashed => {
                for x in [8, 17, 26] {
                    area.draw(&PathElement::new(vec![(x, y), (x + 6, y)], c.stroke_width(1)))
                        .map_err(e)?;
                }
            }
            KeyStyle::Name => {}
        }
        let x = if entry.style == KeyStyle::Name { 8 } else { 40 };
        let color = if entry.style == KeyStyle::Name { c } else { BLACK };
        area.draw(&Text::new(entry.label.clone(), (x, y), left_text(LEGEND_FONT, &color)))
            .map_err(e)?;
    }
    Ok(())
}

pub(crate) fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
    text: bool,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    root.fill(&WHITE).map_err(e)?;
    let (head, root) = root.split_vertically(TITLE_H);
    if text {
        let (w, _) = head.dim_in_pixel();
        head.draw(&Text::new(
            fig.title.clone(),
            (w as i32 / 2, TITLE_H as i32 / 2 + 2),
            ("sans-serif", title_size(&fig.title) as f64)
                .into_font()
                .color(&BLACK)
                .pos(plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                )),
        ))
        .map_err(e)?;
    }
    let legend = fig.legend();
    let (fw, _) = figure_size(fig, text);
    match &fig.layout {
        Layout::Stack => draw_stack(&root, fig, &legend, fw, text)?,
        Layout::Grid { rows, columns } => draw_grid(&root, fig, rows, columns, text)?,
    }
    root.present().map_err(e)
}

/// Stacked panels sharing the time axis, the legend in a column beside them.
fn draw_stack<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
    legend: &[LegendEntry],
    fw: u32,
    text: bool,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let (body, side) = root.split_horizontally(STACK_W.min(fw));
    let n = fig.panels.len();
    let (body_h, extra) = (body.dim_in_pixel().1, X_AXIS_H - 20);
    // every panel the same plotting height: the last one also holds the time axis
    let h = body_h.saturating_sub(extra) / n.max(1) as u32;
    let breaks: Vec<i32> = (1..n).map(|k| (k as u32 * h) as i32).collect();
    let areas = body.split_by_breakpoints::<i32, i32, _, _>([], breaks);
    for (pi, (area, panel)) in areas.iter().zip(fig.panels.iter()).enumerate() {
        let Some(y) = panel.y_extent() else { continue };
        let Some(x) = fig.x_range.or_else(|| panel.x_extent()) else {
            continue;
        };
        let x = if x.1 > x.0 { x } else { (x.0, x.0 + 1.0) };
        let last = pi + 1 == n;
        draw_panel(
            area,
            panel,
            x,
            padded_range(y),
            &AxisText {
                ylabel: Some(panel.ylabel.as_str()),
                ticks: (6, 5),
                x_ticks: true,
                x_desc: last,
                y_area: 78,
                x_area: if last { X_AXIS_H } else { 20 },
            },
            text,
        )?;
    }
    if text {
        draw_legend(&side, legend, 4)?;
    }
    Ok(())
}

/// Small multiples: a row per run (its name in its colour), a column per signal sharing a y
/// range.
fn draw_grid<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
    rows: &[(String, RGBColor)],
    columns: &[String],
    text: bool,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let e = DrawError::plot::<DB::ErrorType>;
    let cols = columns.len().max(1);
    let (w, _) = root.dim_in_pixel();
    let head_w = w.saturating_sub(cols as u32 * CELL.0 + 12);
    let (col_head, cells) = root.split_vertically(GRID_HEAD_H);
    let (_, col_head) = col_head.split_horizontally(head_w);
    let (row_head, cells) = cells.split_horizontally(head_w);
    let ybreaks: Vec<i32> = (1..rows.len()).map(|k| (k as u32 * CELL.1) as i32).collect();
    let xbreaks: Vec<i32> = (1..cols).map(|k| (k as u32 * CELL.0) as i32).collect();
    let areas = cells.split_by_breakpoints(xbreaks, ybreaks.clone());
    let y_area = 58u32;
    if text {
        for (j, c) in columns.iter().enumerate() {
            let x = j as u32 * CELL.0 + y_area + (CELL.0 - y_area - 22) / 2;
            col_head
                .draw(&Text::new(
                    c.clone(),
                    (x as i32, GRID_HEAD_H as i32 / 2),
                    ("sans-serif", 14.0)
                        .into_font()
                        .color(&BLACK)
                        .pos(plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        )),
                ))
                .map_err(e)?;
        }
        for (k, (label, color)) in rows.iter().enumerate() {
            // centred on the row's plotting area (above its tick labels)
            let y = k as u32 * CELL.1 + (CELL.1 - 4) / 2;
            // right-aligned, next to its row
            row_head
                .draw(&Text::new(
                    label.clone(),
                    (head_w as i32 - 4, y as i32),
                    ("sans-serif", LEGEND_FONT as f64).into_font().color(color).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Right,
                            plotters::style::text_anchor::VPos::Center,
                        ),
                    ),
                ))
                .map_err(e)?;
        }
    }
    // the panels of a column share their y range
    let col_range = |j: usize| {
        fig.panels
            .iter()
            .skip(j)
            .step_by(cols)
            .filter_map(|p| p.y_extent())
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
    };
    let ranges: Vec<Option<(f64, f64)>> = (0..cols).map(col_range).collect();
    for (k, (area, panel)) in areas.iter().zip(fig.panels.iter()).enumerate() {
        let (r, j) = (k / cols, k % cols);
        let Some(y) = ranges[j] else { continue };
        let Some(x) = fig.x_range.or_else(|| panel.x_extent()) else {
            continue;
        };
        let x = if x.1 > x.0 { x } else { (x.0, x.0 + 1.0) };
        let last = r + 1 == rows.len();
        draw_panel(
            area,
            panel,
            x,
            padded_range(y),
            &AxisText {
                ylabel: None,
                ticks: (4, 4),
                x_ticks: last,
                x_desc: last,
                y_area,
                x_area: if last { X_AXIS_H } else { 4 },
            },
            text,
        )?;
    }
    Ok(())
}
