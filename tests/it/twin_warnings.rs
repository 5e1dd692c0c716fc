//! Guards the zero-warnings model test in twin_model.rs: a broken state does make MuJoCo warn, and the twin's
//! counters report it. Alone in its own test binary because it switches off MuJoCo's log file (a process-wide
//! setting that must not change while another thread uses MuJoCo), so the warning is not written into the repo.

use esfp::twin::Twin;
use mujoco_rs::prelude::*;

#[test]
fn the_warning_counters_do_see_a_broken_state() {
    // SAFETY: this binary's only test; no other thread uses MuJoCo yet.
    unsafe {
        set_log_config(
            log_config()
                .with_logto_file(false)
                .with_logto_console(false),
        )
    };
    let mut twin = Twin::default_arm().unwrap();
    assert_eq!(twin.total_warnings(), 0);
    twin.data_mut().qpos_mut()[0] = f64::NAN;
    twin.advance(twin.timestep_s());
    assert!(twin.total_warnings() > 0, "{:?}", twin.warning_counts());
}
