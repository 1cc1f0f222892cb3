//! Colour renderings of disparity maps, as the thesis's figure 4.1: grey, HSV, JET and BONE,
//! with OpenCV's exact lookup tables (`colormap_tables.rs`, generated from OpenCV).
//!
//! A disparity `d` maps to index `round(255 * d / max_disp)` (clamped), so near things are
//! bright in grey and red in JET; pixels without a disparity are black.

#[path = "colormap_tables.rs"]
mod tables;

use crate::image::{FloatMap, Rgb};

/// A colour map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorMap {
    Jet,
    Gray,
    Hsv,
    Bone,
}

impl std::str::FromStr for ColorMap {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "jet" => Ok(ColorMap::Jet),
            "gray" | "grey" | "grayscale" => Ok(ColorMap::Gray),
            "hsv" => Ok(ColorMap::Hsv),
            "bone" => Ok(ColorMap::Bone),
            _ => Err(format!("unknown colour map {s:?} (jet, gray, hsv or bone)")),
        }
    }
}

impl ColorMap {
    /// Colour of index `i` (0..=255).
    #[inline]
    pub fn color(self, i: u8) -> [u8; 3] {
        match self {
            ColorMap::Jet => tables::JET[i as usize],
            ColorMap::Gray => [i, i, i],
            ColorMap::Hsv => tables::HSV[i as usize],
            ColorMap::Bone => tables::BONE[i as usize],
        }
    }
}

/// Renders `disp` into `out` (reshaped to its size): index `round(255 * d / max_disp)`,
/// black where there is no disparity.
pub fn render_disparity(disp: &FloatMap, max_disp: f32, map: ColorMap, out: &mut Rgb) {
    out.reshape(disp.width(), disp.height());
    let scale = 255.0 / max_disp.max(1e-6);
    for (o, &d) in out.data_mut().iter_mut().zip(disp.data()) {
        *o = if d.is_finite() && d >= 0.0 {
            map.color((d * scale).round().clamp(0.0, 255.0) as u8)
        } else {
            [0, 0, 0]
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_opencvs() {
        // JET runs from dark blue to dark red, BONE from black to white, HSV starts and ends
        // near red; grey is the identity.
        assert_eq!(ColorMap::Jet.color(0), [0, 0, 128]);
        assert_eq!(ColorMap::Jet.color(255), [128, 0, 0]);
        assert_eq!(ColorMap::Bone.color(0), [0, 0, 0]);
        assert_eq!(ColorMap::Bone.color(255), [255, 255, 255]);
        assert_eq!(ColorMap::Hsv.color(0), [255, 0, 0]);
        assert_eq!(ColorMap::Hsv.color(255), [255, 0, 0]);
        assert_eq!(ColorMap::Gray.color(77), [77, 77, 77]);
        // JET's middle is green-ish (cyan to yellow).
        let [r, g, b] = ColorMap::Jet.color(128);
        assert!(g > 200 && r < 160 && b < 160, "{r} {g} {b}");
    }

    #[test]
    fn render_scales_and_blanks_invalid() {
        let d = FloatMap::from_vec(3, 1, vec![0.0, 64.0, f32::INFINITY]).unwrap();
        let mut out = Rgb::default();
        render_disparity(&d, 64.0, ColorMap::Gray, &mut out);
        assert_eq!(out.data(), &[[0, 0, 0], [255, 255, 255], [0, 0, 0]]);
        render_disparity(&d, 64.0, ColorMap::Jet, &mut out);
        assert_eq!(out.get(1, 0), [128, 0, 0]);
        assert_eq!("BONE".parse::<ColorMap>().unwrap(), ColorMap::Bone);
        assert!("viridis".parse::<ColorMap>().is_err());
    }
}
