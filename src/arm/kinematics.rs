//! The uArm Swift Pro's geometry exactly as its v3.2 firmware computes it: forward and inverse kinematics, joint
//! limits, the inner dead zone, and the projection of any point onto the set of targets the firmware accepts.
//!
//! Everything that needs the arm's geometry (the twin, the emulator, the retargeter) calls this module; the numbers
//! come from `shared/design/UARM.md`.
//!
//! Frames and units: the robot frame has its origin on the base plane under the base axis, x forward (B = 90°),
//! z up, lengths in mm. Joint angles are the firmware's B (base), L (lower arm), R (upper arm), in degrees.
//!
//! Reachability is decided in the *arm plane*: the half-plane at base angle B, with coordinates
//! `(stretch, flange height)` where stretch = √(x²+y²) and flange height = z + height offset of the end effector.
//! The firmware's dead zone and both arm joints only depend on these two numbers, so the reachable set is a
//! planar region swept over B ∈ [0°, 180°]. Its boundary consists of circular arcs (each joint limit fixes one
//! joint or the elbow angle, which moves the flange on a circle; both dead-zone branches are circles) and one
//! short horizontal step where the dead zone switches branch; the projection uses that to be exact.

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// The firmware's three stepper angles, in degrees: B (base), L (lower arm), R (upper arm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointAngles {
    /// B: base rotation, degrees (90° points along +x).
    pub base_deg: f64,
    /// L: the lower arm's angle above the horizontal, degrees.
    pub lower_deg: f64,
    /// R: the upper arm's angle below the horizontal, degrees.
    pub upper_deg: f64,
}

impl JointAngles {
    /// Angles from B, L and R, degrees.
    pub const fn new(base_deg: f64, lower_deg: f64, upper_deg: f64) -> Self {
        Self {
            base_deg,
            lower_deg,
            upper_deg,
        }
    }

    /// Whether all three angles are finite numbers.
    pub fn is_finite(&self) -> bool {
        self.base_deg.is_finite() && self.lower_deg.is_finite() && self.upper_deg.is_finite()
    }
}

/// The firmware's end-effector modes (`M2400 S0..3`); each moves the tool point by a height and a front offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndEffector {
    /// Suction cup or gripper (firmware mode 0).
    #[default]
    Normal,
    /// Laser (firmware mode 1).
    Laser,
    /// 3D-printing head (firmware mode 2).
    Printing3d,
    /// Pen (firmware mode 3).
    Pen,
}

impl EndEffector {
    /// The four modes, in firmware-mode order.
    pub const ALL: [EndEffector; 4] = [
        EndEffector::Normal,
        EndEffector::Laser,
        EndEffector::Printing3d,
        EndEffector::Pen,
    ];

    /// How far the tool point lies below the flange pivot, mm.
    pub fn height_offset_mm(self) -> f64 {
        match self {
            EndEffector::Normal => 74.55,
            EndEffector::Laser => 51.04,
            EndEffector::Printing3d => 74.43,
            EndEffector::Pen => 74.43,
        }
    }

    /// How far the tool point lies in front of the flange pivot, mm.
    pub fn front_offset_mm(self) -> f64 {
        match self {
            EndEffector::Normal => 56.65,
            EndEffector::Laser => 64.4,
            EndEffector::Printing3d => 56.5,
            EndEffector::Pen => 69.5,
        }
    }

    /// The `S` value of `M2400`.
    pub fn firmware_mode(self) -> u8 {
        match self {
            EndEffector::Normal => 0,
            EndEffector::Laser => 1,
            EndEffector::Printing3d => 2,
            EndEffector::Pen => 3,
        }
    }

    /// The mode for an `M2400` `S` value; `None` for a value the firmware does not know.
    pub fn from_firmware_mode(mode: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.firmware_mode() == mode)
    }
}

/// Why the firmware would refuse a target or a joint configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ReachError {
    /// A joint angle, or L + R, lies outside its limits.
    #[error("joint {joint} at {position:.3}° is outside its limits [{min}°, {max}°]")]
    OutOfLimit {
        /// Which limit: `base`, `lower`, `upper` or `lower+upper`.
        joint: &'static str,
        /// The angle, degrees.
        position: f64,
        /// Lower limit, degrees.
        min: f64,
        /// Upper limit, degrees.
        max: f64,
    },
    /// The target lies in the inner dead zone around the base.
    #[error(
        "target is inside the inner dead zone: reach beyond the front offset {reach_mm:.2} mm < {radius_mm:.2} mm"
    )]
    DeadZone {
        /// The target's stretch beyond the end effector's front offset, mm.
        reach_mm: f64,
        /// The dead zone's radius at the target's flange height, mm.
        radius_mm: f64,
    },
    /// The two arm links cannot span the distance to the target.
    #[error(
        "no arm configuration reaches ({x:.2}, {y:.2}, {z:.2}) mm: it is beyond the arm's length"
    )]
    NoSolution {
        /// Target x, mm.
        x: f64,
        /// Target y, mm.
        y: f64,
        /// Target z, mm.
        z: f64,
    },
    /// A coordinate or angle is NaN or infinite.
    #[error("target or joint angle is not a finite number")]
    NotFinite,
}

/// The firmware kinematics for one end-effector mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Kinematics {
    /// The end-effector mode whose offsets apply.
    pub effector: EndEffector,
}

/// A point in the arm plane: stretch (mm from the base axis) and flange height (tool z + height offset, mm).
type PlanePoint = Vector2<f64>;

impl Kinematics {
    /// Height of the shoulder (lower-arm) axis above the base plane (v3.2 firmware; v4 uses 107.4).
    pub const SHOULDER_HEIGHT_MM: f64 = 106.6;
    /// Forward offset of the shoulder axis from the base axis.
    pub const SHOULDER_FORWARD_MM: f64 = 13.2;
    /// Length of the lower arm, shoulder axis to elbow axis, mm.
    pub const LOWER_ARM_MM: f64 = 142.07;
    /// Length of the upper arm, elbow axis to flange pivot, mm.
    pub const UPPER_ARM_MM: f64 = 158.81;

    /// Limits of B, degrees.
    pub const BASE_LIMITS_DEG: (f64, f64) = (0.0, 180.0);
    /// Limits of L, degrees.
    pub const LOWER_LIMITS_DEG: (f64, f64) = (0.0, 135.6);
    /// Limits of R, degrees.
    pub const UPPER_LIMITS_DEG: (f64, f64) = (0.0, 119.9);
    /// Limits on L + R: the elbow can neither fold nor straighten completely.
    pub const LOWER_PLUS_UPPER_LIMITS_DEG: (f64, f64) = (29.0, 170.0);

    /// Where `reset` sends the arm (`G0 X200 Y0 Z150`).
    pub const HOME_MM: Vector3<f64> = Vector3::new(200.0, 0.0, 150.0);

    /// Flange height at which the dead zone switches from its lower to its upper circle.
    pub const DEAD_ZONE_BRANCH_HEIGHT_MM: f64 = 111.70;
    const DEAD_ZONE_UPPER_RADIUS_MM: f64 = 158.8;
    const DEAD_ZONE_UPPER_CENTER_HEIGHT_MM: f64 = 215.87;
    const DEAD_ZONE_UPPER_SHIFT_MM: f64 = 77.76;
    const DEAD_ZONE_LOWER_RADIUS_MM: f64 = 225.0;
    const DEAD_ZONE_LOWER_CENTER_HEIGHT_MM: f64 = -20.88;
    const DEAD_ZONE_LOWER_SHIFT_MM: f64 = 141.95;

    /// Decimals the G-code encoder writes for coordinates; projected points stay reachable after that rounding.
    pub const GCODE_COORDINATE_DECIMALS: i32 = 2;

    /// Rounding in the angle computations must not turn a limit into a rejection.
    const LIMIT_TOLERANCE_DEG: f64 = 1e-9;
    /// The projection aims at a set shrunk by these margins, so that its answer is reachable despite rounding.
    const PROJECTION_MARGIN_DEG: f64 = 0.02;
    const PROJECTION_MARGIN_MM: f64 = 0.03;

    /// Spacing and most pieces of the samples along a step at which the joint-space rate is measured.
    const SPEED_SAMPLE_STEP_MM: f64 = 1.0;
    const SPEED_SAMPLES_MAX: f64 = 64.0;

    /// The kinematics of `effector`'s mode.
    pub const fn new(effector: EndEffector) -> Self {
        Self { effector }
    }

    /// The tool point (mm, robot frame) for the given joint angles. Limits are not checked.
    pub fn forward(&self, joints: &JointAngles) -> Vector3<f64> {
        let plane = self.plane_forward(joints.lower_deg, joints.upper_deg);
        self.point_at(joints.base_deg, plane)
    }

    /// The joint angles for a tool point, with the firmware's checks: joint limits, then the inner dead zone.
    pub fn inverse(&self, target_mm: &Vector3<f64>) -> Result<JointAngles, ReachError> {
        let joints = self.inverse_unchecked(target_mm)?;
        self.check_limits(&joints)?;
        self.check_dead_zone(target_mm)?;
        Ok(joints)
    }

    /// The firmware's inverse kinematics without the limit and dead-zone checks; fails only for non-finite
    /// targets and points the two arm links cannot span.
    pub fn inverse_unchecked(&self, target_mm: &Vector3<f64>) -> Result<JointAngles, ReachError> {
        if !target_mm.iter().all(|v| v.is_finite()) {
            return Err(ReachError::NotFinite);
        }
        // Adding +0.0 turns −0.0 (which a G-code line like "X-0.00" produces) into +0.0, so that a point on the
        // −y axis gets B = 180°, not −180°.
        let base_deg = (target_mm.x + 0.0).atan2(-target_mm.y).to_degrees();
        let plane = self.plane_of(target_mm);
        let (lower_deg, upper_deg) = self.plane_inverse(plane).ok_or(ReachError::NoSolution {
            x: target_mm.x,
            y: target_mm.y,
            z: target_mm.z,
        })?;
        Ok(JointAngles {
            base_deg,
            lower_deg,
            upper_deg,
        })
    }

    /// The firmware's joint-limit check alone: B, L, R and L + R each within its limits.
    pub fn check_limits(&self, joints: &JointAngles) -> Result<(), ReachError> {
        if !joints.is_finite() {
            return Err(ReachError::NotFinite);
        }
        let checks = [
            ("base", joints.base_deg, Self::BASE_LIMITS_DEG),
            ("lower", joints.lower_deg, Self::LOWER_LIMITS_DEG),
            ("upper", joints.upper_deg, Self::UPPER_LIMITS_DEG),
            (
                "lower+upper",
                joints.lower_deg + joints.upper_deg,
                Self::LOWER_PLUS_UPPER_LIMITS_DEG,
            ),
        ];
        for (joint, position, (min, max)) in checks {
            if position < min - Self::LIMIT_TOLERANCE_DEG
                || position > max + Self::LIMIT_TOLERANCE_DEG
            {
                return Err(ReachError::OutOfLimit {
                    joint,
                    position,
                    min,
                    max,
                });
            }
        }
        Ok(())
    }

    /// The firmware's inner dead-zone check alone (the zone around the base where the tool would hit the arm).
    pub fn check_dead_zone(&self, target_mm: &Vector3<f64>) -> Result<(), ReachError> {
        if !target_mm.iter().all(|v| v.is_finite()) {
            return Err(ReachError::NotFinite);
        }
        let plane = self.plane_of(target_mm);
        match self.dead_zone_radius(plane.y, 0.0) {
            Some(radius_mm) if plane.x - self.effector.front_offset_mm() < radius_mm => {
                Err(ReachError::DeadZone {
                    reach_mm: plane.x - self.effector.front_offset_mm(),
                    radius_mm,
                })
            }
            _ => Ok(()),
        }
    }

    /// Whether the firmware accepts this target (`M2222` answers V1, a G0 to it is not rejected with E22).
    pub fn is_reachable(&self, target_mm: &Vector3<f64>) -> bool {
        self.inverse(target_mm).is_ok()
    }

    /// The reachable point nearest to `target_mm` (the target itself when it is reachable).
    ///
    /// The answer is always reachable, also after the G-code encoder rounds it to
    /// [`Self::GCODE_COORDINATE_DECIMALS`] decimals, and lies within about 0.1 mm of the true nearest point: it is
    /// the nearest point of the reachable set shrunk by 0.02° per joint limit and 0.03 mm of dead zone.
    /// A target with a non-finite coordinate has no nearest point; it maps to [`Self::HOME_MM`].
    pub fn project_to_reachable(&self, target_mm: &Vector3<f64>) -> Vector3<f64> {
        if !target_mm.iter().all(|v| v.is_finite()) {
            return Self::HOME_MM;
        }
        if self.is_robustly_reachable(target_mm) {
            return *target_mm;
        }
        // The nearest base angle is the target's own if it lies in [0°, 180°], else the nearer end; the target then
        // projects into that arm plane and the rest is a planar problem.
        let stretch = target_mm.x.hypot(target_mm.y);
        let (base_deg, stretch_in_plane) = if stretch < 1e-9 {
            (90.0, 0.0)
        } else {
            let azimuth_deg = target_mm.x.atan2(-target_mm.y).to_degrees();
            if (0.0..=180.0).contains(&azimuth_deg) {
                (azimuth_deg, stretch)
            } else if azimuth_deg >= -90.0 {
                (0.0, stretch * azimuth_deg.to_radians().cos())
            } else {
                (180.0, stretch * (180.0 + azimuth_deg).to_radians().cos())
            }
        };
        let target_in_plane = PlanePoint::new(
            stretch_in_plane,
            target_mm.z + self.effector.height_offset_mm(),
        );
        let mut candidates = self.projection_candidates(&target_in_plane);
        candidates.sort_by(|a, b| {
            (a - target_in_plane)
                .norm_squared()
                .total_cmp(&(b - target_in_plane).norm_squared())
        });
        candidates
            .into_iter()
            .map(|plane| self.point_at(base_deg, plane))
            .find(|point| self.is_robustly_reachable(point))
            .or_else(|| self.nearest_on_joint_grid(base_deg, &target_in_plane))
            .unwrap_or(Self::HOME_MM)
    }

    /// What the firmware's own `inverse_kinematics()` (Marlin_main.cpp) computes, quirks included: the dead zone
    /// is tested on the target's true reach, *then* a target with x < 0.01 has x set to 0.01 (so `X-200 Y0 Z150`
    /// passes and is solved at a stretch of 0.01 mm), the base angle comes from atan(x/y) per half-plane, the
    /// stretch from x / sin B, the arm plane from φ = atan(ζ/ρ) (not atan2), then the joint limits. This is what
    /// the arm does with a line; [`Self::inverse`] is the strict check the host uses before it sends one.
    pub fn firmware_inverse(&self, target_mm: &Vector3<f64>) -> Result<JointAngles, ReachError> {
        if !target_mm.iter().all(|v| v.is_finite()) {
            return Err(ReachError::NotFinite);
        }
        self.check_dead_zone(target_mm)?;
        let x = target_mm.x.max(0.01);
        let y = target_mm.y;
        let base_deg = if y == 0.0 {
            90.0
        } else if y < 0.0 {
            -(x / y).atan().to_degrees()
        } else {
            180.0 - (x / y).atan().to_degrees()
        };
        let stretch = x / base_deg.to_radians().sin();
        let flange_height = target_mm.z + self.effector.height_offset_mm();
        let rho = (stretch - Self::SHOULDER_FORWARD_MM - self.effector.front_offset_mm())
            / Self::LOWER_ARM_MM;
        let zeta = (flange_height - Self::SHOULDER_HEIGHT_MM) / Self::LOWER_ARM_MM;
        let phi = (zeta / rho).atan();
        let distance = rho.hypot(zeta);
        let k = Self::UPPER_ARM_MM / Self::LOWER_ARM_MM;
        let upper_deg = (((distance * distance + k * k - 1.0) / (2.0 * k * distance)).acos() - phi)
            .to_degrees();
        let lower_deg =
            (((distance * distance + 1.0 - k * k) / (2.0 * distance)).acos() + phi).to_degrees();
        let joints = JointAngles::new(base_deg, lower_deg, upper_deg);
        if !joints.is_finite() {
            return Err(ReachError::NoSolution {
                x: target_mm.x,
                y: target_mm.y,
                z: target_mm.z,
            });
        }
        self.check_limits(&joints)?;
        Ok(joints)
    }

    /// The firmware's `routine_valid()` (Marlin_main.cpp, called by `gcode_G0_G1` after the target's own
    /// check): whether the straight x-y path from `from_mm` to `to_mm` stays out of the circle about the base axis
    /// whose radius is the dead zone's at the larger of the two flange heights (without the front offset). A
    /// `false` is answered `E26`.
    pub fn path_clears_dead_zone(&self, from_mm: &Vector3<f64>, to_mm: &Vector3<f64>) -> bool {
        let (x1, y1, x2, y2) = (from_mm.x, from_mm.y, to_mm.x, to_mm.y);
        let length = (y2 - y1).hypot(x1 - x2);
        let distance = if length != 0.0 {
            ((x2 * y1) - (x1 * y2)).abs() / length
        } else {
            1000.0
        };
        let heights = [
            from_mm.z + self.effector.height_offset_mm(),
            to_mm.z + self.effector.height_offset_mm(),
        ];
        let (low, high) = (heights[0].min(heights[1]), heights[0].max(heights[1]));
        let top = Self::DEAD_ZONE_UPPER_CENTER_HEIGHT_MM;
        let mut radius: f64 = if low < top && high >= top {
            Self::DEAD_ZONE_UPPER_RADIUS_MM - Self::DEAD_ZONE_UPPER_SHIFT_MM
        } else {
            0.0
        };
        for height in heights {
            if let Some(r) = self.dead_zone_radius(height, 0.0) {
                radius = radius.max(r);
            }
        }
        // Anything but a clear "closer than the radius" (NaN included) is outside.
        if distance.partial_cmp(&radius) != Some(std::cmp::Ordering::Less) {
            return true;
        }
        let a = (x2 - x1).powi(2) + (y2 - y1).powi(2);
        let b = 2.0 * ((x2 - x1) * x1 + (y2 - y1) * y1);
        let c = x1 * x1 + y1 * y1 - radius * radius;
        let delta = b * b - 4.0 * a * c;
        if delta > 0.0 {
            let u1 = (-b + delta.sqrt()) / (2.0 * a);
            let u2 = (-b - delta.sqrt()) / (2.0 * a);
            return !(0.0..=1.0).contains(&u1) || !(0.0..=1.0).contains(&u2);
        }
        true
    }

    /// The largest tool travel per degree of joint-space travel (mm/deg, the joint norm being √(ΔB²+ΔL²+ΔR²) as
    /// the firmware's planner measures a block) anywhere along the straight move `from_mm` → `to_mm`; `None` if
    /// the points are not solvable or the move is empty. The firmware's planner runs F/60 deg/s along the joint
    /// path, so the tool then moves at most F/60 × this.
    pub fn tool_mm_per_joint_deg(
        &self,
        from_mm: &Vector3<f64>,
        to_mm: &Vector3<f64>,
    ) -> Option<f64> {
        let distance = (to_mm - from_mm).norm();
        if distance.is_nan() || distance <= 1e-9 {
            return None;
        }
        // Sub-steps of about 1 mm resolve how the ratio changes along the path (the arm's Jacobian varies over
        // tens of millimetres); a short step is solved at its ends and midpoints.
        let pieces = (distance / Self::SPEED_SAMPLE_STEP_MM)
            .ceil()
            .clamp(2.0, Self::SPEED_SAMPLES_MAX);
        let pieces = pieces as usize;
        let mut previous = self.inverse_unchecked(from_mm).ok()?;
        let mut worst: f64 = 0.0;
        for k in 1..=pieces {
            let point = from_mm + (to_mm - from_mm) * (k as f64 / pieces as f64);
            let joints = self.inverse_unchecked(&point).ok()?;
            let joint_deg = (joints.base_deg - previous.base_deg)
                .hypot(joints.lower_deg - previous.lower_deg)
                .hypot(joints.upper_deg - previous.upper_deg);
            let tool_mm = distance / pieces as f64;
            if joint_deg > 1e-12 {
                worst = worst.max(tool_mm / joint_deg);
            }
            previous = joints;
        }
        (worst > 0.0 && worst.is_finite()).then_some(worst)
    }

    /// The joint-space distance between the solutions at two points, degrees (√(ΔB²+ΔL²+ΔR²), the length the
    /// firmware's planner gives a block); `None` where either has no solution.
    pub fn joint_distance_deg(&self, from_mm: &Vector3<f64>, to_mm: &Vector3<f64>) -> Option<f64> {
        let a = self.inverse_unchecked(from_mm).ok()?;
        let b = self.inverse_unchecked(to_mm).ok()?;
        Some(
            (b.base_deg - a.base_deg)
                .hypot(b.lower_deg - a.lower_deg)
                .hypot(b.upper_deg - a.upper_deg),
        )
    }

    /// The G-code F for a straight move `from_mm` → `to_mm` whose tool moves at most `tool_speed_mm_s`: the
    /// firmware reads F (nominally mm/min) as degrees per minute along the joint-space path, so F is chosen from
    /// the joint-space rate along the step ([`Self::tool_mm_per_joint_deg`]). An empty or unsolvable step gets
    /// the Cartesian reading, F = 60 × speed.
    pub fn feedrate_for_tool_speed(
        &self,
        from_mm: &Vector3<f64>,
        to_mm: &Vector3<f64>,
        tool_speed_mm_s: f64,
    ) -> f64 {
        match self.tool_mm_per_joint_deg(from_mm, to_mm) {
            Some(mm_per_deg) => 60.0 * tool_speed_mm_s / mm_per_deg,
            None => 60.0 * tool_speed_mm_s,
        }
    }

    /// The fastest tool speed, mm/s, of a straight move `from_mm` → `to_mm` at G-code feedrate `feed` (the
    /// inverse of [`Self::feedrate_for_tool_speed`]); 0 for an empty move.
    pub fn tool_speed_at_feedrate(
        &self,
        from_mm: &Vector3<f64>,
        to_mm: &Vector3<f64>,
        feed: f64,
    ) -> f64 {
        self.tool_mm_per_joint_deg(from_mm, to_mm)
            .map_or(0.0, |mm_per_deg| feed / 60.0 * mm_per_deg)
    }

    /// The inner dead zone's radius (reach beyond the front offset) at a flange height, for a zone grown by
    /// `grow_mm`; `None` where the firmware's square root has no real value, which it treats as no zone.
    fn dead_zone_radius(&self, flange_height_mm: f64, grow_mm: f64) -> Option<f64> {
        let (radius, center_height, shift) = if flange_height_mm > Self::DEAD_ZONE_BRANCH_HEIGHT_MM
        {
            (
                Self::DEAD_ZONE_UPPER_RADIUS_MM,
                Self::DEAD_ZONE_UPPER_CENTER_HEIGHT_MM,
                Self::DEAD_ZONE_UPPER_SHIFT_MM,
            )
        } else {
            (
                Self::DEAD_ZONE_LOWER_RADIUS_MM,
                Self::DEAD_ZONE_LOWER_CENTER_HEIGHT_MM,
                Self::DEAD_ZONE_LOWER_SHIFT_MM,
            )
        };
        let squared = radius * radius - (flange_height_mm - center_height).powi(2);
        (squared >= 0.0).then(|| squared.sqrt() - shift + grow_mm)
    }

    fn shoulder_in_plane(&self) -> PlanePoint {
        PlanePoint::new(
            Self::SHOULDER_FORWARD_MM + self.effector.front_offset_mm(),
            Self::SHOULDER_HEIGHT_MM,
        )
    }

    fn plane_forward(&self, lower_deg: f64, upper_deg: f64) -> PlanePoint {
        let (lower, upper) = (lower_deg.to_radians(), upper_deg.to_radians());
        self.shoulder_in_plane()
            + PlanePoint::new(
                Self::LOWER_ARM_MM * lower.cos() + Self::UPPER_ARM_MM * upper.cos(),
                Self::LOWER_ARM_MM * lower.sin() - Self::UPPER_ARM_MM * upper.sin(),
            )
    }

    /// The firmware's two-link solution, in units of the lower arm. The firmware writes φ = atan(ζ/ρ); atan2 is
    /// the same wherever ρ > 0, and ρ ≤ 0 only occurs deep inside the dead zone.
    fn plane_inverse(&self, plane: PlanePoint) -> Option<(f64, f64)> {
        let relative = (plane - self.shoulder_in_plane()) / Self::LOWER_ARM_MM;
        let distance = relative.norm();
        if distance.is_nan() || distance <= 0.0 {
            return None;
        }
        let phi = relative.y.atan2(relative.x);
        let k = Self::UPPER_ARM_MM / Self::LOWER_ARM_MM;
        let upper_cos = (distance * distance + k * k - 1.0) / (2.0 * k * distance);
        let lower_cos = (distance * distance + 1.0 - k * k) / (2.0 * distance);
        if !(-1.0..=1.0).contains(&upper_cos) || !(-1.0..=1.0).contains(&lower_cos) {
            return None;
        }
        Some((
            (lower_cos.acos() + phi).to_degrees(),
            (upper_cos.acos() - phi).to_degrees(),
        ))
    }

    fn plane_of(&self, target_mm: &Vector3<f64>) -> PlanePoint {
        PlanePoint::new(
            target_mm.x.hypot(target_mm.y),
            target_mm.z + self.effector.height_offset_mm(),
        )
    }

    fn point_at(&self, base_deg: f64, plane: PlanePoint) -> Vector3<f64> {
        let base = base_deg.to_radians();
        Vector3::new(
            plane.x * base.sin(),
            -plane.x * base.cos(),
            plane.y - self.effector.height_offset_mm(),
        )
    }

    fn is_robustly_reachable(&self, point: &Vector3<f64>) -> bool {
        let scale = 10f64.powi(Self::GCODE_COORDINATE_DECIMALS);
        let rounded = point.map(|v| (v * scale).round() / scale);
        self.is_reachable(point) && self.is_reachable(&rounded)
    }

    /// Points of the arm plane among which the nearest point of the shrunk reachable region to `target` is
    /// certain to be: on every boundary circle the two points in line with the target, every arc's end points,
    /// and every intersection of two boundary curves. Some are not in the region; the caller filters them.
    fn projection_candidates(&self, target: &PlanePoint) -> Vec<PlanePoint> {
        // The target itself when only its base angle was out of range.
        let mut candidates = vec![*target];
        let mut circles: Vec<(PlanePoint, f64)> = Vec::with_capacity(8);

        for edge in self.shrunk_limit_edges() {
            let (center, radius) = edge.circle(self);
            circles.push((center, radius));
            candidates.push(self.plane_forward(edge.start.0, edge.start.1));
            candidates.push(self.plane_forward(edge.end.0, edge.end.1));
            let start_angle = {
                let start = self.plane_forward(edge.start.0, edge.start.1) - center;
                start.y.atan2(start.x)
            };
            let sweep = edge.sweep_rad();
            let toward_target = (target - center).y.atan2((target - center).x);
            for angle in [toward_target, toward_target + std::f64::consts::PI] {
                let along = if sweep >= 0.0 {
                    (angle - start_angle).rem_euclid(std::f64::consts::TAU)
                } else {
                    (start_angle - angle).rem_euclid(std::f64::consts::TAU)
                };
                if sweep != 0.0 && along <= sweep.abs() {
                    let fraction = along / sweep.abs();
                    let (lower, upper) = edge.at(fraction);
                    candidates.push(self.plane_forward(lower, upper));
                }
            }
        }

        // The dead zone, grown by the margin: two circles, and the step between them at the branch height.
        let front = self.effector.front_offset_mm();
        let grow = Self::PROJECTION_MARGIN_MM;
        for (radius, center_height, shift) in [
            (
                Self::DEAD_ZONE_UPPER_RADIUS_MM,
                Self::DEAD_ZONE_UPPER_CENTER_HEIGHT_MM,
                Self::DEAD_ZONE_UPPER_SHIFT_MM,
            ),
            (
                Self::DEAD_ZONE_LOWER_RADIUS_MM,
                Self::DEAD_ZONE_LOWER_CENTER_HEIGHT_MM,
                Self::DEAD_ZONE_LOWER_SHIFT_MM,
            ),
        ] {
            let center = PlanePoint::new(front - shift + grow, center_height);
            circles.push((center, radius));
            let direction = (target - center)
                .try_normalize(1e-12)
                .unwrap_or(PlanePoint::x());
            candidates.push(center + direction * radius);
            candidates.push(center - direction * radius);
        }
        let step_height = Self::DEAD_ZONE_BRANCH_HEIGHT_MM - grow;
        let above_step = Self::DEAD_ZONE_BRANCH_HEIGHT_MM + grow;
        let step_ends: Vec<f64> = [
            self.dead_zone_radius(step_height, grow),
            self.dead_zone_radius(above_step, grow),
        ]
        .into_iter()
        .flatten()
        .map(|radius| front + radius)
        .collect();
        if let [low_end, high_end] = step_ends[..] {
            candidates.push(PlanePoint::new(low_end, step_height));
            candidates.push(PlanePoint::new(high_end, step_height));
            candidates.push(PlanePoint::new(high_end, above_step));
            let (left, right) = (low_end.min(high_end), low_end.max(high_end));
            candidates.push(PlanePoint::new(target.x.clamp(left, right), step_height));
        }

        for (i, &(center_a, radius_a)) in circles.iter().enumerate() {
            for &(center_b, radius_b) in &circles[i + 1..] {
                candidates.extend(circle_intersections(center_a, radius_a, center_b, radius_b));
            }
            candidates.extend(circle_line_intersections(center_a, radius_a, step_height));
        }
        candidates.retain(|c| c.x.is_finite() && c.y.is_finite());
        candidates
    }

    /// The six edges of the joint-limit polygon in (L, R), each pulled inward by the projection margin.
    fn shrunk_limit_edges(&self) -> [LimitEdge; 6] {
        let m = Self::PROJECTION_MARGIN_DEG;
        let (l_min, l_max) = (Self::LOWER_LIMITS_DEG.0 + m, Self::LOWER_LIMITS_DEG.1 - m);
        let (r_min, r_max) = (Self::UPPER_LIMITS_DEG.0 + m, Self::UPPER_LIMITS_DEG.1 - m);
        let (sum_min, sum_max) = (
            Self::LOWER_PLUS_UPPER_LIMITS_DEG.0 + m,
            Self::LOWER_PLUS_UPPER_LIMITS_DEG.1 - m,
        );
        let corners = [
            (l_min, sum_min - l_min),
            (l_min, r_max),
            (sum_max - r_max, r_max),
            (l_max, sum_max - l_max),
            (l_max, r_min),
            (sum_min - r_min, r_min),
        ];
        let kinds = [
            HeldConstant::Lower,
            HeldConstant::Upper,
            HeldConstant::Sum,
            HeldConstant::Lower,
            HeldConstant::Upper,
            HeldConstant::Sum,
        ];
        std::array::from_fn(|i| LimitEdge {
            kind: kinds[i],
            start: corners[i],
            end: corners[(i + 1) % 6],
        })
    }

    /// Last resort if no candidate was reachable (not expected to happen): the best point of a 1° joint grid.
    fn nearest_on_joint_grid(&self, base_deg: f64, target: &PlanePoint) -> Option<Vector3<f64>> {
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for lower in 0..=135 {
            for upper in 0..=119 {
                let plane = self.plane_forward(f64::from(lower), f64::from(upper));
                let point = self.point_at(base_deg, plane);
                let distance = (plane - target).norm_squared();
                if best.is_none_or(|(d, _)| distance < d) && self.is_robustly_reachable(&point) {
                    best = Some((distance, point));
                }
            }
        }
        best.map(|(_, point)| point)
    }
}

#[derive(Debug, Clone, Copy)]
enum HeldConstant {
    /// L constant: the flange turns about the elbow as R changes.
    Lower,
    /// R constant: the flange turns about a point one upper arm from the shoulder as L changes.
    Upper,
    /// L + R constant: the elbow angle is fixed and the whole arm turns about the shoulder.
    Sum,
}

/// One edge of the joint-limit polygon, from `start` to `end` in (L°, R°).
#[derive(Debug, Clone, Copy)]
struct LimitEdge {
    kind: HeldConstant,
    start: (f64, f64),
    end: (f64, f64),
}

impl LimitEdge {
    fn at(&self, fraction: f64) -> (f64, f64) {
        (
            self.start.0 + fraction * (self.end.0 - self.start.0),
            self.start.1 + fraction * (self.end.1 - self.start.1),
        )
    }

    /// The circle the flange moves on along this edge.
    fn circle(&self, kinematics: &Kinematics) -> (PlanePoint, f64) {
        let shoulder = kinematics.shoulder_in_plane();
        let (lower, upper) = (self.start.0.to_radians(), self.start.1.to_radians());
        match self.kind {
            HeldConstant::Lower => (
                shoulder + Kinematics::LOWER_ARM_MM * PlanePoint::new(lower.cos(), lower.sin()),
                Kinematics::UPPER_ARM_MM,
            ),
            HeldConstant::Upper => (
                shoulder + Kinematics::UPPER_ARM_MM * PlanePoint::new(upper.cos(), -upper.sin()),
                Kinematics::LOWER_ARM_MM,
            ),
            HeldConstant::Sum => (
                shoulder,
                (kinematics.plane_forward(self.start.0, self.start.1) - shoulder).norm(),
            ),
        }
    }

    /// The signed angle the flange turns about the circle's center from `start` to `end`.
    fn sweep_rad(&self) -> f64 {
        let (d_lower, d_upper) = (self.end.0 - self.start.0, self.end.1 - self.start.1);
        match self.kind {
            // The upper arm points at angle −R.
            HeldConstant::Lower => -d_upper.to_radians(),
            HeldConstant::Upper | HeldConstant::Sum => d_lower.to_radians(),
        }
    }
}

fn circle_intersections(
    center_a: PlanePoint,
    radius_a: f64,
    center_b: PlanePoint,
    radius_b: f64,
) -> Vec<PlanePoint> {
    let between = center_b - center_a;
    let distance = between.norm();
    if distance < 1e-12 || distance > radius_a + radius_b || distance < (radius_a - radius_b).abs()
    {
        return Vec::new();
    }
    let along =
        (distance * distance + radius_a * radius_a - radius_b * radius_b) / (2.0 * distance);
    let across = (radius_a * radius_a - along * along).max(0.0).sqrt();
    let axis = between / distance;
    let normal = PlanePoint::new(-axis.y, axis.x);
    let foot = center_a + axis * along;
    vec![foot + normal * across, foot - normal * across]
}

fn circle_line_intersections(center: PlanePoint, radius: f64, height: f64) -> Vec<PlanePoint> {
    let dy = height - center.y;
    if dy.abs() > radius {
        return Vec::new();
    }
    let dx = (radius * radius - dy * dy).sqrt();
    vec![
        PlanePoint::new(center.x + dx, height),
        PlanePoint::new(center.x - dx, height),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    const NORMAL: Kinematics = Kinematics::new(EndEffector::Normal);

    #[test]
    fn home_matches_the_firmware_angles() {
        let joints = NORMAL.inverse(&Kinematics::HOME_MM).unwrap();
        assert!((joints.base_deg - 90.0).abs() < 1e-9);
        assert!((joints.lower_deg - 101.04).abs() < 0.01, "{joints:?}");
        assert!((joints.upper_deg - 7.78).abs() < 0.01, "{joints:?}");
        let back = NORMAL.forward(&joints);
        assert!((back - Kinematics::HOME_MM).norm() < 1e-9);
    }

    #[test]
    fn limits_name_the_joint() {
        let err = NORMAL
            .check_limits(&JointAngles::new(90.0, 140.0, 10.0))
            .unwrap_err();
        assert!(matches!(err, ReachError::OutOfLimit { joint: "lower", .. }));
        let err = NORMAL
            .check_limits(&JointAngles::new(90.0, 10.0, 10.0))
            .unwrap_err();
        assert!(matches!(
            err,
            ReachError::OutOfLimit {
                joint: "lower+upper",
                ..
            }
        ));
        assert_eq!(
            NORMAL.check_limits(&JointAngles::new(f64::NAN, 10.0, 10.0)),
            Err(ReachError::NotFinite)
        );
    }

    #[test]
    fn points_near_the_base_are_in_the_dead_zone() {
        let err = NORMAL
            .inverse(&Vector3::new(130.0, 0.0, 100.0))
            .unwrap_err();
        assert!(matches!(err, ReachError::DeadZone { .. }), "{err:?}");
        assert!(NORMAL.is_reachable(&Vector3::new(250.0, 0.0, 150.0)));
        assert!(!NORMAL.is_reachable(&Vector3::new(-200.0, 10.0, 150.0)));
        assert!(!NORMAL.is_reachable(&Vector3::new(600.0, 0.0, 150.0)));
    }

    #[test]
    fn minus_zero_x_is_base_180() {
        let joints = NORMAL.inverse(&Vector3::new(-0.0, 200.0, 150.0)).unwrap();
        assert!((joints.base_deg - 180.0).abs() < 1e-9);
    }

    #[test]
    fn projection_of_reachable_point_is_identity_and_far_points_land_on_the_boundary() {
        let home = Kinematics::HOME_MM;
        assert_eq!(NORMAL.project_to_reachable(&home), home);
        let far = Vector3::new(1000.0, 0.0, 150.0);
        let projected = NORMAL.project_to_reachable(&far);
        assert!(NORMAL.is_reachable(&projected));
        assert!(projected.x > 300.0 && projected.x < 370.0, "{projected:?}");
        assert_eq!(
            NORMAL.project_to_reachable(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Kinematics::HOME_MM
        );
    }
}
