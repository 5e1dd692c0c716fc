//! The command loop of the stream: one tick per command period on the session's clock. Each tick takes the
//! frame it follows (live: the newest; offline: the motion at the tick's own time, waiting for it), decides
//! whether to follow, hold or go home (live safety), retargets, submits the commands and measures each frame's
//! latency when its first command has been written.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, TryRecvError};
use std::time::{Duration, Instant};

use nalgebra::Vector3;

use crate::arm::command::ArmCommand;
use crate::arm::kinematics::Kinematics;
use crate::arm::session::{Session, SessionError};
use crate::arm::stream::StreamEvent;
use crate::pipeline::stream::{Hooks, LiveStatus, StreamFrame, StreamOutcome, Upstream, add_stats};
use crate::pipeline::{
    HumanFrame, LEAD_IN_MAX_S, Motion, Playback, RunConfig, RunSummary, Spread, TickReport,
    TrackingSample,
};
use crate::retarget::Retargeter;

/// Settles the twin this long after the last command before the final sample, s.
const SETTLE_S: f64 = 0.5;
/// Margin after the computed travel time of a return home before following again, s.
const HOME_SETTLE_S: f64 = 0.5;
/// How often a live run hands over its status line, s.
const STATUS_EVERY_S: f64 = 0.25;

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
                self.frames.push_back(*frame);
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

/// Why a tick did not follow the person.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hold {
    None,
    Stalled,
    NoPerson,
}

/// What the command loop works with: the upstream's frames, the run's settings, the session it drives and the
/// retargeter it ticks, and where it reports.
pub(super) struct LoopContext<'a, 'h> {
    /// Frames (and the source's end) from the upstream thread.
    pub from_upstream: &'a Receiver<Upstream>,
    /// The run's settings.
    pub config: &'a RunConfig,
    /// The started session: the device, its clock and mirrors.
    pub session: &'a mut Session,
    /// The retargeter of this run (replaced by a fresh one after a return home).
    pub retargeter: &'a mut Retargeter<Kinematics>,
    /// Makes the fresh retargeter.
    pub new_retargeter:
        &'a dyn Fn() -> Result<Retargeter<Kinematics>, crate::retarget::ConfigError>,
    /// Ctrl-C.
    pub interrupted: &'a AtomicBool,
    /// The stream's fields of the summary are filled in here.
    pub summary: &'a mut RunSummary,
    /// The tracking samples and the retargeters' statistics.
    pub outcome: &'a mut StreamOutcome,
    /// The observers of ticks, frames and the live status.
    pub hooks: &'a mut Hooks<'h>,
    /// Live: the wall clock and the newest frame; otherwise the motion's time on the simulated clock.
    pub live: bool,
    /// The source's frame rate.
    pub fps: f64,
}

/// The tick loop: one tick per command period until the source has ended (or the run is stopped).
pub(super) fn command_loop(context: LoopContext<'_, '_>) -> Result<(), SessionError> {
    let LoopContext {
        from_upstream,
        config,
        session,
        retargeter,
        new_retargeter,
        interrupted,
        summary,
        outcome,
        hooks,
        live,
        fps,
    } = context;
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
                        (Some(fa), Some(fb)) => Some(fa.blend(fb, fraction)),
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
                let elapsed_s = wall_started.elapsed().as_secs_f64();
                on_status(&LiveStatus {
                    elapsed_s,
                    frames: buffer.received,
                    fps: buffer.received as f64 / elapsed_s.max(1e-9),
                    latency_ms_p95: Spread::of(&latencies_ms).p95,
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
    let latency = Spread::of(&latencies_ms);
    summary.latency_ms_p50 = latency.p50;
    summary.latency_ms_p95 = latency.p95;
    summary.latency_ms_max = latency.max;
    summary.latency_samples = latency.count;
    let estimate = Spread::of(&buffer.estimate_ms);
    summary.estimate_ms_p50 = estimate.p50;
    summary.estimate_ms_p95 = estimate.p95;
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
