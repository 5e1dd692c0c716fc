//! Our own structure-aware fuzzer for the parsers that read outside input; not part of the library. Its sources are
//! compiled into the two programs that use them: `src/bin/esfp-fuzz.rs` (the runner, `scripts/fuzz`) and the
//! integration tests (`tests/it/fuzz_targets.rs`), both with `#[path]`, so they reach the library only through its
//! public paths. The coverage-guided libFuzzer targets of the same parsers are the cargo-fuzz crate beside this
//! folder (`fuzz/Cargo.toml`, `fuzz/fuzz_targets/`), which needs a nightly toolchain.
//!
//! Each target gets a mutation fuzzer that works on stable Rust: a corpus seeded from real files, mutations that know about bytes, lines,
//! tokens and numbers (flips, splices, truncation, NaN/Inf and extreme values, target dictionaries), and a cheap
//! feedback signal in place of coverage: an input whose *outcome* (the error kind and message shape, or `ok`) was
//! never seen before joins the corpus. Every input runs under `catch_unwind`; a panic is written to a file with
//! the input that caused it. Aborts (allocation failure, stack overflow) cannot be caught, so the input under
//! test is also written out by a signal handler before the process dies.

pub mod mutate;
pub mod targets;

use std::collections::HashSet;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

pub use mutate::Mutator;
pub use targets::{TARGETS, Target, target};

/// What one execution of a target said, reduced to a shape (numbers and quoted text removed) so that the set of
/// distinct outcomes stays small and meaningful.
pub type Outcome = String;

/// Settings of one fuzzing run.
#[derive(Debug, Clone)]
pub struct FuzzConfig {
    /// Inputs to execute (seeds first, then mutants of the corpus).
    pub inputs: u64,
    /// Seed of the mutator's random numbers: the same seed gives the same inputs.
    pub seed: u64,
    /// Largest input the mutator produces, bytes.
    pub max_len: usize,
    /// Largest corpus (seeds included).
    pub max_corpus: usize,
    /// Where failing inputs are written (`<target>-<n>.input` and `.txt`); `None` keeps them in memory only.
    pub failures_dir: Option<PathBuf>,
    /// Stop at the first failure instead of counting on.
    pub stop_on_failure: bool,
}

impl Default for FuzzConfig {
    fn default() -> Self {
        FuzzConfig {
            inputs: 10_000,
            seed: 0x00E5_F9F0,
            max_len: 16 * 1024,
            max_corpus: 1024,
            failures_dir: None,
            stop_on_failure: false,
        }
    }
}

/// One input that made a target panic.
#[derive(Debug, Clone)]
pub struct Failure {
    /// Which input of the run it was (0-based, seeds first).
    pub index: u64,
    /// The panic's message.
    pub message: String,
    /// The input's bytes.
    pub input: Vec<u8>,
    /// Where it was written, when the run had a failures folder.
    pub saved_to: Option<PathBuf>,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct FuzzReport {
    /// The target's name.
    pub target: &'static str,
    /// Inputs executed.
    pub inputs: u64,
    /// Wall time of the run.
    pub elapsed: Duration,
    /// Seed inputs the target supplied (plus the stored regressions).
    pub seeds: usize,
    /// Corpus size at the end: the inputs kept because they gave a new outcome shape.
    pub corpus: usize,
    /// Distinct outcome shapes seen.
    pub distinct_outcomes: usize,
    /// Every input that panicked.
    pub failures: Vec<Failure>,
}

impl FuzzReport {
    /// Throughput of the run, inputs per second of wall time.
    pub fn inputs_per_s(&self) -> f64 {
        self.inputs as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// The message of the panic being unwound, captured by our hook instead of printed (a million inputs must not
/// flood the terminal).
static LAST_PANIC: Mutex<Option<String>> = Mutex::new(None);

fn install_quiet_panic_hook() -> Box<dyn Fn(&std::panic::PanicHookInfo<'_>) + Sync + Send> {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let location = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let payload = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(non-text panic payload)".to_string());
        if let Ok(mut slot) = LAST_PANIC.lock() {
            *slot = Some(format!("{payload}{location}"));
        }
    }));
    previous
}

/// Runs `config.inputs` mutated inputs through `target` and reports; never panics itself.
pub fn run(target: &Target, config: &FuzzConfig) -> FuzzReport {
    let mut rng = StdRng::seed_from_u64(config.seed ^ fnv(target.name.as_bytes()));
    let mut corpus: Vec<Vec<u8>> = (target.seeds)();
    corpus.retain(|seed| seed.len() <= config.max_len.max(1));
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let seeds = corpus.len();
    let mutator = Mutator::new(target.dictionary, config.max_len);
    let mut outcomes: HashSet<Outcome> = HashSet::new();
    let mut failures = Vec::new();
    if let Some(dir) = &config.failures_dir {
        abort_guard::arm(dir, target.name);
    }
    let previous_hook = install_quiet_panic_hook();
    let started = Instant::now();
    let mut executed = 0;
    // Seeds run unmutated first: a seed that fails is the clearest report of all.
    let seed_inputs: Vec<Vec<u8>> = corpus.clone();
    for index in 0..config.inputs {
        let input = match seed_inputs.get(index as usize) {
            Some(seed) => seed.clone(),
            None => {
                // A quarter of the mutants start from a seed, so the structure of real files is never lost.
                let pick = |rng: &mut StdRng| {
                    if rng.random_bool(0.25) {
                        rng.random_range(0..seeds)
                    } else {
                        rng.random_range(0..corpus.len())
                    }
                };
                let base = &corpus[pick(&mut rng)];
                let other = &corpus[pick(&mut rng)];
                mutator.mutate(&mut rng, base, other)
            }
        };
        abort_guard::set_current(&input);
        let result = catch_unwind(AssertUnwindSafe(|| (target.execute)(&input)));
        executed += 1;
        match result {
            Ok(outcome) => {
                if outcomes.len() < 100_000 && outcomes.insert(outcome) {
                    if corpus.len() < config.max_corpus {
                        corpus.push(input);
                    } else {
                        let victim = rng.random_range(seeds..corpus.len().max(seeds + 1));
                        if let Some(slot) = corpus.get_mut(victim) {
                            *slot = input;
                        }
                    }
                }
            }
            Err(_) => {
                let message = LAST_PANIC
                    .lock()
                    .ok()
                    .and_then(|mut slot| slot.take())
                    .unwrap_or_else(|| "panic".to_string());
                let saved_to = config
                    .failures_dir
                    .as_deref()
                    .and_then(|dir| save_failure(dir, target.name, index, &message, &input));
                failures.push(Failure {
                    index,
                    message,
                    input,
                    saved_to,
                });
                if config.stop_on_failure {
                    break;
                }
            }
        }
    }
    let elapsed = started.elapsed();
    abort_guard::disarm();
    std::panic::set_hook(previous_hook);
    FuzzReport {
        target: target.name,
        inputs: executed,
        elapsed,
        seeds,
        corpus: corpus.len(),
        distinct_outcomes: outcomes.len(),
        failures,
    }
}

fn save_failure(
    dir: &Path,
    target: &str,
    index: u64,
    message: &str,
    input: &[u8],
) -> Option<PathBuf> {
    std::fs::create_dir_all(dir).ok()?;
    let path = dir.join(format!("{target}-{index}.input"));
    std::fs::write(&path, input).ok()?;
    std::fs::write(path.with_extension("txt"), format!("{message}\n")).ok()?;
    Some(path)
}

/// FNV-1a, to give each target its own random stream from one seed.
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
        (hash ^ u64::from(*byte)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Reduces an error message to its shape: quoted text goes, and only the first plain words stay (a word with a
/// digit, a path or a stray character in it is dropped), so that "line 7: `x` bad" and "line 9: `yy` bad" are one
/// outcome and mutated junk echoed in a message does not make every input look new.
pub fn shape(message: &str) -> Outcome {
    let mut unquoted = String::with_capacity(message.len().min(400));
    let mut quote: Option<char> = None;
    for c in message.chars().take(400) {
        match quote {
            Some(open) if c == open => quote = None,
            Some(_) => {}
            None if matches!(c, '`' | '"' | '\'') => quote = Some(c),
            None => unquoted.push(c),
        }
    }
    unquoted
        .split(|c: char| c.is_whitespace() || matches!(c, ',' | ':' | ';' | '(' | ')'))
        .filter(|word| !word.is_empty() && word.chars().all(|c| c.is_ascii_alphabetic()))
        .take(10)
        .collect::<Vec<_>>()
        .join(" ")
}

/// Saves the input under test when the process dies of a signal (abort on allocation failure, stack overflow,
/// segmentation fault), which `catch_unwind` cannot see.
mod abort_guard {
    use std::ffi::CString;
    use std::path::Path;
    use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicUsize, Ordering};

    static ARMED: AtomicBool = AtomicBool::new(false);
    static INPUT: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
    static INPUT_LEN: AtomicUsize = AtomicUsize::new(0);
    static PATH: AtomicPtr<libc::c_char> = AtomicPtr::new(std::ptr::null_mut());
    /// The inputs are kept alive here while their pointer is published.
    static KEEP: std::sync::Mutex<Vec<u8>> = std::sync::Mutex::new(Vec::new());

    extern "C" fn on_fatal_signal(signal: libc::c_int) {
        // Only async-signal-safe calls: open, write, close, then the default action.
        let path = PATH.load(Ordering::SeqCst);
        if ARMED.load(Ordering::SeqCst) && !path.is_null() {
            // SAFETY: `path` is a NUL-terminated string leaked in `arm`, and `INPUT` points at `INPUT_LEN` bytes
            // owned by `KEEP`, which is only replaced between executions.
            unsafe {
                let fd = libc::open(path, libc::O_WRONLY | libc::O_CREAT | libc::O_TRUNC, 0o644);
                if fd >= 0 {
                    let data = INPUT.load(Ordering::SeqCst);
                    let len = INPUT_LEN.load(Ordering::SeqCst);
                    if !data.is_null() {
                        libc::write(fd, data as *const libc::c_void, len);
                    }
                    libc::close(fd);
                }
            }
        }
        // SAFETY: restoring the default disposition and re-raising is the documented way to die of the signal.
        unsafe {
            libc::signal(signal, libc::SIG_DFL);
            libc::raise(signal);
        }
    }

    pub fn arm(dir: &Path, target: &str) {
        if std::fs::create_dir_all(dir).is_err() {
            return;
        }
        let path = dir.join(format!("{target}-crash.input"));
        let Ok(text) = CString::new(path.to_string_lossy().into_owned()) else {
            return;
        };
        PATH.store(text.into_raw(), Ordering::SeqCst);
        let handler: extern "C" fn(libc::c_int) = on_fatal_signal;
        // SAFETY: the handler only uses async-signal-safe functions (see above).
        unsafe {
            for signal in [libc::SIGABRT, libc::SIGSEGV, libc::SIGBUS, libc::SIGILL] {
                libc::signal(signal, handler as libc::sighandler_t);
            }
        }
        ARMED.store(true, Ordering::SeqCst);
    }

    pub fn set_current(input: &[u8]) {
        if !ARMED.load(Ordering::SeqCst) {
            return;
        }
        if let Ok(mut keep) = KEEP.lock() {
            keep.clear();
            keep.extend_from_slice(input);
            INPUT_LEN.store(keep.len(), Ordering::SeqCst);
            INPUT.store(keep.as_mut_ptr(), Ordering::SeqCst);
        }
    }

    pub fn disarm() {
        ARMED.store(false, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_ignore_numbers_and_quoted_text() {
        assert_eq!(
            shape("a.json: line 7, column 3: `x` bad"),
            shape("a.json: line 12, column 9: `yy` bad")
        );
        assert_ne!(shape("missing field"), shape("unknown field"));
    }

    #[test]
    fn a_panicking_target_is_reported_with_its_input() {
        fn seeds() -> Vec<Vec<u8>> {
            vec![b"fine".to_vec(), b"boom".to_vec()]
        }
        fn execute(input: &[u8]) -> Outcome {
            if input.starts_with(b"boom") {
                panic!("found it");
            }
            "ok".into()
        }
        let target = Target {
            name: "selftest",
            about: "panics on `boom`",
            seeds,
            execute,
            dictionary: &[],
        };
        let report = run(
            &target,
            &FuzzConfig {
                inputs: 50,
                ..FuzzConfig::default()
            },
        );
        assert_eq!(report.inputs, 50);
        let first = report.failures.first().expect("the seed `boom` must fail");
        assert_eq!(first.input, b"boom");
        assert!(first.message.contains("found it"), "{}", first.message);
    }
}
