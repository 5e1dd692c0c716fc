//! The integration tests: one binary (linking MuJoCo, ONNX Runtime and rerun once instead of once per file), one
//! module per area. Run one area with `cargo test --test it twin_emulator::`, one test by its name.

mod bad_input_cli;
mod bad_input_protocol;
mod bad_input_video;
mod benchmark_cli;
mod benchmark_motion;
mod config_file;
mod demo_chain;
mod emulator_fuzz;
mod emulator_pty;
mod emulator_timing;
mod emulator_transcript;
mod estimate_inputs;
mod estimate_reference;
mod fuzz_targets;
// The structure-aware fuzzer is no part of the library: its sources are compiled in here (and into the
// `esfp-fuzz` runner), and its own unit tests run with this binary. The runner uses what the tests do not.
#[path = "../../fuzz/structured/mod.rs"]
#[allow(dead_code)]
mod fuzz;
mod hpstm_card;
mod hpstm_noise_parity;
mod hpstm_parity;
mod hpstm_uncertainty;
mod kinematics;
mod mapping_bench;
mod native;
mod record_connect;
mod record_readback;
mod record_report;
mod retarget_props;
mod run_bvh;
mod run_cli;
mod run_live_safety;
mod run_twin;
mod run_video_nobody;
mod smooth_cli;
mod soak;
mod stream_pty;
mod twin_emulator;
mod twin_model;
mod twin_render;
mod twin_warnings;
mod util;
