//! The arm's G-code, both ways: [`ArmCommand`] is the one place that turns a command into a line, and
//! [`Reply::parse`] turns anything the firmware prints into a typed [`Reply`] (never panicking on garbage).
//!
//! Request lines carry no `#n ` id here: whoever sends them adds it ([`ArmCommand::to_line`]).

use nalgebra::Vector3;

use super::kinematics::{EndEffector, JointAngles, Kinematics};

/// A stepper joint addressed by `G2202 N<0-2>` (the wrist servo is N3, see [`ArmCommand::Wrist`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArmJoint {
    /// The base rotation (B, firmware joint 0).
    Base,
    /// The lower arm (L, firmware joint 1).
    Lower,
    /// The upper arm (R, firmware joint 2).
    Upper,
}

impl ArmJoint {
    /// The joint's `N` value in `G2202`.
    pub fn firmware_index(self) -> u8 {
        match self {
            ArmJoint::Base => 0,
            ArmJoint::Lower => 1,
            ArmJoint::Upper => 2,
        }
    }
}

/// What `P2201`–`P2205` ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceInfo {
    /// `P2201`: the device name.
    Name,
    /// `P2202`: the hardware version.
    Hardware,
    /// `P2203`: the firmware version.
    Firmware,
    /// `P2204`: the API version.
    Api,
    /// `P2205`: the device's unique id.
    UniqueId,
}

impl DeviceInfo {
    /// The number of the `P` query that asks for this.
    pub fn query_code(self) -> u16 {
        match self {
            DeviceInfo::Name => 2201,
            DeviceInfo::Hardware => 2202,
            DeviceInfo::Firmware => 2203,
            DeviceInfo::Api => 2204,
            DeviceInfo::UniqueId => 2205,
        }
    }
}

/// One firmware command, typed. Coordinates in the robot frame (mm), angles in firmware degrees.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ArmCommand {
    /// `G0 X Y Z F`: straight-line move of the tool point.
    MoveTo {
        /// Where the tool point goes, robot frame, mm.
        target_mm: Vector3<f64>,
        /// The `F` word, mm/min (the firmware's planner runs it as F/60 deg/s along the joint path).
        feedrate_mm_per_min: f64,
    },
    /// `G2201 S R H F`: move given as stretch, base rotation and height.
    MoveToPolar {
        /// `S`: distance of the tool point from the base axis, mm.
        stretch_mm: f64,
        /// `R`: base rotation, degrees (90 = straight ahead along x).
        rotation_deg: f64,
        /// `H`: height of the tool point, mm.
        height_mm: f64,
        /// The `F` word, mm/min (the firmware's planner runs it as F/60 deg/s along the joint path).
        feedrate_mm_per_min: f64,
    },
    /// `G2204 X Y Z F`: move relative to the last commanded position.
    MoveRelative {
        /// Offset from the last commanded position, robot frame, mm.
        delta_mm: Vector3<f64>,
        /// The `F` word, mm/min (the firmware's planner runs it as F/60 deg/s along the joint path).
        feedrate_mm_per_min: f64,
    },
    /// `G2202 N<0-2> V F`: one stepper joint to an angle (feedrate in degrees per minute).
    Joint {
        /// The joint to move.
        joint: ArmJoint,
        /// `V`: the joint's target angle, firmware degrees.
        angle_deg: f64,
        /// `F`: speed along the joint path, degrees per minute.
        feedrate_deg_per_min: f64,
    },
    /// `G2202 N3 V`: the wrist servo, integer degrees 0–180 (90 = centred).
    Wrist {
        /// Servo angle, degrees; rounded to an integer when encoded.
        angle_deg: f64,
    },
    /// `G2203`: wait until motion ends.
    WaitForMotion,
    /// `G2004 P<ms>`.
    Dwell {
        /// How long to wait, ms.
        duration_ms: u32,
    },
    /// `M17`.
    Attach,
    /// `M2019`.
    Detach,
    /// `M2000`.
    QuickStop,
    /// `M2400 S<mode>`.
    SetMode(EndEffector),
    /// `M2120 V<s>`: report the position every `interval_s` seconds; 0 stops the reports.
    SetReporting {
        /// Seconds between reports; 0 turns them off.
        interval_s: f64,
    },
    /// `M2231 V0/1`.
    SetPump {
        /// `true` turns the pump on (V1), `false` off (V0).
        on: bool,
    },
    /// `M2232 V0/1`.
    SetGripper {
        /// `true` closes the gripper (V1), `false` opens it (V0).
        on: bool,
    },
    /// `M2200`: is the arm moving?
    QueryMoving,
    /// `M2222 X Y Z P0`: can the arm reach this point?
    QueryReachable {
        /// The point to test, robot frame, mm.
        target_mm: Vector3<f64>,
    },
    /// `M2220 X Y Z`: the firmware's inverse kinematics.
    SolveInverse {
        /// The tool point to solve for, robot frame, mm.
        target_mm: Vector3<f64>,
    },
    /// `M2221 B L R`: the firmware's forward kinematics.
    SolveForward {
        /// The joint angles to solve for (B, L, R).
        joints: JointAngles,
    },
    /// `P2200`: joint angles.
    QueryAngles,
    /// `P2220`: the last commanded position.
    QueryPosition,
    /// `P2201`–`P2205`.
    QueryDevice(DeviceInfo),
    /// `P2400`: the end-effector mode.
    QueryMode,
}

/// Why a command cannot be written as G-code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// A number of the command is NaN or infinite.
    #[error("{field} of {command} is not a finite number ({value})")]
    NotFinite {
        /// The command's G-code word, e.g. `G0`.
        command: &'static str,
        /// The parameter, e.g. `x` or `feedrate`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// A number of the command lies outside what the firmware takes.
    #[error("{field} of {command} is {value}, outside [{min}, {max}]")]
    OutOfRange {
        /// The command's G-code word, e.g. `G0`.
        command: &'static str,
        /// The parameter, e.g. `angle` or `feedrate`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// Smallest value allowed.
        min: f64,
        /// Largest value allowed.
        max: f64,
    },
}

impl ArmCommand {
    /// The servo's range, integer degrees.
    pub const WRIST_RANGE_DEG: (f64, f64) = (0.0, 180.0);

    /// The G-code line without id and without line end, e.g. `G0 X200 Y0 Z150 F3000`.
    pub fn to_gcode(&self) -> Result<String, EncodeError> {
        let name = self.gcode_name();
        let num = |field: &'static str, value: f64| -> Result<String, EncodeError> {
            number(value).ok_or(EncodeError::NotFinite {
                command: name,
                field,
                value,
            })
        };
        let feed = |field: &'static str, value: f64| -> Result<String, EncodeError> {
            if value.is_finite() && value <= 0.0 {
                return Err(EncodeError::OutOfRange {
                    command: name,
                    field,
                    value,
                    min: f64::MIN_POSITIVE,
                    max: f64::MAX,
                });
            }
            num(field, value)
        };
        let xyz = |target: &Vector3<f64>| -> Result<String, EncodeError> {
            Ok(format!(
                "X{} Y{} Z{}",
                num("x", target.x)?,
                num("y", target.y)?,
                num("z", target.z)?
            ))
        };
        Ok(match self {
            ArmCommand::MoveTo {
                target_mm,
                feedrate_mm_per_min,
            } => format!(
                "G0 {} F{}",
                xyz(target_mm)?,
                feed("feedrate", *feedrate_mm_per_min)?
            ),
            ArmCommand::MoveToPolar {
                stretch_mm,
                rotation_deg,
                height_mm,
                feedrate_mm_per_min,
            } => format!(
                "G2201 S{} R{} H{} F{}",
                num("stretch", *stretch_mm)?,
                num("rotation", *rotation_deg)?,
                num("height", *height_mm)?,
                feed("feedrate", *feedrate_mm_per_min)?
            ),
            ArmCommand::MoveRelative {
                delta_mm,
                feedrate_mm_per_min,
            } => format!(
                "G2204 {} F{}",
                xyz(delta_mm)?,
                feed("feedrate", *feedrate_mm_per_min)?
            ),
            ArmCommand::Joint {
                joint,
                angle_deg,
                feedrate_deg_per_min,
            } => format!(
                "G2202 N{} V{} F{}",
                joint.firmware_index(),
                num("angle", *angle_deg)?,
                feed("feedrate", *feedrate_deg_per_min)?
            ),
            ArmCommand::Wrist { angle_deg } => {
                let (min, max) = Self::WRIST_RANGE_DEG;
                let degrees = angle_deg.round();
                if !angle_deg.is_finite() {
                    num("angle", *angle_deg)?;
                }
                if !(min..=max).contains(&degrees) {
                    return Err(EncodeError::OutOfRange {
                        command: name,
                        field: "angle",
                        value: *angle_deg,
                        min,
                        max,
                    });
                }
                format!("G2202 N3 V{degrees:.0}")
            }
            ArmCommand::WaitForMotion => "G2203".to_owned(),
            ArmCommand::Dwell { duration_ms } => format!("G2004 P{duration_ms}"),
            ArmCommand::Attach => "M17".to_owned(),
            ArmCommand::Detach => "M2019".to_owned(),
            ArmCommand::QuickStop => "M2000".to_owned(),
            ArmCommand::SetMode(effector) => format!("M2400 S{}", effector.firmware_mode()),
            ArmCommand::SetReporting { interval_s } => {
                if interval_s.is_finite() && *interval_s < 0.0 {
                    return Err(EncodeError::OutOfRange {
                        command: name,
                        field: "interval",
                        value: *interval_s,
                        min: 0.0,
                        max: f64::MAX,
                    });
                }
                format!("M2120 V{}", num("interval", *interval_s)?)
            }
            ArmCommand::SetPump { on } => format!("M2231 V{}", u8::from(*on)),
            ArmCommand::SetGripper { on } => format!("M2232 V{}", u8::from(*on)),
            ArmCommand::QueryMoving => "M2200".to_owned(),
            ArmCommand::QueryReachable { target_mm } => format!("M2222 {} P0", xyz(target_mm)?),
            ArmCommand::SolveInverse { target_mm } => format!("M2220 {}", xyz(target_mm)?),
            ArmCommand::SolveForward { joints } => format!(
                "M2221 B{} L{} R{}",
                num("base", joints.base_deg)?,
                num("lower", joints.lower_deg)?,
                num("upper", joints.upper_deg)?
            ),
            ArmCommand::QueryAngles => "P2200".to_owned(),
            ArmCommand::QueryPosition => "P2220".to_owned(),
            ArmCommand::QueryDevice(info) => format!("P{}", info.query_code()),
            ArmCommand::QueryMode => "P2400".to_owned(),
        })
    }

    /// The line as sent: `#<id> <gcode>\n` (the SDK counts ids 1..9999), or without id.
    pub fn to_line(&self, id: Option<u32>) -> Result<String, EncodeError> {
        let gcode = self.to_gcode()?;
        Ok(match id {
            Some(id) => format!("#{id} {gcode}\n"),
            None => format!("{gcode}\n"),
        })
    }

    /// Commands that move the arm through the planner (the ones a stream may replace while they wait).
    pub fn is_motion(&self) -> bool {
        matches!(
            self,
            ArmCommand::MoveTo { .. }
                | ArmCommand::MoveToPolar { .. }
                | ArmCommand::MoveRelative { .. }
                | ArmCommand::Joint { .. }
        )
    }

    fn gcode_name(&self) -> &'static str {
        match self {
            ArmCommand::MoveTo { .. } => "G0",
            ArmCommand::MoveToPolar { .. } => "G2201",
            ArmCommand::MoveRelative { .. } => "G2204",
            ArmCommand::Joint { .. } | ArmCommand::Wrist { .. } => "G2202",
            ArmCommand::WaitForMotion => "G2203",
            ArmCommand::Dwell { .. } => "G2004",
            ArmCommand::Attach => "M17",
            ArmCommand::Detach => "M2019",
            ArmCommand::QuickStop => "M2000",
            ArmCommand::SetMode(_) => "M2400",
            ArmCommand::SetReporting { .. } => "M2120",
            ArmCommand::SetPump { .. } => "M2231",
            ArmCommand::SetGripper { .. } => "M2232",
            ArmCommand::QueryMoving => "M2200",
            ArmCommand::QueryReachable { .. } => "M2222",
            ArmCommand::SolveInverse { .. } => "M2220",
            ArmCommand::SolveForward { .. } => "M2221",
            ArmCommand::QueryAngles => "P2200",
            ArmCommand::QueryPosition => "P2220",
            ArmCommand::QueryDevice(_) => "P2201-P2205",
            ArmCommand::QueryMode => "P2400",
        }
    }
}

/// A number as the firmware reads it: at most [`Kinematics::GCODE_COORDINATE_DECIMALS`] decimals, no trailing
/// zeros, never `-0`.
pub fn number(value: f64) -> Option<String> {
    if !value.is_finite() {
        return None;
    }
    let decimals = Kinematics::GCODE_COORDINATE_DECIMALS as usize;
    let mut text = format!("{value:.decimals$}");
    if text.contains('.') {
        let trimmed = text.trim_end_matches('0').trim_end_matches('.').len();
        text.truncate(trimmed);
    }
    if text == "-0" {
        text = "0".to_owned();
    }
    Some(text)
}

/// The firmware's error codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorCode {
    /// E20 (v4).
    Unsupported,
    /// E21.
    BadParameters,
    /// E22: out of range or unreachable.
    Unreachable,
    /// E23: the command queue is full.
    BufferFull,
    /// E24.
    NoPower,
    /// E25.
    Failed,
    /// E26: routine unavailable (v3) / encoder (v4).
    Routine,
    /// E27 (v4).
    Enable,
    /// Any other code, by its number.
    Other(u16),
}

impl ErrorCode {
    /// The code for the number after `E` (numbers it does not know become [`ErrorCode::Other`]).
    pub fn from_number(code: u16) -> Self {
        match code {
            20 => ErrorCode::Unsupported,
            21 => ErrorCode::BadParameters,
            22 => ErrorCode::Unreachable,
            23 => ErrorCode::BufferFull,
            24 => ErrorCode::NoPower,
            25 => ErrorCode::Failed,
            26 => ErrorCode::Routine,
            27 => ErrorCode::Enable,
            other => ErrorCode::Other(other),
        }
    }

    /// The number after `E`.
    pub fn number(self) -> u16 {
        match self {
            ErrorCode::Unsupported => 20,
            ErrorCode::BadParameters => 21,
            ErrorCode::Unreachable => 22,
            ErrorCode::BufferFull => 23,
            ErrorCode::NoPower => 24,
            ErrorCode::Failed => 25,
            ErrorCode::Routine => 26,
            ErrorCode::Enable => 27,
            ErrorCode::Other(code) => code,
        }
    }

    /// Parses `E22` (any case).
    fn from_token(token: &str) -> Option<Self> {
        let digits = token.strip_prefix(['E', 'e'])?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        digits.parse().ok().map(Self::from_number)
    }
}

/// The `@3` position report: tool point (mm) and wrist servo angle (degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionReport {
    /// The tool point, robot frame, mm.
    pub position_mm: Vector3<f64>,
    /// The wrist servo angle, degrees (NaN when the report has no `R`).
    pub wrist_deg: f64,
}

/// One line printed by the firmware.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Reply {
    /// `$n ok <payload>` or `ok <payload>`.
    Ok {
        /// The `$n` id, if the line had one.
        id: Option<u32>,
        /// What follows `ok` (empty if nothing).
        payload: String,
    },
    /// `$n E22 …`, `E22 …`, or an `ok` whose payload starts with an error code (`ok E22`), which some firmware
    /// sends for an unreachable move and which is a rejection all the same (`via_ok` tells which form came).
    Error {
        /// The `$n` id, if the line had one.
        id: Option<u32>,
        /// The error code.
        code: ErrorCode,
        /// What follows the error code.
        payload: String,
        /// Whether the error came as `ok E..`.
        via_ok: bool,
    },
    /// `echo:Unknown command: "…"`; the firmware sends no `$` line after it.
    UnknownCommand {
        /// The command as the firmware echoed it, without the quotes.
        command: String,
    },
    /// `@3 X.. Y.. Z.. R..`.
    Position(PositionReport),
    /// Any other `@n …` report (buttons, power, limit switch, temperature, motion stopped).
    Event {
        /// The report number `n`.
        kind: u16,
        /// What follows `@n`.
        payload: String,
    },
    /// Anything else (start-up banners, noise), kept as text.
    Other(String),
}

impl Reply {
    /// Classifies one line (line end optional).
    pub fn parse(line: &str) -> Reply {
        let text = line.trim();
        if let Some(rest) = text.strip_prefix("echo:") {
            let rest = rest.trim_start();
            if let Some(quoted) = rest.strip_prefix("Unknown command:") {
                let command = quoted.trim().trim_matches('"').to_owned();
                return Reply::UnknownCommand { command };
            }
            return Reply::Other(text.to_owned());
        }
        if let Some(rest) = text.strip_prefix('@') {
            let (kind, payload) = split_word(rest);
            let Ok(kind) = kind.parse::<u16>() else {
                return Reply::Other(text.to_owned());
            };
            if kind == 3 {
                let fields = [
                    field(payload, 'X'),
                    field(payload, 'Y'),
                    field(payload, 'Z'),
                    field(payload, 'R'),
                ];
                if let [Some(x), Some(y), Some(z), wrist] = fields {
                    return Reply::Position(PositionReport {
                        position_mm: Vector3::new(x, y, z),
                        wrist_deg: wrist.unwrap_or(f64::NAN),
                    });
                }
                return Reply::Other(text.to_owned());
            }
            return Reply::Event {
                kind,
                payload: payload.to_owned(),
            };
        }
        let (id, body) = match text.strip_prefix('$') {
            Some(rest) => {
                let (number, body) = split_word(rest);
                match number.parse::<u32>() {
                    Ok(id) => (Some(id), body),
                    Err(_) => return Reply::Other(text.to_owned()),
                }
            }
            None => (None, text),
        };
        let (status, payload) = split_word(body);
        if status.eq_ignore_ascii_case("ok") {
            let (first, rest) = split_word(payload);
            if let Some(code) = ErrorCode::from_token(first) {
                return Reply::Error {
                    id,
                    code,
                    payload: rest.to_owned(),
                    via_ok: true,
                };
            }
            return Reply::Ok {
                id,
                payload: payload.to_owned(),
            };
        }
        if let Some(code) = ErrorCode::from_token(status) {
            return Reply::Error {
                id,
                code,
                payload: payload.to_owned(),
                via_ok: false,
            };
        }
        Reply::Other(text.to_owned())
    }

    /// The request id this reply answers, if any.
    pub fn id(&self) -> Option<u32> {
        match self {
            Reply::Ok { id, .. } | Reply::Error { id, .. } => *id,
            _ => None,
        }
    }
}

/// The value after `letter` in a payload like `X200.00 Y0 Z150` or `B90 L101 R7`; `None` if absent or not a number.
pub fn field(payload: &str, letter: char) -> Option<f64> {
    payload.split_whitespace().find_map(|word| {
        let mut chars = word.chars();
        (chars.next()? == letter)
            .then(|| chars.as_str().parse::<f64>().ok())
            .flatten()
    })
}

fn split_word(text: &str) -> (&str, &str) {
    let text = text.trim_start();
    match text.find(char::is_whitespace) {
        Some(end) => (&text[..end], text[end..].trim_start()),
        None => (text, ""),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_encode_as_firmware_gcode() {
        let home = ArmCommand::MoveTo {
            target_mm: Kinematics::HOME_MM,
            feedrate_mm_per_min: 3000.0,
        };
        assert_eq!(home.to_gcode().unwrap(), "G0 X200 Y0 Z150 F3000");
        assert_eq!(home.to_line(Some(7)).unwrap(), "#7 G0 X200 Y0 Z150 F3000\n");
        let odd = ArmCommand::MoveTo {
            target_mm: Vector3::new(-0.001, 12.345678, -3.1),
            feedrate_mm_per_min: 1500.25,
        };
        assert_eq!(odd.to_gcode().unwrap(), "G0 X0 Y12.35 Z-3.1 F1500.25");
        assert_eq!(
            ArmCommand::Wrist { angle_deg: 89.6 }.to_gcode().unwrap(),
            "G2202 N3 V90"
        );
        assert_eq!(
            ArmCommand::SetMode(EndEffector::Pen).to_gcode().unwrap(),
            "M2400 S3"
        );
        assert_eq!(
            ArmCommand::QueryReachable {
                target_mm: Vector3::new(1.0, 2.0, 3.0)
            }
            .to_gcode()
            .unwrap(),
            "M2222 X1 Y2 Z3 P0"
        );
        assert_eq!(
            ArmCommand::QueryDevice(DeviceInfo::Firmware)
                .to_gcode()
                .unwrap(),
            "P2203"
        );
    }

    #[test]
    fn invalid_commands_are_refused_before_sending() {
        let nan = ArmCommand::MoveTo {
            target_mm: Vector3::new(f64::NAN, 0.0, 0.0),
            feedrate_mm_per_min: 100.0,
        };
        assert!(matches!(
            nan.to_gcode(),
            Err(EncodeError::NotFinite { field: "x", .. })
        ));
        let stopped = ArmCommand::MoveTo {
            target_mm: Kinematics::HOME_MM,
            feedrate_mm_per_min: 0.0,
        };
        assert!(matches!(
            stopped.to_gcode(),
            Err(EncodeError::OutOfRange {
                field: "feedrate",
                ..
            })
        ));
        assert!(ArmCommand::Wrist { angle_deg: 181.0 }.to_gcode().is_err());
        assert!(
            ArmCommand::Wrist {
                angle_deg: f64::INFINITY
            }
            .to_gcode()
            .is_err()
        );
    }

    #[test]
    fn replies_parse_into_types() {
        assert_eq!(
            Reply::parse("$12 ok V3.2.1\n"),
            Reply::Ok {
                id: Some(12),
                payload: "V3.2.1".into()
            }
        );
        assert_eq!(
            Reply::parse("ok"),
            Reply::Ok {
                id: None,
                payload: String::new()
            }
        );
        assert_eq!(
            Reply::parse("$3 E22"),
            Reply::Error {
                id: Some(3),
                code: ErrorCode::Unreachable,
                payload: String::new(),
                via_ok: false
            }
        );
        assert_eq!(
            Reply::parse("$4 ok E22"),
            Reply::Error {
                id: Some(4),
                code: ErrorCode::Unreachable,
                payload: String::new(),
                via_ok: true
            }
        );
        // An SDK that upper-cases the reply must not lose the rejection.
        assert!(matches!(
            Reply::parse("$4 OK E22"),
            Reply::Error {
                code: ErrorCode::Unreachable,
                ..
            }
        ));
        assert_eq!(
            Reply::parse("echo:Unknown command: \"G9999 X1\""),
            Reply::UnknownCommand {
                command: "G9999 X1".into()
            }
        );
        assert_eq!(
            Reply::parse("@3 X200.00 Y0.00 Z150.00 R90.00"),
            Reply::Position(PositionReport {
                position_mm: Kinematics::HOME_MM,
                wrist_deg: 90.0
            })
        );
        assert_eq!(
            Reply::parse("@9 V0"),
            Reply::Event {
                kind: 9,
                payload: "V0".into()
            }
        );
        assert!(matches!(Reply::parse("$x ok"), Reply::Other(_)));
        assert!(matches!(Reply::parse("@3 X1 Yz"), Reply::Other(_)));
        assert!(matches!(Reply::parse(""), Reply::Other(_)));
        assert_eq!(field("B90.00 L101.04 R7.78", 'L'), Some(101.04));
    }
}
