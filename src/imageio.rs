//! Reading and writing images at the edges of the pipeline: PNG and JPEG through the `image`
//! crate (read turned as their EXIF orientation says), and Middlebury PFM for disparity maps.
//!
//! PFM conventions follow the Middlebury 2014 benchmark: a `Pf` header (one channel), width and
//! height, a scale whose sign gives the byte order (negative = little endian), then rows of
//! `f32` from the **bottom** row to the top. `inf` marks pixels without a value; disparity means
//! `x_right = x_left - d`.

use crate::image::{FloatMap, Gray, Image, MAX_SIDE, Rgb};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Errors reading or writing image files; each names the file.
#[derive(Debug, Error)]
pub enum ImageIoError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot decode image: {reason}")]
    Decode { path: PathBuf, reason: String },
    #[error("{path}: cannot encode image: {reason}")]
    Encode { path: PathBuf, reason: String },
    #[error("{path}: not a valid PFM file: {reason}")]
    Pfm { path: PathBuf, reason: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ImageIoError + '_ {
    move |source| ImageIoError::Io {
        path: path.to_owned(),
        source,
    }
}

fn decode(path: &Path) -> Result<image::DynamicImage, ImageIoError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    decode_bytes(&bytes).map_err(|reason| ImageIoError::Decode {
        path: path.to_owned(),
        reason,
    })
}

/// Decodes PNG or JPEG bytes (format sniffed from the content), turned as its EXIF orientation
/// says, so that a photograph is read as it is shown: a phone held upright stores its sensor's
/// landscape frame and a "rotate 90" tag, and a mask drawn over the shown photograph has the
/// shown size. Unreadable EXIF is ignored (the pixels as stored).
pub fn decode_bytes(bytes: &[u8]) -> Result<image::DynamicImage, String> {
    use image::ImageDecoder;
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE as u32);
    limits.max_image_height = Some(MAX_SIDE as u32);
    // The decoded buffer must fit the allocation limit, as `ImageReader::decode` checks.
    let mut budget = limits.clone();
    reader.limits(limits);
    let mut decoder = reader.into_decoder().map_err(|e| e.to_string())?;
    budget
        .reserve(decoder.total_bytes())
        .map_err(|e| e.to_string())?;
    let orientation = decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms);
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(|e| e.to_string())?;
    img.apply_orientation(orientation);
    Ok(img)
}

/// Reads a PNG or JPEG file as RGB (grey files are expanded).
pub fn read_rgb(path: &Path) -> Result<Rgb, ImageIoError> {
    let img = decode(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    Rgb::from_bytes(w as usize, h as usize, img.as_raw()).map_err(|e| ImageIoError::Decode {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

/// Reads a PNG or JPEG file as 8-bit grey (colour files are converted by luma).
pub fn read_gray(path: &Path) -> Result<Gray, ImageIoError> {
    let img = decode(path)?.into_luma8();
    let (w, h) = img.dimensions();
    Gray::from_vec(w as usize, h as usize, img.into_raw()).map_err(|e| ImageIoError::Decode {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

/// Reads a floor mask (255 floor, 0 other) as [`read_gray`] does, except that a mask stored as
/// class indices (every pixel 0 or 1, at least 0.5 % of them 1: how label PNGs often store a
/// binary mask) is scaled to 0 / 255 rather than read as black. A black mask with a few 1s
/// (JPEG noise) stays black.
pub fn read_mask(path: &Path) -> Result<Gray, ImageIoError> {
    let mut mask = read_gray(path)?;
    scale_index_mask(&mut mask);
    Ok(mask)
}

/// Scales a 0 / 1 class-index mask to 0 / 255 in place; returns whether it was one.
pub fn scale_index_mask(mask: &mut Gray) -> bool {
    let d = mask.data_mut();
    if d.iter().any(|&v| v > 1) {
        return false;
    }
    let ones = d.iter().filter(|&&v| v == 1).count();
    let index_mask = ones > 0 && ones * 200 >= d.len();
    if index_mask {
        d.iter_mut().for_each(|v| *v *= 255);
    }
    index_mask
}

fn write_with(
    path: &Path,
    bytes: &[u8],
    w: usize,
    h: usize,
    color: image::ExtendedColorType,
) -> Result<(), ImageIoError> {
    let format = image::ImageFormat::from_path(path).unwrap_or(image::ImageFormat::Png);
    image::save_buffer_with_format(path, bytes, w as u32, h as u32, color, format).map_err(|e| {
        match e {
            image::ImageError::IoError(source) => ImageIoError::Io {
                path: path.to_owned(),
                source,
            },
            other => ImageIoError::Encode {
                path: path.to_owned(),
                reason: other.to_string(),
            },
        }
    })
}

/// Writes a grey image; the format follows the extension (`.png`, `.jpg`), PNG otherwise.
pub fn write_gray(path: &Path, img: &Gray) -> Result<(), ImageIoError> {
    write_with(
        path,
        img.data(),
        img.width(),
        img.height(),
        image::ExtendedColorType::L8,
    )
}

/// Writes an RGB image; the format follows the extension (`.png`, `.jpg`), PNG otherwise.
pub fn write_rgb(path: &Path, img: &Rgb) -> Result<(), ImageIoError> {
    write_with(
        path,
        img.as_bytes(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    )
}

/// Encodes an RGB image as JPEG at `quality` (1-100) into `out` (cleared first).
pub fn encode_jpeg(img: &Rgb, quality: u8, out: &mut Vec<u8>) -> Result<(), String> {
    out.clear();
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(out, quality.clamp(1, 100));
    enc.encode(
        img.as_bytes(),
        img.width() as u32,
        img.height() as u32,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| e.to_string())
}

/// Encodes an RGB image as PNG into `out` (cleared first).
pub fn encode_png_rgb(img: &Rgb, out: &mut Vec<u8>) -> Result<(), String> {
    use image::ImageEncoder;
    out.clear();
    image::codecs::png::PngEncoder::new(out)
        .write_image(
            img.as_bytes(),
            img.width() as u32,
            img.height() as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())
}

/// Writes a one-channel little-endian PFM (rows bottom to top).
pub fn write_pfm(path: &Path, map: &FloatMap) -> Result<(), ImageIoError> {
    let mut buf = Vec::with_capacity(32 + map.data().len() * 4);
    write!(buf, "Pf\n{} {}\n-1.0\n", map.width(), map.height()).expect("write to Vec");
    for y in (0..map.height()).rev() {
        for v in map.row(y) {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(path, buf).map_err(io_err(path))
}

/// Reads a one-channel PFM (either byte order) into a map with row 0 at the top.
pub fn read_pfm(path: &Path) -> Result<FloatMap, ImageIoError> {
    let file = std::fs::File::open(path).map_err(io_err(path))?;
    parse_pfm(BufReader::new(file)).map_err(|reason| ImageIoError::Pfm {
        path: path.to_owned(),
        reason,
    })
}

fn header_token<R: BufRead>(r: &mut R) -> Result<String, String> {
    let mut tok = Vec::new();
    loop {
        let mut b = [0u8; 1];
        match r.read(&mut b) {
            Ok(0) => break,
            Ok(_) => {
                if b[0].is_ascii_whitespace() {
                    if tok.is_empty() {
                        continue;
                    }
                    break;
                }
                tok.push(b[0]);
                if tok.len() > 32 {
                    return Err("header token too long".into());
                }
            }
            Err(e) => return Err(e.to_string()),
        }
    }
    String::from_utf8(tok).map_err(|_| "header is not ASCII".into())
}

/// Parses PFM from a reader; see [`read_pfm`].
pub fn parse_pfm<R: BufRead>(mut r: R) -> Result<FloatMap, String> {
    let magic = header_token(&mut r)?;
    if magic != "Pf" {
        return Err(if magic == "PF" {
            "three-channel PF files are not disparity maps (expected Pf)".into()
        } else {
            format!("bad magic {magic:?} (expected Pf)")
        });
    }
    let w: usize = header_token(&mut r)?
        .parse()
        .map_err(|_| "bad width".to_string())?;
    let h: usize = header_token(&mut r)?
        .parse()
        .map_err(|_| "bad height".to_string())?;
    let scale: f32 = header_token(&mut r)?
        .parse()
        .map_err(|_| "bad scale".to_string())?;
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(format!("bad size {w}x{h}"));
    }
    if scale == 0.0 || !scale.is_finite() {
        return Err("scale must be non-zero".into());
    }
    let little = scale < 0.0;
    let mut raw = vec![0u8; w * h * 4];
    r.read_exact(&mut raw)
        .map_err(|_| format!("truncated pixel data (need {} bytes)", w * h * 4))?;
    let mut map = Image::new(w, h);
    for (i, c) in raw.chunks_exact(4).enumerate() {
        let b = [c[0], c[1], c[2], c[3]];
        let v = if little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        let (x, yb) = (i % w, i / w);
        map.set(x, h - 1 - yb, v);
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_index_masks_read_as_floor_masks() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        // Lower half floor, stored as 0 / 1.
        let mut m = Gray::new(8, 6);
        for y in 3..6 {
            m.row_mut(y).fill(1);
        }
        write_gray(&p, &m).unwrap();
        let read = read_mask(&p).unwrap();
        assert!(read.data()[..24].iter().all(|&v| v == 0));
        assert!(read.data()[24..].iter().all(|&v| v == 255));
        // A 0 / 255 mask is left as it is.
        write_gray(&p, &read).unwrap();
        assert_eq!(read_mask(&p).unwrap(), read);
        // One stray 1 in 400 pixels (under 0.5 %) is noise: the mask stays black.
        let mut black = Gray::new(20, 20);
        black.set(3, 3, 1);
        assert!(!scale_index_mask(&mut black));
        assert_eq!(black.get(3, 3), 1);
    }

    /// A `w` x `h` JPEG, red on its left half and blue on its right, with an EXIF chunk that
    /// holds only an orientation tag (`None`: no EXIF).
    fn jpeg_with_orientation(w: u32, h: u32, orientation: Option<u16>) -> Vec<u8> {
        use image::ImageEncoder;
        let mut px = Vec::new();
        for _ in 0..h {
            for x in 0..w {
                px.extend_from_slice(if x < w / 2 {
                    &[220, 20, 20]
                } else {
                    &[20, 20, 220]
                });
            }
        }
        let mut out = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 95);
        if let Some(o) = orientation {
            // TIFF header (big endian), one IFD entry: tag 0x0112 SHORT x1 = o, no next IFD.
            let mut exif = b"MM\0*\0\0\0\x08\0\x01\x01\x12\0\x03\0\0\0\x01".to_vec();
            exif.extend_from_slice(&o.to_be_bytes());
            exif.extend_from_slice(&[0, 0, 0, 0, 0, 0]);
            enc.set_exif_metadata(exif).unwrap();
        }
        enc.write_image(&px, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        out
    }

    #[test]
    fn photographs_are_read_turned_as_their_exif_orientation_says() {
        let dir = tempfile::tempdir().unwrap();
        let red = |p: [u8; 3]| p[0] > 150 && p[2] < 100;
        let blue = |p: [u8; 3]| p[2] > 150 && p[0] < 100;
        // No tag, and tag 1 (as stored): 40 x 20, red left, blue right.
        for o in [None, Some(1)] {
            let path = dir.path().join("flat.jpg");
            std::fs::write(&path, jpeg_with_orientation(40, 20, o)).unwrap();
            let img = read_rgb(&path).unwrap();
            assert_eq!(img.size(), (40, 20), "{o:?}");
            assert!(red(img.get(5, 10)) && blue(img.get(35, 10)), "{o:?}");
        }
        // 6: shown turned 90 degrees clockwise, so the stored left half is on top.
        let path = dir.path().join("upright.jpg");
        std::fs::write(&path, jpeg_with_orientation(40, 20, Some(6))).unwrap();
        let img = read_rgb(&path).unwrap();
        assert_eq!(img.size(), (20, 40));
        assert!(red(img.get(10, 5)) && blue(img.get(10, 35)));
        let grey = read_gray(&path).unwrap();
        assert_eq!(grey.size(), (20, 40));
        // 8: turned counter-clockwise: the left half at the bottom.
        std::fs::write(&path, jpeg_with_orientation(40, 20, Some(8))).unwrap();
        let img = read_rgb(&path).unwrap();
        assert_eq!(img.size(), (20, 40));
        assert!(blue(img.get(10, 5)) && red(img.get(10, 35)));
        // 3: upside down: left and right swap.
        std::fs::write(&path, jpeg_with_orientation(40, 20, Some(3))).unwrap();
        let img = read_rgb(&path).unwrap();
        assert_eq!(img.size(), (40, 20));
        assert!(blue(img.get(5, 10)) && red(img.get(35, 10)));
        // A bad orientation value is ignored: the pixels as stored.
        std::fs::write(&path, jpeg_with_orientation(40, 20, Some(99))).unwrap();
        let img = read_rgb(&path).unwrap();
        assert_eq!(img.size(), (40, 20));
        assert!(red(img.get(5, 10)));
    }

    #[test]
    fn an_image_too_big_to_decode_is_refused_before_its_buffer_is_allocated() {
        // A JPEG whose header claims 16,000 x 16,000 pixels (768 MB of RGB): within the side
        // limit, over the allocation limit.
        let mut jpeg = jpeg_with_orientation(16, 8, Some(6));
        let sof = jpeg
            .windows(2)
            .position(|w| w == [0xFF, 0xC0])
            .expect("SOF0");
        jpeg[sof + 5..sof + 9].copy_from_slice(&[0x3E, 0x80, 0x3E, 0x80]);
        let err = decode_bytes(&jpeg).unwrap_err();
        assert!(err.to_lowercase().contains("limit"), "{err}");
    }

    #[test]
    fn pfm_roundtrip_keeps_orientation_and_inf() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.pfm");
        let mut m = FloatMap::new(3, 2);
        m.set(0, 0, 1.5);
        m.set(2, 1, f32::INFINITY);
        m.set(1, 1, 7.25);
        write_pfm(&p, &m).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert!(bytes.starts_with(b"Pf\n3 2\n-1.0\n"));
        // The first stored row is the bottom row (y = 1).
        let first = f32::from_le_bytes(bytes[12..16].try_into().unwrap());
        assert_eq!(first, 0.0);
        let second = f32::from_le_bytes(bytes[16..20].try_into().unwrap());
        assert_eq!(second, 7.25);
        let back = read_pfm(&p).unwrap();
        assert_eq!(back.get(0, 0), 1.5);
        assert!(back.get(2, 1).is_infinite());
        assert_eq!(back.get(1, 1), 7.25);
    }

    #[test]
    fn pfm_rejects_garbage() {
        assert!(parse_pfm(&b"P6\n1 1\n255\n"[..]).is_err());
        assert!(
            parse_pfm(&b"Pf\n2 2\n-1.0\n\0\0\0\0"[..])
                .unwrap_err()
                .contains("truncated")
        );
        assert!(parse_pfm(&b"Pf\n0 2\n-1.0\n"[..]).is_err());
        assert!(parse_pfm(&b"Pf\n99999999 2\n-1.0\n"[..]).is_err());
        assert!(parse_pfm(&b""[..]).is_err());
    }

    #[test]
    fn big_endian_pfm() {
        let mut bytes = b"Pf\n1 1\n1.0\n".to_vec();
        bytes.extend_from_slice(&2.5f32.to_be_bytes());
        assert_eq!(parse_pfm(&bytes[..]).unwrap().get(0, 0), 2.5);
    }

    #[test]
    fn png_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        let img = Rgb::from_bytes(2, 1, &[10, 20, 30, 40, 50, 60]).unwrap();
        write_rgb(&p, &img).unwrap();
        assert_eq!(read_rgb(&p).unwrap(), img);
        let g = read_gray(&p).unwrap();
        assert_eq!(g.size(), (2, 1));
    }

    #[test]
    fn corrupt_file_names_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.png");
        std::fs::write(&p, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let e = read_rgb(&p).unwrap_err().to_string();
        assert!(e.contains("bad.png"), "{e}");
    }
}
