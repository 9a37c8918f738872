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

mod draw;
mod figure;
mod png;
mod save;
mod scenario;
#[cfg(test)]
mod tests;

pub use crate::palette::{run_color, run_color_hex};
pub use crate::plots::draw::{draw_legend, legend_width};
pub use crate::plots::figure::{
    tick_decimals, tick_formatter, tick_label, Figure, KeyStyle, Layout, LegendEntry, Panel, Trace,
};
pub use crate::plots::png::{encode_png, font_available, render_png_with, PngBackend};
pub use crate::plots::save::{save, save_figure};
pub use crate::plots::scenario::{draw_all, paper_figures, scenario_figures, Figures};
