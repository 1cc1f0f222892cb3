//! The agent's view of one frame, as a picture: the left image with the classifier's floor
//! mask tinted green and the chosen heading as an arrow, the disparity in JET beside it, and a
//! text strip with the decision, its reason, the probabilities and the stage timings. The
//! demo report and the dashboard draw the same picture.
//!
//! [`ViewComposer`] owns the canvas and every scratch buffer; [`ViewComposer::compose`] only
//! writes into them (text is formatted into fixed-capacity strings), so a live viewer costs no
//! per-frame allocation.

use super::perceive::{Perceiver, StageTimings};
use crate::decide::{Action, Decision, Reason};
use crate::draw::{blit, draw_heading_arrow, draw_text, fill_rect, tint_mask};
use crate::image::{Gray, Rgb};
use crate::stereo::colormap::{ColorMap, render_disparity};
use core::fmt::Write;

const STRIP_LINES: usize = 4;
const LINE_H: usize = 11;
const GREEN: [u8; 3] = [40, 220, 60];
const RED: [u8; 3] = [235, 40, 40];
const ORANGE: [u8; 3] = [255, 160, 0];
const WHITE: [u8; 3] = [255, 255, 255];
const GREY: [u8; 3] = [180, 180, 180];

/// Composes the per-frame view picture into a canvas allocated once.
pub struct ViewComposer {
    w: usize,
    h: usize,
    canvas: Rgb,
    panel: Rgb,
    /// The disparity when stereo runs at half size.
    small: Rgb,
}

impl ViewComposer {
    /// A composer for `width` x `height` frames: the canvas is `2 * width` wide.
    pub fn new(width: usize, height: usize) -> Self {
        ViewComposer {
            w: width,
            h: height,
            canvas: Rgb::new(2 * width, height + STRIP_LINES * LINE_H + 6),
            panel: Rgb::new(width, height),
            small: Rgb::new(width / 2, height / 2),
        }
    }

    /// The last composed picture.
    pub fn canvas(&self) -> &Rgb {
        &self.canvas
    }

    /// Draws frame `seq`: `left` as captured, the perceiver's mask and disparity of that
    /// frame, and `decision`.
    pub fn compose(
        &mut self,
        seq: u64,
        left: &Rgb,
        perceiver: &Perceiver,
        decision: &Decision,
        timings: &StageTimings,
        e2e_ms: f32,
    ) -> &Rgb {
        let (w, h) = (self.w, self.h);
        self.canvas.fill([20, 20, 20]);
        // Left panel: image + floor mask + heading.
        if left.size() == (w, h) {
            self.panel.copy_from(left);
        } else {
            self.panel.fill([0, 0, 0]);
        }
        let mask: &Gray = perceiver.mask();
        if mask.size() == (w, h) {
            tint_mask(&mut self.panel, mask, GREEN, 0.35);
        }
        let foot = (w as f32 / 2.0, h as f32 - 4.0);
        match decision.action {
            Action::Move(m) => {
                let len =
                    (h as f32 * 0.25) + (h as f32 * 0.35) * (m.forward_mm as f32 / 600.0).min(1.0);
                draw_heading_arrow(&mut self.panel, foot, m.turn_deg as f32, len, GREEN);
            }
            Action::Stop { then_turn_deg } => {
                let colour = if matches!(decision.reason, Reason::Fault(_)) {
                    ORANGE
                } else {
                    RED
                };
                if let Some(t) = then_turn_deg {
                    draw_heading_arrow(&mut self.panel, foot, t as f32, h as f32 * 0.2, colour);
                }
                let bw = 4 * 8 * 3 + 12;
                fill_rect(&mut self.panel, w / 2 - bw / 2, 8, bw, 8 * 3 + 10, colour);
                draw_text(&mut self.panel, w / 2 - bw / 2 + 6, 13, "STOP", 3, WHITE);
            }
        }
        blit(&mut self.canvas, &self.panel, 0, 0);
        // Right panel: disparity.
        let disp = perceiver.disparity();
        let range = perceiver.max_disp() as f32 / 2.0;
        if disp.size() == (w, h) {
            render_disparity(disp, range, ColorMap::Jet, &mut self.panel);
        } else if disp.size() == self.small.size() {
            render_disparity(disp, range, ColorMap::Jet, &mut self.small);
            let sw = self.small.width();
            for y in 0..h {
                let src = self.small.row((y / 2).min(self.small.height() - 1));
                for (x, p) in self.panel.row_mut(y).iter_mut().enumerate() {
                    *p = src[(x / 2).min(sw - 1)];
                }
            }
        } else {
            self.panel.fill([0, 0, 0]);
        }
        blit(&mut self.canvas, &self.panel, w, 0);
        // Text strip.
        let y0 = h + 4;
        let mut line: heapless::String<160> = heapless::String::new();
        let colour = match decision.action {
            Action::Move(_) => GREEN,
            Action::Stop { .. } if matches!(decision.reason, Reason::Fault(_)) => ORANGE,
            Action::Stop { .. } => RED,
        };
        let _ = match decision.action {
            Action::Move(m) => write!(
                line,
                "#{seq}  MOVE turn {:+} deg, {} mm",
                m.turn_deg, m.forward_mm
            ),
            Action::Stop {
                then_turn_deg: Some(t),
            } => write!(line, "#{seq}  STOP, then turn {t:+} deg"),
            Action::Stop {
                then_turn_deg: None,
            } => write!(line, "#{seq}  STOP"),
        };
        draw_text(&mut self.canvas, 4, y0, &line, 1, colour);
        line.clear();
        let _ = write!(line, "why: {}", decision.reason);
        draw_text(&mut self.canvas, 4, y0 + LINE_H, &line, 1, WHITE);
        line.clear();
        match perceiver.probs() {
            Some(p) => {
                let _ = write!(
                    line,
                    "classifier L {:.2} S {:.2} R {:.2} B {:.2}",
                    p[0], p[1], p[2], p[3]
                );
            }
            None => {
                let _ = write!(line, "classifier: none");
            }
        }
        match perceiver.stereo_view() {
            Some(v) => {
                let _ = write!(
                    line,
                    " | stereo matched {:.0}%",
                    perceiver.matched_fraction() * 100.0
                );
                let _ = match v.nearest_m {
                    Some(d) => write!(line, ", nearest {d:.2} m"),
                    None => write!(line, ", path clear"),
                };
            }
            None => {
                let _ = write!(line, " | stereo: unusable");
            }
        }
        draw_text(&mut self.canvas, 4, y0 + 2 * LINE_H, &line, 1, GREY);
        line.clear();
        let ms = |d: std::time::Duration| d.as_secs_f32() * 1e3;
        let _ = write!(
            line,
            "ms: rectify {:.1} stereo {:.1} segment {:.1} classify {:.1} | e2e {:.1}",
            ms(timings.rectify),
            ms(timings.stereo),
            ms(timings.segment),
            ms(timings.classify),
            e2e_ms
        );
        draw_text(&mut self.canvas, 4, y0 + 3 * LINE_H, &line, 1, GREY);
        &self.canvas
    }
}
