//! Where a floor mask's pixels lie on the rig's frame, and the mask redrawn as that frame.
//!
//! The classifier, the mask geometry and the fusion all read a mask as the rig's **whole frame**
//! (4:3 for the product's LifeCams, at any resolution). Masks of another shape come in two kinds,
//! and they cannot be told apart from the pixels:
//!
//! - [`MaskLayout::Crop`]: a centred crop of the frame with square pixels, as a square camera or
//!   the thesis's advice (its figure 5.8: crop, do not squash) gives. The frame is rebuilt around
//!   it with the crop in its place and the missing sides **replicating the crop's edge** (the
//!   floor runs on as it leaves the crop): blank sides would read as walls on both hands.
//! - [`MaskLayout::Squash`]: the whole frame resized to another aspect, as `cv2.resize(mask,
//!   (101, 101))` gives. It is stretched back (bilinear, OpenCV's pixel-centre convention).
//!
//! [`MaskLayout::Auto`] takes a mask of the frame's aspect (within [`ASPECT_TOLERANCE`]) as the
//! frame and any other as a crop: a crop read as a squash lost more than the reverse. Measured on
//! test-v2's ground-truth masks made 101x101 (`models/README.md`, "Square masks"): `mask-fused`
//! 78.3 % read as they were before this module, 89.7 % rebuilt as a crop; squashed masks 83.35 %
//! before, 90.05 % stretched back; squashed masks read as crops 85.9 %, crops read as squashed
//! 82.65 %. (Whole frames: 91.0 %.)
//!
//! A photograph of another shape is fitted the same way before a segmenter reads it
//! ([`FrameFitter::fit_rgb`]), so that the segmenter sees the scale it was trained on and
//! its mask is the whole frame.
//!
//! [`FrameFitter`] keeps its buffers between masks: after the first mask of a size it does not
//! allocate (a mask read as the frame is passed through, not copied).

use crate::image::{Gray, Image, Rgb};
use crate::rig::Rig;

/// Largest relative difference of aspect ratios for [`MaskLayout::Auto`] to take a mask as the
/// whole frame (2 %: 101x76 and 135x101 are 4:3; 101x101 is not).
pub const ASPECT_TOLERANCE: f64 = 0.02;

/// How a mask's pixels map onto the rig's frame (`--layout` of `navcam eval`, `classify` and
/// `segment`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MaskLayout {
    /// The frame's aspect: the whole frame; any other: a crop.
    #[default]
    Auto,
    /// The whole frame at any size (taken as it is, whatever its aspect).
    Frame,
    /// A centred crop of the frame with square pixels.
    Crop,
    /// The whole frame resized to another aspect.
    Squash,
}

impl MaskLayout {
    pub const ALL: [MaskLayout; 4] = [
        MaskLayout::Auto,
        MaskLayout::Frame,
        MaskLayout::Crop,
        MaskLayout::Squash,
    ];

    pub fn name(self) -> &'static str {
        match self {
            MaskLayout::Auto => "auto",
            MaskLayout::Frame => "frame",
            MaskLayout::Crop => "crop",
            MaskLayout::Squash => "squash",
        }
    }

    pub fn from_name(s: &str) -> Option<MaskLayout> {
        MaskLayout::ALL.into_iter().find(|l| l.name() == s)
    }

    /// The layout a `width` x `height` mask is read with on a frame of `frame` (width, height):
    /// `Auto` resolved, the others as they are.
    pub fn resolve(self, width: usize, height: usize, frame: (usize, usize)) -> MaskLayout {
        match self {
            MaskLayout::Auto if same_aspect((width, height), frame) => MaskLayout::Frame,
            MaskLayout::Auto => MaskLayout::Crop,
            other => other,
        }
    }
}

impl std::str::FromStr for MaskLayout {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MaskLayout::from_name(s).ok_or_else(|| {
            let names: Vec<&str> = MaskLayout::ALL.iter().map(|l| l.name()).collect();
            format!("unknown layout {s:?}; expected one of {}", names.join(", "))
        })
    }
}

impl std::fmt::Display for MaskLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether `a` and `b` (width, height) have the same aspect within [`ASPECT_TOLERANCE`].
fn same_aspect(a: (usize, usize), b: (usize, usize)) -> bool {
    let (l, r) = ((a.0 * b.1) as f64, (a.1 * b.0) as f64);
    (l - r).abs() <= ASPECT_TOLERANCE * l.max(r)
}

/// The size of the frame a mask of `size` is part of (crop) or stretched from (squash): its
/// height kept when it is narrower than `frame`'s aspect, its width kept when it is wider.
fn frame_size(size: (usize, usize), frame: (usize, usize)) -> (usize, usize) {
    let (w, h) = size;
    if w * frame.1 <= h * frame.0 {
        (((h * frame.0) as f64 / frame.1 as f64).round() as usize, h)
    } else {
        (w, ((w * frame.1) as f64 / frame.0 as f64).round() as usize)
    }
}

/// A pixel [`FrameFitter`] can stretch: its channels as numbers (unused ones 0) and back,
/// rounded to nearest.
pub trait Pixel: Copy + Default {
    fn channels(self) -> [f64; 3];
    fn from_channels(c: [f64; 3]) -> Self;
}

impl Pixel for u8 {
    fn channels(self) -> [f64; 3] {
        [self as f64, 0.0, 0.0]
    }
    fn from_channels(c: [f64; 3]) -> u8 {
        c[0].round() as u8
    }
}

impl Pixel for [u8; 3] {
    fn channels(self) -> [f64; 3] {
        self.map(|v| v as f64)
    }
    fn from_channels(c: [f64; 3]) -> [u8; 3] {
        c.map(|v| v.round() as u8)
    }
}

/// Redraws masks (and the photographs a segmenter reads) as the rig's whole frame
/// ([`MaskLayout`]), with its buffers reused.
#[derive(Clone, Debug)]
pub struct FrameFitter {
    layout: MaskLayout,
    frame: (usize, usize),
    out: Gray,
    out_rgb: Rgb,
}

impl FrameFitter {
    /// A fitter for masks of `layout` on a frame of `frame_width` x `frame_height` (any
    /// resolution: only the aspect matters).
    pub fn new(layout: MaskLayout, frame_width: usize, frame_height: usize) -> FrameFitter {
        FrameFitter {
            layout,
            frame: (frame_width.max(1), frame_height.max(1)),
            out: Gray::default(),
            out_rgb: Rgb::default(),
        }
    }

    /// A fitter for `rig`'s frame.
    pub fn for_rig(layout: MaskLayout, rig: &Rig) -> FrameFitter {
        FrameFitter::new(layout, rig.width as usize, rig.height as usize)
    }

    /// The frame `mask` shows (`mask` itself when it is read as the frame, else the fitter's
    /// buffer) and the layout it was read with. An empty mask is returned as it is.
    pub fn fit<'a>(&'a mut self, mask: &'a Gray) -> (&'a Gray, MaskLayout) {
        fit_into(self.layout, self.frame, mask, &mut self.out)
    }

    /// As [`FrameFitter::fit`] for a photograph: the frame a segmenter should see, so that
    /// its mask is the whole frame's (a crop's missing sides are its edge colours carried out).
    pub fn fit_rgb<'a>(&'a mut self, image: &'a Rgb) -> (&'a Rgb, MaskLayout) {
        fit_into(self.layout, self.frame, image, &mut self.out_rgb)
    }

    /// The inverse of [`FrameFitter::fit`] for a mask of the frame an image of `size` was
    /// fitted to (with `layout`, as `fit` returned it): the part of `frame_mask` over the image
    /// (a crop's region; a squashed frame resized back, thresholded at 128), into `out`.
    pub fn unfit(frame_mask: &Gray, layout: MaskLayout, size: (usize, usize), out: &mut Gray) {
        let (w, h) = size;
        out.reshape(w, h);
        if frame_mask.size() == size {
            out.copy_from(frame_mask);
            return;
        }
        match layout {
            MaskLayout::Squash => {
                stretch(frame_mask, out);
                out.data_mut()
                    .iter_mut()
                    .for_each(|v| *v = if *v >= 128 { 255 } else { 0 });
            }
            _ => {
                // A crop: the frame holds the image in its middle.
                let (fw, fh) = frame_mask.size();
                let (x0, y0) = (fw.saturating_sub(w) / 2, fh.saturating_sub(h) / 2);
                for y in 0..h.min(fh) {
                    let row = &frame_mask.row(y0 + y)[x0..];
                    let n = w.min(row.len());
                    out.row_mut(y)[..n].copy_from_slice(&row[..n]);
                }
            }
        }
    }
}

/// [`FrameFitter::fit`] for any pixel type, into `out`.
fn fit_into<'a, T: Pixel>(
    layout: MaskLayout,
    frame: (usize, usize),
    img: &'a Image<T>,
    out: &'a mut Image<T>,
) -> (&'a Image<T>, MaskLayout) {
    let (w, h) = img.size();
    let layout = layout.resolve(w, h, frame);
    if w == 0 || h == 0 || layout == MaskLayout::Frame {
        return (img, layout);
    }
    let (fw, fh) = frame_size((w, h), frame);
    if (fw, fh) == (w, h) {
        return (img, layout);
    }
    out.reshape(fw, fh);
    match layout {
        MaskLayout::Crop => embed(img, out),
        _ => stretch(img, out),
    }
    (out, layout)
}

/// `src` centred in `dst` (at least as large in both directions), the margins replicating
/// `src`'s nearest edge pixel.
fn embed<T: Pixel>(src: &Image<T>, dst: &mut Image<T>) {
    let (w, h) = src.size();
    let (dw, dh) = dst.size();
    let (x0, y0) = ((dw - w) / 2, (dh - h) / 2);
    for y in 0..dh {
        let row = src.row(y.saturating_sub(y0).min(h - 1));
        let out = dst.row_mut(y);
        out[..x0].fill(row[0]);
        out[x0..x0 + w].copy_from_slice(row);
        out[x0 + w..].fill(row[w - 1]);
    }
}

/// Bilinear resize of the whole of `src` into `dst`'s size, sampling at pixel centres as
/// OpenCV's `INTER_LINEAR` does (`x_src = (x + 0.5) * w / dw - 0.5`, clamped to the image).
fn stretch<T: Pixel>(src: &Image<T>, dst: &mut Image<T>) {
    let (w, h) = src.size();
    let (dw, dh) = dst.size();
    let coord = |x: usize, n: usize, dn: usize| {
        let s = ((x as f64 + 0.5) * n as f64 / dn as f64 - 0.5).clamp(0.0, (n - 1) as f64);
        let i = (s as usize).min(n - 1);
        (i, (i + 1).min(n - 1), s - i as f64)
    };
    for y in 0..dh {
        let (y0, y1, fy) = coord(y, h, dh);
        let (a, b) = (src.row(y0), src.row(y1));
        for x in 0..dw {
            let (x0, x1, fx) = coord(x, w, dw);
            let (p, q, r, t) = (
                a[x0].channels(),
                a[x1].channels(),
                b[x0].channels(),
                b[x1].channels(),
            );
            let v = std::array::from_fn(|c| {
                (p[c] * (1.0 - fx) + q[c] * fx) * (1.0 - fy) + (r[c] * (1.0 - fx) + t[c] * fx) * fy
            });
            dst.set(x, y, T::from_channels(v));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4:3 frame whose floor (255) is the lower half and, to the right of column `wall`, nothing.
    fn frame(w: usize, h: usize, wall: usize) -> Gray {
        let mut g = Gray::new(w, h);
        for y in h / 2..h {
            for x in 0..wall.min(w) {
                g.set(x, y, 255);
            }
        }
        g
    }

    #[test]
    fn names_round_trip() {
        for l in MaskLayout::ALL {
            assert_eq!(MaskLayout::from_name(l.name()), Some(l));
        }
        assert_eq!(MaskLayout::from_name("letterbox"), None);
    }

    #[test]
    fn auto_takes_the_frames_aspect_as_the_frame_and_others_as_crops() {
        let f = (320, 240);
        assert_eq!(MaskLayout::Auto.resolve(320, 240, f), MaskLayout::Frame);
        assert_eq!(MaskLayout::Auto.resolve(135, 101, f), MaskLayout::Frame);
        assert_eq!(MaskLayout::Auto.resolve(101, 76, f), MaskLayout::Frame);
        assert_eq!(MaskLayout::Auto.resolve(101, 101, f), MaskLayout::Crop);
        assert_eq!(MaskLayout::Auto.resolve(640, 360, f), MaskLayout::Crop);
        assert_eq!(MaskLayout::Squash.resolve(320, 240, f), MaskLayout::Squash);
    }

    #[test]
    fn a_whole_frame_is_left_as_it_is() {
        let mut fit = FrameFitter::new(MaskLayout::Auto, 320, 240);
        let orig = frame(160, 120, 100);
        let (m, l) = fit.fit(&orig);
        assert_eq!(l, MaskLayout::Frame);
        assert_eq!(m, &orig);
        // Frame is taken at its word even for a square.
        let mut fit = FrameFitter::new(MaskLayout::Frame, 320, 240);
        let sq = frame(50, 50, 30);
        let (m, l) = fit.fit(&sq);
        assert_eq!(l, MaskLayout::Frame);
        assert_eq!(m, &sq);
    }

    #[test]
    fn a_crop_is_put_back_in_the_middle_of_its_frame_with_its_edges_carried_out() {
        // The centred 120x120 square of a 160x120 frame whose floor ends at column 110.
        let full = frame(160, 120, 110);
        let mut crop = Gray::new(120, 120);
        for y in 0..120 {
            crop.row_mut(y).copy_from_slice(&full.row(y)[20..140]);
        }
        let mut fit = FrameFitter::new(MaskLayout::Auto, 320, 240);
        let (crop, l) = fit.fit(&crop);
        assert_eq!(l, MaskLayout::Crop);
        assert_eq!(crop.size(), (160, 120));
        for y in 0..120 {
            // Inside the crop: the frame itself.
            assert_eq!(&crop.row(y)[20..140], &full.row(y)[20..140], "row {y}");
            // Left margin: the crop's left edge (floor in the lower half), right margin: its
            // right edge (no floor beyond the wall).
            let floor = if y >= 60 { 255 } else { 0 };
            assert!(crop.row(y)[..20].iter().all(|&v| v == floor), "row {y}");
            assert!(crop.row(y)[140..].iter().all(|&v| v == 0), "row {y}");
        }
    }

    #[test]
    fn photographs_are_fitted_like_masks() {
        let mut rgb = Rgb::filled(90, 90, [10, 20, 30]);
        rgb.set(0, 45, [200, 100, 50]);
        let mut fit = FrameFitter::new(MaskLayout::Auto, 4, 3);
        let (out, l) = fit.fit_rgb(&rgb);
        assert_eq!(l, MaskLayout::Crop);
        assert_eq!(out.size(), (120, 90));
        // The crop's left edge pixel is carried out to the frame's left edge.
        assert_eq!(out.get(0, 45), [200, 100, 50]);
        assert_eq!(out.get(15, 45), [200, 100, 50]);
        assert_eq!(out.get(16, 45), [10, 20, 30]);
        let mut fit = FrameFitter::new(MaskLayout::Squash, 4, 3);
        let (out, _) = fit.fit_rgb(&rgb);
        assert_eq!(out.size(), (120, 90));
        assert_eq!(out.get(60, 10), [10, 20, 30]);
    }

    #[test]
    fn unfit_takes_the_image_back_out_of_its_frame() {
        let mut img = Gray::new(90, 90);
        img.set(5, 7, 255);
        for layout in [MaskLayout::Crop, MaskLayout::Squash] {
            let mut fit = FrameFitter::new(layout, 4, 3);
            let (frame, l) = fit.fit(&img);
            assert_eq!(frame.size(), (120, 90));
            let frame = frame.clone();
            let mut back = Gray::default();
            FrameFitter::unfit(&frame, l, (90, 90), &mut back);
            assert_eq!(back.size(), (90, 90));
            if layout == MaskLayout::Crop {
                assert_eq!(back, img);
            } else {
                // A lone pixel blurs away when stretched and shrunk; a block survives.
                let mut block = Gray::new(90, 90);
                for y in 30..60 {
                    block.row_mut(y)[30..60].fill(255);
                }
                let frame = fit.fit(&block).0.clone();
                FrameFitter::unfit(&frame, l, (90, 90), &mut back);
                assert_eq!(back, block);
            }
        }
    }

    #[test]
    fn a_wide_crop_gets_rows_above_and_below() {
        let mut m = Gray::filled(160, 90, 255);
        m.set(0, 0, 7);
        let mut fit = FrameFitter::new(MaskLayout::Crop, 320, 240);
        let (m, _) = fit.fit(&m);
        assert_eq!(m.size(), (160, 120));
        // 15 rows above copy the first row.
        assert_eq!(m.get(0, 0), 7);
        assert_eq!(m.get(0, 15), 7);
        assert_eq!(m.get(0, 16), 255);
        assert_eq!(m.get(0, 119), 255);
    }

    #[test]
    fn a_squashed_frame_is_stretched_back() {
        let full = frame(160, 120, 110);
        // Squash it to 120x120 by nearest neighbour, then stretch back.
        let mut sq = Gray::new(120, 120);
        for y in 0..120 {
            for x in 0..120 {
                sq.set(x, y, full.get(x * 160 / 120, y));
            }
        }
        let mut fit = FrameFitter::new(MaskLayout::Squash, 320, 240);
        let (sq, l) = fit.fit(&sq);
        assert_eq!(l, MaskLayout::Squash);
        assert_eq!(sq.size(), (160, 120));
        // Away from the wall's edge the floor is back where it was.
        for y in 0..120 {
            for x in (0..105).chain(115..160) {
                assert_eq!(sq.get(x, y) >= 128, full.get(x, y) >= 128, "({x}, {y})");
            }
        }
    }
}
