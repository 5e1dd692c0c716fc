//! The SMPL 24-joint skeleton: joint names and order, the kinematic tree, and the pose type every stage passes on.
//!
//! This table is the single source of truth for the topology; `../shared/data/reference/smpl24_skeleton.derived.json`
//! is what it was taken from, and a test checks the two agree. Left and right are the performer's own.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Number of SMPL joints.
pub const JOINT_COUNT: usize = 24;
/// Number of bones (every joint but the root has one, to its parent).
pub const BONE_COUNT: usize = JOINT_COUNT - 1;

/// One skeleton at one instant: joint positions in metres, indexed by the constants in [`joint`].
/// The frame the positions are in is named by the variable holding them (`joints_in_camera`, `joints_in_body`).
pub type Pose = [Vector3<f64>; JOINT_COUNT];

/// Joint indices, named as in SMPL.
pub mod joint {
    /// SMPL joint 0, the pelvis (the root).
    pub const PELVIS: usize = 0;
    /// SMPL joint 1, the left hip (child of pelvis).
    pub const LEFT_HIP: usize = 1;
    /// SMPL joint 2, the right hip (child of pelvis).
    pub const RIGHT_HIP: usize = 2;
    /// SMPL joint 3, spine1 (child of pelvis).
    pub const SPINE1: usize = 3;
    /// SMPL joint 4, the left knee (child of left hip).
    pub const LEFT_KNEE: usize = 4;
    /// SMPL joint 5, the right knee (child of right hip).
    pub const RIGHT_KNEE: usize = 5;
    /// SMPL joint 6, spine2 (child of spine1).
    pub const SPINE2: usize = 6;
    /// SMPL joint 7, the left ankle (child of left knee).
    pub const LEFT_ANKLE: usize = 7;
    /// SMPL joint 8, the right ankle (child of right knee).
    pub const RIGHT_ANKLE: usize = 8;
    /// SMPL joint 9, spine3 (child of spine2).
    pub const SPINE3: usize = 9;
    /// SMPL joint 10, the left foot (child of left ankle).
    pub const LEFT_FOOT: usize = 10;
    /// SMPL joint 11, the right foot (child of right ankle).
    pub const RIGHT_FOOT: usize = 11;
    /// SMPL joint 12, the neck (child of spine3).
    pub const NECK: usize = 12;
    /// SMPL joint 13, the left collar (child of spine3).
    pub const LEFT_COLLAR: usize = 13;
    /// SMPL joint 14, the right collar (child of spine3).
    pub const RIGHT_COLLAR: usize = 14;
    /// SMPL joint 15, the head (child of neck).
    pub const HEAD: usize = 15;
    /// SMPL joint 16, the left shoulder (child of left collar).
    pub const LEFT_SHOULDER: usize = 16;
    /// SMPL joint 17, the right shoulder (child of right collar).
    pub const RIGHT_SHOULDER: usize = 17;
    /// SMPL joint 18, the left elbow (child of left shoulder).
    pub const LEFT_ELBOW: usize = 18;
    /// SMPL joint 19, the right elbow (child of right shoulder).
    pub const RIGHT_ELBOW: usize = 19;
    /// SMPL joint 20, the left wrist (child of left elbow).
    pub const LEFT_WRIST: usize = 20;
    /// SMPL joint 21, the right wrist (child of right elbow).
    pub const RIGHT_WRIST: usize = 21;
    /// SMPL joint 22, the left hand (child of left wrist).
    pub const LEFT_HAND: usize = 22;
    /// SMPL joint 23, the right hand (child of right wrist).
    pub const RIGHT_HAND: usize = 23;
}

/// SMPL joint names in index order.
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// Parent of each joint; the root (pelvis) has none. Every parent index is smaller than its child's, so a
/// front-to-back pass visits parents first.
pub const PARENTS: [Option<usize>; JOINT_COUNT] = [
    None,
    Some(0),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(9),
    Some(9),
    Some(12),
    Some(13),
    Some(14),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
    Some(20),
    Some(21),
];

/// The joint that mirrors each joint under a left/right swap.
pub const MIRROR: [usize; JOINT_COUNT] = [
    0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22,
];

/// Bones as (parent, child) pairs, in child order (bone `b` ends at joint `b + 1`).
pub fn bones() -> impl Iterator<Item = (usize, usize)> {
    (1..JOINT_COUNT).filter_map(|child| PARENTS[child].map(|parent| (parent, child)))
}

/// Index of a joint by its SMPL name.
pub fn joint_index(name: &str) -> Option<usize> {
    JOINT_NAMES.iter().position(|candidate| *candidate == name)
}

/// Unit direction of each joint from its parent in the rest pose, in the body frame (x forward, y left, z up).
///
/// These are the rest directions of the reference smoother's forward kinematics (SMOOTHING.md), moved from its
/// y-up frame (x = the performer's left, z = forward) into ours by (x, y, z)ᵧ ↦ (z, x, y). Two deliberate
/// departures: the head points up from the neck instead of collapsing onto it (the reference's defect), and the
/// feet point forward (the reference's (0, 0, −1) points backwards). The root's entry is unused.
pub const REST_DIRECTIONS: [[f64; 3]; JOINT_COUNT] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.0, -1.0],
    [0.0, 0.0, -1.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0],
    [0.0, 0.0, -1.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0],
    [0.0, 0.0, -1.0],
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
];

/// Joint positions from a root position, one rotation per joint relative to its parent's, and bone lengths.
///
/// `global[j] = global[parent]·local[j]`, visited root-outward; `p[j] = p[parent] + global[parent]·rest_dir[j]·len`.
/// `bone_lengths[b]` is the bone ending at joint `b + 1`, as in [`bones`].
pub fn forward_kinematics(
    root_in_body: Vector3<f64>,
    local_rotations: &[UnitQuaternion<f64>; JOINT_COUNT],
    bone_lengths: &[f64; BONE_COUNT],
) -> Pose {
    let mut rest_offsets = [Vector3::zeros(); JOINT_COUNT];
    for (_, child) in bones() {
        rest_offsets[child] = Vector3::from(REST_DIRECTIONS[child]) * bone_lengths[child - 1];
    }
    forward_kinematics_from_offsets(root_in_body, local_rotations, &rest_offsets)
}

/// [`forward_kinematics`] on any rest skeleton: `rest_offsets[j]` is joint j's offset from its parent in the rest
/// pose (the root's entry is unused). `p[j] = p[parent] + global[parent]·rest_offsets[j]`.
pub fn forward_kinematics_from_offsets(
    root_in_body: Vector3<f64>,
    local_rotations: &[UnitQuaternion<f64>; JOINT_COUNT],
    rest_offsets: &[Vector3<f64>; JOINT_COUNT],
) -> Pose {
    let mut global = [UnitQuaternion::identity(); JOINT_COUNT];
    let mut joints_in_body = [Vector3::zeros(); JOINT_COUNT];
    joints_in_body[0] = root_in_body;
    global[0] = local_rotations[0];
    for (parent, child) in bones() {
        global[child] = global[parent] * local_rotations[child];
        joints_in_body[child] = joints_in_body[parent] + global[parent] * rest_offsets[child];
    }
    joints_in_body
}

/// Length of every bone (parent to child distance), in the units of the pose, in [`bones`] order.
pub fn bone_lengths(pose: &Pose) -> [f64; BONE_COUNT] {
    let mut lengths = [0.0; BONE_COUNT];
    for (parent, child) in bones() {
        lengths[child - 1] = (pose[child] - pose[parent]).norm();
    }
    lengths
}

/// The pose with every bone rescaled to `bone_lengths` (in [`bones`] order), keeping each bone's direction.
///
/// Visited root-outward, so a child moves with its re-placed parent: this is the nearest pose, bone by bone, that
/// has exactly the given skeleton. A bone of zero length in `pose` takes its rest direction.
pub fn with_bone_lengths(pose: &Pose, bone_lengths: &[f64; BONE_COUNT]) -> Pose {
    let mut rebuilt = *pose;
    for (parent, child) in bones() {
        let offset = pose[child] - pose[parent];
        let direction = offset
            .try_normalize(1e-12)
            .unwrap_or_else(|| Vector3::from(REST_DIRECTIONS[child]));
        rebuilt[child] = rebuilt[parent] + direction * bone_lengths[child - 1];
    }
    rebuilt
}

/// Sweeps of [`nearest_with_bone_lengths`]: on the SMPL tree the largest remaining length error falls below
/// 0.1 mm within this many from errors of several centimetres.
const PROJECTION_SWEEPS: usize = 12;

/// A pose with exactly the given skeleton that stays near `pose` everywhere, not only at the root.
///
/// [`with_bone_lengths`] keeps the root and every bone's direction, so a length error near the root moves every
/// joint below it, and the hands and feet carry the sum. Here each bone first shares its length error between its
/// two ends (Gauss–Seidel sweeps over the tree, every joint weighted alike), which spreads the correction over the
/// whole body; a last root-outward pass makes the lengths exact. (Weighting each end by its predicted variance
/// was measured too and changed no result by more than 0.05 mm, so the simpler rule stays.)
pub fn nearest_with_bone_lengths(pose: &Pose, bone_lengths: &[f64; BONE_COUNT]) -> Pose {
    let mut projected = *pose;
    for _ in 0..PROJECTION_SWEEPS {
        for (parent, child) in bones() {
            let offset = projected[child] - projected[parent];
            let direction = offset
                .try_normalize(1e-12)
                .unwrap_or_else(|| Vector3::from(REST_DIRECTIONS[child]));
            let correction = direction * ((offset.norm() - bone_lengths[child - 1]) * 0.5);
            projected[parent] += correction;
            projected[child] -= correction;
        }
    }
    with_bone_lengths(&projected, bone_lengths)
}

/// The rigid motion (rotation + translation, no scale, never a reflection) that best maps `source` onto
/// `target` in the least-squares sense (Kabsch).
pub fn rigid_alignment(source: &Pose, target: &Pose) -> Isometry3<f64> {
    let count = JOINT_COUNT as f64;
    let source_centroid = source.iter().sum::<Vector3<f64>>() / count;
    let target_centroid = target.iter().sum::<Vector3<f64>>() / count;
    let mut covariance = Matrix3::zeros();
    for (s, t) in source.iter().zip(target) {
        covariance += (t - target_centroid) * (s - source_centroid).transpose();
    }
    let svd = covariance.svd(true, true);
    let rotation = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            // A negative determinant means the best orthogonal map is a reflection; flip the weakest axis instead.
            let sign = (u * v_t).determinant().signum();
            let correction = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, sign));
            u * correction * v_t
        }
        _ => Matrix3::identity(),
    };
    let rotation = Rotation3::from_matrix_unchecked(rotation);
    let translation = target_centroid - rotation * source_centroid;
    Isometry3::from_parts(
        Translation3::from(translation),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// `source` moved by its [`rigid_alignment`] onto `target`.
pub fn rigidly_aligned(source: &Pose, target: &Pose) -> Pose {
    let alignment = rigid_alignment(source, target);
    source.map(|joint| alignment.transform_point(&Point3::from(joint)).coords)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn with_bone_lengths_sets_lengths_and_keeps_directions() {
        let mut pose = [Vector3::zeros(); JOINT_COUNT];
        for (j, joint) in pose.iter_mut().enumerate() {
            let t = j as f64;
            *joint = Vector3::new(t.sin(), (1.7 * t).cos(), 0.3 * t);
        }
        let mut wanted = [0.0; BONE_COUNT];
        for (b, length) in wanted.iter_mut().enumerate() {
            *length = 0.05 + 0.01 * b as f64;
        }
        let rebuilt = with_bone_lengths(&pose, &wanted);
        assert_eq!(rebuilt[0], pose[0]);
        for ((parent, child), (got, want)) in bones().zip(bone_lengths(&rebuilt).iter().zip(wanted))
        {
            assert!((got - want).abs() < 1e-12, "bone {child}: {got} vs {want}");
            let before = (pose[child] - pose[parent]).normalize();
            let after = (rebuilt[child] - rebuilt[parent]).normalize();
            assert!((before - after).norm() < 1e-12);
        }
    }

    #[test]
    fn nearest_projection_is_exact_and_moves_the_body_less_than_root_outward() {
        // A rest body whose spine bones are 3 cm too long: root-outward re-placing shifts the whole upper body.
        let mut true_lengths = [0.0; BONE_COUNT];
        for (b, length) in true_lengths.iter_mut().enumerate() {
            *length = 0.08 + 0.004 * b as f64;
        }
        let rotations = [UnitQuaternion::identity(); JOINT_COUNT];
        let mut stretched_lengths = true_lengths;
        for spine in [joint::SPINE1, joint::SPINE2, joint::SPINE3] {
            stretched_lengths[spine - 1] += 0.03;
        }
        let observed = forward_kinematics(Vector3::zeros(), &rotations, &stretched_lengths);
        let displacement = |pose: &Pose| -> f64 {
            pose.iter()
                .zip(&observed)
                .map(|(a, b)| (a - b).norm_squared())
                .sum()
        };
        let nearest = nearest_with_bone_lengths(&observed, &true_lengths);
        let outward = with_bone_lengths(&observed, &true_lengths);
        for (got, want) in bone_lengths(&nearest).iter().zip(true_lengths) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
        assert!(
            displacement(&nearest) < 0.6 * displacement(&outward),
            "nearest {} m2, root-outward {} m2",
            displacement(&nearest),
            displacement(&outward)
        );
    }

    #[test]
    fn parents_precede_children_and_mirror_is_an_involution() {
        for (child, parent) in PARENTS.iter().enumerate() {
            if let Some(parent) = parent {
                assert!(*parent < child);
            }
        }
        for j in 0..JOINT_COUNT {
            assert_eq!(MIRROR[MIRROR[j]], j);
            assert_eq!(PARENTS[MIRROR[j]].map(|p| MIRROR[p]), PARENTS[j]);
        }
        assert_eq!(bones().count(), BONE_COUNT);
    }

    #[test]
    fn table_matches_the_shared_reference() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/data/reference/smpl24_skeleton.derived.json"
        );
        let Ok(text) = std::fs::read_to_string(path) else {
            crate::test_support::skip(&format!(
                "{path} is missing; the SMPL table was not compared with the shared reference"
            ));
            return;
        };
        let reference: serde_json::Value =
            serde_json::from_str(&text).expect("reference JSON parses");
        let names: Vec<&str> = reference["joint_names"]
            .as_array()
            .expect("joint_names")
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        assert_eq!(names, JOINT_NAMES);
        let parents: Vec<i64> = reference["parents"]
            .as_array()
            .expect("parents")
            .iter()
            .filter_map(|v| v.as_i64())
            .collect();
        let ours: Vec<i64> = PARENTS.iter().map(|p| p.map_or(-1, |p| p as i64)).collect();
        assert_eq!(parents, ours);
    }

    fn sample_pose() -> Pose {
        let mut pose = [Vector3::zeros(); JOINT_COUNT];
        for (j, joint) in pose.iter_mut().enumerate() {
            let t = j as f64;
            *joint = Vector3::new((t * 0.7).sin(), (t * 1.3).cos() * 0.5, t * 0.05);
        }
        pose
    }

    #[test]
    fn forward_kinematics_places_children_along_rotated_rest_directions() {
        let lengths = [0.1; BONE_COUNT];
        let identity = [UnitQuaternion::identity(); JOINT_COUNT];
        let root = Vector3::new(1.0, 2.0, 3.0);
        let rest = forward_kinematics(root, &identity, &lengths);
        // Pelvis -> spine1 -> spine2 -> spine3 -> neck -> head all point up.
        assert!((rest[joint::HEAD] - root - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-12);
        assert!(rest[joint::LEFT_WRIST].y > rest[joint::RIGHT_WRIST].y);
        // A quarter turn about z at the root turns the left arm to point backwards.
        let mut turned = identity;
        turned[0] =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let pose = forward_kinematics(root, &turned, &lengths);
        let arm = pose[joint::LEFT_SHOULDER] - pose[joint::LEFT_COLLAR];
        assert!((arm - Vector3::new(-0.1, 0.0, 0.0)).norm() < 1e-12);
        let measured = bone_lengths(&pose);
        assert!(measured.iter().all(|l| (l - 0.1).abs() < 1e-12));
    }

    #[test]
    fn rigid_alignment_recovers_a_rotation_and_never_reflects() {
        let source = sample_pose();
        let motion = Isometry3::new(Vector3::new(0.3, -0.2, 1.0), Vector3::new(0.4, -1.1, 0.7));
        let target = source.map(|p| motion.transform_point(&Point3::from(p)).coords);
        let aligned = rigidly_aligned(&source, &target);
        for (a, t) in aligned.iter().zip(&target) {
            assert!((a - t).norm() < 1e-9);
        }
        let mirrored = source.map(|p| Vector3::new(p.x, -p.y, p.z));
        let alignment = rigid_alignment(&source, &mirrored);
        assert!(
            alignment
                .rotation
                .to_rotation_matrix()
                .matrix()
                .determinant()
                > 0.0
        );
    }
}
