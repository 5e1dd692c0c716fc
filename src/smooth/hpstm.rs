//! The learned window smoother (an HPSTM-style Transformer trained by `training/`, run through ONNX Runtime).
//!
//! The model maps a window of [`WINDOW`] noisy poses to a smoothed pose and a per-joint covariance for every
//! frame of the window (it centres and turns each window itself, so input and output are in the caller's frame).
//! Windows slide with stride 1: the window ending at frame t predicts frames t−30..t, and each frame collects the
//! predictions of every window allowed to see it, fused by [`crate::filter`].
//!
//! The latency dial is window alignment, not masking: with look-ahead k a frame f is predicted only by the windows
//! ending at f..f+k, i.e. from window positions 30−k..30, and is emitted as soon as the window ending at f+k has
//! run. k = 30 uses all 31 windows. One model serves every k; positions near the window's end were trained like all
//! others (the loss covers every position), they simply see less future.
//!
//! Stream ends are handled as in training: before the first frame the window repeats frame 0, after the last frame
//! (on [`Smoother::flush`]) it repeats the last one, so every frame gets exactly k + 1 predictions.
//!
//! With `batch_windows` = 1 every pushed frame runs one inference (streaming). Offline callers can set it higher:
//! windows then queue and run together, which changes when frames come out (later than the look-ahead) but not
//! their values (beyond float32 rounding).
//!
//! A frame, once all its predictions are in, goes through these steps in this order, each switched on and set by
//! the model card beside the file: the fusion of the predictions; the stream's own body layout put back
//! ([`crate::filter::LayoutCorrection`], card `layout_correction`); the Savitzky–Golay pose where the model
//! disagrees with it beyond its covariance ([`crate::filter::ModelFallback`], card `classical_fallback`); a blend
//! with the speed-conditioned filter bank ([`crate::smooth::speed_bank`], card `speed_bank`); the stream's one
//! skeleton ([`HpstmConfig::constant_bones`], card `bone_prior`); then the covariance's calibration
//! and residual term ([`RESIDUAL_FRAMES`], card `covariance_calibration`). A model without a card runs with none of
//! them; a card that is there but unusable (not JSON, a step's section short of a number, a negative scale) stops
//! [`Hpstm::new`] with [`HpstmError::Card`], since a smoother quietly without its calibration would also move the
//! retargeter's slow and hold thresholds.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use ort::session::Session;
use ort::value::TensorRef;

use crate::filter::{
    BoneLengthPrior, FallbackConfig, FrameFusion, Fusion, LayoutCorrection, LayoutCorrectionConfig,
    ModelFallback,
};
use crate::native::NativeError;
use crate::skeleton::{JOINT_COUNT, Pose, nearest_with_bone_lengths};
use crate::smooth::savgol::{SavGolConfig, SavitzkyGolay};
use crate::smooth::speed_bank::SpeedBank;
use crate::smooth::{SmoothedFrame, Smoother};

/// Frames per model window.
pub const WINDOW: usize = 31;
/// Look-ahead that lets every window containing a frame contribute.
pub const FULL_LOOKAHEAD: usize = WINDOW - 1;
/// Environment variable that overrides the model file.
pub const MODEL_ENV: &str = "ESFP_HPSTM_MODEL";

const INPUT_NAME: &str = "noisy";
const JOINTS_NAME: &str = "joints";
const COVARIANCE_NAME: &str = "covariance";
const FRAME_VALUES: usize = JOINT_COUNT * 3;
const WINDOW_VALUES: usize = WINDOW * FRAME_VALUES;

/// Errors of building or running the smoother.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HpstmError {
    /// ONNX Runtime or the model file is not installed.
    #[error(transparent)]
    Native(#[from] NativeError),
    /// The model file exists but ONNX Runtime cannot load it.
    #[error("cannot load the smoothing model {path}: {message}")]
    Load {
        /// The `.onnx` file.
        path: PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
    /// The model lacks an input or output of the HPSTM export's signature.
    #[error(
        "the smoothing model {path} lacks the {what} `{name}` (input `noisy`, outputs `joints`, `covariance`)"
    )]
    MissingTensor {
        /// The `.onnx` file.
        path: PathBuf,
        /// `input` or `output`.
        what: &'static str,
        /// The tensor's name.
        name: &'static str,
    },
    /// The configured look-ahead does not fit the model's window.
    #[error("look-ahead {lookahead} frames is outside 0..={max} for a {window}-frame window")]
    Lookahead {
        /// The configured look-ahead, frames.
        lookahead: usize,
        /// The largest the window allows ([`FULL_LOOKAHEAD`]).
        max: usize,
        /// The model's window, frames.
        window: usize,
    },
    /// The model card beside the model exists but cannot be read, is not JSON, or holds a setting the smoother
    /// cannot use (a card without such mistakes, or no card at all, is fine).
    #[error("the model card {path} beside the smoothing model: {problem}")]
    Card {
        /// The `.json` file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// Inference itself failed.
    #[error("smoothing model inference failed: {message}")]
    Inference {
        /// ONNX Runtime's message.
        message: String,
    },
    /// An output tensor has another size than the window asks for: a model of another window or joint set.
    #[error("the smoothing model returned {found} values for `{name}`, expected {expected}")]
    OutputSize {
        /// The output tensor's name.
        name: &'static str,
        /// Values it gave.
        found: usize,
        /// Values a window of this model needs.
        expected: usize,
    },
}

/// Settings of one [`Hpstm`] instance.
#[derive(Clone, Debug)]
pub struct HpstmConfig {
    /// The exported `.onnx` model (a registry name resolves it in the model cache).
    pub model: PathBuf,
    /// Future frames a frame waits for (0..=30).
    pub lookahead_frames: usize,
    /// How the overlapping windows' predictions of one frame are fused.
    pub fusion: Fusion,
    /// Windows per inference call (1: streaming).
    pub batch_windows: usize,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
    /// Re-impose one skeleton (the running mean of the windows' bone lengths) on every fused pose, as the nearest
    /// pose with those lengths ([`nearest_with_bone_lengths`]: the correction spread over the body, not pushed
    /// from the pelvis to the hands and feet).
    pub constant_bones: bool,
    /// Factor on every reported covariance: the calibration of the model card next to the model file
    /// (`covariance_calibration.scale` in `hpstm-bodies.json`), 1 where the card has none. `None`: read it from the card.
    pub covariance_scale: Option<f64>,
    /// Weight of the local residual term (see [`RESIDUAL_FRAMES`]): `covariance_calibration.residual_weight` of the
    /// card where `None`, 0 where the card has none.
    pub residual_weight: Option<f64>,
    /// τ of [`RESIDUAL_FRAMES`], m²: `covariance_calibration.residual_floor_m2` of the card where `None`.
    pub residual_floor_m2: Option<f64>,
    /// p of the bone-length prior's window weight fᵖ, f a window's real frames (not the repeated first or last
    /// pose a window at the stream's start or end is padded with) over a mid-stream window's: `bone_prior.exponent`
    /// of the card where `None`, 0 (every window alike) where the card has none.
    pub bone_prior_exponent: Option<f64>,
    /// Weight each window's bones in the bone-length prior by the precision of their lengths as the window
    /// predicts it (see [`BoneLengthPrior::add`]) on top of fᵖ: `bone_prior.weighting` = `"length_precision"` in
    /// the card where `None`; without it every bone of a window counts alike.
    pub bone_prior_precision: Option<bool>,
    /// Pass the input through a per-coordinate median of each frame and its two neighbours before the model (one
    /// frame more look-ahead; a stream's first and last frame pass as they are): what a model trained on such input
    /// expects, which its card says as `input_filter.median_frames` = 3. `None`: read it from the card.
    pub input_median: Option<bool>,
    /// Put the stream's own body layout back on every fused pose ([`LayoutCorrection`]), before the skeleton is
    /// imposed: the card's `layout_correction` where [`Step::FromCard`].
    pub layout_correction: Step<LayoutCorrectionConfig>,
    /// Take the Savitzky–Golay pose where the model disagrees with it beyond its covariance ([`ModelFallback`]):
    /// the card's `classical_fallback` where [`Step::FromCard`]. Needs a look-ahead of at least the
    /// Savitzky–Golay half window ([`SavGolConfig::default`]); with less it is off.
    pub fallback: Step<FallbackConfig>,
    /// Blend the pose with the speed-conditioned filter bank ([`SpeedBank`]) before the skeleton is imposed: the
    /// card's `speed_bank` where [`Step::FromCard`]. Needs a look-ahead of at least the bank's reach
    /// ([`SpeedBank::reach_frames`]); with less it is off.
    pub speed_bank: Step<SpeedBankConfig>,
}

/// Which filter bank [`HpstmConfig::speed_bank`] blends in, and how much.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedBankConfig {
    /// The bank file (`training/fit_bank.py` writes it).
    pub path: PathBuf,
    /// Share of the bank's estimate in the blended pose, 0..=1.
    pub weight: f64,
}

/// A step after the fusion that a model card switches on with its settings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Step<T> {
    /// As the card beside the model says (off without a card or section).
    #[default]
    FromCard,
    /// Off whatever the card says.
    Off,
    /// On with these settings.
    On(T),
}

impl<T> Step<T> {
    fn resolve(self, card: impl FnOnce() -> Option<T>) -> Option<T> {
        match self {
            Step::FromCard => card(),
            Step::Off => None,
            Step::On(settings) => Some(settings),
        }
    }
}

/// Frames over which the reported covariance also sees how far the raw input strays from the smoothed pose. With
/// e = the median of |r|² over the emitted frame and the ones before it (r = raw − smoothed, per joint: the median,
/// so that a one- or two-frame glitch such as a left/right swap, which the smoother already ignores, does not
/// count), the reported covariance is s·Σ + w·max(0, e − τ)/3·I: only residual energy beyond what ordinary estimator
/// noise gives (τ) counts, so the calibration s of ordinary noise stands, while a limb the estimator guesses — whose input jumps
/// by 10-20 cm from frame to frame — raises the uncertainty at once and in proportion (the network's Σ reads window
/// means of the residual, so it rises over the windows that reach the guessed stretch, not at its first frame). s, w and τ are the card's
/// calibration (`covariance_calibration`: `scale`, `residual_weight`, `residual_floor_m2`).
pub const RESIDUAL_FRAMES: usize = 7;

impl Default for HpstmConfig {
    fn default() -> Self {
        Self {
            model: default_model_path(),
            lookahead_frames: FULL_LOOKAHEAD,
            fusion: Fusion::Precision,
            batch_windows: 1,
            threads: 1,
            constant_bones: std::env::var_os(FREE_BONES_ENV).is_none(),
            covariance_scale: None,
            residual_weight: None,
            residual_floor_m2: None,
            bone_prior_exponent: None,
            bone_prior_precision: None,
            input_median: None,
            layout_correction: Step::FromCard,
            fallback: Step::FromCard,
            speed_bank: Step::FromCard,
        }
    }
}

/// Environment variable: when set, covariances are reported as the model gives them (the calibration's ablation).
pub const RAW_COVARIANCE_ENV: &str = "ESFP_HPSTM_RAW_COVARIANCE";

/// The covariance calibration of the model card beside `model` (`X.onnx` → `X.json`, key
/// `covariance_calibration.scale`): 1 when there is no card, no such key, or `$ESFP_HPSTM_RAW_COVARIANCE` is set.
/// Chosen so that the 2σ coverage lies within 64–84 % on every benchmark set of the card, the training performers'
/// held-out ones and bodies the model was not trained on (the card's `covariance_calibration.method` says how).
pub fn card_covariance_scale(model: &Path) -> f64 {
    ModelCard::beside(model).covariance_scale()
}

/// The card's residual weight (see [`RESIDUAL_FRAMES`]): 0 without a card, key, or with `$ESFP_HPSTM_RAW_COVARIANCE`.
pub fn card_residual_weight(model: &Path) -> f64 {
    ModelCard::beside(model).residual_weight()
}

/// The card's residual floor τ (see [`RESIDUAL_FRAMES`]), m²; 0 without one.
pub fn card_residual_floor_m2(model: &Path) -> f64 {
    ModelCard::beside(model).residual_floor_m2()
}

/// The card's bone-prior exponent ([`HpstmConfig::bone_prior_exponent`]): 0 without a card or key.
pub fn card_bone_prior_exponent(model: &Path) -> f64 {
    ModelCard::beside(model).bone_prior_exponent()
}

/// The settings a model card gives the smoother, read once (a card holds every evaluation report, so it is large).
struct ModelCard(Option<serde_json::Value>, PathBuf);

/// Numbers a card may hold (each optional), all finite and non-negative where present.
const CARD_NUMBERS: [(&str, &str); 4] = [
    ("covariance_calibration", "scale"),
    ("covariance_calibration", "residual_weight"),
    ("covariance_calibration", "residual_floor_m2"),
    ("bone_prior", "exponent"),
];

/// A section that switches a stream step on, and the numbers it needs whole.
type CardStep = (&'static str, [&'static str; 4]);

const LAYOUT_CORRECTION: CardStep = (
    "layout_correction",
    [
        "horizon_frames",
        "shrink_frames",
        "residual_clip_m",
        "correlation_frames",
    ],
);

const CLASSICAL_FALLBACK: CardStep = (
    "classical_fallback",
    ["reference_sigma_m", "onset", "full", "smoothing"],
);

/// A card value as the smoother can use a number: finite and non-negative.
fn usable_number(value: &serde_json::Value) -> Option<f64> {
    value
        .as_f64()
        .filter(|number| number.is_finite() && *number >= 0.0)
}

impl ModelCard {
    /// The card beside `model`, none if there is no such file; an error if there is one the smoother cannot use,
    /// rather than a smoother that silently runs without its calibration or steps.
    fn load(model: &Path) -> Result<Self, HpstmError> {
        let path = model.with_extension("json");
        let problem = |problem: String| HpstmError::Card {
            path: path.clone(),
            problem,
        };
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
                return Ok(ModelCard(None, path));
            }
            Err(error) => return Err(problem(format!("cannot read it: {error}"))),
        };
        let card: serde_json::Value = serde_json::from_str(&text)
            .map_err(|error| problem(format!("not valid JSON: {error}")))?;
        if !card.is_object() {
            return Err(problem("not a JSON object".into()));
        }
        for (section, key) in CARD_NUMBERS {
            let value = &card[section][key];
            if !value.is_null() && usable_number(value).is_none() {
                return Err(problem(format!(
                    "`{section}.{key}` is {value}, not a finite non-negative number"
                )));
            }
        }
        let median = &card["input_filter"]["median_frames"];
        if !median.is_null()
            && !matches!(median.as_f64(), Some(frames) if frames == 1.0 || frames == 3.0)
        {
            return Err(problem(format!(
                "`input_filter.median_frames` is {median}; the smoother runs a median of 3 frames or none (1)"
            )));
        }
        let bank = &card["speed_bank"];
        if !bank.is_null() {
            let weight = usable_number(&bank["weight"]).filter(|w| *w <= 1.0);
            if weight.is_none() || !bank["file"].is_string() {
                return Err(problem(
                    "section `speed_bank` needs a `file` name and a `weight` in 0..=1".into(),
                ));
            }
        }
        let weighting = &card["bone_prior"]["weighting"];
        if !weighting.is_null() && weighting != "length_precision" {
            return Err(problem(format!(
                "`bone_prior.weighting` is {weighting}; the only weighting is \"length_precision\""
            )));
        }
        for (section, keys) in [LAYOUT_CORRECTION, CLASSICAL_FALLBACK] {
            let settings = &card[section];
            if settings.is_null() {
                continue;
            }
            if let Some(key) = keys
                .iter()
                .find(|key| usable_number(&settings[**key]).is_none())
            {
                return Err(problem(format!(
                    "section `{section}` switches a step on but `{section}.{key}` is not a finite non-negative number"
                )));
            }
        }
        Ok(ModelCard(Some(card), path))
    }

    /// The card as [`ModelCard::load`] reads it, none where it cannot (the diagnostics' view: a smoother would not
    /// start with such a card).
    fn beside(model: &Path) -> Self {
        Self::load(model).unwrap_or_else(|_| ModelCard(None, model.with_extension("json")))
    }

    /// A finite, non-negative number at `section.key`.
    fn number(&self, section: &str, key: &str) -> Option<f64> {
        self.0
            .as_ref()
            .and_then(|card| usable_number(&card[section][key]))
    }

    /// A step's four numbers, in the order of its keys; none unless the card holds all of them.
    fn step(&self, (section, keys): CardStep) -> Option<[f64; 4]> {
        let [a, b, c, d] = keys.map(|key| self.number(section, key));
        Some([a?, b?, c?, d?])
    }

    fn calibration(&self, key: &str) -> Option<f64> {
        if std::env::var_os(RAW_COVARIANCE_ENV).is_some() {
            return None;
        }
        self.number("covariance_calibration", key)
    }

    fn covariance_scale(&self) -> f64 {
        self.calibration("scale").unwrap_or(1.0)
    }

    fn residual_weight(&self) -> f64 {
        self.calibration("residual_weight").unwrap_or(0.0)
    }

    fn residual_floor_m2(&self) -> f64 {
        self.calibration("residual_floor_m2").unwrap_or(0.0)
    }

    fn bone_prior_exponent(&self) -> f64 {
        self.number("bone_prior", "exponent").unwrap_or(0.0)
    }

    fn bone_prior_precision(&self) -> bool {
        self.0
            .as_ref()
            .is_some_and(|card| card["bone_prior"]["weighting"] == "length_precision")
    }

    fn input_median(&self) -> bool {
        self.number("input_filter", "median_frames") == Some(3.0)
    }

    fn layout_correction(&self) -> Option<LayoutCorrectionConfig> {
        let [
            horizon_frames,
            shrink_frames,
            residual_clip_m,
            correlation_frames,
        ] = self.step(LAYOUT_CORRECTION)?;
        Some(LayoutCorrectionConfig {
            horizon_frames,
            shrink_frames,
            residual_clip_m,
            correlation_frames,
        })
    }

    /// The bank the card names, resolved beside the card.
    fn speed_bank(&self) -> Option<SpeedBankConfig> {
        let section = &self.0.as_ref()?["speed_bank"];
        let file = section["file"].as_str()?;
        Some(SpeedBankConfig {
            path: self.1.with_file_name(file),
            weight: usable_number(&section["weight"])?,
        })
    }

    fn fallback(&self) -> Option<FallbackConfig> {
        let [reference_sigma_m, onset, full, smoothing] = self.step(CLASSICAL_FALLBACK)?;
        Some(FallbackConfig {
            reference_sigma_m,
            onset,
            full,
            smoothing,
        })
    }
}

/// `$ESFP_HPSTM_MODEL`, else the model committed with the crate (`assets/models/hpstm-bodies.onnx`, trained on many
/// bodies; `assets/models/hpstm.onnx`, the first model, trained on the clips' own skeletons, stays beside it for
/// comparison).
pub fn default_model_path() -> PathBuf {
    std::env::var_os(MODEL_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/assets/models/hpstm-bodies.onnx"
            ))
        })
}

/// Environment variable: windows per inference for smoothers built by the registry (default 1, streaming).
/// Offline runs such as `esfp eval` over a whole split set it higher; the values do not change, only when frames
/// come out.
pub const BATCH_ENV: &str = "ESFP_HPSTM_BATCH";

/// Environment variable: when set, fused poses keep the bone lengths fusion gives them (an ablation of
/// [`HpstmConfig::constant_bones`]).
pub const FREE_BONES_ENV: &str = "ESFP_HPSTM_FREE_BONES";

/// Windows per inference for registry-built smoothers: `$ESFP_HPSTM_BATCH` if it is a positive integer, else 1.
pub fn registry_batch_windows() -> usize {
    std::env::var(BATCH_ENV)
        .ok()
        .and_then(|text| text.trim().parse::<usize>().ok())
        .filter(|&batch| batch > 0)
        .unwrap_or(1)
}

/// Parses a registry name: `hpstm` (full look-ahead) or `hpstm-kN`, optionally followed by `-uniform`.
/// Returns `None` for names that are not this method's.
pub fn parse_method_name(name: &str) -> Option<(usize, Fusion)> {
    let (base, fusion) = match name.strip_suffix(Fusion::Uniform.suffix()) {
        Some(base) => (base, Fusion::Uniform),
        None => (name, Fusion::Precision),
    };
    let lookahead = match base {
        "hpstm" => FULL_LOOKAHEAD,
        other => other.strip_prefix("hpstm-k")?.parse().ok()?,
    };
    (lookahead <= FULL_LOOKAHEAD).then_some((lookahead, fusion))
}

/// The method names the registry offers for this smoother.
pub const METHOD_NAMES: &[&str] = &[
    "hpstm",
    "hpstm-uniform",
    "hpstm-k0",
    "hpstm-k2",
    "hpstm-k4",
    "hpstm-k8",
    "hpstm-k15",
    "hpstm-k0-uniform",
    "hpstm-k2-uniform",
    "hpstm-k4-uniform",
    "hpstm-k8-uniform",
    "hpstm-k15-uniform",
];

/// One window's prediction: per position, the joints and their covariances.
pub struct WindowPrediction {
    /// Joints per window position, in the input's frame (metres).
    pub joints: Vec<Pose>,
    /// Per window position, each joint's 3×3 position covariance, m².
    pub covariances: Vec<[Matrix3<f64>; JOINT_COUNT]>,
}

/// The learned smoother; see the module documentation.
pub struct Hpstm {
    config: HpstmConfig,
    session: Session,
    /// The most recent real input frames (at most [`WINDOW`] + the batch), oldest first.
    history: VecDeque<Pose>,
    /// Real frames pushed since the last reset.
    frames_pushed: u64,
    /// Index of the next frame to emit; `pending[0]` is its fusion.
    next_emit: u64,
    pending: VecDeque<FrameFusion>,
    spare: Vec<FrameFusion>,
    /// Windows waiting for inference: model input rows and the (possibly virtual) frame each window ends at.
    input: Vec<f32>,
    queued_ends: Vec<u64>,
    /// Model output of the queued windows, row = window × WINDOW + position (reused between calls).
    joints_out: Vec<Pose>,
    covariances_out: Vec<[Matrix3<f64>; JOINT_COUNT]>,
    /// The first inference error, kept because `push` cannot return one.
    failure: Option<HpstmError>,
    bone_prior: BoneLengthPrior,
    /// r rᵀ per joint of the last [`RESIDUAL_FRAMES`] emitted frames (r = raw input − smoothed pose).
    residuals: VecDeque<[Matrix3<f64>; JOINT_COUNT]>,
    /// The newest raw poses (at most two) the input median has not passed on yet.
    raw_tail: VecDeque<Pose>,
    layout: Option<LayoutCorrection>,
    fallback: Option<ModelFallback>,
    /// The classical smoother the fallback compares with, fed the model's input, and its frames not yet emitted.
    reference: SavitzkyGolay,
    reference_frames: VecDeque<SmoothedFrame>,
    /// What one push or flush of `reference` emitted (reused between calls).
    reference_out: Vec<SmoothedFrame>,
    /// The filter bank blended into the pose, and its share.
    speed_bank: Option<(SpeedBank, f64)>,
}

impl Hpstm {
    /// Loads the model and checks its signature and the look-ahead against its window.
    pub fn new(config: HpstmConfig) -> Result<Self, HpstmError> {
        if config.lookahead_frames > FULL_LOOKAHEAD {
            return Err(HpstmError::Lookahead {
                lookahead: config.lookahead_frames,
                max: FULL_LOOKAHEAD,
                window: WINDOW,
            });
        }
        let card = ModelCard::load(&config.model)?;
        let session = load_session(&config.model, config.threads.max(1))?;
        let batch = config.batch_windows.max(1);
        let covariance_scale = config
            .covariance_scale
            .unwrap_or_else(|| card.covariance_scale());
        let residual_weight = config
            .residual_weight
            .unwrap_or_else(|| card.residual_weight());
        let residual_floor_m2 = config
            .residual_floor_m2
            .unwrap_or_else(|| card.residual_floor_m2());
        let bone_prior_exponent = config
            .bone_prior_exponent
            .unwrap_or_else(|| card.bone_prior_exponent());
        let bone_prior_precision = config
            .bone_prior_precision
            .unwrap_or_else(|| card.bone_prior_precision());
        let input_median = config.input_median.unwrap_or_else(|| card.input_median());
        let layout_correction = config
            .layout_correction
            .resolve(|| card.layout_correction());
        let speed_bank = match config.speed_bank.clone().resolve(|| card.speed_bank()) {
            Some(settings) => {
                let bank = SpeedBank::load(&settings.path).map_err(|error| HpstmError::Card {
                    path: config.model.with_extension("json"),
                    problem: error.to_string(),
                })?;
                (config.lookahead_frames >= bank.reach_frames()).then_some((bank, settings))
            }
            None => None,
        };
        let reference = SavitzkyGolay::new(SavGolConfig::default());
        let fallback = config
            .fallback
            .resolve(|| card.fallback())
            .filter(|_| config.lookahead_frames >= reference.lookahead_frames());
        Ok(Self {
            config: HpstmConfig {
                batch_windows: batch,
                covariance_scale: Some(covariance_scale),
                residual_weight: Some(residual_weight),
                residual_floor_m2: Some(residual_floor_m2),
                bone_prior_exponent: Some(bone_prior_exponent),
                bone_prior_precision: Some(bone_prior_precision),
                input_median: Some(input_median),
                layout_correction: layout_correction.map_or(Step::Off, Step::On),
                fallback: fallback.map_or(Step::Off, Step::On),
                speed_bank: speed_bank
                    .as_ref()
                    .map_or(Step::Off, |(_, settings)| Step::On(settings.clone())),
                ..config
            },
            session,
            history: VecDeque::with_capacity(WINDOW),
            frames_pushed: 0,
            next_emit: 0,
            pending: VecDeque::with_capacity(WINDOW + 1),
            spare: Vec::new(),
            input: Vec::with_capacity(batch * WINDOW_VALUES),
            queued_ends: Vec::with_capacity(batch),
            joints_out: Vec::with_capacity(batch * WINDOW),
            covariances_out: Vec::with_capacity(batch * WINDOW),
            failure: None,
            bone_prior: BoneLengthPrior::default(),
            residuals: VecDeque::with_capacity(RESIDUAL_FRAMES + 1),
            raw_tail: VecDeque::with_capacity(3),
            layout: layout_correction.map(LayoutCorrection::new),
            fallback: fallback.map(ModelFallback::new),
            reference,
            reference_frames: VecDeque::with_capacity(WINDOW + batch),
            reference_out: Vec::with_capacity(WINDOW),
            speed_bank: speed_bank.map(|(bank, settings)| (bank, settings.weight)),
        })
    }

    /// Builds the smoother a registry name asks for (see [`parse_method_name`]); `None` if the name is not ours.
    pub fn from_method_name(name: &str, batch_windows: usize) -> Option<Result<Self, HpstmError>> {
        let (lookahead_frames, fusion) = parse_method_name(name)?;
        Some(Self::new(HpstmConfig {
            lookahead_frames,
            fusion,
            batch_windows,
            ..HpstmConfig::default()
        }))
    }

    /// The settings it was built with.
    pub fn config(&self) -> &HpstmConfig {
        &self.config
    }

    /// The first inference error since the last reset, if any (frames affected by it fell back to the input).
    pub fn failure(&self) -> Option<&HpstmError> {
        self.failure.as_ref()
    }

    /// Runs the model on whole windows (each exactly [`WINDOW`] poses) and returns its raw per-position output.
    pub fn predict_windows(
        &mut self,
        windows: &[&[Pose]],
    ) -> Result<Vec<WindowPrediction>, HpstmError> {
        let mut input = Vec::with_capacity(windows.len() * WINDOW_VALUES);
        for window in windows {
            for pose in window.iter().take(WINDOW) {
                push_pose(&mut input, pose);
            }
            for _ in window.len()..WINDOW {
                // A short window is padded with its last pose, as at a stream's end.
                if let Some(last) = window.last() {
                    push_pose(&mut input, last);
                }
            }
        }
        let mut predictions = Vec::with_capacity(windows.len());
        run_model(
            &mut self.session,
            &input,
            windows.len(),
            |_, joints, covariances| {
                predictions.push(WindowPrediction {
                    joints: joints.to_vec(),
                    covariances: covariances.to_vec(),
                });
            },
        )?;
        Ok(predictions)
    }

    fn last_real_frame(&self) -> Option<u64> {
        self.frames_pushed.checked_sub(1)
    }

    /// Appends the window ending at (possibly virtual) frame `end` to the queue, repeating the first / last real
    /// frame outside the stream.
    fn queue_window(&mut self, end: u64) {
        if self.last_real_frame().is_none() {
            return;
        }
        for offset in 0..WINDOW as u64 {
            let frame = (end + offset).saturating_sub(FULL_LOOKAHEAD as u64);
            if let Some(pose) = self.input_at(frame) {
                push_pose(&mut self.input, &pose);
            }
        }
        self.queued_ends.push(end);
    }

    /// The model input of `frame`, the oldest kept or the newest real frame where `frame` lies outside them (the
    /// stream's first and last frame repeat beyond its ends); none before the first push.
    fn input_at(&self, frame: u64) -> Option<Pose> {
        let last = self.last_real_frame()?;
        let history_start = last + 1 - self.history.len() as u64;
        let slot = usize::try_from(frame.clamp(history_start, last) - history_start).ok()?;
        self.history.get(slot).copied()
    }

    fn run_queue(&mut self, out: &mut Vec<SmoothedFrame>) {
        let count = self.queued_ends.len();
        if count == 0 {
            return;
        }
        let lookahead = self.config.lookahead_frames;
        let last_real = self.last_real_frame().unwrap_or(0);
        self.joints_out.clear();
        self.covariances_out.clear();
        let (joints_out, covariances_out) = (&mut self.joints_out, &mut self.covariances_out);
        let result = run_model(
            &mut self.session,
            &self.input,
            count,
            |_, joints, covariances| {
                joints_out.extend_from_slice(joints);
                covariances_out.extend_from_slice(covariances);
            },
        );
        let inferred = result.is_ok();
        if let Err(error) = result {
            // Fall back to the input itself, with a covariance that says "unknown" (1 m standard deviation).
            self.joints_out.clear();
            self.covariances_out.clear();
            for row in self.input.chunks_exact(FRAME_VALUES) {
                self.joints_out.push(pose_from(row));
                self.covariances_out
                    .push([Matrix3::identity(); JOINT_COUNT]);
            }
            if self.failure.is_none() {
                eprintln!("hpstm: {error}; affected frames pass through unsmoothed");
                self.failure = Some(error);
            }
        }
        for window in 0..count {
            let end = self.queued_ends[window];
            let centre_row = window * WINDOW + WINDOW / 2;
            if inferred && let Some(centre) = self.joints_out.get(centre_row) {
                let centre_covariance = if self.config.bone_prior_precision == Some(true) {
                    self.covariances_out.get(centre_row)
                } else {
                    None
                };
                // A window reaching before the stream's first frame, or past its newest by more than the
                // look-ahead leaves in mid-stream, repeats a pose, and its skeleton is the worse for it; in a clip
                // of a few seconds those windows are a large share of the mean, so each window counts by its real
                // frames over a mid-stream window's (all of them with the full look-ahead, k + 1 with k).
                let first = end.saturating_sub(FULL_LOOKAHEAD as u64);
                let real = (end.min(last_real) + 1).saturating_sub(first);
                let mid_stream = (lookahead + 1).min(WINDOW);
                let share = (real as f64 / mid_stream as f64).min(1.0);
                let exponent = self.config.bone_prior_exponent.unwrap_or(0.0);
                self.bone_prior
                    .add(centre, centre_covariance, share.powf(exponent));
            }
            for position in (FULL_LOOKAHEAD - lookahead)..WINDOW {
                let Some(frame) = (end + position as u64).checked_sub(FULL_LOOKAHEAD as u64) else {
                    continue;
                };
                let row = window * WINDOW + position;
                if frame > last_real || frame < self.next_emit {
                    continue;
                }
                if let (Some(fusion), Some(joints), Some(covariances)) = (
                    self.pending.get_mut((frame - self.next_emit) as usize),
                    self.joints_out.get(row),
                    self.covariances_out.get(row),
                ) {
                    fusion.add(joints, covariances);
                }
            }
            // Windows run in stream order, so the frame `lookahead` before this window's end is now complete.
            if let Some(complete) = end.checked_sub(lookahead as u64) {
                self.emit_through(complete.min(last_real), out);
            }
        }
        self.input.clear();
        self.queued_ends.clear();
    }

    /// Adds the residual term of [`RESIDUAL_FRAMES`] to the covariance of the frame being emitted (`next_emit`),
    /// whose raw input is still in the history (it holds more frames than any frame waits for its emission).
    fn add_residual_term(
        &mut self,
        pose: &Pose,
        covariance: &mut [Matrix3<f64>; JOINT_COUNT],
        weight: f64,
    ) {
        let Some(raw) = self.input_of_emitted() else {
            return;
        };
        let outer: [Matrix3<f64>; JOINT_COUNT] = std::array::from_fn(|j| {
            let r = raw[j] - pose[j];
            r * r.transpose()
        });
        if self.residuals.len() == RESIDUAL_FRAMES {
            self.residuals.pop_front();
        }
        self.residuals.push_back(outer);
        let floor = self.config.residual_floor_m2.unwrap_or(0.0);
        let mut energies = Vec::with_capacity(RESIDUAL_FRAMES);
        for (j, sigma) in covariance.iter_mut().enumerate() {
            energies.clear();
            energies.extend(self.residuals.iter().map(|frame| frame[j].trace()));
            // Until the stream has RESIDUAL_FRAMES frames the missing ones count as quiet, so a glitch in the
            // first frames (where a median of one or two would be the glitch itself) does not count either.
            energies.resize(RESIDUAL_FRAMES, 0.0);
            energies.sort_by(f64::total_cmp);
            let energy = energies[energies.len() / 2];
            let excess = (energy - floor).max(0.0);
            *sigma += Matrix3::identity() * (weight * excess / 3.0);
        }
    }

    /// The model input of the frame being emitted (`next_emit`), still in the history (it holds more frames than
    /// any frame waits for its emission).
    fn input_of_emitted(&self) -> Option<Pose> {
        let last = self.last_real_frame()?;
        let history_start = last + 1 - self.history.len() as u64;
        self.next_emit
            .checked_sub(history_start)
            .and_then(|slot| self.history.get(slot as usize))
            .copied()
    }

    /// The steps between the fusion and the skeleton: the stream's layout, the classical fallback, the filter bank.
    fn correct_fused(&mut self, fused: Pose, covariance: &[Matrix3<f64>; JOINT_COUNT]) -> Pose {
        let mut pose = fused;
        let input = self.input_of_emitted();
        if let (Some(layout), Some(input)) = (self.layout.as_mut(), input) {
            pose = layout.correct(&pose, &input);
        }
        if let Some(fallback) = self.fallback.as_mut() {
            while self
                .reference_frames
                .front()
                .is_some_and(|frame| frame.index < self.next_emit)
            {
                self.reference_frames.pop_front();
            }
            if let Some(classical) = self
                .reference_frames
                .front()
                .filter(|frame| frame.index == self.next_emit)
            {
                pose = fallback.blend(&pose, covariance, &classical.pose);
            }
        }
        if let Some((bank, weight)) = &self.speed_bank {
            let input = |g: i64| self.input_at(g.max(0) as u64).unwrap_or(pose);
            let banked = bank.estimate(self.next_emit as i64, input);
            pose = std::array::from_fn(|j| pose[j] * (1.0 - weight) + banked[j] * *weight);
        }
        pose
    }

    /// Emits every pending frame with index ≤ `frame`.
    fn emit_through(&mut self, frame: u64, out: &mut Vec<SmoothedFrame>) {
        while self.next_emit <= frame {
            let Some(fusion) = self.pending.pop_front() else {
                break;
            };
            let smoothed = match fusion.fused() {
                Some((fused, mut covariance)) => {
                    let fused = self.correct_fused(fused, &covariance);
                    let pose = match (self.config.constant_bones, self.bone_prior.mean()) {
                        (true, Some(lengths)) => {
                            let constrained = nearest_with_bone_lengths(&fused, &lengths);
                            // The reported point moved by δ from the fused Gaussian's mean; its second moment
                            // about the new point is Σ + δδᵀ, so the covariance stays honest about the move.
                            for ((sigma, before), after) in
                                covariance.iter_mut().zip(&fused).zip(&constrained)
                            {
                                let shift = after - before;
                                *sigma += shift * shift.transpose();
                            }
                            constrained
                        }
                        _ => fused,
                    };
                    let scale = self.config.covariance_scale.unwrap_or(1.0);
                    if scale != 1.0 {
                        for sigma in covariance.iter_mut() {
                            *sigma *= scale;
                        }
                    }
                    let weight = self.config.residual_weight.unwrap_or(0.0);
                    if weight > 0.0 {
                        self.add_residual_term(&pose, &mut covariance, weight);
                    }
                    SmoothedFrame {
                        index: self.next_emit,
                        pose,
                        covariance: Some(covariance),
                    }
                }
                // Unreachable by construction (every frame gets k + 1 predictions); keep the stream contract.
                None => SmoothedFrame {
                    index: self.next_emit,
                    pose: [Vector3::zeros(); JOINT_COUNT],
                    covariance: None,
                },
            };
            out.push(smoothed);
            let mut fusion = fusion;
            fusion.clear();
            self.spare.push(fusion);
            self.next_emit += 1;
        }
    }
}

impl Hpstm {
    /// The registry name this smoother answers to (`hpstm`, `hpstm-k2`, `hpstm-uniform`, …; see
    /// [`parse_method_name`]).
    pub fn method_name(&self) -> String {
        let base = if self.config.lookahead_frames == FULL_LOOKAHEAD {
            "hpstm".to_string()
        } else {
            format!("hpstm-k{}", self.config.lookahead_frames)
        };
        format!("{base}{}", self.config.fusion.suffix())
    }
}

impl Smoother for Hpstm {
    /// The registry name, then the model file and what its card switched on, so that a report says which stream
    /// steps ran.
    fn name(&self) -> String {
        let c = &self.config;
        let mut steps = Vec::new();
        if self.input_median() {
            steps.push("input median 3".to_string());
        }
        if self.layout.is_some() {
            steps.push("layout correction".into());
        }
        if self.fallback.is_some() {
            steps.push("classical fallback".into());
        }
        if let Step::On(bank) = &c.speed_bank {
            steps.push(format!("speed bank (w {})", bank.weight));
        }
        if c.constant_bones {
            let exponent = c.bone_prior_exponent.unwrap_or(0.0);
            let precision = if c.bone_prior_precision == Some(true) {
                ", length precision"
            } else {
                ""
            };
            steps.push(format!(
                "one skeleton (window weight f^{exponent}{precision})"
            ));
        }
        let weight = c.residual_weight.unwrap_or(0.0);
        let residual = if weight > 0.0 {
            format!(
                " + residual term (w {weight}, τ {} m²)",
                c.residual_floor_m2.unwrap_or(0.0)
            )
        } else {
            String::new()
        };
        steps.push(format!(
            "covariance × {}{residual}",
            c.covariance_scale.unwrap_or(1.0)
        ));
        let file = c.model.file_name().map_or_else(
            || c.model.display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        );
        format!("{} ({file}: {})", self.method_name(), steps.join(", "))
    }

    fn lookahead_frames(&self) -> usize {
        self.config.lookahead_frames + usize::from(self.input_median())
    }

    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        if !self.input_median() {
            return self.push_filtered(pose, out);
        }
        self.raw_tail.push_back(*pose);
        match self.raw_tail.len() {
            // The first frame has no earlier neighbour and passes as it is.
            2 if self.frames_pushed == 0 => {
                let first = self.raw_tail[0];
                self.push_filtered(&first, out);
            }
            3 => {
                let middle =
                    median_of_three(&self.raw_tail[0], &self.raw_tail[1], &self.raw_tail[2]);
                self.raw_tail.pop_front();
                self.push_filtered(&middle, out);
            }
            _ => {}
        }
    }

    fn flush(&mut self, out: &mut Vec<SmoothedFrame>) {
        if self.input_median() {
            // The newest frame has no later neighbour and passes as it is.
            if let Some(newest) = self.raw_tail.back().copied()
                && (self.raw_tail.len() == 2 || self.frames_pushed == 0)
            {
                self.push_filtered(&newest, out);
            }
            self.raw_tail.clear();
        }
        self.flush_filtered(out);
    }

    fn reset(&mut self) {
        self.raw_tail.clear();
        self.reset_filtered();
    }
}

impl Hpstm {
    fn input_median(&self) -> bool {
        self.config.input_median.unwrap_or(false)
    }

    fn push_filtered(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        // A frame is emitted when the batch holding the window `lookahead` after it runs, so with batched windows
        // it can lag the newest input by a window and a batch; its raw input must still be here then.
        // The bank reads its reach on either side of the frame being emitted.
        let reach = self
            .speed_bank
            .as_ref()
            .map_or(0, |(bank, _)| bank.reach_frames());
        if self.history.len() >= WINDOW + self.config.batch_windows + reach {
            self.history.pop_front();
        }
        self.history.push_back(*pose);
        if self.fallback.is_some() {
            self.reference.push(pose, &mut self.reference_out);
            self.reference_frames.extend(self.reference_out.drain(..));
        }
        let frame = self.frames_pushed;
        self.frames_pushed += 1;
        let fusion = self
            .spare
            .pop()
            .unwrap_or_else(|| FrameFusion::new(self.config.fusion));
        self.pending.push_back(fusion);
        self.queue_window(frame);
        if self.queued_ends.len() >= self.config.batch_windows {
            self.run_queue(out);
        }
    }

    fn flush_filtered(&mut self, out: &mut Vec<SmoothedFrame>) {
        let Some(last) = self.last_real_frame() else {
            return;
        };
        if self.fallback.is_some() {
            self.reference.flush(&mut self.reference_out);
            self.reference_frames.extend(self.reference_out.drain(..));
        }
        for extra in 1..=self.config.lookahead_frames as u64 {
            self.queue_window(last + extra);
        }
        self.run_queue(out);
        self.emit_through(last, out);
    }

    fn reset_filtered(&mut self) {
        self.history.clear();
        self.frames_pushed = 0;
        self.next_emit = 0;
        while let Some(mut fusion) = self.pending.pop_front() {
            fusion.clear();
            self.spare.push(fusion);
        }
        self.input.clear();
        self.queued_ends.clear();
        self.failure = None;
        self.bone_prior.clear();
        self.residuals.clear();
        if let Some(layout) = self.layout.as_mut() {
            layout.clear();
        }
        if let Some(fallback) = self.fallback.as_mut() {
            fallback.clear();
        }
        self.reference.reset();
        self.reference_frames.clear();
    }
}

/// Per coordinate, the median of three poses.
fn median_of_three(a: &Pose, b: &Pose, c: &Pose) -> Pose {
    std::array::from_fn(|joint| {
        Vector3::from_fn(|axis, _| {
            let (x, y, z) = (a[joint][axis], b[joint][axis], c[joint][axis]);
            x.max(y).min(x.min(y).max(z))
        })
    })
}

fn push_pose(input: &mut Vec<f32>, pose: &Pose) {
    for joint in pose {
        input.extend(joint.iter().map(|&v| v as f32));
    }
}

fn pose_from(values: &[f32]) -> Pose {
    std::array::from_fn(|joint| {
        let at = |c: usize| f64::from(values.get(joint * 3 + c).copied().unwrap_or(0.0));
        Vector3::new(at(0), at(1), at(2))
    })
}

fn load_session(path: &Path, threads: usize) -> Result<Session, HpstmError> {
    let load_error = |message: String| HpstmError::Load {
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(load_error(
            "no such file (train one with training/train.sh, or set ESFP_HPSTM_MODEL)".into(),
        ));
    }
    let environment = crate::native::onnxruntime()?;
    let session = Session::builder(environment)
        .map_err(|error| load_error(error.to_string()))?
        .with_intra_threads(threads)
        .map_err(|error| load_error(error.to_string()))?
        .with_inter_threads(1)
        .map_err(|error| load_error(error.to_string()))?
        .commit_from_file(path)
        .map_err(|error| load_error(error.to_string()))?;
    let has_input = session.inputs().iter().any(|i| i.name() == INPUT_NAME);
    if !has_input {
        return Err(HpstmError::MissingTensor {
            path: path.to_path_buf(),
            what: "input",
            name: INPUT_NAME,
        });
    }
    for name in [JOINTS_NAME, COVARIANCE_NAME] {
        if !session.outputs().iter().any(|o| o.name() == name) {
            return Err(HpstmError::MissingTensor {
                path: path.to_path_buf(),
                what: "output",
                name,
            });
        }
    }
    Ok(session)
}

/// Runs `windows` windows from `input` and calls `each(window, joints, covariances)` per window.
fn run_model(
    session: &mut Session,
    input: &[f32],
    windows: usize,
    mut each: impl FnMut(usize, &[Pose], &[[Matrix3<f64>; JOINT_COUNT]]),
) -> Result<(), HpstmError> {
    let inference = |error: ort::Error| HpstmError::Inference {
        message: error.to_string(),
    };
    let tensor = TensorRef::from_array_view(([windows, WINDOW, JOINT_COUNT, 3], input))
        .map_err(inference)?;
    let outputs = session
        .run(ort::inputs![INPUT_NAME => tensor])
        .map_err(inference)?;
    let (_, joints) = outputs[JOINTS_NAME]
        .try_extract_tensor::<f32>()
        .map_err(inference)?;
    let (_, covariances) = outputs[COVARIANCE_NAME]
        .try_extract_tensor::<f32>()
        .map_err(inference)?;
    if joints.len() != windows * WINDOW_VALUES {
        return Err(HpstmError::OutputSize {
            name: JOINTS_NAME,
            found: joints.len(),
            expected: windows * WINDOW_VALUES,
        });
    }
    if covariances.len() != windows * WINDOW_VALUES * 3 {
        return Err(HpstmError::OutputSize {
            name: COVARIANCE_NAME,
            found: covariances.len(),
            expected: windows * WINDOW_VALUES * 3,
        });
    }
    let mut poses = vec![[Vector3::zeros(); JOINT_COUNT]; WINDOW];
    let mut sigmas = vec![[Matrix3::zeros(); JOINT_COUNT]; WINDOW];
    for window in 0..windows {
        for position in 0..WINDOW {
            let frame = window * WINDOW + position;
            poses[position] = pose_from(&joints[frame * FRAME_VALUES..(frame + 1) * FRAME_VALUES]);
            for (joint, sigma) in sigmas[position].iter_mut().enumerate() {
                let start = (frame * JOINT_COUNT + joint) * 9;
                *sigma = Matrix3::from_row_slice(&covariances[start..start + 9]).map(f64::from);
            }
        }
        each(window, &poses, &sigmas);
    }
    Ok(())
}
