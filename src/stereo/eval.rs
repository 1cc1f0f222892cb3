//! Middlebury-style disparity scores against ground truth: bad-N (the share of pixels with
//! known ground truth whose disparity is off by more than N px, **counting pixels without a
//! disparity as errors**), density and mean absolute error.

use crate::image::FloatMap;
use crate::imageio::ImageIoError;
use serde::Serialize;
use std::path::Path;

/// Reads a disparity map stored as a 16-bit grey PNG with `value = round(d * 256)` and 0 for
/// unknown (the KITTI convention; `deploy/stereo/pfm_to_png16.py` writes it).
pub fn read_disparity_png16(path: &Path) -> Result<FloatMap, ImageIoError> {
    let bytes = std::fs::read(path).map_err(|source| ImageIoError::Io {
        path: path.to_owned(),
        source,
    })?;
    let img = crate::imageio::decode_bytes(&bytes).map_err(|reason| ImageIoError::Decode {
        path: path.to_owned(),
        reason,
    })?;
    let img = match img {
        image::DynamicImage::ImageLuma16(i) => i,
        other => {
            return Err(ImageIoError::Decode {
                path: path.to_owned(),
                reason: format!("expected a 16-bit grey PNG, found {:?}", other.color()),
            });
        }
    };
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .into_iter()
        .map(|v| {
            if v == 0 {
                f32::INFINITY
            } else {
                v as f32 / 256.0
            }
        })
        .collect();
    FloatMap::from_vec(w as usize, h as usize, data).map_err(|e| ImageIoError::Decode {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

/// Scores of one disparity map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Scores {
    /// Pixels with known ground truth.
    pub n_gt: usize,
    /// Share of those off by more than the threshold or without a disparity.
    pub bad: f64,
    /// The threshold, in pixels.
    pub threshold: f32,
    /// Share of those with a disparity.
    pub density: f64,
    /// Mean absolute error over pixels with both values.
    pub mae: f64,
}

/// Scores `disp` against `gt` (non-finite ground truth = unknown, ignored).
pub fn score(disp: &FloatMap, gt: &FloatMap, threshold: f32) -> Scores {
    assert_eq!(
        disp.size(),
        gt.size(),
        "disparity and ground truth sizes differ"
    );
    let (mut n, mut bad, mut dense, mut err) = (0usize, 0usize, 0usize, 0f64);
    for (&d, &g) in disp.data().iter().zip(gt.data()) {
        if !g.is_finite() {
            continue;
        }
        n += 1;
        if d.is_finite() {
            dense += 1;
            let e = (d - g).abs();
            err += e as f64;
            if e > threshold {
                bad += 1;
            }
        } else {
            bad += 1;
        }
    }
    let nf = n.max(1) as f64;
    Scores {
        n_gt: n,
        bad: bad as f64 / nf,
        threshold,
        density: dense as f64 / nf,
        mae: err / dense.max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_pixels_count_as_errors() {
        let gt = FloatMap::from_vec(4, 1, vec![10.0, 10.0, 10.0, f32::INFINITY]).unwrap();
        let d = FloatMap::from_vec(4, 1, vec![10.5, 13.0, f32::INFINITY, 1.0]).unwrap();
        let s = score(&d, &gt, 2.0);
        assert_eq!(s.n_gt, 3);
        assert!((s.bad - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.density - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.mae - 1.75).abs() < 1e-12);
    }
}
