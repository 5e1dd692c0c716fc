//! Ctrl-C and SIGTERM, in one place: a live run must end in a safe stop of the arm, not a kill, so the signals set
//! a flag that the run loops poll instead of terminating the process.
//!
//! ```
//! let interrupted = esfp::interrupt::flag().expect("signal handlers");
//! assert!(!interrupted.load(std::sync::atomic::Ordering::SeqCst));
//! ```

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};

/// The flag that SIGINT and SIGTERM set, installed on first use and shared by every caller.
///
/// # Errors
/// The operating system refused the handlers; the message names the signal.
pub fn flag() -> Result<&'static AtomicBool, std::io::Error> {
    static FLAG: OnceLock<Result<Arc<AtomicBool>, String>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for (signal, name) in [
            (signal_hook::consts::SIGINT, "SIGINT"),
            (signal_hook::consts::SIGTERM, "SIGTERM"),
        ] {
            signal_hook::flag::register(signal, Arc::clone(&flag))
                .map_err(|e| format!("cannot handle {name}: {e}"))?;
        }
        Ok(flag)
    })
    .as_ref()
    .map(|flag| flag.as_ref())
    .map_err(|why| std::io::Error::other(why.clone()))
}
