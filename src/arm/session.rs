//! A session with the arm: the start-up checks, streaming, and the safe stop, over any [`Sink`].
//!
//! The same session drives the twin alone (simulated clock, as fast as the CPU allows) and the real arm with the
//! twin mirroring every line (wall clock). Start-up: query firmware, API version and device id (P2203–P2205),
//! mode 0, attach, wrist centred, home, and check that the arm reports home; nothing after the firmware query goes
//! out until it is answered like a uArm. End (normal, Ctrl-C or error): drop what is queued, quick stop (M2000),
//! return home slowly, and report what was sent and refused; a device never identified gets no stop at all.

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::arm::command::{ArmCommand, DeviceInfo, EncodeError, ErrorCode};
use crate::arm::emulator::PlannerSettings;
use crate::arm::kinematics::{EndEffector, Kinematics};
use crate::arm::link::{Sink, SinkError};
use crate::arm::safety::{SafetyGate, SafetyLimits, SafetyStats, SafetyViolation};
use crate::arm::stream::{CommandStream, Outgoing, StreamConfig, StreamEvent, StreamStats};
use crate::config::OutOfRange;

/// Where the arm must report itself after homing, mm (the reference system's check).
pub const HOME_WINDOW_X_MM: (f64, f64) = (190.0, 210.0);
/// The y range of the home window, mm (see [`HOME_WINDOW_X_MM`]).
pub const HOME_WINDOW_Y_MM: (f64, f64) = (-10.0, 10.0);
/// The z range of the home window, mm (see [`HOME_WINDOW_X_MM`]).
pub const HOME_WINDOW_Z_MM: (f64, f64) = (140.0, 160.0);

/// Session settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SessionConfig {
    /// Flow control of the command stream.
    pub stream: StreamConfig,
    /// Feedrate of the first move home, mm/min. Default 2000.
    pub home_feed_mm_min: f64,
    /// Feedrate of the return home after a stop; slow, since the arm may be anywhere, mm/min. Default 1000.
    pub return_feed_mm_min: f64,
    /// Longest wait for a move to finish, s. Default 20.
    pub motion_timeout_s: f64,
    /// Wait for the answer to the first query; a device that stays silent this long is not a uArm, s. Default 3
    /// (the arm's board resets when the port opens and needs a moment).
    pub hello_timeout_s: f64,
    /// The safety gate every line passes before any device (see `arm::safety`).
    pub safety: SafetyLimits,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            stream: StreamConfig::default(),
            home_feed_mm_min: 2000.0,
            return_feed_mm_min: 1000.0,
            motion_timeout_s: 20.0,
            hello_timeout_s: 3.0,
            safety: SafetyLimits::default(),
        }
    }
}

impl SessionConfig {
    /// Every setting in its range (the error names the key within `[session]`); the homing feedrates are checked
    /// against the safety gate by the configuration file, which sees both.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.stream
            .validate()
            .map_err(|error| error.within("stream"))?;
        self.safety
            .validate()
            .map_err(|error| error.within("safety"))?;
        OutOfRange::check("motion_timeout_s", self.motion_timeout_s, 5.0, 600.0).map_err(|error| {
            error.because(
                "the slow return home after a stop takes seconds; a shorter wait leaves the arm away from home",
            )
        })?;
        OutOfRange::check("hello_timeout_s", self.hello_timeout_s, 0.1, 60.0)?;
        Ok(())
    }
}

/// Why a session could not start or go on.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// The device's link failed.
    #[error(transparent)]
    Link(#[from] SinkError),
    /// A command could not be written as G-code.
    #[error("a command could not be encoded: {0}")]
    Encode(#[from] EncodeError),
    /// The device does not answer like a uArm Swift Pro.
    #[error("{device} does not answer like a uArm Swift Pro: {reason}")]
    NotAUarm {
        /// The device, as its sink describes itself.
        device: String,
        /// What it answered, or that it stayed silent.
        reason: NotAUarmReason,
    },
    /// After homing, the arm reports a position outside the home window.
    #[error(
        "after homing, {device} reports X{x:.1} Y{y:.1} Z{z:.1}, outside the home window \
         x∈(190,210) y∈(−10,10) z∈(140,160)"
    )]
    NotHome {
        /// The device, as its sink describes itself.
        device: String,
        /// Reported x, mm.
        x: f64,
        /// Reported y, mm.
        y: f64,
        /// Reported z, mm.
        z: f64,
    },
    /// A command was not answered `ok` (refused, not understood, or given up by the stream).
    #[error("{device} refused `{command}`: {detail}")]
    Refused {
        /// The device, as its sink describes itself.
        device: String,
        /// The command's G-code, without id.
        command: String,
        /// What came instead of the `ok`.
        detail: String,
    },
    /// A command got no answer within its timeout.
    #[error("{device} did not answer `{command}` within {timeout_s} s")]
    NoAnswer {
        /// The device, as its sink describes itself.
        device: String,
        /// The command's G-code, without id.
        command: String,
        /// The timeout, s.
        timeout_s: f64,
    },
    /// An earlier line's fault stopped the sending, so this command is not sent (or its answer not read): waiting
    /// out its timeout would only end in a message about a line the device may never have seen.
    #[error("{device}: gave up on `{command}`, since {fault} had stopped the sending")]
    Halted {
        /// The device, as its sink describes itself.
        device: String,
        /// The command's G-code, without id.
        command: String,
        /// The fault that stopped the sending.
        fault: String,
    },
    /// The arm did not come to rest within the motion timeout.
    #[error("{device} kept moving for more than {timeout_s} s")]
    StillMoving {
        /// The device, as its sink describes itself.
        device: String,
        /// The timeout, s.
        timeout_s: f64,
    },
    /// The safety gate refused a line; it was not sent.
    #[error("the safety gate refused a line for {device}, nothing was sent: {violation}")]
    Unsafe {
        /// The device, as its sink describes itself.
        device: String,
        /// What the gate found.
        violation: SafetyViolation,
    },
}

/// What a uArm Swift Pro's port is told to check when the device on it does not identify itself.
const CHECK_THE_PORT: &str =
    "check that this is the port of a uArm Swift Pro and that the arm is switched on";

/// Why a device is not taken for a uArm Swift Pro.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NotAUarmReason {
    /// Nothing came back to the identification query.
    #[error(
        "sent `{query}` (firmware version query) and got no answer within {timeout_s} s; {CHECK_THE_PORT}"
    )]
    Silent {
        /// The query, without id.
        query: String,
        /// How long it waited, s.
        timeout_s: f64,
    },
    /// Lines came back to the identification query, none of them a uArm reply.
    #[error(
        "sent `{query}` (firmware version query) and got no uArm reply within {timeout_s} s, only {count} \
         other line(s), the first `{first}`; {CHECK_THE_PORT}"
    )]
    Foreign {
        /// The query, without id.
        query: String,
        /// How long it waited, s.
        timeout_s: f64,
        /// How many lines came.
        count: usize,
        /// The first of them, shortened and with control characters escaped.
        first: String,
    },
    /// The identification query was answered, but not with `ok`.
    #[error(
        "`{query}` (firmware version query) was answered {answer}, not `ok V<version>`; {CHECK_THE_PORT}"
    )]
    Refused {
        /// The query, without id.
        query: String,
        /// What came instead of the `ok`.
        answer: String,
    },
    /// After homing, the position query was answered with something that is not a position.
    #[error("`P2220` (position) answered `{answer}`, not `X.. Y.. Z..`")]
    NoPosition {
        /// The answer's payload.
        answer: String,
    },
}

/// The lines a request heard that were not its answer (banners, reports, noise), counted with the first kept.
#[derive(Debug, Default)]
struct Overheard {
    count: usize,
    first: Option<String>,
}

impl Overheard {
    /// Longest part of a heard line a message quotes, characters.
    const QUOTE_CHARS: usize = 60;

    fn note(&mut self, line: &str) {
        self.count += 1;
        if self.first.is_none() {
            // A line from an unknown device may hold any bytes: escaped, so the message stays one readable line.
            let mut quoted: String = line.chars().flat_map(char::escape_debug).collect();
            if let Some((cut, _)) = quoted.char_indices().nth(Self::QUOTE_CHARS) {
                quoted.truncate(cut);
                quoted.push('…');
            }
            self.first = Some(quoted);
        }
    }
}

/// The clock the session and the pipeline share.
#[derive(Debug, Clone, Copy)]
pub enum Clock {
    /// Offline: time is whatever the caller says; the twin is stepped to it.
    Simulated {
        /// The current time, s.
        now_s: f64,
    },
    /// A real device: seconds since `start`.
    Wall {
        /// When the clock started.
        start: Instant,
    },
}

impl Clock {
    /// A simulated clock at 0 s.
    pub fn simulated() -> Self {
        Clock::Simulated { now_s: 0.0 }
    }

    /// A wall clock that starts now.
    pub fn wall() -> Self {
        Clock::Wall {
            start: Instant::now(),
        }
    }

    /// Seconds since the clock's origin.
    pub fn now_s(&self) -> f64 {
        match self {
            Clock::Simulated { now_s } => *now_s,
            Clock::Wall { start } => start.elapsed().as_secs_f64(),
        }
    }

    /// Whether this is a simulated clock.
    pub fn is_simulated(&self) -> bool {
        matches!(self, Clock::Simulated { .. })
    }

    /// Moves simulated time forward, or sleeps until the wall clock reaches `t_s`.
    pub fn wait_until(&mut self, t_s: f64) {
        match self {
            Clock::Simulated { now_s } => *now_s = now_s.max(t_s),
            Clock::Wall { start } => {
                let remaining = t_s - start.elapsed().as_secs_f64();
                if remaining > 0.0 {
                    std::thread::sleep(Duration::from_secs_f64(remaining));
                }
            }
        }
    }
}

/// What the arm said about itself.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ArmIdentity {
    /// The firmware version (`P2203`).
    pub firmware: String,
    /// The API version (`P2204`).
    pub api_version: String,
    /// The device's unique id (`P2205`).
    pub device_id: String,
    /// Where the arm reported itself after homing (`P2220`), robot frame, mm.
    pub home_reported_mm: [f64; 3],
}

/// Why the stream ended.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum EndReason {
    /// The stream ran to its end.
    #[default]
    Finished,
    /// The user interrupted it (Ctrl-C).
    Interrupted,
    /// An error ended it; the message says which.
    Error(String),
}

/// What the safe stop did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StopReport {
    /// Targets still queued that were dropped instead of sent.
    pub dropped_queued: usize,
    /// Whether the quick stop (`M2000`) was sent and answered `ok`.
    pub quick_stop_sent: bool,
    /// Whether the arm got home and came to rest.
    pub returned_home: bool,
    /// Problems during the stop (it goes on after each).
    pub problems: Vec<String>,
    /// Why nothing at all was sent to stop the device, when that was the right thing to do.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
}

/// Pause after homing on a simulated clock, s.
const HOME_SETTLE_S: f64 = 0.1;
/// Events a session keeps; the oldest half goes when it is full.
pub const EVENT_HISTORY: usize = 4096;

/// Step of the simulated clock while waiting for an answer, s.
const SIM_WAIT_STEP_S: f64 = 0.01;

/// A session with the arm: the primary device, mirrors that get every line, the clock and the safety gate.
pub struct Session {
    config: SessionConfig,
    primary: Box<dyn Sink>,
    mirrors: Vec<Box<dyn Sink>>,
    stream: CommandStream,
    mirror_streams: Vec<Option<CommandStream>>,
    clock: Clock,
    events: Vec<(f64, StreamEvent)>,
    info: ArmIdentity,
    gate: SafetyGate,
    /// Set by [`Self::stop`]: see [`Self::stop_latency_ms`].
    stop_latency_s: Option<f64>,
    /// The twin's fastest tool speed while streaming, taken when the stop begins.
    streaming_max_tool_speed_mm_s: Option<f64>,
    /// Set by the first fault (see [`is_fault`]): from then on nothing is sent until [`Self::stop`], since the
    /// arm's state is unknown and a line after a missing answer could be one more move into trouble.
    faulted: bool,
    /// Set by [`Self::stop`] while it runs: the stop is what follows a fault, so a line from before it that fails
    /// meanwhile must not hold back the quick stop and the way home.
    stopping: bool,
    /// Set by [`Self::start`] when the device did not identify itself as a uArm: only the query went out.
    unidentified: bool,
}

impl Session {
    /// `primary` answers and drives the flow control; every line it gets is also written to each mirror (the
    /// twin beside the real arm, the command log).
    pub fn new(
        config: SessionConfig,
        primary: Box<dyn Sink>,
        mirrors: Vec<Box<dyn Sink>>,
        clock: Clock,
    ) -> Self {
        let mirror_streams = mirrors
            .iter()
            .map(|sink| {
                sink.answers()
                    .then(|| CommandStream::new(config.stream.clone()))
            })
            .collect();
        let stream = CommandStream::new(config.stream.clone());
        let gate = SafetyGate::new(config.safety.clone());
        Session {
            gate,
            config,
            primary,
            mirrors,
            stream,
            mirror_streams,
            clock,
            events: Vec::new(),
            info: ArmIdentity::default(),
            stop_latency_s: None,
            streaming_max_tool_speed_mm_s: None,
            faulted: false,
            stopping: false,
            unidentified: false,
        }
    }

    /// The session's clock.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// The session's clock, mutably (to move simulated time).
    pub fn clock_mut(&mut self) -> &mut Clock {
        &mut self.clock
    }

    /// The primary device's description, for messages.
    pub fn device(&self) -> String {
        self.primary.describe()
    }

    /// What the arm said about itself at start-up (empty before [`Self::start`]).
    pub fn info(&self) -> &ArmIdentity {
        &self.info
    }

    /// What the safety gate passed and refused.
    pub fn safety_stats(&self) -> SafetyStats {
        self.gate.stats()
    }

    /// Flow-control counters of the primary device.
    pub fn stats(&self) -> StreamStats {
        self.stream.stats()
    }

    /// Counters of each answering mirror (the twin beside a real arm), by description.
    pub fn mirror_stats(&self) -> Vec<(String, StreamStats)> {
        self.mirrors
            .iter()
            .zip(&self.mirror_streams)
            .filter_map(|(sink, stream)| stream.as_ref().map(|s| (sink.describe(), s.stats())))
            .collect()
    }

    fn record(&mut self, now: f64, event: &StreamEvent) {
        // Bounded: a session may run for hours.
        if self.events.len() >= EVENT_HISTORY {
            self.events.drain(..EVENT_HISTORY / 2);
        }
        self.events.push((now, event.clone()));
    }

    /// The events recorded since the last call (at most [`EVENT_HISTORY`] of them), oldest first.
    pub fn take_events(&mut self) -> Vec<(f64, StreamEvent)> {
        std::mem::take(&mut self.events)
    }

    /// The recent events of the primary stream with their times, in order (the last [`EVENT_HISTORY`] at most).
    pub fn events(&self) -> &[(f64, StreamEvent)] {
        &self.events
    }

    /// The simulated tool position now: the primary's if it is the twin, else the first mirror that knows it.
    pub fn twin_tool_in_robot_mm(&self) -> Option<[f64; 3]> {
        self.primary
            .tool_in_robot_mm()
            .or_else(|| self.mirrors.iter().find_map(|m| m.tool_in_robot_mm()))
    }

    /// The fastest the twin's tool site moved while streaming, mm/s (primary or first mirror that knows): from
    /// the end of the start-up to the quick stop, so the homing moves (at `home_feed_mm_min` and
    /// `return_feed_mm_min`, not the stream's speed) do not count.
    pub fn twin_max_tool_speed_mm_s(&self) -> Option<f64> {
        self.streaming_max_tool_speed_mm_s
            .or_else(|| self.twin_tool_speed_so_far_mm_s())
    }

    fn twin_tool_speed_so_far_mm_s(&self) -> Option<f64> {
        self.primary
            .max_tool_speed_mm_s()
            .or_else(|| self.mirrors.iter().find_map(|m| m.max_tool_speed_mm_s()))
    }

    /// The stated bound on [`Self::stop_latency_ms`], ms ([`StreamConfig::stop_latency_bound_s`], which the flow
    /// control keeps the queued motion under).
    pub fn stop_latency_bound_ms(&self) -> f64 {
        self.config.stream.stop_latency_bound_s() * 1000.0
    }

    /// How long a quick stop takes to reach the arm's motion, ms, measured in the twin: the longest any line
    /// waited in the firmware's queue while streaming (an `M2000` sent then would have waited as long, since the
    /// firmware queues it like any line), or the stop's own `M2000` if that waited longer. Known after
    /// [`Self::stop`]; for a real arm without a twin mirror, the wall time to the `M2000`'s answer.
    pub fn stop_latency_ms(&self) -> Option<f64> {
        self.stop_latency_s.map(|s| s * 1000.0)
    }

    fn twin_queue_wait_s(&self) -> Option<f64> {
        self.primary
            .max_queue_wait_s()
            .or_else(|| self.mirrors.iter().find_map(|m| m.max_queue_wait_s()))
    }

    /// The twin's trajectory.
    pub fn twin_trajectory(&self) -> &[crate::arm::link::ToolSample] {
        let own = self.primary.trajectory();
        if !own.is_empty() {
            return own;
        }
        self.mirrors
            .iter()
            .map(|m| m.trajectory())
            .find(|t| !t.is_empty())
            .unwrap_or(&[])
    }

    /// Queues a command for the stream. A move's answer may take its own motion as well (a long one, like the
    /// way home, is answered only once most of it has run): its timeout is `move_reply_timeout_s` plus twice its
    /// firmware time from rest from the last target sent (the look-ahead can stretch it), and that time counts
    /// towards the stop-latency bound ([`StreamConfig::max_stop_latency_s`]).
    pub fn submit(&mut self, command: &ArmCommand) -> Result<(), SessionError> {
        if let ArmCommand::MoveTo {
            target_mm,
            feedrate_mm_per_min,
        } = command
            && let Some(from) = self.gate.last_target_mm()
        {
            let effector = self.gate.effector();
            let motion_s = Kinematics::new(effector)
                .joint_distance_deg(&from, target_mm)
                .map_or(0.0, |deg| {
                    PlannerSettings::for_mode(effector)
                        .move_time_from_rest_s(deg, feedrate_mm_per_min / 60.0)
                });
            let stream = &self.config.stream;
            let timeout_s =
                stream.reply_timeout_s.max(stream.move_reply_timeout_s) + 2.0 * motion_s;
            return Ok(self.stream.submit_move(command, timeout_s, motion_s)?);
        }
        Ok(self.stream.submit(command)?)
    }

    /// Sends what the flow control allows and collects answers, for at most `wait` (wall clock; a simulated
    /// device answers at once, so offline this never waits). Returns the new events.
    pub fn pump(&mut self, wait: Duration) -> Result<Vec<StreamEvent>, SessionError> {
        let deadline = Instant::now() + wait;
        let mut new_events = Vec::new();
        loop {
            let now = self.clock.now_s();
            // A line whose answer is overdue is a fault before anything more is sent: otherwise the next tick's
            // lines would go out in the same call that finds the timeout.
            for event in self.stream.check_timeouts(now) {
                self.record(now, &event);
                new_events.push(event);
            }
            if !self.stopping && new_events.iter().any(is_fault) {
                self.faulted = true;
            }
            if self.faulted {
                return Ok(new_events);
            }
            // An in-process device answers at once: one line at a time, so that after a fault nothing more has
            // gone out. A real one gets up to the in-flight limit (its answers take milliseconds).
            let burst = if self.primary.is_simulated() {
                1
            } else {
                usize::MAX
            };
            for _ in 0..burst {
                let Some(outgoing) = self.stream.next_line(now) else {
                    break;
                };
                self.send_everywhere(now, &outgoing)?;
            }
            let slice = if self.primary.is_simulated() || self.stream.in_flight() == 0 {
                Duration::ZERO
            } else {
                deadline
                    .saturating_duration_since(Instant::now())
                    .min(Duration::from_millis(5))
            };
            let lines = self.primary.receive(now, slice)?;
            let received_any = !lines.is_empty();
            for line in lines {
                let event = self.stream.on_line(&line, self.clock.now_s());
                self.record(now, &event);
                new_events.push(event);
            }
            self.pump_mirrors(now)?;
            for event in self.stream.check_timeouts(self.clock.now_s()) {
                self.record(now, &event);
                new_events.push(event);
            }
            // After a fault nothing more goes out until the caller's safe stop ([`Self::stop`]).
            if !self.stopping && new_events.iter().any(is_fault) {
                self.faulted = true;
                return Ok(new_events);
            }
            // During an E23 back-off the stream holds its lines; looping on them would never end on a
            // simulated clock.
            let can_send_more = self.stream.can_send(self.clock.now_s());
            let waiting = self.stream.in_flight() > 0 && !self.primary.is_simulated();
            if can_send_more || received_any {
                continue;
            }
            if !waiting || Instant::now() >= deadline {
                return Ok(new_events);
            }
        }
    }

    fn send_everywhere(&mut self, now: f64, outgoing: &Outgoing) -> Result<(), SessionError> {
        let comment = format!("{:?}", outgoing.slot).to_lowercase();
        // The gate's speed limit is the stream's with a quarter more (`SafetyLimits::cover_stream`): a move whose
        // step grew while it waited gets the F that keeps the tool at the stream's speed.
        let bounded = self
            .gate
            .bound_tool_speed(&outgoing.line, self.config.safety.max_speed_mm_s / 1.25);
        let line = match self.gate.check(now, &bounded) {
            Ok(line) => line,
            Err(violation) => {
                // The line never leaves: it must not wait for an answer either.
                self.stream.withdraw(outgoing.id);
                return Err(SessionError::Unsafe {
                    device: self.device(),
                    violation,
                });
            }
        };
        self.primary.send_line(now, &line, &comment)?;
        for (sink, stream) in self.mirrors.iter_mut().zip(self.mirror_streams.iter_mut()) {
            sink.send_line(now, &line, &comment)?;
            if let Some(stream) = stream {
                stream.track(outgoing, now);
            }
        }
        Ok(())
    }

    fn pump_mirrors(&mut self, now: f64) -> Result<(), SessionError> {
        for (sink, stream) in self.mirrors.iter_mut().zip(self.mirror_streams.iter_mut()) {
            let lines = sink.receive(now, Duration::ZERO)?;
            if let Some(stream) = stream {
                for line in lines {
                    stream.on_line(&line, now);
                }
                stream.check_timeouts(now);
            }
        }
        Ok(())
    }

    /// Sends one command in order and waits for its answer (advancing simulated time while it waits).
    pub fn request(
        &mut self,
        command: &ArmCommand,
        timeout_s: f64,
    ) -> Result<StreamEvent, SessionError> {
        self.request_overhearing(command, timeout_s, &mut Overheard::default())
    }

    /// `request`, noting in `overheard` the lines that came meanwhile and answer nothing in flight.
    fn request_overhearing(
        &mut self,
        command: &ArmCommand,
        timeout_s: f64,
        overheard: &mut Overheard,
    ) -> Result<StreamEvent, SessionError> {
        let encoded = command.to_gcode()?;
        let body = encoded.as_str();
        self.stream.submit_with_timeout(command, timeout_s)?;
        let started = self.clock.now_s();
        let started_wall = Instant::now();
        let mut other_fault = None;
        loop {
            for event in self.pump(Duration::from_millis(20))? {
                match &event {
                    StreamEvent::Other { line } | StreamEvent::Stray { line } => {
                        overheard.note(line)
                    }
                    StreamEvent::Position { .. } => overheard.note("@3 (a position report)"),
                    _ => {}
                }
                let answered = match &event {
                    StreamEvent::Acked { command, .. }
                    | StreamEvent::Rejected { command, .. }
                    | StreamEvent::Busy { command, .. }
                    | StreamEvent::Failed { command, .. }
                    | StreamEvent::TimedOut { command, .. } => command == body,
                    StreamEvent::UnknownCommand { echoed, .. } => echoed.contains(body),
                    _ => false,
                };
                if answered {
                    if matches!(event, StreamEvent::Busy { .. }) {
                        // The command went back into the queue; keep waiting for its next answer.
                        continue;
                    }
                    return Ok(event);
                }
                if is_fault(&event) && other_fault.is_none() {
                    other_fault = Some(describe_fault(&event));
                }
            }
            // After another line's fault the stream sends and reads nothing more until the stop, so this answer
            // cannot come: say so now instead of waiting out the timeout of a line that may never have left.
            if self.faulted {
                self.stream.clear_queue();
                return Err(SessionError::Halted {
                    device: self.device(),
                    command: body.to_string(),
                    fault: other_fault.unwrap_or_else(|| "an earlier fault".to_string()),
                });
            }
            let now = self.clock.now_s();
            if self.waited_s(started, started_wall) > timeout_s {
                self.stream.clear_queue();
                return Err(SessionError::NoAnswer {
                    device: self.device(),
                    command: body.to_string(),
                    timeout_s,
                });
            }
            self.let_simulated_time_pass(now);
        }
    }

    /// How long a wait has lasted: in the device's time (simulated for the twin, wall time for a port).
    fn waited_s(&self, started_s: f64, started_wall: Instant) -> f64 {
        if self.primary.is_simulated() {
            self.clock.now_s() - started_s
        } else {
            started_wall.elapsed().as_secs_f64()
        }
    }

    /// While waiting for a simulated device, time must pass for it to finish; a real device takes its own time,
    /// and a simulated clock then stands still so that the twin mirror sees the same times as without the port.
    fn let_simulated_time_pass(&mut self, now_s: f64) {
        if self.clock.is_simulated() && self.primary.is_simulated() {
            self.clock.wait_until(now_s + SIM_WAIT_STEP_S);
        }
    }

    /// `request`, and the payload of an `ok`; anything else is a refusal.
    fn ask(&mut self, command: &ArmCommand, timeout_s: f64) -> Result<String, SessionError> {
        match self.request(command, timeout_s)? {
            StreamEvent::Acked { payload, .. } => Ok(payload),
            other => Err(SessionError::Refused {
                device: self.device(),
                command: command.to_gcode()?,
                detail: describe_event(&other),
            }),
        }
    }

    /// Waits until the arm has finished its moves: `G2203`, which the firmware answers once motion has ended.
    /// (Polling `M2200` would give a line sequence that depends on timing; this one does not.)
    pub fn wait_until_still(&mut self) -> Result<(), SessionError> {
        let timeout = self.config.motion_timeout_s;
        match self.request(&ArmCommand::WaitForMotion, timeout)? {
            StreamEvent::Acked { .. } => Ok(()),
            StreamEvent::TimedOut { .. } => Err(SessionError::StillMoving {
                device: self.device(),
                timeout_s: timeout,
            }),
            other => Err(SessionError::Refused {
                device: self.device(),
                command: ArmCommand::WaitForMotion.to_gcode()?,
                detail: describe_event(&other),
            }),
        }
    }

    /// Start-up: identify the device, mode 0, attach, centre the wrist, go home and check it got there.
    pub fn start(&mut self) -> Result<ArmIdentity, SessionError> {
        let firmware = self.identify()?;
        let timeout = self.config.stream.reply_timeout_s;
        let api_version = self.ask(&ArmCommand::QueryDevice(DeviceInfo::Api), timeout)?;
        let device_id = self.ask(&ArmCommand::QueryDevice(DeviceInfo::UniqueId), timeout)?;
        self.ask(&ArmCommand::SetMode(EndEffector::Normal), timeout)?;
        self.ask(&ArmCommand::Attach, timeout)?;
        self.ask(&ArmCommand::Wrist { angle_deg: 90.0 }, timeout)?;
        let home = ArmCommand::MoveTo {
            target_mm: Kinematics::HOME_MM,
            feedrate_mm_per_min: self.config.home_feed_mm_min,
        };
        // The firmware answers a move once its last segment is in the planner, which for a long move takes a while.
        let homing_from_s = self.clock.now_s();
        self.ask(&home, self.config.motion_timeout_s)?;
        self.wait_until_still()?;
        // A fixed pause after homing on a simulated clock: the twin (in process or mirroring a port) then starts
        // streaming at the same instant whichever device answered the wait, so runs compare line by line.
        if self.clock.is_simulated() {
            self.clock.wait_until(homing_from_s + HOME_SETTLE_S);
            self.pump(Duration::ZERO)?;
        }
        let reported = self.ask(&ArmCommand::QueryPosition, timeout)?;
        let [x, y, z] = parse_xyz(&reported).ok_or_else(|| SessionError::NotAUarm {
            device: self.device(),
            reason: NotAUarmReason::NoPosition {
                answer: reported.clone(),
            },
        })?;
        let inside = |v: f64, (lo, hi): (f64, f64)| v > lo && v < hi;
        if !(inside(x, HOME_WINDOW_X_MM)
            && inside(y, HOME_WINDOW_Y_MM)
            && inside(z, HOME_WINDOW_Z_MM))
        {
            return Err(SessionError::NotHome {
                device: self.device(),
                x,
                y,
                z,
            });
        }
        // On a simulated clock, the twin mirroring a port got the start-up while the clock stood still (the
        // port answers in its own time): let it finish (the firmware's M17 alone waits 1 s) before streaming,
        // so that it starts from rest like the device it mirrors.
        if self.clock.is_simulated() {
            let waiting_from_s = self.clock.now_s();
            while self.primary.is_busy() || self.mirrors.iter().any(|m| m.is_busy()) {
                let now = self.clock.now_s();
                if now - waiting_from_s > self.config.motion_timeout_s {
                    return Err(SessionError::StillMoving {
                        device: self.device(),
                        timeout_s: self.config.motion_timeout_s,
                    });
                }
                self.clock.wait_until(now + SIM_WAIT_STEP_S);
                self.pump(Duration::ZERO)?;
            }
        }
        // Waits for the homing move are not streaming: the stop latency is measured from here on.
        self.primary.reset_max_queue_wait();
        self.primary.reset_max_tool_speed();
        for mirror in self.mirrors.iter_mut() {
            mirror.reset_max_queue_wait();
            mirror.reset_max_tool_speed();
        }
        self.info = ArmIdentity {
            firmware,
            api_version,
            device_id,
            home_reported_mm: [x, y, z],
        };
        Ok(self.info.clone())
    }

    /// The first line of the start-up, and the only one before the device is known to be a uArm: the firmware
    /// version query (`P2203`), waited for `hello_timeout_s`. Returns the version. Until it is answered `ok`
    /// nothing that moves an arm goes out, whatever is on the port.
    fn identify(&mut self) -> Result<String, SessionError> {
        let hello = self.config.hello_timeout_s;
        let query = ArmCommand::QueryDevice(DeviceInfo::Firmware);
        let query_text = query.to_gcode()?;
        let mut overheard = Overheard::default();
        let answer = self.request_overhearing(&query, hello, &mut overheard);
        let reason = match answer {
            Ok(StreamEvent::Acked { payload, .. }) => return Ok(payload),
            // The stream gives a line up after its own timeout (the same `hello`), the request a moment later:
            // whichever came first, the device stayed silent or said only what a uArm would not.
            Ok(StreamEvent::TimedOut { .. }) | Err(SessionError::NoAnswer { .. }) => {
                match overheard.first {
                    None => NotAUarmReason::Silent {
                        query: query_text,
                        timeout_s: hello,
                    },
                    Some(first) => NotAUarmReason::Foreign {
                        query: query_text,
                        timeout_s: hello,
                        count: overheard.count,
                        first,
                    },
                }
            }
            Ok(other) => NotAUarmReason::Refused {
                query: query_text,
                answer: describe_event(&other),
            },
            Err(SessionError::Halted { fault, .. }) => NotAUarmReason::Refused {
                query: query_text,
                answer: fault,
            },
            Err(other) => {
                self.unidentified = true;
                return Err(other);
            }
        };
        self.unidentified = true;
        Err(SessionError::NotAUarm {
            device: self.device(),
            reason,
        })
    }

    /// Whether a fault stopped the sending (until [`Self::stop`]).
    pub fn is_faulted(&self) -> bool {
        self.faulted
    }

    /// Lets the commands in flight be answered (at most the reply timeout).
    pub fn drain(&mut self) -> Result<(), SessionError> {
        let started = self.clock.now_s();
        let started_wall = Instant::now();
        while !self.stream.is_idle() && !self.faulted {
            self.pump(Duration::from_millis(20))?;
            let now = self.clock.now_s();
            if self.waited_s(started, started_wall) > self.config.stream.reply_timeout_s {
                break;
            }
            self.let_simulated_time_pass(now);
        }
        Ok(())
    }

    /// Whether the primary device is simulated in the pipeline's time.
    pub fn primary_is_simulated(&self) -> bool {
        self.primary.is_simulated()
    }

    /// The safe stop: drop queued targets, quick stop, home slowly. Never fails; problems are reported. A device
    /// that [`Self::start`] could not identify gets nothing (see [`StopReport::skipped`]).
    pub fn stop(&mut self) -> StopReport {
        if self.unidentified {
            // Only the identification query went to this device, nothing that moves an arm: there is nothing to
            // stop, even on a uArm too slow to answer in time. A device that is no uArm may read M2000 as
            // anything, or (silent) leave it unanswered for one more reply timeout, and the way home after it is
            // a move, which an unknown device must never get.
            return StopReport {
                dropped_queued: self.stream.clear_queue(),
                skipped: Some(format!(
                    "{} was not identified as a uArm and got nothing that moves an arm, so nothing was sent to \
                     stop it",
                    self.device()
                )),
                ..StopReport::default()
            };
        }
        self.stopping = true;
        let report = self.safe_stop();
        self.stopping = false;
        report
    }

    fn safe_stop(&mut self) -> StopReport {
        // The stop is what a fault leaves to send: the quick stop and the slow way home.
        self.faulted = false;
        if self.streaming_max_tool_speed_mm_s.is_none() {
            self.streaming_max_tool_speed_mm_s = self.twin_tool_speed_so_far_mm_s();
        }
        let mut report = StopReport {
            dropped_queued: self.stream.clear_queue(),
            ..StopReport::default()
        };
        let timeout = self.config.stream.reply_timeout_s;
        let streaming_wait_s = self.twin_queue_wait_s();
        let stop_from_s = self.clock.now_s();
        let stop_from_wall = Instant::now();
        match self.request(&ArmCommand::QuickStop, timeout) {
            Ok(StreamEvent::Acked { .. }) => {
                report.quick_stop_sent = true;
                self.stop_latency_s = Some(match (streaming_wait_s, self.twin_queue_wait_s()) {
                    (Some(streaming), Some(with_stop)) => streaming.max(with_stop),
                    _ => self.waited_s(stop_from_s, stop_from_wall),
                });
            }
            Ok(other) => {
                report
                    .problems
                    .push(format!("M2000 (quick stop): {}", describe_event(&other)));
                if is_fault(&other) {
                    // Unanswered or refused: the device is not taking lines, and the move home would only wait
                    // out the motion timeout behind it.
                    return report;
                }
            }
            Err(error) => {
                report.problems.push(format!("M2000 (quick stop): {error}"));
                // A device that cannot take the quick stop cannot take a move home either.
                return report;
            }
        }
        let home = ArmCommand::MoveTo {
            target_mm: Kinematics::HOME_MM,
            feedrate_mm_per_min: self.config.return_feed_mm_min,
        };
        match self
            .ask(&home, self.config.motion_timeout_s)
            .and_then(|_| self.wait_until_still())
        {
            Ok(()) => report.returned_home = true,
            Err(error) => report.problems.push(format!("return home: {error}")),
        }
        report
    }

    /// Flushes the mirrors (the command log).
    pub fn finish(&mut self) -> Vec<String> {
        let mut problems = Vec::new();
        for sink in self.mirrors.iter_mut() {
            if let Err(error) = sink.finish() {
                problems.push(error.to_string());
            }
        }
        problems
    }
}

/// Reads `X200.00 Y0.00 Z150.00` (the P2220 answer).
pub fn parse_xyz(payload: &str) -> Option<[f64; 3]> {
    let mut values = [None; 3];
    for token in payload.split_whitespace() {
        // Split after the first character, not the first byte: a reply may carry any bytes (line noise).
        let (axis, number) = token.split_at(token.chars().next().map_or(0, char::len_utf8));
        let slot = match axis {
            "X" => 0,
            "Y" => 1,
            "Z" => 2,
            _ => continue,
        };
        if let (Some(value), Ok(parsed)) = (values.get_mut(slot), number.parse::<f64>()) {
            *value = Some(parsed);
        }
    }
    match values {
        [Some(x), Some(y), Some(z)] => Some([x, y, z]),
        _ => None,
    }
}

/// An answer after which the arm's state is unknown: an error other than E22 (a counted rejection) and E23 (backed
/// off and resent), an unknown-command echo, or no answer within the timeout.
pub fn is_fault(event: &StreamEvent) -> bool {
    matches!(
        event,
        StreamEvent::Failed { .. }
            | StreamEvent::UnknownCommand { .. }
            | StreamEvent::TimedOut { .. }
    )
}

/// A fault as a message names it: the command it answered, when it answered one.
fn describe_fault(event: &StreamEvent) -> String {
    match event {
        StreamEvent::Acked { command, .. }
        | StreamEvent::Rejected { command, .. }
        | StreamEvent::Busy { command, .. }
        | StreamEvent::Failed { command, .. }
        | StreamEvent::TimedOut { command, .. } => {
            format!("`{command}` getting {}", describe_event(event))
        }
        other => format!("the answer {}", describe_event(other)),
    }
}

/// A short human description of an answer.
pub fn describe_event(event: &StreamEvent) -> String {
    match event {
        StreamEvent::Acked { payload, .. } => format!("ok {payload}"),
        StreamEvent::Rejected { code, .. } if *code == ErrorCode::Routine => {
            "E26 (path through the dead zone)".to_string()
        }
        StreamEvent::Rejected { .. } => "E22 (out of range)".to_string(),
        StreamEvent::Busy { .. } => "E23 (firmware queue full)".to_string(),
        StreamEvent::Failed { code, payload, .. } => format!("E{code} {payload}"),
        StreamEvent::UnknownCommand { echoed, .. } => format!("`{echoed}`"),
        StreamEvent::TimedOut { .. } => "no answer (timed out)".to_string(),
        other => format!("{other:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xyz_payloads_parse() {
        assert_eq!(
            parse_xyz("X200.00 Y-0.50 Z150.00"),
            Some([200.0, -0.5, 150.0])
        );
        assert_eq!(parse_xyz("V1"), None);
        // Line noise before a field must not split a multi-byte character.
        assert_eq!(parse_xyz("\u{fffd}0 X1 Y2 Z3"), Some([1.0, 2.0, 3.0]));
        assert_eq!(parse_xyz("\u{e9}X1"), None);
    }

    #[test]
    fn overheard_lines_are_counted_and_the_first_quoted_on_one_line() {
        let mut overheard = Overheard::default();
        overheard.note(&format!("\0noise\r{}", "x".repeat(100)));
        overheard.note("second");
        assert_eq!(overheard.count, 2);
        let first = overheard.first.unwrap_or_default();
        assert!(first.starts_with("\\0noise\\r"), "{first}");
        assert_eq!(first.chars().count(), Overheard::QUOTE_CHARS + 1);
        assert!(first.ends_with('…'), "{first}");
    }
}
