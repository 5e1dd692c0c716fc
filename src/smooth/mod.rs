//! Temporal smoothers of joint sequences behind one streaming interface, and the one registry that finds a
//! method by name (the benchmark, the pipeline and the learned smoothers all go through [`by_name`]).
//!
//! A smoother receives frames one at a time with [`Smoother::push`] and emits each smoothed frame as soon as it
//! has the [`Smoother::lookahead_frames`] future frames it needs; [`Smoother::flush`] ends the stream and emits
//! the rest. Every input frame is emitted exactly once, in index order. A method that knows its uncertainty fills
//! [`SmoothedFrame::covariance`] (per joint, m², body frame); consumers use it where present.

pub mod hpstm;
pub mod kalman;
pub mod one_euro;
pub mod particle;
pub mod rate;
pub mod savgol;
pub mod speed_bank;

use nalgebra::Matrix3;

use crate::skeleton::{JOINT_COUNT, Pose};

/// One smoothed frame.
#[derive(Clone, Debug)]
pub struct SmoothedFrame {
    /// Index of the input frame this estimates, counted from 0 per stream.
    pub index: u64,
    /// The smoothed joints, in the frame and units of the input (metres).
    pub pose: Pose,
    /// Per-joint position covariance (m²), when the method provides one.
    pub covariance: Option<Box<[Matrix3<f64>; JOINT_COUNT]>>,
}

/// A streaming smoother.
///
/// # Example
///
/// A smoother from the registry, fed a noisy clip frame by frame; every frame comes back once, in order, and
/// closer to the clean motion than the input was:
///
/// ```
/// use esfp::metrics::evaluate;
/// use esfp::noise::Profile;
/// use esfp::skeleton::Pose;
/// use esfp::smooth::{Smoother, by_name};
///
/// let clip = esfp::motion::procedural::demo_clip();
/// let noisy = Profile::Complex.corrupt(&clip.frames, 7);
/// let mut smoother: Box<dyn Smoother> = by_name("savgol", 0)?;
/// let mut out = Vec::new();
/// for pose in &noisy {
///     smoother.push(pose, &mut out); // appends the frames whose look-ahead has arrived
/// }
/// smoother.flush(&mut out);
/// assert!(out.iter().enumerate().all(|(i, frame)| frame.index == i as u64));
/// let smoothed: Vec<Pose> = out.iter().map(|frame| frame.pose).collect();
/// assert!(evaluate(&smoothed, &clip.frames).mpjpe < evaluate(&noisy, &clip.frames).mpjpe);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait Smoother: Send {
    /// The method with its full setting, e.g. `savgol(window 31, order 2)`: what a report prints beside its
    /// numbers.
    fn name(&self) -> String;
    /// Future frames needed before frame t is output; [`WHOLE_STREAM`] for offline methods.
    fn lookahead_frames(&self) -> usize;
    /// Feeds the next frame; appends every frame that became ready. Frame indices count from 0 per stream.
    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>);
    /// End of stream: emits the rest.
    fn flush(&mut self, out: &mut Vec<SmoothedFrame>);
    /// Forgets the stream, ready for a new one.
    fn reset(&mut self);
}

/// Look-ahead of a method that needs the whole stream (an offline smoother).
pub const WHOLE_STREAM: usize = usize::MAX;

/// A method name [`by_name`] does not know.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SmoothError {
    /// The name is not in [`METHODS`].
    #[error("unknown smoothing method `{name}`; known: {known}")]
    UnknownMethod {
        /// The name as given.
        name: String,
        /// [`METHODS`], comma-separated.
        known: String,
    },
    /// A learned method whose model cannot be loaded (not installed, or not an HPSTM export).
    #[error("smoothing method `{name}`: {source}")]
    Learned {
        /// The method's name.
        name: String,
        /// Why its model is not usable.
        source: hpstm::HpstmError,
    },
}

/// The method names [`by_name`] knows.
pub const METHODS: &[&str] = &[
    "noisy",
    "savgol",
    "one-euro",
    "kalman",
    "kalman-rts",
    "particle",
];

/// Whether [`by_name`] knows `name`, without building a learned smoother (it would load its model; the classical
/// ones cost nothing to build): the same [`SmoothError::UnknownMethod`] for a name it does not know.
pub fn check_name(name: &str) -> Result<(), SmoothError> {
    if classical(name, 0).is_some() || hpstm::parse_method_name(name).is_some() {
        Ok(())
    } else {
        Err(unknown(name))
    }
}

fn unknown(name: &str) -> SmoothError {
    SmoothError::UnknownMethod {
        name: name.to_string(),
        known: format!("{}, {}", METHODS.join(", "), hpstm::METHOD_NAMES.join(", ")),
    }
}

/// Builds a smoother by name with its default (tuned) settings. `seed` feeds randomised methods.
///
/// `noisy` passes its input through unchanged (the benchmark's baseline; `clean` is the same pass-through fed
/// the ground truth). Learned methods register here too.
pub fn by_name(name: &str, seed: u64) -> Result<Box<dyn Smoother>, SmoothError> {
    if let Some(smoother) = classical(name, seed) {
        return Ok(smoother);
    }
    match hpstm::Hpstm::from_method_name(name, hpstm::registry_batch_windows()) {
        Some(built) => built
            .map(|smoother| Box::new(smoother) as Box<dyn Smoother>)
            .map_err(|source| SmoothError::Learned {
                name: name.to_string(),
                source,
            }),
        None => Err(unknown(name)),
    }
}

/// The classical smoother `name` asks for, none for any other name.
fn classical(name: &str, seed: u64) -> Option<Box<dyn Smoother>> {
    Some(match name {
        "noisy" | "identity" | "clean" => Box::new(Identity::default()),
        "savgol" => Box::new(savgol::SavitzkyGolay::new(savgol::SavGolConfig::default())),
        "one-euro" => Box::new(one_euro::OneEuro::new(one_euro::OneEuroConfig::default())),
        "kalman" => Box::new(kalman::Kalman::causal(kalman::KalmanConfig::default())),
        "kalman-rts" => Box::new(kalman::Kalman::rts(kalman::KalmanConfig::default())),
        "particle" => Box::new(particle::ParticleFilter::new(
            particle::ParticleConfig::default(),
            seed,
        )),
        "particle-per-joint" => Box::new(particle::ParticleFilter::new(
            particle::ParticleConfig {
                per_joint: true,
                ..particle::ParticleConfig::default()
            },
            seed,
        )),
        _ => return None,
    })
}

/// Runs a whole clip through a smoother from a fresh state and returns one frame per input, in order.
pub fn smooth_clip(smoother: &mut dyn Smoother, frames: &[Pose]) -> Vec<SmoothedFrame> {
    smoother.reset();
    let mut out = Vec::with_capacity(frames.len());
    for pose in frames {
        smoother.push(pose, &mut out);
    }
    smoother.flush(&mut out);
    out
}

/// Passes frames through unchanged.
#[derive(Debug, Default)]
pub struct Identity {
    next: u64,
}

impl Smoother for Identity {
    fn name(&self) -> String {
        "noisy".into()
    }
    fn lookahead_frames(&self) -> usize {
        0
    }
    fn push(&mut self, pose: &Pose, out: &mut Vec<SmoothedFrame>) {
        out.push(SmoothedFrame {
            index: self.next,
            pose: *pose,
            covariance: None,
        });
        self.next += 1;
    }
    fn flush(&mut self, _out: &mut Vec<SmoothedFrame>) {}
    fn reset(&mut self) {
        self.next = 0;
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    use super::*;
    use nalgebra::Vector3;

    /// A clip whose every coordinate follows its own polynomial `f(t)`.
    pub fn clip_from(frames: usize, f: impl Fn(f64, usize, usize) -> f64) -> Vec<Pose> {
        (0..frames)
            .map(|t| {
                std::array::from_fn(|j| {
                    Vector3::new(f(t as f64, j, 0), f(t as f64, j, 1), f(t as f64, j, 2))
                })
            })
            .collect()
    }

    /// Checks the streaming contract: one output per input, indices 0..n in order, none before its look-ahead.
    pub fn check_stream_contract(smoother: &mut dyn Smoother, frames: &[Pose]) -> Vec<Pose> {
        smoother.reset();
        let lookahead = smoother.lookahead_frames();
        let mut out = Vec::new();
        for (t, pose) in frames.iter().enumerate() {
            smoother.push(pose, &mut out);
            if let Some(last) = out.last() {
                assert!(lookahead == WHOLE_STREAM || last.index as usize + lookahead <= t);
            }
        }
        smoother.flush(&mut out);
        assert_eq!(out.len(), frames.len());
        for (k, frame) in out.iter().enumerate() {
            assert_eq!(frame.index, k as u64);
        }
        out.into_iter().map(|f| f.pose).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_registered_method_keeps_the_streaming_contract() {
        let frames = test_support::clip_from(40, |t, j, c| (t * 0.1 + j as f64 + c as f64).sin());
        for name in METHODS {
            let mut smoother = by_name(name, 1).unwrap();
            for length in [1, 2, 5, 40] {
                test_support::check_stream_contract(smoother.as_mut(), &frames[..length]);
            }
        }
        assert!(by_name("nonsense", 0).is_err());
    }
}
