//! `navcam cnn-inputs --data DIR --out DIR [--kind K]...`: writes, for every stereo pair of a
//! class-folder tree, the 101x101 inputs navcam's image CNNs see (`crate::cnn`), as
//! `OUT/LABEL/ID.KIND.png` (`rgb` and `disp-jet` colour, `disp-gray` grey): the training code
//! (`models/train/pipelines.py`) learns from exactly what the eval pipelines compute. The
//! disparity comes from navcam's SGM on the pair, never from the ground truth. Ends with one JSON
//! line (counts, seconds).

use anyhow::{Context, bail};
use navcam::cnn::{DisparityStage, InputImage, InputKind, InputMaker};
use navcam::imageio::{read_rgb, write_gray, write_rgb};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Class folders with *.left.png + *.right.png pairs.
    #[arg(long)]
    data: PathBuf,
    /// Where the inputs go (DIR/LABEL/ID.KIND.png).
    #[arg(long)]
    out: PathBuf,
    /// Inputs to write: rgb, disp-jet, disp-gray (default: all three; rgb-disp is rgb +
    /// disp-gray).
    #[arg(long = "kind", value_parser = parse_kind)]
    kinds: Vec<InputKind>,
    /// Keep files that already exist (resume an interrupted run).
    #[arg(long)]
    skip_existing: bool,
}

fn parse_kind(s: &str) -> Result<InputKind, String> {
    match InputKind::from_name(s) {
        Some(InputKind::RgbDisp) => {
            Err("rgb-disp is made of rgb and disp-gray; ask for those".into())
        }
        Some(k) => Ok(k),
        None => Err(format!("unknown input {s:?} (rgb, disp-jet, disp-gray)")),
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let kinds = if args.kinds.is_empty() {
        vec![InputKind::Rgb, InputKind::DispJet, InputKind::DispGray]
    } else {
        args.kinds.clone()
    };
    let samples = navcam::eval::read_class_folders(&args.data)?;
    let t0 = std::time::Instant::now();
    let mut makers: Vec<InputMaker> = kinds.iter().map(|k| InputMaker::new(*k)).collect();
    let mut stereo: Option<DisparityStage> = None;
    let (mut written, mut skipped, mut kept) = (0usize, 0usize, 0usize);
    for (i, s) in samples.iter().enumerate() {
        let (Some(lp), Some(rp)) = (&s.left, &s.right) else {
            skipped += 1;
            continue;
        };
        let dir = args.out.join(s.label.name());
        let path = |k: InputKind| dir.join(format!("{}.{}.png", s.id, k.name()));
        if args.skip_existing && kinds.iter().all(|k| path(*k).exists()) {
            kept += 1;
            continue;
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let left = read_rgb(lp)?;
        let right = read_rgb(rp)?;
        let disp = if kinds.iter().any(|k| k.needs_disparity()) {
            if stereo.as_ref().map(|st| st.size()) != Some(left.size()) {
                stereo = Some(DisparityStage::new(left.width(), left.height())?);
            }
            let st = stereo.as_mut().expect("built above");
            let n = st.num_disp();
            Some((
                st.compute(&left, &right)
                    .with_context(|| format!("sample {}", s.id))?,
                n,
            ))
        } else {
            None
        };
        for m in &mut makers {
            m.make(Some(&left), disp)?;
            let p = path(m.kind());
            match m.to_image() {
                InputImage::Rgb(img) => write_rgb(&p, &img)?,
                InputImage::Gray(img) => write_gray(&p, &img)?,
            }
        }
        written += 1;
        if (i + 1) % 500 == 0 {
            eprintln!(
                "navcam cnn-inputs: {}/{} ({:.0} s)",
                i + 1,
                samples.len(),
                t0.elapsed().as_secs_f64()
            );
        }
    }
    if written + kept == 0 {
        bail!(
            "no stereo pairs (*.left.png + *.right.png) under {}",
            args.data.display()
        );
    }
    println!(
        "{}",
        serde_json::json!({
            "written": written,
            "kept": kept,
            "skipped_without_pair": skipped,
            "kinds": kinds.iter().map(|k| k.name()).collect::<Vec<_>>(),
            "out": args.out,
            "seconds": t0.elapsed().as_secs_f64(),
        })
    );
    Ok(ExitCode::SUCCESS)
}
