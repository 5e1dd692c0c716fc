//! The three motion-capture rigs in the shared data and how each maps onto SMPL-24.
//!
//! Every SMPL joint is either a rig joint's origin or a point on the line through two rig joints that are rigidly
//! connected (the second is a child of the first, or both sit on one segment), so that every SMPL bone length stays
//! constant over a clip. Left and right are the performer's own, as the rigs name them (`_L`, `Left`, `L_`).

use super::MotionError;

/// Where one SMPL joint comes from.
#[derive(Clone, Copy, Debug)]
pub enum Source {
    /// A rig joint's origin.
    Joint(&'static str),
    /// `from + t·(to − from)` between two rig joint origins; `t > 1` extends past `to`.
    Lerp {
        /// The rig joint at `t = 0`.
        from: &'static str,
        /// The rig joint at `t = 1`.
        to: &'static str,
        /// Where between (or beyond) them.
        t: f64,
    },
}

use Source::{Joint, Lerp};

/// A rig this crate can read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Rig {
    /// Bandai Namco Research Motion Dataset 1 and 2: 22 joints, six channels each, centimetres, Y-up.
    BandaiNamco,
    /// CMU mocap retargeted in iClone onto the 100-joint "CC_Base" character: centimetres, Y-up.
    CcBase,
    /// The raw 31-joint CMU skeleton (cgspeed BVH): CMU length units, Y-up.
    Cmu31,
}

impl Rig {
    /// Recognises a rig from its joint names: the first whose map finds every joint it reads.
    pub fn detect(joint_names: &[&str]) -> Option<Rig> {
        [Rig::BandaiNamco, Rig::CcBase, Rig::Cmu31]
            .into_iter()
            .find(|rig| {
                rig.required_joints()
                    .iter()
                    .all(|j| joint_names.contains(j))
            })
    }

    /// Metres per file length unit.
    pub fn metres_per_unit(self) -> f64 {
        match self {
            Rig::BandaiNamco | Rig::CcBase => 0.01,
            // The cgspeed conversion of CMU data scales inches by 0.45: 0.0254 / 0.45 = 0.05644 m per unit.
            Rig::Cmu31 => 0.05644,
        }
    }

    /// The SMPL-24 map, indexed like [`crate::skeleton::JOINT_NAMES`].
    pub fn smpl_map(self) -> &'static [Source; crate::skeleton::JOINT_COUNT] {
        match self {
            Rig::BandaiNamco => &BANDAI_NAMCO,
            Rig::CcBase => &CC_BASE,
            Rig::Cmu31 => &CMU31,
        }
    }

    /// Every rig joint the map reads.
    pub fn required_joints(self) -> Vec<&'static str> {
        let mut names = Vec::new();
        for source in self.smpl_map() {
            match *source {
                Joint(name) => names.push(name),
                Lerp { from, to, .. } => names.extend([from, to]),
            }
        }
        names
    }

    /// The rig's human-readable name (for messages).
    pub fn name(self) -> &'static str {
        match self {
            Rig::BandaiNamco => "Bandai Namco 22-joint",
            Rig::CcBase => "iClone CC_Base",
            Rig::Cmu31 => "raw CMU 31-joint",
        }
    }
}

/// Bandai Namco: SMPL has three spine joints, the rig two (Spine, Chest) above Hips, so spine1 is the midpoint of
/// Hips→Spine (both fixed on the Hips segment). The rig's hands end at the wrist, so the SMPL hand is the wrist
/// pushed on along the forearm by 35 % of its length (≈ 8 cm, SMPL's wrist-to-knuckle distance).
const BANDAI_NAMCO: [Source; 24] = [
    Joint("Hips"),
    Joint("UpperLeg_L"),
    Joint("UpperLeg_R"),
    Lerp {
        from: "Hips",
        to: "Spine",
        t: 0.5,
    },
    Joint("LowerLeg_L"),
    Joint("LowerLeg_R"),
    Joint("Spine"),
    Joint("Foot_L"),
    Joint("Foot_R"),
    Joint("Chest"),
    Joint("Toes_L"),
    Joint("Toes_R"),
    Joint("Neck"),
    Joint("Shoulder_L"),
    Joint("Shoulder_R"),
    Joint("Head"),
    Joint("UpperArm_L"),
    Joint("UpperArm_R"),
    Joint("LowerArm_L"),
    Joint("LowerArm_R"),
    Joint("Hand_L"),
    Joint("Hand_R"),
    Lerp {
        from: "LowerArm_L",
        to: "Hand_L",
        t: 1.35,
    },
    Lerp {
        from: "LowerArm_R",
        to: "Hand_R",
        t: 1.35,
    },
];

/// iClone CC_Base: every SMPL joint but the head has a rig joint; twist, share, finger, face and toe bones are
/// ignored. The SMPL hand is the middle-finger knuckle (`Mid1`). The head hangs off a second neck bone
/// (NeckTwist01 → NeckTwist02 → Head) whose rotation would make the SMPL neck→head length vary by up to 7 mm, so
/// the SMPL head is NeckTwist01→NeckTwist02 extended to the head's rest distance: (3.81 + 4.12) / 3.81 = 2.08.
const CC_BASE: [Source; 24] = [
    Joint("CC_Base_Pelvis"),
    Joint("CC_Base_L_Thigh"),
    Joint("CC_Base_R_Thigh"),
    Joint("CC_Base_Waist"),
    Joint("CC_Base_L_Calf"),
    Joint("CC_Base_R_Calf"),
    Joint("CC_Base_Spine01"),
    Joint("CC_Base_L_Foot"),
    Joint("CC_Base_R_Foot"),
    Joint("CC_Base_Spine02"),
    Joint("CC_Base_L_ToeBase"),
    Joint("CC_Base_R_ToeBase"),
    Joint("CC_Base_NeckTwist01"),
    Joint("CC_Base_L_Clavicle"),
    Joint("CC_Base_R_Clavicle"),
    Lerp {
        from: "CC_Base_NeckTwist01",
        to: "CC_Base_NeckTwist02",
        t: 2.08,
    },
    Joint("CC_Base_L_Upperarm"),
    Joint("CC_Base_R_Upperarm"),
    Joint("CC_Base_L_Forearm"),
    Joint("CC_Base_R_Forearm"),
    Joint("CC_Base_L_Hand"),
    Joint("CC_Base_R_Hand"),
    Joint("CC_Base_L_Mid1"),
    Joint("CC_Base_R_Mid1"),
];

/// Raw CMU: the rig has two spine segments (Spine, Spine1) above the zero-length LowerBack, so spine2 is the
/// midpoint of Spine→Spine1; the collar bones start at zero-length LeftShoulder/RightShoulder joints at Spine1, so
/// the SMPL collar is the midpoint of LeftShoulder→LeftArm. The SMPL hand is the `LFingers`/`RFingers` origin.
const CMU31: [Source; 24] = [
    Joint("Hips"),
    Joint("LeftUpLeg"),
    Joint("RightUpLeg"),
    Joint("Spine"),
    Joint("LeftLeg"),
    Joint("RightLeg"),
    Lerp {
        from: "Spine",
        to: "Spine1",
        t: 0.5,
    },
    Joint("LeftFoot"),
    Joint("RightFoot"),
    Joint("Spine1"),
    Joint("LeftToeBase"),
    Joint("RightToeBase"),
    Joint("Neck1"),
    Lerp {
        from: "LeftShoulder",
        to: "LeftArm",
        t: 0.5,
    },
    Lerp {
        from: "RightShoulder",
        to: "RightArm",
        t: 0.5,
    },
    Joint("Head"),
    Joint("LeftArm"),
    Joint("RightArm"),
    Joint("LeftForeArm"),
    Joint("RightForeArm"),
    Joint("LeftHand"),
    Joint("RightHand"),
    Joint("LFingers"),
    Joint("RFingers"),
];

/// Resolves a map to rig joint indices once per file.
pub(crate) fn resolve(
    rig: Rig,
    index_of: impl Fn(&str) -> Option<usize>,
    file: &std::path::Path,
) -> Result<Vec<(usize, usize, f64)>, MotionError> {
    let lookup = |name: &'static str| {
        index_of(name).ok_or_else(|| MotionError::MissingJoint {
            file: file.to_path_buf(),
            rig: rig.name(),
            joint: name,
        })
    };
    rig.smpl_map()
        .iter()
        .map(|source| match *source {
            Joint(name) => lookup(name).map(|i| (i, i, 0.0)),
            Lerp { from, to, t } => Ok((lookup(from)?, lookup(to)?, t)),
        })
        .collect()
}
