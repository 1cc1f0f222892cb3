//! Recorded sessions: the on-disk format shared by field capture, the simulator and replay,
//! with an append-only [`SessionWriter`], a tolerant [`SessionReader`] and a [`ReplaySource`]
//! that plays a session back through the [`FrameSource`] trait.
//!
//! A session is a directory:
//!
//! ```text
//! session.toml        navcam version, source (sim | v4l | replay), the rig, image format
//! frames.jsonl        one JSON object per stereo pair (FrameRecord), appended as pairs arrive
//! left/NNNNNN.jpg     left images (or .png), bytes exactly as captured
//! right/NNNNNN.jpg    right images
//! truth/NNNNNN.*      optional ground truth (simulator): disparity PFM and floor mask PNG
//! ```
//!
//! **Durability.** Image files are written before the line that names them. The writer fsyncs
//! the files written since the last sync, their directories and `frames.jsonl` at most once per
//! `sync_interval` (1 s by default, measured on the writer's [`Clock`]) and on
//! [`SessionWriter::close`], so a power cut loses at most about a second of pairs. The reader
//! therefore accepts a torn last line and drops tail frames whose image files are missing or
//! truncated, reporting each in [`SessionReader::issues`].

use crate::clock::Clock;
use crate::image::{FloatMap, Gray, Rgb};
use crate::imageio;
use crate::nav::{FreeSpace, Label};
use crate::rig::Rig;
use crate::sim::geom::Pose;
use crate::source::{FrameSource, SourceError, StereoFrame};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use thiserror::Error;

/// Where a session's frames came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    Sim,
    V4l,
    Replay,
}

/// `session.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionMeta {
    /// Version of navcam that recorded it.
    pub navcam_version: String,
    pub source: SourceKind,
    /// Free-form description (world seed, place, operator).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// The rig (size, intrinsics, baseline, mount height and pitch, calibration file).
    pub rig: Rig,
}

impl SessionMeta {
    /// Metadata for a new session recorded by this build.
    pub fn new(source: SourceKind, rig: Rig) -> Self {
        SessionMeta {
            navcam_version: env!("CARGO_PKG_VERSION").to_string(),
            source,
            description: String::new(),
            rig,
        }
    }
}

/// Ground-truth files and values of one pair (simulated sessions).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthRecord {
    /// Left disparity, PFM, relative to the session directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disparity: Option<String>,
    /// Floor mask PNG (255 drivable floor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor: Option<String>,
    /// Free distance per heading, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free_m: Option<FreeSpace>,
    /// Robot pose in the world.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Pose>,
    /// Vertical misalignment of the right image, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misalign_px: Option<f32>,
}

/// One line of `frames.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    pub seq: u64,
    pub t_left_us: u64,
    pub t_right_us: u64,
    /// Left image, relative to the session directory.
    pub left: String,
    pub right: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<Label>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthRecord>,
}

/// Errors of the session layer; each names the file and what was wrong.
#[derive(Debug, Error)]
pub enum SessionError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: invalid session metadata: {reason}")]
    Meta { path: PathBuf, reason: String },
    #[error("{path}:{line}: invalid frame record: {reason}")]
    Record {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{path}: a session already exists here (frames.jsonl present)")]
    Exists { path: PathBuf },
    #[error("frame {seq}: {reason}")]
    Frame { seq: u64, reason: String },
    #[error("{path}: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: imageio::ImageIoError,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SessionError + '_ {
    move |source| SessionError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Image container, sniffed from the bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    Jpeg,
    Png,
}

impl ImageKind {
    /// Recognises JPEG (`FF D8`) and PNG signatures.
    pub fn sniff(bytes: &[u8]) -> Option<ImageKind> {
        if bytes.starts_with(&[0xFF, 0xD8]) {
            Some(ImageKind::Jpeg)
        } else if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
            Some(ImageKind::Png)
        } else {
            None
        }
    }
    pub fn ext(self) -> &'static str {
        match self {
            ImageKind::Jpeg => "jpg",
            ImageKind::Png => "png",
        }
    }
    /// Whether `bytes` end the way a complete file of this kind does (JPEG end-of-image
    /// marker, PNG `IEND` chunk): a cheap test for files cut short by a power loss.
    pub fn looks_complete(self, bytes: &[u8]) -> bool {
        match self {
            // Some encoders pad after EOI; look at the last few bytes.
            ImageKind::Jpeg => {
                bytes.len() > 4
                    && bytes[bytes.len().saturating_sub(8)..]
                        .windows(2)
                        .any(|w| w == [0xFF, 0xD9])
            }
            ImageKind::Png => {
                bytes.len() > 20
                    && bytes[bytes.len() - 12..].starts_with(&[0, 0, 0, 0, b'I', b'E', b'N', b'D'])
            }
        }
    }
}

/// Decodes JPEG or PNG bytes into `dst` (reshaped to the image's size, reusing its
/// allocation), converting grey or RGBA to RGB.
pub fn decode_rgb_into(bytes: &[u8], dst: &mut Rgb) -> Result<(), String> {
    use image::ImageDecoder;
    let cur = std::io::Cursor::new(bytes);
    let kind = ImageKind::sniff(bytes).ok_or("not a JPEG or PNG image")?;
    let dec: Box<dyn image::ImageDecoder> = match kind {
        ImageKind::Jpeg => {
            Box::new(image::codecs::jpeg::JpegDecoder::new(cur).map_err(|e| e.to_string())?)
        }
        ImageKind::Png => {
            Box::new(image::codecs::png::PngDecoder::new(cur).map_err(|e| e.to_string())?)
        }
    };
    let (w, h) = dec.dimensions();
    if w == 0
        || h == 0
        || w as usize > crate::image::MAX_SIDE
        || h as usize > crate::image::MAX_SIDE
    {
        return Err(format!("bad image size {w}x{h}"));
    }
    let (w, h) = (w as usize, h as usize);
    let ct = dec.color_type();
    dst.reshape(w, h);
    match ct {
        image::ColorType::Rgb8 => dec
            .read_image(dst.as_bytes_mut())
            .map_err(|e| e.to_string()),
        image::ColorType::L8 | image::ColorType::Rgba8 | image::ColorType::La8 => {
            let ch = ct.channel_count() as usize;
            let mut tmp = vec![0u8; w * h * ch];
            dec.read_image(&mut tmp).map_err(|e| e.to_string())?;
            let out = dst.as_bytes_mut();
            for i in 0..w * h {
                let px = &tmp[i * ch..(i + 1) * ch];
                let rgb = if ch < 3 {
                    [px[0]; 3]
                } else {
                    [px[0], px[1], px[2]]
                };
                out[i * 3..i * 3 + 3].copy_from_slice(&rgb);
            }
            Ok(())
        }
        other => Err(format!("unsupported colour type {other:?}")),
    }
}

/// Ground truth to store with a pair.
pub struct TruthData<'a> {
    pub disparity: Option<&'a FloatMap>,
    pub floor: Option<&'a Gray>,
    pub free_m: Option<FreeSpace>,
    pub pose: Option<Pose>,
    pub misalign_px: Option<f32>,
}

/// Appends stereo pairs to a session directory.
pub struct SessionWriter {
    dir: PathBuf,
    frames: File,
    frames_path: PathBuf,
    clock: Arc<dyn Clock>,
    sync_interval: Duration,
    last_sync_us: u64,
    /// Files written since the last sync.
    pending: Vec<File>,
    dirty: bool,
    syncs: u64,
    written: u64,
    /// JPEG quality used when a frame has no encoded bytes.
    pub jpeg_quality: u8,
    scratch: Vec<u8>,
}

impl SessionWriter {
    /// Creates a new session in `dir` (created if needed; it must not hold a session yet).
    pub fn create(
        dir: &Path,
        meta: &SessionMeta,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, SessionError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let frames_path = dir.join("frames.jsonl");
        if frames_path.exists() {
            return Err(SessionError::Exists {
                path: dir.to_owned(),
            });
        }
        for sub in ["left", "right"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        let meta_path = dir.join("session.toml");
        let text = toml::to_string(meta).map_err(|e| SessionError::Meta {
            path: meta_path.clone(),
            reason: e.to_string(),
        })?;
        write_synced(&meta_path, text.as_bytes())?;
        let frames = File::options()
            .create_new(true)
            .append(true)
            .open(&frames_path)
            .map_err(io_err(&frames_path))?;
        sync_dir(dir)?;
        let now = clock.now_us();
        Ok(SessionWriter {
            dir: dir.to_owned(),
            frames,
            frames_path,
            clock,
            sync_interval: Duration::from_secs(1),
            last_sync_us: now,
            pending: Vec::new(),
            dirty: false,
            syncs: 0,
            written: 0,
            jpeg_quality: 90,
            scratch: Vec::new(),
        })
    }

    /// Changes how often data is forced to disk.
    pub fn set_sync_interval(&mut self, d: Duration) {
        self.sync_interval = d;
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Number of syncs so far.
    pub fn syncs(&self) -> u64 {
        self.syncs
    }

    /// Number of pairs written.
    pub fn written(&self) -> u64 {
        self.written
    }

    fn write_file(&mut self, rel: &str, bytes: &[u8]) -> Result<(), SessionError> {
        let p = self.dir.join(rel);
        let mut f = File::create(&p).map_err(io_err(&p))?;
        f.write_all(bytes).map_err(io_err(&p))?;
        self.pending.push(f);
        Ok(())
    }

    /// Appends one pair. `left` and `right` are the encoded images (JPEG or PNG), stored
    /// byte for byte.
    #[allow(clippy::too_many_arguments)]
    pub fn append(
        &mut self,
        seq: u64,
        t_left_us: u64,
        t_right_us: u64,
        left: &[u8],
        right: &[u8],
        label: Option<Label>,
        truth: Option<TruthData<'_>>,
    ) -> Result<FrameRecord, SessionError> {
        let kind = |b: &[u8], eye: &str| {
            ImageKind::sniff(b).ok_or_else(|| SessionError::Frame {
                seq,
                reason: format!("{eye} image is neither JPEG nor PNG ({} bytes)", b.len()),
            })
        };
        let (kl, kr) = (kind(left, "left")?, kind(right, "right")?);
        let lrel = format!("left/{seq:06}.{}", kl.ext());
        let rrel = format!("right/{seq:06}.{}", kr.ext());
        self.write_file(&lrel, left)?;
        self.write_file(&rrel, right)?;
        let truth = match truth {
            None => None,
            Some(t) => {
                let tdir = self.dir.join("truth");
                if !tdir.exists() {
                    std::fs::create_dir_all(&tdir).map_err(io_err(&tdir))?;
                }
                let mut rec = TruthRecord {
                    disparity: None,
                    floor: None,
                    free_m: t.free_m,
                    pose: t.pose,
                    misalign_px: t.misalign_px,
                };
                if let Some(d) = t.disparity {
                    let rel = format!("truth/{seq:06}.disp.pfm");
                    let p = self.dir.join(&rel);
                    imageio::write_pfm(&p, d).map_err(|source| SessionError::Image {
                        path: p.clone(),
                        source,
                    })?;
                    self.pending.push(File::open(&p).map_err(io_err(&p))?);
                    rec.disparity = Some(rel);
                }
                if let Some(m) = t.floor {
                    let rel = format!("truth/{seq:06}.floor.png");
                    let p = self.dir.join(&rel);
                    imageio::write_gray(&p, m).map_err(|source| SessionError::Image {
                        path: p.clone(),
                        source,
                    })?;
                    self.pending.push(File::open(&p).map_err(io_err(&p))?);
                    rec.floor = Some(rel);
                }
                Some(rec)
            }
        };
        let rec = FrameRecord {
            seq,
            t_left_us,
            t_right_us,
            left: lrel,
            right: rrel,
            label,
            truth,
        };
        let mut line = serde_json::to_vec(&rec).map_err(|e| SessionError::Frame {
            seq,
            reason: e.to_string(),
        })?;
        line.push(b'\n');
        self.frames
            .write_all(&line)
            .map_err(io_err(&self.frames_path))?;
        self.dirty = true;
        self.written += 1;
        let now = self.clock.now_us();
        if now.saturating_sub(self.last_sync_us) >= self.sync_interval.as_micros() as u64 {
            self.sync()?;
        }
        Ok(rec)
    }

    /// Appends a [`StereoFrame`]: its encoded bytes when it has them, otherwise its images
    /// compressed as JPEG at [`SessionWriter::jpeg_quality`].
    pub fn append_frame(
        &mut self,
        f: &StereoFrame,
        truth: Option<TruthData<'_>>,
    ) -> Result<FrameRecord, SessionError> {
        let mut lbuf = std::mem::take(&mut self.scratch);
        let mut rbuf = Vec::new();
        let enc = |img: &Rgb, q: u8, out: &mut Vec<u8>| {
            imageio::encode_jpeg(img, q, out)
                .map_err(|reason| SessionError::Frame { seq: f.seq, reason })
        };
        let left: &[u8] = if f.left_encoded.is_empty() {
            enc(&f.left, self.jpeg_quality, &mut lbuf)?;
            &lbuf
        } else {
            &f.left_encoded
        };
        let right: &[u8] = if f.right_encoded.is_empty() {
            enc(&f.right, self.jpeg_quality, &mut rbuf)?;
            &rbuf
        } else {
            &f.right_encoded
        };
        let r = self.append(
            f.seq,
            f.t_left_us,
            f.t_right_us,
            left,
            right,
            f.label,
            truth,
        );
        self.scratch = lbuf;
        r
    }

    /// Forces everything written so far to disk.
    pub fn sync(&mut self) -> Result<(), SessionError> {
        for f in self.pending.drain(..) {
            f.sync_all().map_err(io_err(&self.dir))?;
        }
        if self.dirty {
            for sub in ["left", "right", "truth"] {
                let p = self.dir.join(sub);
                if p.exists() {
                    sync_dir(&p)?;
                }
            }
            self.frames.sync_data().map_err(io_err(&self.frames_path))?;
            self.dirty = false;
        }
        self.syncs += 1;
        self.last_sync_us = self.clock.now_us();
        Ok(())
    }

    /// Syncs and closes the session.
    pub fn close(mut self) -> Result<(), SessionError> {
        self.sync()
    }
}

impl Drop for SessionWriter {
    fn drop(&mut self) {
        if self.dirty || !self.pending.is_empty() {
            let _ = self.sync();
        }
    }
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), SessionError> {
    let mut f = File::create(path).map_err(io_err(path))?;
    f.write_all(bytes).map_err(io_err(path))?;
    f.sync_all().map_err(io_err(path))
}

fn sync_dir(dir: &Path) -> Result<(), SessionError> {
    File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(io_err(dir))
}

/// Something the reader tolerated and left out.
#[derive(Clone, Debug, PartialEq)]
pub enum ReadIssue {
    /// The last line of `frames.jsonl` was cut short (power loss while appending).
    TornLastLine { line: usize, bytes: usize },
    /// A frame at the tail whose image file is missing or truncated was dropped.
    IncompleteTailFrame { seq: u64, reason: String },
}

impl std::fmt::Display for ReadIssue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadIssue::TornLastLine { line, bytes } => {
                write!(
                    f,
                    "frames.jsonl line {line} is torn ({bytes} bytes); ignored"
                )
            }
            ReadIssue::IncompleteTailFrame { seq, reason } => {
                write!(f, "frame {seq} dropped: {reason}")
            }
        }
    }
}

/// A session read from disk.
#[derive(Clone, Debug)]
pub struct SessionReader {
    dir: PathBuf,
    meta: SessionMeta,
    frames: Vec<FrameRecord>,
    issues: Vec<ReadIssue>,
}

impl SessionReader {
    /// Opens the session in `dir`.
    pub fn open(dir: &Path) -> Result<Self, SessionError> {
        let meta_path = dir.join("session.toml");
        let text = std::fs::read_to_string(&meta_path).map_err(io_err(&meta_path))?;
        let meta: SessionMeta = toml::from_str(&text).map_err(|e| SessionError::Meta {
            path: meta_path.clone(),
            reason: e.to_string(),
        })?;
        if meta.rig.width == 0 || meta.rig.height == 0 {
            return Err(SessionError::Meta {
                path: meta_path,
                reason: format!("rig size {}x{}", meta.rig.width, meta.rig.height),
            });
        }
        let frames_path = dir.join("frames.jsonl");
        let bytes = std::fs::read(&frames_path).map_err(io_err(&frames_path))?;
        let mut frames = Vec::new();
        let mut issues = Vec::new();
        let n_lines = bytes.split(|&b| b == b'\n').count();
        for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
            let last = i + 1 == n_lines;
            if line.iter().all(|b| b.is_ascii_whitespace()) {
                continue;
            }
            match serde_json::from_slice::<FrameRecord>(line) {
                Ok(r) => {
                    check_rel(&r.left)
                        .and(check_rel(&r.right))
                        .map_err(|reason| SessionError::Record {
                            path: frames_path.clone(),
                            line: i + 1,
                            reason,
                        })?;
                    frames.push(r)
                }
                // A last line without its newline that does not parse was cut by a power loss.
                Err(_) if last => issues.push(ReadIssue::TornLastLine {
                    line: i + 1,
                    bytes: line.len(),
                }),
                Err(e) => {
                    return Err(SessionError::Record {
                        path: frames_path,
                        line: i + 1,
                        reason: e.to_string(),
                    });
                }
            }
        }
        // Drop tail frames whose images did not make it to disk.
        while let Some(r) = frames.last() {
            match check_images(dir, r) {
                Ok(()) => break,
                Err(reason) => {
                    issues.push(ReadIssue::IncompleteTailFrame { seq: r.seq, reason });
                    frames.pop();
                }
            }
        }
        Ok(SessionReader {
            dir: dir.to_owned(),
            meta,
            frames,
            issues,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }
    pub fn meta(&self) -> &SessionMeta {
        &self.meta
    }
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }
    /// What was tolerated while reading (torn line, dropped tail frames).
    pub fn issues(&self) -> &[ReadIssue] {
        &self.issues
    }
    /// Path of a file named in a record.
    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    /// Reads the ground-truth disparity of frame `i`, if the session has one.
    pub fn disparity(&self, i: usize) -> Result<Option<FloatMap>, SessionError> {
        let Some(rel) = self.frames[i]
            .truth
            .as_ref()
            .and_then(|t| t.disparity.as_ref())
        else {
            return Ok(None);
        };
        let p = self.path(rel);
        imageio::read_pfm(&p)
            .map(Some)
            .map_err(|source| SessionError::Image { path: p, source })
    }

    /// Reads the ground-truth floor mask of frame `i`, if the session has one.
    pub fn floor_mask(&self, i: usize) -> Result<Option<Gray>, SessionError> {
        let Some(rel) = self.frames[i].truth.as_ref().and_then(|t| t.floor.as_ref()) else {
            return Ok(None);
        };
        let p = self.path(rel);
        imageio::read_gray(&p)
            .map(Some)
            .map_err(|source| SessionError::Image { path: p, source })
    }
}

/// File names in records must stay inside the session.
fn check_rel(rel: &str) -> Result<(), String> {
    let p = Path::new(rel);
    if rel.is_empty()
        || p.is_absolute()
        || p.components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        Err(format!("file name {rel:?} leaves the session directory"))
    } else {
        Ok(())
    }
}

fn check_images(dir: &Path, r: &FrameRecord) -> Result<(), String> {
    for rel in [&r.left, &r.right] {
        let p = dir.join(rel);
        let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        let kind = ImageKind::sniff(&bytes)
            .ok_or_else(|| format!("{}: not a JPEG or PNG", p.display()))?;
        if !kind.looks_complete(&bytes) {
            return Err(format!(
                "{}: truncated ({} bytes)",
                p.display(),
                bytes.len()
            ));
        }
    }
    Ok(())
}

/// How fast a replay runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pace {
    /// At the recorded pace: pair `k` is delivered when the clock has advanced by
    /// `t_left(k) - t_left(0)` since the first pair.
    Recorded,
    /// As fast as the caller asks.
    Fast,
}

/// Plays a recorded session back as a [`FrameSource`].
pub struct ReplaySource {
    reader: SessionReader,
    next: usize,
    pace: Pace,
    clock: Arc<dyn Clock>,
    /// `(clock_us, t_left_us)` when the first pair was delivered.
    start: Option<(u64, u64)>,
    looping: bool,
}

impl ReplaySource {
    /// Opens the session in `dir`.
    pub fn open(dir: &Path, pace: Pace, clock: Arc<dyn Clock>) -> Result<Self, SessionError> {
        Ok(Self::new(SessionReader::open(dir)?, pace, clock))
    }

    pub fn new(reader: SessionReader, pace: Pace, clock: Arc<dyn Clock>) -> Self {
        ReplaySource {
            reader,
            next: 0,
            pace,
            clock,
            start: None,
            looping: false,
        }
    }

    /// Starts over at the end instead of ending.
    pub fn set_looping(&mut self, on: bool) {
        self.looping = on;
    }

    pub fn reader(&self) -> &SessionReader {
        &self.reader
    }

    /// Index of the record the next call delivers.
    pub fn position(&self) -> usize {
        self.next
    }

    fn load(
        &self,
        rel: &str,
        seq: u64,
        bytes: &mut Vec<u8>,
        img: &mut Rgb,
    ) -> Result<(), SourceError> {
        use std::io::Read;
        let p = self.reader.path(rel);
        bytes.clear();
        File::open(&p)
            .and_then(|mut f| f.read_to_end(bytes))
            .map_err(|e| SourceError::Corrupt {
                what: self.describe(),
                seq,
                reason: format!("{}: {e}", p.display()),
            })?;
        decode_rgb_into(bytes, img).map_err(|reason| SourceError::Corrupt {
            what: self.describe(),
            seq,
            reason: format!("{}: {reason}", p.display()),
        })?;
        let rig = &self.reader.meta.rig;
        if img.size() != (rig.width as usize, rig.height as usize) {
            return Err(SourceError::Corrupt {
                what: self.describe(),
                seq,
                reason: format!(
                    "{}: {}x{} image in a {}x{} session",
                    p.display(),
                    img.width(),
                    img.height(),
                    rig.width,
                    rig.height
                ),
            });
        }
        Ok(())
    }
}

impl FrameSource for ReplaySource {
    fn rig(&self) -> &Rig {
        &self.reader.meta.rig
    }

    fn next_into(&mut self, frame: &mut StereoFrame) -> Result<bool, SourceError> {
        if self.next >= self.reader.frames.len() {
            if !self.looping || self.reader.frames.is_empty() {
                return Ok(false);
            }
            self.next = 0;
            self.start = None;
        }
        let rec = self.reader.frames[self.next].clone();
        self.next += 1;
        if self.pace == Pace::Recorded {
            match self.start {
                None => self.start = Some((self.clock.now_us(), rec.t_left_us)),
                Some((c0, t0)) => {
                    let due = c0 + rec.t_left_us.saturating_sub(t0);
                    let now = self.clock.now_us();
                    if due > now {
                        self.clock.sleep(Duration::from_micros(due - now));
                    }
                }
            }
        }
        let mut lb = std::mem::take(&mut frame.left_encoded);
        let mut rb = std::mem::take(&mut frame.right_encoded);
        let r1 = self.load(&rec.left, rec.seq, &mut lb, &mut frame.left);
        let r2 = r1.and_then(|_| self.load(&rec.right, rec.seq, &mut rb, &mut frame.right));
        frame.left_encoded = lb;
        frame.right_encoded = rb;
        r2?;
        frame.seq = rec.seq;
        frame.t_left_us = rec.t_left_us;
        frame.t_right_us = rec.t_right_us;
        frame.label = rec.label;
        Ok(true)
    }

    fn describe(&self) -> String {
        format!("replay {}", self.reader.dir.display())
    }
}

#[cfg(test)]
mod tests;
