//! Frame sources into the streaming pipeline: decoded frames (video, image folder, camera) through a per-frame
//! model (BlazePose) into [`PoseSource`] frames in the human frame, each stamped with the instant it became
//! available; and live pacing that drops stale frames.
//!
//! Offline (a file without `--realtime`) frames are decoded ahead on their own thread ([`Prefetch`](crate::estimate::source::Prefetch)) and every
//! one is estimated. Live (a camera, or a file paced at its own frame rate with `--realtime`), frames arrive on
//! the wall clock and the estimator always takes the newest one: a frame that arrives while the previous one is
//! still being estimated replaces the waiting one instead of queueing behind it ([`LatestFrame`]). A live
//! source's reader starts when the pipeline starts it ([`PoseSource::start`]), so that the arm's start-up homing
//! does not eat the beginning of a video.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Condvar, Mutex};
use std::thread;
use std::time::Instant;

use crate::arm::link::{RecorderSink, SinkError};
use crate::arm::session::{Clock, Session};
use crate::estimate::source::{Frame, FrameSource, SourceError};
use crate::estimate::{EstimateError, FrameModel};
use crate::pipeline::stream::{Hooks, PoseSource, PoseSourceError, SourceFrame};
use crate::pipeline::{
    HumanFrame, PipelineError, RunConfig, RunOutcome, human_from_camera, run_source, twin_sink,
};
use crate::twin::Twin;
use crate::twin::replay::{ReplaySettings, read_log, replay};

/// Decoded frames: prefetched from a file, or the newest of a live source.
pub enum Frames {
    /// A file's frames, decoded ahead and every one estimated (offline).
    Buffered(Box<dyn FrameSource + Send>),
    /// A live source's frames on the wall clock, the newest one winning.
    Live(LatestFrame),
}

/// A frame source and a per-frame model as a [`PoseSource`]: joints in the human frame.
pub struct EstimatingSource<M> {
    frames: Frames,
    model: M,
    frame: Frame,
    fps: f64,
    limit: Option<u64>,
    taken: u64,
}

impl<M: FrameModel + Send> EstimatingSource<M> {
    /// `fallback_fps` where the source states no rate (an image folder's configured rate); at most `limit` frames.
    pub fn new(frames: Frames, model: M, fallback_fps: f64, limit: Option<u64>) -> Self {
        let hint = match &frames {
            Frames::Buffered(source) => source.fps_hint(),
            Frames::Live(source) => source.fps_hint(),
        };
        EstimatingSource {
            frames,
            model,
            frame: Frame::default(),
            fps: hint
                .filter(|f| f.is_finite() && *f > 0.0)
                .unwrap_or(fallback_fps),
            limit,
            taken: 0,
        }
    }

    /// Total frames when the container states it.
    pub fn frame_count_hint(&self) -> Option<u64> {
        let count = match &self.frames {
            Frames::Buffered(source) => source.frame_count_hint(),
            Frames::Live(source) => source.frame_count_hint(),
        };
        match (count, self.limit) {
            (Some(n), Some(m)) => Some(n.min(m)),
            (n, None) => n,
            (None, m) => m,
        }
    }
}

impl<M: FrameModel + Send> PoseSource for EstimatingSource<M> {
    fn start(&mut self) {
        if let Frames::Live(source) = &self.frames {
            source.start();
        }
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>, PoseSourceError> {
        if self.limit.is_some_and(|m| self.taken >= m) {
            return Ok(None);
        }
        let (available, live) = match &mut self.frames {
            Frames::Buffered(source) => {
                if !source
                    .next_frame(&mut self.frame)
                    .map_err(EstimateError::from)?
                {
                    return Ok(None);
                }
                (Instant::now(), false)
            }
            Frames::Live(source) => match source
                .next_stamped(&mut self.frame)
                .map_err(EstimateError::from)?
            {
                Some(at) => (at, true),
                None => return Ok(None),
            },
        };
        self.taken += 1;
        let started = Instant::now();
        let pose = self.model.estimate_frame(&self.frame)?;
        let estimate_ms = started.elapsed().as_secs_f64() * 1e3;
        let rotation = human_from_camera();
        Ok(Some(SourceFrame {
            index: self.frame.index,
            // Offline the frame's slot in the motion is its index (the tick sampling is then independent of
            // container timestamps); live, what the source stamped.
            time_s: if live {
                self.frame.time_s
            } else {
                self.frame.index as f64 / self.fps
            },
            available,
            frame: pose.map(|pose| HumanFrame {
                joints_in_human: pose.joints_in_camera.map(|j| rotation * j),
                covariance_in_human_m2: None,
            }),
            estimate_ms,
        }))
    }

    fn fps_hint(&self) -> Option<f64> {
        Some(self.fps)
    }

    fn is_live(&self) -> bool {
        matches!(self.frames, Frames::Live(_))
    }

    fn frames_dropped(&self) -> u64 {
        match &self.frames {
            Frames::Live(source) => source.dropped(),
            Frames::Buffered(_) => 0,
        }
    }
}

/// A source paced on the wall clock whose consumer always gets the newest frame: a reader thread decodes (and, for
/// a file, waits until each frame's presentation time), overwriting the one waiting frame; the consumer blocks only
/// while nothing new has arrived. The source is opened at once (a missing camera fails here), read from
/// [`LatestFrame::start`] on.
pub struct LatestFrame {
    shared: Arc<(Mutex<Slot>, Condvar)>,
    frame_count: Option<u64>,
    fps: Option<f64>,
    worker: Option<thread::JoinHandle<()>>,
}

#[derive(Default)]
struct Slot {
    /// The newest frame and when it became available.
    frame: Option<(Frame, Instant)>,
    ended: Option<Result<(), SourceError>>,
    dropped: u64,
    go: bool,
    stop: bool,
}

impl LatestFrame {
    /// Opens the source with `open` on the reader thread. `pace` waits for each frame's presentation time (a file
    /// played in real time); a camera paces itself.
    pub fn spawn<S, F>(open: F, pace: bool) -> Result<Self, SourceError>
    where
        S: FrameSource,
        F: FnOnce() -> Result<S, SourceError> + Send + 'static,
    {
        let shared = Arc::new((Mutex::new(Slot::default()), Condvar::new()));
        let (hint_tx, hint_rx) = std::sync::mpsc::channel();
        let reader_shared = Arc::clone(&shared);
        let worker = thread::Builder::new()
            .name("esfp-live-frames".into())
            .spawn(move || {
                let mut source = match open() {
                    Ok(source) => {
                        let _ = hint_tx.send(Ok((source.frame_count_hint(), source.fps_hint())));
                        source
                    }
                    Err(error) => {
                        let _ = hint_tx.send(Err(error));
                        return;
                    }
                };
                let (lock, ready) = &*reader_shared;
                {
                    let Ok(mut slot) = lock.lock() else { return };
                    while !slot.go && !slot.stop {
                        let Ok(next) = ready.wait(slot) else { return };
                        slot = next;
                    }
                    if slot.stop {
                        return;
                    }
                }
                let started = Instant::now();
                let mut spare = Frame::default();
                loop {
                    let outcome = source.next_frame(&mut spare);
                    if pace && let Ok(true) = outcome {
                        let due = std::time::Duration::from_secs_f64(spare.time_s.max(0.0));
                        if let Some(wait) = due.checked_sub(started.elapsed()) {
                            thread::sleep(wait);
                        }
                    }
                    let Ok(mut slot) = lock.lock() else { return };
                    if slot.stop {
                        return;
                    }
                    match outcome {
                        Ok(true) => {
                            let fresh = (std::mem::take(&mut spare), Instant::now());
                            if let Some((stale, _)) = slot.frame.replace(fresh) {
                                slot.dropped += 1;
                                spare = stale;
                            }
                        }
                        Ok(false) => slot.ended = Some(Ok(())),
                        Err(error) => slot.ended = Some(Err(error)),
                    }
                    let ended = slot.ended.is_some();
                    drop(slot);
                    ready.notify_all();
                    if ended {
                        return;
                    }
                }
            })
            .map_err(|e| SourceError::Unsupported {
                what: format!("cannot start the frame-reading thread: {e}"),
            })?;
        let (frame_count, fps) = hint_rx.recv().map_err(|_| SourceError::ThreadLost)??;
        Ok(LatestFrame {
            shared,
            frame_count,
            fps,
            worker: Some(worker),
        })
    }

    /// Starts reading (and, for a paced file, its clock). Idempotent.
    pub fn start(&self) {
        if let Ok(mut slot) = self.shared.0.lock() {
            slot.go = true;
        }
        self.shared.1.notify_all();
    }

    /// Frames that a newer one replaced before they were taken.
    pub fn dropped(&self) -> u64 {
        self.shared.0.lock().map_or(0, |slot| slot.dropped)
    }

    /// The newest frame and when it became available, waiting for one; `None` at the end. Starts the reader
    /// if nobody did.
    pub fn next_stamped(&mut self, frame: &mut Frame) -> Result<Option<Instant>, SourceError> {
        self.start();
        let (lock, ready) = &*self.shared;
        let mut slot = lock.lock().map_err(|_| SourceError::ThreadLost)?;
        loop {
            if let Some((newest, at)) = slot.frame.take() {
                *frame = newest;
                return Ok(Some(at));
            }
            match slot.ended.take() {
                Some(Ok(())) => {
                    slot.ended = Some(Ok(()));
                    return Ok(None);
                }
                Some(Err(error)) => {
                    slot.ended = Some(Ok(()));
                    return Err(error);
                }
                None => {}
            }
            slot = ready.wait(slot).map_err(|_| SourceError::ThreadLost)?;
        }
    }
}

impl FrameSource for LatestFrame {
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        Ok(self.next_stamped(frame)?.is_some())
    }

    fn frame_count_hint(&self) -> Option<u64> {
        self.frame_count
    }

    fn fps_hint(&self) -> Option<f64> {
        self.fps
    }
}

impl Drop for LatestFrame {
    fn drop(&mut self) {
        if let Ok(mut slot) = self.shared.0.lock() {
            slot.stop = true;
        }
        self.shared.1.notify_all();
        // The reader may be blocked in the decoder; it sees `stop` after its current frame and exits.
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// Why a run in the twin could not be set up or checked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FollowError {
    /// The command log could not be created.
    #[error(transparent)]
    Log(#[from] SinkError),
    /// The twin could not be built, or the log could not be read back for its check.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

/// Streams `source` into the twin (simulated clock) with the command log written to `log_path`, then takes the
/// reach numbers from the twin's replay check of that log, as `esfp run` does.
pub fn follow_in_twin(
    source: &mut dyn PoseSource,
    config: &RunConfig,
    replay_settings: &ReplaySettings,
    log_path: &Path,
    interrupted: &AtomicBool,
    hooks: &mut Hooks<'_>,
) -> Result<RunOutcome, FollowError> {
    let started = Instant::now();
    let recorder = RecorderSink::create(log_path)?;
    let twin = twin_sink().map_err(PipelineError::from)?;
    let mut session = Session::new(
        config.session.clone(),
        twin,
        vec![Box::new(recorder)],
        Clock::simulated(),
    );
    let mut outcome = run_source(source, config, &mut session, interrupted, hooks);
    // The log is flushed when the session (and its recorder) goes.
    drop(session);
    let lines = read_log(log_path).map_err(PipelineError::from)?;
    let report = replay(
        &lines,
        Twin::default_arm().map_err(PipelineError::from)?,
        replay_settings,
    );
    outcome.summary.apply_twin_check(&report);
    outcome.summary.total_wall_s = started.elapsed().as_secs_f64();
    outcome.summary.fps = outcome.summary.frames as f64 / outcome.summary.total_wall_s.max(1e-9);
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames as fast as asked, each stamped with its index, `count` in all.
    struct Counter {
        next: u64,
        count: u64,
        pace_s: f64,
    }

    impl FrameSource for Counter {
        fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
            if self.next >= self.count {
                return Ok(false);
            }
            frame.index = self.next;
            frame.time_s = self.next as f64 * self.pace_s;
            self.next += 1;
            Ok(true)
        }
        fn fps_hint(&self) -> Option<f64> {
            Some(1.0 / self.pace_s)
        }
    }

    #[test]
    fn a_slow_consumer_gets_the_newest_frames_and_never_a_backlog() {
        let mut live = LatestFrame::spawn(
            || {
                Ok(Counter {
                    next: 0,
                    count: 40,
                    pace_s: 0.005,
                })
            },
            true,
        )
        .unwrap();
        let mut frame = Frame::default();
        let mut seen = Vec::new();
        let mut stamps = Vec::new();
        while let Some(at) = live.next_stamped(&mut frame).unwrap() {
            seen.push(frame.index);
            stamps.push(at);
            // Slower than the source (5 ms per frame): frames pile up behind us unless stale ones are dropped.
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
        assert!(stamps.windows(2).all(|w| w[0] <= w[1]));
        assert!(seen.len() < 25, "a backlog was delivered: {seen:?}");
        assert_eq!(live.dropped() as usize + seen.len(), 40);
        assert_eq!(
            seen.last(),
            Some(&39),
            "the end of the source is still reached"
        );
    }

    #[test]
    fn a_live_source_waits_for_its_start() {
        let live = LatestFrame::spawn(
            || {
                Ok(Counter {
                    next: 0,
                    count: 5,
                    pace_s: 0.001,
                })
            },
            true,
        )
        .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(30));
        // Nothing was read (so nothing was dropped) before the start.
        assert_eq!(live.dropped(), 0);
        assert!(live.shared.0.lock().unwrap().frame.is_none());
    }
}
