//! `navcam segment IMAGE... --out DIR [--model M] [--truth MASK...]`: runs the floor segmenter on
//! RGB images and writes each one's floor mask (255 floor, 0 other) at the image's own size as
//! `DIR/<stem>.mask.png`. Prints one line per image (the mask's path and its floor fraction, and
//! its IoU against a ground-truth mask given with `--truth`, in the same order; floor white or,
//! as the thesis drew them, black: `--floor`). An image of
//! another shape than the rig's frame is segmented inside the frame rebuilt around it
//! (`--layout`, [`navcam::classify::layout`]).

use anyhow::{Context, bail};
use navcam::classify::layout::{FrameFitter, MaskLayout};
use navcam::classify::polarity::MaskPolarity;
use navcam::image::Gray;
use navcam::imageio::{read_mask, read_rgb, write_gray};
use navcam::segment::{DEFAULT_MODEL, Segmenter, floor_iou};
use std::collections::HashSet;
use std::path::PathBuf;
use std::process::ExitCode;

/// Segment the floor in RGB images (PNG or JPEG, any size).
#[derive(clap::Args)]
pub struct Args {
    /// Input images.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Directory for the masks (created if missing); each is `<image stem>.mask.png`.
    #[arg(long)]
    out: PathBuf,
    /// The segmenter model (ONNX, int8 or float).
    #[arg(long, default_value = DEFAULT_MODEL)]
    model: PathBuf,
    /// Ground-truth floor masks, one per image in the same order: print the IoU of each.
    #[arg(long, num_args = 1..)]
    truth: Vec<PathBuf>,
    /// Print one JSON object per image instead of text.
    #[arg(long)]
    json: bool,
    /// How an image of another shape than the rig's 4:3 lies on its frame: auto (the frame's
    /// aspect: the whole frame; any other: a centred crop), frame, crop or squash (see `navcam
    /// eval --help`). The segmenter reads the rebuilt frame, at the scale it was trained on; the
    /// mask written is still the image's own.
    #[arg(long, default_value = "auto")]
    layout: MaskLayout,
    /// Which value marks the floor in the `--truth` masks: white (navcam's), black (the
    /// thesis's) or auto (told per mask; see `navcam eval --help`).
    #[arg(long, default_value = "auto")]
    floor: MaskPolarity,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if !args.truth.is_empty() && args.truth.len() != args.images.len() {
        bail!(
            "--truth has {} masks for {} images",
            args.truth.len(),
            args.images.len()
        );
    }
    let mut seg = Segmenter::load(&args.model).context("loading the segmenter")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut seen = HashSet::new();
    let mut fitter = FrameFitter::for_rig(args.layout, &navcam::rig::Rig::default());
    let (mut frame_mask, mut mask) = (Gray::default(), Gray::default());
    for (i, path) in args.images.iter().enumerate() {
        let stem = path
            .file_stem()
            .with_context(|| format!("{} has no file name", path.display()))?
            .to_string_lossy()
            .into_owned();
        if !seen.insert(stem.clone()) {
            bail!("two input images share the name {stem}: their masks would overwrite each other");
        }
        let rgb = read_rgb(path)?;
        let (frame, layout) = fitter.fit_rgb(&rgb);
        seg.segment(frame, &mut frame_mask)
            .with_context(|| format!("segmenting {}", path.display()))?;
        FrameFitter::unfit(&frame_mask, layout, rgb.size(), &mut mask);
        let out = args.out.join(format!("{stem}.mask.png"));
        write_gray(&out, &mask)?;
        let floor = mask.data().iter().filter(|&&v| v >= 128).count() as f64
            / mask.data().len().max(1) as f64;
        let (iou, truth_floor) = match args.truth.get(i) {
            Some(t) => {
                let mut truth = read_mask(t)?;
                let truth_floor = args.floor.apply(&mut truth);
                if truth.size() != mask.size() {
                    bail!(
                        "ground truth {} is {}x{}, image {} is {}x{}",
                        t.display(),
                        truth.width(),
                        truth.height(),
                        path.display(),
                        mask.width(),
                        mask.height()
                    );
                }
                (floor_iou(&mask, &truth), Some(truth_floor.name()))
            }
            None => (None, None),
        };
        if args.json {
            println!(
                "{}",
                serde_json::json!({"image": path, "mask": out, "floor_fraction": floor, "iou": iou, "layout": layout.name(), "truth_floor": truth_floor})
            );
        } else {
            let iou = iou.map(|v| format!("\tiou={v:.4}")).unwrap_or_default();
            println!(
                "{}\t{}\tfloor={floor:.4}{iou}",
                path.display(),
                out.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
