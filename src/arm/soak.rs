//! The soak run (`esfp soak`): a long live session through a pseudo-terminal, checked for lost or duplicated
//! commands, memory growth and drift of the twin. [`soak`] runs it and returns the report; the CLI prints it.
//!
//! The host side is the real thing: a [`Session`] with the serial driver ([`SerialSink`]) on the slave end of a
//! pty pair, the MuJoCo twin mirroring every line, the retargeter at 40 Hz on a benchmark clip played in a loop
//! (the built-in demo motion when ../shared/data is missing). The far side is the firmware emulator on the
//! master end, in a thread. Simulated time runs as fast as the CPU allows: the emulator's clock is driven in
//! lock-step with the session's (each line is processed at the simulated time it was sent, and the host reads
//! the answers only once the emulator has caught up), but every command and every answer crosses the pty as
//! bytes.
//!
//! Checks (each one a line of the report, and all of them the exit status):
//! - every line the host sent reached the emulator exactly once, in order (its `#id`s count up without gaps or
//!   repeats, wrapping at 9999), and every id got exactly one answer, in order; nothing timed out or went stray;
//! - resident memory (`/proc/self/statm`) grows by less than 5 % after the warm-up (the first tenth, at least
//!   one simulated minute);
//! - the twin does not drift from the emulator's commanded state: the tool-to-commanded distance of the last
//!   minute is no larger than that of the first streaming minute (plus 1 mm), and after the stop both rest at
//!   home within 1 mm.

use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use crate::arm::kinematics::{EndEffector, Kinematics};
use crate::arm::link::{SerialSink, Sink, SinkError};
use crate::arm::safety::CheckedLine;
use crate::arm::session::{Clock, Session, SessionConfig, SessionError};
use crate::arm::stream::{MAX_ID, StreamEvent};
use crate::pipeline::twin_sink;
use crate::retarget::{ArmObservation, ConfigError, RetargetConfig, Retargeter};
use crate::skeleton::Pose;
use nalgebra::Vector3;
use serde::Serialize;
use serialport::{SerialPort, TTYPort};

/// What to soak: how long, how fast, on which motion.
#[derive(Debug, Clone)]
pub struct SoakSettings {
    /// Simulated minutes of streaming.
    pub minutes: f64,
    /// Commands per second.
    pub rate: f64,
    /// A BVH clip to loop (default: the Bandai Namco wave-right-hand clip of ../shared/data, else the demo motion).
    pub clip: Option<PathBuf>,
    /// Give up when the run takes longer than this in wall time, s (it stops by itself either way).
    pub wall_limit_s: f64,
}

/// Why a soak run could not run to its end (a run that ends with failed checks is a report, not an error).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SoakError {
    /// A setting is out of its range.
    #[error("{name} must be a positive number, got {value}")]
    Setting {
        /// The setting's name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The command rate does not make a valid retargeter.
    #[error("--rate: {0}")]
    Retarget(#[from] ConfigError),
    /// The clip to loop could not be used.
    #[error("the clip {path}: {why}")]
    Clip {
        /// The clip's file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// No pseudo-terminal pair could be made.
    #[error("cannot create a pseudo-terminal: {0}")]
    Pty(#[from] serialport::Error),
    /// The twin could not be built.
    #[error("the MuJoCo twin could not be built: {0}")]
    Twin(#[from] crate::twin::TwinError),
    /// The session failed outright.
    #[error("the session failed: {0}")]
    Session(#[from] SessionError),
}

const DEFAULT_CLIP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/mocap/bandai_namco/ds2_normal_subset/dataset-2_wave-right-hand_normal_001.bvh"
);

/// Longest wall wait for the emulator to catch up before the pty counts as dead.
const LOCKSTEP_TIMEOUT: Duration = Duration::from_secs(10);
/// Memory samples, simulated seconds apart.
const MEMORY_SAMPLE_S: f64 = 10.0;

/// What a soak run measured; `passed` is the verdict of every check, `problems` names the failed ones.
#[allow(missing_docs)]
#[derive(Debug, Default, Clone, Serialize)]
pub struct SoakReport {
    pub minutes: f64,
    pub rate_hz: f64,
    pub motion: String,
    pub wall_s: f64,
    pub ticks: u64,
    pub commands_submitted: u64,
    pub lines_sent: u64,
    pub superseded: u64,
    pub lines_received_by_emulator: u64,
    pub id_gaps_or_repeats_at_emulator: u64,
    pub answers: u64,
    pub answers_out_of_order_or_repeated: u64,
    pub acked: u64,
    pub rejected_e22: u64,
    pub busy_e23: u64,
    pub failed: u64,
    pub timed_out: u64,
    pub stray: u64,
    pub unknown_command: u64,
    pub twin_answers_missing: i64,
    pub safety_refused: u64,
    pub rss_kib_after_warmup: u64,
    pub rss_kib_max_after_warmup: u64,
    pub rss_kib_end: u64,
    pub rss_growth_percent: f64,
    pub memory_samples: usize,
    pub drift_first_minute_mean_mm: f64,
    pub drift_last_minute_mean_mm: f64,
    pub drift_max_mm: f64,
    pub rest_twin_to_home_mm: f64,
    pub rest_emulator_to_home_mm: f64,
    pub problems: Vec<String>,
    pub passed: bool,
}

// ---------------------------------------------------------------------------------------------------------------
// The far side: the emulator on the pty master, in lock-step with the host's simulated clock.

#[derive(Debug, Default)]
struct Shared {
    /// The host's simulated time, s.
    target_s: f64,
    /// Lines the host has written.
    lines_sent: u64,
    /// Lines the emulator has processed, the time it has reached, and the lines it has written.
    lines_processed: u64,
    emulator_s: f64,
    lines_written: u64,
    /// The emulator's commanded tool point and its plant's tool point, mm.
    commanded_mm: [f64; 3],
    plant_mm: [f64; 3],
    /// Ids of the received lines must count up by one.
    last_id: Option<u32>,
    id_problems: u64,
    failure: Option<String>,
    stop: bool,
}

struct Lockstep {
    state: Mutex<Shared>,
    /// Wakes the emulator (new time or a new line) and the host (the emulator caught up).
    to_far: Condvar,
    to_host: Condvar,
}

impl Lockstep {
    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

fn next_id(id: u32) -> u32 {
    if id >= MAX_ID { 1 } else { id + 1 }
}

fn line_id(line: &str) -> Option<u32> {
    let rest = line.trim().strip_prefix('#')?;
    rest.split_whitespace().next()?.parse().ok()
}

fn serve(mut master: TTYPort, shared: Arc<Lockstep>) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut emulator = Emulator::new(IdealPlant::at_home(), EmulatorConfig::default());
        let mut partial: Vec<u8> = Vec::new();
        let mut buffer = [0_u8; 1024];
        let mut time_s = 0.0;
        let _ = master.set_timeout(Duration::from_millis(1));
        let fail = |shared: &Lockstep, message: String| {
            let mut state = shared.lock();
            state.failure = Some(message);
            shared.to_host.notify_all();
        };
        loop {
            // Wait for something to do.
            let (target_s, pending_lines) = {
                let mut state = shared.lock();
                while !state.stop
                    && state.lines_sent == state.lines_processed
                    && state.target_s <= time_s + 1e-12
                {
                    state = shared
                        .to_far
                        .wait(state)
                        .unwrap_or_else(|poisoned| poisoned.into_inner());
                }
                if state.stop {
                    return;
                }
                (state.target_s, state.lines_sent - state.lines_processed)
            };
            let mut output: Vec<String> = Vec::new();
            while time_s + 1e-12 < target_s {
                let dt = (target_s - time_s).min(0.01);
                output.extend(emulator.advance(dt));
                time_s += dt;
            }
            let mut processed = 0;
            let mut ids_bad = 0;
            let mut last_id = shared.lock().last_id;
            if pending_lines > 0 {
                // The host waits for each line to be processed before sending the next, so exactly one is due.
                let deadline = Instant::now() + LOCKSTEP_TIMEOUT;
                while !partial.contains(&b'\n') {
                    match master.read(&mut buffer) {
                        Ok(0) => return fail(&shared, "the pty closed".into()),
                        Ok(n) => partial.extend_from_slice(&buffer[..n]),
                        Err(e)
                            if matches!(
                                e.kind(),
                                ErrorKind::TimedOut
                                    | ErrorKind::WouldBlock
                                    | ErrorKind::Interrupted
                            ) => {}
                        Err(e) => return fail(&shared, format!("pty read: {e}")),
                    }
                    if Instant::now() > deadline {
                        return fail(&shared, "a line the host sent never arrived".into());
                    }
                }
                while let Some(end) = partial.iter().position(|b| *b == b'\n') {
                    let raw: Vec<u8> = partial.drain(..=end).collect();
                    let text = String::from_utf8_lossy(&raw);
                    let line = text.trim_end_matches(['\n', '\r']);
                    match (line_id(line), last_id) {
                        (Some(id), Some(last)) if id != next_id(last) => ids_bad += 1,
                        (None, _) => ids_bad += 1,
                        _ => {}
                    }
                    last_id = line_id(line).or(last_id);
                    output.extend(emulator.receive_line(line));
                    processed += 1;
                }
            }
            let mut bytes = Vec::new();
            for line in &output {
                bytes.extend_from_slice(line.as_bytes());
                bytes.push(b'\n');
            }
            if !bytes.is_empty()
                && let Err(e) = master.write_all(&bytes).and_then(|()| master.flush())
            {
                return fail(&shared, format!("pty write: {e}"));
            }
            let commanded = emulator.planned_position_mm();
            let (joints, _wrist) = crate::arm::Plant::measured(emulator.plant());
            let plant = emulator.kinematics().forward(&joints);
            let mut state = shared.lock();
            state.lines_processed += processed;
            state.lines_written += output.len() as u64;
            state.emulator_s = time_s;
            state.commanded_mm = [commanded.x, commanded.y, commanded.z];
            state.plant_mm = [plant.x, plant.y, plant.z];
            state.last_id = last_id;
            state.id_problems += ids_bad;
            shared.to_host.notify_all();
        }
    })
}

/// The host's end of the pty: the serial driver, held in lock-step with the far emulator.
struct LockstepSink {
    serial: SerialSink,
    shared: Arc<Lockstep>,
    lines_received: u64,
    /// Answers read while waiting to send, handed out by the next `receive`.
    pending: Vec<String>,
}

impl LockstepSink {
    fn wait_caught_up(&mut self, t_s: f64) -> Result<Vec<String>, SinkError> {
        let mut lines = Vec::new();
        let deadline = Instant::now() + LOCKSTEP_TIMEOUT;
        loop {
            let (caught_up, written) = {
                let mut state = self.shared.lock();
                if let Some(failure) = &state.failure {
                    return Err(SinkError::Disconnected {
                        port: self.serial.port_name().to_string(),
                        reason: failure.clone(),
                    });
                }
                if state.target_s < t_s {
                    state.target_s = t_s;
                    self.shared.to_far.notify_all();
                }
                let caught_up = state.lines_processed == state.lines_sent
                    && state.emulator_s + 1e-9 >= state.target_s;
                if !caught_up && state.lines_written == self.lines_received {
                    let (guard, _) = self
                        .shared
                        .to_host
                        .wait_timeout(state, Duration::from_millis(20))
                        .unwrap_or_else(|poisoned| poisoned.into_inner());
                    state = guard;
                }
                (
                    state.lines_processed == state.lines_sent
                        && state.emulator_s + 1e-9 >= state.target_s,
                    state.lines_written,
                )
            };
            if written > self.lines_received {
                let got = self.serial.receive(t_s, Duration::from_millis(50))?;
                self.lines_received += got.len() as u64;
                lines.extend(got);
                continue;
            }
            if caught_up {
                return Ok(lines);
            }
            if Instant::now() > deadline {
                return Err(SinkError::Disconnected {
                    port: self.serial.port_name().to_string(),
                    reason: "the emulator stopped answering".into(),
                });
            }
        }
    }
}

impl Sink for LockstepSink {
    fn describe(&self) -> String {
        self.serial.describe()
    }

    /// The far emulator runs on the host's simulated clock: it moves only when the session lets time pass.
    fn is_simulated(&self) -> bool {
        true
    }

    fn send_line(&mut self, t_s: f64, line: &CheckedLine, comment: &str) -> Result<(), SinkError> {
        // Every earlier line must be processed at its own time before this one is written at `t_s`.
        let pending = self.wait_caught_up(t_s)?;
        self.pending.extend(pending);
        {
            let mut state = self.shared.lock();
            state.target_s = state.target_s.max(t_s);
            state.lines_sent += 1;
        }
        self.serial.send_line(t_s, line, comment)?;
        self.shared.to_far.notify_all();
        Ok(())
    }

    fn receive(&mut self, t_s: f64, _wait: Duration) -> Result<Vec<String>, SinkError> {
        let mut lines = std::mem::take(&mut self.pending);
        lines.extend(self.wait_caught_up(t_s)?);
        Ok(lines)
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The motion and the run

struct LoopedMotion {
    name: String,
    fps: f64,
    frames: Vec<Pose>,
}

impl LoopedMotion {
    fn load(clip: Option<&Path>) -> Result<Self, SoakError> {
        let path = clip.map_or_else(|| PathBuf::from(DEFAULT_CLIP), Path::to_path_buf);
        let unusable = |why: String| SoakError::Clip {
            path: path.clone(),
            why,
        };
        if path.exists() {
            let clip = crate::motion::load_bvh(&path).map_err(|e| unusable(e.to_string()))?;
            if clip.frames.is_empty() || clip.fps.is_nan() || clip.fps <= 0.0 {
                return Err(unusable("it has no frames".into()));
            }
            return Ok(LoopedMotion {
                name: clip.name,
                fps: clip.fps,
                frames: clip.frames,
            });
        }
        if clip.is_some() {
            return Err(unusable("it does not exist".into()));
        }
        // The report names the motion it looped, so the fallback is visible there.
        let demo = crate::motion::procedural::demo_clip();
        Ok(LoopedMotion {
            name: demo.name,
            fps: demo.fps,
            frames: demo.frames,
        })
    }

    fn at(&self, t_s: f64) -> &Pose {
        let index = (t_s * self.fps + 1e-9).floor() as usize % self.frames.len();
        &self.frames[index]
    }
}

/// Resident set size, KiB (`/proc/self/statm`, second field, in pages).
fn resident_kib() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let page_size = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * u64::try_from(page_size).unwrap_or(4096) / 1024)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (Vector3::from(a) - Vector3::from(b)).norm()
}

/// Checks the answers of the primary stream: one per id, in order.
#[derive(Default)]
struct AnswerCheck {
    expected: Option<u32>,
    answers: u64,
    bad: u64,
}

impl AnswerCheck {
    fn on(&mut self, event: &StreamEvent) {
        let id = match event {
            StreamEvent::Acked { id, .. }
            | StreamEvent::Rejected { id, .. }
            | StreamEvent::Busy { id, .. }
            | StreamEvent::Failed { id, .. }
            | StreamEvent::TimedOut { id, .. } => *id,
            StreamEvent::UnknownCommand { id: Some(id), .. } => *id,
            StreamEvent::Stray { .. } | StreamEvent::UnknownCommand { id: None, .. } => {
                self.bad += 1;
                return;
            }
            _ => return,
        };
        self.answers += 1;
        if let Some(expected) = self.expected
            && id != expected
        {
            self.bad += 1;
        }
        self.expected = Some(next_id(id));
    }
}

/// Runs a soak: the session, the pty pair, the emulator thread and the twin, for `settings.minutes` of simulated
/// streaming.
///
/// # Errors
/// A setting out of range, an unusable clip, no pseudo-terminal, no twin, or a session that failed outright.
pub fn soak(settings: &SoakSettings) -> Result<SoakReport, SoakError> {
    for (name, value) in [("--minutes", settings.minutes), ("--rate", settings.rate)] {
        if !(value > 0.0 && value.is_finite()) {
            return Err(SoakError::Setting { name, value });
        }
    }
    let motion = LoopedMotion::load(settings.clip.as_deref())?;
    let retarget = RetargetConfig {
        command_rate_hz: settings.rate,
        ..RetargetConfig::default()
    };
    retarget.validate()?;
    let tick_s = retarget.tick_s();
    let mut session_config = SessionConfig::default();
    session_config
        .safety
        .cover_stream(retarget.max_speed_mm_s, tick_s);
    let mut retargeter = Retargeter::new(retarget, Kinematics::new(EndEffector::Normal))?;

    let (master, slave) = TTYPort::pair()?;
    let slave_name = slave.name().unwrap_or_else(|| "pty".to_string());
    let shared = Arc::new(Lockstep {
        state: Mutex::new(Shared::default()),
        to_far: Condvar::new(),
        to_host: Condvar::new(),
    });
    let far = serve(master, Arc::clone(&shared));
    let primary = LockstepSink {
        serial: SerialSink::from_port(&slave_name, Box::new(slave)),
        shared: Arc::clone(&shared),
        lines_received: 0,
        pending: Vec::new(),
    };
    let twin = twin_sink()?;
    let mut session = Session::new(
        session_config,
        Box::new(primary),
        vec![twin],
        Clock::simulated(),
    );
    let outcome = run_soak(settings, &motion, &mut session, &mut retargeter, &shared);
    {
        let mut state = shared.lock();
        state.stop = true;
        shared.to_far.notify_all();
    }
    drop(session);
    let _ = far.join();
    outcome
}

fn run_soak(
    args: &SoakSettings,
    motion: &LoopedMotion,
    session: &mut Session,
    retargeter: &mut Retargeter<Kinematics>,
    shared: &Lockstep,
) -> Result<SoakReport, SoakError> {
    let started = Instant::now();
    let mut report = SoakReport {
        minutes: args.minutes,
        rate_hz: args.rate,
        motion: motion.name.clone(),
        ..SoakReport::default()
    };
    let mut answers = AnswerCheck::default();
    let mut seen_events = 0;
    let drain_events = |session: &mut Session, answers: &mut AnswerCheck, seen: &mut usize| {
        let events = session.take_events();
        *seen += events.len();
        for (_, event) in &events {
            answers.on(event);
        }
    };
    session.start()?;
    drain_events(session, &mut answers, &mut seen_events);

    let tick_s = 1.0 / args.rate;
    let ticks = (args.minutes * 60.0 / tick_s).round() as u64;
    let warmup_s = (args.minutes * 60.0 * 0.1).max(60.0_f64.min(args.minutes * 60.0 * 0.5));
    let started_s = session.clock().now_s();
    let mut rss_after_warmup: Option<u64> = None;
    let mut rss_max_after = 0_u64;
    let mut next_memory_s = MEMORY_SAMPLE_S;
    let mut drift_sum = [0.0_f64; 2];
    let mut drift_count = [0_u64; 2];
    // The first and the last minute (a fifth of the run each when it is shorter than five minutes).
    let minute_ticks = ((60.0_f64).min(args.minutes * 60.0 / 5.0) / tick_s)
        .round()
        .max(1.0) as u64;
    let mut wall_exceeded = false;
    for k in 0..ticks {
        if started.elapsed().as_secs_f64() > args.wall_limit_s {
            wall_exceeded = true;
            break;
        }
        let t = started_s + k as f64 * tick_s;
        session.clock_mut().wait_until(t);
        session.pump(Duration::ZERO)?;
        let pose = motion.at(k as f64 * tick_s);
        let tick = retargeter.tick(Some(ArmObservation {
            joints_in_human: pose,
            covariance_in_human_m2: None,
        }));
        if let Some(target) = tick.command {
            for command in target.commands() {
                report.commands_submitted += 1;
                session.submit(&command)?;
            }
        }
        session.pump(Duration::ZERO)?;
        drain_events(session, &mut answers, &mut seen_events);
        // Drift: the twin's tool against the emulator's commanded point, both at this simulated time.
        let commanded = shared.lock().commanded_mm;
        if let Some(tool) = session.twin_tool_in_robot_mm() {
            let error = distance(tool, commanded);
            report.drift_max_mm = report.drift_max_mm.max(error);
            let window = if k < minute_ticks {
                Some(0)
            } else if k + minute_ticks >= ticks {
                Some(1)
            } else {
                None
            };
            if let Some(w) = window {
                drift_sum[w] += error;
                drift_count[w] += 1;
            }
        }
        let elapsed_s = k as f64 * tick_s;
        if elapsed_s >= next_memory_s {
            next_memory_s += MEMORY_SAMPLE_S;
            if let Some(rss) = resident_kib() {
                report.memory_samples += 1;
                if elapsed_s >= warmup_s {
                    match rss_after_warmup {
                        None => rss_after_warmup = Some(rss),
                        Some(_) => rss_max_after = rss_max_after.max(rss),
                    }
                }
            }
        }
        report.ticks += 1;
    }
    session.drain()?;
    drain_events(session, &mut answers, &mut seen_events);
    let stop = session.stop();
    drain_events(session, &mut answers, &mut seen_events);
    // Let both plants settle at home.
    let now = session.clock().now_s();
    session.clock_mut().wait_until(now + 1.0);
    session.pump(Duration::ZERO)?;
    let home = [
        Kinematics::HOME_MM.x,
        Kinematics::HOME_MM.y,
        Kinematics::HOME_MM.z,
    ];
    report.rest_twin_to_home_mm = session
        .twin_tool_in_robot_mm()
        .map_or(f64::INFINITY, |tool| distance(tool, home));
    let far = shared.lock();
    report.rest_emulator_to_home_mm = distance(far.plant_mm, home);
    report.lines_received_by_emulator = far.lines_processed;
    report.id_gaps_or_repeats_at_emulator = far.id_problems;
    drop(far);

    let stats = session.stats();
    report.lines_sent = stats.sent;
    report.superseded = stats.superseded;
    report.acked = stats.acked;
    report.rejected_e22 = stats.rejected_e22;
    report.busy_e23 = stats.busy_e23;
    report.failed = stats.failed;
    report.timed_out = stats.timed_out;
    report.stray = stats.stray;
    report.unknown_command = stats.unknown_command;
    report.answers = answers.answers;
    report.answers_out_of_order_or_repeated = answers.bad;
    report.safety_refused = session.safety_stats().refused;
    if let Some((_, twin)) = session.mirror_stats().into_iter().next() {
        report.twin_answers_missing = twin.sent as i64
            - (twin.acked + twin.rejected_e22 + twin.busy_e23 + twin.failed) as i64;
    }
    let end_rss = resident_kib().unwrap_or(0);
    report.rss_kib_end = end_rss;
    report.rss_kib_after_warmup = rss_after_warmup.unwrap_or(0);
    report.rss_kib_max_after_warmup = rss_max_after.max(report.rss_kib_after_warmup);
    report.rss_growth_percent = match rss_after_warmup {
        Some(base) if base > 0 => {
            (report.rss_kib_max_after_warmup as f64 - base as f64) / base as f64 * 100.0
        }
        _ => 0.0,
    };
    let mean = |w: usize| {
        if drift_count[w] == 0 {
            0.0
        } else {
            drift_sum[w] / drift_count[w] as f64
        }
    };
    report.drift_first_minute_mean_mm = mean(0);
    report.drift_last_minute_mean_mm = mean(1);
    report.wall_s = started.elapsed().as_secs_f64();

    let mut problems = Vec::new();
    if wall_exceeded {
        problems.push(format!(
            "stopped after {} of {ticks} ticks: the wall-time limit of {} s was reached",
            report.ticks, args.wall_limit_s
        ));
    }
    // The stop's own lines are answered too, so the emulator got every line the host sent.
    if report.lines_received_by_emulator != report.lines_sent {
        problems.push(format!(
            "the host sent {} lines, the emulator received {}",
            report.lines_sent, report.lines_received_by_emulator
        ));
    }
    for (what, count) in [
        (
            "id gaps or repeats at the emulator",
            report.id_gaps_or_repeats_at_emulator,
        ),
        (
            "answers out of order or repeated",
            report.answers_out_of_order_or_repeated,
        ),
        ("timed out", report.timed_out),
        ("stray answers", report.stray),
        ("unknown-command echoes", report.unknown_command),
        ("failed (E2x other than 22/23)", report.failed),
        ("rejected as unreachable (E22)", report.rejected_e22),
        ("refused by the safety gate", report.safety_refused),
    ] {
        if count > 0 {
            problems.push(format!("{count} {what}"));
        }
    }
    if report.answers != report.lines_sent {
        problems.push(format!(
            "{} lines sent but {} answers",
            report.lines_sent, report.answers
        ));
    }
    if report.twin_answers_missing != 0 {
        problems.push(format!(
            "the twin left {} lines unanswered",
            report.twin_answers_missing
        ));
    }
    if report.memory_samples >= 2 && report.rss_growth_percent >= 5.0 {
        problems.push(format!(
            "resident memory grew {:.1}% after the warm-up ({} -> {} KiB)",
            report.rss_growth_percent, report.rss_kib_after_warmup, report.rss_kib_max_after_warmup
        ));
    }
    if report.drift_last_minute_mean_mm > report.drift_first_minute_mean_mm + 1.0 {
        problems.push(format!(
            "the twin drifted: mean distance to the commanded point {:.2} mm in the first minute, {:.2} mm in \
             the last",
            report.drift_first_minute_mean_mm, report.drift_last_minute_mean_mm
        ));
    }
    if !(report.rest_twin_to_home_mm <= 1.0 && report.rest_emulator_to_home_mm <= 1.0) {
        problems.push(format!(
            "after the stop the twin rests {:.2} mm and the emulator's plant {:.2} mm from home",
            report.rest_twin_to_home_mm, report.rest_emulator_to_home_mm
        ));
    }
    if !stop.quick_stop_sent || !stop.returned_home {
        problems.push(format!(
            "the safe stop did not complete: {:?}",
            stop.problems
        ));
    }
    report.passed = problems.is_empty();
    report.problems = problems;
    Ok(report)
}
