//! `navcam eval --data DIR [--pipeline NAME] [--model M] [--segmenter M] [--config F]
//! [--layout L] [--floor auto|white|black] [--camera height=M,pitch=DEG,hfov=DEG] [--speckle PX]
//! [--classes C] [--confusion-png P]`: scores a pipeline
//! on labelled class folders. Prints accuracy, recall per class and the confusion matrix, writes
//! the matrix as a PNG on request, and ends with one JSON line (`accuracy`, `per_class_recall`,
//! `confusion`, `n`). Without `--pipeline`, the first sample decides: stereo pairs get the agent,
//! floor masks (`*.floor.png` or plain black-and-white images) `mask-fused`, photographs
//! `seg-fused` (the classifier and the mask's geometry combined).

use super::mask_args::MaskArgs;
use anyhow::Context;
use navcam::classify::layout::MaskLayout;
use navcam::classify::polarity::MaskPolarity;
use navcam::config::Config;
use navcam::eval::{self, PipelineConfig, PipelineKind, Summary};
use navcam::nav::{Label, LabelSet};
use std::path::PathBuf;
use std::process::ExitCode;

/// Score a pipeline on labelled data (DIR/{Left,Straight,Right[,Blocked]}/, folder names in any case).
#[derive(clap::Args)]
pub struct Args {
    /// The class-folder tree to score on. Per sample: `NAME.left.png` + `NAME.right.png`
    /// (a stereo pair), a floor mask `NAME.floor.png` (or `NAME.mask.png`, `NAME_mask.png`,
    /// `NAME-mask.png`), or one plain image (`NAME.png` / `.jpg`: a mask or a photograph).
    #[arg(long)]
    data: PathBuf,
    /// Which pipeline makes the predictions. `agent` (the default): exactly the agent's
    /// decision on each stereo pair (*.left.png with *.right.png beside it: stereo, floor mask,
    /// classifier, fusion and safety; a Stop counts as Blocked unless it turns). `mask-gt`: the
    /// classifier on each sample's ground-truth floor mask (*.floor.png). `seg`: the segmenter,
    /// then the classifier. `mask-geom` / `seg-geom`: no network, the label rule on the free
    /// distances the ground-truth / segmented mask shows. `mask-fused` / `seg-fused`: the
    /// classifier and that geometry combined (the best on masks and photographs). The thesis's image CNNs: `disp-jet`, `disp-gray` (navcam's SGM
    /// disparity of the pair as a JET / grey image), `rgb` (the left image), `branched` (both),
    /// `transfer` (pretrained EfficientNet-Lite0 layers on the left image). Left out, it is
    /// chosen by the data: `agent` for stereo pairs, `mask-fused` for floor masks (`*.floor.png`,
    /// or plain images that are black and white), `seg-fused` for plain photographs.
    #[arg(long, value_parser = parse_pipeline)]
    pipeline: Option<PipelineKind>,
    /// The direction classifier's model (default: the config's [models] classifier); for the
    /// image-CNN pipelines, their model (default: models/cnn_NAME_int8.onnx).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The agent's configuration (decide, stereo, models; see `navcam config --print-defaults`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The floor segmenter's model (default: the config's [models] segmenter).
    #[arg(long)]
    segmenter: Option<PathBuf>,
    /// The fusion weights of `mask-fused` / `seg-fused`.
    #[arg(long, default_value = navcam::classify::fusion::DEFAULT_FUSION)]
    fusion: PathBuf,
    #[command(flatten)]
    masks: MaskArgs,
    /// The classes predicted and scored: `auto` (all four if any sample is Blocked, else Left,
    /// Straight and Right, as the thesis's data), `all`, or names joined by commas
    /// (`Left,Straight,Right`). A pipeline's prediction is its most probable class among them;
    /// a hard decision outside them (the agent's Stop) counts as it is.
    #[arg(long, default_value = "auto", value_parser = parse_classes)]
    classes: Classes,
    /// Write the confusion matrix as a PNG here.
    #[arg(long)]
    confusion_png: Option<PathBuf>,
    /// Print every sample's prediction.
    #[arg(long)]
    verbose: bool,
}

/// `--classes`: `None` for `auto`.
#[derive(Clone, Copy)]
struct Classes(Option<LabelSet>);

fn parse_classes(s: &str) -> Result<Classes, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(Classes(None));
    }
    s.parse().map(|c| Classes(Some(c)))
}

fn parse_pipeline(s: &str) -> Result<PipelineKind, String> {
    s.parse().map_err(|e: eval::EvalError| e.to_string())
}

/// The pipeline for data given without `--pipeline`, judged by the first sample, and why.
fn choose_pipeline(samples: &[eval::Sample]) -> anyhow::Result<(PipelineKind, &'static str)> {
    let Some(s) = samples.first() else {
        return Ok((PipelineKind::Agent, "the default"));
    };
    if s.left.is_some() && s.right.is_some() {
        return Ok((PipelineKind::Agent, "the samples are stereo pairs"));
    }
    if s.floor.is_some() {
        return Ok((
            PipelineKind::MaskFused,
            "the samples are floor masks (*.floor.png)",
        ));
    }
    if let Some(p) = s.left_image() {
        let img =
            navcam::imageio::read_gray(p).with_context(|| format!("reading {}", p.display()))?;
        if s.left.is_none() && eval::dataset::is_mask(&img) {
            return Ok((
                PipelineKind::MaskFused,
                "the samples are black-and-white floor masks",
            ));
        }
        return Ok((PipelineKind::SegFused, "the samples are single photographs"));
    }
    Ok((PipelineKind::Agent, "the default"))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let samples = eval::read_class_folders(&args.data)?;
    let (pipeline_kind, why) = match args.pipeline {
        Some(k) => (k, "as asked"),
        None => choose_pipeline(&samples)?,
    };
    let agent = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let (classes, classes_why) = match args.classes.0 {
        Some(c) => (c, "as asked"),
        None if eval::classes_of(&samples) == LabelSet::ALL => {
            (LabelSet::ALL, "the data has Blocked samples")
        }
        None => (LabelSet::DIRECTIONS, "no Blocked samples"),
    };
    // Every ground-truth mask of the set is read with one polarity, decided here.
    let floor = if pipeline_kind.reads_gt_masks() {
        let (floor, votes, n) =
            eval::vote_polarity(&samples, args.masks.floor, 64, pipeline_kind.name())?;
        Some(match (args.masks.floor, n) {
            (MaskPolarity::Auto, n) if n > 0 => (floor, format!("{votes} of {n} masks say so")),
            (MaskPolarity::Auto, _) => (floor, "no masks to tell by".to_owned()),
            _ => (floor, "as asked".to_owned()),
        })
    } else {
        None
    };
    let cnn = pipeline_kind.cnn_input().is_some();
    let config = PipelineConfig {
        cnn_model: if cnn { args.model.clone() } else { None },
        classifier_model: args
            .model
            .clone()
            .filter(|_| !cnn)
            .unwrap_or_else(|| agent.models.classifier.clone()),
        segmenter_model: args
            .segmenter
            .clone()
            .unwrap_or_else(|| agent.models.segmenter.clone()),
        agent,
        fusion: args.fusion.clone(),
        masks: args
            .masks
            .format(floor.as_ref().map_or(MaskPolarity::Auto, |f| f.0)),
    };
    // The layout matters (and is reported) only for pipelines that read masks or photographs.
    let layout = pipeline_kind.reads_masks().then_some(args.masks.layout);
    let camera = (!args.masks.camera.is_product()).then_some(args.masks.camera);
    if camera.is_some() && pipeline_kind.cnn_input().is_some() {
        anyhow::bail!(
            "--camera redraws floor masks, which pipeline {pipeline_kind} does not read \
             (it is for the agent, mask and segmenter pipelines)"
        );
    }
    let mut pipeline = eval::build(pipeline_kind, &config)
        .with_context(|| format!("building pipeline {pipeline_kind}"))?;
    eprintln!(
        "navcam eval: {} samples from {}, pipeline {} ({}; {why}){}{}{}",
        samples.len(),
        args.data.display(),
        pipeline_kind,
        pipeline_kind.describe(),
        layout
            .map(|l| format!(", mask layout {l}"))
            .unwrap_or_default(),
        camera
            .map(|c| format!(", the data's camera {c} (masks redrawn for the product's)"))
            .unwrap_or_default(),
        floor
            .as_ref()
            .map(|(f, why)| format!(", floor {f} in the masks ({why})"))
            .unwrap_or_default()
    );
    eprintln!("navcam eval: classes {classes} ({classes_why})");
    let verbose = args.verbose;
    let c = eval::evaluate(
        pipeline.as_mut(),
        &samples,
        classes,
        |s, p, predicted, why| {
            if verbose {
                match why {
                    Some(w) => println!("{}/{}\t{}\t{w}", s.label, s.id, predicted),
                    None => println!("{}/{}\t{}\t{:.3?}", s.label, s.id, predicted, p),
                }
            }
        },
    )?;
    let mut summary = Summary::new(pipeline_kind.name(), &c);
    summary.layout = layout.map(MaskLayout::name);
    summary.floor = floor.map(|(f, _)| f.name());
    summary.classes = classes.to_string();
    summary.camera = camera.map(|c| c.to_string());
    summary.speckle = pipeline_kind.reads_gt_masks().then_some(args.masks.speckle);
    let acc = c.accuracy().unwrap_or(0.0);
    println!("accuracy {:.2} % ({} samples)", acc * 100.0, c.n());
    for l in Label::ALL {
        match c.recall(l) {
            Some(r) => println!(
                "recall {:<8} {:6.2} % of {}",
                l.name(),
                r * 100.0,
                c.support(l)
            ),
            None => println!("recall {:<8}      - (no samples)", l.name()),
        }
    }
    println!(
        "confusion (rows: true, columns: predicted)\n{}",
        c.to_table()
    );
    if let Some(png) = &args.confusion_png {
        let title = format!(
            "{}: accuracy {:.2} %, n = {}",
            pipeline_kind,
            acc * 100.0,
            c.n()
        );
        navcam::imageio::write_rgb(png, &eval::render::confusion_image(&c, &title))?;
        eprintln!("navcam eval: wrote {}", png.display());
    }
    println!("{}", serde_json::to_string(&summary)?);
    Ok(ExitCode::SUCCESS)
}
