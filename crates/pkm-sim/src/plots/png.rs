//! PNG output: the system font, a bitmap backend that lays text out glyph by glyph, and the
//! encoder.

use std::sync::OnceLock;

use plotters::prelude::*;

use crate::error::DrawError;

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
pub(crate) fn font() -> Option<&'static ab_glyph::FontRef<'static>> {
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
pub struct PngBackend<'a>(pub(crate) BitMapBackend<'a>);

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
    draw: impl FnOnce(DrawingArea<PngBackend, plotters::coord::Shift>) -> Result<(), DrawError>,
) -> Result<Vec<u8>, DrawError> {
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = PngBackend(BitMapBackend::with_buffer(&mut rgb, size)).into_drawing_area();
        draw(root)?;
    }
    encode_png(&rgb, size)
}

/// Encodes an RGB buffer of `w × h` pixels as PNG bytes.
pub fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, DrawError> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out).write_image(rgb, w, h, image::ColorType::Rgb8)?;
    Ok(out)
}
