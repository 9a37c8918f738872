//! Unit tests of the figures.
use plotters::prelude::*;

use super::*;
use crate::plots::scenario::reduce;
use crate::run::Envelope;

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
        env.push(bucket, &[(2.0 * std::f64::consts::PI * 58.0 * t).sin()]);
    }
    assert_eq!(env.len(), 1000);
    let (_, lo, hi) = reduce(&env, 0, 300, 1.0);
    assert!(lo.len() <= 300);
    for (a, b) in lo.iter().zip(hi.iter()) {
        assert!(*a < -0.95 && *b > 0.95, "band [{a}, {b}] lost the amplitude");
    }
}
