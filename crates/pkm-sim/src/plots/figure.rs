//! What a figure is: traces, panels, the layout of panels, legends and tick labels.

use plotters::prelude::*;

use crate::palette::run_color;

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

    pub(crate) fn color(&self) -> RGBColor {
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

pub(crate) const PICKED: RGBColor = RGBColor(0, 150, 0);
pub(crate) const DROPPED: RGBColor = RGBColor(200, 100, 0);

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
    pub(crate) fn x_extent(&self) -> Option<(f64, f64)> {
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
    pub(crate) fn y_extent(&self) -> Option<(f64, f64)> {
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
