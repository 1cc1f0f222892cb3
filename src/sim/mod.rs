//! The simulator: procedural indoor worlds seen through the product's stereo rig, with exact
//! ground truth (left disparity, floor mask, free distance per heading, direction label), a
//! dataset generator, a frame source, and a closed loop that drives a virtual Pepper with a
//! [`drive::Policy`].
//!
//! - [`world`]: floor plans, furniture, people, materials and lights from a seed; the blocking
//!   footprints behind free distance and collisions.
//! - [`render`]: ray-cast rendering of both eyes plus ground truth; camera effects.
//! - [`texture`]: procedural, baked, mip-mapped textures.
//! - [`geom`]: poses, primitives and the exact 2-D queries.
//! - [`dataset`]: pose sampling and `navcam sim dataset`.
//! - [`drive`]: the policy interface, the oracle and random policies, closed-loop driving.
//! - [`source`]: [`source::SimSource`], a walk through a world as a [`crate::source::FrameSource`].
//!
//! Everything is deterministic by seed: the same seed gives the same world, poses and bytes.

pub mod dataset;
pub mod drive;
pub mod geom;
pub mod render;
pub mod source;
pub mod texture;
pub mod world;

pub use geom::Pose;
pub use render::{Appearance, GroundTruth, Renderer, SurfaceClass};
pub use world::{World, WorldConfig};

use thiserror::Error;

/// Errors of the simulator's file-writing and driving layers.
#[derive(Debug, Error)]
pub enum SimError {
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Encode {
        path: std::path::PathBuf,
        reason: String,
    },
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    #[error("no free pose found in world {seed} after {tries} tries")]
    NoFreePose { seed: u64, tries: usize },
    #[error(
        "balancing failed: after {candidates} candidates the classes hold {counts:?} of {quota} each"
    )]
    Unbalanced {
        candidates: u64,
        counts: [u64; 4],
        quota: u64,
    },
    #[error("policy {policy}: {reason}")]
    Policy { policy: String, reason: String },
    #[error("invalid configuration: {0}")]
    Config(String),
}

/// Mixes a seed and an index into a new seed (splitmix64), for per-world and per-sample
/// random streams that do not depend on the order work is done in.
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(index.wrapping_mul(0xbf58_476d_1ce4_e5b9));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}
