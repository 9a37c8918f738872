//! Figures in the style of the paper's Fig. 3-8, drawn with plotters as PNG and SVG:
//! Cartesian errors and torques on the zoom window, estimated parameters over the whole run
//! (with the plant's equivalent value of each parameter), joint errors over the whole run.
//!
//! * Whole-run traces are min/max envelopes of every control step (10 ms buckets, merged to
//!   about two per pixel column): a limit cycle faster than the plot's resolution shows as a
//!   band at its true amplitude, never as an aliased slower wave.
//! * A run that ends before the zoom window's end is shown over its last seconds, and the
//!   title says so.
//! * Tick labels carry the precision the axis range needs (no "0.0, 0.0, -0.0").
//! * Pick-and-place figures mark the picks and drops of the payload.
//! * Each run has one colour, from its place in the scenario ([`run_color`]), in every figure
//!   (and in the replay); legends are a column beside the panels, never over the data; the
//!   joint errors of every run are small multiples (a row per run, a column per joint).
//! * A paper scenario run for its whole duration titles its figures with the paper's numbers
//!   ([`paper_figures`]: "Fig. 3 — …").
//! * PNG text is laid out glyph by glyph on one baseline ([`PngBackend`]), so that "1.5" and
//!   "kg·m²" read in the PNG as in the SVG.
//! * Each file is rendered in memory and written atomically; a failed write is reported with
//!   the OS error in words and does not stop the other figures.
//!
//! Text needs a TrueType font: the first of a few usual system paths is loaded (DejaVu Sans,
//! Liberation Sans, …; `PKM_FONT` overrides). Without one, the figures are drawn without text
//! and the report says so.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::error::SimError;
use crate::files::write_atomic;
pub use crate::palette::{run_color, run_color_hex};
use crate::report::ScenarioReport;
use crate::run::{Envelope, RunResult};

const FONT_PATHS: [&str; 6] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// The registered font, loaded once from the first of [`FONT_PATHS`] that exists (`PKM_FONT`
/// first), or `None`.
fn font() -> Option<&'static ab_glyph::FontRef<'static>> {
    static FONT: OnceLock<Option<ab_glyph::FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| {
        let mut paths: Vec<String> = Vec::new();
        if let Ok(p) = std::env::var("PKM_FONT") {
            paths.push(p);
        }
        paths.extend(FONT_PATHS.iter().map(|s| s.to_string()));
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if let Ok(f) = ab_glyph::FontRef::try_from_slice(leaked) {
                    if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                        return Some(f);
                    }
                }
            }
        }
        None
    })
    .as_ref()
}

/// Registers a system font once; true if text can be drawn.
pub fn font_available() -> bool {
    font().is_some()
}

/// The bitmap backend with text laid out glyph by glyph at its pen position and bearing, on
/// one baseline. (plotters' own bitmap text drops each glyph's side bearing and places it by
/// its outline's top, which draws "1.5" as "1·5" and the "·" of "kg·m²" as a period glued to
/// the "g".) Everything else is the bitmap backend's.
pub struct PngBackend<'a>(BitMapBackend<'a>);

/// `(width, ascent, descent)` of `text` at `size` px, and each glyph placed on a baseline at
/// `y = ascent` from `x = 0`.
fn layout_text(font: &ab_glyph::FontRef<'static>, text: &str, size: f32) -> ((f32, f32, f32), Vec<ab_glyph::Glyph>) {
    use ab_glyph::{Font, ScaleFont};
    let sf = font.as_scaled(ab_glyph::PxScale::from(size));
    let mut x = 0f32;
    let mut prev = None;
    let mut glyphs = Vec::with_capacity(text.len());
    for c in text.chars() {
        let id = sf.glyph_id(c);
        if let Some(p) = prev {
            x += sf.kern(p, id);
        }
        glyphs.push(id.with_scale_and_position(sf.scale(), ab_glyph::point(x, sf.ascent())));
        x += sf.h_advance(id);
        prev = Some(id);
    }
    ((x, sf.ascent(), sf.descent()), glyphs)
}

impl DrawingBackend for PngBackend<'_> {
    type ErrorType = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        self.0.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        self.0.present()
    }

    fn draw_pixel(
        &mut self,
        point: plotters_backend::BackendCoord,
        color: plotters_backend::BackendColor,
    ) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_pixel(point, color)
    }

    fn draw_line<S: plotters_backend::BackendStyle>(
        &mut self,
        from: plotters_backend::BackendCoord,
        to: plotters_backend::BackendCoord,
        style: &S,
    ) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_line(from, to, style)
    }

    fn draw_rect<S: plotters_backend::BackendStyle>(
        &mut self,
        upper_left: plotters_backend::BackendCoord,
        bottom_right: plotters_backend::BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn blit_bitmap(
        &mut self,
        pos: plotters_backend::BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        self.0.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<TStyle: plotters_backend::BackendTextStyle>(
        &self,
        text: &str,
        style: &TStyle,
    ) -> Result<(u32, u32), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        match font() {
            Some(f) => {
                let ((w, a, d), _) = layout_text(f, text, style.size() as f32);
                Ok((w.ceil() as u32, (a - d).ceil() as u32))
            }
            None => self.0.estimate_text_size(text, style),
        }
    }

    fn draw_text<TStyle: plotters_backend::BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: plotters_backend::BackendCoord,
    ) -> Result<(), plotters_backend::DrawingErrorKind<Self::ErrorType>> {
        use ab_glyph::Font;
        use plotters_backend::text_anchor::{HPos, VPos};
        let Some(f) = font() else {
            return self.0.draw_text(text, style, pos);
        };
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let ((w, a, d), glyphs) = layout_text(f, text, style.size() as f32);
        let h = a - d;
        let anchor = style.anchor();
        let dx = match anchor.h_pos {
            HPos::Left => 0.0,
            HPos::Center => -w / 2.0,
            HPos::Right => -w,
        };
        let dy = match anchor.v_pos {
            VPos::Top => 0.0,
            VPos::Center => -h / 2.0,
            VPos::Bottom => -h,
        };
        let trans = style.transform();
        let mut pixels: Vec<(i32, i32, f32)> = Vec::new();
        for g in glyphs {
            if let Some(o) = f.outline_glyph(g) {
                let b = o.px_bounds();
                let (x0, y0) = ((b.min.x + dx).round() as i32, (b.min.y + dy).round() as i32);
                o.draw(|x, y, c| {
                    if c > 0.0 {
                        pixels.push((x0 + x as i32, y0 + y as i32, c.min(1.0)));
                    }
                });
            }
        }
        for (x, y, c) in pixels {
            let (tx, ty) = trans.transform(x, y);
            self.0.draw_pixel(
                (pos.0 + tx, pos.1 + ty),
                plotters_backend::BackendColor {
                    alpha: color.alpha * c as f64,
                    rgb: color.rgb,
                },
            )?;
        }
        Ok(())
    }
}

/// Draws a `size` pixels figure with `draw` on an RGB canvas (black until drawn) and encodes it
/// as PNG, its text laid out by [`PngBackend`].
pub fn render_png_with(
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<PngBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<Vec<u8>, String> {
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = PngBackend(BitMapBackend::with_buffer(&mut rgb, size)).into_drawing_area();
        draw(root)?;
    }
    encode_png(&rgb, size)
}

/// One trace of a panel.
pub enum Trace<'a> {
    /// Samples joined by a line.
    Line {
        /// Legend.
        name: &'a str,
        /// Colour.
        color: RGBColor,
        /// Times.
        t: &'a [f64],
        /// Values.
        y: Vec<f64>,
    },
    /// A min/max envelope.
    Band {
        /// Legend.
        name: &'a str,
        /// Colour.
        color: RGBColor,
        /// Times.
        t: Vec<f64>,
        /// Lower edge.
        lo: Vec<f64>,
        /// Upper edge.
        hi: Vec<f64>,
    },
}

impl Trace<'_> {
    fn name(&self) -> &str {
        match self {
            Trace::Line { name, .. } | Trace::Band { name, .. } => name,
        }
    }

    fn color(&self) -> RGBColor {
        match self {
            Trace::Line { color, .. } | Trace::Band { color, .. } => *color,
        }
    }

    /// `(t, y)` points, both envelope edges for a band.
    fn points(&self) -> Box<dyn Iterator<Item = (f64, f64)> + '_> {
        match self {
            Trace::Line { t, y, .. } => Box::new(t.iter().copied().zip(y.iter().copied())),
            Trace::Band { t, lo, hi, .. } => Box::new(
                t.iter()
                    .copied()
                    .zip(lo.iter().copied())
                    .chain(t.iter().copied().zip(hi.iter().copied())),
            ),
        }
    }
}

/// One panel of a figure.
pub struct Panel<'a> {
    /// The y-axis label.
    pub ylabel: String,
    /// The traces drawn in the panel.
    pub series: Vec<Trace<'a>>,
    /// Horizontal reference lines (dashed, black): (legend, value).
    pub hlines: Vec<(String, f64)>,
    /// Vertical markers: (t, picked = true / dropped = false).
    pub vlines: Vec<(f64, bool)>,
}

impl<'a> Panel<'a> {
    /// A panel of traces, without reference lines or markers.
    pub fn new(ylabel: String, series: Vec<Trace<'a>>) -> Self {
        Self {
            ylabel,
            series,
            hlines: Vec::new(),
            vlines: Vec::new(),
        }
    }

    /// A panel of lines `(legend, t, y)`, coloured in the palette's order.
    pub fn lines(ylabel: String, lines: Vec<(&'a str, &'a [f64], Vec<f64>)>) -> Self {
        Self::new(
            ylabel,
            lines
                .into_iter()
                .enumerate()
                .map(|(i, (name, t, y))| Trace::Line {
                    name,
                    color: run_color(i),
                    t,
                    y,
                })
                .collect(),
        )
    }
}

/// How the panels of a figure are arranged.
pub enum Layout {
    /// One column of panels sharing the time axis; one legend to the right of the panels.
    Stack,
    /// Small multiples: `rows × columns` panels (row-major in [`Figure::panels`]), each row
    /// one run named (in its colour) to the left of its row, each column one signal named
    /// above it; the panels of a column share their y range.
    Grid {
        /// The row names and colours (the legend).
        rows: Vec<(String, RGBColor)>,
        /// The column titles.
        columns: Vec<String>,
    },
}

/// A figure: a title, panels and their arrangement.
pub struct Figure<'f, 'a> {
    /// Drawn above the panels.
    pub title: String,
    /// The panels (row-major for a grid).
    pub panels: &'f [Panel<'a>],
    /// Arrangement.
    pub layout: Layout,
    /// The time axis' range; `None`: the data's.
    pub x_range: Option<(f64, f64)>,
}

/// How a legend entry is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyStyle {
    /// A solid line.
    Line,
    /// A filled band with its edges.
    Band,
    /// A dashed line.
    Dashed,
    /// A name written in its colour (a row of small multiples).
    Name,
}

/// One entry of a figure's legend.
#[derive(Clone, Debug, PartialEq)]
pub struct LegendEntry {
    /// Text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Key.
    pub style: KeyStyle,
}

const PICKED: RGBColor = RGBColor(0, 150, 0);
const DROPPED: RGBColor = RGBColor(200, 100, 0);

impl Figure<'_, '_> {
    /// The figure's legend, drawn outside the data: every trace once (by name, in the order
    /// drawn), the pick and drop markers that fall in the time range, and every reference line.
    /// For small multiples, the row names.
    pub fn legend(&self) -> Vec<LegendEntry> {
        if let Layout::Grid { rows, .. } = &self.layout {
            return rows
                .iter()
                .map(|(label, color)| LegendEntry {
                    label: label.clone(),
                    color: *color,
                    style: KeyStyle::Name,
                })
                .collect();
        }
        let mut out: Vec<LegendEntry> = Vec::new();
        for p in self.panels {
            for tr in &p.series {
                if !out.iter().any(|e| e.label == tr.name()) {
                    out.push(LegendEntry {
                        label: tr.name().to_string(),
                        color: tr.color(),
                        style: match tr {
                            Trace::Line { .. } => KeyStyle::Line,
                            Trace::Band { .. } => KeyStyle::Band,
                        },
                    });
                }
            }
        }
        for (picked, label, color) in [(true, "payload picked", PICKED), (false, "payload dropped", DROPPED)] {
            let shown = self.panels.iter().any(|p| {
                let (x0, x1) = self
                    .x_range
                    .or_else(|| p.x_extent())
                    .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
                p.vlines.iter().any(|(t, k)| *k == picked && *t >= x0 && *t <= x1)
            });
            if shown {
                out.push(LegendEntry {
                    label: label.to_string(),
                    color,
                    style: KeyStyle::Dashed,
                });
            }
        }
        for p in self.panels {
            for (name, _) in &p.hlines {
                if !out.iter().any(|e| &e.label == name) {
                    out.push(LegendEntry {
                        label: name.clone(),
                        color: BLACK,
                        style: KeyStyle::Dashed,
                    });
                }
            }
        }
        out
    }
}

impl Panel<'_> {
    /// `(min, max)` of the finite times drawn.
    fn x_extent(&self) -> Option<(f64, f64)> {
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for tr in &self.series {
            for (x, y) in tr.points() {
                if x.is_finite() && y.is_finite() {
                    a = a.min(x);
                    b = b.max(x);
                }
            }
        }
        (a <= b).then_some((a, b))
    }

    /// `(min, max)` of the finite values drawn, reference lines included.
    fn y_extent(&self) -> Option<(f64, f64)> {
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for tr in &self.series {
            for (x, y) in tr.points() {
                if x.is_finite() && y.is_finite() {
                    a = a.min(y);
                    b = b.max(y);
                }
            }
        }
        if a > b {
            return None;
        }
        for (_, v) in &self.hlines {
            if v.is_finite() {
                a = a.min(*v);
                b = b.max(*v);
            }
        }
        Some((a, b))
    }
}

/// Decimals that distinguish ticks over `[lo, hi]` with about `n` labels.
pub fn tick_decimals(lo: f64, hi: f64, n: usize) -> usize {
    let step = (hi - lo).abs() / n.max(1) as f64;
    if !(step.is_finite() && step > 0.0) {
        return 2;
    }
    let d = -step.log10().floor();
    // one more digit when the step's leading digit is small (0.25, 0.125 …)
    let lead = step / 10f64.powf(step.log10().floor());
    (d + if lead < 2.0 { 1.0 } else { 0.0 }).clamp(0.0, 12.0) as usize
}

/// A tick formatter for an axis over `[lo, hi]` with about `n` labels: fixed decimals that
/// distinguish the ticks, or scientific notation for very small or very large values.
pub fn tick_formatter(lo: f64, hi: f64, n: usize) -> impl Fn(&f64) -> String {
    let d = tick_decimals(lo, hi, n);
    let big = lo.abs().max(hi.abs());
    let step = (hi - lo).abs() / n.max(1) as f64;
    let sci = d > 6 || big >= 1e6;
    let mant = if step > 0.0 && big > 0.0 {
        ((big / step).log10().ceil() as usize).clamp(1, 6)
    } else {
        2
    };
    move |v: &f64| {
        if sci {
            if *v == 0.0 {
                "0".to_string()
            } else {
                format!("{v:.mant$e}")
            }
        } else {
            tick_label(*v, d)
        }
    }
}

/// A tick label with `decimals` digits, never "-0".
pub fn tick_label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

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
fn figure_size(fig: &Figure, text: bool) -> (u32, u32) {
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
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let mut cb = ChartBuilder::on(area);
    // room on the right for the last tick label, centred on the axis' end
    cb.margin_top(6).margin_bottom(4).margin_left(4).margin_right(22);
    if text {
        cb.x_label_area_size(axes.x_area).y_label_area_size(axes.y_area);
    }
    let mut chart = cb
        .build_cartesian_2d(xmin..xmax, ymin..ymax)
        .map_err(|e| e.to_string())?;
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
    mesh.draw().map_err(|e| e.to_string())?;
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
                    .map_err(|e| e.to_string())?;
            }
            Trace::Band { t, lo, hi, .. } => {
                let mut poly: Vec<(f64, f64)> = t.iter().copied().zip(hi.iter().copied()).collect();
                poly.extend(t.iter().copied().zip(lo.iter().copied()).rev());
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, color.mix(0.3).filled())))
                    .map_err(|e| e.to_string())?;
                for edge in [lo, hi] {
                    chart
                        .draw_series(LineSeries::new(
                            t.iter().copied().zip(edge.iter().copied()),
                            color.stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?;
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
            .map_err(|e| e.to_string())?;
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
            .map_err(|e| e.to_string())?;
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
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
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

fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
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
        Layout::Stack => {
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
                draw_legend(&side, &legend, 4)?;
            }
        }
        Layout::Grid { rows, columns } => {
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
        }
    }
    root.present().map_err(e)
}

/// Encodes an RGB buffer of `w × h` pixels as PNG bytes.
pub fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, String> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, w, h, image::ColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// Draws a figure of stacked panels as PNG and SVG into `dir` (each rendered in memory and
/// written atomically); pushes `(title, png file)` on success and the failures as `(path, error
/// in words)`.
pub fn save(
    dir: &Path,
    stem: &str,
    title: &str,
    panels: &[Panel],
    out: &mut Vec<(String, String)>,
    failures: &mut Vec<(String, String)>,
) {
    let fig = Figure {
        title: title.to_string(),
        panels,
        layout: Layout::Stack,
        x_range: None,
    };
    save_figure(dir, stem, &fig, out, failures);
}

/// Draws `fig` as `dir/stem.png` and `dir/stem.svg` (each rendered in memory and written
/// atomically); pushes `(title, png file)` on success and the failures as `(path, error in
/// words)`.
pub fn save_figure(
    dir: &Path,
    stem: &str,
    fig: &Figure,
    out: &mut Vec<(String, String)>,
    failures: &mut Vec<(String, String)>,
) {
    let text = font_available();
    let size = figure_size(fig, text);
    let png = dir.join(format!("{stem}.png"));
    let png_ok = match render_png(fig, size, text) {
        Ok(bytes) => match write_atomic(&png, &bytes) {
            Ok(()) => true,
            Err(SimError::Write { failures: f, .. }) => {
                failures.extend(f);
                false
            }
            Err(e) => {
                failures.push((png.display().to_string(), e.to_string()));
                false
            }
        },
        Err(e) => {
            failures.push((png.display().to_string(), format!("could not draw the figure: {e}")));
            false
        }
    };
    let svg_path = dir.join(format!("{stem}.svg"));
    match render_svg(fig, size, text) {
        Ok(svg) => {
            if let Err(SimError::Write { failures: f, .. }) = write_atomic(&svg_path, svg.as_bytes()) {
                failures.extend(f);
            }
        }
        Err(e) => failures.push((
            svg_path.display().to_string(),
            format!("could not draw the figure: {e}"),
        )),
    }
    if png_ok {
        out.push((fig.title.clone(), format!("{stem}.png")));
    }
}

fn render_png(fig: &Figure, size: (u32, u32), text: bool) -> Result<Vec<u8>, String> {
    render_png_with(size, |root| draw_figure(root, fig, text))
}

fn render_svg(fig: &Figure, size: (u32, u32), text: bool) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_figure(root, fig, text)?;
    }
    Ok(svg)
}

/// Merges the buckets of signal `j` of an envelope to at most `max` points (min of the mins,
/// max of the maxes): every extreme survives.
fn reduce(env: &Envelope, j: usize, max: usize, scale: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = env.len();
    let g = n.div_ceil(max.max(1)).max(1);
    let mut t = Vec::with_capacity(n / g + 1);
    let mut lo = Vec::with_capacity(n / g + 1);
    let mut hi = Vec::with_capacity(n / g + 1);
    let times = env.times();
    for start in (0..n).step_by(g) {
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in start..(start + g).min(n) {
            let (l, h) = env.get(k, j);
            a = a.min(l);
            b = b.max(h);
        }
        t.push(times[start]);
        lo.push(a * scale);
        hi.push(b * scale);
    }
    (t, lo, hi)
}

/// Points per whole-run trace: about two per pixel column of a 900 px figure.
const ENVELOPE_POINTS: usize = 1800;

fn band<'a>(r: &'a RunResult, color: RGBColor, env: &Envelope, j: usize) -> Trace<'a> {
    let (t, lo, hi) = reduce(env, j, ENVELOPE_POINTS, 1.0);
    Trace::Band {
        name: r.label.as_str(),
        color,
        t,
        lo,
        hi,
    }
}

/// `(title, file)` of each figure drawn, and `(path, error in words)` of each that failed.
pub type Figures = (Vec<(String, String)>, Vec<(String, String)>);

/// The numbers of the paper's figures a scenario reproduces (Cartesian errors, control
/// inputs, estimates): for the paper's scenarios run for their whole duration on a 4-DOF robot.
pub fn paper_figures(rep: &ScenarioReport) -> Option<[u32; 3]> {
    if rep.duration_overridden() || rep.dof != 4 {
        return None;
    }
    match rep.scenario.paper.as_deref()? {
        "Table III" => Some([3, 4, 5]),
        "Table IV" => Some([6, 7, 8]),
        _ => None,
    }
}

/// "Fig. N — " before the title of a figure that reproduces the paper's Fig. N.
fn numbered(fig: Option<u32>, title: String) -> String {
    match fig {
        Some(n) => format!("Fig. {n} — {title}"),
        None => title,
    }
}

/// Every figure of a scenario, not yet drawn: Cartesian errors and control inputs of the
/// paper's two controllers on the zoom window, the estimates of each adaptive run, and the
/// joint errors of every run as small multiples. Each run has its colour
/// ([`run_color`] of its place in the scenario) in every figure.
pub fn scenario_figures(rep: &ScenarioReport, mut f: impl FnMut(&str, &Figure)) {
    let n = rep.dof;
    let name = &rep.scenario.name;
    let color_of = |r: &RunResult| run_color(rep.results.iter().position(|x| std::ptr::eq(x, r)).unwrap_or(0));
    // The paper's figures compare TSM and adaptive TSM (the first run of each law: further
    // variants, such as the ablation's, are in the tables); other controllers go in their own.
    let paper: Vec<&RunResult> = ["tsm", "adaptive-tsm"]
        .iter()
        .filter_map(|law| rep.results.iter().find(|r| r.law == *law))
        .collect();
    let numbers = paper_figures(rep).filter(|_| paper.len() == 2);
    let main: Vec<&RunResult> = if paper.is_empty() {
        rep.results.iter().collect()
    } else {
        paper
    };
    let [z0, z1] = rep.scenario.outputs.zoom;
    let fallback = main.iter().find_map(|r| r.plots.zoom_fallback);
    let zoom_note = match fallback {
        Some([a, b]) => format!(
            ", last {} s of the run (it ended before the zoom window [{z0}, {z1}] s)",
            tick_label(b - a, 2)
        ),
        None => format!(", [{z0}, {z1}] s"),
    };
    let zoom_range = Some(fallback.map_or((z0, z1), |[a, b]| (a, b)));
    let events = &rep.payload_events;
    let labels = ["e_x [mm]", "e_y [mm]", "e_z [mm]", "e_α [deg]"];
    let zoom_panels = |label: &dyn Fn(usize) -> String, value: &dyn Fn(&RunResult, usize) -> Vec<f64>| -> Vec<Panel> {
        (0..n)
            .map(|i| {
                let mut p = Panel::new(
                    label(i),
                    main.iter()
                        .map(|r| Trace::Line {
                            name: r.label.as_str(),
                            color: color_of(r),
                            t: r.plots.zoom_t.as_slice(),
                            y: value(r, i),
                        })
                        .collect(),
                );
                p.vlines = events.clone();
                p
            })
            .collect()
    };
    let err_panels = zoom_panels(&|i| labels[i].to_string(), &|r, i| {
        r.plots.zoom_ex.iter().map(|v| v[i]).collect()
    });
    f(
        "cartesian-errors",
        &Figure {
            title: numbered(
                numbers.map(|x| x[0]),
                format!("{name}: Cartesian tracking errors (measured){zoom_note}"),
            ),
            panels: &err_panels,
            layout: Layout::Stack,
            x_range: zoom_range,
        },
    );
    let tau_panels = zoom_panels(&|i| format!("Γ{} [N·m]", i + 1), &|r, i| {
        r.plots.zoom_tau.iter().map(|v| v[i]).collect()
    });
    f(
        "torques",
        &Figure {
            title: numbered(numbers.map(|x| x[1]), format!("{name}: control inputs{zoom_note}")),
            panels: &tau_panels,
            layout: Layout::Stack,
            x_range: zoom_range,
        },
    );
    let whole = Some((0.0, rep.scenario.duration));
    let first_adaptive = main.iter().find(|r| r.law == "adaptive-tsm").map(|r| r.label.as_str());
    for r in rep.results.iter().filter(|r| !r.plots.slow_theta.is_empty()) {
        let env = &r.plots.slow_theta;
        let panels: Vec<Panel> = (0..4)
            .filter(|&j| {
                let first = env.get(0, j).0;
                (0..env.len()).any(|b| env.get(b, j) != (first, first))
            })
            .map(|j| {
                let (pname, unit) = (pkm_model::PARAM_NAMES[j], pkm_model::PARAM_UNITS[j]);
                let mut p = Panel::new(format!("{pname} [{unit}]"), vec![band(r, color_of(r), env, j)]);
                p.hlines.push((
                    format!("plant's equivalent {pname} = {:.5} {unit}", rep.plant_theta[j]),
                    rep.plant_theta[j],
                ));
                p
            })
            .collect();
        if !panels.is_empty() {
            let stem = format!("estimates-{}", crate::naming::slug(&r.label));
            let number = numbers
                .filter(|_| first_adaptive == Some(r.label.as_str()))
                .map(|x| x[2]);
            f(
                &stem,
                &Figure {
                    title: numbered(number, format!("{name}: estimated parameters, {}", r.label)),
                    panels: &panels,
                    layout: Layout::Stack,
                    x_range: whole,
                },
            );
        }
    }
    let eq_panels: Vec<Panel> = rep
        .results
        .iter()
        .flat_map(|r| (0..n).map(move |i| (r, i)))
        .map(|(r, i)| {
            Panel::new(
                format!("e_q{} [deg]", i + 1),
                vec![band(r, color_of(r), &r.plots.slow_eq, i)],
            )
        })
        .collect();
    f(
        "joint-errors",
        &Figure {
            title: format!("{name}: joint errors [deg], min/max of every control step per 10 ms"),
            panels: &eq_panels,
            layout: Layout::Grid {
                rows: rep.results.iter().map(|r| (r.label.clone(), color_of(r))).collect(),
                columns: (0..n).map(|i| format!("e_q{} [deg]", i + 1)).collect(),
            },
            x_range: whole,
        },
    );
}

/// Draws every figure of a scenario; returns `(title, file)` pairs for the report and the
/// files that could not be written.
pub fn draw_all(rep: &ScenarioReport) -> Figures {
    let mut out = Vec::new();
    let mut failures = Vec::new();
    scenario_figures(rep, |stem, fig| {
        save_figure(&rep.dir, stem, fig, &mut out, &mut failures)
    });
    (out, failures)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_have_the_precision_of_the_range_and_no_negative_zero() {
        // pick-and-place e_x is a few µm: the old labels read "0.0, 0.0, -0.0"
        let d = tick_decimals(-0.004, 0.006, 5);
        let labels: Vec<String> = [-0.004, -0.002, 0.0, 0.002, 0.004]
            .iter()
            .map(|v| tick_label(*v, d))
            .collect();
        let mut unique = labels.clone();
        unique.dedup();
        assert_eq!(unique.len(), labels.len(), "{labels:?}");
        assert_eq!(tick_label(-0.0, 3), "0.000");
        assert_eq!(tick_label(-0.00001, 2), "0.00");
        assert_eq!(tick_label(-0.5, 1), "-0.5");
        assert_eq!(tick_decimals(0.0, 1000.0, 5), 0);
        assert!(tick_decimals(0.01220, 0.01225, 5) >= 5);
        // a range of 1e-12 mm is written in scientific notation, not with 12 decimals
        let f = tick_formatter(-1e-12, 1e-12, 5);
        assert!(f(&5e-13).contains('e'), "{}", f(&5e-13));
        assert_eq!(tick_formatter(0.0, 5.0, 5)(&2.5), "2.5");
    }

    #[test]
    fn png_text_sits_on_one_baseline() {
        // plotters' bitmap text drew "1.5" as "1·5" (each glyph placed by its outline's top)
        if !font_available() {
            return;
        }
        let (w, h) = (90u32, 44u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        {
            let root = PngBackend(BitMapBackend::with_buffer(&mut rgb, (w, h))).into_drawing_area();
            root.fill(&WHITE).unwrap();
            root.draw(&Text::new(
                "1.5",
                (4, 6),
                ("sans-serif", 28.0).into_font().color(&BLACK),
            ))
            .unwrap();
            root.present().unwrap();
        }
        let ink = |x: u32, y: u32| rgb[((y * w + x) * 3) as usize] < 128;
        // the glyphs: runs of inked columns, with their top and bottom inked rows
        let mut glyphs: Vec<(u32, u32)> = Vec::new();
        let mut inside = false;
        for x in 0..w {
            let rows: Vec<u32> = (0..h).filter(|&y| ink(x, y)).collect();
            match (rows.first(), rows.last(), inside) {
                (Some(&t), Some(&b), false) => {
                    glyphs.push((t, b));
                    inside = true;
                }
                (Some(&t), Some(&b), true) => {
                    let g = glyphs.last_mut().unwrap();
                    *g = (g.0.min(t), g.1.max(b));
                }
                _ => inside = false,
            }
        }
        assert_eq!(glyphs.len(), 3, "{glyphs:?}");
        let (one, dot, five) = (glyphs[0], glyphs[1], glyphs[2]);
        assert!(
            one.1.abs_diff(dot.1) <= 1 && five.1.abs_diff(one.1) <= 1,
            "not on one baseline: {glyphs:?}"
        );
        assert!(dot.0 > (one.0 + one.1) / 2, "the period is raised: {glyphs:?}");
    }

    #[test]
    fn envelope_reduction_keeps_every_extreme() {
        // a 58 Hz sine sampled every 0.1 ms into 10 ms buckets, then merged: the band must
        // keep the full amplitude (sampling it at 100 Hz would alias it to 42 Hz)
        let mut env = Envelope::with_capacity(1, 1000);
        for k in 0..100_000 {
            let t = k as f64 * 1e-4;
            let bucket = (k - k % 100) as f64 * 1e-4;
            env.push(bucket, std::iter::once((2.0 * std::f64::consts::PI * 58.0 * t).sin()));
        }
        assert_eq!(env.len(), 1000);
        let (_, lo, hi) = reduce(&env, 0, 300, 1.0);
        assert!(lo.len() <= 300);
        for (a, b) in lo.iter().zip(hi.iter()) {
            assert!(*a < -0.95 && *b > 0.95, "band [{a}, {b}] lost the amplitude");
        }
    }
}
