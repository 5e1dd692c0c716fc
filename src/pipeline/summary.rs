//! What a run reports: the summary `esfp run --json` writes, the tracking samples and tick reports it is computed
//! from, and the one place its means and percentiles are taken.

use nalgebra::Vector3;
use serde::Serialize;

use crate::arm::session::{ArmIdentity, EndReason, SessionError, StopReport};
use crate::pipeline::HumanFrame;
use crate::retarget::{RetargetStats, Tick};
use crate::twin::replay::ReplayReport;

/// The run summary (`esfp run --json`). Field meanings:
/// - `commands`: lines the retargeter produced for the arm (moves and wrist), sent or superseded;
/// - `clipped`: ticks whose mapped wrist was outside the firmware's reachable set and was projected onto it;
/// - `rejected_e22`: moves the device refused as unreachable (should be 0: every target is projected first);
/// - `reach_violations`, `max_reach_error_mm`: from the twin's replay check of the command log when the caller
///   runs it ([`RunSummary::apply_twin_check`]: moves not reached within 2 mm after their nominal end plus settle
///   time, streamed moves that a newer one took over excepted); until then, the tracking samples below;
/// - `tracking_*`: the twin's tool versus the last move target, sampled during the run one tick after each move
///   was sent (its nominal duration), a sample beyond `reach_tolerance_mm` counting as a violation;
/// - `latency_ms_*`: measured per frame on the wall clock, from the moment the frame was available (grabbed,
///   its presentation time reached under `--realtime`, or read from a file) to the moment the first command
///   computed from it was written to the sink, the smoother's look-ahead wait included. On the simulated clock
///   (`clock = "simulated"`, offline) this is the compute latency of a run going as fast as the CPU allows;
/// - `fps`: frames processed per second of wall time (`frames / total_wall_s`), for every input;
/// - `wall_s`: wall time of the stream (source start to the last tick; start-up homing, the final stop and the
///   twin check excluded); `total_wall_s`: the whole run from the source's start to the summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunSummary {
    /// Frames that reached the command loop (live: those not dropped).
    pub frames: u64,
    /// Frames with a pose among them.
    pub frames_with_pose: u64,
    /// Frames processed per second of wall time (`frames / total_wall_s`).
    pub fps: f64,
    /// Lines the retargeter produced for the arm (moves and wrist), sent or superseded.
    pub commands: u64,
    /// Ticks whose mapped wrist was outside the reachable set and was projected onto it.
    pub clipped: u64,
    /// Moves the device refused as unreachable (E22).
    pub rejected_e22: u64,
    /// Moves not reached (the twin's check), or until it runs tracking samples beyond the tolerance (see above).
    pub reach_violations: u64,
    /// Largest reach error, mm.
    pub max_reach_error_mm: f64,
    /// Median frame latency, ms.
    pub latency_ms_p50: f64,
    /// 95th percentile of the frame latency, ms.
    pub latency_ms_p95: f64,
    /// Command ticks, and the share of ticks with a pose that were clipped.
    pub ticks: u64,
    /// Share of the ticks with a pose that were clipped, 0 to 1.
    pub clipped_share: f64,
    /// Ticks on which the smoother's covariance of the arm joints slowed the arm (`retarget.uncertainty`), not held.
    pub uncertain_slowed: u64,
    /// Ticks on which that covariance held the arm where it was.
    pub uncertain_held: u64,
    /// Moves the twin's replay check judged (the others were superseded by newer targets), when it ran.
    pub reach_checked: Option<u64>,
    /// Tool-to-target distance one tick after each move, mm: mean, 95th percentile, largest; and the samples.
    pub tracking_error_mm_mean: f64,
    /// 95th percentile of the tracking error, mm.
    pub tracking_error_mm_p95: f64,
    /// Largest tracking error, mm.
    pub tracking_error_mm_max: f64,
    /// Tracking samples taken.
    pub tracking_samples: u64,
    /// Tool versus the mapped wrist (what the person asked for) one tick after each move, over the ticks whose
    /// mapped wrist was reachable, mm: mean, 95th percentile; this includes the speed limit's lag.
    pub follow_error_mm_mean: f64,
    /// 95th percentile of the follow error, mm.
    pub follow_error_mm_p95: f64,
    /// Follow samples taken (ticks whose mapped wrist was reachable).
    pub follow_samples: u64,
    /// Command ticks per second, Hz (`retarget.command_rate_hz`).
    pub command_rate_hz: f64,
    /// Motion seconds per run second (1 unless `playback = "fit"` slowed the motion down).
    pub playback_speed: f64,
    /// How long the motion waited on its first frame while the arm came from home, s.
    pub lead_in_s: f64,
    /// How the run ended.
    pub end: EndReason,
    /// The device the session streamed to, in words (`twin`, `serial /dev/ttyACM0`).
    pub device: String,
    /// Lines written to the device.
    pub lines_sent: u64,
    /// The commands the device refused (E22), at most the first 20, as sent.
    pub rejected_commands: Vec<String>,
    /// Wall-clock ticks that were skipped because the run fell behind (always 0 offline).
    pub ticks_skipped: u64,
    /// Targets that a newer one replaced before they were sent.
    pub superseded: u64,
    /// Lines the device did not answer within the reply timeout.
    pub timed_out: u64,
    /// Busy replies (E23: the device's buffer was full), after which the stream backed off.
    pub busy_e23: u64,
    /// Lines the device echoed as unknown commands.
    pub unknown_command: u64,
    /// E22 counted by the twin when it mirrors a real arm.
    pub twin_rejected_e22: Option<u64>,
    /// What the safe stop at the end of the run did.
    pub stop: StopReport,
    /// What the arm said about itself at the start.
    pub identity: ArmIdentity,
    /// `clipped_fraction`, `wrist_tool_correlation` (per axis), `amplitude_gain_mean`, `visited_volume_fraction`:
    /// see `retarget::metrics`.
    #[serde(flatten)]
    pub mapping: crate::retarget::metrics::MappingSummary,
    /// `wall` (live: camera, `--realtime`, `--real`) or `simulated` (offline: as fast as the CPU allows).
    pub clock: RunClock,
    /// Largest frame latency, ms.
    pub latency_ms_max: f64,
    /// Frames with a latency sample (those whose first command was written).
    pub latency_samples: u64,
    /// The smoother's look-ahead, frames (`None` for one that needs the whole stream), and in ms at `source_fps`.
    pub lookahead_frames: Option<u64>,
    /// The smoother's look-ahead at `source_fps`, ms (0 when it needs the whole stream).
    pub lookahead_ms: f64,
    /// The estimator's compute time per frame (frames with a pose; 0 for inputs that are not estimated), ms:
    /// the part of `latency_ms_*` beyond the look-ahead that the model itself takes.
    pub estimate_ms_p50: f64,
    /// 95th percentile of the estimator's compute time per frame, ms.
    pub estimate_ms_p95: f64,
    /// The source's nominal frame rate (30 when it states none), frames per second.
    pub source_fps: f64,
    /// The smoother's name, or `none`.
    pub smoother: String,
    /// Live sources: frames a newer one replaced before the estimator got to them.
    pub frames_dropped: u64,
    /// Commands produced while the source was still delivering (before its end).
    pub commands_while_live: u64,
    /// Wall time of the stream, s (see above).
    pub wall_s: f64,
    /// Wall time of the whole run, s (see above).
    pub total_wall_s: f64,
    /// Live safety: stalls (no new frame for `live.stall_ms`), seconds held in them, whether one ended the run
    /// (slow stop and home), returns home because nobody was in the picture, and the source's failure if any.
    pub source_stalls: u64,
    /// Time held in stalls, s.
    pub stall_held_s: f64,
    /// Whether a stall ended the run.
    pub stall_stopped: bool,
    /// Returns home because nobody was in the picture.
    pub lost_person_homes: u64,
    /// The source's failure in words, if it failed.
    pub source_failure: Option<String>,
    /// Moves the device refused for their path through the dead zone (E26).
    pub rejected_e26: u64,
    /// Fastest tool speed on the twin's tool site, mm/s (`Session::twin_max_tool_speed_mm_s`).
    pub max_tool_speed_mm_s: Option<f64>,
    /// Quick-stop latency measured in the twin, ms (`Session::stop_latency_ms`).
    pub stop_latency_ms: Option<f64>,
    /// The bound the flow control keeps it under, ms (`session.stream.max_stop_latency_s`).
    pub stop_latency_bound_ms: f64,
}

/// Which clock a run went on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunClock {
    /// Simulated time (offline, as fast as the CPU allows).
    #[default]
    Simulated,
    /// The wall clock (live: camera, `--realtime`, `--real`).
    Wall,
}

impl RunSummary {
    /// Fills the tracking and follow numbers from the run's samples; a tracking error beyond `tolerance_mm`
    /// counts as a reach violation (until the twin's replay check replaces them).
    pub fn add_tracking(&mut self, tracking: &[TrackingSample], tolerance_mm: f64) {
        let errors: Vec<f64> = tracking.iter().map(TrackingSample::error_mm).collect();
        let error = Spread::of(&errors);
        self.tracking_samples = error.count;
        self.tracking_error_mm_mean = error.mean;
        self.tracking_error_mm_p95 = error.p95;
        self.tracking_error_mm_max = error.max;
        let follow: Vec<f64> = tracking
            .iter()
            .filter_map(|s| s.follow_error_mm())
            .collect();
        let follow = Spread::of(&follow);
        self.follow_samples = follow.count;
        self.follow_error_mm_mean = follow.mean;
        self.follow_error_mm_p95 = follow.p95;
        self.reach_violations = errors.iter().filter(|e| **e > tolerance_mm).count() as u64;
        self.max_reach_error_mm = error.max;
    }

    /// Takes the reach numbers from the twin's replay check of the command log (one definition for both
    /// commands). The tracking numbers stay as measured during the run.
    pub fn apply_twin_check(&mut self, report: &ReplayReport) {
        self.reach_violations = report.reach_violations;
        self.max_reach_error_mm = report.max_reach_error_mm;
        self.reach_checked = Some(report.reach_checked);
    }
}

/// One tracking sample: where the twin's tool was one tick after a move was sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingSample {
    /// Pipeline time of the sample since the run started, s.
    pub t_s: f64,
    /// The move's target, robot frame, mm.
    pub target_in_robot_mm: Vector3<f64>,
    /// The twin's tool, robot frame, mm.
    pub tool_in_robot_mm: Vector3<f64>,
    /// The mapped wrist of the tick that sent the move, when it was reachable (not clipped): what the person
    /// asked for, before the speed limit.
    pub mapped_in_robot_mm: Option<Vector3<f64>>,
}

impl TrackingSample {
    /// Distance from the tool to the move's target, mm.
    pub fn error_mm(&self) -> f64 {
        (self.tool_in_robot_mm - self.target_in_robot_mm).norm()
    }

    /// Distance from the tool to the reachable mapped wrist, mm (includes the lag the speed limit causes).
    pub fn follow_error_mm(&self) -> Option<f64> {
        self.mapped_in_robot_mm
            .map(|mapped| (self.tool_in_robot_mm - mapped).norm())
    }
}

/// What one command tick saw and did, handed to an observer (a recording) when one is attached; built only then.
#[derive(Debug, Clone)]
pub struct TickReport {
    /// The tick's number, from 0.
    pub tick: u64,
    /// Pipeline time of the tick since the run started, s.
    pub t_s: f64,
    /// The motion frame this tick took, and that frame when it had a pose.
    pub frame_index: usize,
    /// The frame's pose, human frame (`None` where it had none).
    pub frame: Option<HumanFrame>,
    /// What the retargeter computed this tick.
    pub retarget: Tick,
    /// The move target sent this tick, robot frame, mm.
    pub move_in_robot_mm: Option<Vector3<f64>>,
    /// The twin's tool at the start of the tick, robot frame, mm.
    pub tool_in_robot_mm: Option<Vector3<f64>>,
    /// The tracking sample taken at the start of this tick (the previous tick's move versus the tool), if any.
    pub tracking: Option<TrackingSample>,
    /// Moves the device refused as unreachable (E22) among this tick's replies.
    pub rejected_e22: u32,
    /// Command latencies acknowledged during this tick, ms.
    pub latencies_ms: Vec<f64>,
    /// Wall time the tick spent retargeting, submitting and pumping the device, s.
    pub work_s: f64,
}

/// The keys every run summary (`--json`) has, for every input kind.
pub const SUMMARY_KEYS: [&str; 17] = [
    "frames",
    "frames_with_pose",
    "fps",
    "commands",
    "clipped",
    "rejected_e22",
    "reach_violations",
    "max_reach_error_mm",
    "latency_ms_p50",
    "latency_ms_p95",
    "latency_ms_max",
    "lookahead_frames",
    "frames_dropped",
    "commands_while_live",
    "wall_s",
    "clock",
    "smoother",
];

/// Everything a run produced.
#[derive(Debug)]
pub struct RunOutcome {
    /// The run summary.
    pub summary: RunSummary,
    /// The tracking samples, in time order.
    pub tracking: Vec<TrackingSample>,
    /// The retargeter's counters over the run.
    pub retarget: RetargetStats,
    /// The error that ended the run early, if one did (the summary's `end` says it in words).
    pub error: Option<SessionError>,
}

/// Mean, median, 95th percentile (nearest rank) and largest of a set of values: every such triple in a summary
/// is taken here. All zero for no values.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Spread {
    /// How many values.
    pub count: u64,
    /// Their mean.
    pub mean: f64,
    /// Their median (nearest rank).
    pub p50: f64,
    /// Their 95th percentile (nearest rank).
    pub p95: f64,
    /// The largest.
    pub max: f64,
}

impl Spread {
    /// The spread of `values` (in any order; non-finite values sort last).
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Spread::default();
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Spread {
            count: sorted.len() as u64,
            mean: sorted.iter().sum::<f64>() / sorted.len() as f64,
            p50: percentile(&sorted, 0.5),
            p95: percentile(&sorted, 0.95),
            max: sorted.last().copied().unwrap_or(0.0),
        }
    }
}

/// Nearest-rank percentile of sorted values (0 when empty).
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len());
    sorted.get(rank - 1).copied().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_nearest_rank() {
        assert_eq!(percentile(&[], 0.5), 0.0);
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.0);
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 0.95), 4.0);
    }

    #[test]
    fn a_spread_sorts_its_values_and_is_zero_when_empty() {
        assert_eq!(Spread::of(&[]), Spread::default());
        let spread = Spread::of(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!(spread.count, 4);
        assert_eq!(spread.mean, 2.5);
        assert_eq!(spread.p50, 2.0);
        assert_eq!(spread.p95, 4.0);
        assert_eq!(spread.max, 4.0);
    }
}
