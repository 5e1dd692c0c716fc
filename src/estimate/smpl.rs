//! BlazePose-33 landmarks → the 24 SMPL joints (../shared/data/reference/blazepose33_to_smpl24.md).
//!
//! Twelve joints are BlazePose landmarks as they are (hips, knees, ankles, shoulders, elbows, wrists). The other
//! twelve are interpolated; where the interpolation is a relation *between SMPL joints* it is fitted against the two
//! published SMPL rest layouts in ../shared/data/reference/smpl24_skeleton.derived.json (the test
//! `fractions_match_the_smpl_rest_layouts` re-fits them and fails if a constant drifts):
//! - spine1/2/3 along pelvis → neck: 0.227 / 0.486 / 0.588 (layouts: 0.239/0.216, 0.493/0.479, 0.598/0.577);
//! - collar = neck + 0.424·(shoulder − neck) + 0.139·(pelvis − neck): the SMPL collar joint sits ~0.4 of the way to the
//!   shoulder and ~9 cm below the neck (the sternoclavicular joint), not on the neck–shoulder line.
//!
//! Relations *between BlazePose landmarks and SMPL joints* (pelvis vs the hip landmarks, neck vs shoulders and ears,
//! foot vs toe tip, hand vs knuckles) need paired BlazePose/SMPL data, which this project does not have (the data
//! folder holds BVH mocap, no images with SMPL fits), so the reference fractions are kept:
//! - pelvis = mid-hip (23, 24);
//! - neck = mid-shoulder + 0.25·(mid-ear − mid-shoulder);
//! - head = mid-ear (7, 8);
//! - foot = ankle + 0.6·(foot index − ankle);
//! - hand = mid(pinky 17/18, index 19/20).

use nalgebra::Vector3;

use crate::skeleton::{JOINT_COUNT, Pose, joint};

/// BlazePose landmark indices (BLAZEPOSE.md §7); only this module maps them, so they stay inside the crate.
pub(crate) mod landmark {
    pub const LEFT_EAR: usize = 7;
    pub const RIGHT_EAR: usize = 8;
    pub const LEFT_SHOULDER: usize = 11;
    pub const RIGHT_SHOULDER: usize = 12;
    pub const LEFT_ELBOW: usize = 13;
    pub const RIGHT_ELBOW: usize = 14;
    pub const LEFT_WRIST: usize = 15;
    pub const RIGHT_WRIST: usize = 16;
    pub const LEFT_PINKY: usize = 17;
    pub const RIGHT_PINKY: usize = 18;
    pub const LEFT_INDEX: usize = 19;
    pub const RIGHT_INDEX: usize = 20;
    pub const LEFT_HIP: usize = 23;
    pub const RIGHT_HIP: usize = 24;
    pub const LEFT_KNEE: usize = 25;
    pub const RIGHT_KNEE: usize = 26;
    pub const LEFT_ANKLE: usize = 27;
    pub const RIGHT_ANKLE: usize = 28;
    pub const LEFT_FOOT_INDEX: usize = 31;
    pub const RIGHT_FOOT_INDEX: usize = 32;
}

/// Body landmarks of BlazePose GHUM (the length of every landmark array this module reads).
pub const BLAZEPOSE_LANDMARKS: usize = 33;

/// SMPL joints that are one BlazePose landmark each: (SMPL joint, landmark).
pub const DIRECT: [(usize, usize); 12] = [
    (joint::LEFT_HIP, landmark::LEFT_HIP),
    (joint::RIGHT_HIP, landmark::RIGHT_HIP),
    (joint::LEFT_KNEE, landmark::LEFT_KNEE),
    (joint::RIGHT_KNEE, landmark::RIGHT_KNEE),
    (joint::LEFT_ANKLE, landmark::LEFT_ANKLE),
    (joint::RIGHT_ANKLE, landmark::RIGHT_ANKLE),
    (joint::LEFT_SHOULDER, landmark::LEFT_SHOULDER),
    (joint::RIGHT_SHOULDER, landmark::RIGHT_SHOULDER),
    (joint::LEFT_ELBOW, landmark::LEFT_ELBOW),
    (joint::RIGHT_ELBOW, landmark::RIGHT_ELBOW),
    (joint::LEFT_WRIST, landmark::LEFT_WRIST),
    (joint::RIGHT_WRIST, landmark::RIGHT_WRIST),
];

/// Spine1's fraction of the way from pelvis to neck (fitted, see the module note).
pub const SPINE1_FRACTION: f64 = 0.227;
/// Spine2's fraction of the way from pelvis to neck (fitted, as [`SPINE1_FRACTION`]).
pub const SPINE2_FRACTION: f64 = 0.486;
/// Spine3's fraction of the way from pelvis to neck (fitted, as [`SPINE1_FRACTION`]).
pub const SPINE3_FRACTION: f64 = 0.588;
/// Collar = neck + a·(shoulder − neck) + b·(pelvis − neck) (fitted).
pub const COLLAR_TOWARD_SHOULDER: f64 = 0.424;
/// The `b` of [`COLLAR_TOWARD_SHOULDER`]'s formula: the collar's pull from the neck toward the pelvis (fitted).
pub const COLLAR_TOWARD_PELVIS: f64 = 0.139;
/// Neck = mid-shoulder + this · (mid-ear − mid-shoulder) (reference value, kept).
pub const NECK_TOWARD_EARS: f64 = 0.25;
/// Foot = ankle + this · (foot index − ankle) (reference value, kept).
pub const FOOT_TOWARD_TOE: f64 = 0.6;

fn lerp(a: &Vector3<f64>, b: &Vector3<f64>, t: f64) -> Vector3<f64> {
    a + (b - a) * t
}

fn mid(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    (a + b) * 0.5
}

/// The SMPL-24 joints from 33 BlazePose points (any frame and unit; the result is in the same).
pub fn smpl24_from_blazepose(points: &[Vector3<f64>; BLAZEPOSE_LANDMARKS]) -> Pose {
    use landmark as l;
    let mut pose: Pose = [Vector3::zeros(); JOINT_COUNT];
    for (smpl, blaze) in DIRECT {
        pose[smpl] = points[blaze];
    }
    let p = |i: usize| &points[i];
    let pelvis = mid(p(l::LEFT_HIP), p(l::RIGHT_HIP));
    let mid_shoulder = mid(p(l::LEFT_SHOULDER), p(l::RIGHT_SHOULDER));
    let mid_ear = mid(p(l::LEFT_EAR), p(l::RIGHT_EAR));
    let neck = lerp(&mid_shoulder, &mid_ear, NECK_TOWARD_EARS);
    pose[joint::PELVIS] = pelvis;
    pose[joint::SPINE1] = lerp(&pelvis, &neck, SPINE1_FRACTION);
    pose[joint::SPINE2] = lerp(&pelvis, &neck, SPINE2_FRACTION);
    pose[joint::SPINE3] = lerp(&pelvis, &neck, SPINE3_FRACTION);
    pose[joint::NECK] = neck;
    pose[joint::HEAD] = mid_ear;
    let collar = |shoulder: &Vector3<f64>| {
        neck + (shoulder - neck) * COLLAR_TOWARD_SHOULDER + (pelvis - neck) * COLLAR_TOWARD_PELVIS
    };
    pose[joint::LEFT_COLLAR] = collar(p(l::LEFT_SHOULDER));
    pose[joint::RIGHT_COLLAR] = collar(p(l::RIGHT_SHOULDER));
    pose[joint::LEFT_FOOT] = lerp(p(l::LEFT_ANKLE), p(l::LEFT_FOOT_INDEX), FOOT_TOWARD_TOE);
    pose[joint::RIGHT_FOOT] = lerp(p(l::RIGHT_ANKLE), p(l::RIGHT_FOOT_INDEX), FOOT_TOWARD_TOE);
    pose[joint::LEFT_HAND] = mid(p(l::LEFT_PINKY), p(l::LEFT_INDEX));
    pose[joint::RIGHT_HAND] = mid(p(l::RIGHT_PINKY), p(l::RIGHT_INDEX));
    pose
}

/// The landmarks each SMPL joint is made from (its visibility is their minimum).
pub fn sources(smpl_joint: usize) -> &'static [usize] {
    use landmark as l;
    const TRUNK: &[usize] = &[
        l::LEFT_HIP,
        l::RIGHT_HIP,
        l::LEFT_SHOULDER,
        l::RIGHT_SHOULDER,
    ];
    match smpl_joint {
        joint::LEFT_HIP => &[l::LEFT_HIP],
        joint::RIGHT_HIP => &[l::RIGHT_HIP],
        joint::LEFT_KNEE => &[l::LEFT_KNEE],
        joint::RIGHT_KNEE => &[l::RIGHT_KNEE],
        joint::LEFT_ANKLE => &[l::LEFT_ANKLE],
        joint::RIGHT_ANKLE => &[l::RIGHT_ANKLE],
        joint::LEFT_SHOULDER => &[l::LEFT_SHOULDER],
        joint::RIGHT_SHOULDER => &[l::RIGHT_SHOULDER],
        joint::LEFT_ELBOW => &[l::LEFT_ELBOW],
        joint::RIGHT_ELBOW => &[l::RIGHT_ELBOW],
        joint::LEFT_WRIST => &[l::LEFT_WRIST],
        joint::RIGHT_WRIST => &[l::RIGHT_WRIST],
        joint::PELVIS => &[l::LEFT_HIP, l::RIGHT_HIP],
        joint::SPINE1 | joint::SPINE2 | joint::SPINE3 => TRUNK,
        joint::NECK => &[
            l::LEFT_SHOULDER,
            l::RIGHT_SHOULDER,
            l::LEFT_EAR,
            l::RIGHT_EAR,
        ],
        joint::HEAD => &[l::LEFT_EAR, l::RIGHT_EAR],
        joint::LEFT_COLLAR => &[l::LEFT_SHOULDER, l::LEFT_HIP, l::RIGHT_HIP],
        joint::RIGHT_COLLAR => &[l::RIGHT_SHOULDER, l::LEFT_HIP, l::RIGHT_HIP],
        joint::LEFT_FOOT => &[l::LEFT_ANKLE, l::LEFT_FOOT_INDEX],
        joint::RIGHT_FOOT => &[l::RIGHT_ANKLE, l::RIGHT_FOOT_INDEX],
        joint::LEFT_HAND => &[l::LEFT_PINKY, l::LEFT_INDEX],
        joint::RIGHT_HAND => &[l::RIGHT_PINKY, l::RIGHT_INDEX],
        _ => &[],
    }
}

/// Per-SMPL-joint visibility: the least visible of the landmarks it is made from.
pub fn smpl24_visibility(visibility: &[f64; BLAZEPOSE_LANDMARKS]) -> [f64; JOINT_COUNT] {
    std::array::from_fn(|j| {
        sources(j)
            .iter()
            .map(|&i| visibility[i])
            .fold(1.0, f64::min)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_joints_copy_and_interpolated_ones_sit_between() {
        let points: [Vector3<f64>; 33] =
            std::array::from_fn(|i| Vector3::new(i as f64, 2.0 * i as f64, -(i as f64)));
        let pose = smpl24_from_blazepose(&points);
        for (smpl, blaze) in DIRECT {
            assert_eq!(pose[smpl], points[blaze]);
        }
        assert_eq!(pose[joint::PELVIS], Vector3::new(23.5, 47.0, -23.5));
        assert_eq!(pose[joint::HEAD], Vector3::new(7.5, 15.0, -7.5));
        let neck_x = 11.5 + 0.25 * (7.5 - 11.5);
        assert!((pose[joint::NECK].x - neck_x).abs() < 1e-12);
        let spine2_x = 23.5 + SPINE2_FRACTION * (neck_x - 23.5);
        assert!((pose[joint::SPINE2].x - spine2_x).abs() < 1e-12);
        assert_eq!(pose[joint::LEFT_HAND], Vector3::new(18.0, 36.0, -18.0));
    }

    #[test]
    fn visibility_of_an_interpolated_joint_is_its_weakest_source() {
        let mut visibility = [0.9; 33];
        visibility[landmark::LEFT_PINKY] = 0.2;
        let per_joint = smpl24_visibility(&visibility);
        assert_eq!(per_joint[joint::LEFT_HAND], 0.2);
        assert_eq!(per_joint[joint::RIGHT_HAND], 0.9);
        assert_eq!(per_joint[joint::LEFT_WRIST], 0.9);
        assert!((0..JOINT_COUNT).all(|j| !sources(j).is_empty()));
    }

    /// Re-fits the SMPL-internal fractions from the two rest layouts of the reference data and checks the constants.
    #[test]
    fn fractions_match_the_smpl_rest_layouts() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/data/reference/smpl24_skeleton.derived.json"
        );
        let Ok(text) = std::fs::read_to_string(path) else {
            crate::test_support::skip(&format!("{path} is missing"));
            return;
        };
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        let layouts = [
            &json["rest_offsets_EDGE"]["global_positions_pelvis_origin"],
            &json["rest_joints_neutral_betas0_22"]["absolute"],
        ];
        let read = |layout: &serde_json::Value, j: usize| {
            let p = &layout[j];
            Vector3::new(
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            )
        };
        let mut spine = [0.0; 3];
        // Normal equations of collar − neck = a·(shoulder − neck) + b·(pelvis − neck) over both layouts and sides.
        let (mut aa, mut ab, mut bb, mut ra, mut rb) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for layout in layouts {
            let pelvis = read(layout, joint::PELVIS);
            let neck = read(layout, joint::NECK);
            let axis = neck - pelvis;
            for (k, j) in [joint::SPINE1, joint::SPINE2, joint::SPINE3]
                .iter()
                .enumerate()
            {
                spine[k] += (read(layout, *j) - pelvis).dot(&axis) / axis.norm_squared() / 2.0;
            }
            for (collar, shoulder) in [
                (joint::LEFT_COLLAR, joint::LEFT_SHOULDER),
                (joint::RIGHT_COLLAR, joint::RIGHT_SHOULDER),
            ] {
                let a = read(layout, shoulder) - neck;
                let b = pelvis - neck;
                let r = read(layout, collar) - neck;
                aa += a.dot(&a);
                ab += a.dot(&b);
                bb += b.dot(&b);
                ra += r.dot(&a);
                rb += r.dot(&b);
            }
        }
        let det = aa * bb - ab * ab;
        let toward_shoulder = (ra * bb - rb * ab) / det;
        let toward_pelvis = (aa * rb - ab * ra) / det;
        let constants = [SPINE1_FRACTION, SPINE2_FRACTION, SPINE3_FRACTION];
        for (fitted, constant) in spine.iter().zip(constants) {
            assert!(
                (fitted - constant).abs() < 0.005,
                "spine fit {fitted} vs {constant}"
            );
        }
        assert!(
            (toward_shoulder - COLLAR_TOWARD_SHOULDER).abs() < 0.01,
            "collar fit {toward_shoulder}"
        );
        assert!(
            (toward_pelvis - COLLAR_TOWARD_PELVIS).abs() < 0.01,
            "collar fit {toward_pelvis}"
        );
    }
}
