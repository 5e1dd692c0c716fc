//! The safety gate: the one check every line passes before any [`Sink`](crate::arm::link::Sink) sees it.
//!
//! Sinks take a [`CheckedLine`], and [`SafetyGate::check`] is the only way to make one, so no feature (a new
//! command source, a log replayed into a port, a raw G-code body submitted to the stream) can reach the arm
//! without these invariants:
//! - **one command per line**: printable ASCII only, so no newline or control byte smuggles a second command
//!   past the check;
//! - **finite**: every number of a move parses and is finite, and a move names all of X, Y, Z and F;
//! - **reachable**: the target passes the firmware's own kinematics (joint limits and dead zone, for the current
//!   end-effector mode, which the gate follows through `M2400`), and the straight path from the last target passes
//!   the firmware's path test (`routine_valid`, else E26); a target with x < 0 (which the firmware would move to
//!   x = 0.01 and drive the arm far from it) is refused by the strict kinematics;
//! - **tool speed**: the feedrate, which the firmware reads as joint-space degrees per minute, moves the tool no
//!   faster than `max_speed_mm_s` along the step (the Jacobian of the firmware kinematics);
//! - **bounded step**: a move is either slow (feedrate ≤ `slow_feed_mm_min`, the homing moves) or short (no
//!   longer than `step_slack_mm` plus `max_speed_mm_s` × the time since the previous move), and never faster than
//!   `max_feed_mm_min`;
//! - **wrist in range**: `G2202 N3 V` is an integer-degree angle in 0–180.
//!
//! Motion the gate cannot check is refused: polar (`G2201`) and single-joint (`G2202 N0–2`) moves, relative
//! moves (`G2204`) before any absolute one, and commands it does not know. Nothing in ESFP sends those.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::arm::command::{ArmCommand, field};
use crate::arm::emulator::PlannerSettings;
use crate::arm::kinematics::{EndEffector, Kinematics};
use crate::config::OutOfRange;

/// The gate's limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyLimits {
    /// Fastest tool speed between consecutive moves, mm/s. Default 250 (the retargeter's default 200 with room).
    pub max_speed_mm_s: f64,
    /// Step allowed on top of the speed bound (rounding, a reply that delayed the previous line), mm. Default 10.
    pub step_slack_mm: f64,
    /// Moves at or below this feedrate may be of any length (homing, the return after a stop), mm/min.
    /// Default 2000 (the session's first move home).
    pub slow_feed_mm_min: f64,
    /// No move is faster than this, mm/min. Default 15000 (250 mm/s).
    pub max_feed_mm_min: f64,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        SafetyLimits {
            max_speed_mm_s: 250.0,
            step_slack_mm: 10.0,
            slow_feed_mm_min: 2000.0,
            max_feed_mm_min: 15_000.0,
        }
    }
}

impl SafetyLimits {
    /// Every setting in its range (the error names the key within `[session.safety]`); checked as written, before
    /// [`Self::cover_stream`] widens them.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        OutOfRange::check("max_speed_mm_s", self.max_speed_mm_s, 1.0, 2500.0).map_err(|error| {
            error.because(
                "the fastest retarget.max_speed_mm_s, 2000, with the quarter the gate adds to it",
            )
        })?;
        OutOfRange::check("step_slack_mm", self.step_slack_mm, 0.0, 100.0)?;
        // The firmware reads F as joint degrees per minute and caps every joint at its own speed limit.
        let firmware_max_feed =
            PlannerSettings::for_mode(EndEffector::Normal).max_axis_speed_deg_s * 60.0;
        OutOfRange::check(
            "max_feed_mm_min",
            self.max_feed_mm_min,
            1.0,
            firmware_max_feed,
        )
        .map_err(|error| error.because("the firmware's joint speed limit"))?;
        OutOfRange::check(
            "slow_feed_mm_min",
            self.slow_feed_mm_min,
            1.0,
            self.max_feed_mm_min,
        )
        .map_err(|error| error.because("at most max_feed_mm_min"))?;
        Ok(())
    }

    /// Widens the limits so that a stream at `max_speed_mm_s` with ticks of `tick_s` passes (with a quarter more
    /// for flow-control jitter); never narrows them.
    pub fn cover_stream(&mut self, max_speed_mm_s: f64, tick_s: f64) {
        if max_speed_mm_s.is_finite() && tick_s.is_finite() && max_speed_mm_s > 0.0 && tick_s > 0.0
        {
            let speed = max_speed_mm_s * 1.25;
            self.max_speed_mm_s = self.max_speed_mm_s.max(speed);
            self.step_slack_mm = self.step_slack_mm.max(speed * tick_s + 1.0);
            self.max_feed_mm_min = self.max_feed_mm_min.max(speed * 60.0);
        }
    }
}

/// Why the gate refused a line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SafetyViolation {
    /// The line holds a byte outside printable ASCII (a newline, a control byte).
    #[error("`{line}` contains byte 0x{byte:02x}; one line must be one printable command")]
    NotOneLine {
        /// The line, escaped.
        line: String,
        /// The first byte not allowed.
        byte: u8,
    },
    /// A coordinate or the feedrate of a move is missing or not a finite number.
    #[error("`{line}`: {field} is missing or not a finite number")]
    NotFinite {
        /// The line.
        line: String,
        /// The letter of the parameter (`X`, `Y`, `Z` or `F`).
        field: char,
    },
    /// The target is outside what the firmware accepts, or the straight path to it crosses the dead zone.
    #[error("`{line}`: target X{x} Y{y} Z{z} is not reachable ({reason})")]
    Unreachable {
        /// The line.
        line: String,
        /// Target x, robot frame, mm.
        x: f64,
        /// Target y, robot frame, mm.
        y: f64,
        /// Target z, robot frame, mm.
        z: f64,
        /// Why the kinematics refuse it.
        reason: String,
    },
    /// A fast move steps farther than the speed bound allows for the time since the previous move.
    #[error(
        "`{line}`: a step of {step_mm:.1} mm after {dt_s:.3} s exceeds the bound {allowed_mm:.1} mm at feedrate \
         {feed_mm_min} (moves longer than that must be slower than {slow_feed_mm_min} mm/min)"
    )]
    StepTooLong {
        /// The line.
        line: String,
        /// Distance from the last target passed, mm.
        step_mm: f64,
        /// Time since that target passed, s.
        dt_s: f64,
        /// The longest step allowed: the slack plus the speed limit times `dt_s`, mm.
        allowed_mm: f64,
        /// The line's feedrate, mm/min.
        feed_mm_min: f64,
        /// Feedrate at or below which a step of any length passes, mm/min.
        slow_feed_mm_min: f64,
    },
    /// The feedrate is not positive, or above the largest allowed.
    #[error("`{line}`: feedrate {feed_mm_min} mm/min is outside (0, {max_feed_mm_min}]")]
    TooFast {
        /// The line.
        line: String,
        /// The line's feedrate, mm/min.
        feed_mm_min: f64,
        /// The largest feedrate allowed, mm/min.
        max_feed_mm_min: f64,
    },
    /// At its feedrate the tool would move along the step faster than the speed limit.
    #[error(
        "`{line}`: at this feedrate the tool would move at {tool_speed_mm_s:.1} mm/s along the step, faster than \
         {max_speed_mm_s} mm/s"
    )]
    ToolTooFast {
        /// The line.
        line: String,
        /// Tool speed the feedrate gives along the step, mm/s.
        tool_speed_mm_s: f64,
        /// The speed limit, mm/s.
        max_speed_mm_s: f64,
    },
    /// `G2202 N3` with an angle that is not an integer in 0–180.
    #[error("`{line}`: wrist angle {angle} is not an integer in 0..=180")]
    WristOutOfRange {
        /// The line.
        line: String,
        /// The `V` value as written.
        angle: String,
    },
    /// A line the gate cannot check: a polar or single-joint move, a relative move before any absolute one, an
    /// unknown or empty command, or a command that cannot be encoded.
    #[error("`{line}`: {reason}")]
    Unchecked {
        /// The line (for a command that cannot be encoded, the command and the error).
        line: String,
        /// Why it cannot be checked.
        reason: &'static str,
    },
}

/// A line the gate let through; the only thing a sink writes. It cannot be built outside this module.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckedLine(String);

impl CheckedLine {
    /// The line's text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for CheckedLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Counters of the gate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SafetyStats {
    /// Lines let through.
    pub passed: u64,
    /// Lines refused.
    pub refused: u64,
}

/// The gate. It remembers the last move it passed (for the step bound and relative moves) and the end-effector
/// mode (for reachability).
#[derive(Debug, Clone)]
pub struct SafetyGate {
    limits: SafetyLimits,
    kinematics: Kinematics,
    last_move: Option<(f64, Vector3<f64>)>,
    stats: SafetyStats,
}

impl Default for SafetyGate {
    fn default() -> Self {
        SafetyGate::new(SafetyLimits::default())
    }
}

/// Commands that do not move the tool, by command word.
const NON_MOTION: &[&str] = &[
    "G2203", "G2004", "M17", "M2019", "M2000", "M2120", "M2200", "M2220", "M2221", "M2222",
    "M2231", "M2232", "P2200", "P2201", "P2202", "P2203", "P2204", "P2205", "P2220", "P2221",
    "P2400",
];

impl SafetyGate {
    /// A gate with these limits, for normal mode, no move passed yet.
    pub fn new(limits: SafetyLimits) -> Self {
        SafetyGate {
            limits,
            kinematics: Kinematics::new(EndEffector::Normal),
            last_move: None,
            stats: SafetyStats::default(),
        }
    }

    /// The limits it checks against.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// How many lines passed and how many were refused.
    pub fn stats(&self) -> SafetyStats {
        self.stats
    }

    /// The end-effector mode the gate checks for (it follows `M2400`).
    pub fn effector(&self) -> EndEffector {
        self.kinematics.effector
    }

    /// The last move target the gate passed, robot frame, mm.
    pub fn last_target_mm(&self) -> Option<Vector3<f64>> {
        self.last_move.map(|(_, target)| target)
    }

    /// Checks one line (`#id body` or a bare body, no newline) to be sent at time `t_s`.
    pub fn check(&mut self, t_s: f64, line: &str) -> Result<CheckedLine, SafetyViolation> {
        let outcome = self.check_inner(t_s, line);
        match &outcome {
            Ok(_) => self.stats.passed += 1,
            Err(_) => self.stats.refused += 1,
        }
        outcome
    }

    /// The line with its F lowered, where needed, so that the tool moves at most `tool_speed_mm_s` along the
    /// step it really makes (from the last target that passed): a stream that replaced waiting targets sends a
    /// longer step than the one its F was chosen for. Lines that are not absolute moves come back unchanged.
    pub fn bound_tool_speed(&self, line: &str, tool_speed_mm_s: f64) -> String {
        let body = strip_id(line);
        let mut words = body.split_whitespace();
        let (Some("G0" | "G1"), Some((_, last))) = (words.next(), self.last_move) else {
            return line.to_string();
        };
        let params = &body[2..];
        let (Some(x), Some(y), Some(z), Some(feed)) = (
            strict_field(params, 'X'),
            strict_field(params, 'Y'),
            strict_field(params, 'Z'),
            strict_field(params, 'F'),
        ) else {
            return line.to_string();
        };
        let target = Vector3::new(x, y, z);
        let bounded = self
            .kinematics
            .feedrate_for_tool_speed(&last, &target, tool_speed_mm_s);
        if !(bounded.is_finite() && bounded > 0.0 && bounded < feed) {
            return line.to_string();
        }
        let Some(feed_text) = crate::arm::command::number(bounded) else {
            return line.to_string();
        };
        let feed_word = format!("F{feed_text}");
        line.split_whitespace()
            .map(|w| {
                if w.starts_with('F') {
                    feed_word.as_str()
                } else {
                    w
                }
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Checks a typed command (the stream encodes it the same way before sending).
    pub fn check_command(
        &mut self,
        t_s: f64,
        command: &ArmCommand,
    ) -> Result<CheckedLine, SafetyViolation> {
        let gcode = command
            .to_gcode()
            .map_err(|error| SafetyViolation::Unchecked {
                line: format!("{command:?}: {error}"),
                reason: "the command cannot be encoded",
            })?;
        self.check(t_s, &gcode)
    }

    fn check_inner(&mut self, t_s: f64, line: &str) -> Result<CheckedLine, SafetyViolation> {
        if let Some(byte) = line.bytes().find(|b| !(b' '..=b'~').contains(b)) {
            return Err(SafetyViolation::NotOneLine {
                line: line.escape_default().to_string(),
                byte,
            });
        }
        let body = strip_id(line);
        // The firmware ignores what follows `;`.
        let body = body.split(';').next().unwrap_or("").trim();
        let (word, params) = body.split_once(' ').unwrap_or((body, ""));
        let word = word.to_ascii_uppercase();
        let refuse = |reason| SafetyViolation::Unchecked {
            line: line.to_string(),
            reason,
        };
        match word.as_str() {
            "" => Err(refuse("an empty command")),
            "G0" | "G1" => {
                let target = self.xyz(line, params)?;
                self.check_move(t_s, line, params, target)?;
                Ok(CheckedLine(line.to_string()))
            }
            "G2204" => {
                let delta = self.xyz(line, params)?;
                let Some((_, last)) = self.last_move else {
                    return Err(refuse(
                        "a relative move (G2204) before any absolute move cannot be checked",
                    ));
                };
                self.check_move(t_s, line, params, last + delta)?;
                Ok(CheckedLine(line.to_string()))
            }
            "G2202" => {
                let joint = field(params, 'N');
                if joint != Some(3.0) {
                    return Err(refuse(
                        "single-joint moves (G2202 N0-2) are not let through; send a G0 the gate can check",
                    ));
                }
                let value = params
                    .split_whitespace()
                    .find_map(|w| w.strip_prefix('V'))
                    .unwrap_or("");
                let in_range = value
                    .parse::<u16>()
                    .is_ok_and(|angle| f64::from(angle) <= ArmCommand::WRIST_RANGE_DEG.1);
                if !in_range {
                    return Err(SafetyViolation::WristOutOfRange {
                        line: line.to_string(),
                        angle: value.to_string(),
                    });
                }
                Ok(CheckedLine(line.to_string()))
            }
            "G2201" => Err(refuse(
                "polar moves (G2201) are not let through; send a G0 the gate can check",
            )),
            "M2400" => {
                let mode = field(params, 'S')
                    .filter(|m| m.fract() == 0.0 && (0.0..=255.0).contains(m))
                    .and_then(|m| EndEffector::from_firmware_mode(m as u8))
                    .ok_or_else(|| refuse("M2400 needs a known mode S0-S3"))?;
                self.kinematics = Kinematics::new(mode);
                Ok(CheckedLine(line.to_string()))
            }
            known if NON_MOTION.contains(&known) => Ok(CheckedLine(line.to_string())),
            _ => Err(refuse("a command the safety gate does not know")),
        }
    }

    fn xyz(&self, line: &str, params: &str) -> Result<Vector3<f64>, SafetyViolation> {
        let get = |letter: char| {
            strict_field(params, letter)
                .filter(|v| v.is_finite())
                .ok_or(SafetyViolation::NotFinite {
                    line: line.to_string(),
                    field: letter,
                })
        };
        Ok(Vector3::new(get('X')?, get('Y')?, get('Z')?))
    }

    fn check_move(
        &mut self,
        t_s: f64,
        line: &str,
        params: &str,
        target: Vector3<f64>,
    ) -> Result<(), SafetyViolation> {
        let feed = strict_field(params, 'F').filter(|v| v.is_finite()).ok_or(
            SafetyViolation::NotFinite {
                line: line.to_string(),
                field: 'F',
            },
        )?;
        if !(feed > 0.0 && feed <= self.limits.max_feed_mm_min) {
            return Err(SafetyViolation::TooFast {
                line: line.to_string(),
                feed_mm_min: feed,
                max_feed_mm_min: self.limits.max_feed_mm_min,
            });
        }
        if let Err(reason) = self.kinematics.inverse(&target) {
            return Err(SafetyViolation::Unreachable {
                line: line.to_string(),
                x: target.x,
                y: target.y,
                z: target.z,
                reason: reason.to_string(),
            });
        }
        if let Some((_, last)) = self.last_move {
            if !self.kinematics.path_clears_dead_zone(&last, &target) {
                return Err(SafetyViolation::Unreachable {
                    line: line.to_string(),
                    x: target.x,
                    y: target.y,
                    z: target.z,
                    reason: "the straight path from the last target crosses the dead zone"
                        .to_string(),
                });
            }
            // F is the firmware's joint-space speed; what it means for the tool depends on where the arm is.
            let tool_speed_mm_s = self.kinematics.tool_speed_at_feedrate(&last, &target, feed);
            if tool_speed_mm_s > self.limits.max_speed_mm_s {
                return Err(SafetyViolation::ToolTooFast {
                    line: line.to_string(),
                    tool_speed_mm_s,
                    max_speed_mm_s: self.limits.max_speed_mm_s,
                });
            }
        }
        if let Some((last_t, last)) = self.last_move {
            let dt_s = if t_s.is_finite() {
                (t_s - last_t).max(0.0)
            } else {
                0.0
            };
            let step_mm = (target - last).norm();
            let allowed_mm = self.limits.step_slack_mm + self.limits.max_speed_mm_s * dt_s;
            if step_mm > allowed_mm && feed > self.limits.slow_feed_mm_min {
                return Err(SafetyViolation::StepTooLong {
                    line: line.to_string(),
                    step_mm,
                    dt_s,
                    allowed_mm,
                    feed_mm_min: feed,
                    slow_feed_mm_min: self.limits.slow_feed_mm_min,
                });
            }
        }
        self.last_move = Some((if t_s.is_finite() { t_s } else { 0.0 }, target));
        Ok(())
    }
}

/// The body of `#12 G0 ...` (the line itself when it carries no id).
fn strip_id(line: &str) -> &str {
    let line = line.trim();
    match line.strip_prefix('#') {
        Some(rest) => rest.split_once(' ').map_or("", |(_, body)| body),
        None => line,
    }
}

/// The value after `letter`, but `None` when the letter appears twice (which value would the firmware take?).
fn strict_field(params: &str, letter: char) -> Option<f64> {
    let count = params
        .split_whitespace()
        .filter(|w| w.starts_with(letter))
        .count();
    if count != 1 {
        return None;
    }
    field(params, letter)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate() -> SafetyGate {
        SafetyGate::default()
    }

    #[test]
    fn queries_and_checked_moves_pass() {
        let mut gate = gate();
        for line in [
            "#1 P2203",
            "#2 M2400 S0",
            "#3 M17",
            "#4 G2202 N3 V90",
            "M2000",
        ] {
            assert!(gate.check(0.0, line).is_ok(), "{line}");
        }
        assert_eq!(
            gate.check(0.0, "#5 G0 X200 Y0 Z150 F2000")
                .unwrap()
                .as_str(),
            "#5 G0 X200 Y0 Z150 F2000"
        );
        // One tick at 30 Hz, 6 mm at F3000: a normal streamed step (the tool at about 3.5 mm per joint degree).
        assert!(gate.check(1.0 / 30.0, "#6 G0 X206 Y0 Z150 F3000").is_ok());
        // The same F read as joint degrees per minute is far too fast for the tool.
        assert!(matches!(
            gate.check(2.0 / 30.0, "#7 G0 X212 Y0 Z150 F10800"),
            Err(SafetyViolation::ToolTooFast { .. })
        ));
        gate.check(3.0 / 30.0, "#8 M2000").unwrap();
        assert_eq!(gate.stats().passed, 8);
    }

    #[test]
    fn unreachable_non_finite_and_malformed_moves_are_refused() {
        let mut gate = gate();
        for line in [
            "G0 X900 Y0 Z0 F1000",
            "G0 X0 Y0 Z150 F1000",
            "G0 XNaN Y0 Z150 F1000",
            "G0 Xinf Y0 Z150 F1000",
            "G0 X200 Y0 F1000",
            "G0 X200 Y0 Z150",
            "G0 X200 X300 Y0 Z150 F1000",
            "G0 X200 Y0 Z150 F0",
            "G0 X200 Y0 Z150 F-5",
            "G0 X200 Y0 Z150 F100000",
        ] {
            assert!(gate.check(0.0, line).is_err(), "{line} passed");
        }
        assert_eq!(gate.stats().refused, 10);
        assert_eq!(gate.last_target_mm(), None);
    }

    #[test]
    fn a_long_fast_step_is_refused_but_a_slow_one_passes() {
        let mut gate = gate();
        gate.check(0.0, "G0 X200 Y0 Z150 F2000").unwrap();
        let jump = gate.check(0.01, "G0 X250 Y-100 Z80 F3000");
        assert!(
            matches!(jump, Err(SafetyViolation::StepTooLong { .. })),
            "{jump:?}"
        );
        // The refused jump did not move the reference.
        assert_eq!(gate.last_target_mm(), Some(Vector3::new(200.0, 0.0, 150.0)));
        assert!(gate.check(0.02, "G0 X250 Y-100 Z80 F1000").is_ok());
        // After enough time a fast move may cover the distance.
        assert!(gate.check(2.0, "G0 X200 Y0 Z150 F3000").is_ok());
    }

    #[test]
    fn wrist_outside_the_servo_range_is_refused() {
        let mut gate = gate();
        for line in [
            "G2202 N3 V181",
            "G2202 N3 V-1",
            "G2202 N3 V90.5",
            "G2202 N3",
            "G2202 N3 Vnan",
        ] {
            assert!(
                matches!(
                    gate.check(0.0, line),
                    Err(SafetyViolation::WristOutOfRange { .. })
                ),
                "{line}"
            );
        }
        assert!(gate.check(0.0, "G2202 N3 V0").is_ok());
        assert!(gate.check(0.0, "G2202 N3 V180").is_ok());
    }

    #[test]
    fn a_smuggled_second_line_and_unknown_or_unchecked_motion_are_refused() {
        let mut gate = gate();
        for line in [
            "#1 P2203\nG0 X900 Y0 Z0 F9999",
            "G0 X200 Y0 Z150 F1000\r",
            "#2 G9999 X1",
            "G2201 S200 R90 H150 F1000",
            "G2202 N1 V90 F100",
            "G2204 X1 Y0 Z0 F100",
            "",
            "#3",
        ] {
            assert!(gate.check(0.0, line).is_err(), "{line:?} passed");
        }
        gate.check(0.0, "G0 X200 Y0 Z150 F1000").unwrap();
        assert!(gate.check(0.1, "G2204 X5 Y0 Z0 F1000").is_ok());
        assert_eq!(gate.last_target_mm(), Some(Vector3::new(205.0, 0.0, 150.0)));
        assert!(gate.check(0.2, "G2204 X500 Y0 Z0 F1000").is_err());
    }

    #[test]
    fn reachability_follows_the_end_effector_mode() {
        let mut gate = gate();
        let low = "G0 X200 Y0 Z-110 F1000";
        let normal = gate.check(0.0, low).is_ok();
        let kinematics = Kinematics::new(EndEffector::Normal);
        assert_eq!(
            normal,
            kinematics.is_reachable(&Vector3::new(200.0, 0.0, -110.0))
        );
        gate.check(0.0, "M2400 S3").unwrap();
        let pen = Kinematics::new(EndEffector::Pen);
        assert_eq!(
            gate.check(10.0, low).is_ok(),
            pen.is_reachable(&Vector3::new(200.0, 0.0, -110.0))
        );
        assert!(gate.check(0.0, "M2400 S9").is_err());
    }

    #[test]
    fn widening_for_a_stream_never_narrows() {
        let mut limits = SafetyLimits::default();
        limits.cover_stream(400.0, 1.0 / 30.0);
        assert_eq!(limits.max_speed_mm_s, 500.0);
        assert!(limits.max_feed_mm_min >= 30_000.0);
        let before = limits.clone();
        limits.cover_stream(10.0, 1.0 / 60.0);
        assert_eq!(limits, before);
        limits.cover_stream(f64::NAN, 0.1);
        assert_eq!(limits, before);
    }
}
