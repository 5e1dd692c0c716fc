//! The streaming pipeline: source → (estimator) → streaming smoother → retargeter on the command tick → session
//! → sink. One graph for every input.
//!
//! Contract:
//! - A [`PoseSource`] yields frames one at a time (a camera, a video, an image folder, a joint file, a motion in
//!   memory, a scripted test source). An upstream thread pulls them, pushes each pose into the smoother
//!   ([`Smoother::push`]) and forwards every smoothed frame as soon as the smoother emits it (its look-ahead has
//!   arrived). A frame without a pose ends the smoother's stream (flushed, then reset), so nothing is smoothed
//!   across a gap. No stage waits for the end of the input; the one exception is `playback = "fit"`, which
//!   slows a whole file down and therefore reads it to its end before the first tick.
//! - The command loop runs on the session's clock at the command rate. Offline (simulated clock) each tick
//!   samples the motion at its own time (blending neighbouring frames), waiting for the frames it needs, so the
//!   result does not depend on thread timing: the same input gives the same command log. Live (wall clock) each
//!   tick takes the newest smoothed frame; frames the estimator could not keep up with were dropped upstream.
//! - Latency is measured per frame on the wall clock: from the instant the frame was available (grabbed, its
//!   presentation time reached, or read from a file) to the instant the first command computed from it was
//!   written to the sink, look-ahead wait included.
//! - Live safety: no new frame for `live.stall_ms` holds the arm; a stall (or a failed source) longer than
//!   `live.stall_stop_s` ends the run in the session's slow stop and return home; no person for
//!   `live.lost_person_s` sends the arm home slowly (and it follows again when someone is back).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, SyncSender};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::arm::kinematics::{EndEffector, Kinematics};
use crate::arm::session::{Session, SessionError};
use crate::config::OutOfRange;
use crate::estimate::EstimateError;
use crate::pipeline::{
    HumanFrame, Motion, Playback, RunConfig, RunSummary, TickReport, TrackingSample,
};
use crate::retarget::{RetargetStats, Retargeter};
use crate::skeleton::Pose;
use crate::smooth::{Smoother, WHOLE_STREAM};

/// Live-safety settings (`[live]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveConfig {
    /// No new frame for this long holds the arm where it is, ms. Default 500.
    pub stall_ms: f64,
    /// A stall (or a failed source) longer than this ends the run: slow stop and return home, s. Default 3.
    pub stall_stop_s: f64,
    /// No person in the picture for this long sends the arm home slowly, s. Default 5.
    pub lost_person_s: f64,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            stall_ms: 500.0,
            stall_stop_s: 3.0,
            lost_person_s: 5.0,
        }
    }
}

impl LiveConfig {
    /// Every setting in its range (the error names the key within `[live]`).
    pub fn validate(&self) -> Result<(), OutOfRange> {
        OutOfRange::check("stall_ms", self.stall_ms, 50.0, 60_000.0)?;
        OutOfRange::check("stall_stop_s", self.stall_stop_s, 0.1, 600.0)?;
        OutOfRange::check("lost_person_s", self.lost_person_s, 0.1, 3600.0)?;
        Ok(())
    }
}

/// One frame out of a source, already in the human frame.
#[derive(Debug, Clone)]
pub struct SourceFrame {
    /// 0-based position in the source (a live source may skip indices: dropped frames).
    pub index: u64,
    /// Presentation time from the start of the source, s.
    pub time_s: f64,
    /// When the frame became available (grabbed, presentation time reached, read).
    pub available: Instant,
    /// The pose, `None` where nobody was found.
    pub frame: Option<HumanFrame>,
    /// Compute time of the estimate, ms (0 for sources that do not estimate).
    pub estimate_ms: f64,
}

/// Why a source stopped delivering.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PoseSourceError {
    /// Reading, decoding or estimating a frame failed.
    #[error(transparent)]
    Estimate(#[from] EstimateError),
    /// The source failed for another reason.
    #[error("{message}")]
    Failed {
        /// The failure in words.
        message: String,
    },
}

/// Frames into the pipeline, one at a time.
pub trait PoseSource: Send {
    /// Begins delivering (a live source's clock starts here, after the arm's start-up); offline a no-op.
    fn start(&mut self) {}
    /// The next frame (blocking until one is available), or `None` at the end of the source.
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError>;
    /// Nominal frame rate, when known.
    fn fps_hint(&self) -> Option<f64>;
    /// Live: frames arrive on the wall clock and the newest one wins.
    fn is_live(&self) -> bool;
    /// Frames a newer one replaced before they were taken (live sources).
    fn frames_dropped(&self) -> u64 {
        0
    }
}

impl<S: PoseSource + ?Sized> PoseSource for Box<S> {
    fn start(&mut self) {
        (**self).start()
    }
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError> {
        (**self).next_frame()
    }
    fn fps_hint(&self) -> Option<f64> {
        (**self).fps_hint()
    }
    fn is_live(&self) -> bool {
        (**self).is_live()
    }
    fn frames_dropped(&self) -> u64 {
        (**self).frames_dropped()
    }
}

/// A motion held in memory (a joint file, the demo) as an offline source.
pub struct MotionSource {
    motion: Motion,
    next: usize,
}

impl MotionSource {
    /// Plays `motion` from its first frame, at its own frame rate.
    pub fn new(motion: Motion) -> Self {
        MotionSource { motion, next: 0 }
    }
}

impl PoseSource for MotionSource {
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError> {
        let Some(frame) = self.motion.frames.get_mut(self.next) else {
            return Ok(None);
        };
        let index = self.next as u64;
        self.next += 1;
        Ok(Some(SourceFrame {
            index,
            time_s: index as f64 / self.motion.fps,
            available: Instant::now(),
            frame: frame.take(),
            estimate_ms: 0.0,
        }))
    }
    fn fps_hint(&self) -> Option<f64> {
        Some(self.motion.fps)
    }
    fn is_live(&self) -> bool {
        false
    }
}

/// One step of a [`ScriptedSource`].
// A test script holds a few hundred steps: their size does not matter, and unboxed frames keep scripts plain.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum ScriptStep {
    /// A frame at this presentation time.
    Frame {
        /// Presentation time from the start of the source, s.
        time_s: f64,
        /// The pose, `None` where nobody was found.
        frame: Option<HumanFrame>,
    },
    /// The source fails here (a camera unplugged, a decoder error).
    Fail {
        /// The failure in words.
        message: String,
    },
}

/// A source that plays a script: frames at given times, gaps (a frozen camera), failures. On the simulated
/// clock the gaps are in the frames' own times, so live safety is tested deterministically.
pub struct ScriptedSource {
    steps: VecDeque<ScriptStep>,
    fps: f64,
    next_index: u64,
}

impl ScriptedSource {
    /// Plays `steps` in order; `fps` is the nominal frame rate that turns frame times into indices.
    pub fn new(fps: f64, steps: impl IntoIterator<Item = ScriptStep>) -> Self {
        ScriptedSource {
            steps: steps.into_iter().collect(),
            fps,
            next_index: 0,
        }
    }
}

impl PoseSource for ScriptedSource {
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError> {
        match self.steps.pop_front() {
            None => Ok(None),
            Some(ScriptStep::Fail { message }) => Err(PoseSourceError::Failed { message }),
            Some(ScriptStep::Frame { time_s, frame }) => {
                // The index follows the time, so a gap in time is a gap in indices (as a frozen camera gives).
                let index = ((time_s * self.fps).round().max(0.0) as u64).max(self.next_index);
                self.next_index = index + 1;
                Ok(Some(SourceFrame {
                    index,
                    time_s,
                    available: Instant::now(),
                    frame,
                    estimate_ms: 0.0,
                }))
            }
        }
    }
    fn fps_hint(&self) -> Option<f64> {
        Some(self.fps)
    }
    fn is_live(&self) -> bool {
        false
    }
}

/// A frame as the command loop gets it: the estimator's pose and the smoother's.
#[derive(Debug, Clone)]
pub struct StreamFrame {
    /// 0-based position in the source (a live source may skip indices: dropped frames).
    pub index: u64,
    /// Presentation time from the start of the source, s.
    pub time_s: f64,
    /// When the frame became available (grabbed, presentation time reached, read).
    pub available: Instant,
    /// The source's pose (before smoothing).
    pub raw: Option<HumanFrame>,
    /// What the retargeter sees: the smoothed pose (the raw one without a smoother).
    pub frame: Option<HumanFrame>,
    /// Compute time of the estimate, ms (0 for sources that do not estimate).
    pub estimate_ms: f64,
}

pub(super) enum Upstream {
    Frame(Box<StreamFrame>),
    End { dropped: u64 },
    Failed { message: String, dropped: u64 },
}

/// What the terminal's one-line status shows, handed over a few times a second on live runs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LiveStatus {
    /// Wall time since the stream started, s.
    pub elapsed_s: f64,
    /// Frames that reached the command loop so far.
    pub frames: u64,
    /// Those frames per second of wall time.
    pub fps: f64,
    /// 95th percentile of the frame latency so far, ms.
    pub latency_ms_p95: f64,
    /// Frames a newer one replaced before the estimator got to them.
    pub frames_dropped: u64,
    /// Ticks so far whose mapped wrist was projected onto the reachable set.
    pub clipped: u64,
    /// The arm's state in words: `following`, `holding (no frame)`, `holding (no person)`, `going home`.
    pub arm: &'static str,
}

/// Callbacks of a run; each must return quickly (they run on the command loop).
#[derive(Default)]
pub struct Hooks<'a> {
    /// Every command tick's report.
    pub on_tick: Option<&'a mut dyn FnMut(TickReport)>,
    /// Every frame as it reaches the command loop.
    pub on_frame: Option<&'a mut dyn FnMut(&StreamFrame)>,
    /// The live status, a few times a second (live runs only).
    pub on_status: Option<&'a mut dyn FnMut(&LiveStatus)>,
}

/// Frames the upstream thread may run ahead of an offline command loop.
const OFFLINE_QUEUE: usize = 16;

/// Pushes a source's frames through the smoother into `to_loop`, until the end, a failure or `stop`.
///
/// Live, the estimator may skip source frames it could not keep up with. The smoother's look-ahead is counted in
/// frames at the source's rate, so feeding it only the estimated frames would stretch its look-ahead (and the
/// latency) by the drop factor: 7 frames at 24 fps are 292 ms, 7 estimated frames at 11 fps are 640 ms. The
/// skipped frames are therefore filled in on the source's frame grid, linearly between the estimates on either
/// side, before the newer estimate is pushed; those fill-ins drive the smoother only and never reach the command
/// loop. A frame is emitted once an estimate at or beyond its look-ahead exists, wherever the drops fell.
fn run_upstream(
    source: &mut dyn PoseSource,
    mut smoother: Option<Box<dyn Smoother>>,
    to_loop: SyncSender<Upstream>,
    stop: &AtomicBool,
    stall_s: f64,
) {
    let fill_skipped = source.is_live();
    let mut previous_time_s: Option<f64> = None;
    // Frames pushed into the smoother and not yet emitted, oldest first; `None` for a filled-in skipped frame.
    let mut pending: VecDeque<Option<StreamFrame>> = VecDeque::new();
    // The last estimate pushed into the smoother since its last reset: its index and pose.
    let mut last_pushed: Option<(u64, Pose)> = None;
    let mut out = Vec::new();
    let forward = |pending: &mut VecDeque<Option<StreamFrame>>,
                   out: &mut Vec<crate::smooth::SmoothedFrame>|
     -> bool {
        for smoothed in out.drain(..) {
            let Some(Some(mut frame)) = pending.pop_front() else {
                continue;
            };
            frame.frame = Some(HumanFrame {
                joints_in_human: smoothed.pose,
                covariance_in_human_m2: smoothed
                    .covariance
                    .or_else(|| frame.raw.as_ref()?.covariance_in_human_m2.clone()),
            });
            if to_loop.send(Upstream::Frame(Box::new(frame))).is_err() {
                return false;
            }
        }
        true
    };
    // Finishes the smoothed stream so far and starts the smoother afresh (after a stall or a gap): the frames on
    // either side are not smoothed together. False when the command loop has gone.
    let restart = |smoother: &mut Box<dyn Smoother>,
                   pending: &mut VecDeque<Option<StreamFrame>>,
                   out: &mut Vec<crate::smooth::SmoothedFrame>,
                   last_pushed: &mut Option<(u64, Pose)>|
     -> bool {
        smoother.flush(out);
        if !forward(pending, out) {
            return false;
        }
        pending.clear();
        smoother.reset();
        *last_pushed = None;
        true
    };
    loop {
        if stop.load(Ordering::SeqCst) {
            return;
        }
        let next = source.next_frame();
        let dropped = source.frames_dropped();
        let item = match next {
            Ok(Some(item)) => item,
            Ok(None) | Err(_) => {
                if let Some(smoother) = smoother.as_mut() {
                    smoother.flush(&mut out);
                    if !forward(&mut pending, &mut out) {
                        return;
                    }
                }
                let _ = to_loop.send(match next {
                    Err(error) => Upstream::Failed {
                        message: error.to_string(),
                        dropped,
                    },
                    _ => Upstream::End { dropped },
                });
                return;
            }
        };
        let frame = StreamFrame {
            index: item.index,
            time_s: item.time_s,
            available: item.available,
            frame: None,
            raw: item.frame,
            estimate_ms: item.estimate_ms,
        };
        // A stall (no frame for longer than the stall limit) also breaks the stream: the frames after it are not
        // smoothed together with the ones before.
        let after_stall = previous_time_s.is_some_and(|t| frame.time_s - t > stall_s);
        previous_time_s = Some(frame.time_s);
        if after_stall
            && let Some(smoother) = smoother.as_mut()
            && !restart(smoother, &mut pending, &mut out, &mut last_pushed)
        {
            return;
        }
        match (smoother.as_mut(), frame.raw.as_ref()) {
            (Some(smoother), Some(raw)) => {
                let pose = raw.joints_in_human;
                if fill_skipped
                    && let Some((last_index, last_pose)) = last_pushed.as_ref()
                    && frame.index > last_index + 1
                {
                    let span = (frame.index - last_index) as f64;
                    for skipped in last_index + 1..frame.index {
                        let fraction = (skipped - last_index) as f64 / span;
                        let filled: Pose = std::array::from_fn(|j| {
                            last_pose[j] + (pose[j] - last_pose[j]) * fraction
                        });
                        pending.push_back(None);
                        smoother.push(&filled, &mut out);
                    }
                }
                last_pushed = Some((frame.index, pose));
                pending.push_back(Some(frame));
                smoother.push(&pose, &mut out);
                // The smoother's contract is one output per input in order; more outputs than inputs would be
                // a broken method, and are dropped rather than attributed to the wrong frames.
                if !forward(&mut pending, &mut out) {
                    return;
                }
            }
            (Some(smoother), None) => {
                // A gap: the stream so far is finished first, then the smoother starts afresh.
                if !restart(smoother, &mut pending, &mut out, &mut last_pushed) {
                    return;
                }
                if to_loop.send(Upstream::Frame(Box::new(frame))).is_err() {
                    return;
                }
            }
            (None, _) => {
                let mut frame = frame;
                frame.frame = frame.raw.clone();
                if to_loop.send(Upstream::Frame(Box::new(frame))).is_err() {
                    return;
                }
            }
        }
    }
}

/// Everything the command loop produced.
pub struct StreamOutcome {
    /// The tracking samples, in time order.
    pub tracking: Vec<TrackingSample>,
    /// The retargeter's counters over the stream.
    pub retarget: RetargetStats,
    /// The session error that ended the stream early, if one did.
    pub error: Option<SessionError>,
}

pub(super) fn add_stats(total: &mut RetargetStats, part: RetargetStats) {
    total.ticks += part.ticks;
    total.ticks_with_pose += part.ticks_with_pose;
    total.clipped += part.clipped;
    total.commands += part.commands;
    total.held_uncertain += part.held_uncertain;
    total.slowed += part.slowed;
    total.invalid_pose += part.invalid_pose;
    total.held_unreachable += part.held_unreachable;
}

/// Runs `source` through the smoother (`config.smoother`) and the retargeter into `session`, which must be
/// started. Fills the summary's stream fields (frames, latency, live safety) and returns the tracking samples.
pub fn stream(
    source: &mut dyn PoseSource,
    config: &RunConfig,
    session: &mut Session,
    interrupted: &AtomicBool,
    summary: &mut RunSummary,
    hooks: &mut Hooks<'_>,
) -> StreamOutcome {
    let mut outcome = StreamOutcome {
        tracking: Vec::new(),
        retarget: RetargetStats::default(),
        error: None,
    };
    let live = source.is_live();
    let new_retargeter = || {
        Retargeter::new(
            // `fit` slows the whole motion down instead of shrinking it.
            match config.playback {
                Playback::Fit => config.retarget.full_size(),
                Playback::Realtime => config.retarget.clone(),
            },
            Kinematics::new(EndEffector::Normal),
        )
    };
    let mut retargeter = match new_retargeter() {
        Ok(r) => r,
        Err(error) => {
            summary.end = crate::arm::session::EndReason::Error(error.to_string());
            return outcome;
        }
    };
    let fps = source
        .fps_hint()
        .filter(|f| f.is_finite() && *f > 0.0)
        .unwrap_or(30.0);
    let smoother = match config.build_smoother() {
        // The smoothers count frames at 30 fps; a faster source is resampled for them (`smooth::rate`).
        Ok(smoother) => smoother.map(|s| crate::smooth::rate::for_source_rate(s, fps)),
        Err(error) => {
            summary.end = crate::arm::session::EndReason::Error(error.to_string());
            return outcome;
        }
    };
    let lookahead = smoother.as_ref().map_or(0, |s| s.lookahead_frames());
    if live && (lookahead == WHOLE_STREAM || config.playback == Playback::Fit) {
        summary.end = crate::arm::session::EndReason::Error(if lookahead == WHOLE_STREAM {
            format!(
                "the smoother `{}` needs the whole stream before its first output; a live source needs a \
                 streaming one (savgol, one-euro, kalman, hpstm)",
                config.smoother
            )
        } else {
            "playback = \"fit\" slows a whole file down and needs it read ahead; a live source plays in real \
             time (use playback = \"realtime\")"
                .to_string()
        });
        return outcome;
    }
    summary.lookahead_frames = if lookahead == WHOLE_STREAM {
        None
    } else {
        Some(lookahead as u64)
    };
    summary.source_fps = fps;
    source.start();
    let stop_upstream = AtomicBool::new(false);
    let (to_loop, from_upstream) = mpsc::sync_channel(if live { 1024 } else { OFFLINE_QUEUE });
    std::thread::scope(|scope| {
        let upstream = std::thread::Builder::new()
            .name("esfp-upstream".into())
            .spawn_scoped(scope, || {
                run_upstream(
                    source,
                    smoother,
                    to_loop,
                    &stop_upstream,
                    config.live.stall_ms / 1e3,
                )
            });
        if let Err(error) = upstream {
            summary.end = crate::arm::session::EndReason::Error(format!(
                "cannot start the pipeline thread: {error}"
            ));
            return;
        }
        let result = super::tick::command_loop(super::tick::LoopContext {
            from_upstream: &from_upstream,
            config,
            session,
            retargeter: &mut retargeter,
            new_retargeter: &new_retargeter,
            interrupted,
            summary,
            outcome: &mut outcome,
            hooks,
            live,
            fps,
        });
        stop_upstream.store(true, Ordering::SeqCst);
        // Unblock an upstream thread waiting on a full queue.
        drop(from_upstream);
        if let Err(error) = result {
            outcome.error = Some(error);
        }
    });
    add_stats(&mut outcome.retarget, retargeter.stats());
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use std::sync::mpsc::Receiver;

    /// A live source that delivers only the listed indices of a 24 fps stream (the rest were "dropped").
    struct Skipping {
        indices: VecDeque<u64>,
    }

    impl PoseSource for Skipping {
        fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError> {
            Ok(self.indices.pop_front().map(|index| SourceFrame {
                index,
                time_s: index as f64 / 24.0,
                available: Instant::now(),
                frame: Some(HumanFrame {
                    joints_in_human: [Vector3::new(index as f64 * 1e-3, 0.0, 1.0); 24],
                    covariance_in_human_m2: None,
                }),
                estimate_ms: 0.0,
            }))
        }
        fn fps_hint(&self) -> Option<f64> {
            Some(24.0)
        }
        fn is_live(&self) -> bool {
            true
        }
    }

    /// Runs the upstream stage with Savitzky–Golay over `indices` and returns the indices that reached the loop.
    fn forwarded(indices: &[u64]) -> Vec<u64> {
        let smoother = crate::smooth::by_name("savgol", 0).ok();
        assert!(smoother.is_some(), "savgol is registered");
        let mut source = Skipping {
            indices: indices.iter().copied().collect(),
        };
        let (to_loop, from_upstream) = mpsc::sync_channel(1024);
        let stop = AtomicBool::new(false);
        run_upstream(&mut source, smoother, to_loop, &stop, 10.0);
        let mut out = Vec::new();
        while let Ok(Upstream::Frame(frame)) = from_upstream.try_recv() {
            out.push(frame.index);
        }
        out
    }

    #[test]
    fn filled_in_frames_never_reach_the_loop_and_every_estimate_does() {
        let indices: Vec<u64> = (0..200).step_by(3).collect();
        assert_eq!(forwarded(&indices), indices);
    }

    #[test]
    fn a_dropping_live_source_waits_for_the_lookahead_in_source_frames_not_estimates() {
        // Every third frame is estimated: the frame t must come out as soon as the estimate at or after
        // t + look-ahead has been pushed, not after look-ahead more estimates.
        let smoother = crate::smooth::by_name("savgol", 0).ok();
        let lookahead = smoother.as_ref().map_or(0, |s| s.lookahead_frames()) as u64;
        assert!(lookahead > 1, "savgol looks ahead");
        /// Reads what the stage forwarded each time it asks for the next frame: everything forwarded by then
        /// came out of the push of the frame delivered before.
        struct Watching {
            inner: Skipping,
            from_upstream: Receiver<Upstream>,
            last_delivered: Option<u64>,
            out_after: Vec<(u64, Option<u64>)>,
        }
        impl Watching {
            fn collect(&mut self) {
                while let Ok(Upstream::Frame(frame)) = self.from_upstream.try_recv() {
                    self.out_after.push((frame.index, self.last_delivered));
                }
            }
        }
        impl PoseSource for Watching {
            fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError> {
                self.collect();
                let frame = self.inner.next_frame()?;
                self.last_delivered = frame.as_ref().map(|f| f.index);
                Ok(frame)
            }
            fn fps_hint(&self) -> Option<f64> {
                Some(24.0)
            }
            fn is_live(&self) -> bool {
                true
            }
        }
        let indices: Vec<u64> = (0..120).step_by(3).collect();
        let (to_loop, from_upstream) = mpsc::sync_channel(1024);
        let mut source = Watching {
            inner: Skipping {
                indices: indices.iter().copied().collect(),
            },
            from_upstream,
            last_delivered: None,
            out_after: Vec::new(),
        };
        let stop = AtomicBool::new(false);
        run_upstream(&mut source, smoother, to_loop, &stop, 10.0);
        let last = indices.last().copied().unwrap_or(0);
        let out: Vec<u64> = source.out_after.iter().map(|(index, _)| *index).collect();
        let due: Vec<u64> = indices
            .iter()
            .copied()
            .filter(|index| index + lookahead <= last)
            .collect();
        assert_eq!(
            out, due,
            "every frame whose look-ahead arrived came out, in order"
        );
        for (index, after) in source.out_after {
            let after = after.unwrap_or(0);
            if index + lookahead <= last {
                assert!(
                    after >= index + lookahead,
                    "frame {index} out before its look-ahead (after the estimate of {after})"
                );
                assert!(
                    after < index + lookahead + 3,
                    "frame {index} waited for more than its look-ahead (after {after}, look-ahead {lookahead})"
                );
            }
        }
    }
}
