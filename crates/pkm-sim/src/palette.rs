//! The colour of each run, the same in every figure, the replay and the study charts.

use plotters::style::RGBColor;

/// The first colours of the run palette (a qualitative palette of ten hues of similar weight,
/// readable on white and on the replay's dark background).
const BASE_PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of run `i` (its place in the scenario, 0-based): the same in every figure of a
/// scenario, its replay and the study charts. Ten fixed hues, then hues spaced by the golden
/// angle at alternating lightness, so that no two runs share a colour.
pub fn run_color(i: usize) -> RGBColor {
    if let Some(c) = BASE_PALETTE.get(i) {
        return *c;
    }
    let k = (i - BASE_PALETTE.len()) as f64;
    let hue = (15.0 + 137.507_764 * k).rem_euclid(360.0);
    let light = if i.is_multiple_of(2) { 0.40 } else { 0.60 };
    hsl(hue, 0.70, light)
}

/// [`run_color`] as `#rrggbb`.
pub fn run_color_hex(i: usize) -> String {
    let c = run_color(i);
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

fn hsl(h: f64, s: f64, l: f64) -> RGBColor {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h / 60.0;
    let x = c * (1.0 - (hp.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let u = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(u(r), u(g), u(b))
}
