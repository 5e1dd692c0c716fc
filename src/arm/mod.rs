//! The uArm Swift Pro as the firmware (v3.2) sees it: its kinematics (the single source of truth for the arm's
//! geometry), the G-code it speaks, an emulator of it that drives any [`emulator::Plant`], and the command stream
//! that talks to the emulator or the real arm with the firmware's flow control.
//!
//! # The firmware's clock (SwiftProForArduino v3.2, what the host plans around)
//!
//! The numbers live where the emulator models them ([`emulator::planner::PlannerSettings`],
//! [`emulator::SEGMENTS_PER_SECOND`], [`emulator::EmulatorConfig::queue_capacity`]); what they mean for the host:
//! - **Segments per move.** A G0/G1 of Cartesian length d at F is cut into max(1, ⌊100·d/(F/60)⌋) segments
//!   (Marlin_main.cpp `line_to_destination`), each end solved by the firmware's inverse kinematics, each one block
//!   of the planner. A segment is therefore F/6000 mm of tool travel whatever the move's length; a segment whose
//!   IK fails is skipped.
//! - **F is joint-space.** The planner's axes are the three motor angles, so F/60 is degrees per second along
//!   the joint path (acceleration 200 deg/s², jerk 5 in normal mode). Near home one degree is 3–4 mm of tool
//!   travel: the host picks F from the joint-space rate along each step ([`Kinematics::feedrate_for_tool_speed`])
//!   so that a tool speed in mm/s means that speed on the arm.
//! - **The 12-block look-ahead caps streamed speed.** The planner holds 12 blocks and plans the last to end at
//!   rest, so the tool never goes faster than it can brake within the 11 blocks ahead. With segments of F/6000 mm
//!   and F chosen for tool speed v this gives v ≤ 2·a·11/100 = **44 mm/s** in normal mode (5.5 mm/s in the
//!   laser/printing/pen modes), whatever the arm's pose
//!   ([`emulator::planner::PlannerSettings::streamed_tool_speed_cap_mm_s`]). A long single move is bound the
//!   same way (`G0 X250 Y160 Z40 F3000` from home: 1.7 s at F alone, about 2.7 s with the look-ahead). The
//!   retargeter therefore keeps its commands to min(`max_speed_mm_s`, that cap) and moves its targets at that
//!   speed / 1.25, the headroom the planner needs to finish each step within its tick instead of falling behind.
//! - **Queue and read-stop.** The command queue holds 4 lines; the head line runs to completion (a move: until
//!   its last segment is in the planner, which may mean waiting for the arm), and while the queue is full the
//!   firmware stops reading the port (no E23 is ever sent; a line that overflows the 128-byte serial buffer is
//!   lost). A move's `ok` therefore comes when the motion ahead of it has nearly run.
//! - **Stop latency.** `M2000` is queued like any line and runs in order, behind what is queued. The host keeps
//!   at most `stream.max_in_flight` (3) lines out, so the stop waits for a free slot and then behind at most two
//!   lines, each a streamed step of about one command tick:
//!   [`stream::StreamConfig::stop_latency_bound_s`] = `max_in_flight` × the longest streamed line's motion, and
//!   the run reports what the twin measured (`stop_latency_ms`: the longest any line waited in the firmware's
//!   queue while streaming, or the stop's own wait).
//! - **Replies.** An unreachable target is answered `$n ok E22 unreachable`, a straight path through the dead zone
//!   (`routine_valid`) `$n ok E26 unreachable`: both are rejections the stream counts and goes on after. A
//!   target with x < 0.01 passes the dead-zone test on its true reach and is then solved at x = 0.01
//!   (`G0 X-200 Y0 Z150` drives the arm to B 90, L 9.95, R 116.19): the safety gate refuses x < 0, and single-joint
//!   moves (`G2202 N0–N2`, which the firmware does not limit-check) altogether.

pub mod command;
pub mod emulator;
pub mod kinematics;
pub mod link;
pub mod safety;
pub mod session;
pub mod soak;
pub mod stream;

pub use command::{ArmCommand, ErrorCode, Reply};
pub use emulator::{Emulator, EmulatorConfig, IdealPlant, Plant};
pub use kinematics::{EndEffector, JointAngles, Kinematics, ReachError};
