//! MJPEG frames from UVC cameras: completing frames that lack Huffman tables, and decoding
//! them (zune-jpeg) into preallocated buffers at the processing size.
//!
//! UVC webcams send "motion JPEG": baseline JPEG frames that usually omit the DHT (Huffman
//! table) segment and use the example tables of the JPEG standard (ITU-T T.81 Annex K.3)
//! implicitly. Most decoders refuse such frames. [`complete_jpeg`] copies a frame and, when
//! no DHT precedes its first scan, inserts the four standard tables in front of the SOS
//! marker. The entropy-coded data is untouched, so the result decodes to exactly the pixels
//! the camera meant; sessions store these completed bytes, which any JPEG reader opens.
//!
//! [`MjpegDecoder`] owns the buffers of one camera: the completed bytes and the full-size RGB
//! image, both allocated once; the downscaled image goes into the caller's buffer. (zune-jpeg
//! allocates its own scratch per decode; that is the one allocation on this path.)

use crate::image::{Rgb, resize_rgb};
use thiserror::Error;
use zune_jpeg::JpegDecoder;
use zune_jpeg::zune_core::bytestream::ZCursor;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;

/// Why a frame could not be used.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum MjpegError {
    #[error("not a JPEG (no SOI marker)")]
    NotJpeg,
    #[error("JPEG cut short at byte {at} (of {len}) while reading {what}")]
    Truncated {
        at: usize,
        len: usize,
        what: &'static str,
    },
    #[error("JPEG has no end-of-image marker ({len} bytes): frame cut short")]
    NoEoi { len: usize },
    #[error("bad JPEG marker 0x{marker:02X} at byte {at}")]
    BadMarker { marker: u8, at: usize },
    #[error("cannot decode JPEG: {0}")]
    Decode(String),
    #[error("JPEG is {got_w}x{got_h}, expected {want_w}x{want_h}")]
    WrongSize {
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
}

/// The DHT segment with the four tables of T.81 Annex K.3 (K.3.1 luminance DC, K.3.2
/// chrominance DC, K.3.3 luminance AC, K.3.4 chrominance AC), as UVC MJPEG implies them.
pub const STANDARD_DHT: [u8; 420] = build_standard_dht();

const DC_LUMA_BITS: [u8; 16] = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0];
const DC_CHROMA_BITS: [u8; 16] = [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0];
const DC_VALUES: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
const AC_LUMA_BITS: [u8; 16] = [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7d];
#[rustfmt::skip]
const AC_LUMA_VALUES: [u8; 162] = [
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61, 0x07,
    0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xa1, 0x08, 0x23, 0x42, 0xb1, 0xc1, 0x15, 0x52, 0xd1, 0xf0,
    0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0a, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x25, 0x26, 0x27, 0x28,
    0x29, 0x2a, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49,
    0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69,
    0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89,
    0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7,
    0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5,
    0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe1, 0xe2,
    0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8, 0xe9, 0xea, 0xf1, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8,
    0xf9, 0xfa,
];
const AC_CHROMA_BITS: [u8; 16] = [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77];
#[rustfmt::skip]
const AC_CHROMA_VALUES: [u8; 162] = [
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61, 0x71,
    0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xa1, 0xb1, 0xc1, 0x09, 0x23, 0x33, 0x52, 0xf0,
    0x15, 0x62, 0x72, 0xd1, 0x0a, 0x16, 0x24, 0x34, 0xe1, 0x25, 0xf1, 0x17, 0x18, 0x19, 0x1a, 0x26,
    0x27, 0x28, 0x29, 0x2a, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48,
    0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68,
    0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87,
    0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5,
    0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3,
    0xc4, 0xc5, 0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda,
    0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8, 0xe9, 0xea, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8,
    0xf9, 0xfa,
];

const fn build_standard_dht() -> [u8; 420] {
    let mut out = [0u8; 420];
    out[0] = 0xFF;
    out[1] = 0xC4;
    // Segment length counts itself but not the marker.
    let len = 420 - 2;
    out[2] = (len >> 8) as u8;
    out[3] = (len & 0xFF) as u8;
    let mut at = 4;
    // (class << 4 | id): DC tables are class 0, AC class 1; luminance id 0, chrominance id 1.
    let tables: [(u8, &[u8; 16], &[u8]); 4] = [
        (0x00, &DC_LUMA_BITS, &DC_VALUES),
        (0x01, &DC_CHROMA_BITS, &DC_VALUES),
        (0x10, &AC_LUMA_BITS, &AC_LUMA_VALUES),
        (0x11, &AC_CHROMA_BITS, &AC_CHROMA_VALUES),
    ];
    let mut t = 0;
    while t < 4 {
        let (tc_th, bits, values) = tables[t];
        out[at] = tc_th;
        at += 1;
        let mut i = 0;
        while i < 16 {
            out[at] = bits[i];
            at += 1;
            i += 1;
        }
        let mut i = 0;
        while i < values.len() {
            out[at] = values[i];
            at += 1;
            i += 1;
        }
        t += 1;
    }
    assert!(at == 420);
    out
}

/// Where the first scan starts and whether Huffman tables come before it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct JpegLayout {
    /// Offset of the first SOS marker (`FF DA`).
    pub sos: usize,
    /// Whether a DHT segment precedes it.
    pub has_dht: bool,
}

/// Walks the marker segments of `jpeg` up to its first scan.
pub fn scan_layout(jpeg: &[u8]) -> Result<JpegLayout, MjpegError> {
    if !jpeg.starts_with(&[0xFF, 0xD8]) {
        return Err(MjpegError::NotJpeg);
    }
    let len = jpeg.len();
    let mut at = 2;
    let mut has_dht = false;
    loop {
        // Markers may be preceded by fill bytes 0xFF.
        if at >= len {
            return Err(MjpegError::Truncated {
                at,
                len,
                what: "a marker",
            });
        }
        if jpeg[at] != 0xFF {
            return Err(MjpegError::BadMarker {
                marker: jpeg[at],
                at,
            });
        }
        while at < len && jpeg[at] == 0xFF {
            at += 1;
        }
        if at >= len {
            return Err(MjpegError::Truncated {
                at,
                len,
                what: "a marker",
            });
        }
        let marker = jpeg[at];
        let start = at - 1;
        at += 1;
        match marker {
            0xDA => {
                return Ok(JpegLayout {
                    sos: start,
                    has_dht,
                });
            }
            // Standalone markers without a length.
            0x01 | 0xD0..=0xD7 => continue,
            0xD8 | 0xD9 | 0x00 => return Err(MjpegError::BadMarker { marker, at: start }),
            _ => {
                if at + 2 > len {
                    return Err(MjpegError::Truncated {
                        at,
                        len,
                        what: "a segment length",
                    });
                }
                let seg = u16::from_be_bytes([jpeg[at], jpeg[at + 1]]) as usize;
                if seg < 2 || at + seg > len {
                    return Err(MjpegError::Truncated {
                        at,
                        len,
                        what: "a marker segment",
                    });
                }
                if marker == 0xC4 {
                    has_dht = true;
                }
                at += seg;
            }
        }
    }
}

/// Whether the frame ends with an end-of-image marker (allowing the padding some cameras add
/// after it): a cheap test for frames cut short on the bus.
pub fn has_eoi(jpeg: &[u8]) -> bool {
    let tail = &jpeg[jpeg.len().saturating_sub(512)..];
    tail.windows(2).any(|w| w == [0xFF, 0xD9])
}

/// Copies `src` into `dst` (cleared first, allocation reused) and inserts [`STANDARD_DHT`]
/// before the first scan when `src` has no Huffman tables. Returns whether it inserted them.
pub fn complete_jpeg(src: &[u8], dst: &mut Vec<u8>) -> Result<bool, MjpegError> {
    let layout = scan_layout(src)?;
    dst.clear();
    if layout.has_dht {
        dst.extend_from_slice(src);
        return Ok(false);
    }
    dst.extend_from_slice(&src[..layout.sos]);
    dst.extend_from_slice(&STANDARD_DHT);
    dst.extend_from_slice(&src[layout.sos..]);
    Ok(true)
}

/// Decodes one camera's MJPEG frames into buffers it allocated once.
#[derive(Debug)]
pub struct MjpegDecoder {
    width: usize,
    height: usize,
    /// The last frame's bytes, completed with Huffman tables when they were missing.
    completed: Vec<u8>,
    /// The last frame at full size.
    full: Rgb,
    /// Frames that needed the standard tables.
    pub tables_inserted: u64,
}

/// Largest MJPEG frame we expect from a 640x480 UVC camera; larger ones still work (the
/// buffer grows once).
const TYPICAL_FRAME_BYTES: usize = 256 * 1024;

impl MjpegDecoder {
    /// A decoder for `width x height` frames.
    pub fn new(width: usize, height: usize) -> Self {
        MjpegDecoder {
            width,
            height,
            completed: Vec::with_capacity(TYPICAL_FRAME_BYTES),
            full: Rgb::new(width, height),
            tables_inserted: 0,
        }
    }

    /// The last frame's completed bytes (what a session stores).
    pub fn completed(&self) -> &[u8] {
        &self.completed
    }

    /// The last frame at full size.
    pub fn full(&self) -> &Rgb {
        &self.full
    }

    /// Completes and decodes `frame`, then downscales it into `out` (which keeps its size;
    /// when it is the capture size the pixels are copied).
    pub fn decode(&mut self, frame: &[u8], out: &mut Rgb) -> Result<(), MjpegError> {
        let inserted = complete_jpeg(frame, &mut self.completed)?;
        if !has_eoi(frame) {
            return Err(MjpegError::NoEoi { len: frame.len() });
        }
        if inserted {
            self.tables_inserted += 1;
        }
        decode_rgb_exact(&self.completed, &mut self.full)?;
        if out.size() == self.full.size() {
            out.data_mut().copy_from_slice(self.full.data());
        } else {
            resize_rgb(&self.full, out);
        }
        Ok(())
    }

    /// The frame size this decoder expects.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

/// Decodes a complete JPEG into `dst`, which must already have the image's size.
pub fn decode_rgb_exact(jpeg: &[u8], dst: &mut Rgb) -> Result<(), MjpegError> {
    let opts = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        // Strict: a frame with damaged entropy data is refused rather than decoded with a
        // grey band (which a floor segmenter could take for floor).
        .set_strict_mode(true)
        .set_max_width(crate::image::MAX_SIDE)
        .set_max_height(crate::image::MAX_SIDE);
    let mut dec = JpegDecoder::new_with_options(ZCursor::new(jpeg), opts);
    dec.decode_headers()
        .map_err(|e| MjpegError::Decode(e.to_string()))?;
    let info = dec
        .info()
        .ok_or_else(|| MjpegError::Decode("no image header".into()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    if (w, h) != dst.size() {
        return Err(MjpegError::WrongSize {
            got_w: w,
            got_h: h,
            want_w: dst.width(),
            want_h: dst.height(),
        });
    }
    if dec.output_colorspace() != Some(ColorSpace::RGB) {
        return Err(MjpegError::Decode(format!(
            "unsupported colour space {:?}",
            dec.output_colorspace()
        )));
    }
    dec.decode_into(dst.as_bytes_mut())
        .map_err(|e| MjpegError::Decode(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_tables_have_the_annex_k_counts() {
        let sum = |b: &[u8; 16]| b.iter().map(|&x| x as usize).sum::<usize>();
        assert_eq!(sum(&DC_LUMA_BITS), 12);
        assert_eq!(sum(&DC_CHROMA_BITS), 12);
        assert_eq!(sum(&AC_LUMA_BITS), 162);
        assert_eq!(sum(&AC_CHROMA_BITS), 162);
        // Segment: marker, length 418, then four tables of 1 + 16 + n bytes.
        assert_eq!(&STANDARD_DHT[..4], &[0xFF, 0xC4, 0x01, 0xA2]);
        assert_eq!(STANDARD_DHT[4], 0x00);
        assert_eq!(STANDARD_DHT[4 + 17 + 12], 0x01);
        assert_eq!(STANDARD_DHT[4 + 2 * (17 + 12)], 0x10);
        assert_eq!(STANDARD_DHT[4 + 2 * (17 + 12) + 17 + 162], 0x11);
    }

    #[test]
    fn layout_rejects_garbage_and_truncation() {
        assert_eq!(scan_layout(b"hello"), Err(MjpegError::NotJpeg));
        assert!(matches!(
            scan_layout(&[0xFF, 0xD8, 0xFF, 0xDB, 0x00]),
            Err(MjpegError::Truncated { .. })
        ));
        assert!(matches!(
            scan_layout(&[0xFF, 0xD8, 0xFF, 0xDB, 0x00, 0x40, 1, 2]),
            Err(MjpegError::Truncated { .. })
        ));
        assert!(matches!(
            scan_layout(&[0xFF, 0xD8, 0x12, 0x34]),
            Err(MjpegError::BadMarker { marker: 0x12, .. })
        ));
        // SOI, an empty COM segment, fill bytes, SOS.
        let l = scan_layout(&[0xFF, 0xD8, 0xFF, 0xFE, 0x00, 0x02, 0xFF, 0xFF, 0xDA]).unwrap();
        assert_eq!(
            l,
            JpegLayout {
                sos: 7,
                has_dht: false
            }
        );
    }
}
