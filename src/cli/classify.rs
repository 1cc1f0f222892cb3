//! `navcam classify IMAGE... [--model M] [--fused [--fusion F]] [--layout L] [--floor P]
//! [--camera C] [--speckle PX] [--classes C]`: runs the direction classifier on floor masks
//! (floor white, or floor black as the thesis drew them: [`navcam::classify::polarity`]; of
//! another camera than the product's: [`navcam::classify::reproject`]; specks removed first:
//! [`navcam::classify::despeckle`]) and prints one line per image: the label and the four
//! probabilities (Left, Straight, Right, Blocked). With `--fused`, the label and probabilities
//! are the network's combined with the mask's geometry ([`navcam::classify::fusion`], as `navcam
//! eval --pipeline mask-fused`), and the line also gives the network's and the geometry's own
//! labels.

use super::mask_args::MaskArgs;
use anyhow::Context;
use navcam::classify::fusion::{DEFAULT_FUSION, Fusion, MaskSource};
use navcam::classify::geometry::{GeometryParams, MaskGeometry};
use navcam::classify::prepare::MaskPrep;
use navcam::classify::{Classifier, DEFAULT_MODEL};
use navcam::imageio::read_mask;
use navcam::nav::{Label, LabelSet};
use std::path::PathBuf;
use std::process::ExitCode;

/// Classify floor masks (255 floor, 0 other, or the thesis's floor-black masks: `--floor`; any
/// size: a mask of the rig's 4:3 aspect is its whole frame, any other is read as `--layout`
/// says).
#[derive(clap::Args)]
pub struct Args {
    /// Floor mask images (PNG or JPEG).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// The classifier model (ONNX, int8 or float).
    #[arg(long, default_value = DEFAULT_MODEL)]
    model: PathBuf,
    /// Print one JSON object per image instead of text.
    #[arg(long)]
    json: bool,
    /// Combine the network with the mask's geometry (the fused label of `eval --pipeline
    /// mask-fused`).
    #[arg(long)]
    fused: bool,
    /// The fusion weights for `--fused`.
    #[arg(long, default_value = DEFAULT_FUSION)]
    fusion: PathBuf,
    #[command(flatten)]
    masks: MaskArgs,
    /// The classes the label is chosen from: `all`, or names joined by commas
    /// (`Left,Straight,Right` for the thesis's three classes); the probabilities printed are
    /// all four.
    #[arg(long, default_value = "all")]
    classes: LabelSet,
}

fn named(p: &[f32; 4]) -> serde_json::Map<String, serde_json::Value> {
    Label::ALL
        .iter()
        .zip(p)
        .map(|(l, v)| (l.name().to_owned(), serde_json::json!(v)))
        .collect()
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut classifier = Classifier::load(&args.model).context("loading the classifier")?;
    let mut fusion = if args.fused {
        let fusion = Fusion::load(&navcam::nn::locate(&args.fusion), MaskSource::GroundTruth)
            .context("loading the fusion weights")?;
        let geometry = MaskGeometry::new(&navcam::rig::Rig::default(), GeometryParams::default());
        Some((fusion, geometry))
    } else {
        None
    };
    let mut prep = MaskPrep::new(args.masks.format(args.masks.floor));
    for path in &args.images {
        let mut raw = read_mask(path)?;
        let (mask, layout, floor) = prep.ground_truth(&mut raw);
        let net = classifier
            .classify(mask)
            .with_context(|| format!("classifying {}", path.display()))?;
        let (p, parts) = match fusion.as_mut() {
            Some((fusion, geometry)) => {
                let (geom, free) = geometry.classify(mask);
                (fusion.fuse(&net, &free, geom), Some((geom, free)))
            }
            None => (net, None),
        };
        let label = args.classes.top(&p);
        if args.json {
            let mut v = serde_json::json!({"image": path, "label": label.name(), "probabilities": named(&p), "layout": layout.name(), "floor": floor.name()});
            if let Some((geom, free)) = parts {
                v["network"] = serde_json::json!({"label": args.classes.top(&net).name(), "probabilities": named(&net)});
                v["geometry"] = serde_json::json!({"label": geom.name(), "free_m": free});
            }
            println!("{v}");
        } else {
            let probs: Vec<String> = Label::ALL
                .iter()
                .zip(p)
                .map(|(l, v)| format!("{}={v:.4}", l.name()))
                .collect();
            match parts {
                Some((geom, _)) => println!(
                    "{}\t{}\t{}\tnetwork={} geometry={}",
                    path.display(),
                    label,
                    probs.join(" "),
                    args.classes.top(&net),
                    geom
                ),
                None => println!("{}\t{}\t{}", path.display(), label, probs.join(" ")),
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
