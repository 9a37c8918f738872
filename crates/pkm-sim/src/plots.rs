//! Figures in the style of the paper's Fig. 3-8, drawn with plotters as PNG and SVG:
//! Cartesian errors and torques on the zoom window, estimated parameters over the whole run,
//! joint errors over the whole run.
//!
//! Text needs a TrueType font: the first of a few usual system paths is loaded (DejaVu Sans,
//! Liberation Sans, …; `PKM_FONT` overrides). Without one, the figures are drawn without text
//! and the report says so.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::experiment::ScenarioReport;
use crate::output::write_atomic;
use crate::run::SimError;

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

/// One panel of a figure: a y-axis label and `(legend, times, values)` series.
pub struct Panel<'a> {
    /// The y-axis label.
    pub ylabel: String,
    /// The series drawn in the panel.
    pub series: Vec<(&'a str, &'a [f64], Vec<f64>)>,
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
        root.titled(title, ("sans-serif", 22)).map_err(|e| e.to_string())?
    } else {
        root
    };
    let areas = root.split_evenly((panels.len(), 1));
    for (pi, (area, panel)) in areas.iter().zip(panels.iter()).enumerate() {
        let (mut xmin, mut xmax, mut ymin, mut ymax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (_, t, y) in &panel.series {
            for (a, b) in t.iter().zip(y.iter()) {
                xmin = xmin.min(*a);
                xmax = xmax.max(*a);
                ymin = ymin.min(*b);
                ymax = ymax.max(*b);
            }
        }
        if !xmin.is_finite() || !ymin.is_finite() {
            continue;
        }
        if xmax <= xmin {
            xmax = xmin + 1.0;
        }
        let pad = ((ymax - ymin) * 0.08).max(1e-12);
        let (ymin, ymax) = (ymin - pad, ymax + pad);
        let mut cb = ChartBuilder::on(area);
        cb.margin(8);
        if text {
            cb.x_label_area_size(if pi + 1 == panels.len() { 36 } else { 20 })
                .y_label_area_size(70);
        }
        let mut chart = cb
            .build_cartesian_2d(xmin..xmax, ymin..ymax)
            .map_err(|e| e.to_string())?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.y_desc(panel.ylabel.as_str())
                .x_labels(6)
                .y_labels(5)
                .label_style(("sans-serif", 13));
            if pi + 1 == panels.len() {
                mesh.x_desc("Time [s]");
            }
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| e.to_string())?;
        for (si, (name, t, y)) in panel.series.iter().enumerate() {
            let color = COLORS[si % COLORS.len()];
            let s = chart
                .draw_series(LineSeries::new(
                    t.iter().copied().zip(y.iter().copied()),
                    color.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            if text && pi == 0 {
                s.label(*name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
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

/// Draws the panels one above the other as `dir/stem.png` and `.svg` (each written to a
/// temporary name, then renamed) and appends `(title, "stem.png")` to `out`.
pub fn save(
    dir: &Path,
    stem: &str,
    title: &str,
    panels: &[Panel],
    out: &mut Vec<(String, String)>,
) -> Result<(), SimError> {
    let text = font_available();
    let h = 180 * panels.len() as u32 + 60;
    let png = dir.join(format!("{stem}.png"));
    let tmp = dir.join(format!("{stem}.tmp.png"));
    {
        let root = BitMapBackend::new(&tmp, (900, h)).into_drawing_area();
        draw_panels(root, title, panels, text).map_err(|e| SimError::Other(format!("plot {stem}: {e}")))?;
    }
    std::fs::rename(&tmp, &png).map_err(|e| SimError::Io {
        path: png.display().to_string(),
        message: e.to_string(),
    })?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, h)).into_drawing_area();
        draw_panels(root, title, panels, text).map_err(|e| SimError::Other(format!("plot {stem}: {e}")))?;
    }
    write_atomic(&dir.join(format!("{stem}.svg")), svg.as_bytes())?;
    out.push((title.to_string(), format!("{stem}.png")));
    Ok(())
}

/// Draws every figure of a scenario; returns `(title, file)` pairs for the report.
pub fn draw_all(rep: &ScenarioReport) -> Result<Vec<(String, String)>, SimError> {
    let mut out = Vec::new();
    let n = rep.dof;
    let name = &rep.scenario.name;
    // The paper's figures compare TSM and adaptive TSM; other controllers go in their own.
    let paper: Vec<&crate::run::RunResult> = rep
        .results
        .iter()
        .filter(|r| r.law == "tsm" || r.law == "adaptive-tsm")
        .collect();
    let main: Vec<&crate::run::RunResult> = if paper.is_empty() {
        rep.results.iter().collect()
    } else {
        paper
    };
    let labels = ["e_x [mm]", "e_y [mm]", "e_z [mm]", "e_α [deg]"];
    let err_panels: Vec<Panel> = (0..n)
        .map(|i| Panel {
            ylabel: labels[i].to_string(),
            series: main
                .iter()
                .map(|r| {
                    (
                        r.label.as_str(),
                        r.plots.zoom_t.as_slice(),
                        r.plots.zoom_ex.iter().map(|v| v[i]).collect(),
                    )
                })
                .collect(),
        })
        .collect();
    save(
        &rep.dir,
        "cartesian-errors",
        &format!("{name}: Cartesian tracking errors (measured)"),
        &err_panels,
        &mut out,
    )?;
    let tau_panels: Vec<Panel> = (0..n)
        .map(|i| Panel {
            ylabel: format!("Γ{} [N·m]", i + 1),
            series: main
                .iter()
                .map(|r| {
                    (
                        r.label.as_str(),
                        r.plots.zoom_t.as_slice(),
                        r.plots.zoom_tau.iter().map(|v| v[i]).collect(),
                    )
                })
                .collect(),
        })
        .collect();
    save(
        &rep.dir,
        "torques",
        &format!("{name}: control inputs"),
        &tau_panels,
        &mut out,
    )?;
    for r in rep.results.iter().filter(|r| !r.plots.slow_theta.is_empty()) {
        let panels: Vec<Panel> = (0..4)
            .filter(|j| {
                let first = r.plots.slow_theta.first().map(|v| v[*j]);
                r.plots.slow_theta.iter().any(|v| Some(v[*j]) != first)
            })
            .map(|j| Panel {
                ylabel: format!("{} [{}]", pkm_model::PARAM_NAMES[j], pkm_model::PARAM_UNITS[j]),
                series: vec![(
                    r.label.as_str(),
                    r.plots.slow_t.as_slice(),
                    r.plots.slow_theta.iter().map(|v| v[j]).collect(),
                )],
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
            )?;
        }
    }
    let all: Vec<&crate::run::RunResult> = rep.results.iter().collect();
    let eq_panels: Vec<Panel> = (0..n)
        .map(|i| Panel {
            ylabel: format!("e_q{} [deg]", i + 1),
            series: all
                .iter()
                .map(|r| {
                    (
                        r.label.as_str(),
                        r.plots.slow_t.as_slice(),
                        r.plots.slow_eq.iter().map(|v| v[i]).collect(),
                    )
                })
                .collect(),
        })
        .collect();
    save(
        &rep.dir,
        "joint-errors",
        &format!("{name}: joint errors, all controllers (100 Hz)"),
        &eq_panels,
        &mut out,
    )?;
    Ok(out)
}
