//! Where command lines go: the twin's firmware emulator, a serial port, and the command-log recorder, all behind
//! one trait so the pipeline writes the same bytes to each.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::arm::emulator::{Emulator, Plant};
use crate::arm::safety::CheckedLine;

/// Why a sink stopped working.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SinkError {
    /// The port could not be opened.
    #[error("serial port {port} could not be opened: {reason}")]
    Open {
        /// The port's name.
        port: String,
        /// Why, in words (missing, busy, no permission).
        reason: String,
    },
    /// Writing to or reading from the port failed, or it reached end of file.
    #[error("serial port {port} was disconnected ({reason}); the cable may have been pulled")]
    Disconnected {
        /// The port's name.
        port: String,
        /// The I/O error, in words.
        reason: String,
    },
    /// The command log could not be created or written.
    #[error("command log {path} could not be written: {source}")]
    Log {
        /// The log's path (its final name, not the `.partial` file).
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// A device (or a file) that takes G-code lines.
pub trait Sink {
    /// A short name for messages ("twin", "serial /dev/ttyACM0", "log run.gcode").
    fn describe(&self) -> String;
    /// Writes one line (without newline) at pipeline time `t_s`; `comment` is for logs only. Only the safety gate
    /// makes a [`CheckedLine`], so nothing reaches a device unchecked.
    fn send_line(&mut self, t_s: f64, line: &CheckedLine, comment: &str) -> Result<(), SinkError>;
    /// Lets the device run up to pipeline time `t_s` and returns the lines it wrote since the last call. A
    /// real port waits up to `wait` for the first line.
    fn receive(&mut self, t_s: f64, wait: Duration) -> Result<Vec<String>, SinkError>;
    /// Whether the device answers commands (a recorder does not).
    fn answers(&self) -> bool {
        true
    }
    /// Whether the device lives in the pipeline's own time (it answers at once and moves only when the
    /// pipeline advances it); a real port answers in wall time.
    fn is_simulated(&self) -> bool {
        false
    }
    /// Flushes buffered output (logs).
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
    /// The simulated tool position now, robot frame, mm (only simulated sinks know it).
    fn tool_in_robot_mm(&self) -> Option<[f64; 3]> {
        None
    }
    /// The simulated tool's trajectory so far (empty for real devices).
    fn trajectory(&self) -> &[ToolSample] {
        &[]
    }
    /// The fastest the simulated tool moved so far, mm/s (see [`EmulatorSink::max_tool_speed_mm_s`]).
    fn max_tool_speed_mm_s(&self) -> Option<f64> {
        None
    }
    /// The longest a line waited in the simulated firmware's queue before it ran, s: what an `M2000` sent then
    /// would have waited before stopping the arm.
    fn max_queue_wait_s(&self) -> Option<f64> {
        None
    }
    /// Starts [`Self::max_queue_wait_s`] afresh (after the start-up, whose waits for motion are not streaming).
    fn reset_max_queue_wait(&mut self) {}
    /// Starts [`Self::max_tool_speed_mm_s`] afresh (after the start-up, whose homing is not streaming).
    fn reset_max_tool_speed(&mut self) {}
    /// Whether a simulated device still has lines to read or run, or is moving (always `false` for a real one,
    /// whose state the host only learns from its answers).
    fn is_busy(&self) -> bool {
        false
    }
}

/// A line-protocol device simulated in the same process (the firmware emulator driving a plant).
pub trait LineDevice {
    /// Takes one received line and returns the lines the firmware answers at once.
    fn receive_line(&mut self, line: &str) -> Vec<String>;
    /// Runs the simulated firmware and plant for `dt_s` and returns what it printed meanwhile.
    fn advance(&mut self, dt_s: f64) -> Vec<String>;
    /// The tool position the plant reports now, robot frame, mm.
    fn tool_in_robot_mm(&self) -> Option<[f64; 3]>;
    /// The longest a line waited in the firmware's queue before it ran, s.
    fn max_queue_wait_s(&self) -> Option<f64> {
        None
    }
    /// Starts [`Self::max_queue_wait_s`] afresh.
    fn reset_max_queue_wait(&mut self) {}
    /// Whether lines wait to be read or run, or the arm moves.
    fn is_busy(&self) -> bool {
        false
    }
}

impl<P: Plant> LineDevice for Emulator<P> {
    fn receive_line(&mut self, line: &str) -> Vec<String> {
        Emulator::receive_line(self, line)
    }

    fn advance(&mut self, dt_s: f64) -> Vec<String> {
        Emulator::advance(self, dt_s)
    }

    fn tool_in_robot_mm(&self) -> Option<[f64; 3]> {
        let tool = self.plant().tool_site_mm().unwrap_or_else(|| {
            let (joints, _wrist) = self.plant().measured();
            self.kinematics().forward(&joints)
        });
        tool.iter()
            .all(|c| c.is_finite())
            .then(|| [tool.x, tool.y, tool.z])
    }

    fn max_queue_wait_s(&self) -> Option<f64> {
        Some(Emulator::max_queue_wait_s(self))
    }

    fn reset_max_queue_wait(&mut self) {
        Emulator::reset_max_queue_wait(self);
    }

    fn is_busy(&self) -> bool {
        self.queue_len() > 0 || self.unread_lines() > 0 || self.is_moving()
    }
}

/// One sample of the simulated tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolSample {
    /// Pipeline time, s.
    pub t_s: f64,
    /// Tool position, robot frame, mm.
    pub tool_in_robot_mm: [f64; 3],
}

/// The twin: an in-process emulator. It keeps the trajectory of the tool, sampled whenever it is advanced.
pub struct EmulatorSink<D: LineDevice> {
    device: D,
    time_s: f64,
    pending: Vec<String>,
    trajectory: Vec<ToolSample>,
    received: Vec<String>,
    /// Tool position and time where the current speed window began, and the fastest window so far.
    speed_anchor: Option<(f64, [f64; 3])>,
    max_tool_speed_mm_s: f64,
}

/// Samples and lines an [`EmulatorSink`] keeps; the oldest half goes when it is full (a session may run for hours).
pub const SINK_HISTORY: usize = 16_384;

fn push_bounded<T>(history: &mut Vec<T>, item: T) {
    if history.len() >= SINK_HISTORY {
        history.drain(..SINK_HISTORY / 2);
    }
    history.push(item);
}

/// Longest simulation step when catching up, s (the plant integrates more finely inside).
const MAX_ADVANCE_S: f64 = 0.01;

/// The window over which the tool's speed is measured, s: long enough that the servos' small vibrations do not
/// count as speed, short against a streamed step (a tick of 50 ms at 20 Hz).
pub const SPEED_WINDOW_S: f64 = 0.02;

impl<D: LineDevice> EmulatorSink<D> {
    /// A sink for `device`, at time 0, nothing recorded yet.
    pub fn new(device: D) -> Self {
        EmulatorSink {
            device,
            time_s: 0.0,
            pending: Vec::new(),
            trajectory: Vec::new(),
            received: Vec::new(),
            speed_anchor: None,
            max_tool_speed_mm_s: 0.0,
        }
    }

    /// The fastest the tool moved over any window of [`SPEED_WINDOW_S`] during the whole session, mm/s, from the
    /// plant's tool position (the twin's tool site) after every simulation step.
    pub fn max_tool_speed_mm_s(&self) -> f64 {
        self.max_tool_speed_mm_s
    }

    fn track_speed(&mut self) {
        let Some(tool) = self.device.tool_in_robot_mm() else {
            return;
        };
        match self.speed_anchor {
            Some((t0, from)) if self.time_s - t0 >= SPEED_WINDOW_S - 1e-9 => {
                let distance = ((tool[0] - from[0]).powi(2)
                    + (tool[1] - from[1]).powi(2)
                    + (tool[2] - from[2]).powi(2))
                .sqrt();
                let speed = distance / (self.time_s - t0);
                if speed.is_finite() {
                    self.max_tool_speed_mm_s = self.max_tool_speed_mm_s.max(speed);
                }
                self.speed_anchor = Some((self.time_s, tool));
            }
            Some(_) => {}
            None => self.speed_anchor = Some((self.time_s, tool)),
        }
    }

    /// The emulated device.
    pub fn device(&self) -> &D {
        &self.device
    }

    /// Tool positions over time (the last [`SINK_HISTORY`]).
    pub fn trajectory(&self) -> &[ToolSample] {
        &self.trajectory
    }

    /// The lines the emulator was sent, in order (the last [`SINK_HISTORY`]).
    pub fn received_lines(&self) -> &[String] {
        &self.received
    }

    fn advance_to(&mut self, t_s: f64) {
        while self.time_s + 1e-12 < t_s {
            let dt = (t_s - self.time_s).min(MAX_ADVANCE_S);
            let output = self.device.advance(dt);
            self.pending.extend(output);
            self.time_s += dt;
            self.track_speed();
        }
        // One sample per instant: a sink polled twice at the same time adds nothing new.
        let new_instant = self
            .trajectory
            .last()
            .is_none_or(|last| self.time_s > last.t_s + 1e-12);
        if let (true, Some(tool)) = (new_instant, self.device.tool_in_robot_mm()) {
            push_bounded(
                &mut self.trajectory,
                ToolSample {
                    t_s: self.time_s,
                    tool_in_robot_mm: tool,
                },
            );
        }
    }
}

impl<D: LineDevice> Sink for EmulatorSink<D> {
    fn describe(&self) -> String {
        "twin".to_string()
    }

    fn send_line(&mut self, t_s: f64, line: &CheckedLine, _comment: &str) -> Result<(), SinkError> {
        let line = line.as_str();
        self.advance_to(t_s);
        push_bounded(&mut self.received, line.to_string());
        let replies = self.device.receive_line(line);
        self.pending.extend(replies);
        Ok(())
    }

    fn receive(&mut self, t_s: f64, _wait: Duration) -> Result<Vec<String>, SinkError> {
        self.advance_to(t_s);
        Ok(std::mem::take(&mut self.pending))
    }

    fn tool_in_robot_mm(&self) -> Option<[f64; 3]> {
        self.device.tool_in_robot_mm()
    }

    fn is_simulated(&self) -> bool {
        true
    }

    fn trajectory(&self) -> &[ToolSample] {
        &self.trajectory
    }

    fn max_tool_speed_mm_s(&self) -> Option<f64> {
        Some(self.max_tool_speed_mm_s)
    }

    fn max_queue_wait_s(&self) -> Option<f64> {
        self.device.max_queue_wait_s()
    }

    fn reset_max_queue_wait(&mut self) {
        self.device.reset_max_queue_wait();
    }

    fn reset_max_tool_speed(&mut self) {
        self.max_tool_speed_mm_s = 0.0;
        self.speed_anchor = None;
    }

    fn is_busy(&self) -> bool {
        self.device.is_busy()
    }
}

/// The firmware's line speed.
pub const BAUD_RATE: u32 = 115_200;

/// A serial port: the real arm, or `esfp emulate` on a pseudo-terminal.
pub struct SerialSink {
    port_name: String,
    port: Box<dyn serialport::SerialPort>,
    partial: Vec<u8>,
}

/// How long a read waits when no line is expected yet; short, so the pipeline keeps its tick.
const READ_POLL: Duration = Duration::from_millis(2);

impl SerialSink {
    /// Opens `port_name` at 115200 8N1. A missing or busy port fails here with its name in the message.
    pub fn open(port_name: &str) -> Result<Self, SinkError> {
        let port = serialport::new(port_name, BAUD_RATE)
            .timeout(READ_POLL)
            .open()
            .map_err(|error| SinkError::Open {
                port: port_name.to_string(),
                reason: describe_open_error(port_name, &error),
            })?;
        Ok(SerialSink {
            port_name: port_name.to_string(),
            port,
            partial: Vec::new(),
        })
    }

    /// Wraps an already-open port (a pseudo-terminal pair in tests).
    pub fn from_port(port_name: &str, mut port: Box<dyn serialport::SerialPort>) -> Self {
        // A port that cannot change its timeout still works, it only reads in longer slices.
        let _ = port.set_timeout(READ_POLL);
        SerialSink {
            port_name: port_name.to_string(),
            port,
            partial: Vec::new(),
        }
    }

    /// The port's name, as given when it was opened.
    pub fn port_name(&self) -> &str {
        &self.port_name
    }

    fn disconnected(&self, reason: impl std::fmt::Display) -> SinkError {
        SinkError::Disconnected {
            port: self.port_name.clone(),
            reason: reason.to_string(),
        }
    }

    fn take_lines(&mut self, lines: &mut Vec<String>) {
        while let Some(end) = self.partial.iter().position(|b| *b == b'\n') {
            let raw: Vec<u8> = self.partial.drain(..=end).collect();
            let text = String::from_utf8_lossy(&raw);
            let line = text.trim_end_matches(['\n', '\r']).to_string();
            if !line.is_empty() {
                lines.push(line);
            }
        }
    }
}

fn describe_open_error(port_name: &str, error: &serialport::Error) -> String {
    let text = error.to_string();
    let lower = text.to_lowercase();
    // serialport reports a port held by another program as "no device" with a lock message, so look at the text
    // before the kind.
    if lower.contains("exclusive lock") || lower.contains("busy") {
        return format!("the port is busy (another program has it open): {text}");
    }
    match error.kind() {
        serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => {
            format!("{port_name} does not exist (is the arm plugged in?)")
        }
        serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => format!(
            "permission denied (add yourself to the group that owns {port_name}, e.g. dialout)"
        ),
        serialport::ErrorKind::Io(std::io::ErrorKind::ResourceBusy) => {
            format!("the port is busy (another program has it open): {text}")
        }
        serialport::ErrorKind::NoDevice => {
            format!("no such device (is the arm plugged in?): {text}")
        }
        _ => text,
    }
}

impl Sink for SerialSink {
    fn describe(&self) -> String {
        format!("serial {}", self.port_name)
    }

    fn send_line(
        &mut self,
        _t_s: f64,
        line: &CheckedLine,
        _comment: &str,
    ) -> Result<(), SinkError> {
        let line = line.as_str();
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        self.port
            .write_all(&bytes)
            .map_err(|error| self.disconnected(error))?;
        self.port.flush().map_err(|error| self.disconnected(error))
    }

    fn receive(&mut self, _t_s: f64, wait: Duration) -> Result<Vec<String>, SinkError> {
        let mut lines = Vec::new();
        let deadline = std::time::Instant::now() + wait;
        let mut buffer = [0_u8; 512];
        loop {
            match self.port.read(&mut buffer) {
                Ok(0) => return Err(self.disconnected("end of file")),
                Ok(count) => {
                    self.partial
                        .extend_from_slice(buffer.get(..count).unwrap_or(&[]));
                    self.take_lines(&mut lines);
                    continue;
                }
                Err(error) if error.kind() == std::io::ErrorKind::TimedOut => {}
                Err(error) if error.kind() == std::io::ErrorKind::Interrupted => {}
                Err(error) => return Err(self.disconnected(error)),
            }
            if !lines.is_empty() || std::time::Instant::now() >= deadline {
                return Ok(lines);
            }
        }
    }
}

/// The command log: every line sent, with the pipeline time, in the format `esfp twin replay` reads:
/// `t=<seconds> <line> ; <comment>`.
pub struct RecorderSink {
    path: PathBuf,
    /// The log is written to `<path>.partial` and renamed by `finish`, so a run killed half-way never leaves a
    /// log that looks complete; one dropped without `finish` (it never started) leaves nothing
    /// (`crate::files::PartialFile`: a link followed, a device or pipe written in place, a folder refused).
    partial: crate::files::PartialFile,
    writer: BufWriter<File>,
}

impl RecorderSink {
    /// Starts a log for `path`, written to `<path>.partial` until [`Sink::finish`] renames it.
    pub fn create(path: &Path) -> Result<Self, SinkError> {
        let (partial, file) =
            crate::files::PartialFile::create(path).map_err(|source| SinkError::Log {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(RecorderSink {
            path: path.to_path_buf(),
            partial,
            writer: BufWriter::new(file),
        })
    }

    /// Where the log goes once finished.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn log_error(&self, source: std::io::Error) -> SinkError {
        SinkError::Log {
            path: self.path.clone(),
            source,
        }
    }
}

/// Formats one log line. Comments never contain a newline, so one command stays one line.
pub fn log_line(t_s: f64, line: &str, comment: &str) -> String {
    let comment = comment.replace(['\n', '\r'], " ");
    if comment.is_empty() {
        format!("t={t_s:.4} {line}")
    } else {
        format!("t={t_s:.4} {line} ; {comment}")
    }
}

impl Sink for RecorderSink {
    fn describe(&self) -> String {
        format!("log {}", self.path.display())
    }

    fn send_line(&mut self, t_s: f64, line: &CheckedLine, comment: &str) -> Result<(), SinkError> {
        let text = log_line(t_s, line.as_str(), comment);
        writeln!(self.writer, "{text}").map_err(|error| self.log_error(error))
    }

    fn receive(&mut self, _t_s: f64, _wait: Duration) -> Result<Vec<String>, SinkError> {
        Ok(Vec::new())
    }

    fn answers(&self) -> bool {
        false
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        self.writer.flush().map_err(|error| self.log_error(error))?;
        self.partial.finish().map_err(|error| self.log_error(error))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_lines_have_time_line_and_comment() {
        assert_eq!(
            log_line(0.0333333, "#3 G0 X200.00 Y0.00 Z150.00 F600", "tick 1"),
            "t=0.0333 #3 G0 X200.00 Y0.00 Z150.00 F600 ; tick 1"
        );
        assert_eq!(log_line(1.0, "#1 M17", ""), "t=1.0000 #1 M17");
        assert_eq!(log_line(1.0, "#1 M17", "a\nb"), "t=1.0000 #1 M17 ; a b");
    }

    #[test]
    fn a_missing_port_names_itself() {
        let error = SerialSink::open("/dev/esfp-no-such-port").err().unwrap();
        let message = error.to_string();
        assert!(message.contains("/dev/esfp-no-such-port"), "{message}");
    }

    #[test]
    fn a_port_another_program_holds_is_reported_busy() {
        use serialport::SerialPort;
        let (_master, slave) = serialport::TTYPort::pair().unwrap();
        let name = slave.name().unwrap();
        let _first = SerialSink::open(&name).unwrap();
        let error = SerialSink::open(&name).err().unwrap();
        let message = error.to_string();
        assert!(
            message.contains(&name) && message.contains("busy"),
            "{message}"
        );
    }

    #[test]
    fn a_closed_pseudo_terminal_reads_as_disconnected() {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let mut sink = SerialSink::from_port("pty", Box::new(slave));
        drop(master);
        let line = crate::arm::safety::SafetyGate::default()
            .check(0.0, "#1 M2200")
            .unwrap();
        let outcome = sink
            .send_line(0.0, &line, "")
            .and_then(|()| sink.receive(0.0, Duration::from_millis(20)));
        assert!(
            matches!(outcome, Err(SinkError::Disconnected { .. })),
            "{outcome:?}"
        );
    }
}
