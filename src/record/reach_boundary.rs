//! The boundary of the firmware's reachable set as line strips in the robot frame (mm), for the recording's 3-D
//! view: the outline of the arm-plane section (stretch × height, from `arm::kinematics`) swept to a few base
//! angles, and its outer and inner edges as arcs at a few heights.

use nalgebra::Vector3;

use crate::arm::kinematics::{EndEffector, Kinematics};

/// Height step of the outline, mm.
const HEIGHT_STEP_MM: f64 = 5.0;
/// Stretch step of the search for the section's edges, mm (then refined by bisection).
const STRETCH_STEP_MM: f64 = 4.0;
const MAX_STRETCH_MM: f64 = 420.0;
const HEIGHT_RANGE_MM: (f64, f64) = (-250.0, 350.0);

/// The reachable stretch interval at a height (robot x axis, y = 0), mm, when the height has one.
fn stretch_interval(kinematics: &Kinematics, z_mm: f64) -> Option<(f64, f64)> {
    let reachable = |s: f64| kinematics.is_reachable(&Vector3::new(s, 0.0, z_mm));
    let steps = (MAX_STRETCH_MM / STRETCH_STEP_MM) as usize;
    let inside: Vec<f64> = (0..=steps)
        .map(|k| k as f64 * STRETCH_STEP_MM)
        .filter(|s| reachable(*s))
        .collect();
    let (first, last) = (*inside.first()?, *inside.last()?);
    let refine = |mut inner: f64, mut outer: f64| {
        for _ in 0..20 {
            let middle = 0.5 * (inner + outer);
            if reachable(middle) {
                inner = middle;
            } else {
                outer = middle;
            }
        }
        inner
    };
    Some((
        refine(first, first - STRETCH_STEP_MM),
        refine(last, last + STRETCH_STEP_MM),
    ))
}

/// The strips, in mm; empty where nothing is reachable.
pub fn boundary_strips() -> Vec<Vec<[f32; 3]>> {
    let kinematics = Kinematics::new(EndEffector::Normal);
    let steps = ((HEIGHT_RANGE_MM.1 - HEIGHT_RANGE_MM.0) / HEIGHT_STEP_MM) as usize;
    let section: Vec<(f64, f64, f64)> = (0..=steps)
        .map(|k| HEIGHT_RANGE_MM.0 + k as f64 * HEIGHT_STEP_MM)
        .filter_map(|z| stretch_interval(&kinematics, z).map(|(low, high)| (z, low, high)))
        .collect();
    // Azimuth from +x, towards +y; the base covers −90°…90° (B = 0°…180°).
    let at = |stretch: f64, azimuth_deg: f64, z: f64| {
        let a = azimuth_deg.to_radians();
        [
            (stretch * a.cos()) as f32,
            (stretch * a.sin()) as f32,
            z as f32,
        ]
    };
    let mut strips = Vec::new();
    for azimuth in [-90.0, -45.0, 0.0, 45.0, 90.0] {
        let outline: Vec<[f32; 3]> = section
            .iter()
            .map(|(z, _, high)| at(*high, azimuth, *z))
            .chain(
                section
                    .iter()
                    .rev()
                    .map(|(z, low, _)| at(*low, azimuth, *z)),
            )
            .chain(section.first().map(|(z, _, high)| at(*high, azimuth, *z)))
            .collect();
        strips.push(outline);
    }
    let every = (section.len() / 6).max(1);
    for (z, low, high) in section.iter().step_by(every) {
        for stretch in [*low, *high] {
            strips.push(
                (0..=36)
                    .map(|k| at(stretch, -90.0 + 5.0 * f64::from(k), *z))
                    .collect(),
            );
        }
    }
    strips.retain(|strip| strip.len() > 1);
    strips
}

/// The strips as a rerun archetype.
#[cfg(feature = "record")]
pub(super) fn line_strips() -> super::sdk::LineStrips3D {
    use super::sdk::{Color, LineStrip3D, LineStrips3D, Rgba32};
    LineStrips3D::new(boundary_strips().into_iter().map(LineStrip3D::from_iter))
        .with_colors([Color(Rgba32::from_unmultiplied_rgba(150, 150, 160, 120))])
        .with_radii([0.6_f32])
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_boundary_encloses_home() {
        let strips = super::boundary_strips();
        assert!(strips.len() >= 5);
        // The section at the base's front (azimuth 0) spans home's stretch (200 mm) at some height.
        let front = &strips[2];
        let max_x = front.iter().map(|p| p[0]).fold(f32::MIN, f32::max);
        let min_x = front.iter().map(|p| p[0]).fold(f32::MAX, f32::min);
        assert!(min_x < 200.0 && max_x > 300.0, "{min_x} {max_x}");
    }
}
