//! Replays a G-code command log through the firmware emulator driving the twin, and checks what the arm did.
//!
//! Log format: one G-code line per line (`#n` ids allowed), optionally prefixed by `t=<seconds> ` (when the host
//! sent it) and followed by a `;` comment; blank and comment-only lines are skipped. A log in which any line has a
//! time is replayed on that clock (a line without one goes right after the line before it); a plain G-code file
//! (no times) is replayed one command per nominal move time: each line is sent once the previous one has finished
//! moving and the arm has had the settle time.
//!
//! Checks:
//! - reach: after each accepted move's nominal end plus the settle time, the tool site must be within the
//!   tolerance (2 mm) of the move's target. A move that the next move takes over before that instant (streamed
//!   targets) is *superseded* and not judged; a move cut short by `M2000` is *interrupted* and not judged.
//! - clipping: how many commands the firmware rejected (`E22` unreachable, `E21` bad parameters, `E23` queue full).
//! - joint-limit contacts: how many times the simulated arm ran into a joint limit.
//! - tracking: the largest distance, at any control tick, between the tool site and the point the firmware's
//!   current joint setpoint puts it at (the servos' lag behind the planner; it covers superseded moves too).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::Twin;
use crate::arm::emulator::{Emulator, EmulatorConfig};

/// One command of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogLine {
    /// 1-based line number in the file.
    pub line_number: usize,
    /// When the host sent it, s; `None` in a plain G-code file.
    pub time_s: Option<f64>,
    /// The G-code, without the time prefix and the comment.
    pub gcode: String,
}

/// Why a command log could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The log file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The log file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A `t=` prefix is not a finite non-negative number of seconds.
    #[error(
        "{path}:{line}: `{text}` is not a time; write t=<seconds> (a non-negative number), then the G-code"
    )]
    BadTime {
        /// The log file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The prefix as written, `t=` included.
        text: String,
    },
    /// A line has a time but no G-code after it.
    #[error("{path}:{line}: t={time_s} has no G-code after it")]
    NoCommand {
        /// The log file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The line's time, s.
        time_s: f64,
    },
    /// A line's time is earlier than that of the timed line before it.
    #[error("{path}:{line}: t={time_s} is earlier than the line before it (t={previous_s})")]
    TimeGoesBack {
        /// The log file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The line's time, s.
        time_s: f64,
        /// The time of the timed line before it, s.
        previous_s: f64,
    },
}

/// Reads a command log; `source` names the file in error messages.
pub fn parse_log(text: &str, source: &Path) -> Result<Vec<LogLine>, ReplayError> {
    let mut lines = Vec::new();
    let mut previous_s: Option<f64> = None;
    for (index, raw) in text.lines().enumerate() {
        let line_number = index + 1;
        let content = raw.split(';').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let (time_s, gcode) = match content.strip_prefix("t=") {
            Some(rest) => {
                let (time_text, gcode) = rest.split_once(char::is_whitespace).unwrap_or((rest, ""));
                let time_s = time_text
                    .parse::<f64>()
                    .ok()
                    .filter(|t| t.is_finite() && *t >= 0.0)
                    .ok_or_else(|| ReplayError::BadTime {
                        path: source.to_path_buf(),
                        line: line_number,
                        text: format!("t={time_text}"),
                    })?;
                let gcode = gcode.trim();
                if gcode.is_empty() {
                    return Err(ReplayError::NoCommand {
                        path: source.to_path_buf(),
                        line: line_number,
                        time_s,
                    });
                }
                if let Some(previous_s) = previous_s.filter(|previous| time_s < *previous) {
                    return Err(ReplayError::TimeGoesBack {
                        path: source.to_path_buf(),
                        line: line_number,
                        time_s,
                        previous_s,
                    });
                }
                previous_s = Some(time_s);
                (Some(time_s), gcode)
            }
            None => (None, content),
        };
        lines.push(LogLine {
            line_number,
            time_s,
            gcode: gcode.to_string(),
        });
    }
    Ok(lines)
}

/// Reads the command log at `path` (see [`parse_log`]).
pub fn read_log(path: &Path) -> Result<Vec<LogLine>, ReplayError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReplayError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_log(&text, path)
}

/// How a replay judges the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySettings {
    /// Time after a move's nominal end before its reach is judged, s.
    pub settle_s: f64,
    /// How close the tool must get to each target, mm.
    pub tolerance_mm: f64,
    /// Longest a plain file's line may keep the arm busy before the next line is sent anyway, s.
    pub max_wait_s: f64,
}

impl Default for ReplaySettings {
    fn default() -> Self {
        Self {
            settle_s: 0.3,
            tolerance_mm: 2.0,
            max_wait_s: 120.0,
        }
    }
}

/// What a replay found. The first six fields are the report that `twin replay --json` has always written; the
/// rest explain them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    /// Lines sent to the emulator.
    pub commands: u64,
    /// Commands the firmware accepted.
    pub accepted: u64,
    /// Commands rejected as unreachable (`E22`).
    pub rejected_e22: u64,
    /// Judged moves after which the tool was not within the tolerance of the target.
    pub reach_violations: u64,
    /// Largest distance between the tool and a judged move's target at its check, mm.
    pub max_reach_error_mm: f64,
    /// Simulated time over wall time of the replay (infinite when no wall time passed).
    pub sim_realtime_factor: f64,
    /// Commands rejected for bad parameters (`E21`).
    pub rejected_e21: u64,
    /// Commands rejected because the queue was full (`E23`); always 0, the firmware never sends it.
    pub rejected_e23: u64,
    /// Lines the firmware did not know as a command.
    pub unknown_commands: u64,
    /// Accepted moves that came due for a reach check: judged, superseded or interrupted.
    pub moves: u64,
    /// Moves whose reach was judged.
    pub reach_checked: u64,
    /// Moves the next move took over before their check (not judged).
    pub superseded: u64,
    /// Moves cut short by `M2000` before their check (not judged).
    pub interrupted: u64,
    /// How many times the simulated arm ran into a joint limit.
    pub joint_limit_contacts: u64,
    /// Largest distance, at any control tick, between the tool and where the current joint setpoint puts it, mm.
    pub max_tracking_error_mm: f64,
    /// Whether the log had times and was replayed on that clock (else one command per nominal move time).
    pub timed: bool,
    /// The settle time used, s.
    pub settle_s: f64,
    /// The reach tolerance used, mm.
    pub tolerance_mm: f64,
    /// Simulated time of the replay, s.
    pub sim_time_s: f64,
    /// Wall time the replay took, s.
    pub wall_time_s: f64,
}

impl ReplayReport {
    /// The reasons `--strict` fails: unreached targets, rejected (clipped) targets, lines the firmware refused or did
    /// not know (a stream ESFP writes has none, so either means the log is not what the arm should get), joint-limit
    /// contacts.
    pub fn violations(&self) -> Vec<String> {
        let mut found = Vec::new();
        if self.reach_violations > 0 {
            found.push(format!(
                "{} accepted move(s) did not get within {} mm of the target (worst {:.3} mm)",
                self.reach_violations, self.tolerance_mm, self.max_reach_error_mm
            ));
        }
        if self.rejected_e22 > 0 {
            found.push(format!(
                "{} command(s) rejected as unreachable (E22)",
                self.rejected_e22
            ));
        }
        if self.rejected_e21 > 0 {
            found.push(format!(
                "{} command(s) rejected for bad parameters (E21)",
                self.rejected_e21
            ));
        }
        if self.unknown_commands > 0 {
            found.push(format!(
                "{} line(s) the firmware does not know as a command",
                self.unknown_commands
            ));
        }
        if self.joint_limit_contacts > 0 {
            found.push(format!(
                "the arm ran into a joint limit {} time(s)",
                self.joint_limit_contacts
            ));
        }
        found
    }
}

/// An accepted move waiting for its reach check.
struct PendingCheck {
    /// Index in the order the emulator logged moves.
    order: usize,
    target_mm: nalgebra::Vector3<f64>,
    start_s: f64,
    check_at_s: f64,
}

struct Replayer {
    emulator: Emulator<Twin>,
    settings: ReplaySettings,
    period_s: f64,
    pending: Vec<PendingCheck>,
    /// Start time of every logged move, in log order.
    move_starts_s: Vec<f64>,
    quick_stops_s: Vec<f64>,
    was_at_limit: bool,
    report: ReplayReport,
}

/// Runs `lines` through a fresh emulator driving `twin` and reports the checks.
pub fn replay(lines: &[LogLine], twin: Twin, settings: &ReplaySettings) -> ReplayReport {
    let config = EmulatorConfig {
        effector: twin.effector(),
        ..EmulatorConfig::default()
    };
    let period_s = config.control_period_s.max(1e-4);
    let timed = lines.iter().any(|line| line.time_s.is_some());
    let mut replayer = Replayer {
        emulator: Emulator::new(twin, config),
        settings: settings.clone(),
        period_s,
        pending: Vec::new(),
        move_starts_s: Vec::new(),
        quick_stops_s: Vec::new(),
        was_at_limit: false,
        report: ReplayReport {
            commands: 0,
            accepted: 0,
            rejected_e22: 0,
            reach_violations: 0,
            max_reach_error_mm: 0.0,
            sim_realtime_factor: 0.0,
            rejected_e21: 0,
            rejected_e23: 0,
            unknown_commands: 0,
            moves: 0,
            reach_checked: 0,
            superseded: 0,
            interrupted: 0,
            joint_limit_contacts: 0,
            max_tracking_error_mm: 0.0,
            timed,
            settle_s: settings.settle_s,
            tolerance_mm: settings.tolerance_mm,
            sim_time_s: 0.0,
            wall_time_s: 0.0,
        },
    };
    let started = Instant::now();
    let start_s = replayer.emulator.time_s();
    for line in lines {
        if timed {
            if let Some(time_s) = line.time_s {
                replayer.run_until(start_s + time_s);
            }
            replayer.send(&line.gcode);
        } else {
            replayer.send(&line.gcode);
            replayer.finish_motion();
        }
    }
    replayer.finish_motion();
    replayer.summarise(started, start_s)
}

impl Replayer {
    fn send(&mut self, gcode: &str) {
        self.report.commands += 1;
        if is_quick_stop(gcode) {
            self.quick_stops_s.push(self.emulator.time_s());
        }
        self.emulator.receive_line(gcode);
        self.collect_moves();
    }

    /// Lets the arm finish what it was told, then settle, judging every move on the way.
    fn finish_motion(&mut self) {
        let give_up_s = self.emulator.time_s() + self.settings.max_wait_s;
        while (self.emulator.is_moving() || self.emulator.queue_len() > 0)
            && self.emulator.time_s() < give_up_s
        {
            self.tick(self.period_s);
        }
        let settled_s = self.emulator.time_s() + self.settings.settle_s;
        self.run_until(settled_s);
        // Checks that fall due exactly at the end of the settle time.
        self.judge_due(self.emulator.time_s() + 1e-9);
    }

    fn run_until(&mut self, time_s: f64) {
        while self.emulator.time_s() + 1e-9 < time_s {
            let step = (time_s - self.emulator.time_s()).min(self.period_s);
            self.tick(step);
        }
    }

    fn tick(&mut self, dt_s: f64) {
        self.emulator.advance(dt_s);
        self.collect_moves();
        let at_limit = self.emulator.plant().at_joint_limit();
        if at_limit && !self.was_at_limit {
            self.report.joint_limit_contacts += 1;
        }
        self.was_at_limit = at_limit;
        let setpoint_mm = self
            .emulator
            .kinematics()
            .forward(&self.emulator.commanded_joints());
        let tracking_mm = (self.emulator.plant().tool_mm() - setpoint_mm).norm();
        self.report.max_tracking_error_mm = self.report.max_tracking_error_mm.max(tracking_mm);
        self.judge_due(self.emulator.time_s() + 1e-9);
    }

    fn collect_moves(&mut self) {
        for record in self.emulator.take_move_log() {
            let order = self.move_starts_s.len();
            self.move_starts_s.push(record.start_s);
            self.pending.push(PendingCheck {
                order,
                target_mm: record.target_mm,
                start_s: record.start_s,
                check_at_s: record.nominal_end_s + self.settings.settle_s,
            });
        }
    }

    fn judge_due(&mut self, now_s: f64) {
        let tool_mm = self.emulator.plant().tool_mm();
        let mut index = 0;
        while index < self.pending.len() {
            if self.pending[index].check_at_s > now_s {
                index += 1;
                continue;
            }
            let check = self.pending.swap_remove(index);
            self.report.moves += 1;
            let taken_over = self
                .move_starts_s
                .get(check.order + 1)
                .is_some_and(|next_start_s| *next_start_s < check.check_at_s - 1e-9);
            let stopped = self
                .quick_stops_s
                .iter()
                .any(|stop_s| *stop_s >= check.start_s && *stop_s < check.check_at_s);
            if stopped {
                self.report.interrupted += 1;
            } else if taken_over {
                self.report.superseded += 1;
            } else {
                self.report.reach_checked += 1;
                let error_mm = (tool_mm - check.target_mm).norm();
                self.report.max_reach_error_mm = self.report.max_reach_error_mm.max(error_mm);
                if error_mm.is_nan() || error_mm > self.settings.tolerance_mm {
                    self.report.reach_violations += 1;
                }
            }
        }
    }

    fn summarise(mut self, started: Instant, start_s: f64) -> ReplayReport {
        // Moves still waiting (a plain file that gave up waiting) are judged where the arm is now.
        let now_s = self
            .pending
            .iter()
            .map(|check| check.check_at_s)
            .fold(0.0, f64::max);
        self.judge_due(now_s.max(self.emulator.time_s()) + 1.0);
        let counters = *self.emulator.counters();
        let wall_time_s = started.elapsed().as_secs_f64();
        let sim_time_s = self.emulator.time_s() - start_s;
        ReplayReport {
            accepted: counters.accepted,
            rejected_e22: counters.rejected_e22,
            rejected_e21: counters.rejected_e21,
            rejected_e23: counters.rejected_e23,
            unknown_commands: counters.unknown,
            sim_time_s,
            wall_time_s,
            sim_realtime_factor: if wall_time_s > 0.0 {
                sim_time_s / wall_time_s
            } else {
                f64::INFINITY
            },
            ..self.report
        }
    }
}

/// `M2000`, with or without an `#n` id: the one command that bypasses the queue and stops the arm.
fn is_quick_stop(gcode: &str) -> bool {
    let text = gcode.trim();
    let command = match text.strip_prefix('#') {
        Some(rest) => rest
            .split_once(char::is_whitespace)
            .map(|(_, command)| command)
            .unwrap_or(""),
        None => text,
    };
    command.split_whitespace().next() == Some("M2000")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_lines_carry_times_ids_and_drop_comments() {
        let text =
            "; header\n\nt=0.5 #3 G0 X200 Y0 Z150 F1000 ; home\nG0 X210\n t=1.25   M2120 V0.1\n";
        let lines = parse_log(text, Path::new("log.gcode")).unwrap();
        assert_eq!(
            lines,
            vec![
                LogLine {
                    line_number: 3,
                    time_s: Some(0.5),
                    gcode: "#3 G0 X200 Y0 Z150 F1000".into()
                },
                LogLine {
                    line_number: 4,
                    time_s: None,
                    gcode: "G0 X210".into()
                },
                LogLine {
                    line_number: 5,
                    time_s: Some(1.25),
                    gcode: "M2120 V0.1".into()
                },
            ]
        );
    }

    #[test]
    fn bad_times_are_refused_with_file_and_line() {
        let error = parse_log("G0 X1\nt=soon G0 X2\n", Path::new("a.gcode")).unwrap_err();
        assert!(error.to_string().starts_with("a.gcode:2:"), "{error}");
        assert!(matches!(
            parse_log("t=2 G0\nt=1 G0\n", Path::new("a")),
            Err(ReplayError::TimeGoesBack { line: 2, .. })
        ));
        assert!(matches!(
            parse_log("t=-1 G0\n", Path::new("a")),
            Err(ReplayError::BadTime { line: 1, .. })
        ));
        assert!(matches!(
            parse_log("t=1\n", Path::new("a")),
            Err(ReplayError::NoCommand { line: 1, .. })
        ));
    }

    #[test]
    fn quick_stop_is_recognised_with_and_without_id() {
        assert!(is_quick_stop("M2000"));
        assert!(is_quick_stop("#12 M2000"));
        assert!(!is_quick_stop("M20001"));
        assert!(!is_quick_stop("G0 X1"));
    }
}
