//! Simulator speed: milliseconds to render one stereo pair with all its ground truth
//! (disparity, floor mask, surface classes, free distance, label), and to generate a world.
//! Run with `cargo bench --bench sim`; it prints numbers and asserts nothing.

use navcam::rig::Rig;
use navcam::sim::dataset::sample_pose;
use navcam::sim::{Appearance, GroundTruth, Renderer, World};
use navcam::source::StereoFrame;
use rand::SeedableRng;
use std::time::Instant;

fn main() {
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        let rig = Rig::default().scaled_to(w, h);
        let mut renderer = Renderer::new(&rig);
        let mut frame = StereoFrame::default();
        let mut gt = GroundTruth::default();
        let mut gen_ms = Vec::new();
        let mut pair_ms = Vec::new();
        let mut clean_ms = Vec::new();
        for seed in 0..4u64 {
            let t = Instant::now();
            let world = World::generate(seed);
            gen_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
            for _ in 0..15 {
                let pose = sample_pose(&world, &mut rng).0;
                let app = Appearance::random(&mut rng);
                let t = Instant::now();
                renderer.render(&world, &pose, &app, &mut frame, &mut gt);
                pair_ms.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                renderer.render(&world, &pose, &Appearance::clean(), &mut frame, &mut gt);
                clean_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let t = renderer.timings();
        let cpu = (t.cast_ns + t.shade_ns + t.truth_ns + t.develop_ns + t.jpeg_ns) as f64
            / t.pairs as f64
            / 1e6;
        println!(
            "sim {w}x{h}: stereo pair + ground truth: mean {:.2} ms, median {:.2} ms (camera effects incl. JPEG); \
             clean: mean {:.2} ms, median {:.2} ms (wall); CPU of both eye threads together {cpu:.2} ms per pair; \
             world generation: mean {:.1} ms",
            mean(&pair_ms),
            med(&mut pair_ms),
            mean(&clean_ms),
            med(&mut clean_ms),
            mean(&gen_ms)
        );
    }
}
