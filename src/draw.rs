//! Small raster drawing helpers for reports, the dashboard and figures: text in the 8x8 bitmap
//! font of the `font8x8` crate (MIT), filled rectangles, thick lines, arrows and mask tints.
//! All draw into caller-owned images, clipped to their bounds, without allocating.

use crate::image::{Gray, Rgb};
use font8x8::{BASIC_FONTS, UnicodeFonts};

/// Width in pixels of `text` at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * 8 * scale
}

/// Draws `text` with its top-left corner at `(x, y)`, clipped to the image.
pub fn draw_text(img: &mut Rgb, x: usize, y: usize, text: &str, scale: usize, colour: [u8; 3]) {
    let (w, h) = img.size();
    for (k, ch) in text.chars().enumerate() {
        let glyph = BASIC_FONTS.get(ch).or_else(|| BASIC_FONTS.get('?'));
        let Some(rows) = glyph else { continue };
        let gx = x + k * 8 * scale;
        if gx >= w {
            break;
        }
        for (r, bits) in rows.iter().enumerate() {
            for c in 0..8 {
                if bits & (1 << c) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (px, py) = (gx + c * scale + dx, y + r * scale + dy);
                        if px < w && py < h {
                            img.set(px, py, colour);
                        }
                    }
                }
            }
        }
    }
}

/// Fills the rectangle `(x0, y0, w, h)`, clipped.
pub fn fill_rect(img: &mut Rgb, x0: usize, y0: usize, w: usize, h: usize, colour: [u8; 3]) {
    let (iw, ih) = img.size();
    for y in y0..(y0 + h).min(ih) {
        for x in x0..(x0 + w).min(iw) {
            img.set(x, y, colour);
        }
    }
}

/// A line of `thickness` pixels from `a` to `b` (coordinates may lie outside the image).
pub fn draw_line(img: &mut Rgb, a: (f32, f32), b: (f32, f32), thickness: f32, colour: [u8; 3]) {
    let (w, h) = img.size();
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt().max(1e-3);
    let steps = (len * 2.0).ceil() as usize;
    let r = (thickness / 2.0).max(0.5);
    let ri = r.ceil() as i32;
    for s in 0..=steps {
        let t = s as f32 / steps as f32;
        let (cx, cy) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f32) > r * r {
                    continue;
                }
                let (x, y) = (cx.round() as i32 + dx, cy.round() as i32 + dy);
                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                    img.set(x as usize, y as usize, colour);
                }
            }
        }
    }
}

/// An arrow from `from` pointing `heading_deg` away from straight up (positive = to the left,
/// as robot headings), `len` pixels long.
pub fn draw_heading_arrow(
    img: &mut Rgb,
    from: (f32, f32),
    heading_deg: f32,
    len: f32,
    colour: [u8; 3],
) {
    let th = heading_deg.to_radians();
    let dir = (-th.sin(), -th.cos());
    let tip = (from.0 + dir.0 * len, from.1 + dir.1 * len);
    draw_line(img, from, tip, 5.0, colour);
    for side in [-1.0f32, 1.0] {
        let a = th + side * 0.5;
        let back = (-(-a.sin()), -(-a.cos()));
        let end = (tip.0 + back.0 * len * 0.3, tip.1 + back.1 * len * 0.3);
        draw_line(img, tip, end, 5.0, colour);
    }
}

/// Tints the pixels of `img` where `mask > 127` towards `colour` by `alpha` (0..1).
pub fn tint_mask(img: &mut Rgb, mask: &Gray, colour: [u8; 3], alpha: f32) {
    let a = alpha.clamp(0.0, 1.0);
    for (p, &m) in img.data_mut().iter_mut().zip(mask.data()) {
        if m > 127 {
            for c in 0..3 {
                p[c] = (p[c] as f32 * (1.0 - a) + colour[c] as f32 * a).round() as u8;
            }
        }
    }
}

/// Copies `src` into `dst` with its top-left corner at `(x0, y0)`, clipped.
pub fn blit(dst: &mut Rgb, src: &Rgb, x0: usize, y0: usize) {
    let (dw, dh) = dst.size();
    for y in 0..src.height() {
        if y0 + y >= dh {
            break;
        }
        let n = src.width().min(dw.saturating_sub(x0));
        dst.row_mut(y0 + y)[x0..x0 + n].copy_from_slice(&src.row(y)[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_shapes_draw_inside_the_image() {
        let mut img = Rgb::new(64, 32);
        draw_text(&mut img, 2, 2, "Hi", 1, [255, 0, 0]);
        assert!(img.data().contains(&[255, 0, 0]));
        // Clipping: nothing panics off the edges.
        draw_text(&mut img, 60, 30, "clipped", 2, [1, 2, 3]);
        draw_line(&mut img, (-10.0, -10.0), (100.0, 50.0), 3.0, [0, 255, 0]);
        draw_heading_arrow(&mut img, (32.0, 31.0), 30.0, 20.0, [0, 0, 255]);
        // A left heading leans the arrow to the left of its foot.
        let blue_x: Vec<usize> = (0..64)
            .flat_map(|x| (0..20).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get(x, y) == [0, 0, 255])
            .map(|(x, _)| x)
            .collect();
        assert!(!blue_x.is_empty());
        assert!(blue_x.iter().sum::<usize>() / blue_x.len() < 32);
        assert_eq!(text_width("abc", 2), 48);
    }

    #[test]
    fn tint_and_blit() {
        let mut img = Rgb::filled(4, 1, [100, 100, 100]);
        let mask = Gray::from_vec(4, 1, vec![0, 255, 0, 255]).unwrap();
        tint_mask(&mut img, &mask, [0, 200, 0], 0.5);
        assert_eq!(img.get(0, 0), [100, 100, 100]);
        assert_eq!(img.get(1, 0), [50, 150, 50]);
        let mut big = Rgb::new(6, 2);
        blit(&mut big, &img, 4, 1);
        assert_eq!(big.get(4, 1), [100, 100, 100]);
        assert_eq!(big.get(5, 1), [50, 150, 50]);
    }
}
