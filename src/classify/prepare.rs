//! From a mask or photograph as read to what the classifier and the geometry read: the product
//! camera's whole frame, floor white, free of specks.
//!
//! [`MaskFormat`] says how the data is stored; [`MaskPrep`] applies, in order, the floor value
//! ([`super::polarity`]), the layout on the camera's frame ([`super::layout`]), the redraw for
//! another camera ([`super::reproject`]) and, for ground-truth masks, speckle removal
//! ([`super::despeckle`]). `navcam eval`'s mask and segmenter pipelines and `navcam classify`
//! share it. Every stage keeps its buffers between masks.

use super::despeckle::Despeckle;
use super::layout::{FrameFitter, MaskLayout};
use super::polarity::MaskPolarity;
use super::reproject::FloorWarp;
use crate::image::{Gray, Rgb};
use crate::rig::{CameraSpec, Rig};

/// How masks (and photographs) are stored. The default is navcam's own data read as it is
/// (no speckle removal; the command line's default removes specks under 30 px).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MaskFormat {
    /// Where the masks (and photographs) lie on the camera's frame.
    pub layout: MaskLayout,
    /// Which value marks the floor in ground-truth masks (`Auto`: told per mask; `navcam eval`
    /// decides once per data set).
    pub floor: MaskPolarity,
    /// The camera the data was recorded with; masks of another than the product's are redrawn
    /// as the product's camera sees the floor.
    pub camera: CameraSpec,
    /// Regions of a ground-truth mask under this many pixels (at 320x240) are specks and
    /// flipped; 0 keeps every region.
    pub speckle: usize,
}

/// The stages of [`MaskFormat`], built once.
pub struct MaskPrep {
    fitter: FrameFitter,
    floor: MaskPolarity,
    warp: Option<FloorWarp>,
    despeckle: Option<Despeckle>,
}

impl MaskPrep {
    pub fn new(format: MaskFormat) -> MaskPrep {
        let product = Rig::default();
        let camera = format.camera.rig(product.width, product.height);
        MaskPrep {
            fitter: FrameFitter::for_rig(format.layout, &camera),
            floor: format.floor,
            warp: (!format.camera.is_product()).then(|| FloorWarp::new(format.camera, &product)),
            despeckle: (format.speckle > 0).then(|| Despeckle::new(format.speckle)),
        }
    }

    /// A ground-truth mask as the product's frame: `mask` is made floor white in place, then
    /// fitted, redrawn and despeckled. Returns the frame, the layout it was read with and the
    /// floor value it was read with.
    pub fn ground_truth<'a>(
        &'a mut self,
        mask: &'a mut Gray,
    ) -> (&'a Gray, MaskLayout, MaskPolarity) {
        let floor = self.floor.apply(mask);
        let (frame, layout) = self.fitter.fit(mask);
        let frame = match self.warp.as_mut() {
            Some(w) => w.warp(frame),
            None => frame,
        };
        let frame = match self.despeckle.as_mut() {
            Some(d) => d.clean(frame),
            None => frame,
        };
        (frame, layout, floor)
    }

    /// A photograph fitted to the camera's frame, as the segmenter should see it.
    pub fn photograph<'a>(&'a mut self, image: &'a Rgb) -> &'a Rgb {
        self.fitter.fit_rgb(image).0
    }

    /// The segmenter's mask of a [`MaskPrep::photograph`] frame as the product's frame (redrawn
    /// for another camera; not despeckled).
    pub fn segmented<'a>(&'a mut self, mask: &'a Gray) -> &'a Gray {
        match self.warp.as_mut() {
            Some(w) => w.warp(mask),
            None => mask,
        }
    }
}
