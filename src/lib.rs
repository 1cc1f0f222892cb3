//! # navcam: camera-only indoor navigation for a Pepper robot
//!
//! navcam runs on a Raspberry Pi in a camera mount on Pepper. Two Microsoft LifeCam Studio
//! webcams (a stereo pair with a 50 mm baseline) look at the floor ahead; navcam decides, frame
//! by frame, which way is free (Left / Straight / Right, turns of -30..30 degrees in 10-degree
//! steps, or Stop) and sends authenticated commands over UDP to a bridge on Pepper, which
//! acknowledges each finished move. It follows the 2019 Chalmers thesis "Computer Vision and
//! Machine Learning Based Navigation" and goes beyond it (stereo safety backup, int8 models on
//! the Pi, a simulator with exact ground truth, a secure link).
//!
//! ## The pipeline
//!
//! ```text
//!  capture ──► rectify ──► stereo ──► segment ──► classify ──► decide ──► link ──► robot bridge
//!  (source)    (calib)     (stereo)   (segment)   (classify)   (decide)   (link)   (deploy/pepper)
//! ```
//!
//! Each stage is a pure function of its inputs plus buffers it allocated once at construction;
//! all I/O sits at the edges behind traits, so the same code runs on the Pi, on recorded frames
//! and in the simulator:
//!
//! 1. **capture** ([`source`]): a [`source::FrameSource`] yields synchronised stereo pairs: the
//!    V4L2 camera pair on the Pi ([`capture`], V4L2 behind the `v4l` feature), a recorded session
//!    ([`session`]), or the simulator ([`sim`]).
//! 2. **rectify** ([`calib`]): undistort and rectify both eyes with lookup tables built once from
//!    an OpenCV calibration file, so that matching points lie on the same row.
//! 3. **stereo** ([`stereo`]): a semi-global matcher gives disparity, then depth, the floor plane,
//!    a stereo floor mask and the free distance per heading: the safety backup the thesis
//!    asked for ([`stereo::pipeline::StereoPipeline`]).
//! 4. **segment** ([`segment`]): a small int8 network (tract) segments the free floor from the left
//!    image alone.
//! 5. **classify** ([`classify`]): the thesis's PanoNavi-style CNN classifies the floor mask into
//!    Left / Straight / Right / Blocked.
//! 6. **decide** (`decide`): fuses the classifier's probabilities with stereo free space,
//!    applies safety rules (stop for near obstacles) and hysteresis, and gives a move with its
//!    reason. It remembers where the floor mask showed obstacles ([`memory`]), by dead
//!    reckoning, so they still count once they are in the blind zone at the robot's feet.
//! 7. **link** ([`wire`], [`link`]): the move is encoded with postcard, authenticated with a
//!    truncated HMAC-SHA256 and sent over UDP; the robot side executes each command at most once
//!    and stops on its own when the agent goes quiet.
//!
//! The thesis's other pipelines (CNNs on the colour image, on the stereo disparity, on both,
//! and on a pretrained backbone) are [`cnn`]; they are compared with these in `models/README.md`.
//!
//! Models run through one tract helper, [`nn`] (load and optimise once, reuse the state);
//! [`eval`] scores any pipeline on labelled data (`navcam eval --pipeline NAME`).
//!
//! The operator's web page (live view, Stop/Resume, labels) is [`dashboard`].
//!
//! Shared vocabulary: [`image`] (pixel buffers), [`rig`] (camera geometry and frames), [`nav`]
//! (headings, free distance, labels), [`clock`] (time as an input).

pub mod agent;
pub mod alloc_count;
pub mod calib;
pub mod capture;
pub mod classify;
pub mod clock;
pub mod cnn;
pub mod config;
pub mod dashboard;
pub mod dataset;
pub mod decide;
pub mod doctor;
pub mod draw;
pub mod eval;
pub mod image;
pub mod imageio;
pub mod link;
pub mod memory;
pub mod nav;
pub mod nn;
pub mod range;
pub mod rig;
pub mod segment;
pub mod session;
pub mod sim;
pub mod source;
pub mod stereo;
pub mod wire;
