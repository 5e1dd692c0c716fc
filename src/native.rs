//! Where the native pieces that `scripts/setup` installs live, and how the program reaches them.
//!
//! Setup fills a sha256-keyed cache shared by every clone and links it into the clone as `.cache/`:
//! `.cache/mujoco/lib/libmujoco.so.3.17.0`, `.cache/onnxruntime/lib/libonnxruntime.so.1.31.1`,
//! `.cache/models/{pose_detection,pose_landmark_full}.onnx` and `.cache/images/` (test photos).
//! `ESFP_CACHE` points the program at another such folder at run time.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// File name of the ONNX Runtime library that setup installs.
pub const ONNXRUNTIME_LIBRARY: &str = "libonnxruntime.so.1.31.1";

/// A native dependency or model that is not where setup puts it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NativeError {
    /// A library or model file is absent (setup not run, or the cache moved).
    #[error("{what} is missing: {} does not exist. Run `scripts/setup` once to install it", path.display())]
    Missing {
        /// What it is, e.g. `ONNX Runtime` or `the BlazePose detector model`.
        what: &'static str,
        /// Where it was looked for.
        path: PathBuf,
    },
    /// The ONNX Runtime library exists but cannot be loaded (wrong version or architecture).
    #[error("ONNX Runtime could not be loaded from {}: {message}", path.display())]
    OnnxRuntime {
        /// The shared library.
        path: PathBuf,
        /// The loader's message.
        message: String,
    },
}

/// The cache folder: `ESFP_CACHE` if set, else the clone's `.cache` as configured at build time.
pub fn cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("ESFP_CACHE") {
        return PathBuf::from(dir);
    }
    match option_env!("ESFP_REPO_CACHE") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(".cache"),
    }
}

/// The cache shared by every clone (`ESFP_CACHE_HOME`, else `$XDG_CACHE_HOME/esfp`, else `~/.cache/esfp`), the same
/// folder `scripts/setup` fills. Large derived data (extracted motion-capture archives) goes here so that a second
/// clone, as CI makes, reuses it.
pub fn shared_cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("ESFP_CACHE_HOME") {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(dir).join("esfp");
    }
    match std::env::var_os("HOME") {
        Some(home) => PathBuf::from(home).join(".cache/esfp"),
        None => cache_dir().join("shared"),
    }
}

/// A file that setup placed in the cache, or a `Missing` error that tells the user to run setup.
pub fn cached_file(what: &'static str, relative: impl AsRef<Path>) -> Result<PathBuf, NativeError> {
    let path = cache_dir().join(relative);
    if path.exists() {
        Ok(path)
    } else {
        Err(NativeError::Missing { what, path })
    }
}

/// Path of the ONNX Runtime shared library: `ESFP_ORT_DYLIB` if set, else the cached one.
pub fn onnxruntime_library() -> Result<PathBuf, NativeError> {
    if let Some(path) = std::env::var_os("ESFP_ORT_DYLIB").map(PathBuf::from) {
        return if path.exists() {
            Ok(path)
        } else {
            Err(NativeError::Missing {
                what: "the ONNX Runtime library",
                path,
            })
        };
    }
    cached_file(
        "the ONNX Runtime library",
        Path::new("onnxruntime/lib").join(ONNXRUNTIME_LIBRARY),
    )
}

/// Path of a converted model in the cache (e.g. `pose_landmark_full.onnx`).
pub fn model_file(name: &str) -> Result<PathBuf, NativeError> {
    cached_file("a converted model", Path::new("models").join(name))
}

static ORT_ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// The process's ONNX Runtime environment, loaded once from [`onnxruntime_library`]; later calls return the first
/// outcome. Every ONNX model of the program opens its session on it (`ort::session::Session::builder(env)`).
pub fn onnxruntime() -> Result<&'static ort::environment::Environment, NativeError> {
    let path = onnxruntime_library()?;
    let outcome = ORT_ENVIRONMENT.get_or_init(|| {
        let builder = ort::init_from(&path).map_err(|e| e.to_string())?;
        builder.with_name("esfp").build().map_err(|e| e.to_string())
    });
    outcome
        .as_ref()
        .map_err(|message| NativeError::OnnxRuntime {
            path,
            message: message.clone(),
        })
}
