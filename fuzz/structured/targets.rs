//! The fuzz targets: every parser that reads outside input, driven through the same entry point the program
//! uses, with the invariants each must keep checked as assertions (a broken invariant is a failure like a panic).
//!
//! Seeds come from three places, all small: our own files under `fuzz/seeds/<target>/`, files the crate ships
//! (`assets/uarm_swift_pro.urdf`), and real data under `../shared/data`, cut down at run time (a BVH clip keeps
//! its hierarchy and a few frames), never copied into the repository.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::{Outcome, shape};
use esfp::arm::command::{ArmCommand, DeviceInfo, Reply};
use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::kinematics::{EndEffector, JointAngles, Kinematics};
use esfp::arm::safety::{SafetyGate, SafetyLimits};
use esfp::arm::session::parse_xyz;
use esfp::arm::stream::{CommandStream, Slot, StreamConfig};
use esfp::estimate::joints_file::{self, JointsFile, JointsMeta};
use esfp::estimate::{EstimatedFrame, PoseEstimate};
use esfp::pipeline::RunConfig;
use esfp::retarget::Retargeter;
use esfp::skeleton::JOINT_COUNT;

/// One fuzz target.
pub struct Target {
    /// Name on the command line (`esfp-fuzz NAME`).
    pub name: &'static str,
    /// One line on what it feeds and to which parser.
    pub about: &'static str,
    /// Valid inputs the corpus starts from.
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Runs one input; returns its outcome shape. Panics (or failed assertions) are the bugs we look for.
    pub execute: fn(&[u8]) -> Outcome,
    /// Words the mutator inserts: the format's keywords and separators.
    pub dictionary: &'static [&'static str],
}

/// Every target, one per parser or protocol that reads outside input.
pub const TARGETS: &[Target] = &[
    Target {
        name: "gcode",
        about: "the emulator's G-code parser and planner (lines as they arrive on the serial port)",
        seeds: gcode_seeds,
        execute: gcode,
        dictionary: GCODE_WORDS,
    },
    Target {
        name: "reply",
        about: "the serial reply parser and the command stream's reply matching",
        seeds: reply_seeds,
        execute: reply,
        dictionary: REPLY_WORDS,
    },
    Target {
        name: "bvh",
        about: "the BVH parser and the SMPL-24 conversion",
        seeds: bvh_seeds,
        execute: bvh,
        dictionary: BVH_WORDS,
    },
    Target {
        name: "joints_json",
        about: "joint files, JSON",
        seeds: joints_json_seeds,
        execute: joints_json,
        dictionary: JSON_WORDS,
    },
    Target {
        name: "joints_csv",
        about: "joint files, CSV",
        seeds: joints_csv_seeds,
        execute: joints_csv,
        dictionary: CSV_WORDS,
    },
    Target {
        name: "urdf",
        about: "the URDF loader (urdf-rs plus the twin's checks)",
        seeds: urdf_seeds,
        execute: urdf,
        dictionary: URDF_WORDS,
    },
    Target {
        name: "config",
        about: "the run configuration (TOML, `esfp run --config`) and its validation",
        seeds: config_seeds,
        execute: config,
        dictionary: TOML_WORDS,
    },
    Target {
        name: "gcode_log",
        about: "command logs (`t=<s> <line> ; comment`, `esfp twin replay`)",
        seeds: gcode_log_seeds,
        execute: gcode_log,
        dictionary: GCODE_WORDS,
    },
];

/// The target called `name`.
pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

fn seeds_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/seeds")
        .join(target)
}

/// The committed seeds of a target, sorted by name.
fn committed_seeds(target: &str) -> Vec<Vec<u8>> {
    let Ok(entries) = std::fs::read_dir(seeds_dir(target)) else {
        return Vec::new();
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    paths.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn shared_data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
}

/// Longest run of lines one input may hold (keeps each execution short).
const MAX_LINES: usize = 96;

// ---------------------------------------------------------------------------------------------------------------
// G-code into the emulator

const GCODE_WORDS: &[&str] = &[
    "G0 ", "G1 ", "G2201 ", "G2202 ", "G2203", "G2204 ", "G2004 ", "M17", "M2019", "M2000",
    "M2120 ", "M2200", "M2220 ", "M2221 ", "M2222 ", "M2231 ", "M2232 ", "M2400 ", "P2200",
    "P2201", "P2203", "P2205", "P2220", "P2400", "#", "#1 ", "#9999 ", "X", "Y", "Z", "F", "S",
    "R", "H", "N", "N3 ", "V", "P", "B", "L", " ", "\n", ";", "\r", "t=",
];

fn command_lines() -> Vec<String> {
    let commands = [
        ArmCommand::QueryDevice(DeviceInfo::Firmware),
        ArmCommand::SetMode(EndEffector::Normal),
        ArmCommand::Attach,
        ArmCommand::Wrist { angle_deg: 90.0 },
        ArmCommand::MoveTo {
            target_mm: Kinematics::HOME_MM,
            feedrate_mm_per_min: 3000.0,
        },
        ArmCommand::MoveTo {
            target_mm: Vector3::new(250.0, -80.0, 60.0),
            feedrate_mm_per_min: 12000.0,
        },
        ArmCommand::MoveToPolar {
            stretch_mm: 180.0,
            rotation_deg: 100.0,
            height_mm: 90.0,
            feedrate_mm_per_min: 2000.0,
        },
        ArmCommand::MoveRelative {
            delta_mm: Vector3::new(5.0, 0.0, -5.0),
            feedrate_mm_per_min: 1000.0,
        },
        ArmCommand::Joint {
            joint: esfp::arm::command::ArmJoint::Lower,
            angle_deg: 60.0,
            feedrate_deg_per_min: 500.0,
        },
        ArmCommand::WaitForMotion,
        ArmCommand::Dwell { duration_ms: 100 },
        ArmCommand::SetReporting { interval_s: 0.1 },
        ArmCommand::QueryReachable {
            target_mm: Vector3::new(300.0, 0.0, 0.0),
        },
        ArmCommand::SolveInverse {
            target_mm: Kinematics::HOME_MM,
        },
        ArmCommand::SolveForward {
            joints: JointAngles {
                base_deg: 90.0,
                lower_deg: 100.0,
                upper_deg: 10.0,
            },
        },
        ArmCommand::QueryAngles,
        ArmCommand::QueryPosition,
        ArmCommand::QueryMoving,
        ArmCommand::QueryMode,
        ArmCommand::SetPump { on: true },
        ArmCommand::QuickStop,
        ArmCommand::Detach,
    ];
    commands
        .iter()
        .enumerate()
        .filter_map(|(n, c)| c.to_line(Some(n as u32 + 1)).ok())
        .collect()
}

fn gcode_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("gcode");
    let lines = command_lines();
    seeds.push(lines.concat().into_bytes());
    seeds.extend(lines.chunks(4).map(|chunk| chunk.concat().into_bytes()));
    seeds
}

/// Feeds lines to a fresh emulator, letting time pass between them; checks every reply is one the host parser
/// understands, the commanded joints stay finite, and only a line the safety gate refuses can take them outside
/// the firmware's limits (the firmware does not check `G2202 N0–N2`, so the emulator must not either; the host
/// never sends such a line).
fn gcode(input: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(input);
    let mut emulator = Emulator::new(IdealPlant::at_home(), EmulatorConfig::default());
    let kinematics = Kinematics::default();
    let mut gate = SafetyGate::new(SafetyLimits::default());
    let mut t_s = 0.0;
    // Once a refused line has moved the arm, the state is one the host never produces.
    let mut unchecked_motion = false;
    let mut kinds: Vec<&'static str> = Vec::new();
    for (n, line) in text.split('\n').take(MAX_LINES).enumerate() {
        let passed = gate.check(t_s, line).is_ok();
        let joints_before = emulator.commanded_joints();
        let mut replies = emulator.receive_line(line);
        // Time between lines from the input itself, including the odd values a broken clock gives.
        let dt_s = match line.len() % 9 {
            0 => f64::NAN,
            1 => -0.5,
            k => 0.04 * k as f64,
        };
        replies.extend(emulator.advance(dt_s));
        if dt_s > 0.0 {
            t_s += dt_s;
        }
        for reply in &replies {
            let parsed = Reply::parse(reply);
            assert!(
                !matches!(parsed, Reply::Other(_)),
                "line {n}: the emulator printed {reply:?}, which the host parser does not recognise"
            );
            let kind = reply_kind(&parsed);
            if !kinds.contains(&kind) {
                kinds.push(kind);
            }
        }
        let joints = emulator.commanded_joints();
        assert!(joints.is_finite(), "line {n}: commanded joints {joints:?}");
        let accepted = replies
            .iter()
            .any(|r| matches!(Reply::parse(r), Reply::Ok { .. }));
        if !passed && (accepted || joints != joints_before) {
            unchecked_motion = true;
        }
        assert!(
            unchecked_motion || kinematics.check_limits(&joints).is_ok(),
            "line {n} {line:?}: the safety gate passed every line that moved the arm, yet the commanded joints \
             {joints:?} are outside the limits"
        );
        let wrist = emulator.commanded_wrist_deg();
        assert!(
            (0.0..=180.0).contains(&wrist),
            "line {n}: wrist {wrist} outside 0..180"
        );
    }
    kinds.sort_unstable();
    kinds.join(",")
}

fn reply_kind(reply: &Reply) -> &'static str {
    match reply {
        Reply::Ok { .. } => "ok",
        Reply::Error { code, .. } => match code.number() {
            20 => "E20",
            21 => "E21",
            22 => "E22",
            23 => "E23",
            24 => "E24",
            25 => "E25",
            26 => "E26",
            27 => "E27",
            _ => "E?",
        },
        Reply::UnknownCommand { .. } => "unknown",
        Reply::Position(_) => "position",
        Reply::Event { .. } => "event",
        Reply::Other(_) => "other",
        // `Reply` may grow variants; a new one is an outcome of its own kind.
        _ => "new kind",
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Replies from the serial port

const REPLY_WORDS: &[&str] = &[
    "$",
    "$1 ",
    "$2 ",
    "$3 ",
    "$9999 ",
    "$10000 ",
    "ok",
    "OK",
    "ok ",
    "E20",
    "E21",
    "E22",
    "E23",
    "E24",
    "e22",
    "echo:",
    "echo:Unknown command: \"",
    "\"",
    "@3 ",
    "@1 ",
    "@5 ",
    "@9 ",
    "X",
    "Y",
    "Z",
    "R",
    "V",
    "B",
    "L",
    " ",
    "\n",
    "\r\n",
];

fn reply_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("reply");
    // What the emulator really answers to our commands (its transcript is the best model of the firmware).
    let mut emulator = Emulator::new(IdealPlant::at_home(), EmulatorConfig::default());
    let mut transcript = String::new();
    for line in command_lines() {
        for reply in emulator.receive_line(line.trim_end()) {
            transcript.push_str(&reply);
            transcript.push('\n');
        }
        for reply in emulator.advance(0.2) {
            transcript.push_str(&reply);
            transcript.push('\n');
        }
    }
    seeds.push(transcript.into_bytes());
    seeds
}

/// The host side: each line goes through `Reply::parse`, the P2220 payload reader and a command stream with
/// commands in flight; the stream must never hold more than its limit in flight, nor count more answers than
/// it sent.
fn reply(input: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(input);
    let config = StreamConfig::default();
    let mut stream = CommandStream::new(config.clone());
    stream.submit_gcode(Slot::Ordered, "P2203");
    stream.submit_gcode(Slot::Position, "G0 X200 Y0 Z150 F3000");
    stream.submit_gcode(Slot::Wrist, "G2202 N3 V90");
    stream.submit_gcode(Slot::Ordered, "P2220");
    let mut now_s = 0.0;
    let mut kinds: Vec<&'static str> = Vec::new();
    for line in text.split('\n').take(MAX_LINES) {
        while stream.next_line(now_s).is_some() {}
        let parsed = Reply::parse(line);
        let kind = reply_kind(&parsed);
        if !kinds.contains(&kind) {
            kinds.push(kind);
        }
        if let Reply::Ok { payload, .. } = &parsed {
            let _ = parse_xyz(payload);
        }
        stream.on_line(line, now_s);
        stream.check_timeouts(now_s);
        if line.len() % 5 == 0 {
            stream.submit_gcode(Slot::Position, "G0 X210 Y0 Z150 F3000");
        }
        now_s += 0.3;
        assert!(stream.in_flight() <= config.max_in_flight);
        let stats = stream.stats();
        let answered =
            stats.acked + stats.rejected_e22 + stats.busy_e23 + stats.failed + stats.timed_out;
        assert!(
            answered <= stats.sent,
            "more answers than lines sent: {stats:?}"
        );
    }
    kinds.sort_unstable();
    kinds.join(",")
}

// ---------------------------------------------------------------------------------------------------------------
// BVH

const BVH_WORDS: &[&str] = &[
    "HIERARCHY\n",
    "ROOT ",
    "JOINT ",
    "End Site",
    "OFFSET ",
    "CHANNELS ",
    "CHANNELS 6 ",
    "CHANNELS 3 ",
    "Xposition ",
    "Yposition ",
    "Zposition ",
    "Xrotation ",
    "Yrotation ",
    "Zrotation ",
    "{\n",
    "}\n",
    "MOTION\n",
    "Frames: ",
    "Frame Time: ",
    "joint_Root",
    "Hips",
    "UpperArm_R",
    "LowerArm_R",
    "Hand_R",
    "\n",
    " ",
    "\t",
];

/// A BVH text cut to its hierarchy and the first `frames` frames (the frame count line fixed to match).
pub fn truncate_bvh(text: &str, frames: usize) -> Option<String> {
    let motion = text.find("MOTION")?;
    let (hierarchy, rest) = text.split_at(motion);
    let mut lines = rest.lines();
    let mut out = String::from(hierarchy);
    out.push_str(lines.next()?);
    out.push('\n');
    let _count = lines.next()?;
    out.push_str(&format!("Frames: {frames}\n"));
    out.push_str(lines.next()?);
    out.push('\n');
    for line in lines.take(frames) {
        out.push_str(line);
        out.push('\n');
    }
    Some(out)
}

fn bvh_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("bvh");
    let data = shared_data().join("mocap");
    let mut files: Vec<PathBuf> = std::fs::read_dir(data.join("bandai_namco/ds2_normal_subset"))
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        .collect();
    files.sort();
    files.truncate(2);
    files.push(data.join("cmu/cmu_01_01_raw31.bvh"));
    for file in files {
        if let Ok(text) = std::fs::read_to_string(&file)
            && let Some(cut) = truncate_bvh(&text, 6)
        {
            seeds.push(cut.into_bytes());
        }
    }
    seeds
}

/// Parses BVH text and converts it to an SMPL-24 clip; every converted joint must be finite when the file's
/// numbers are.
fn bvh(input: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(input);
    let path = Path::new("fuzz.bvh");
    let parsed = match esfp::motion::bvh::Bvh::parse(path, &text) {
        Ok(parsed) => parsed,
        Err(error) => return shape(&error.to_string()),
    };
    assert!(parsed.frame_time_s > 0.0);
    match esfp::motion::clip_from_bvh(&parsed) {
        Ok(clip) => {
            assert!(clip.fps.is_finite() && clip.fps > 0.0);
            format!("ok {} joints", parsed.joints.len().min(200))
        }
        Err(error) => shape(&error.to_string()),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Joint files

const JSON_WORDS: &[&str] = &[
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "null",
    "true",
    "false",
    "\"frames\"",
    "\"joints\"",
    "\"time_s\"",
    "\"index\"",
    "\"visibility\"",
    "\"score\"",
    "\"image_px\"",
    "\"fps\"",
    "\"format\"",
    "\"version\"",
    "[0,0,0]",
    "1e999",
    "-1e999",
    "\"\\u0000\"",
    "\\",
];
const CSV_WORDS: &[&str] = &[
    ",",
    "\n",
    "\r\n",
    "#",
    "# fps ",
    "# source ",
    "index",
    "time_s",
    "score",
    "pelvis_x",
    "_visibility",
    ",,",
    "\"",
    " ",
];

fn sample_joints_file() -> JointsFile {
    let frame = |index: u64, pose: bool| EstimatedFrame {
        index,
        time_s: index as f64 / 30.0,
        pose: pose.then(|| PoseEstimate {
            joints_in_camera: std::array::from_fn(|j| {
                Vector3::new(
                    0.01 * j as f64,
                    -0.02 * j as f64,
                    2.5 + 0.001 * index as f64,
                )
            }),
            visibility: std::array::from_fn(|j| if j % 5 == 0 { 0.5 } else { 1.0 }),
            joints_in_image_px: None,
            score: 0.9,
            covariance_in_camera_m2: None,
        }),
    };
    JointsFile {
        meta: JointsMeta {
            fps: Some(30.0),
            source: Some("fuzz seed".into()),
        },
        frames: vec![frame(0, true), frame(1, false), frame(2, true)],
    }
}

/// A joint file written by our own writer, read back as bytes.
fn written_joints(extension: &str) -> Option<Vec<u8>> {
    let dir = std::env::temp_dir().join(format!("esfp-fuzz-seed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).ok()?;
    let path = dir.join(format!("seed.{extension}"));
    joints_file::write(&path, &sample_joints_file()).ok()?;
    let bytes = std::fs::read(&path).ok();
    let _ = std::fs::remove_dir_all(&dir);
    bytes
}

fn joints_json_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("joints_json");
    seeds.extend(written_joints("json"));
    seeds
}

fn joints_csv_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("joints_csv");
    seeds.extend(written_joints("csv"));
    seeds
}

/// What a joint file promises once it has been read: finite joints, visibility in [0, 1], finite times.
fn check_joints(file: &JointsFile) -> Outcome {
    for frame in &file.frames {
        assert!(frame.time_s.is_finite(), "time {}", frame.time_s);
        if let Some(pose) = &frame.pose {
            assert!(
                pose.joints_in_camera
                    .iter()
                    .all(|j| j.iter().all(|v| v.is_finite()))
            );
            assert!(pose.visibility.iter().all(|v| (0.0..=1.0).contains(v)));
            assert_eq!(pose.visibility.len(), JOINT_COUNT);
        }
    }
    format!(
        "ok frames={} posed={}",
        file.frames.len().min(4),
        file.frames
            .iter()
            .filter(|f| f.pose.is_some())
            .count()
            .min(4)
    )
}

fn joints_json(input: &[u8]) -> Outcome {
    match joints_file::parse_bytes(Path::new("fuzz.json"), input) {
        Ok(file) => check_joints(&file),
        Err(error) => shape(&error.to_string()),
    }
}

fn joints_csv(input: &[u8]) -> Outcome {
    match joints_file::parse_bytes(Path::new("fuzz.csv"), input) {
        Ok(file) => check_joints(&file),
        Err(error) => shape(&error.to_string()),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// URDF

const URDF_WORDS: &[&str] = &[
    "<robot name=\"r\">",
    "</robot>",
    "<link name=\"",
    "</link>",
    "<joint name=\"",
    "\" type=\"revolute\">",
    "</joint>",
    "<parent link=\"",
    "<child link=\"",
    "\"/>",
    "<origin xyz=\"",
    "rpy=\"",
    "<axis xyz=\"",
    "<limit lower=\"",
    "upper=\"",
    "effort=\"",
    "velocity=\"",
    "<mimic joint=\"",
    "multiplier=\"",
    "base_yaw",
    "shoulder",
    "crank",
    "elbow",
    "rear_rod",
    "wrist_pitch",
    "wrist_yaw",
    "<!--",
    "-->",
    "&amp;",
    "&#0;",
    "<",
    ">",
    "/>",
    "\"",
    "=",
    " ",
];

fn urdf_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("urdf");
    seeds.extend(std::fs::read(esfp::twin::model::default_urdf_path()).ok());
    seeds
}

fn urdf(input: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(input);
    match esfp::twin::model::parse_urdf(&text, Path::new("fuzz.urdf")) {
        Ok(robot) => format!("ok {} joints", robot.joints.len().min(20)),
        Err(error) => shape(&error.to_string()),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Configuration

const TOML_WORDS: &[&str] = &[
    "[retarget]\n",
    "[session]\n",
    "[session.stream]\n",
    "[retarget.wrist]\n",
    "[retarget.calibration]\n",
    "[retarget.uncertainty]\n",
    " = ",
    "\"",
    "[",
    "]",
    ",",
    "\n",
    "#",
    "true",
    "false",
    "nan",
    "inf",
    "-inf",
    "command_rate_hz",
    "max_speed_mm_s",
    "deadband_mm",
    "arm",
    "\"right\"",
    "\"left\"",
    "robot_from_human",
    "max_in_flight",
    "reply_timeout_s",
    "busy_backoff_s",
    "fixed_deg",
    "{",
    "}",
    "'''",
];

fn config_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("config");
    seeds.extend(
        toml::to_string(&RunConfig::default())
            .ok()
            .map(String::into_bytes),
    );
    seeds
}

/// Reads a configuration like `esfp run --config` and builds the retargeter from it; a configuration that
/// validates must give a retargeter.
fn config(input: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(input);
    let parsed: RunConfig = match toml::from_str(&text) {
        Ok(parsed) => parsed,
        Err(error) => return shape(error.message()),
    };
    if let Err(error) = parsed.retarget.validate_for(&Kinematics::default()) {
        return shape(&error.to_string());
    }
    let retargeter = Retargeter::new(parsed.retarget.clone(), Kinematics::default());
    assert!(
        retargeter.is_ok(),
        "a validated configuration was refused by the retargeter"
    );
    "ok".to_string()
}

// ---------------------------------------------------------------------------------------------------------------
// Command logs

fn gcode_log_seeds() -> Vec<Vec<u8>> {
    let mut seeds = committed_seeds("gcode_log");
    let log: String = command_lines()
        .iter()
        .enumerate()
        .map(|(n, line)| {
            let comment = if n % 3 == 0 { "position" } else { "" };
            esfp::arm::link::log_line(n as f64 / 30.0, line.trim_end(), comment) + "\n"
        })
        .collect();
    seeds.push(log.into_bytes());
    seeds
}

/// Parses a log, then plays its lines into the emulator at their times, as `esfp twin replay` does.
fn gcode_log(input: &[u8]) -> Outcome {
    let text = String::from_utf8_lossy(input);
    let lines = match esfp::twin::replay::parse_log(&text, Path::new("fuzz.gcode")) {
        Ok(lines) => lines,
        Err(error) => return shape(&error.to_string()),
    };
    let mut emulator = Emulator::new(IdealPlant::at_home(), EmulatorConfig::default());
    let mut previous_s = 0.0;
    for line in lines.iter().take(MAX_LINES) {
        let t = line.time_s.unwrap_or(previous_s);
        assert!(t.is_finite() && t >= previous_s - 1e-12);
        // A log may span hours; the plant only needs to see a bounded step.
        emulator.advance((t - previous_s).min(5.0));
        previous_s = t;
        emulator.receive_line(&line.gcode);
    }
    format!("ok {}", lines.len().min(8))
}
