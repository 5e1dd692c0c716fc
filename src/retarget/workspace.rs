//! The `workspace` mapping: the performer's whole reach → an ellipsoid inside the arm's reachable set.
//!
//! Contract: [`Workspace::robot_from_reach`] takes the wrist relative to the shoulder, turned into the robot frame
//! and divided by the performer's arm length (`reach`, a point of the unit ball; longer vectors are first shortened
//! to length 1, which keeps every coordinate monotone in itself) and returns `centre + semi_axes ∘ reach`, mm. The
//! map is affine and diagonal, so it is continuous and moving the wrist along any robot axis moves the tool the same
//! way along that axis only; its image of the unit ball is the ellipsoid, which lies inside the reachable set with
//! the margin, so no projection is needed except as a guard.
//!
//! The ellipsoid is fitted to the reachable set once (per set, margin, floor and axis ratio) by growing it face by
//! face from a small one at a seed point, as long as every probe point, each pushed out by the margin along every
//! axis, is still reachable and its longest semi-axis is at most `max_axis_ratio` times its shortest (an
//! anisotropic scale distorts the shapes the person draws, and a long axis asks the arm for more speed). The reachable set's shape is only known through [`ReachableSet::contains`], so the firmware's
//! kinematics stay the one source of truth and the tests can use simple shapes.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

use nalgebra::Vector3;

use super::reach::ReachableSet;
use crate::arm::kinematics::{EndEffector, Kinematics};

/// An axis-aligned ellipsoid in the robot frame, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    /// The ellipsoid's centre, robot frame, mm: where the performer's shoulder (the reach's origin) maps.
    pub centre_in_robot_mm: Vector3<f64>,
    /// Its semi-axes along the robot's x, y and z, mm: where a fully stretched arm along that axis maps.
    pub semi_axes_mm: Vector3<f64>,
}

/// Why no workspace could be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WorkspaceError {
    /// Not even the smallest ellipsoid around the seed point fits the reachable set with the margin, above the
    /// floor.
    #[error(
        "the arm's reachable set has no room for the workspace mapping: nothing near ({x:.0}, {y:.0}, {z:.0}) mm is \
         reachable {margin_mm} mm from its boundary and above the tool height floor {floor_mm} mm \
         (retarget.boundary_margin_mm, retarget.min_tool_height_mm, retarget.home_in_robot_mm)"
    )]
    NoRoom {
        /// The seed point's x (`retarget.home_in_robot_mm` for the retargeter), robot frame, mm.
        x: f64,
        /// The seed point's y, robot frame, mm.
        y: f64,
        /// The seed point's z, robot frame, mm.
        z: f64,
        /// The distance kept from the reachable set's boundary, mm.
        margin_mm: f64,
        /// The lowest tool height allowed, mm.
        floor_mm: f64,
    },
}

/// What the fit must keep: its distance from the reachable set's boundary, the lowest tool height and how
/// elongated it may be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitLimits {
    /// Distance kept from the reachable set's boundary, mm.
    pub margin_mm: f64,
    /// Lowest tool height the ellipsoid may reach, mm.
    pub floor_mm: f64,
    /// Longest semi-axis over the shortest, at most.
    pub max_axis_ratio: f64,
}

/// The six unit directions along the robot axes.
const AXIS_DIRECTIONS: [Vector3<f64>; 6] = [
    Vector3::new(1.0, 0.0, 0.0),
    Vector3::new(-1.0, 0.0, 0.0),
    Vector3::new(0.0, 1.0, 0.0),
    Vector3::new(0.0, -1.0, 0.0),
    Vector3::new(0.0, 0.0, 1.0),
    Vector3::new(0.0, 0.0, -1.0),
];

/// The smallest semi-axis the fit starts from, mm.
const SEED_SEMI_AXIS_MM: f64 = 4.0;
/// The first and the last step by which a face is pushed out, mm (halved in between).
const FIRST_STEP_MM: f64 = 32.0;
const LAST_STEP_MM: f64 = 1.0;
/// Directions probed on the surface; the fit's gaps between them are covered by the margin.
const SURFACE_PROBES: usize = 160;

impl Workspace {
    /// The tool target for a point of the performer's reach (see the module contract).
    pub fn robot_from_reach(&self, reach: &Vector3<f64>) -> Vector3<f64> {
        self.centre_in_robot_mm + self.semi_axes_mm.component_mul(&unit_ball(reach))
    }

    /// The inverse on the ellipsoid: the reach point a tool target corresponds to.
    pub fn reach_from_robot(&self, target_in_robot_mm: &Vector3<f64>) -> Vector3<f64> {
        (target_in_robot_mm - self.centre_in_robot_mm).component_div(&self.semi_axes_mm)
    }

    /// The ellipsoid's volume, mm³.
    pub fn volume_mm3(&self) -> f64 {
        4.0 / 3.0 * std::f64::consts::PI * self.semi_axes_mm.product()
    }

    /// Fits the ellipsoid to `reach`, starting at `seed_in_robot_mm` (which must lie well inside).
    pub fn fit<R: ReachableSet + ?Sized>(
        reach: &R,
        seed_in_robot_mm: &Vector3<f64>,
        limits: FitLimits,
    ) -> Result<Workspace, WorkspaceError> {
        let FitLimits {
            margin_mm,
            floor_mm,
            max_axis_ratio,
        } = limits;
        let probes = probe_directions();
        let fits = |candidate: &Workspace| {
            candidate.semi_axes_mm.max() <= candidate.semi_axes_mm.min() * max_axis_ratio + 1e-9
                && candidate.fits(reach, &probes, margin_mm, floor_mm)
        };
        let mut best = Workspace {
            centre_in_robot_mm: *seed_in_robot_mm,
            semi_axes_mm: Vector3::repeat(SEED_SEMI_AXIS_MM),
        };
        if !fits(&best) {
            return Err(WorkspaceError::NoRoom {
                x: seed_in_robot_mm.x,
                y: seed_in_robot_mm.y,
                z: seed_in_robot_mm.z,
                margin_mm,
                floor_mm,
            });
        }
        let mut step = FIRST_STEP_MM;
        while step >= LAST_STEP_MM {
            let mut grown = true;
            while grown {
                grown = false;
                // Push each of the six faces out by the step: the opposite face stays, so the volume only grows.
                for axis in 0..3 {
                    for side in [1.0, -1.0] {
                        let mut candidate = best;
                        candidate.semi_axes_mm[axis] += step / 2.0;
                        candidate.centre_in_robot_mm[axis] += side * step / 2.0;
                        if fits(&candidate) {
                            best = candidate;
                            grown = true;
                        }
                    }
                }
            }
            step /= 2.0;
        }
        Ok(best)
    }

    /// The fit for the firmware's own reachable set, computed once per process for each end effector, margin,
    /// floor and seed (every retargeter of a run, a test or a benchmark asks for the same one).
    pub fn for_kinematics(
        kinematics: &Kinematics,
        seed_in_robot_mm: &Vector3<f64>,
        limits: FitLimits,
    ) -> Result<Workspace, WorkspaceError> {
        type Key = (EndEffector, [u64; 6]);
        static CACHE: OnceLock<Mutex<HashMap<Key, Result<Workspace, WorkspaceError>>>> =
            OnceLock::new();
        let key = (
            kinematics.effector,
            [
                limits.margin_mm.to_bits(),
                limits.floor_mm.to_bits(),
                seed_in_robot_mm.x.to_bits(),
                seed_in_robot_mm.y.to_bits(),
                seed_in_robot_mm.z.to_bits(),
                limits.max_axis_ratio.to_bits(),
            ],
        );
        let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
        if let Some(found) = cache.lock().ok().and_then(|map| map.get(&key).cloned()) {
            return found;
        }
        let fitted = Workspace::fit(kinematics, seed_in_robot_mm, limits);
        if let Ok(mut map) = cache.lock() {
            map.insert(key, fitted.clone());
        }
        fitted
    }

    fn fits<R: ReachableSet + ?Sized>(
        &self,
        reach: &R,
        probes: &[Vector3<f64>],
        margin_mm: f64,
        floor_mm: f64,
    ) -> bool {
        if self.centre_in_robot_mm.z - self.semi_axes_mm.z < floor_mm + margin_mm {
            return false;
        }
        probes.iter().all(|direction| {
            let point = self.centre_in_robot_mm + self.semi_axes_mm.component_mul(direction);
            reach.contains(&point)
                && AXIS_DIRECTIONS
                    .iter()
                    .all(|push| reach.contains(&(point + push * margin_mm)))
        })
    }
}

/// The reach vector shortened to length 1 if it is longer (non-finite input gives the centre).
pub fn unit_ball(reach: &Vector3<f64>) -> Vector3<f64> {
    let norm = reach.norm();
    if !norm.is_finite() {
        Vector3::zeros()
    } else if norm > 1.0 {
        reach / norm
    } else {
        *reach
    }
}

/// Points of the unit ball the fit checks: a Fibonacci spiral on the sphere, the six poles, and the same at half
/// and no radius, so that a hole inside cannot hide between surface probes.
fn probe_directions() -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut probes: Vec<Vector3<f64>> = (0..SURFACE_PROBES)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / SURFACE_PROBES as f64;
            let ring = (1.0 - z * z).max(0.0).sqrt();
            let angle = golden * i as f64;
            Vector3::new(ring * angle.cos(), ring * angle.sin(), z)
        })
        .collect();
    probes.extend(AXIS_DIRECTIONS);
    let inner: Vec<Vector3<f64>> = probes.iter().step_by(4).map(|p| p * 0.5).collect();
    probes.extend(inner);
    probes.push(Vector3::zeros());
    probes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(margin_mm: f64, floor_mm: f64) -> FitLimits {
        FitLimits {
            margin_mm,
            floor_mm,
            max_axis_ratio: 1.5,
        }
    }

    #[test]
    fn the_firmware_workspace_is_large_reachable_and_above_the_desk() {
        let kinematics = Kinematics::new(EndEffector::Normal);
        let workspace =
            Workspace::for_kinematics(&kinematics, &Kinematics::HOME_MM, limits(5.0, 0.0)).unwrap();
        let axes = workspace.semi_axes_mm;
        eprintln!("MEASURED workspace: {workspace:?}");
        // The person's reach becomes tens of centimetres of tool motion along every axis.
        assert!(
            axes.x > 60.0 && axes.y > 100.0 && axes.z > 50.0,
            "{workspace:?}"
        );
        assert!(axes.max() <= axes.min() * 1.5 + 1e-9);
        assert!(workspace.centre_in_robot_mm.z - axes.z >= 5.0 - 1e-9);
        for direction in probe_directions() {
            let point = workspace.robot_from_reach(&direction);
            assert!(kinematics.is_reachable(&point), "{point}");
        }
    }

    #[test]
    fn no_room_is_an_error_not_a_panic() {
        let kinematics = Kinematics::new(EndEffector::Normal);
        let error =
            Workspace::fit(&kinematics, &Kinematics::HOME_MM, limits(5.0, 400.0)).unwrap_err();
        assert!(error.to_string().contains("min_tool_height_mm"), "{error}");
    }

    #[test]
    fn long_reach_vectors_are_shortened_and_non_finite_ones_centred() {
        assert_eq!(unit_ball(&Vector3::new(2.0, 0.0, 0.0)), Vector3::x());
        assert_eq!(
            unit_ball(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Vector3::zeros()
        );
        let inside = Vector3::new(0.1, -0.2, 0.3);
        assert_eq!(unit_ball(&inside), inside);
    }
}
