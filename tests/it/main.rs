//! navcam's integration tests, one module per area, built as one test binary.
//!
//! Every `tests/*.rs` file is a crate of its own that links the whole of navcam and tract, so
//! 26 such files cost 26 links and 26 copies of the generic code they instantiate, on the host
//! and again for the Pi (aarch64, release) in CI. Gathered here they link once, and the test
//! harness spreads all their tests over the machine's cores together. Run one area with
//! `cargo test --test it -- front_range::` (a name filter).
//!
//! The allocation tests (`tests/*_alloc.rs`) stay binaries of their own: each installs navcam's
//! counting allocator as the global one and holds a single test, so that nothing else in the
//! process allocates while it counts.

#[path = "../common/mod.rs"]
mod common;
#[path = "../stereo_common/mod.rs"]
mod stereo_common;

mod agent_cli;
mod agent_fusion;
mod calib_opencv;
mod capture_cli;
mod capture_fake;
mod capture_record;
mod classifier;
mod cli;
mod cli_classify;
mod cli_disparity;
mod cli_segment;
mod cnn_pipelines;
mod dashboard_cli;
mod front_range;
mod link;
mod link_protocol;
mod mjpeg;
mod pseudo_label;
mod segment;
mod session_data;
mod sim_cli;
mod sim_truth;
mod stereo_matchers;
mod stereo_pipeline;
mod wire_props;
mod wire_vectors;
