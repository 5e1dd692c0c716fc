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
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::arm::command::ArmCommand;
use crate::arm::kinematics::{EndEffector, Kinematics};
use crate::arm::session::{Session, SessionError};
use crate::arm::stream::StreamEvent;
use crate::estimate::EstimateError;
use crate::pipeline::{
    HumanFrame, LEAD_IN_MAX_S, Motion, Playback, RunConfig, RunSummary, TickReport, TrackingSample,
    percentile,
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
    #[error(transparent)]
    Estimate(#[from] EstimateError),
    #[error("{message}")]
    Failed { message: String },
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
#[derive(Debug, Clone)]
pub enum ScriptStep {
    /// A frame at this presentation time.
    Frame {
        time_s: f64,
        frame: Option<HumanFrame>,
    },
    /// The source fails here (a camera unplugged, a decoder error).
    Fail { message: String },
}

/// A source that plays a script: frames at given times, gaps (a frozen camera), failures. On the simulated
/// clock the gaps are in the frames' own times, so live safety is tested deterministically.
pub struct ScriptedSource {
    steps: VecDeque<ScriptStep>,
    fps: f64,
    next_index: u64,
}

impl ScriptedSource {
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
    pub index: u64,
    pub time_s: f64,
    pub available: Instant,
    /// The source's pose (before smoothing).
    pub raw: Option<HumanFrame>,
    /// What the retargeter sees: the smoothed pose (the raw one without a smoother).
    pub frame: Option<HumanFrame>,
    pub estimate_ms: f64,
}

enum Upstream {
    Frame(StreamFrame),
    End { dropped: u64 },
    Failed { message: String, dropped: u64 },
}

/// What the terminal's one-line status shows, handed over a few times a second on live runs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LiveStatus {
    pub elapsed_s: f64,
    pub frames: u64,
    pub fps: f64,
    pub latency_ms_p95: f64,
    pub frames_dropped: u64,
    pub clipped: u64,
    /// The arm's state in words: `following`, `holding (no frame)`, `holding (no person)`, `going home`.
    pub arm: &'static str,
}

/// Callbacks of a run; each must return quickly (they run on the command loop).
#[derive(Default)]
pub struct Hooks<'a> {
    pub on_tick: Option<&'a mut dyn FnMut(TickReport)>,
    /// Every frame as it reaches the command loop.
    pub on_frame: Option<&'a mut dyn FnMut(&StreamFrame)>,
    pub on_status: Option<&'a mut dyn FnMut(&LiveStatus)>,
}

/// Settles the twin this long after the last command before the final sample, s.
const SETTLE_S: f64 = 0.5;
/// Frames the upstream thread may run ahead of an offline command loop.
const OFFLINE_QUEUE: usize = 16;
/// Margin after the computed travel time of a return home before following again, s.
const HOME_SETTLE_S: f64 = 0.5;
/// How often a live run hands over its status line, s.
const STATUS_EVERY_S: f64 = 0.25;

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
            if to_loop.send(Upstream::Frame(frame)).is_err() {
                return false;
            }
        }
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
        if after_stall && let Some(smoother) = smoother.as_mut() {
            smoother.flush(&mut out);
            if !forward(&mut pending, &mut out) {
                return;
            }
            pending.clear();
            smoother.reset();
            last_pushed = None;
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
                smoother.flush(&mut out);
                if !forward(&mut pending, &mut out) {
                    return;
                }
                pending.clear();
                smoother.reset();
                last_pushed = None;
                if to_loop.send(Upstream::Frame(frame)).is_err() {
                    return;
                }
            }
            (None, _) => {
                let mut frame = frame;
                frame.frame = frame.raw.clone();
                if to_loop.send(Upstream::Frame(frame)).is_err() {
                    return;
                }
            }
        }
    }
}

/// The frames the command loop holds: consecutive arrivals in index order, old ones pruned.
#[derive(Default)]
struct FrameBuffer {
    frames: VecDeque<StreamFrame>,
    ended: bool,
    failed: Option<String>,
    dropped: u64,
    received: u64,
    with_pose: u64,
    /// Highest index received + 1.
    count: u64,
    /// The estimator's compute time of each frame with a pose, ms (sources that estimate).
    estimate_ms: Vec<f64>,
    last_arrival: Option<Instant>,
}

impl FrameBuffer {
    fn accept(&mut self, message: Upstream, hooks: &mut Hooks<'_>) {
        match message {
            Upstream::Frame(frame) => {
                self.received += 1;
                self.with_pose += u64::from(frame.raw.is_some());
                if frame.raw.is_some() && frame.estimate_ms > 0.0 {
                    self.estimate_ms.push(frame.estimate_ms);
                }
                self.count = self.count.max(frame.index + 1);
                self.last_arrival = Some(Instant::now());
                if let Some(on_frame) = hooks.on_frame.as_mut() {
                    on_frame(&frame);
                }
                self.frames.push_back(frame);
            }
            Upstream::End { dropped } => {
                self.ended = true;
                self.dropped = dropped;
            }
            Upstream::Failed { message, dropped } => {
                self.ended = true;
                self.failed = Some(message);
                self.dropped = dropped;
            }
        }
    }

    /// Takes everything that has arrived, without waiting.
    fn drain(&mut self, from: &Receiver<Upstream>, hooks: &mut Hooks<'_>) {
        loop {
            match from.try_recv() {
                Ok(message) => self.accept(message, hooks),
                Err(TryRecvError::Empty) => return,
                Err(TryRecvError::Disconnected) => {
                    self.ended = true;
                    return;
                }
            }
        }
    }

    /// Waits until the frame with `index` has arrived or the source has ended.
    fn wait_for(&mut self, index: u64, from: &Receiver<Upstream>, hooks: &mut Hooks<'_>) {
        while !self.ended && self.count <= index {
            match from.recv_timeout(Duration::from_secs(1)) {
                Ok(message) => self.accept(message, hooks),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => self.ended = true,
            }
        }
    }

    /// The newest frame at or before `index`, and the one right after it when it is `index + 1`.
    fn around(&self, index: u64) -> (Option<&StreamFrame>, Option<&StreamFrame>) {
        let at = self.frames.partition_point(|f| f.index <= index);
        let here = at.checked_sub(1).and_then(|i| self.frames.get(i));
        let next = self.frames.get(at).filter(|f| f.index == index + 1);
        (here, next)
    }

    /// Forgets frames before `index`, keeping the newest one at or before it.
    fn prune_before(&mut self, index: u64) {
        while self.frames.len() > 1 && self.frames.get(1).is_some_and(|f| f.index <= index) {
            self.frames.pop_front();
        }
    }
}

/// Blends two frames' poses at `fraction` (0 = `a`), joints and covariances.
fn blend(a: &HumanFrame, b: &HumanFrame, fraction: f64) -> HumanFrame {
    let mix = |x: f64, y: f64| x + (y - x) * fraction;
    HumanFrame {
        joints_in_human: std::array::from_fn(|j| {
            a.joints_in_human[j].zip_map(&b.joints_in_human[j], mix)
        }),
        covariance_in_human_m2: match (&a.covariance_in_human_m2, &b.covariance_in_human_m2) {
            (Some(ca), Some(cb)) => Some(Box::new(std::array::from_fn(|j| {
                ca[j].zip_map(&cb[j], mix)
            }))),
            (Some(c), None) | (None, Some(c)) => Some(c.clone()),
            (None, None) => None,
        },
    }
}

/// Everything the command loop produced.
pub struct StreamOutcome {
    pub tracking: Vec<TrackingSample>,
    pub retarget: RetargetStats,
    pub error: Option<SessionError>,
}

fn add_stats(total: &mut RetargetStats, part: RetargetStats) {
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
    let smoother = match config.build_smoother() {
        Ok(smoother) => smoother,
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
    let fps = source
        .fps_hint()
        .filter(|f| f.is_finite() && *f > 0.0)
        .unwrap_or(30.0);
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
        let result = command_loop(
            &from_upstream,
            config,
            session,
            &mut retargeter,
            &new_retargeter,
            interrupted,
            summary,
            &mut outcome,
            hooks,
            live,
            fps,
        );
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

/// Why a tick did not follow the person.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hold {
    None,
    Stalled,
    NoPerson,
}

#[allow(clippy::too_many_arguments)]
fn command_loop(
    from_upstream: &Receiver<Upstream>,
    config: &RunConfig,
    session: &mut Session,
    retargeter: &mut Retargeter<Kinematics>,
    new_retargeter: &dyn Fn() -> Result<Retargeter<Kinematics>, crate::retarget::ConfigError>,
    interrupted: &AtomicBool,
    summary: &mut RunSummary,
    outcome: &mut StreamOutcome,
    hooks: &mut Hooks<'_>,
    live: bool,
    fps: f64,
) -> Result<(), SessionError> {
    let tick_s = config.retarget.tick_s();
    let started_s = session.clock().now_s();
    let wall_started = Instant::now();
    let mut buffer = FrameBuffer::default();
    let simulated = session.clock().is_simulated();
    let stall_s = config.live.stall_ms / 1e3;

    // Fit: the one read-ahead (documented): the whole file is needed to choose the slow-down.
    let speed = if config.playback == Playback::Fit && !live {
        buffer.wait_for(u64::MAX, from_upstream, hooks);
        let motion = Motion {
            fps,
            frames: {
                let mut frames = vec![None; buffer.count as usize];
                for f in &buffer.frames {
                    if let Some(slot) = frames.get_mut(f.index as usize) {
                        *slot = f.frame.clone();
                    }
                }
                frames
            },
        };
        config.playback_speed(&motion)
    } else {
        1.0
    };
    summary.playback_speed = speed;

    // Offline lead-in (see `LEAD_IN_MAX_S`): the motion's clock waits on its first frame until the commanded
    // target has got there, so no part of the motion is spent on the approach; not counted as following.
    buffer.wait_for(if live { 0 } else { 1 }, from_upstream, hooks);
    let mut leading_in = !live
        && buffer
            .frames
            .front()
            .is_some_and(|f| f.index == 0 && f.frame.is_some());
    let mut lead_in_ticks = 0_u64;
    let max_lead_in_ticks = (LEAD_IN_MAX_S / tick_s).ceil() as u64;

    let mut last_move: Option<Vector3<f64>> = None;
    let mut last_mapped: Option<Vector3<f64>> = None;
    let mut mapping_trace = crate::retarget::metrics::MappingTrace::new(tick_s);
    let mut latencies_ms: Vec<f64> = Vec::new();
    let mut measured_up_to: Option<u64> = None;
    let mut hold_since: Option<(Hold, f64)> = None;
    let mut homed_for_lost_person = false;
    let mut homing_until_s: Option<f64> = None;
    let mut stall_counted = false;
    let mut next_status_s = 0.0;
    let mut last_used: Option<u64> = None;
    let mut k = 0_u64;
    loop {
        if interrupted.load(Ordering::SeqCst) {
            break;
        }
        let mut t = started_s + k as f64 * tick_s;
        session.clock_mut().wait_until(t);
        // On the wall clock a stall (a slow disk, a busy CPU) must not be made up by a burst of commands: the
        // ticks that were missed are skipped, and the step limit holds per real tick.
        if !simulated {
            let behind = ((session.clock().now_s() - t) / tick_s).floor();
            if behind >= 1.0 {
                let skipped = behind as u64;
                summary.ticks_skipped += skipped;
                k += skipped;
                t += skipped as f64 * tick_s;
                if leading_in {
                    lead_in_ticks += skipped;
                }
            }
        }
        // Which frame this tick follows, and how old the newest information is.
        let motion_tick = if leading_in {
            0
        } else {
            k.saturating_sub(lead_in_ticks)
        };
        let motion_s = motion_tick as f64 * tick_s * speed;
        let (frame_index, sampled, age_s) = if live {
            buffer.drain(from_upstream, hooks);
            if buffer.ended
                && buffer.failed.is_none()
                && last_used == buffer.frames.back().map(|f| f.index)
            {
                break;
            }
            if let Some(newest) = buffer.frames.back().map(|f| f.index) {
                buffer.prune_before(newest);
            }
            let newest = buffer.frames.back();
            let age_s = buffer
                .last_arrival
                .map_or(t - started_s, |at| at.elapsed().as_secs_f64());
            (
                newest.map(|f| f.index),
                newest.and_then(|f| f.frame.clone()),
                age_s,
            )
        } else {
            let position = motion_s * fps + 1e-9;
            let index = position.floor() as u64;
            buffer.wait_for(index + 1, from_upstream, hooks);
            let total_ticks = |count: u64| (count as f64 / fps / speed / tick_s).floor() as u64;
            if k >= total_ticks(buffer.count) + lead_in_ticks {
                // Past the frames known so far: only the end of the source decides (not thread timing).
                buffer.wait_for(buffer.count, from_upstream, hooks);
                if buffer.ended
                    && buffer.failed.is_none()
                    && k >= total_ticks(buffer.count) + lead_in_ticks
                {
                    break;
                }
            }
            buffer.prune_before(index);
            let (here, next) = buffer.around(index);
            let age_s = here.map_or(f64::INFINITY, |f| motion_s - f.time_s);
            let fraction = position - index as f64;
            let sampled = match (here, next) {
                (Some(a), Some(b)) if a.index == index && fraction >= 1e-6 => {
                    match (&a.frame, &b.frame) {
                        (Some(fa), Some(fb)) => Some(blend(fa, fb, fraction)),
                        _ => a.frame.clone(),
                    }
                }
                (Some(a), _) => a.frame.clone(),
                (None, _) => None,
            };
            (here.map(|f| f.index), sampled, age_s)
        };
        let stalled = if live {
            age_s > stall_s || (buffer.failed.is_some())
        } else {
            // Offline, time is the motion's: a frame older than the stall limit (a gap in a scripted or
            // frozen source) or a failed source is a stall; past the end of a finished file is not.
            age_s > stall_s + 1.0 / fps || (buffer.failed.is_some() && age_s > 1.0 / fps)
        };
        let hold = if stalled {
            Hold::Stalled
        } else if sampled.is_none() && frame_index.is_some() {
            Hold::NoPerson
        } else {
            Hold::None
        };
        let now_s = t - started_s;
        match (hold, hold_since) {
            (Hold::None, _) => {
                hold_since = None;
                stall_counted = false;
                homed_for_lost_person = false;
            }
            (h, Some((previous, _))) if previous == h => {}
            (h, _) => hold_since = Some((h, now_s)),
        }
        if hold == Hold::Stalled && !stall_counted {
            summary.source_stalls += 1;
            stall_counted = true;
        }
        let held_s = hold_since.map_or(0.0, |(_, since)| now_s - since);
        if hold == Hold::Stalled {
            summary.stall_held_s += tick_s;
            if held_s >= config.live.stall_stop_s {
                summary.stall_stopped = true;
                let reason = match &buffer.failed {
                    Some(message) => format!("the source failed ({message})"),
                    None => format!("no frame for {:.1} s", held_s + stall_s),
                };
                summary.end = crate::arm::session::EndReason::Error(format!(
                    "{reason}: the arm held, then stopped slowly and went home"
                ));
                break;
            }
        }

        // Sample the twin before this tick's command: the previous one has had its nominal duration.
        for event in session.pump(Duration::ZERO)? {
            stop_on_fault(session, config, &event)?;
        }
        let tool_now = hooks
            .on_tick
            .is_some()
            .then(|| session.twin_tool_in_robot_mm().map(Vector3::from))
            .flatten();
        let tracked_before = outcome.tracking.len();
        if let (Some(target), Some(tool)) = (last_move.take(), session.twin_tool_in_robot_mm()) {
            outcome.tracking.push(TrackingSample {
                t_s: t - started_s,
                target_in_robot_mm: target,
                tool_in_robot_mm: Vector3::from(tool),
                mapped_in_robot_mm: last_mapped.take(),
            });
        }
        let tick_started = Instant::now();
        // While the arm travels home after nobody was in view, it is not given targets: the fresh retargeter
        // starts from home once the arm is there.
        let going_home = homing_until_s.is_some_and(|until| now_s < until);
        let observed = if hold == Hold::Stalled || going_home {
            None
        } else {
            sampled.as_ref()
        };
        let tick = retargeter.tick(observed.map(HumanFrame::observation));
        let tool_at_tick = session.twin_tool_in_robot_mm().map(Vector3::from);
        mapping_trace.record(&tick, tool_at_tick, !leading_in);
        last_mapped = tick
            .mapped_in_robot_mm
            .filter(|_| !tick.clipped && !leading_in);
        if leading_in {
            lead_in_ticks += 1;
            let arrived = tick.goal_in_robot_mm.is_none_or(|goal| {
                (retargeter.commanded_in_robot_mm() - goal).norm() <= config.retarget.deadband_mm
            });
            if arrived || lead_in_ticks >= max_lead_in_ticks {
                leading_in = false;
                summary.lead_in_s = lead_in_ticks as f64 * tick_s;
            }
        }
        let mut wrote = false;
        if let Some(target) = tick.command {
            for command in target.commands() {
                summary.commands += 1;
                if !buffer.ended {
                    summary.commands_while_live += 1;
                }
                session.submit(&command)?;
                if let ArmCommand::MoveTo { target_mm, .. } = command {
                    last_move = Some(target_mm);
                }
            }
            wrote = true;
        }
        if hold == Hold::NoPerson && !homed_for_lost_person && held_s >= config.live.lost_person_s {
            // Nobody for a while: home slowly, and follow from there with a fresh retargeter (which assumes the
            // arm at home) once someone is back.
            session.submit(&ArmCommand::MoveTo {
                target_mm: Kinematics::HOME_MM,
                feedrate_mm_per_min: config.session.return_feed_mm_min,
            })?;
            let distance_mm =
                (retargeter.commanded_in_robot_mm() - Vector3::from(Kinematics::HOME_MM)).norm();
            let speed_mm_s = (config.session.return_feed_mm_min / 60.0).max(1.0);
            homing_until_s = Some(now_s + distance_mm / speed_mm_s + HOME_SETTLE_S);
            summary.lost_person_homes += 1;
            homed_for_lost_person = true;
            if let Ok(fresh) = new_retargeter() {
                add_stats(&mut outcome.retarget, retargeter.stats());
                *retargeter = fresh;
            }
            last_move = None;
        }
        // Write what is queued now, then stamp the frame's latency: the first command computed from it has
        // reached the sink.
        let mut events = session.pump(Duration::ZERO)?;
        let mut tick_latencies = Vec::new();
        if wrote
            && let Some(index) = frame_index
            && measured_up_to.is_none_or(|m| index > m)
            && let Some(frame) = buffer.frames.iter().find(|f| f.index == index)
        {
            let latency_ms = frame.available.elapsed().as_secs_f64() * 1e3;
            latencies_ms.push(latency_ms);
            tick_latencies.push(latency_ms);
            measured_up_to = Some(index);
        }
        last_used = frame_index;
        let wait = if session.primary_is_simulated() {
            Duration::ZERO
        } else if simulated {
            // A real device on a simulated clock (a deterministic check of the serial path): wait for every
            // answer, so that the flow control decides exactly as with the twin in process.
            Duration::from_secs_f64(config.session.stream.reply_timeout_s)
        } else {
            Duration::from_secs_f64(tick_s * 0.5)
        };
        if !wait.is_zero() {
            events.extend(session.pump(wait)?);
        }
        let mut rejected_e22 = 0u32;
        for event in events {
            stop_on_fault(session, config, &event)?;
            if let StreamEvent::Rejected { command, .. } = event {
                rejected_e22 += 1;
                if last_move.is_some() && command.starts_with("G0") {
                    last_move = None;
                }
            }
        }
        if let Some(observe) = hooks.on_tick.as_mut() {
            observe(TickReport {
                tick: k,
                t_s: t - started_s,
                frame_index: frame_index.unwrap_or(0) as usize,
                frame: observed.cloned(),
                retarget: tick,
                move_in_robot_mm: tick
                    .command
                    .filter(|c| c.move_position)
                    .map(|c| c.position_in_robot_mm),
                tool_in_robot_mm: tool_now,
                tracking: outcome.tracking.get(tracked_before).copied(),
                rejected_e22,
                latencies_ms: tick_latencies,
                work_s: tick_started.elapsed().as_secs_f64(),
            });
        }
        if live && t - started_s >= next_status_s {
            next_status_s = t - started_s + STATUS_EVERY_S;
            if let Some(on_status) = hooks.on_status.as_mut() {
                let mut sorted = latencies_ms.clone();
                sorted.sort_by(f64::total_cmp);
                let elapsed_s = wall_started.elapsed().as_secs_f64();
                on_status(&LiveStatus {
                    elapsed_s,
                    frames: buffer.received,
                    fps: buffer.received as f64 / elapsed_s.max(1e-9),
                    latency_ms_p95: percentile(&sorted, 0.95),
                    frames_dropped: buffer.dropped,
                    clipped: retargeter.stats().clipped + outcome.retarget.clipped,
                    arm: match hold {
                        Hold::Stalled => "holding (no frame)",
                        Hold::NoPerson if homed_for_lost_person => "home (no person)",
                        Hold::NoPerson => "holding (no person)",
                        Hold::None => "following",
                    },
                });
            }
        }
        k += 1;
    }
    summary.frames = buffer.received;
    summary.frames_with_pose = buffer.with_pose;
    summary.frames_dropped = buffer.dropped;
    summary.source_failure = buffer.failed.clone();
    summary.wall_s = wall_started.elapsed().as_secs_f64();
    latencies_ms.sort_by(f64::total_cmp);
    summary.latency_ms_p50 = percentile(&latencies_ms, 0.5);
    summary.latency_ms_p95 = percentile(&latencies_ms, 0.95);
    summary.latency_ms_max = latencies_ms.last().copied().unwrap_or(0.0);
    summary.latency_samples = latencies_ms.len() as u64;
    buffer.estimate_ms.sort_by(f64::total_cmp);
    summary.estimate_ms_p50 = percentile(&buffer.estimate_ms, 0.5);
    summary.estimate_ms_p95 = percentile(&buffer.estimate_ms, 0.95);
    summary.mapping = mapping_trace.summary(retargeter.reach(), retargeter.workspace());
    if summary.stall_stopped {
        // The safe stop (the caller's) comes next; nothing else is sent.
        return Ok(());
    }
    session.drain()?;
    let now = session.clock().now_s();
    session.clock_mut().wait_until(now + SETTLE_S);
    session.pump(Duration::ZERO)?;
    if let (Some(target), Some(tool)) = (last_move, session.twin_tool_in_robot_mm()) {
        outcome.tracking.push(TrackingSample {
            t_s: session.clock().now_s() - started_s,
            target_in_robot_mm: target,
            tool_in_robot_mm: Vector3::from(tool),
            mapped_in_robot_mm: last_mapped,
        });
    }
    Ok(())
}

/// Ends the stream on an answer that leaves the arm's state unknown: an error other than E22 (counted) and E23
/// (backed off and resent), an unknown-command echo (a bug on our side), or no answer within the reply timeout.
/// The caller's safe stop is then the only thing sent.
pub(crate) fn stop_on_fault(
    session: &Session,
    config: &RunConfig,
    event: &StreamEvent,
) -> Result<(), SessionError> {
    match event {
        StreamEvent::Failed {
            command,
            code,
            payload,
            ..
        } => Err(SessionError::Refused {
            device: session.device(),
            command: command.clone(),
            detail: format!("E{code} {payload}").trim_end().to_string(),
        }),
        StreamEvent::UnknownCommand { echoed, .. } => Err(SessionError::Refused {
            device: session.device(),
            command: echoed.clone(),
            detail: "the firmware does not know this command (echo:Unknown command)".to_string(),
        }),
        StreamEvent::TimedOut { command, .. } => Err(SessionError::NoAnswer {
            device: session.device(),
            command: command.clone(),
            timeout_s: config.session.stream.reply_timeout_s,
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
