//! The emulator on a pseudo-terminal, in real time: a serial client (the SDK, `esfp run --real /dev/pts/N`,
//! `picocom`) opens the slave path and talks to it as to the arm. This is what `esfp emulate` runs.
//!
//! The emulator keeps its own clock in step with the wall clock between reads, greets the port with the
//! firmware's boot lines, and answers each line as the firmware would; a line that never ends (noise) is dropped
//! once it outgrows any buffer the firmware has.

use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use super::{Emulator, Plant};

/// How long one read waits for input before the emulator advances its clock.
const READ_TIMEOUT: Duration = Duration::from_millis(2);
/// Bytes without a line end after which the pending input is noise (the firmware's serial buffer holds 128).
const MAX_PENDING_BYTES: usize = 4096;

/// Why the pseudo-terminal could not be served.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PtyError {
    /// The operating system would not give a pseudo-terminal.
    #[error("cannot create a pseudo-terminal: {message}")]
    Create {
        /// What the operating system said.
        message: String,
    },
    /// Reading from or writing to the pseudo-terminal failed.
    #[error("{action} {path}: {message}")]
    Io {
        /// `reading from` or `writing to`.
        action: &'static str,
        /// The slave path the client opened.
        path: String,
        /// What the operating system said.
        message: String,
    },
}

/// One line crossing the port, for a caller that shows the traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Traffic<'a> {
    /// A line the client sent, without its line end.
    Received(&'a str),
    /// A line the emulator answered.
    Sent(&'a str),
}

/// An emulator behind a pseudo-terminal.
pub struct PtyServer<P: Plant> {
    emulator: Emulator<P>,
    master: TTYPort,
    // The slave end stays open here too, so that a client closing it does not end the server (reads on the
    // master fail with EIO while no slave is open).
    _slave: TTYPort,
    slave_path: String,
}

impl<P: Plant> PtyServer<P> {
    /// Opens a pseudo-terminal for `emulator`.
    pub fn open(emulator: Emulator<P>) -> Result<Self, PtyError> {
        let create = |message: String| PtyError::Create { message };
        let (mut master, slave) = TTYPort::pair().map_err(|e| create(e.to_string()))?;
        let slave_path = slave
            .name()
            .ok_or_else(|| create("the pseudo-terminal has no slave path".to_owned()))?;
        master
            .set_timeout(READ_TIMEOUT)
            .map_err(|e| create(format!("cannot set the read timeout: {e}")))?;
        Ok(Self {
            emulator,
            master,
            _slave: slave,
            slave_path,
        })
    }

    /// The path a client opens (`/dev/pts/N`).
    pub fn slave_path(&self) -> &str {
        &self.slave_path
    }

    /// The emulator, for its counters once the serving has ended.
    pub fn emulator(&self) -> &Emulator<P> {
        &self.emulator
    }

    /// Greets the port with the boot lines, then answers the client until `stop` is set; `on_traffic` sees every
    /// line in both directions.
    pub fn serve(
        &mut self,
        stop: &AtomicBool,
        on_traffic: &mut dyn FnMut(Traffic<'_>),
    ) -> Result<(), PtyError> {
        for line in Emulator::<P>::boot_lines() {
            self.send(&line, on_traffic)?;
        }
        let mut pending = Vec::<u8>::new();
        let mut buffer = [0u8; 1024];
        let mut last = Instant::now();
        while !stop.load(Ordering::SeqCst) {
            let mut output = Vec::new();
            match self.master.read(&mut buffer) {
                Ok(count) => pending.extend_from_slice(&buffer[..count]),
                Err(error)
                    if matches!(
                        error.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) => {}
                Err(error) => {
                    return Err(PtyError::Io {
                        action: "reading from",
                        path: self.slave_path.clone(),
                        message: error.to_string(),
                    });
                }
            }
            while let Some(end) = pending.iter().position(|&b| b == b'\n' || b == b'\r') {
                let line: Vec<u8> = pending.drain(..=end).collect();
                let text = String::from_utf8_lossy(&line);
                let text = text.trim_end_matches(['\n', '\r']);
                if text.is_empty() {
                    continue;
                }
                on_traffic(Traffic::Received(text));
                output.extend(self.emulator.receive_line(text));
            }
            if pending.len() > MAX_PENDING_BYTES {
                pending.clear();
            }
            let now = Instant::now();
            output.extend(
                self.emulator
                    .advance(now.duration_since(last).as_secs_f64()),
            );
            last = now;
            for line in output {
                self.send(&line, on_traffic)?;
            }
        }
        Ok(())
    }

    fn send(
        &mut self,
        line: &str,
        on_traffic: &mut dyn FnMut(Traffic<'_>),
    ) -> Result<(), PtyError> {
        on_traffic(Traffic::Sent(line));
        self.master
            .write_all(format!("{line}\n").as_bytes())
            .map_err(|error| PtyError::Io {
                action: "writing to",
                path: self.slave_path.clone(),
                message: error.to_string(),
            })
    }
}
