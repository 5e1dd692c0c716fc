//! Property tests of the firmware kinematics: FK∘IK round trips, and the projection onto the reachable set checked
//! against a brute-force search over a fine joint grid.
use esfp::arm::{EndEffector, JointAngles, Kinematics, ReachError};
use nalgebra::Vector3;
use proptest::prelude::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn in_limit_joints() -> impl Strategy<Value = JointAngles> {
    (0.0..=180.0f64, 0.0..=135.6f64, 0.0..=119.9f64)
        .prop_filter("L + R within [29, 170]", |(_, l, r)| {
            (29.0..=170.0).contains(&(l + r))
        })
        .prop_map(|(b, l, r)| JointAngles::new(b, l, r))
}

fn effector() -> impl Strategy<Value = EndEffector> {
    prop::sample::select(EndEffector::ALL.to_vec())
}

proptest! {
    #[test]
    fn forward_then_inverse_returns_the_joints(joints in in_limit_joints(), effector in effector()) {
        let kinematics = Kinematics::new(effector);
        let tool = kinematics.forward(&joints);
        let back = kinematics.inverse_unchecked(&tool).unwrap();
        prop_assert!((back.base_deg - joints.base_deg).abs() < 1e-6, "{back:?} vs {joints:?}");
        prop_assert!((back.lower_deg - joints.lower_deg).abs() < 1e-6, "{back:?} vs {joints:?}");
        prop_assert!((back.upper_deg - joints.upper_deg).abs() < 1e-6, "{back:?} vs {joints:?}");
        // In-limit joints are accepted unless their tool point is in the dead zone.
        match kinematics.inverse(&tool) {
            Ok(_) | Err(ReachError::DeadZone { .. }) => {}
            Err(other) => prop_assert!(false, "unexpected {other:?} for {joints:?}"),
        }
    }

    #[test]
    fn projection_is_reachable_and_idempotent(
        x in -600.0..600.0f64, y in -600.0..600.0f64, z in -400.0..500.0f64, effector in effector()
    ) {
        let kinematics = Kinematics::new(effector);
        let target = Vector3::new(x, y, z);
        let projected = kinematics.project_to_reachable(&target);
        prop_assert!(kinematics.is_reachable(&projected), "{target:?} → {projected:?}");
        prop_assert_eq!(kinematics.project_to_reachable(&projected), projected);
        // A reachable target stays put, unless it lies so close to the boundary that the encoder's rounding could
        // push it out; then it moves inward by the projection's margin only.
        if kinematics.is_reachable(&target) {
            prop_assert!((projected - target).norm() < 0.2, "{target:?} → {projected:?}");
        }
    }

    #[test]
    fn any_input_gives_a_finite_reachable_answer(
        x in prop::num::f64::ANY, y in prop::num::f64::ANY, z in prop::num::f64::ANY
    ) {
        let kinematics = Kinematics::default();
        let projected = kinematics.project_to_reachable(&Vector3::new(x, y, z));
        prop_assert!(projected.iter().all(|v| v.is_finite()));
        prop_assert!(kinematics.is_reachable(&projected));
    }
}

/// Reachable points of the B = 90° arm plane on a 0.1° grid of (L, R), as (stretch, z).
fn reachable_plane_samples(kinematics: &Kinematics) -> Vec<(f64, f64)> {
    let mut samples = Vec::new();
    for lower_tenths in 0..=1356 {
        for upper_tenths in 0..=1199 {
            let joints = JointAngles::new(
                90.0,
                f64::from(lower_tenths) / 10.0,
                f64::from(upper_tenths) / 10.0,
            );
            let tool = kinematics.forward(&joints);
            if kinematics.is_reachable(&tool) {
                samples.push((tool.x, tool.z));
            }
        }
    }
    samples
}

/// Distance from `target` to the nearest sample, the samples swept over B ∈ [0°, 180°].
fn brute_force_distance(samples: &[(f64, f64)], target: &Vector3<f64>) -> f64 {
    let stretch = target.x.hypot(target.y);
    let azimuth = target.x.atan2(-target.y).to_degrees();
    let off_sector_deg = if (0.0..=180.0).contains(&azimuth) {
        0.0
    } else if azimuth >= -90.0 {
        -azimuth
    } else {
        180.0 + azimuth
    };
    let in_plane = stretch * off_sector_deg.to_radians().cos();
    let out_of_plane = stretch * off_sector_deg.to_radians().sin();
    samples
        .iter()
        .map(|&(s, z)| ((s - in_plane).powi(2) + (z - target.z).powi(2)).sqrt())
        .fold(f64::INFINITY, f64::min)
        .hypot(out_of_plane)
}

#[test]
fn projection_matches_brute_force_nearest_point() {
    let mut rng = StdRng::seed_from_u64(4);
    for effector in EndEffector::ALL {
        let kinematics = Kinematics::new(effector);
        let samples = reachable_plane_samples(&kinematics);
        let mut outside = 0;
        for _ in 0..60 {
            // Half the targets anywhere, half close to the base where the dead zone and its step are.
            let target = if rng.random_bool(0.5) {
                Vector3::new(
                    rng.random_range(-500.0..500.0),
                    rng.random_range(-500.0..500.0),
                    rng.random_range(-350.0..450.0),
                )
            } else {
                Vector3::new(
                    rng.random_range(-50.0..160.0),
                    rng.random_range(-60.0..60.0),
                    rng.random_range(-100.0..200.0),
                )
            };
            let projected = kinematics.project_to_reachable(&target);
            assert!(
                kinematics.is_reachable(&projected),
                "{target:?} → {projected:?}"
            );
            let projected_distance = (projected - target).norm();
            let brute = brute_force_distance(&samples, &target);
            if !kinematics.is_reachable(&target) {
                outside += 1;
            }
            // Not farther than any sampled reachable point (the projection's margins cost < 0.15 mm) …
            assert!(
                projected_distance <= brute + 0.15,
                "{effector:?} {target:?}: projected {projected_distance:.3} mm, brute force {brute:.3} mm"
            );
            // … and not nearer than the grid's resolution (0.1° ≈ 0.55 mm at full reach) allows.
            assert!(
                projected_distance >= brute - 0.6,
                "{effector:?} {target:?}: projected {projected_distance:.3} mm, brute force {brute:.3} mm"
            );
        }
        assert!(
            outside > 20,
            "the test should mostly project unreachable targets"
        );
    }
}
