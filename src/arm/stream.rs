//! The command stream: G-code lines with `#n` ids, a bounded number in flight, replies matched by id.
//!
//! The stream knows no clock and no port: the caller passes the time (seconds, any monotonic origin), hands the
//! lines it returns to the link, and feeds back every line the link received. That keeps it deterministic and
//! lets the same code drive the in-process emulator, a pseudo-terminal and the real arm.
//!
//! Targets are latest-wins: a new tool position replaces a queued one that was not sent yet (and the same for
//! the wrist), so a slow arm never works through a backlog of stale targets. Other commands keep their order.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::arm::command::{ArmCommand, EncodeError, ErrorCode, Reply};
use crate::arm::emulator::EmulatorConfig;
use crate::config::OutOfRange;

/// Flow-control settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StreamConfig {
    /// Commands sent but not answered, at most. Default 2 (the vendor SDK's habit).
    pub max_in_flight: usize,
    /// A command unanswered for this long is given up, s. Default 2 (the vendor SDK's timeout).
    pub reply_timeout_s: f64,
    /// After an E23 (firmware queue full) nothing is sent for this long, s. Default 0.2.
    pub busy_backoff_s: f64,
    /// A move unanswered for this long beyond its own motion time is given up, s. Default 2: the firmware answers
    /// a move once its last segment is in the planner, which a streamed move (the host keeps them about a tick
    /// long, see `Session::submit`) reaches within the few lines ahead of it.
    pub move_reply_timeout_s: f64,
    /// The stated bound on the quick-stop latency, s. Default 0.25. `M2000` runs only after the lines ahead of it
    /// in the firmware's queue are planned, so a move is not sent while the predicted motion of the moves in
    /// flight and its own would exceed this (one move always may go); see [`Self::stop_latency_bound_s`].
    pub max_stop_latency_s: f64,
}

impl Default for StreamConfig {
    fn default() -> Self {
        StreamConfig {
            max_in_flight: 3,
            reply_timeout_s: 2.0,
            busy_backoff_s: 0.2,
            move_reply_timeout_s: 2.0,
            max_stop_latency_s: 0.25,
        }
    }
}

impl StreamConfig {
    /// Every setting in its range (the error names the key within `[session.stream]`).
    pub fn validate(&self) -> Result<(), OutOfRange> {
        // More lines out than the firmware's queue holds wait in its 128-byte serial buffer, where one that does
        // not fit is lost, and every one of them delays a quick stop.
        let queue_lines = EmulatorConfig::default().queue_capacity;
        if !(1..=queue_lines).contains(&self.max_in_flight) {
            return Err(OutOfRange {
                key: "max_in_flight".to_string(),
                value: self.max_in_flight as f64,
                min: 1.0,
                max: queue_lines as f64,
                why: Some("the firmware's command queue holds that many lines"),
            });
        }
        OutOfRange::check("reply_timeout_s", self.reply_timeout_s, 1.5, 60.0).map_err(|error| {
            error.because("the firmware answers M17 (attach) only after a 1 s pause")
        })?;
        OutOfRange::check("busy_backoff_s", self.busy_backoff_s, 0.01, 10.0)?;
        OutOfRange::check("move_reply_timeout_s", self.move_reply_timeout_s, 0.1, 60.0)?;
        OutOfRange::check("max_stop_latency_s", self.max_stop_latency_s, 0.01, 5.0)?;
        Ok(())
    }

    /// The longest a quick stop waits before it stops the arm, s: the firmware queues `M2000` like any line and
    /// reads it only after the lines ahead of it are planned, which the motion of the moves in flight bounds;
    /// the stream keeps that predicted motion within `max_stop_latency_s` (a single longer move excepted, like
    /// the way home, which is never streamed behind others).
    pub fn stop_latency_bound_s(&self) -> f64 {
        self.max_stop_latency_s
    }
}

/// The slot a command waits in.
pub fn slot_of(command: &ArmCommand) -> Slot {
    if command.is_motion() {
        Slot::Position
    } else if matches!(command, ArmCommand::Wrist { .. }) {
        Slot::Wrist
    } else {
        Slot::Ordered
    }
}

/// How a queued command relates to the ones after it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Slot {
    /// A tool position target: a newer one replaces it while it waits.
    Position,
    /// A wrist servo target: a newer one replaces it while it waits.
    Wrist,
    /// Everything else (queries, attach, mode): sent in order, never dropped.
    Ordered,
}

/// The firmware's largest id (the SDK counts 1..9999 and wraps).
pub const MAX_ID: u32 = 9999;

/// What a received line meant.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum StreamEvent {
    /// `$n ok payload`.
    Acked {
        /// The line's id.
        id: u32,
        /// The command without its id.
        command: String,
        /// What followed `ok`.
        payload: String,
        /// Time from sending to the answer, s.
        latency_s: f64,
    },
    /// `$n E22` or `$n ok E22`: the firmware refused an unreachable target; `$n ok E26`: it refused the straight
    /// path to it (through the dead zone). Either way the arm did not move and the stream goes on.
    Rejected {
        /// The line's id.
        id: u32,
        /// The command without its id.
        command: String,
        /// E22 (unreachable) or E26 (path through the dead zone).
        code: ErrorCode,
    },
    /// `$n E23`: the firmware queue was full; the command goes back into the queue unless a newer target
    /// replaced it, and sending pauses for the back-off.
    Busy {
        /// The line's id.
        id: u32,
        /// The command without its id.
        command: String,
    },
    /// `$n E<code>` other than 22/23.
    Failed {
        /// The line's id.
        id: u32,
        /// The command without its id.
        command: String,
        /// The error number.
        code: u32,
        /// What followed the code.
        payload: String,
    },
    /// `echo:Unknown command: "..."`: the firmware did not understand a line we sent. Always a bug on our side.
    UnknownCommand {
        /// The id of the line in flight it was matched to (the one whose text it echoes, else the oldest), if any.
        id: Option<u32>,
        /// The command as the firmware echoed it.
        echoed: String,
    },
    /// No reply within the timeout.
    TimedOut {
        /// The line's id.
        id: u32,
        /// The command without its id.
        command: String,
    },
    /// `@3 X Y Z R`: the arm's reported position.
    Position {
        /// Tool x, robot frame, mm.
        x: f64,
        /// Tool y, robot frame, mm.
        y: f64,
        /// Tool z, robot frame, mm.
        z: f64,
        /// Wrist servo angle, degrees (NaN if the report had none).
        r: f64,
    },
    /// A reply whose id matches nothing in flight (a late reply after a timeout, say).
    Stray {
        /// The line as received, trimmed.
        line: String,
    },
    /// Anything else the arm printed (banners, other reports).
    Other {
        /// The line as received, trimmed.
        line: String,
    },
}

/// Counters over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StreamStats {
    /// Commands queued, and lines tracked for a mirror.
    pub submitted: u64,
    /// Targets that a newer one replaced before they were sent.
    pub superseded: u64,
    /// Lines handed out to send (less those withdrawn).
    pub sent: u64,
    /// Lines answered `ok`.
    pub acked: u64,
    /// Moves refused as unreachable (E22).
    pub rejected_e22: u64,
    /// Moves refused for their path through the dead zone (`ok E26`).
    pub rejected_e26: u64,
    /// E23 answers (firmware queue full).
    pub busy_e23: u64,
    /// Other error answers.
    pub failed: u64,
    /// Lines the firmware did not understand.
    pub unknown_command: u64,
    /// Lines given up unanswered.
    pub timed_out: u64,
    /// Replies that matched nothing in flight.
    pub stray: u64,
}

#[derive(Debug, Clone)]
struct Queued {
    slot: Slot,
    body: String,
    /// Overrides the configured reply timeout (a long move is answered late).
    timeout_s: Option<f64>,
    /// Predicted firmware motion of the line, s (0 for what does not move the tool).
    motion_s: f64,
}

#[derive(Debug, Clone)]
struct InFlight {
    id: u32,
    slot: Slot,
    body: String,
    sent_at_s: f64,
    timeout_s: f64,
    motion_s: f64,
}

/// One line to write to the link.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// The line's `#n` id.
    pub id: u32,
    /// The slot it waited in.
    pub slot: Slot,
    /// The command without its id.
    pub body: String,
    /// How long an answer may take, s.
    pub timeout_s: f64,
    /// Predicted firmware motion of the line, s.
    pub motion_s: f64,
    /// The full line without the newline, e.g. `#7 G0 X200.00 Y0.00 Z150.00 F3000`.
    pub line: String,
}

/// The flow control: the queue of commands with its latest-wins slots, the lines in flight, and counters.
pub struct CommandStream {
    config: StreamConfig,
    next_id: u32,
    queue: VecDeque<Queued>,
    in_flight: VecDeque<InFlight>,
    paused_until_s: f64,
    stats: StreamStats,
}

impl CommandStream {
    /// An empty stream with these settings; ids start at 1.
    pub fn new(config: StreamConfig) -> Self {
        CommandStream {
            config,
            next_id: 1,
            queue: VecDeque::new(),
            in_flight: VecDeque::new(),
            paused_until_s: f64::NEG_INFINITY,
            stats: StreamStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> StreamStats {
        self.stats
    }

    /// Lines sent and not answered yet.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// Commands waiting to be sent.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// Whether everything submitted has been answered (or given up).
    pub fn is_idle(&self) -> bool {
        self.queue.is_empty() && self.in_flight.is_empty()
    }

    /// Queues one command. A motion or wrist target replaces a waiting one of its kind. Both get
    /// `move_reply_timeout_s`: the firmware answers a move only once its last segment is planned, and reads
    /// nothing behind it meanwhile, which takes as long as the motion ahead.
    pub fn submit(&mut self, command: &ArmCommand) -> Result<(), EncodeError> {
        let body = command.to_gcode()?;
        let slot = slot_of(command);
        self.submit_gcode(slot, body);
        if slot != Slot::Ordered {
            let timeout_s = self
                .config
                .reply_timeout_s
                .max(self.config.move_reply_timeout_s);
            if let Some(last) = self.queue.back_mut() {
                last.timeout_s = Some(timeout_s);
            }
        }
        Ok(())
    }

    /// `submit` with its own reply timeout, for commands known to be answered late (a long move home).
    pub fn submit_with_timeout(
        &mut self,
        command: &ArmCommand,
        timeout_s: f64,
    ) -> Result<(), EncodeError> {
        self.submit(command)?;
        if let Some(last) = self.queue.back_mut() {
            last.timeout_s = Some(timeout_s);
        }
        Ok(())
    }

    /// `submit_with_timeout` for a move whose firmware motion is predicted to take `motion_s` (see
    /// [`StreamConfig::max_stop_latency_s`]).
    pub fn submit_move(
        &mut self,
        command: &ArmCommand,
        timeout_s: f64,
        motion_s: f64,
    ) -> Result<(), EncodeError> {
        self.submit_with_timeout(command, timeout_s)?;
        if let Some(last) = self.queue.back_mut() {
            last.motion_s = motion_s.max(0.0);
        }
        Ok(())
    }

    /// The predicted motion of the lines in flight, s.
    pub fn motion_in_flight_s(&self) -> f64 {
        self.in_flight.iter().map(|f| f.motion_s).sum()
    }

    /// Whether the head of the queue may go now as far as the stop-latency bound goes.
    fn within_stop_latency(&self) -> bool {
        let Some(head) = self.queue.front() else {
            return true;
        };
        self.in_flight.is_empty()
            || self.motion_in_flight_s() + head.motion_s <= self.config.max_stop_latency_s
    }

    /// Queues an already-encoded body (G-code without id), for replaying logs.
    pub fn submit_gcode(&mut self, slot: Slot, body: impl Into<String>) {
        self.stats.submitted += 1;
        let replaced = (slot != Slot::Ordered)
            .then(|| self.queue.iter().position(|queued| queued.slot == slot))
            .flatten();
        if let Some(index) = replaced {
            self.queue.remove(index);
            self.stats.superseded += 1;
        }
        self.queue.push_back(Queued {
            slot,
            body: body.into(),
            timeout_s: None,
            motion_s: 0.0,
        });
    }

    /// Forgets a line that was handed out but never sent (the safety gate refused it), so that it does not wait
    /// for an answer; returns whether it was in flight.
    pub fn withdraw(&mut self, id: u32) -> bool {
        let taken = self.take_in_flight(id).is_some();
        if taken {
            self.stats.sent = self.stats.sent.saturating_sub(1);
        }
        taken
    }

    /// Drops everything not yet sent (before a quick stop, say); returns how many were dropped.
    pub fn clear_queue(&mut self) -> usize {
        let dropped = self.queue.len();
        self.queue.clear();
        dropped
    }

    /// Whether `next_line(now_s)` would hand out a line.
    pub fn can_send(&self, now_s: f64) -> bool {
        !self.queue.is_empty()
            && self.in_flight.len() < self.config.max_in_flight
            && now_s >= self.paused_until_s
            && self.within_stop_latency()
    }

    /// The next line to send now, if the flow control allows one.
    pub fn next_line(&mut self, now_s: f64) -> Option<Outgoing> {
        if self.in_flight.len() >= self.config.max_in_flight
            || now_s < self.paused_until_s
            || !self.within_stop_latency()
        {
            return None;
        }
        let queued = self.queue.pop_front()?;
        let id = self.next_id;
        self.next_id = if id >= MAX_ID { 1 } else { id + 1 };
        let line = format!("#{id} {}", queued.body);
        self.in_flight.push_back(InFlight {
            id,
            slot: queued.slot,
            body: queued.body.clone(),
            sent_at_s: now_s,
            timeout_s: queued.timeout_s.unwrap_or(self.config.reply_timeout_s),
            motion_s: queued.motion_s,
        });
        self.stats.sent += 1;
        Some(Outgoing {
            id,
            slot: queued.slot,
            body: queued.body,
            line,
            timeout_s: queued.timeout_s.unwrap_or(self.config.reply_timeout_s),
            motion_s: queued.motion_s,
        })
    }

    /// Registers a line that another stream decided to send, so that a mirror's replies (the twin beside the real
    /// arm) are matched and counted the same way.
    pub fn track(&mut self, sent: &Outgoing, now_s: f64) {
        self.stats.submitted += 1;
        self.stats.sent += 1;
        self.in_flight.push_back(InFlight {
            id: sent.id,
            slot: sent.slot,
            body: sent.body.clone(),
            sent_at_s: now_s,
            timeout_s: sent.timeout_s,
            motion_s: sent.motion_s,
        });
    }

    /// Interprets one received line.
    pub fn on_line(&mut self, line: &str, now_s: f64) -> StreamEvent {
        let trimmed = line.trim();
        match Reply::parse(trimmed) {
            Reply::Ok {
                id: Some(id),
                payload,
            } => match self.take_in_flight(id) {
                Some(flight) => {
                    self.stats.acked += 1;
                    StreamEvent::Acked {
                        id,
                        command: flight.body,
                        payload,
                        latency_s: now_s - flight.sent_at_s,
                    }
                }
                None => self.stray(trimmed),
            },
            Reply::Error {
                id: Some(id),
                code,
                payload,
                ..
            } => match self.take_in_flight(id) {
                Some(flight) => self.on_error(id, flight, code, payload, now_s),
                None => self.stray(trimmed),
            },
            Reply::UnknownCommand { command: echoed } => {
                self.stats.unknown_command += 1;
                // The echo carries the line as the firmware saw it; match it to what we sent, else the oldest.
                let index = self
                    .in_flight
                    .iter()
                    .position(|f| echoed.contains(f.body.as_str()) || f.body.contains(&echoed))
                    .or(if self.in_flight.is_empty() {
                        None
                    } else {
                        Some(0)
                    });
                let id = index
                    .and_then(|i| self.in_flight.remove(i))
                    .map(|flight| flight.id);
                StreamEvent::UnknownCommand { id, echoed }
            }
            Reply::Position(report) => StreamEvent::Position {
                x: report.position_mm.x,
                y: report.position_mm.y,
                z: report.position_mm.z,
                r: report.wrist_deg,
            },
            _ => StreamEvent::Other {
                line: trimmed.to_string(),
            },
        }
    }

    /// Takes the line answered by `id`. The firmware answers its queue in order, so a line sent before it and
    /// still waiting will never be answered (the UART dropped it): it is made overdue, and the next
    /// [`Self::check_timeouts`] reports it.
    fn take_in_flight(&mut self, id: u32) -> Option<InFlight> {
        let index = self.in_flight.iter().position(|f| f.id == id)?;
        for earlier in self.in_flight.iter_mut().take(index) {
            earlier.timeout_s = f64::NEG_INFINITY;
        }
        self.in_flight.remove(index)
    }

    fn stray(&mut self, line: &str) -> StreamEvent {
        self.stats.stray += 1;
        StreamEvent::Stray {
            line: line.to_string(),
        }
    }

    fn on_error(
        &mut self,
        id: u32,
        flight: InFlight,
        code: ErrorCode,
        payload: String,
        now_s: f64,
    ) -> StreamEvent {
        match code {
            ErrorCode::Unreachable | ErrorCode::Routine => {
                if code == ErrorCode::Unreachable {
                    self.stats.rejected_e22 += 1;
                } else {
                    self.stats.rejected_e26 += 1;
                }
                StreamEvent::Rejected {
                    id,
                    command: flight.body,
                    code,
                }
            }
            ErrorCode::BufferFull => {
                self.stats.busy_e23 += 1;
                self.paused_until_s = now_s + self.config.busy_backoff_s;
                let superseded = flight.slot != Slot::Ordered
                    && self.queue.iter().any(|q| q.slot == flight.slot);
                if superseded {
                    self.stats.superseded += 1;
                } else {
                    self.queue.push_front(Queued {
                        slot: flight.slot,
                        body: flight.body.clone(),
                        timeout_s: Some(flight.timeout_s),
                        motion_s: flight.motion_s,
                    });
                }
                StreamEvent::Busy {
                    id,
                    command: flight.body,
                }
            }
            other => {
                self.stats.failed += 1;
                StreamEvent::Failed {
                    id,
                    command: flight.body,
                    code: u32::from(other.number()),
                    payload,
                }
            }
        }
    }

    /// Gives up on commands unanswered for longer than the timeout.
    pub fn check_timeouts(&mut self, now_s: f64) -> Vec<StreamEvent> {
        let mut events = Vec::new();
        while let Some(index) = self
            .in_flight
            .iter()
            .position(|f| now_s - f.sent_at_s > f.timeout_s)
        {
            if let Some(flight) = self.in_flight.remove(index) {
                self.stats.timed_out += 1;
                events.push(StreamEvent::TimedOut {
                    id: flight.id,
                    command: flight.body,
                });
            }
        }
        events
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_n_in_flight_and_ids_count_up() {
        let mut stream = CommandStream::new(StreamConfig {
            max_in_flight: 2,
            ..StreamConfig::default()
        });
        stream.submit_gcode(Slot::Ordered, "P2203");
        stream.submit_gcode(Slot::Ordered, "P2204");
        stream.submit_gcode(Slot::Ordered, "P2205");
        let a = stream.next_line(0.0).unwrap();
        let b = stream.next_line(0.0).unwrap();
        assert_eq!(a.line, "#1 P2203");
        assert_eq!(b.line, "#2 P2204");
        assert!(stream.next_line(0.0).is_none());
        assert!(matches!(
            stream.on_line("$1 ok V3.2.1", 0.01),
            StreamEvent::Acked { id: 1, .. }
        ));
        assert_eq!(stream.next_line(0.01).unwrap().line, "#3 P2205");
    }

    #[test]
    fn newest_target_replaces_queued_ones() {
        let mut stream = CommandStream::new(StreamConfig::default());
        for i in 0..50 {
            stream.submit_gcode(Slot::Position, format!("G0 X{} Y0 Z150 F3000", 200 + i));
        }
        stream.submit_gcode(Slot::Ordered, "M2200");
        assert_eq!(stream.queued(), 2);
        assert_eq!(stream.stats().superseded, 49);
        assert_eq!(
            stream.next_line(0.0).unwrap().line,
            "#1 G0 X249 Y0 Z150 F3000"
        );
    }

    #[test]
    fn e22_is_a_rejection_in_either_form_and_e23_backs_off() {
        let mut stream = CommandStream::new(StreamConfig::default());
        stream.submit_gcode(Slot::Position, "G0 X900 Y0 Z0 F3000");
        stream.submit_gcode(Slot::Position, "G0 X901 Y0 Z0 F3000");
        stream.submit_gcode(Slot::Wrist, "G2202 N3 V90");
        stream.next_line(0.0).unwrap();
        stream.next_line(0.0).unwrap();
        assert!(matches!(
            stream.on_line("$1 E22", 0.0),
            StreamEvent::Rejected { id: 1, .. }
        ));
        assert!(matches!(
            stream.on_line("$2 ok e22", 0.0),
            StreamEvent::Rejected { id: 2, .. }
        ));
        assert_eq!(stream.stats().rejected_e22, 2);

        stream.submit_gcode(Slot::Position, "G0 X200 Y0 Z150 F3000");
        let sent = stream.next_line(0.0).unwrap();
        assert!(matches!(
            stream.on_line("$x garbage", 0.0),
            StreamEvent::Other { .. }
        ));
        assert!(matches!(
            stream.on_line(&format!("${} E23", sent.id), 1.0),
            StreamEvent::Busy { .. }
        ));
        assert!(stream.next_line(1.1).is_none(), "backing off");
        // The refused target goes back to the head of the queue, before the wrist command behind it.
        let resent = stream.next_line(1.25).unwrap();
        assert!(
            resent.line.ends_with("G0 X200 Y0 Z150 F3000"),
            "{}",
            resent.line
        );
    }

    #[test]
    fn unknown_command_echo_and_timeouts_free_the_slot() {
        let mut stream = CommandStream::new(StreamConfig::default());
        stream.submit_gcode(Slot::Ordered, "M9999");
        stream.submit_gcode(Slot::Ordered, "P2205");
        stream.next_line(0.0).unwrap();
        stream.next_line(0.0).unwrap();
        assert!(matches!(
            stream.on_line("echo:Unknown command: \"M9999\"", 0.1),
            StreamEvent::UnknownCommand { id: Some(1), .. }
        ));
        let events = stream.check_timeouts(2.5);
        assert!(matches!(
            events.as_slice(),
            [StreamEvent::TimedOut { id: 2, .. }]
        ));
        assert!(stream.is_idle());
        assert!(matches!(
            stream.on_line("$2 ok late", 3.0),
            StreamEvent::Stray { .. }
        ));
    }

    #[test]
    fn an_answer_that_overtakes_an_earlier_line_makes_that_line_a_timeout() {
        let mut stream = CommandStream::new(StreamConfig::default());
        stream.submit_gcode(Slot::Ordered, "P2203");
        stream.submit_gcode(Slot::Ordered, "P2204");
        stream.next_line(0.0).unwrap();
        stream.next_line(0.0).unwrap();
        assert!(matches!(
            stream.on_line("$2 ok V3.2", 0.01),
            StreamEvent::Acked { id: 2, .. }
        ));
        assert!(matches!(
            stream.check_timeouts(0.01).as_slice(),
            [StreamEvent::TimedOut { id: 1, .. }]
        ));
    }

    #[test]
    fn a_move_waits_while_the_motion_in_flight_would_exceed_the_stop_latency_bound() {
        let mut stream = CommandStream::new(StreamConfig::default());
        let step = |x: f64| ArmCommand::MoveTo {
            target_mm: nalgebra::Vector3::new(x, 0.0, 150.0),
            feedrate_mm_per_min: 1000.0,
        };
        stream.submit_move(&step(201.0), 2.0, 0.2).unwrap();
        assert!(stream.next_line(0.0).is_some());
        // 0.2 s in flight and 0.1 s more would exceed 0.25 s: it waits, though a slot is free.
        stream.submit_move(&step(202.0), 2.0, 0.1).unwrap();
        assert!(!stream.can_send(0.0));
        assert!(stream.next_line(0.0).is_none());
        stream.on_line("$1 ok", 0.05);
        assert!(stream.next_line(0.05).is_some());
        // A wrist line moves no tool and goes beside it.
        stream.submit_gcode(Slot::Wrist, "G2202 N3 V80");
        assert!(stream.next_line(0.05).is_some());
        assert!((stream.motion_in_flight_s() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn position_reports_parse() {
        let mut stream = CommandStream::new(StreamConfig::default());
        assert_eq!(
            stream.on_line("@3 X200.00 Y0.00 Z150.00 R90.00", 0.0),
            StreamEvent::Position {
                x: 200.0,
                y: 0.0,
                z: 150.0,
                r: 90.0
            }
        );
    }

    #[test]
    fn ids_wrap_after_9999() {
        let mut stream = CommandStream::new(StreamConfig {
            max_in_flight: 1,
            ..StreamConfig::default()
        });
        let mut last = 0;
        for _ in 0..10_001 {
            stream.submit_gcode(Slot::Ordered, "M2200");
            let out = stream.next_line(0.0).unwrap();
            stream.on_line(&format!("${} ok V0", out.id), 0.0);
            last = out.id;
        }
        assert_eq!(last, 2);
    }
}
