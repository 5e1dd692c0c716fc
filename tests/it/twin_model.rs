//! The twin's MuJoCo model: it is well-behaved under random controls, its tool site is the firmware's tool point,
//! its exports load in stock MuJoCo, and a broken URDF is refused with a clear message.

use std::path::Path;

use esfp::arm::kinematics::{EndEffector, JointAngles, Kinematics};
use esfp::twin::{Twin, TwinError, model};
use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

/// A configuration inside every firmware limit, including the ones on L + R.
fn random_in_limit(rng: &mut StdRng) -> JointAngles {
    loop {
        let joints = JointAngles::new(
            rng.random_range(Kinematics::BASE_LIMITS_DEG.0..=Kinematics::BASE_LIMITS_DEG.1),
            rng.random_range(Kinematics::LOWER_LIMITS_DEG.0..=Kinematics::LOWER_LIMITS_DEG.1),
            rng.random_range(Kinematics::UPPER_LIMITS_DEG.0..=Kinematics::UPPER_LIMITS_DEG.1),
        );
        if Kinematics::default().check_limits(&joints).is_ok() {
            return joints;
        }
    }
}

#[test]
fn one_second_of_random_controls_raises_no_mujoco_warning() {
    for seed in 0..4 {
        let mut twin = Twin::default_arm().unwrap();
        let ranges = twin.ctrl_ranges();
        let mut rng = StdRng::seed_from_u64(seed);
        let start = twin.time_s();
        // A new random setpoint every physics step, as Menagerie's model tests do: far harsher than any planner.
        while twin.time_s() - start < 1.0 {
            let ctrl = ranges.map(|[low, high]| rng.random_range(low..=high));
            twin.set_ctrl_raw(ctrl);
            twin.advance(twin.timestep_s());
            assert!(
                twin.joint_positions().iter().all(|q| q.is_finite()),
                "seed {seed}: state blew up at t = {}",
                twin.time_s()
            );
        }
        assert!(twin.time_s() - start >= 1.0 - 1e-9);
        let warnings: Vec<_> = twin
            .warning_counts()
            .into_iter()
            .filter(|(_, count)| *count > 0)
            .collect();
        assert!(
            warnings.is_empty(),
            "seed {seed}: MuJoCo warnings: {warnings:?}"
        );
    }
}

#[test]
fn tool_site_is_the_firmware_tool_point_over_1000_random_configurations() {
    for effector in [EndEffector::Normal, EndEffector::Laser] {
        let mut twin = Twin::arm(&model::default_urdf_path(), effector).unwrap();
        let kinematics = Kinematics::new(effector);
        let mut rng = StdRng::seed_from_u64(11);
        let mut worst_mm: f64 = 0.0;
        for _ in 0..1000 {
            let joints = random_in_limit(&mut rng);
            twin.set_pose(&joints, rng.random_range(0.0..=180.0));
            let error_mm = (twin.tool_mm() - kinematics.forward(&joints)).norm();
            worst_mm = worst_mm.max(error_mm);
        }
        assert!(
            worst_mm < 0.5,
            "{effector:?}: tool site is up to {worst_mm} mm from the firmware FK"
        );
    }
}

#[test]
fn set_pose_reads_back_on_the_encoders() {
    let mut twin = Twin::default_arm().unwrap();
    let joints = JointAngles::new(123.0, 80.0, 45.0);
    twin.set_pose(&joints, 30.0);
    let (measured, wrist) = twin.measured();
    assert!((measured.base_deg - 123.0).abs() < 1e-9);
    assert!((measured.lower_deg - 80.0).abs() < 1e-9);
    assert!((measured.upper_deg - 45.0).abs() < 1e-9);
    assert!((wrist - 30.0).abs() < 1e-9);
}

#[test]
fn the_servos_hold_a_pose_and_the_linkage_stays_closed() {
    let mut twin = Twin::default_arm().unwrap();
    let joints = JointAngles::new(60.0, 40.0, 60.0);
    let target_mm = Kinematics::default().forward(&joints);
    twin.set_pose(&joints, 90.0);
    twin.advance(1.0);
    let sag_mm = (twin.tool_mm() - target_mm).norm();
    assert!(
        sag_mm < 0.5,
        "the arm sags {sag_mm} mm under its own weight"
    );
    let [_, shoulder, crank, elbow, rear_rod, wrist_pitch, _] = twin.joint_positions();
    for (name, residual) in [
        ("upper-arm parallelogram", elbow + shoulder - crank),
        ("rear-rod parallelogram", rear_rod - shoulder + crank),
        ("level flange", wrist_pitch + crank),
    ] {
        assert!(residual.abs() < 1e-3, "{name} is open by {residual} rad");
    }
}

#[test]
fn exported_arm_and_scene_load_in_stock_mujoco() {
    let folder = tempfile::tempdir().unwrap();
    let urdf = model::default_urdf_path();
    let arm_path = folder.path().join(model::ARM_MJCF_NAME);
    std::fs::write(
        &arm_path,
        model::arm_mjcf(&urdf, EndEffector::Normal).unwrap(),
    )
    .unwrap();
    let arm = MjModel::from_xml(&arm_path).unwrap();
    assert_eq!(arm.ffi().nu, 4);
    assert_eq!(arm.ffi().njnt, 7);
    assert_eq!(arm.ffi().neq, 3);
    assert!(
        arm.name_to_id(MjtObjBase::mjOBJ_SITE, model::TOOL_SITE)
            .is_some()
    );
    assert!(
        arm.name_to_id(MjtObjBase::mjOBJ_KEY, model::HOME_KEY)
            .is_some()
    );

    // The scene as shipped includes the arm by file name: it loads once the arm file sits beside it.
    let scene_path = folder.path().join("desk.xml");
    std::fs::copy(model::default_scene_path(), &scene_path).unwrap();
    let scene = MjModel::from_xml(&scene_path).unwrap();
    assert!(
        scene
            .name_to_id(MjtObjBase::mjOBJ_GEOM, "desk_top")
            .is_some()
    );
    assert_eq!(scene.ffi().nu, 4);

    let flat_path = folder.path().join("flat_scene.xml");
    let flat = model::scene_mjcf(&model::default_scene_path(), &urdf, EndEffector::Normal).unwrap();
    std::fs::write(&flat_path, flat).unwrap();
    let flat = MjModel::from_xml(&flat_path).unwrap();
    assert!(
        flat.name_to_id(MjtObjBase::mjOBJ_CAMERA, "overview")
            .is_some()
    );
    assert_eq!(flat.ffi().nbody, scene.ffi().nbody);
}

#[test]
fn the_exported_arm_behaves_like_the_generated_one() {
    let folder = tempfile::tempdir().unwrap();
    let path = folder.path().join(model::ARM_MJCF_NAME);
    let urdf = model::default_urdf_path();
    std::fs::write(&path, model::arm_mjcf(&urdf, EndEffector::Normal).unwrap()).unwrap();
    let mut reloaded =
        Twin::from_model(MjModel::from_xml(&path).unwrap(), EndEffector::Normal).unwrap();
    let mut generated = Twin::default_arm().unwrap();
    let joints = JointAngles::new(70.0, 60.0, 50.0);
    for twin in [&mut reloaded, &mut generated] {
        twin.command(&joints, 90.0);
        twin.advance(0.5);
    }
    let gap_mm = (reloaded.tool_mm() - generated.tool_mm()).norm();
    assert!(
        gap_mm < 1e-6,
        "export changed the dynamics: {gap_mm} mm apart"
    );
}

fn broken_urdf(edit: impl Fn(String) -> String) -> (tempfile::TempDir, std::path::PathBuf) {
    let text = std::fs::read_to_string(model::default_urdf_path()).unwrap();
    let folder = tempfile::tempdir().unwrap();
    let path = folder.path().join("broken.urdf");
    std::fs::write(&path, edit(text)).unwrap();
    (folder, path)
}

fn error_for(path: &Path) -> TwinError {
    Twin::arm(path, EndEffector::Normal).unwrap_err()
}

#[test]
fn a_urdf_without_the_elbow_joint_is_refused_by_name() {
    let (_folder, path) =
        broken_urdf(|text| text.replace("name=\"elbow\"", "name=\"elbow_renamed\""));
    let error = error_for(&path);
    assert!(matches!(&error, TwinError::MissingJoint { joint, .. } if joint == "elbow"));
    let message = error.to_string();
    assert!(
        message.contains("broken.urdf") && message.contains("`elbow`"),
        "{message}"
    );
}

#[test]
fn a_urdf_with_the_wrong_upper_arm_length_is_refused() {
    let (_folder, path) =
        broken_urdf(|text| text.replace("xyz=\"0.15881 0 0\"", "xyz=\"0.15852 0 0\""));
    let message = error_for(&path).to_string();
    assert!(
        message.contains("upper arm") && message.contains("158.81"),
        "{message}"
    );
}

#[test]
fn unreadable_and_malformed_urdfs_are_refused() {
    let missing = Path::new("/nonexistent/uarm.urdf");
    assert!(matches!(error_for(missing), TwinError::Read { .. }));
    let (_folder, path) = broken_urdf(|text| text.replace("</robot>", ""));
    assert!(matches!(error_for(&path), TwinError::Urdf { .. }));
}
