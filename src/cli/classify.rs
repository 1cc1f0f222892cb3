//! `navcam classify IMAGE... [--model M]`: runs the direction classifier on floor masks and prints
//! one line per image: the label and the four probabilities (Left, Straight, Right, Blocked).

use anyhow::Context;
use navcam::classify::{Classifier, DEFAULT_MODEL, top_label};
use navcam::imageio::read_gray;
use navcam::nav::Label;
use std::path::PathBuf;
use std::process::ExitCode;

/// Classify floor masks (255 floor, 0 other; any size: the centred square is used).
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
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut classifier = Classifier::load(&args.model).context("loading the classifier")?;
    for path in &args.images {
        let mask = read_gray(path)?;
        let p = classifier
            .classify(&mask)
            .with_context(|| format!("classifying {}", path.display()))?;
        let label = top_label(&p);
        if args.json {
            let probs: serde_json::Map<String, serde_json::Value> = Label::ALL
                .iter()
                .zip(p)
                .map(|(l, v)| (l.name().to_owned(), serde_json::json!(v)))
                .collect();
            println!(
                "{}",
                serde_json::json!({"image": path, "label": label.name(), "probabilities": probs})
            );
        } else {
            let probs: Vec<String> = Label::ALL
                .iter()
                .zip(p)
                .map(|(l, v)| format!("{}={v:.4}", l.name()))
                .collect();
            println!("{}\t{}\t{}", path.display(), label, probs.join(" "));
        }
    }
    Ok(ExitCode::SUCCESS)
}
