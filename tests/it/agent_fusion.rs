//! The agent's optional fusion of the classifier with its mask's geometry (`[agent]
//! fuse_geometry`): on the bundled walk's pairs, with the committed models, the decision stage
//! reads the fused probabilities (the label the geometry gives under geometry-only weights, the
//! committed weights' blend otherwise), and bad weights are build errors naming the file.

use navcam::agent::build::{BuildError, Models, build};
use navcam::agent::perceive::Perceiver;
use navcam::classify::geometry::{GeometryParams, MaskGeometry};
use navcam::classify::{NUM_CLASSES, top_label};
use navcam::clock::{Clock, MonotonicClock};
use navcam::config::Config;
use navcam::session::{Pace, ReplaySource};
use navcam::source::{FrameSource, StereoFrame};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::common;

/// The bundled walk's first `n` pairs and its rig.
fn walk(n: usize) -> (Vec<StereoFrame>, navcam::rig::Rig) {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let mut src = ReplaySource::open(&common::repo("data/demo-walk"), Pace::Fast, clock).unwrap();
    let rig = src.rig().clone();
    let mut frames = Vec::new();
    for _ in 0..n {
        let mut f = StereoFrame::with_size(rig.width as usize, rig.height as usize);
        assert!(src.next_into(&mut f).unwrap());
        frames.push(f);
    }
    (frames, rig)
}

fn config(fusion: &Path) -> Config {
    let mut cfg = Config::default();
    cfg.agent.fuse_geometry = true;
    cfg.models.classifier = common::repo("models/classifier_int8.onnx");
    cfg.models.segmenter = common::repo("models/segment_int8.onnx");
    cfg.models.fusion = fusion.to_path_buf();
    cfg
}

fn perceiver(fusion: &Path, rig: &navcam::rig::Rig) -> Result<Perceiver, BuildError> {
    build(&config(fusion), rig, None, Models::Required).map(|(p, _)| p)
}

/// Weights for the segmenter's masks that read only the geometry's label (weight 10).
fn geometry_only(dir: &Path) -> PathBuf {
    let rows: Vec<Vec<f32>> = (0..NUM_CLASSES)
        .map(|c| {
            let mut r = vec![0.0; NUM_CLASSES + 7 + NUM_CLASSES];
            r[NUM_CLASSES + 7 + c] = 10.0;
            r
        })
        .collect();
    let path = dir.join("geometry-only.json");
    let bias = vec![0.0f32; NUM_CLASSES];
    let json = serde_json::json!({"seg": {"weights": rows, "bias": bias}});
    std::fs::write(&path, json.to_string()).unwrap();
    path
}

#[test]
fn the_decision_reads_the_fused_probabilities() {
    let (frames, rig) = walk(24);
    let tmp = tempfile::tempdir().unwrap();
    let mut geo_only = perceiver(&geometry_only(tmp.path()), &rig).unwrap();
    let mut committed = perceiver(&common::repo("models/fusion.json"), &rig).unwrap();
    assert!(geo_only.has_fusion() && committed.has_fusion());
    let mut geometry = MaskGeometry::new(&rig, GeometryParams::default());
    let (mut moved, mut changed) = (0, 0);
    for f in &frames {
        let p = geo_only.perceive(f).unwrap();
        let (fused, net) = (p.probs.unwrap(), geo_only.network_probs().unwrap());
        let (label, _) = geometry.classify(geo_only.mask());
        assert_eq!(top_label(&fused), label, "frame {}", f.seq);
        assert!(fused[label.index()] > 0.99, "{fused:?}");
        moved += usize::from(fused.iter().zip(&net).any(|(a, b)| (a - b).abs() > 0.2));

        let p = committed.perceive(f).unwrap();
        let (fused, net2) = (p.probs.unwrap(), committed.network_probs().unwrap());
        assert_eq!(net, net2, "the same classifier on the same mask");
        assert!((fused.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        changed += usize::from(fused.iter().zip(&net).any(|(a, b)| (a - b).abs() > 0.05));
    }
    // The walk holds frames where the network is unsure (frames 20-22: 0.53-0.60 at most), so
    // reading only the geometry moves the probabilities there, and the committed weights move
    // them on some frame too (else the test would show nothing).
    assert!(
        moved > 0,
        "the geometry-only weights moved no frame's probabilities"
    );
    assert!(
        changed > 0,
        "the committed weights changed no frame's probabilities"
    );
}

#[test]
fn without_the_option_the_classifier_is_read_as_it_is() {
    let (frames, rig) = walk(2);
    let mut cfg = config(Path::new("/nonexistent/fusion.json"));
    cfg.agent.fuse_geometry = false;
    let (mut p, _) = build(&cfg, &rig, None, Models::Required).unwrap();
    assert!(!p.has_fusion());
    let out = p.perceive(&frames[0]).unwrap();
    assert_eq!(out.probs, p.network_probs());
}

/// The error and its sources, as the binary prints them (anyhow's alternate form).
fn chain(e: impl std::error::Error + Send + Sync + 'static) -> String {
    format!("{:#}", anyhow::Error::new(e))
}

#[test]
fn missing_or_broken_weights_are_errors_naming_the_file() {
    let (_, rig) = walk(1);
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("none.json");
    let e = perceiver(&missing, &rig)
        .err()
        .expect("a missing file fails");
    assert!(e.to_string().contains("none.json"), "{e}");

    let broken = tmp.path().join("broken.json");
    std::fs::write(&broken, "{\"seg\": {\"weights\": [[1.0]], \"bias\": [0]}}").unwrap();
    let e = perceiver(&broken, &rig).err().expect("a wrong shape fails");
    let text = chain(e);
    assert!(
        text.contains("broken.json") && text.contains("rows"),
        "{text}"
    );

    let no_entry = tmp.path().join("mask-only.json");
    std::fs::write(&no_entry, "{\"mask\": {\"weights\": [], \"bias\": []}}").unwrap();
    let e = perceiver(&no_entry, &rig)
        .err()
        .expect("no seg entry fails");
    let text = chain(e);
    assert!(text.contains("\"seg\""), "{text}");

    // Tools that tolerate missing models run without the fusion.
    let (p, _) = build(&config(&missing), &rig, None, Models::IfPresent).unwrap();
    assert!(!p.has_fusion());
}
