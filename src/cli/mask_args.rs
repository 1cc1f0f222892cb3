//! The options of `navcam eval` and `navcam classify` that say how floor masks (and
//! photographs) are stored: layout, floor value, camera, specks ([`MaskFormat`]).

use navcam::classify::layout::MaskLayout;
use navcam::classify::polarity::MaskPolarity;
use navcam::classify::prepare::MaskFormat;
use navcam::rig::CameraSpec;

#[derive(clap::Args)]
pub struct MaskArgs {
    /// How the floor masks (and photographs) lie on the camera's 4:3 frame: `auto` (a mask of
    /// the frame's aspect is the whole frame, any other a centred crop of it), `frame`, `crop` (a
    /// centred crop with square pixels, such as the thesis's 101x101 squares: the frame is rebuilt
    /// around it, its edges carried out) or `squash` (the whole frame resized to another aspect:
    /// stretched back). For eval's mask and segmenter pipelines.
    #[arg(long, default_value = "auto")]
    pub layout: MaskLayout,
    /// Which value marks the floor in ground-truth masks: `white` (navcam's masks), `black` (the
    /// thesis's, its figure 4.14) or `auto` (a mask whose top tenth is whiter than its bottom
    /// tenth is floor black, since a camera looking ahead sees walls at the top and the floor
    /// before the robot at the bottom; eval decides once for the data set by the majority of up
    /// to 64 masks, classify per mask). For eval's mask-gt, mask-geom, mask-fused.
    #[arg(long, default_value = "auto")]
    pub floor: MaskPolarity,
    /// The camera the data was recorded with, when it is not the product's (0.95 m up, pitched
    /// 25 deg down, 61 deg wide at 4:3): `height=M,pitch=DEG,hfov=DEG`, any of the three. The
    /// masks (ground truth or segmented) are redrawn as the product's camera sees the same floor
    /// before they are classified. For eval's mask and segmenter pipelines, and the agent (its
    /// stereo and geometry use the camera; its classifier reads the masks as they are).
    #[arg(long, default_value = "height=0.95,pitch=25,hfov=61")]
    pub camera: CameraSpec,
    /// Regions of a ground-truth mask under this many pixels, at 320x240, are specks and
    /// flipped before the mask is read: small holes in the floor and small floor islands (a
    /// non-floor region touching the frame's edge is kept). The default 30 removes
    /// salt-and-pepper noise and blobs of about 6 px across, as small as a 10 cm object 4 m
    /// away; larger values remove larger blobs but can erase a real small obstacle (250: a
    /// 10 cm cube 1.5 m ahead). 0 keeps every region. For eval's mask-gt, mask-geom, mask-fused.
    #[arg(long, default_value_t = 30)]
    pub speckle: usize,
}

impl MaskArgs {
    /// The format asked for, with `floor` in place of `--floor` (eval resolves `auto` once).
    pub fn format(&self, floor: MaskPolarity) -> MaskFormat {
        MaskFormat {
            layout: self.layout,
            floor,
            camera: self.camera,
            speckle: self.speckle,
        }
    }
}
