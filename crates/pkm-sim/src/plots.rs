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
//! * Each file is rendered in memory and written atomically; a failed write is reported with
//!   the OS error in words and does not stop the other figures.
//!
//! Text needs a TrueType font: the first of a few usual system paths is loaded (DejaVu Sans,
//! Liberation Sans, …; `PKM_FONT` overrides). Without one, the figures are drawn without text
//! and the report says so.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::experiment::ScenarioReport;
use crate::output::write_atomic;
use crate::run::{Envelope, RunResult, SimError};

const FONT_PATHS: [&str; 6] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a system font once; true if text can be drawn.
pub fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let mut paths: Vec<String> = Vec::new();
        if let Ok(p) = std::env::var("PKM_FONT") {
            paths.push(p);
        }
        paths.extend(FONT_PATHS.iter().map(|s| s.to_string()));
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One trace of a panel.
pub enum Trace<'a> {
    /// Samples joined by a line.
    Line {
        /// Legend.
        name: &'a str,
        /// Times.
        t: &'a [f64],
        /// Values.
        y: Vec<f64>,
    },
    /// A min/max envelope.
    Band {
        /// Legend.
        name: &'a str,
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

/// One panel of a figure (panels are stacked, sharing the time axis).
pub struct Panel<'a> {
    /// The y-axis label.
    pub ylabel: String,
    /// The traces drawn in the panel.
    pub series: Vec<Trace<'a>>,
    /// Horizontal reference lines: (legend, value).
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

    /// A panel of lines `(legend, t, y)`.
    pub fn lines(ylabel: String, lines: Vec<(&'a str, &'a [f64], Vec<f64>)>) -> Self {
        Self::new(
            ylabel,
            lines
                .into_iter()
                .map(|(name, t, y)| Trace::Line { name, t, y })
                .collect(),
        )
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

fn draw_panels<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    panels: &[Panel],
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = if text {
        let size = if title.chars().count() > 80 { 15 } else { 20 };
        root.titled(title, ("sans-serif", size)).map_err(|e| e.to_string())?
    } else {
        root
    };
    let areas = root.split_evenly((panels.len(), 1));
    for (pi, (area, panel)) in areas.iter().zip(panels.iter()).enumerate() {
        let (mut xmin, mut xmax, mut ymin, mut ymax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for tr in &panel.series {
            for (a, b) in tr.points() {
                if a.is_finite() && b.is_finite() {
                    xmin = xmin.min(a);
                    xmax = xmax.max(a);
                    ymin = ymin.min(b);
                    ymax = ymax.max(b);
                }
            }
        }
        if !xmin.is_finite() || !ymin.is_finite() {
            continue;
        }
        for (_, v) in &panel.hlines {
            ymin = ymin.min(*v);
            ymax = ymax.max(*v);
        }
        if xmax <= xmin {
            xmax = xmin + 1.0;
        }
        let pad = ((ymax - ymin) * 0.08).max(1e-12 * ymax.abs().max(1.0));
        let (ymin, ymax) = (ymin - pad, ymax + pad);
        let mut cb = ChartBuilder::on(area);
        cb.margin(8);
        if text {
            cb.x_label_area_size(if pi + 1 == panels.len() { 36 } else { 20 })
                .y_label_area_size(78);
        }
        let mut chart = cb
            .build_cartesian_2d(xmin..xmax, ymin..ymax)
            .map_err(|e| e.to_string())?;
        let yfmt = tick_formatter(ymin, ymax, 5);
        let xfmt = tick_formatter(xmin, xmax, 6);
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.y_desc(panel.ylabel.as_str())
                .x_labels(6)
                .y_labels(5)
                .y_label_formatter(&yfmt)
                .x_label_formatter(&xfmt)
                .label_style(("sans-serif", 13));
            if pi + 1 == panels.len() {
                mesh.x_desc("Time [s]");
            }
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| e.to_string())?;
        for (si, tr) in panel.series.iter().enumerate() {
            let color = COLORS[si % COLORS.len()];
            let s = match tr {
                Trace::Line { t, y, .. } => chart
                    .draw_series(LineSeries::new(
                        t.iter().copied().zip(y.iter().copied()),
                        color.stroke_width(1),
                    ))
                    .map_err(|e| e.to_string())?,
                Trace::Band { t, lo, hi, .. } => {
                    let mut poly: Vec<(f64, f64)> = t.iter().copied().zip(hi.iter().copied()).collect();
                    poly.extend(t.iter().copied().zip(lo.iter().copied()).rev());
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, color.mix(0.3).filled())))
                        .map_err(|e| e.to_string())?;
                    chart
                        .draw_series(LineSeries::new(
                            t.iter().copied().zip(lo.iter().copied()),
                            color.stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?;
                    chart
                        .draw_series(LineSeries::new(
                            t.iter().copied().zip(hi.iter().copied()),
                            color.stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?
                }
            };
            if text && pi == 0 {
                s.label(tr.name())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            }
        }
        for (hi, (name, v)) in panel.hlines.iter().enumerate() {
            let s = chart
                .draw_series(DashedLineSeries::new(
                    [(xmin, *v), (xmax, *v)],
                    6,
                    4,
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            if text && hi == 0 {
                s.label(name.as_str())
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(1)));
            }
        }
        let mut labelled = [false; 2];
        for (t, picked) in &panel.vlines {
            if *t < xmin || *t > xmax {
                continue;
            }
            let color = if *picked {
                RGBColor(0, 150, 0)
            } else {
                RGBColor(200, 100, 0)
            };
            let s = chart
                .draw_series(DashedLineSeries::new(
                    [(*t, ymin), (*t, ymax)],
                    4,
                    3,
                    color.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            let k = usize::from(!*picked);
            if text && pi == 0 && !labelled[k] {
                labelled[k] = true;
                s.label(if *picked { "payload picked" } else { "payload dropped" })
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(1)));
            }
        }
        if text && pi == 0 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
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

/// Draws a figure as PNG and SVG into `dir` (each rendered in memory and written
/// atomically); pushes `(title, png file)` on success and the failures as `(path, error in
/// words)`.
pub fn save(
    dir: &Path,
    stem: &str,
    title: &str,
    panels: &[Panel],
    out: &mut Vec<(String, String)>,
    failures: &mut Vec<(String, String)>,
) {
    let text = font_available();
    let size = (900u32, 180 * panels.len() as u32 + 60);
    let png = dir.join(format!("{stem}.png"));
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    let drawn = {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw_panels(root, title, panels, text)
    };
    let png_ok = match drawn.and_then(|()| encode_png(&rgb, size)) {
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
    let mut svg = String::new();
    let drawn = {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_panels(root, title, panels, text)
    };
    let svg_path = dir.join(format!("{stem}.svg"));
    match drawn {
        Ok(()) => {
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
        out.push((title.to_string(), format!("{stem}.png")));
    }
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

fn band<'a>(r: &'a RunResult, env: &Envelope, j: usize, scale: f64) -> Trace<'a> {
    let (t, lo, hi) = reduce(env, j, ENVELOPE_POINTS, scale);
    Trace::Band {
        name: r.label.as_str(),
        t,
        lo,
        hi,
    }
}

/// `(title, file)` of each figure drawn, and `(path, error in words)` of each that failed.
pub type Figures = (Vec<(String, String)>, Vec<(String, String)>);

/// Draws every figure of a scenario; returns `(title, file)` pairs for the report and the
/// files that could not be written.
pub fn draw_all(rep: &ScenarioReport) -> Figures {
    let mut out = Vec::new();
    let mut failures = Vec::new();
    let n = rep.dof;
    let name = &rep.scenario.name;
    // The paper's figures compare TSM and adaptive TSM (the first run of each law: further
    // variants, such as the ablation's, are in the tables); other controllers go in their own.
    let paper: Vec<&RunResult> = ["tsm", "adaptive-tsm"]
        .iter()
        .filter_map(|law| rep.results.iter().find(|r| r.law == *law))
        .collect();
    let main: Vec<&RunResult> = if paper.is_empty() {
        rep.results.iter().collect()
    } else {
        paper
    };
    let [z0, z1] = rep.scenario.outputs.zoom;
    let zoom_note = match main.iter().find_map(|r| r.plots.zoom_fallback) {
        Some([a, b]) => format!(
            ", last {} s of the run (it ended before the zoom window [{z0}, {z1}] s)",
            tick_label(b - a, 2)
        ),
        None => format!(", [{z0}, {z1}] s"),
    };
    let events = &rep.payload_events;
    let labels = ["e_x [mm]", "e_y [mm]", "e_z [mm]", "e_α [deg]"];
    let err_panels: Vec<Panel> = (0..n)
        .map(|i| {
            let mut p = Panel::new(
                labels[i].to_string(),
                main.iter()
                    .map(|r| Trace::Line {
                        name: r.label.as_str(),
                        t: r.plots.zoom_t.as_slice(),
                        y: r.plots.zoom_ex.iter().map(|v| v[i]).collect(),
                    })
                    .collect(),
            );
            p.vlines = events.clone();
            p
        })
        .collect();
    save(
        &rep.dir,
        "cartesian-errors",
        &format!("{name}: Cartesian tracking errors (measured){zoom_note}"),
        &err_panels,
        &mut out,
        &mut failures,
    );
    let tau_panels: Vec<Panel> = (0..n)
        .map(|i| {
            let mut p = Panel::new(
                format!("Γ{} [N·m]", i + 1),
                main.iter()
                    .map(|r| Trace::Line {
                        name: r.label.as_str(),
                        t: r.plots.zoom_t.as_slice(),
                        y: r.plots.zoom_tau.iter().map(|v| v[i]).collect(),
                    })
                    .collect(),
            );
            p.vlines = events.clone();
            p
        })
        .collect();
    save(
        &rep.dir,
        "torques",
        &format!("{name}: control inputs{zoom_note}"),
        &tau_panels,
        &mut out,
        &mut failures,
    );
    for r in rep.results.iter().filter(|r| !r.plots.slow_theta.is_empty()) {
        let env = &r.plots.slow_theta;
        let panels: Vec<Panel> = (0..4)
            .filter(|&j| {
                let first = env.get(0, j).0;
                (0..env.len()).any(|b| env.get(b, j) != (first, first))
            })
            .map(|j| {
                let mut p = Panel::new(
                    format!("{} [{}]", pkm_model::PARAM_NAMES[j], pkm_model::PARAM_UNITS[j]),
                    vec![band(r, env, j, 1.0)],
                );
                p.hlines.push((
                    format!("plant's equivalent value {:.5}", rep.plant_theta[j]),
                    rep.plant_theta[j],
                ));
                p
            })
            .collect();
        if !panels.is_empty() {
            let stem = format!("estimates-{}", crate::output::slug(&r.label));
            save(
                &rep.dir,
                &stem,
                &format!("{name}: estimated parameters, {}", r.label),
                &panels,
                &mut out,
                &mut failures,
            );
        }
    }
    let eq_panels: Vec<Panel> = (0..n)
        .map(|i| {
            Panel::new(
                format!("e_q{} [deg]", i + 1),
                rep.results.iter().map(|r| band(r, &r.plots.slow_eq, i, 1.0)).collect(),
            )
        })
        .collect();
    save(
        &rep.dir,
        "joint-errors",
        &format!("{name}: joint errors, all controllers (min/max of every control step per 10 ms)"),
        &eq_panels,
        &mut out,
        &mut failures,
    );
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
