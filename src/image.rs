//! Owned two-dimensional pixel buffers shared by every stage of the pipeline.
//!
//! [`Image<T>`] is a row-major `width x height` buffer of pixels `T`: `u8` for grey images and
//! masks, `[u8; 3]` for RGB, `f32` for disparity and depth. Stages allocate their images once at
//! construction and then only write into them; [`Image::reshape`] reuses the allocation when a
//! size changes. Conversions here (`rgb_to_gray`, resampling, square crops) write into
//! caller-owned destinations so the per-frame path does not allocate.

use thiserror::Error;

/// A malformed buffer was handed to an image constructor.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum ImageError {
    /// The data length does not match `width * height`.
    #[error("image buffer holds {got} pixels, but {width}x{height} needs {expected}")]
    SizeMismatch {
        width: usize,
        height: usize,
        expected: usize,
        got: usize,
    },
    /// Zero or absurd dimensions.
    #[error("invalid image size {width}x{height}")]
    BadSize { width: usize, height: usize },
}

/// Largest side accepted from files and the network (guards against hostile headers).
pub const MAX_SIDE: usize = 16_384;

/// A row-major 2-D buffer of pixels.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Image<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

/// 8-bit grey image or mask (255 = set, 0 = clear for masks).
pub type Gray = Image<u8>;
/// 8-bit interleaved RGB image.
pub type Rgb = Image<[u8; 3]>;
/// Floating-point map (disparity in pixels, depth in metres); `f32::INFINITY` marks "no value".
pub type FloatMap = Image<f32>;

impl<T: Copy + Default> Image<T> {
    /// A `width x height` image filled with `T::default()`.
    pub fn new(width: usize, height: usize) -> Self {
        Self::filled(width, height, T::default())
    }

    /// A `width x height` image filled with `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Image {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// Wraps an existing buffer, checking its length.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Result<Self, ImageError> {
        check_size(width, height)?;
        if data.len() != width * height {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                expected: width * height,
                got: data.len(),
            });
        }
        Ok(Image {
            width,
            height,
            data,
        })
    }

    /// Changes the size, keeping the allocation when it is large enough. Contents are unspecified
    /// afterwards (callers overwrite every pixel).
    pub fn reshape(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, T::default());
    }

    /// Sets every pixel to `value`.
    pub fn fill(&mut self, value: T) {
        self.data.fill(value);
    }

    /// Copies `other` into `self`, reusing the allocation.
    pub fn copy_from(&mut self, other: &Image<T>) {
        self.width = other.width;
        self.height = other.height;
        self.data.clear();
        self.data.extend_from_slice(&other.data);
    }
}

impl<T> Image<T> {
    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    /// `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    pub fn data(&self) -> &[T] {
        &self.data
    }
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }
    /// Row `y` as a slice.
    #[inline]
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
    /// Row `y` as a mutable slice.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [T] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }
    /// Iterator over rows.
    pub fn rows(&self) -> std::slice::ChunksExact<'_, T> {
        self.data.chunks_exact(self.width.max(1))
    }
    /// Iterator over mutable rows.
    pub fn rows_mut(&mut self) -> std::slice::ChunksExactMut<'_, T> {
        self.data.chunks_exact_mut(self.width.max(1))
    }
}

impl<T: Copy> Image<T> {
    /// Pixel at `(x, y)`; panics when out of bounds (use [`Image::try_get`] for untrusted indices).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> T {
        self.data[y * self.width + x]
    }
    /// Pixel at `(x, y)` or `None` outside the image.
    #[inline]
    pub fn try_get(&self, x: isize, y: isize) -> Option<T> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            None
        } else {
            Some(self.data[y as usize * self.width + x as usize])
        }
    }
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: T) {
        self.data[y * self.width + x] = v;
    }
}

impl Rgb {
    /// The pixels as interleaved bytes `r, g, b, r, g, b, ...`.
    pub fn as_bytes(&self) -> &[u8] {
        self.data.as_flattened()
    }
    /// Mutable interleaved bytes.
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        self.data.as_flattened_mut()
    }
    /// Builds an RGB image from interleaved bytes.
    pub fn from_bytes(width: usize, height: usize, bytes: &[u8]) -> Result<Self, ImageError> {
        check_size(width, height)?;
        if bytes.len() != width * height * 3 {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                expected: width * height * 3,
                got: bytes.len(),
            });
        }
        let data = bytes.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        Ok(Image {
            width,
            height,
            data,
        })
    }
}

fn check_size(width: usize, height: usize) -> Result<(), ImageError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        Err(ImageError::BadSize { width, height })
    } else {
        Ok(())
    }
}

/// ITU-R BT.601 luma in fixed point (weights 77/150/29 out of 256).
#[inline]
pub fn luma(p: [u8; 3]) -> u8 {
    ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8
}

/// Converts RGB to grey into `dst` (reshaped to the source size).
pub fn rgb_to_gray(src: &Rgb, dst: &mut Gray) {
    dst.reshape(src.width, src.height);
    for (d, s) in dst.data.iter_mut().zip(&src.data) {
        *d = luma(*s);
    }
}

/// Expands grey to RGB into `dst`.
pub fn gray_to_rgb(src: &Gray, dst: &mut Rgb) {
    dst.reshape(src.width, src.height);
    for (d, &s) in dst.data.iter_mut().zip(&src.data) {
        *d = [s, s, s];
    }
}

/// The centred square crop of a `width x height` frame: `(x0, y0, side)`.
///
/// The thesis (its figure 5.8) found that squashing a rectangular frame into the classifier's
/// square input moves the floor sideways; every square model input in navcam is taken from this
/// crop, in Rust and in the training scripts alike.
pub fn centre_square(width: usize, height: usize) -> (usize, usize, usize) {
    let side = width.min(height);
    ((width - side) / 2, (height - side) / 2, side)
}

/// Box-filtered resampling of the region `(x0, y0, w, h)` of `src` into the whole of `dst`
/// (which keeps its size). Each destination pixel averages the source pixels it covers, so
/// masks stay faithful when they shrink; when enlarging it falls back to nearest neighbour.
pub fn resample_region_gray(src: &Gray, region: (usize, usize, usize, usize), dst: &mut Gray) {
    let (x0, y0, w, h) = region;
    let (dw, dh) = dst.size();
    for dy in 0..dh {
        let sy0 = y0 + dy * h / dh;
        let sy1 = (y0 + ((dy + 1) * h).div_ceil(dh)).max(sy0 + 1).min(y0 + h);
        for dx in 0..dw {
            let sx0 = x0 + dx * w / dw;
            let sx1 = (x0 + ((dx + 1) * w).div_ceil(dw)).max(sx0 + 1).min(x0 + w);
            let mut sum = 0u32;
            for sy in sy0..sy1 {
                let row = &src.row(sy)[sx0..sx1];
                sum += row.iter().map(|&v| v as u32).sum::<u32>();
            }
            let n = ((sy1 - sy0) * (sx1 - sx0)) as u32;
            dst.data[dy * dw + dx] = ((sum + n / 2) / n) as u8;
        }
    }
}

/// RGB version of [`resample_region_gray`].
pub fn resample_region_rgb(src: &Rgb, region: (usize, usize, usize, usize), dst: &mut Rgb) {
    let (x0, y0, w, h) = region;
    let (dw, dh) = dst.size();
    for dy in 0..dh {
        let sy0 = y0 + dy * h / dh;
        let sy1 = (y0 + ((dy + 1) * h).div_ceil(dh)).max(sy0 + 1).min(y0 + h);
        for dx in 0..dw {
            let sx0 = x0 + dx * w / dw;
            let sx1 = (x0 + ((dx + 1) * w).div_ceil(dw)).max(sx0 + 1).min(x0 + w);
            let mut sum = [0u32; 3];
            for sy in sy0..sy1 {
                for p in &src.row(sy)[sx0..sx1] {
                    sum[0] += p[0] as u32;
                    sum[1] += p[1] as u32;
                    sum[2] += p[2] as u32;
                }
            }
            let n = ((sy1 - sy0) * (sx1 - sx0)) as u32;
            dst.data[dy * dw + dx] = [
                ((sum[0] + n / 2) / n) as u8,
                ((sum[1] + n / 2) / n) as u8,
                ((sum[2] + n / 2) / n) as u8,
            ];
        }
    }
}

/// 2x2 box average of `src` into `dst` (half its size; `src` must be at least twice `dst` in
/// each direction), rounded to nearest.
pub fn halve(src: &Gray, dst: &mut Gray) {
    for y in 0..dst.height() {
        let (a, b) = (src.row(2 * y), src.row(2 * y + 1));
        for (x, d) in dst.row_mut(y).iter_mut().enumerate() {
            let s = a[2 * x] as u16 + a[2 * x + 1] as u16 + b[2 * x] as u16 + b[2 * x + 1] as u16;
            *d = ((s + 2) / 4) as u8;
        }
    }
}

/// The 3x3 binomial blur (`[1 2 1]` down and across, / 16, rounded to nearest; borders
/// replicate the edge pixels) of `src` into `dst` (same size, reshaped if not), with `row`
/// (at least `src.width()` long) as scratch: no allocation. It halves the standard deviation
/// of pixel noise (to 0.375 of it for white noise) and keeps texture coarser than a pixel or two.
pub fn binomial3(src: &Gray, dst: &mut Gray, row: &mut [u16]) {
    let (w, h) = src.size();
    dst.reshape(w, h);
    if w == 0 || h == 0 {
        return;
    }
    let row = &mut row[..w];
    for y in 0..h {
        let (a, b, c) = (
            src.row(y.saturating_sub(1)),
            src.row(y),
            src.row((y + 1).min(h - 1)),
        );
        for (((r, &a), &b), &c) in row.iter_mut().zip(a).zip(b).zip(c) {
            *r = a as u16 + 2 * b as u16 + c as u16;
        }
        let out = dst.row_mut(y);
        if w == 1 {
            out[0] = ((4 * row[0] + 8) >> 4) as u8;
            continue;
        }
        out[0] = ((3 * row[0] + row[1] + 8) >> 4) as u8;
        for x in 1..w - 1 {
            out[x] = ((row[x - 1] + 2 * row[x] + row[x + 1] + 8) >> 4) as u8;
        }
        out[w - 1] = ((row[w - 2] + 3 * row[w - 1] + 8) >> 4) as u8;
    }
}

/// Resizes the whole of `src` into `dst`'s size (box filter; see [`resample_region_rgb`]).
pub fn resize_rgb(src: &Rgb, dst: &mut Rgb) {
    resample_region_rgb(src, (0, 0, src.width, src.height), dst);
}

/// Resizes the whole of `src` into `dst`'s size (box filter; see [`resample_region_gray`]).
pub fn resize_gray(src: &Gray, dst: &mut Gray) {
    resample_region_gray(src, (0, 0, src.width, src.height), dst);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_vec_checks_length() {
        assert!(Gray::from_vec(3, 2, vec![0; 6]).is_ok());
        assert_eq!(
            Gray::from_vec(3, 2, vec![0; 5]),
            Err(ImageError::SizeMismatch {
                width: 3,
                height: 2,
                expected: 6,
                got: 5
            })
        );
        assert!(Gray::from_vec(0, 2, vec![]).is_err());
    }

    #[test]
    fn luma_of_primaries() {
        assert_eq!(luma([255, 255, 255]), 255);
        assert_eq!(luma([0, 0, 0]), 0);
        assert!(luma([0, 255, 0]) > luma([255, 0, 0]));
        assert!(luma([255, 0, 0]) > luma([0, 0, 255]));
    }

    #[test]
    fn centre_square_of_landscape_and_portrait() {
        assert_eq!(centre_square(320, 240), (40, 0, 240));
        assert_eq!(centre_square(240, 320), (0, 40, 240));
        assert_eq!(centre_square(100, 100), (0, 0, 100));
    }

    #[test]
    fn halve_averages_2x2_blocks_rounding_to_nearest() {
        // Blocks (1, 2, 3, 4) -> 2.5 -> 3; (0, 0, 0, 1) -> 0.25 -> 0; (255 x 4) -> 255.
        let src = Gray::from_vec(6, 2, vec![1, 2, 0, 0, 255, 255, 3, 4, 0, 1, 255, 255]).unwrap();
        let mut dst = Gray::new(3, 1);
        halve(&src, &mut dst);
        assert_eq!(dst.data(), &[3, 0, 255]);
    }

    #[test]
    fn binomial3_weights_borders_and_rounding() {
        // A single bright pixel spreads as the outer product of [1 2 1] / 16.
        let mut src = Gray::new(5, 4);
        src.set(2, 1, 160);
        let (mut dst, mut row) = (Gray::default(), vec![0u16; 5]);
        binomial3(&src, &mut dst, &mut row);
        assert_eq!(dst.size(), (5, 4));
        #[rustfmt::skip]
        let want = [
            0, 10, 20, 10, 0,
            0, 20, 40, 20, 0,
            0, 10, 20, 10, 0,
            0, 0, 0, 0, 0,
        ];
        assert_eq!(dst.data(), &want);
        // Constant images stay constant (borders replicate), and a corner pixel sees itself
        // with weight 9/16: 9 * 16 / 16 = 9.
        let flat = Gray::filled(3, 3, 77);
        binomial3(&flat, &mut dst, &mut row);
        assert!(dst.data().iter().all(|&v| v == 77));
        let mut corner = Gray::new(3, 3);
        corner.set(0, 0, 16);
        binomial3(&corner, &mut dst, &mut row);
        assert_eq!(dst.get(0, 0), 9);
        // Halves round up: a weight of 1/16 of 8 is 0.5 -> 1.
        let mut half = Gray::new(3, 3);
        half.set(0, 0, 8);
        binomial3(&half, &mut dst, &mut row);
        assert_eq!(dst.get(2, 2), 0);
        assert_eq!(dst.get(1, 1), 1);
        // One-pixel-wide images work.
        let tall = Gray::from_vec(1, 3, vec![0, 64, 0]).unwrap();
        binomial3(&tall, &mut dst, &mut row);
        assert_eq!(dst.data(), &[16, 32, 16]);
    }

    #[test]
    fn box_downscale_averages() {
        // A 4x2 image with a left half of 0 and right half of 200 halves to [0, 200].
        let src = Gray::from_vec(4, 2, vec![0, 0, 200, 200, 0, 0, 200, 200]).unwrap();
        let mut dst = Gray::new(2, 1);
        resize_gray(&src, &mut dst);
        assert_eq!(dst.data(), &[0, 200]);
        // Non-integer ratio: 3 -> 2 keeps the mean close to the source's.
        let src = Gray::from_vec(3, 1, vec![30, 60, 90]).unwrap();
        let mut dst = Gray::new(2, 1);
        resize_gray(&src, &mut dst);
        assert_eq!(dst.data(), &[45, 75]);
    }

    #[test]
    fn upscale_is_nearest() {
        let src = Gray::from_vec(2, 1, vec![10, 20]).unwrap();
        let mut dst = Gray::new(4, 1);
        resize_gray(&src, &mut dst);
        assert_eq!(dst.data(), &[10, 10, 20, 20]);
    }

    #[test]
    fn rgb_bytes_roundtrip() {
        let img = Rgb::from_bytes(2, 1, &[1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(img.get(1, 0), [4, 5, 6]);
        assert_eq!(img.as_bytes(), &[1, 2, 3, 4, 5, 6]);
        let mut g = Gray::default();
        rgb_to_gray(&img, &mut g);
        assert_eq!(g.size(), (2, 1));
    }

    #[test]
    fn reshape_reuses_allocation() {
        let mut img = Gray::new(100, 100);
        let cap = img.data.capacity();
        img.reshape(50, 50);
        assert_eq!(img.data.capacity(), cap);
        assert_eq!(img.data().len(), 2500);
    }
}
