//! Rendering a figure in memory as PNG and SVG and writing both atomically.

use std::path::Path;

use plotters::prelude::*;

use crate::error::{DrawError, SimError};
use crate::files::write_atomic;
use crate::plots::draw::{draw_figure, figure_size};
use crate::plots::figure::{Figure, Layout, Panel};
use crate::plots::png::{font_available, render_png_with};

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

fn render_png(fig: &Figure, size: (u32, u32), text: bool) -> Result<Vec<u8>, DrawError> {
    render_png_with(size, |root| draw_figure(root, fig, text))
}

fn render_svg(fig: &Figure, size: (u32, u32), text: bool) -> Result<String, DrawError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_figure(root, fig, text)?;
    }
    Ok(svg)
}
