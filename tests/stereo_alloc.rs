//! The per-frame path of the stereo stage does not allocate: rectification, matching (SGM and
//! SAD, and the second look at a denoised pair), post-processing, floor fit and free space run
//! on buffers made at construction. A
//! counting global allocator checks it (this binary holds a single test so nothing else runs
//! meanwhile).

#[path = "stereo_common/mod.rs"]
mod common;

use navcam::calib::{Rectifier, RectifyOptions, StereoCalibration};
use navcam::image::Gray;
use navcam::rig::Rig;
use navcam::stereo::pipeline::{PipelineConfig, StereoPipeline};
use navcam::stereo::sgm::Paths;
use navcam::stereo::{MatcherConfig, Method};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_per_frame_path_does_not_allocate() {
    let rig = Rig::default();
    let boxes = [common::SceneBox {
        x: (1.2, 1.5),
        y: (-0.2, 0.2),
        top: 0.3,
        plain: false,
    }];
    let (l, _, _) = common::render(&rig, &boxes, 5.0, false);
    let (r, _, _) = common::render(&rig, &boxes, 5.0, true);
    for (method, paths) in [
        (Method::Sgm, Paths::Five),
        (Method::Sgm, Paths::Eight),
        (Method::Sad, Paths::Five),
    ] {
        let mut config = PipelineConfig {
            matcher: MatcherConfig::new(method, 64, 1),
            ..Default::default()
        };
        config.matcher.sgm.paths = paths;
        let mut p = StereoPipeline::new(&rig, config).unwrap();
        p.process(&l, &r).unwrap();
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..2 {
            let out = p.process(&l, &r).unwrap();
            assert!(out.matched_fraction > 0.5);
        }
        let n = ALLOCS.load(Ordering::Relaxed) - before;
        assert_eq!(n, 0, "{method:?} {paths:?}: {n} allocations per two frames");
        // A pair that matches nothing (a covered lens) takes the second look at a denoised
        // copy (`MatcherConfig::denoise_below`), from buffers of its own as well.
        let dark = Gray::filled(l.width(), l.height(), 3);
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..2 {
            let out = p.process(&l, &dark).unwrap();
            assert!(out.denoised && out.matched_fraction < 0.25);
        }
        let n = ALLOCS.load(Ordering::Relaxed) - before;
        assert_eq!(
            n, 0,
            "{method:?} {paths:?}, second look: {n} allocations per two frames"
        );
    }

    // Rectification into caller-owned images.
    let calib = StereoCalibration::load(&common::data("stereo-calib/calib_mdrt.yml")).unwrap();
    let rect = Rectifier::new(&calib, (640, 480), RectifyOptions::default()).unwrap();
    let left = navcam::imageio::read_gray(&common::data("stereo-calib/left01.jpg")).unwrap();
    let right = navcam::imageio::read_gray(&common::data("stereo-calib/right01.jpg")).unwrap();
    let (mut a, mut b) = (Gray::new(640, 480), Gray::new(640, 480));
    let before = ALLOCS.load(Ordering::Relaxed);
    rect.rectify(&left, &right, &mut a, &mut b).unwrap();
    assert_eq!(ALLOCS.load(Ordering::Relaxed) - before, 0);
}
