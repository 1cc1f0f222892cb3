//! The per-frame pseudo-labelling path does not allocate: stereo, the plane search, the votes
//! and the label run on buffers made at construction (a counting global allocator checks it;
//! this binary holds a single test so nothing else runs meanwhile).

use navcam::alloc_count::{CountingAlloc, allocations};
use navcam::dataset::pseudo::{PseudoLabeler, PseudoParams};
use navcam::image::Gray;
use navcam::session::SessionReader;
use std::path::Path;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn labelling_a_pair_does_not_allocate() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sessions/sim-walk-doorway");
    let reader = SessionReader::open(&dir).unwrap();
    let rec = &reader.frames()[0];
    let left = navcam::imageio::read_rgb(&reader.path(&rec.left)).unwrap();
    let right = navcam::imageio::read_rgb(&reader.path(&rec.right)).unwrap();
    let mut lab = PseudoLabeler::new(&reader.meta().rig, None, PseudoParams::default()).unwrap();
    let mut out = Gray::default();
    lab.label(&left, &right, &mut out).unwrap();
    let before = allocations();
    let f = lab.label(&left, &right, &mut out).unwrap();
    assert_eq!(allocations() - before, 0, "{f:?}");
}
