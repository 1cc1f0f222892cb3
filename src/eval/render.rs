//! Drawing a confusion matrix as an image, in the style of the thesis's figures 5.4 and 5.6: a
//! heat-map grid (rows = true class, columns = predicted class) with the count in each cell, the
//! class names along both axes and the accuracy in a title line. Text uses the public-domain 8x8
//! bitmap font of the `font8x8` crate (MIT), scaled up.

use super::Confusion;
pub use crate::draw::draw_text;
use crate::draw::{fill_rect, text_width};
use crate::image::Rgb;

const CELL: usize = 140;
const SCALE: usize = 2;
const GLYPH: usize = 8 * SCALE;
const LEFT_MARGIN: usize = 14 * GLYPH;
const TOP_MARGIN: usize = 5 * GLYPH;
const PAD: usize = GLYPH;

const WHITE: [u8; 3] = [255, 255, 255];
const BLACK: [u8; 3] = [0, 0, 0];
const GRID: [u8; 3] = [90, 90, 90];

/// Colour of a cell holding fraction `t` (0..1) of its row: white to dark blue, like the
/// "Blues" map of the thesis's figures.
fn blues(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    [lerp(247.0, 8.0), lerp(251.0, 48.0), lerp(255.0, 107.0)]
}

/// The confusion matrix as an RGB image. Only the classes present (as truth or prediction) get a
/// row and a column, so three-class data gives the thesis's 3x3 layout. Each cell shows its count;
/// its shade is the count's share of its row (the class's recall on the diagonal).
pub fn confusion_image(c: &Confusion, title: &str) -> Rgb {
    let classes = c.classes_present();
    let k = classes.len().max(1);
    let width = LEFT_MARGIN + k * CELL + PAD * 2;
    let height = TOP_MARGIN + k * CELL + 4 * GLYPH + PAD;
    let mut img = Rgb::filled(width, height, WHITE);
    draw_text(&mut img, PAD, PAD / 2, title, SCALE, BLACK);
    let axis = "predicted";
    let gx0 = LEFT_MARGIN;
    let gy0 = TOP_MARGIN;
    draw_text(
        &mut img,
        gx0 + (k * CELL).saturating_sub(text_width(axis, SCALE)) / 2,
        gy0 + k * CELL + 2 * GLYPH + GLYPH / 2,
        axis,
        SCALE,
        BLACK,
    );
    draw_text(&mut img, PAD, gy0 - GLYPH - 4, "true", SCALE, BLACK);
    for (j, p) in classes.iter().enumerate() {
        let name = p.name();
        let x = gx0 + j * CELL + CELL.saturating_sub(text_width(name, SCALE)) / 2;
        draw_text(&mut img, x, gy0 + k * CELL + GLYPH / 2, name, SCALE, BLACK);
    }
    for (i, t) in classes.iter().enumerate() {
        let row_total: u64 = classes.iter().map(|p| c.counts[t.index()][p.index()]).sum();
        let y = gy0 + i * CELL;
        draw_text(
            &mut img,
            PAD,
            y + (CELL - GLYPH) / 2,
            t.name(),
            SCALE,
            BLACK,
        );
        for (j, p) in classes.iter().enumerate() {
            let n = c.counts[t.index()][p.index()];
            let share = if row_total > 0 {
                n as f64 / row_total as f64
            } else {
                0.0
            };
            let x = gx0 + j * CELL;
            fill_rect(&mut img, x, y, CELL, CELL, blues(share));
            let text = n.to_string();
            let ink = if share > 0.5 { WHITE } else { BLACK };
            let s = SCALE + 1;
            draw_text(
                &mut img,
                x + CELL.saturating_sub(text_width(&text, s)) / 2,
                y + (CELL - 8 * s) / 2,
                &text,
                s,
                ink,
            );
        }
    }
    // Grid lines.
    for i in 0..=k {
        fill_rect(&mut img, gx0, gy0 + i * CELL, k * CELL + 1, 1, GRID);
        fill_rect(&mut img, gx0 + i * CELL, gy0, 1, k * CELL + 1, GRID);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::Label;

    #[test]
    fn cells_are_shaded_by_row_share() {
        let mut c = Confusion::default();
        for _ in 0..9 {
            c.add(Label::Left, Label::Left);
        }
        c.add(Label::Left, Label::Right);
        for _ in 0..5 {
            c.add(Label::Right, Label::Right);
        }
        let img = confusion_image(&c, "test");
        // Two classes present: a 2x2 grid.
        assert_eq!(img.width(), LEFT_MARGIN + 2 * CELL + 2 * PAD);
        // The Left/Left cell (90 %) is dark, the Left/Right cell (10 %) light, Right/Left white.
        let at =
            |i: usize, j: usize| img.get(LEFT_MARGIN + j * CELL + 3, TOP_MARGIN + i * CELL + 3);
        assert!(at(0, 0)[0] < 60, "{:?}", at(0, 0));
        assert!(at(0, 1)[0] > 200, "{:?}", at(0, 1));
        assert_eq!(at(1, 0), blues(0.0));
        // The counts are drawn: the dark cell holds white ink, the light ones dark ink.
        let cell_has = |i: usize, j: usize, ink: [u8; 3]| {
            (0..CELL).any(|dy| {
                (0..CELL).any(|dx| {
                    img.get(LEFT_MARGIN + j * CELL + dx, TOP_MARGIN + i * CELL + dy) == ink
                })
            })
        };
        assert!(cell_has(0, 0, WHITE));
        assert!(cell_has(0, 1, BLACK));
        assert!(cell_has(1, 0, BLACK));
    }

    #[test]
    fn text_is_drawn_from_the_font() {
        let mut img = Rgb::filled(40, 10, WHITE);
        draw_text(&mut img, 0, 0, "17", 1, BLACK);
        let ink = img.data().iter().filter(|p| **p == BLACK).count();
        assert!(ink > 10);
        let mut blank = Rgb::filled(40, 10, WHITE);
        draw_text(&mut blank, 0, 0, "  ", 1, BLACK);
        assert!(blank.data().iter().all(|p| *p == WHITE));
    }
}
