//! Huffman-table insertion on real JPEGs whose DHT segments are stripped (as UVC cameras send
//! MJPEG): the completed frame decodes to exactly the pixels of the original.

use navcam::capture::fake::strip_dht;
use navcam::capture::mjpeg::{
    MjpegDecoder, MjpegError, complete_jpeg, decode_rgb_exact, scan_layout,
};
use navcam::image::{Rgb, resize_rgb};

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/data/capture/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn decode(jpeg: &[u8], w: usize, h: usize) -> Result<Rgb, MjpegError> {
    let mut img = Rgb::new(w, h);
    decode_rgb_exact(jpeg, &mut img).map(|_| img)
}

fn check_roundtrip(name: &str, w: usize, h: usize) {
    let original = fixture(name);
    assert!(scan_layout(&original).unwrap().has_dht);
    let mjpeg = strip_dht(&original);
    assert!(mjpeg.len() < original.len());
    assert!(!scan_layout(&mjpeg).unwrap().has_dht);
    // Without tables the frame does not decode.
    assert!(
        decode(&mjpeg, w, h).is_err(),
        "{name}: decoded without Huffman tables"
    );
    let mut completed = Vec::new();
    assert!(complete_jpeg(&mjpeg, &mut completed).unwrap());
    assert!(scan_layout(&completed).unwrap().has_dht);
    let want = decode(&original, w, h).unwrap();
    let got = decode(&completed, w, h).unwrap();
    assert_eq!(got, want, "{name}: pixels differ from the original");
    // Another decoder (the image crate's) reads the completed bytes too.
    let other = image::load_from_memory(&completed).unwrap().to_rgb8();
    assert_eq!((other.width() as usize, other.height() as usize), (w, h));
    // A frame that has its tables is copied unchanged.
    let mut copy = Vec::new();
    assert!(!complete_jpeg(&original, &mut copy).unwrap());
    assert_eq!(copy, original);
}

#[test]
fn colour_422_frame_with_tables_stripped_decodes_exactly() {
    check_roundtrip("motorcycle_640x480_422.jpg", 640, 480);
}

#[test]
fn grey_frame_with_tables_stripped_decodes_exactly() {
    check_roundtrip("calib_left01_std.jpg", 640, 480);
}

#[test]
fn the_decoder_reuses_its_buffers_and_downscales_by_box_filter() {
    let mjpeg = strip_dht(&fixture("motorcycle_640x480_422.jpg"));
    let mut dec = MjpegDecoder::new(640, 480);
    let mut out = Rgb::new(320, 240);
    dec.decode(&mjpeg, &mut out).unwrap();
    assert_eq!(dec.tables_inserted, 1);
    let full = decode(dec.completed(), 640, 480).unwrap();
    assert_eq!(dec.full(), &full);
    let mut want = Rgb::new(320, 240);
    resize_rgb(&full, &mut want);
    assert_eq!(out, want);
    // Decoding again reuses the buffers: no reallocation of the completed bytes or image.
    let (p_bytes, p_full) = (dec.completed().as_ptr(), dec.full().data().as_ptr());
    dec.decode(&mjpeg, &mut out).unwrap();
    assert_eq!(dec.completed().as_ptr(), p_bytes);
    assert_eq!(dec.full().data().as_ptr(), p_full);
    // A frame of another size is refused with both sizes named.
    let mut small = MjpegDecoder::new(320, 240);
    let e = small.decode(&mjpeg, &mut out).unwrap_err().to_string();
    assert!(e.contains("640x480, expected 320x240"), "{e}");
}
