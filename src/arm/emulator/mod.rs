//! The arm's firmware (SwiftProForArduino v3.2, `lib/Marlin/`) as a line protocol, driving a [`Plant`]: what the
//! real arm would answer to every line, on the firmware's own clock.
//!
//! Time only passes through [`Emulator::advance`]; nothing here reads a clock, so a run is reproducible.
//!
//! - `plant`: what the firmware drives (the twin, or [`IdealPlant`]).
//! - `request`: reading a line as `process_next_command()` does, and printing replies as it does.
//! - [`planner`]: the motion planner in joint space (segments' blocks, trapezoids, jerk, SLOWDOWN).
//! - this module: the serial input, the command queue and the dispatch of each command.
//!
//! Flow control (Marlin_main.cpp `get_available_commands`, `loop`): lines are read from the serial buffer into a
//! command queue of 4 (BUFSIZE) only while it has room and no command is being executed; a host that sends more
//! simply waits in the serial buffer (128 bytes; a line that does not fit is lost, as the UART drops bytes). E23 is
//! never sent. The head command runs to completion before the next is read: a G0/G1 (`line_to_destination`) is
//! cut into max(1, ⌊100·d/(F/60)⌋) segments, each end solved by the firmware's inverse kinematics (a segment whose
//! solution fails is skipped), each a block of the joint-space planner; the firmware waits while the planner's 12
//! blocks are full and answers `ok` once the last segment is in. `M2000` is queued like any line and runs in
//! order: it drops the commands queued behind it (without replies) and the planner, and the arm stops where its
//! setpoint is.
//!
//! Replies as `process_next_command()` prints them: `$n ok <payload>`; an unreachable G0/G1/G2204 target
//! (`gcode_get_destination`) `$n ok E22 unreachable`, a straight path through the dead zone (`routine_valid`)
//! `$n ok E26 unreachable`; other failures `$n E<code>`; an unknown command `echo:Unknown command: "..."` without
//! an `ok`.
//!
//! Choices where the firmware cannot be followed: malformed numbers (`G0 Xabc`, which Marlin would read as 0) are
//! answered E21; `M2410`/`M2411` (custom tool offsets) answer `ok` and leave the mode's offsets, since
//! [`Kinematics`] knows the four modes only; detaching one stepper (`M2202 N0-2`) makes the whole plant limp;
//! `P2242` (encoder ADC values) answers the measured angles scaled to 12 bits; EEPROM reads (`M2211`) answer 0.

pub mod planner;
mod plant;
pub mod pty;
mod request;

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::arm::command::ErrorCode;
use crate::arm::kinematics::{EndEffector, JointAngles, Kinematics};

pub use planner::{JointPlanner, PlannerSettings, SEGMENTS_PER_SECOND};
pub use plant::{IdealPlant, Plant};
use request::{
    Request, blr, error_line, fixed, flag, from_polar, ok_line, parse_request, split_id, to_polar,
    xyz, xyz_text,
};

/// What `P2201`–`P2205` answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceIdentity {
    /// `P2201`: the device name.
    pub name: String,
    /// `P2202`: the hardware version.
    pub hardware: String,
    /// `P2203`: the firmware version.
    pub firmware: String,
    /// `P2204`: the API version.
    pub api: String,
    /// `P2205`: the device's unique id.
    pub unique_id: String,
}

impl Default for DeviceIdentity {
    fn default() -> Self {
        Self {
            name: "SwiftPro".into(),
            hardware: "3.3.1".into(),
            firmware: "3.2.0".into(),
            api: "3.2.0".into(),
            unique_id: "ESFP-EMULATOR".into(),
        }
    }
}

/// Settings of the emulated firmware.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// End-effector mode at start; it picks the kinematics and the planner settings (`M2400` changes it).
    pub effector: EndEffector,
    /// Lines the command queue holds, the one being executed included (BUFSIZE).
    pub queue_capacity: usize,
    /// Bytes the serial receive buffer holds before the UART drops what comes (RX_BUFFER_SIZE).
    pub serial_buffer_bytes: usize,
    /// How often the joint setpoint is updated and the plant stepped, s.
    pub control_period_s: f64,
    /// Feedrate of a move that names none before any `F` was given (the G-code's F).
    pub initial_feedrate_mm_per_min: f64,
    /// What `P2201`–`P2205` answer.
    pub identity: DeviceIdentity,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            effector: EndEffector::Normal,
            queue_capacity: 4,
            serial_buffer_bytes: 128,
            control_period_s: 0.002,
            initial_feedrate_mm_per_min: 1000.0,
            identity: DeviceIdentity::default(),
        }
    }
}

/// How many lines got which answer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorCounters {
    /// Lines read into the command queue (comments stripped, empty lines not counted).
    pub lines: u64,
    /// Commands answered with a plain `ok`.
    pub accepted: u64,
    /// Moves answered `ok` once all their segments entered the planner.
    pub accepted_moves: u64,
    /// Commands refused with E21 (bad parameters).
    pub rejected_e21: u64,
    /// Commands refused with E22 (unreachable or out of range).
    pub rejected_e22: u64,
    /// Moves refused because their straight path crosses the dead zone.
    pub rejected_e26: u64,
    /// Always 0: the firmware never sends E23 (kept so that reports keep their shape).
    pub rejected_e23: u64,
    /// Lines answered `echo:Unknown command`.
    pub unknown: u64,
    /// Queued commands dropped by a quick stop.
    pub discarded: u64,
    /// Lines lost because the serial buffer was full.
    pub lost_lines: u64,
    /// Move segments skipped because their end had no solution.
    pub skipped_segments: u64,
}

/// Moves kept for [`Emulator::take_move_log`]; the oldest half goes when it is full.
pub const MOVE_LOG_LIMIT: usize = 4096;

/// One accepted move, for checking where the plant ended up.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveRecord {
    /// The line's `#n` id, if it had one.
    pub id: Option<u32>,
    /// Where the move ends, robot frame, mm.
    pub target_mm: Vector3<f64>,
    /// The joint angles the firmware solved for that end, firmware degrees.
    pub target_joints: JointAngles,
    /// When its first segment starts executing (emulator time, s; estimated from the plan when it was queued).
    pub start_s: f64,
    /// When its last segment ends if nothing interrupts it, from the plan once its last segment was queued.
    pub nominal_end_s: f64,
}

/// How the firmware answers a request.
enum Outcome {
    /// `ok` with a payload.
    Ok(String),
    /// `ok E22 unreachable` / `ok E26 unreachable`: the G0/G1 form of a refusal.
    Unreachable(ErrorCode),
    Error(ErrorCode),
    Unknown,
    /// Not answered yet: it became the blocker.
    Pending,
}

/// A move whose segments are entering the planner.
#[derive(Debug, Clone)]
struct Feeding {
    id: Option<u32>,
    start_mm: Vector3<f64>,
    target_mm: Vector3<f64>,
    target_joints: JointAngles,
    /// A single-joint move (`G2202`) is one block straight to these joints.
    joint_target: Option<JointAngles>,
    segments: u64,
    fed: u64,
    feed_deg_s: f64,
    start_s: Option<f64>,
}

/// What the command being executed waits for.
#[derive(Debug, Clone)]
enum Blocker {
    Feeding(Feeding),
    /// `G2203` / `G2004` (`stepper.synchronize()`, then the dwell) and `M17` (1 s, then the encoders are read).
    Wait {
        id: Option<u32>,
        dwell_s: f64,
        until_s: Option<f64>,
        synchronize: bool,
        reread_encoders: bool,
    },
}

#[derive(Debug, Clone)]
struct Queued {
    id: Option<u32>,
    text: String,
    arrived_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MoveKind {
    Absolute,
    Polar,
    Relative,
    RelativePolar,
}

/// The firmware, driving `P`.
pub struct Emulator<P: Plant> {
    plant: P,
    config: EmulatorConfig,
    kinematics: Kinematics,
    time_s: f64,
    /// Lines in the serial buffer, not read yet.
    input: VecDeque<(String, f64)>,
    input_bytes: usize,
    queue: VecDeque<Queued>,
    blocker: Option<Blocker>,
    planner: JointPlanner,
    /// The firmware's `current_position`: where the last move was planned to end (what `P2220` reports).
    planned_position_mm: Vector3<f64>,
    setpoint: JointAngles,
    wrist_deg: f64,
    feedrate_mm_per_min: f64,
    relative_mode: bool,
    /// Stepper drivers B, L, R enabled.
    steppers_enabled: [bool; 3],
    pump_on: bool,
    gripper_on: bool,
    report_interval_s: f64,
    next_report_s: f64,
    report_motion_stop: bool,
    was_moving: bool,
    counters: EmulatorCounters,
    move_log: Vec<MoveRecord>,
    /// The longest a line waited from its arrival in the serial buffer until it ran, s.
    max_queue_wait_s: f64,
}

impl<P: Plant> Emulator<P> {
    /// Starts where the plant is (its encoders), attached, nothing queued.
    pub fn new(plant: P, config: EmulatorConfig) -> Self {
        let kinematics = Kinematics::new(config.effector);
        let (joints, wrist_deg) = plant.measured();
        let mut emulator = Self {
            plant,
            kinematics,
            time_s: 0.0,
            input: VecDeque::new(),
            input_bytes: 0,
            queue: VecDeque::new(),
            blocker: None,
            planner: JointPlanner::new(PlannerSettings::for_mode(config.effector), joints),
            planned_position_mm: kinematics.forward(&joints),
            setpoint: joints,
            wrist_deg,
            feedrate_mm_per_min: config.initial_feedrate_mm_per_min,
            relative_mode: false,
            steppers_enabled: [true; 3],
            pump_on: false,
            gripper_on: false,
            report_interval_s: 0.0,
            next_report_s: 0.0,
            report_motion_stop: false,
            was_moving: false,
            counters: EmulatorCounters::default(),
            move_log: Vec::new(),
            max_queue_wait_s: 0.0,
            config,
        };
        emulator.plant.command(&joints, wrist_deg);
        emulator
    }

    /// What the firmware prints after a reset (Marlin_main.cpp `setup()`, then `uArmService::powerDetect()` with
    /// the power supply plugged in).
    pub fn boot_lines() -> Vec<String> {
        vec![
            "start".to_owned(),
            "echo: External Reset".to_owned(),
            "echo:Marlin 1.1.0-RC7".to_owned(),
            "echo: Last Updated: 2016-07-31 12:00 | Author: (none, default config)".to_owned(),
            "@5 V1".to_owned(),
        ]
    }

    /// The plant the firmware drives.
    pub fn plant(&self) -> &P {
        &self.plant
    }
    /// The plant the firmware drives, mutably.
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }
    /// Gives the plant back, ending the emulator.
    pub fn into_plant(self) -> P {
        self.plant
    }
    /// The settings it was built with.
    pub fn config(&self) -> &EmulatorConfig {
        &self.config
    }
    /// The kinematics of the current end-effector mode.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }
    /// Emulator time: the seconds passed through [`Self::advance`].
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
    /// The joint setpoint sent to the plant now.
    pub fn commanded_joints(&self) -> JointAngles {
        self.setpoint
    }
    /// The wrist servo angle commanded now, degrees.
    pub fn commanded_wrist_deg(&self) -> f64 {
        self.wrist_deg
    }
    /// Where the last planned move ends (what `P2220` reports).
    pub fn planned_position_mm(&self) -> Vector3<f64> {
        self.planned_position_mm
    }
    /// Commands read and not finished, the one being executed included.
    pub fn queue_len(&self) -> usize {
        self.queue.len() + usize::from(self.blocker.is_some())
    }
    /// Lines waiting in the serial buffer.
    pub fn unread_lines(&self) -> usize {
        self.input.len()
    }
    /// Blocks in the planner, the one being executed included.
    pub fn planner_len(&self) -> usize {
        self.planner.len()
    }
    /// Whether the planner has blocks left or a move is still feeding segments into it.
    pub fn is_moving(&self) -> bool {
        !self.planner.is_empty() || matches!(self.blocker, Some(Blocker::Feeding(_)))
    }
    /// Whether all three stepper drivers are enabled.
    pub fn is_attached(&self) -> bool {
        self.steppers_enabled.iter().all(|&e| e)
    }
    /// How many lines got which answer so far.
    pub fn counters(&self) -> &EmulatorCounters {
        &self.counters
    }
    /// The moves accepted since the last call.
    pub fn take_move_log(&mut self) -> Vec<MoveRecord> {
        std::mem::take(&mut self.move_log)
    }
    /// Seconds of motion left in the planner as it stands.
    pub fn remaining_motion_s(&self) -> f64 {
        self.planner.remaining_s()
    }
    /// The speed along the joint-space path now, deg/s.
    pub fn joint_speed_deg_s(&self) -> f64 {
        self.planner.speed_deg_s()
    }
    /// The longest a line waited from its arrival until the firmware ran it, s: since `M2000` is queued like
    /// any line, what a quick stop sent at that moment would have waited before it stopped the arm.
    pub fn max_queue_wait_s(&self) -> f64 {
        self.max_queue_wait_s
    }
    /// Starts [`Self::max_queue_wait_s`] afresh.
    pub fn reset_max_queue_wait(&mut self) {
        self.max_queue_wait_s = 0.0;
    }

    /// One line from the host (line end optional) into the serial buffer; returns what the firmware prints
    /// right away (it reads and runs what it can at once).
    pub fn receive_line(&mut self, line: &str) -> Vec<String> {
        let bytes = line.len() + 1;
        if self.input_bytes + bytes > self.config.serial_buffer_bytes.max(1) {
            self.counters.lost_lines += 1;
        } else {
            self.input_bytes += bytes;
            self.input.push_back((line.to_owned(), self.time_s));
        }
        let mut out = Vec::new();
        self.process_queue(&mut out);
        out
    }

    /// Lets `dt_s` seconds pass: moves progress, the queue drains, reports are printed.
    pub fn advance(&mut self, dt_s: f64) -> Vec<String> {
        let mut out = Vec::new();
        let period = if self.config.control_period_s > 0.0 {
            self.config.control_period_s
        } else {
            0.002
        };
        let mut remaining = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        while remaining > 1e-12 {
            let step = remaining.min(period);
            remaining -= step;
            if let Some(setpoint) = self.planner.step(step) {
                self.setpoint = setpoint;
            }
            if self.is_attached() {
                self.plant.command(&self.setpoint, self.wrist_deg);
            }
            self.plant.advance(step);
            self.time_s += step;
            self.process_queue(&mut out);
            self.emit_reports(&mut out);
        }
        out
    }

    fn emit_reports(&mut self, out: &mut Vec<String>) {
        if self.report_interval_s > 0.0 && self.time_s + 1e-9 >= self.next_report_s {
            let (joints, wrist) = self.plant.measured();
            let position = self.kinematics.forward(&joints);
            out.push(format!("@3 {} R{}", xyz_text(&position), fixed(wrist)));
            self.next_report_s += self.report_interval_s;
            if self.next_report_s <= self.time_s {
                self.next_report_s = self.time_s + self.report_interval_s;
            }
        }
        let moving = self.is_moving();
        if self.report_motion_stop && self.was_moving && !moving {
            out.push("@9 V0".to_owned());
        }
        self.was_moving = moving;
    }

    /// Reads the serial buffer into the command queue while it has room (`get_available_commands`): comments
    /// are stripped and empty lines skipped there.
    fn read_input(&mut self) {
        while self.queue.len() < self.config.queue_capacity.max(1) {
            let Some((line, arrived_s)) = self.input.pop_front() else {
                return;
            };
            self.input_bytes = self.input_bytes.saturating_sub(line.len() + 1);
            let text = line.split(';').next().unwrap_or("").trim();
            if text.is_empty() {
                continue;
            }
            self.counters.lines += 1;
            let (id, command_text) = split_id(text);
            let command_text = command_text.trim().to_owned();
            self.queue.push_back(Queued {
                id,
                text: command_text,
                arrived_s,
            });
        }
    }

    /// The firmware's main loop: finish the command being executed, read, run the next.
    fn process_queue(&mut self, out: &mut Vec<String>) {
        loop {
            if let Some(blocker) = self.blocker.take() {
                match self.progress(blocker) {
                    Err(still) => {
                        self.blocker = Some(still);
                        return;
                    }
                    Ok(reply) => out.push(reply),
                }
            }
            self.read_input();
            let Some(queued) = self.queue.pop_front() else {
                return;
            };
            self.max_queue_wait_s = self.max_queue_wait_s.max(self.time_s - queued.arrived_s);
            let outcome = self.execute(queued.id, &queued.text);
            self.answer(queued.id, &queued.text, outcome, out);
        }
    }

    fn answer(&mut self, id: Option<u32>, text: &str, outcome: Outcome, out: &mut Vec<String>) {
        match outcome {
            Outcome::Ok(payload) => {
                self.counters.accepted += 1;
                out.push(ok_line(id, &payload));
            }
            Outcome::Unreachable(code) => {
                self.count_error(code);
                out.push(ok_line(id, &format!("E{} unreachable", code.number())));
            }
            Outcome::Error(code) => {
                self.count_error(code);
                out.push(error_line(id, code));
            }
            Outcome::Unknown => {
                self.counters.unknown += 1;
                out.push(format!("echo:Unknown command: \"{text}\""));
            }
            Outcome::Pending => {}
        }
    }

    fn count_error(&mut self, code: ErrorCode) {
        match code {
            ErrorCode::BadParameters => self.counters.rejected_e21 += 1,
            ErrorCode::Unreachable => self.counters.rejected_e22 += 1,
            ErrorCode::Routine => self.counters.rejected_e26 += 1,
            _ => {}
        }
    }

    /// Moves the blocker on: its reply once it is done, itself while it still waits.
    // The waiting blocker goes straight back into its slot; boxing it would only add an allocation per tick.
    #[allow(clippy::result_large_err)]
    fn progress(&mut self, blocker: Blocker) -> Result<String, Blocker> {
        match blocker {
            Blocker::Feeding(mut feeding) => {
                self.feed(&mut feeding);
                if feeding.fed < feeding.segments {
                    return Err(Blocker::Feeding(feeding));
                }
                self.log_move(&feeding);
                self.counters.accepted += 1;
                self.counters.accepted_moves += 1;
                Ok(ok_line(feeding.id, ""))
            }
            Blocker::Wait {
                id,
                dwell_s,
                until_s,
                synchronize,
                reread_encoders,
            } => {
                if synchronize && !self.planner.is_empty() {
                    return Err(Blocker::Wait {
                        id,
                        dwell_s,
                        until_s,
                        synchronize,
                        reread_encoders,
                    });
                }
                let until = until_s.unwrap_or(self.time_s + dwell_s);
                if self.time_s + 1e-9 < until {
                    return Err(Blocker::Wait {
                        id,
                        dwell_s,
                        until_s: Some(until),
                        synchronize,
                        reread_encoders,
                    });
                }
                if reread_encoders {
                    self.read_encoders();
                }
                self.counters.accepted += 1;
                Ok(ok_line(id, ""))
            }
        }
    }

    /// `update_current_pos()`: the planner and `current_position` from the encoders.
    fn read_encoders(&mut self) {
        let (joints, _) = self.plant.measured();
        self.setpoint = joints;
        self.planner.reset(joints);
        self.planned_position_mm = self.kinematics.forward(&joints);
    }

    fn enable_steppers(&mut self) {
        if !self.is_attached() {
            self.steppers_enabled = [true; 3];
            self.plant.set_attached(true);
        }
    }

    /// Pushes the feeding move's next segments into the planner while it has room (`line_to_destination`).
    fn feed(&mut self, feeding: &mut Feeding) {
        while feeding.fed < feeding.segments && !self.planner.is_full() {
            let index = feeding.fed + 1;
            feeding.fed += 1;
            let end = match feeding.joint_target {
                Some(joints) => Some(joints),
                None => {
                    let fraction = index as f64 / feeding.segments as f64;
                    let point =
                        feeding.start_mm + (feeding.target_mm - feeding.start_mm) * fraction;
                    self.kinematics.firmware_inverse(&point).ok()
                }
            };
            let Some(end) = end else {
                // `if (inverse_kinematics(target, delta_angle) == 0)`: a segment without a solution is skipped.
                self.counters.skipped_segments += 1;
                continue;
            };
            if feeding.start_s.is_none() {
                feeding.start_s = Some(self.time_s + self.planner.remaining_s());
            }
            // Marlin's planner enables the drivers of the axes a block moves.
            self.enable_steppers();
            self.planner.buffer_line(end, feeding.feed_deg_s);
        }
    }

    fn log_move(&mut self, feeding: &Feeding) {
        let end_s = self.time_s + self.planner.remaining_s();
        // Bounded: a long session that never takes the log must not grow without end.
        if self.move_log.len() >= MOVE_LOG_LIMIT {
            self.move_log.drain(..MOVE_LOG_LIMIT / 2);
        }
        self.move_log.push(MoveRecord {
            id: feeding.id,
            target_mm: feeding.target_mm,
            target_joints: feeding.target_joints,
            start_s: feeding.start_s.unwrap_or(end_s),
            nominal_end_s: end_s,
        });
    }

    /// `uarm_gcode_M2000`: `clear_command_queue()`, `quickstop_stepper()`, `update_current_pos()`.
    fn quick_stop(&mut self) {
        self.counters.discarded += self.queue.len() as u64;
        self.queue.clear();
        self.planner.reset(self.setpoint);
        self.planned_position_mm = self.kinematics.forward(&self.setpoint);
    }

    fn execute(&mut self, id: Option<u32>, text: &str) -> Outcome {
        let Some(request) = parse_request(text) else {
            return Outcome::Unknown;
        };
        let ok = || Outcome::Ok(String::new());
        match (request.letter, request.code) {
            ('G', 0 | 1) => self.cartesian_move(id, &request, MoveKind::Absolute),
            ('G', 2201) => self.cartesian_move(id, &request, MoveKind::Polar),
            ('G', 2204) => self.cartesian_move(id, &request, MoveKind::Relative),
            ('G', 2205) => self.cartesian_move(id, &request, MoveKind::RelativePolar),
            ('G', 2202) => self.single_joint(id, &request),
            ('G', 2203) => self.wait(id, 0.0, true, false),
            ('G', 2004) => match request.get('P') {
                Some(Ok(ms)) if ms >= 0.0 && ms.is_finite() => {
                    self.wait(id, ms / 1000.0, true, false)
                }
                _ => Outcome::Error(ErrorCode::BadParameters),
            },
            // G90/G91: absolute/relative coordinates for G0/G1.
            ('G', 90) => {
                self.relative_mode = false;
                ok()
            }
            ('G', 91) => {
                self.relative_mode = true;
                ok()
            }
            // G92: set the current position without moving.
            ('G', 92) => {
                for (axis, letter) in ['X', 'Y', 'Z'].into_iter().enumerate() {
                    if let Some(Ok(v)) = request.get(letter) {
                        self.planned_position_mm[axis] = v;
                    }
                }
                ok()
            }
            ('M', 2000) => {
                self.quick_stop();
                ok()
            }
            // M17: `enable_all_steppers()`, `delay(1000)`, `update_current_pos()`.
            ('M', 17) => {
                self.enable_steppers();
                self.wait(id, 1.0, false, true)
            }
            // M2019: `disable_all_steppers()` only; the planner keeps the commanded pose.
            ('M', 2019) => {
                self.steppers_enabled = [false; 3];
                self.plant.set_attached(false);
                ok()
            }
            ('M', 2201 | 2202) => {
                let attach = request.code == 2201;
                if let Some(Ok(n)) = request.get('N')
                    && (0.0..3.0).contains(&n)
                {
                    self.steppers_enabled[n as usize] = attach;
                    self.plant.set_attached(self.is_attached());
                }
                ok()
            }
            ('M', 2203) => {
                let attached = match request.get('N') {
                    Some(Ok(n)) if (0.0..3.0).contains(&n) => self.steppers_enabled[n as usize],
                    Some(Ok(3.0)) => true,
                    _ => false,
                };
                Outcome::Ok(format!("V{}", u8::from(attached)))
            }
            // Buzzer, EEPROM write, button reports, digital pins, Bluetooth: nothing the twin has.
            ('M', 2210 | 2212 | 2213 | 2233 | 2234 | 2240 | 2241 | 2245) => ok(),
            ('M', 2211) => match (request.get('N'), request.get('A'), request.get('T')) {
                (Some(Ok(_)), Some(Ok(_)), Some(Ok(t))) => Outcome::Ok(if t == 4.0 {
                    "V0.00".into()
                } else {
                    "V0".into()
                }),
                _ => Outcome::Error(ErrorCode::BadParameters),
            },
            ('M', 2120) => {
                if let Some(Ok(interval)) = request.get('V')
                    && interval >= 0.0
                {
                    self.report_interval_s = interval;
                    self.next_report_s = self.time_s + interval;
                }
                ok()
            }
            ('M', 2122) => {
                if let Some(on) = flag(&request) {
                    self.report_motion_stop = on;
                }
                ok()
            }
            ('M', 2200) => Outcome::Ok(format!("V{}", u8::from(self.is_moving()))),
            ('M', 2220) => match xyz(&request) {
                Some(target) => match self.kinematics.firmware_inverse(&target) {
                    Ok(joints) => Outcome::Ok(blr(&joints)),
                    Err(_) => Outcome::Error(ErrorCode::Unreachable),
                },
                None => Outcome::Error(ErrorCode::BadParameters),
            },
            ('M', 2221) => match (request.get('B'), request.get('L'), request.get('R')) {
                (Some(Ok(b)), Some(Ok(l)), Some(Ok(r))) if !request.garbage => {
                    let point = self.kinematics.forward(&JointAngles::new(b, l, r));
                    Outcome::Ok(xyz_text(&point))
                }
                _ => Outcome::Error(ErrorCode::BadParameters),
            },
            // M2222 X Y Z [S1]: S1 reads X/Y/Z as stretch, rotation, height (`uarm_gcode_M2222`).
            ('M', 2222) => match xyz(&request) {
                Some(values) => {
                    let polar = matches!(request.get('S'), Some(Ok(s)) if s != 0.0);
                    let target = if polar {
                        from_polar(values.x, values.y, values.z)
                    } else {
                        values
                    };
                    Outcome::Ok(format!(
                        "V{}",
                        u8::from(self.kinematics.firmware_inverse(&target).is_ok())
                    ))
                }
                None => Outcome::Error(ErrorCode::BadParameters),
            },
            ('M', 2231) => {
                if let Some(Ok(v)) = request.get('V') {
                    self.pump_on = v != 0.0;
                }
                ok()
            }
            ('M', 2232) => {
                if let Some(Ok(v)) = request.get('V') {
                    self.gripper_on = v != 0.0;
                }
                ok()
            }
            ('M', 2400) => {
                let mode = match request.get('S') {
                    Some(Ok(mode)) if mode.fract() == 0.0 && (0.0..=3.0).contains(&mode) => {
                        EndEffector::from_firmware_mode(mode as u8)
                    }
                    _ => None,
                };
                match mode {
                    Some(effector) if !request.garbage => {
                        self.kinematics = Kinematics::new(effector);
                        let capacity = self.planner.settings.capacity;
                        self.planner.settings = PlannerSettings {
                            capacity,
                            ..PlannerSettings::for_mode(effector)
                        };
                        let (joints, _) = self.plant.measured();
                        self.planned_position_mm = self.kinematics.forward(&joints);
                        ok()
                    }
                    _ => Outcome::Error(ErrorCode::BadParameters),
                }
            }
            ('M', 2410 | 2411) => ok(),
            // M204 S (all) / T (travel) acceleration; M205 X/Z jerk, B minimum segment time (µs).
            ('M', 204) => {
                for letter in ['S', 'T'] {
                    if let Some(Ok(v)) = request.get(letter)
                        && v > 0.0
                    {
                        self.planner.settings.acceleration_deg_s2 = v;
                    }
                }
                ok()
            }
            ('M', 205) => {
                let settings = &mut self.planner.settings;
                if let Some(Ok(v)) = request.get('X') {
                    settings.xy_jerk_deg_s = v.max(0.0);
                }
                if let Some(Ok(v)) = request.get('Z') {
                    settings.z_jerk_deg_s = v.max(0.0);
                }
                if let Some(Ok(v)) = request.get('B') {
                    settings.min_segment_time_s = v.max(0.0) / 1e6;
                }
                ok()
            }
            ('P', 2200) => Outcome::Ok(blr(&self.plant.measured().0)),
            ('P', 2206) => match request.get('N') {
                Some(Ok(n)) if n > 3.0 => Outcome::Error(ErrorCode::Unreachable),
                Some(Ok(n)) if n >= 0.0 => {
                    let (joints, wrist) = self.plant.measured();
                    let angle = match n as u8 {
                        0 => joints.base_deg,
                        1 => joints.lower_deg,
                        2 => joints.upper_deg,
                        _ => wrist,
                    };
                    Outcome::Ok(format!("V{}", fixed(angle)))
                }
                _ => Outcome::Error(ErrorCode::BadParameters),
            },
            ('P', 2220) => Outcome::Ok(xyz_text(&self.planned_position_mm)),
            ('P', 2221) => {
                let (s, r, h) = to_polar(&self.planned_position_mm);
                Outcome::Ok(format!("S{} R{} H{}", fixed(s), fixed(r), fixed(h)))
            }
            ('P', 2201) => Outcome::Ok(format!("V{}", self.config.identity.name)),
            ('P', 2202) => Outcome::Ok(format!("V{}", self.config.identity.hardware)),
            ('P', 2203) => Outcome::Ok(format!("V{}", self.config.identity.firmware)),
            ('P', 2204) => Outcome::Ok(format!("V{}", self.config.identity.api)),
            ('P', 2205) => Outcome::Ok(format!("V{}", self.config.identity.unique_id)),
            ('P', 2231) => Outcome::Ok(format!("V{}", u8::from(self.pump_on))),
            ('P', 2232) => Outcome::Ok(format!("V{}", u8::from(self.gripper_on))),
            // Limit switch (tip) not pressed; power plugged in.
            ('P', 2233) => Outcome::Ok("V0".to_owned()),
            ('P', 2234) => Outcome::Ok("V1".to_owned()),
            ('P', 2240 | 2241) => match request.get('N') {
                Some(Ok(_)) => Outcome::Ok("V0".to_owned()),
                _ => Outcome::Error(ErrorCode::BadParameters),
            },
            ('P', 2242) => {
                let (joints, _) = self.plant.measured();
                let adc = |deg: f64| (deg / 360.0 * 4096.0).round() as i64;
                Outcome::Ok(format!(
                    "B{} L{} R{}",
                    adc(joints.base_deg),
                    adc(joints.lower_deg),
                    adc(joints.upper_deg)
                ))
            }
            ('P', 2245) => ok(),
            ('P', 2400) => Outcome::Ok(format!("V{}", self.kinematics.effector.firmware_mode())),
            _ => Outcome::Unknown,
        }
    }

    /// `if (code_seen('F') && code_value_linear_units() > 0.0) feedrate_mm_m = ...`: a zero or negative F is
    /// ignored; a malformed one is refused (see the module docs).
    fn take_feedrate(&mut self, request: &Request) -> Result<f64, Outcome> {
        match request.get('F') {
            Some(Ok(f)) if f > 0.0 && f.is_finite() => {
                self.feedrate_mm_per_min = f;
                Ok(f)
            }
            Some(Err(())) => Err(Outcome::Error(ErrorCode::BadParameters)),
            _ => Ok(self.feedrate_mm_per_min),
        }
    }

    fn cartesian_move(&mut self, id: Option<u32>, request: &Request, kind: MoveKind) -> Outcome {
        if request.garbage {
            return Outcome::Error(ErrorCode::BadParameters);
        }
        let polar = matches!(kind, MoveKind::Polar | MoveKind::RelativePolar);
        let letters = if polar {
            ['S', 'R', 'H']
        } else {
            ['X', 'Y', 'Z']
        };
        let mut values = [None; 3];
        for (value, letter) in values.iter_mut().zip(letters) {
            match request.get(letter) {
                None => {}
                Some(Ok(v)) => *value = Some(v),
                Some(Err(())) => return Outcome::Error(ErrorCode::BadParameters),
            }
        }
        if matches!(request.get('F'), Some(Err(()))) {
            return Outcome::Error(ErrorCode::BadParameters);
        }
        let start = self.planned_position_mm;
        let relative = match kind {
            MoveKind::Relative | MoveKind::RelativePolar => true,
            MoveKind::Absolute | MoveKind::Polar => self.relative_mode,
        };
        let target = if polar {
            let (s, r, h) = to_polar(&start);
            let current = [s, r, h];
            let mut polar_target = current;
            for axis in 0..3 {
                if let Some(v) = values[axis] {
                    polar_target[axis] = v + if relative { current[axis] } else { 0.0 };
                }
            }
            from_polar(polar_target[0], polar_target[1], polar_target[2])
        } else {
            let mut target = start;
            for axis in 0..3 {
                if let Some(v) = values[axis] {
                    target[axis] = v + if relative { start[axis] } else { 0.0 };
                }
            }
            target
        };
        // `gcode_get_destination` / `gcode_get_destination_polor`: the target's own check; the polar form
        // answers the plain error, the others the G0/G1 form, then `routine_valid`.
        let Ok(target_joints) = self.kinematics.firmware_inverse(&target) else {
            return if polar {
                Outcome::Error(ErrorCode::Unreachable)
            } else {
                Outcome::Unreachable(ErrorCode::Unreachable)
            };
        };
        let feedrate = match self.take_feedrate(request) {
            Ok(f) => f,
            Err(outcome) => return outcome,
        };
        if !polar && !self.kinematics.path_clears_dead_zone(&start, &target) {
            return Outcome::Unreachable(ErrorCode::Routine);
        }
        let distance = (target - start).norm();
        self.planned_position_mm = target;
        if distance < 0.000001 {
            return Outcome::Ok(String::new());
        }
        let segments = segment_count(distance, feedrate);
        self.blocker = Some(Blocker::Feeding(Feeding {
            id,
            start_mm: start,
            target_mm: target,
            target_joints,
            joint_target: None,
            segments,
            fed: 0,
            feed_deg_s: feedrate / 60.0,
            start_s: None,
        }));
        Outcome::Pending
    }

    /// `G2202 N0-2 V F` (`gcode_get_destination_angle`, `line_to_destination_angle`): one block to the new joint
    /// angle, from the angles of `current_position`, *without* a limit check; `N3` turns the wrist servo.
    fn single_joint(&mut self, id: Option<u32>, request: &Request) -> Outcome {
        let Some(Ok(joint)) = request.get('N') else {
            return Outcome::Ok(String::new());
        };
        if request.garbage || joint.fract() != 0.0 || !(0.0..=3.0).contains(&joint) {
            return Outcome::Error(ErrorCode::BadParameters);
        }
        let Some(Ok(angle)) = request.get('V') else {
            return Outcome::Error(ErrorCode::BadParameters);
        };
        if joint == 3.0 {
            // The servo takes integer degrees.
            let degrees = angle.trunc();
            if !(0.0..=180.0).contains(&degrees) {
                return Outcome::Error(ErrorCode::Unreachable);
            }
            self.wrist_deg = degrees;
            return Outcome::Ok(String::new());
        }
        let feedrate = match self.take_feedrate(request) {
            Ok(f) => f,
            Err(outcome) => return outcome,
        };
        let mut joints = self
            .kinematics
            .firmware_inverse(&self.planned_position_mm)
            .unwrap_or(self.setpoint);
        let current = match joint as u8 {
            0 => &mut joints.base_deg,
            1 => &mut joints.lower_deg,
            _ => &mut joints.upper_deg,
        };
        *current = angle + if self.relative_mode { *current } else { 0.0 };
        let start = self.planned_position_mm;
        self.planned_position_mm = self.kinematics.forward(&joints);
        self.blocker = Some(Blocker::Feeding(Feeding {
            id,
            start_mm: start,
            target_mm: self.planned_position_mm,
            target_joints: joints,
            joint_target: Some(joints),
            segments: 1,
            fed: 0,
            feed_deg_s: feedrate / 60.0,
            start_s: None,
        }));
        Outcome::Pending
    }

    fn wait(&mut self, id: Option<u32>, dwell_s: f64, synchronize: bool, reread: bool) -> Outcome {
        self.blocker = Some(Blocker::Wait {
            id,
            dwell_s,
            until_s: None,
            synchronize,
            reread_encoders: reread,
        });
        Outcome::Pending
    }
}

/// `line_to_destination`: `steps = max(1, int(SEGMENTS_PER_SECOND * seconds))` with seconds = d / (F/60) and 100
/// segments per second.
pub fn segment_count(distance_mm: f64, feedrate_mm_per_min: f64) -> u64 {
    let seconds = distance_mm / (feedrate_mm_per_min / 60.0);
    let steps = (SEGMENTS_PER_SECOND * seconds).floor();
    if steps.is_finite() && steps >= 1.0 {
        // The firmware's `int` holds what a move on a desk can need; beyond, the count saturates.
        steps.min(i32::MAX as f64) as u64
    } else {
        1
    }
}
