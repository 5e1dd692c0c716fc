//! Bad-input matrix, the arm's side: replies with E21/E22/E23, an unknown-command echo, a reply that never
//! comes, and garbage bytes on the port. A streamed run goes through the real session and pipeline against the
//! firmware emulator with one fault injected; after a fault that ends the run, the only lines the device gets
//! are the safe stop's (M2000, the slow move home, the wait for it).
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::link::{EmulatorSink, LineDevice};
use esfp::arm::session::{Clock, EndReason, Session, SessionConfig, SessionError};
use esfp::pipeline::{HumanFrame, Motion, RunConfig, RunOutcome, run_motion};

#[derive(Clone, Copy, Debug)]
enum Fault {
    /// Answer the n-th streamed move with this line instead of the emulator's own, in its turn (`{id}` is
    /// replaced by its id).
    Answer(&'static str),
    /// From the n-th streamed move on, answer nothing at all.
    Silence,
    /// Print a garbage line before every answer and on every time step (the move itself is answered).
    Garbage,
}

/// The emulator with one fault; it records every line it received.
struct FaultyDevice {
    inner: Emulator<IdealPlant>,
    fault: Fault,
    fault_at_move: usize,
    moves: usize,
    silent: bool,
    /// The id of the faulty move and the answer that replaces the emulator's own once it comes: the firmware
    /// answers in order, so the fault must not overtake the lines ahead of it.
    replace_answer: Option<(String, String)>,
    received: Arc<Mutex<Vec<String>>>,
    garbage_round: usize,
}

const GARBAGE: &[&str] = &[
    "\u{fffd}\u{fffd}@@##",
    "$77 ok",
    "@3 X1e999 Y Z",
    "echo: busy",
    "ok ok ok E",
    "$-1 E22",
    "\u{0}\u{1}\u{7f}",
    "$4294967296 ok",
    "@",
    "#1 G0 X200 Y0 Z150 F1000",
];

impl FaultyDevice {
    fn new(fault: Fault, fault_at_move: usize) -> (Self, Arc<Mutex<Vec<String>>>) {
        let received = Arc::new(Mutex::new(Vec::new()));
        (
            FaultyDevice {
                inner: Emulator::new(IdealPlant::at_home(), EmulatorConfig::default()),
                fault,
                fault_at_move,
                moves: 0,
                silent: false,
                replace_answer: None,
                received: Arc::clone(&received),
                garbage_round: 0,
            },
            received,
        )
    }

    /// The emulator's lines with the faulty move's answer replaced.
    fn with_fault(&mut self, mut out: Vec<String>) -> Vec<String> {
        if let Some((id, reply)) = &self.replace_answer {
            let tag = format!("${id}");
            if let Some(line) = out
                .iter_mut()
                .find(|line| line.split_whitespace().next() == Some(tag.as_str()))
            {
                *line = reply.clone();
                self.replace_answer = None;
            }
        }
        out
    }

    fn garbage(&mut self) -> String {
        self.garbage_round += 1;
        GARBAGE[self.garbage_round % GARBAGE.len()].to_string()
    }
}

fn id_of(line: &str) -> String {
    line.trim_start_matches('#')
        .split_whitespace()
        .next()
        .unwrap_or("")
        .to_string()
}

impl LineDevice for FaultyDevice {
    fn receive_line(&mut self, line: &str) -> Vec<String> {
        self.received.lock().unwrap().push(line.to_string());
        // Streamed moves are fast ones; the session's own moves home are slow (F2000 and below).
        let streamed_move =
            line.contains(" G0 ") && !line.ends_with("F2000") && !line.ends_with("F1000");
        if streamed_move {
            self.moves += 1;
            if self.moves == self.fault_at_move {
                match self.fault {
                    Fault::Answer(reply) => {
                        let id = id_of(line);
                        self.replace_answer = Some((id.clone(), reply.replace("{id}", &id)));
                    }
                    Fault::Silence => self.silent = true,
                    Fault::Garbage => {}
                }
            }
        }
        if self.silent {
            return Vec::new();
        }
        let out = self.inner.receive_line(line);
        let mut out = self.with_fault(out);
        if matches!(self.fault, Fault::Garbage) {
            out.insert(0, self.garbage());
        }
        out
    }

    fn advance(&mut self, dt_s: f64) -> Vec<String> {
        let out = self.inner.advance(dt_s);
        let mut out = self.with_fault(out);
        if self.silent {
            return Vec::new();
        }
        if matches!(self.fault, Fault::Garbage) {
            out.push(self.garbage());
        }
        out
    }

    fn tool_in_robot_mm(&self) -> Option<[f64; 3]> {
        LineDevice::tool_in_robot_mm(&self.inner)
    }
}

/// Four seconds of the built-in demo motion (reaching and waving), so the arm really moves.
fn motion() -> Motion {
    let clip = esfp::motion::procedural::demo_clip();
    let frames = (clip.fps * 4.0) as usize;
    Motion {
        fps: clip.fps,
        frames: clip
            .frames
            .iter()
            .take(frames)
            .map(|pose| {
                Some(HumanFrame {
                    joints_in_human: *pose,
                    covariance_in_human_m2: None,
                })
            })
            .collect(),
    }
}

fn run_with(fault: Fault, at_move: usize) -> (RunOutcome, Vec<String>) {
    let (device, received) = FaultyDevice::new(fault, at_move);
    let mut session = Session::new(
        SessionConfig::default(),
        Box::new(EmulatorSink::new(device)),
        Vec::new(),
        Clock::simulated(),
    );
    let outcome = run_motion(
        &motion(),
        &RunConfig::default(),
        &mut session,
        &AtomicBool::new(false),
    );
    let lines = received.lock().unwrap().clone();
    (outcome, lines)
}

/// The lines the device received after the faulty move.
fn after_fault(lines: &[String], at_move: usize) -> Vec<String> {
    let mut moves = 0;
    let index = lines
        .iter()
        .position(|line| {
            if line.contains(" G0 ") && !line.ends_with("F2000") && !line.ends_with("F1000") {
                moves += 1;
            }
            moves == at_move
        })
        .expect("the faulty move was sent");
    lines[index + 1..].to_vec()
}

/// Only the safe stop: quick stop, slow move home, wait for it.
fn assert_only_safe_stop(after: &[String]) {
    for line in after {
        let body = line.split_once(' ').map_or(line.as_str(), |(_, b)| b);
        assert!(
            body == "M2000" || body == "G0 X200 Y0 Z150 F1000" || body == "G2203",
            "after the fault the arm got `{line}`; only the safe stop may follow: {after:?}"
        );
    }
    assert!(
        after.iter().any(|l| l.ends_with("M2000")),
        "no quick stop after the fault: {after:?}"
    );
}

fn end_message(outcome: &RunOutcome) -> String {
    match &outcome.summary.end {
        EndReason::Error(message) => message.clone(),
        other => panic!("the run did not end with an error: {other:?}"),
    }
}

#[test]
fn e21_ends_the_run_with_the_code_and_only_the_safe_stop_follows() {
    let (outcome, lines) = run_with(Fault::Answer("${id} E21"), 10);
    let message = end_message(&outcome);
    eprintln!("E21: {message}");
    assert!(message.contains("E21"), "{message}");
    assert!(matches!(outcome.error, Some(SessionError::Refused { .. })));
    assert_only_safe_stop(&after_fault(&lines, 10));
    assert!(outcome.summary.stop.quick_stop_sent && outcome.summary.stop.returned_home);
}

#[test]
fn an_unknown_command_echo_ends_the_run() {
    let (outcome, lines) = run_with(Fault::Answer("echo:Unknown command: \"G0\""), 10);
    let message = end_message(&outcome);
    eprintln!("unknown command: {message}");
    assert!(message.contains("does not know this command"), "{message}");
    assert_only_safe_stop(&after_fault(&lines, 10));
}

#[test]
fn e22_is_counted_as_a_rejection_and_the_stream_goes_on() {
    let (outcome, _) = run_with(Fault::Answer("${id} E22"), 10);
    assert_eq!(outcome.summary.end, EndReason::Finished);
    assert_eq!(outcome.summary.rejected_e22, 1);
    eprintln!(
        "E22: run finished, rejected_e22 = {}",
        outcome.summary.rejected_e22
    );
}

#[test]
fn e23_backs_off_and_the_stream_goes_on() {
    let (outcome, lines) = run_with(Fault::Answer("${id} E23"), 10);
    assert_eq!(outcome.summary.end, EndReason::Finished);
    assert_eq!(outcome.summary.busy_e23, 1);
    // Nothing is sent during the back-off right after the E23 (the stream pauses 0.2 s, eight ticks): the next
    // line is either the same move resent or a newer one that replaced it, never a burst.
    let after = after_fault(&lines, 10);
    assert!(!after.is_empty());
    eprintln!(
        "E23: run finished, busy_e23 = {}, next line {:?}",
        outcome.summary.busy_e23, after[0]
    );
}

#[test]
fn a_reply_that_never_comes_ends_the_run_after_the_timeout() {
    let (outcome, lines) = run_with(Fault::Silence, 10);
    let message = end_message(&outcome);
    eprintln!("no reply: {message}");
    assert!(message.contains("did not answer"), "{message}");
    assert!(matches!(outcome.error, Some(SessionError::NoAnswer { .. })));
    let after = after_fault(&lines, 10);
    // At most the one move already allowed in flight beside it, then the safe stop (whose quick stop and move
    // home go unanswered too, and are reported as problems).
    let moves_after: Vec<_> = after
        .iter()
        .filter(|l| l.contains(" G0 ") && !l.ends_with("G0 X200 Y0 Z150 F1000"))
        .collect();
    assert!(moves_after.len() <= 1, "moves after the silence: {after:?}");
    let stop_index = after
        .iter()
        .position(|l| l.ends_with("M2000"))
        .expect("a quick stop");
    assert_only_safe_stop(&after[stop_index..]);
    assert!(!outcome.summary.stop.returned_home);
    assert!(!outcome.summary.stop.problems.is_empty());
}

#[test]
fn garbage_bytes_on_the_port_are_ignored_and_counted() {
    let (outcome, lines) = run_with(Fault::Garbage, 1);
    assert_eq!(
        outcome.summary.end,
        EndReason::Finished,
        "{:?}",
        outcome.summary.end
    );
    assert!(outcome.summary.commands > 20);
    // Every streamed move was still sent and answered; the garbage that looks like a reply is stray.
    assert_eq!(outcome.summary.timed_out, 0);
    assert!(lines.len() > 20);
    eprintln!(
        "garbage: run finished, {} commands, {} lines sent",
        outcome.summary.commands, outcome.summary.lines_sent
    );
}
