//! Any humanoid BVH onto SMPL-24, by joint-name aliases and the hierarchy, for rigs without a table in [`super::rigs`].
//!
//! Names are normalised first: a namespace or prefix before the last `:` goes (`mixamorig:LeftArm`), so do known
//! prefixes (`mixamorig`, `CC_Base_`, `Bip01`, `joint_`), case and separators; a side comes from `Left`/`Right`
//! or `L`/`R` at either end (`LeftUpLeg`, `UpperArm_L`, `lhumerus`, `L_Thigh`, `left_knee`). The rest is looked up
//! in alias lists per body part, covering the cgspeed CMU names (`LeftUpLeg`, `LeftArm`, `LFingers`), the ASF
//! names and their BVH conversions (`lfemur`, `LeftHip`, `LeftKnee`, `Chest2`, `lowerneck`, `lhand`), Mixamo,
//! Bandai Namco, CC_Base and SMPL's own names. "Shoulder" is ambiguous: it is the collar bone in most rigs and the
//! upper arm in SMPL's naming, which is recognised by a `collar` joint being present.
//!
//! The hierarchy decides what names cannot: the spine joints are the joints on the path from the pelvis to the
//! neck (zero-length ones dropped), spread over SMPL's three; a missing SMPL hand becomes the wrist pushed on along
//! the forearm, as for the Bandai rig. Units follow from the rest pose's height; the up axis is the one the spine
//! points along at rest (Y or Z).
//!
//! A file that lacks a body part gets [`MotionError::Unmappable`] with every SMPL joint that found no match.

use nalgebra::Vector3;

use super::MotionError;
use super::bvh::Bvh;
use crate::skeleton::{JOINT_COUNT, JOINT_NAMES, joint};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// A joint name split into its side and its normalised base (`leftupleg` → Left, `upleg`).
fn normalise(name: &str) -> (Option<Side>, String) {
    let after_namespace = name.rsplit(':').next().unwrap_or(name);
    let mut text: String = after_namespace
        .to_ascii_lowercase()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    for prefix in [
        "mixamorig",
        "ccbase",
        "bip01",
        "bip001",
        "joint",
        "bone",
        "def",
    ] {
        if let Some(rest) = text.strip_prefix(prefix)
            && !rest.is_empty()
        {
            text = rest.to_string();
        }
    }
    for (side, word) in [(Side::Left, "left"), (Side::Right, "right")] {
        if let Some(rest) = text.strip_prefix(word) {
            return (Some(side), rest.to_string());
        }
        if let Some(rest) = text.strip_suffix(word) {
            return (Some(side), rest.to_string());
        }
    }
    // One-letter sides: only where the rest is a known body-part word, so `leg` or `root` keep their letters.
    let lowered_original = after_namespace.to_ascii_lowercase();
    for (side, letter) in [(Side::Left, 'l'), (Side::Right, 'r')] {
        if let Some(rest) = text.strip_prefix(letter)
            && is_part_word(rest)
        {
            return (Some(side), rest.to_string());
        }
        let separated_suffix = [
            format!("_{letter}"),
            format!(".{letter}"),
            format!(" {letter}"),
        ];
        if separated_suffix
            .iter()
            .any(|s| lowered_original.ends_with(s.as_str()))
            && let Some(rest) = text.strip_suffix(letter)
        {
            return (Some(side), rest.to_string());
        }
    }
    (None, text)
}

/// Every base word of the alias lists.
fn is_part_word(word: &str) -> bool {
    PARTS.iter().any(|(_, aliases)| aliases.contains(&word))
        || matches!(word, "hipjoint" | "clavicle" | "collar" | "shoulder")
}

/// Body parts and their base-name aliases, most specific first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    Pelvis,
    Thigh,
    Knee,
    Ankle,
    Toe,
    Neck,
    Head,
    UpperArm,
    Elbow,
    Wrist,
    HandEnd,
}

const PARTS: &[(Part, &[&str])] = &[
    (Part::Pelvis, &["hips", "pelvis", "hip", "root"]),
    (
        Part::Thigh,
        &["upleg", "upperleg", "thigh", "femur", "hip", "legupper"],
    ),
    (
        Part::Knee,
        &[
            "leg", "knee", "lowerleg", "calf", "shin", "tibia", "leglower",
        ],
    ),
    (Part::Ankle, &["ankle", "foot"]),
    (Part::Toe, &["toebase", "toes", "toe", "ball", "toe0"]),
    (
        Part::Neck,
        &["neck", "neck1", "lowerneck", "necktwist01", "neck01"],
    ),
    (Part::Head, &["head"]),
    (Part::UpperArm, &["arm", "upperarm", "humerus", "armupper"]),
    (
        Part::Elbow,
        &["forearm", "lowerarm", "elbow", "radius", "armlower"],
    ),
    (Part::Wrist, &["wrist", "hand"]),
    (
        Part::HandEnd,
        &[
            "fingers",
            "hand",
            "handmiddle1",
            "middle1",
            "mid1",
            "handindex1",
            "index1",
            "finger",
        ],
    ),
];

fn aliases(part: Part) -> &'static [&'static str] {
    PARTS
        .iter()
        .find(|(p, _)| *p == part)
        .map_or(&[], |(_, a)| *a)
}

/// Where one SMPL joint comes from: `from + t·(to − from)` between two joint indices.
pub(crate) type Source = (usize, usize, f64);

struct Names {
    parsed: Vec<(Option<Side>, String)>,
}

impl Names {
    /// The first joint (in alias order, then file order) with this side and one of these bases, skipping `avoid`.
    fn find(&self, side: Option<Side>, bases: &[&str], avoid: &[usize]) -> Option<usize> {
        bases.iter().find_map(|base| {
            self.parsed
                .iter()
                .enumerate()
                .position(|(i, (s, b))| *s == side && b == base && !avoid.contains(&i))
        })
    }

    fn has_base(&self, base: &str) -> bool {
        self.parsed.iter().any(|(_, b)| b == base)
    }
}

/// Rest-pose positions (offsets accumulated, no motion), file units and axes.
fn rest_positions(bvh: &Bvh) -> Vec<Vector3<f64>> {
    let mut positions: Vec<Vector3<f64>> = Vec::with_capacity(bvh.joints.len());
    for j in &bvh.joints {
        let parent = j
            .parent
            .and_then(|p| positions.get(p).copied())
            .unwrap_or_default();
        positions.push(parent + j.offset);
    }
    positions
}

/// The SMPL map of a humanoid BVH, its metres per file unit and whether the file is Z-up (else Y-up).
pub(crate) struct HumanoidMap {
    pub sources: Vec<Source>,
    pub metres_per_unit: f64,
    pub z_up: bool,
}

/// Maps a BVH's joints onto SMPL-24 (see the module note).
pub(crate) fn map(bvh: &Bvh) -> Result<HumanoidMap, MotionError> {
    let names = Names {
        parsed: bvh.joints.iter().map(|j| normalise(&j.name)).collect(),
    };
    let smpl_shoulder_naming = names.has_base("collar");
    let mut found: [Option<Source>; JOINT_COUNT] = [None; JOINT_COUNT];
    let at = |i: usize| (i, i, 0.0);
    let pelvis = names
        .find(None, aliases(Part::Pelvis), &[])
        .or_else(|| bvh.joints.iter().position(|j| j.parent.is_none()));
    let pelvis_index = pelvis.unwrap_or(0);
    found[joint::PELVIS] = pelvis.map(at);
    for (side, [hip, knee, ankle, foot, collar, shoulder, elbow, wrist, hand]) in [
        (
            Side::Left,
            [
                joint::LEFT_HIP,
                joint::LEFT_KNEE,
                joint::LEFT_ANKLE,
                joint::LEFT_FOOT,
                joint::LEFT_COLLAR,
                joint::LEFT_SHOULDER,
                joint::LEFT_ELBOW,
                joint::LEFT_WRIST,
                joint::LEFT_HAND,
            ],
        ),
        (
            Side::Right,
            [
                joint::RIGHT_HIP,
                joint::RIGHT_KNEE,
                joint::RIGHT_ANKLE,
                joint::RIGHT_FOOT,
                joint::RIGHT_COLLAR,
                joint::RIGHT_SHOULDER,
                joint::RIGHT_ELBOW,
                joint::RIGHT_WRIST,
                joint::RIGHT_HAND,
            ],
        ),
    ] {
        let s = Some(side);
        found[hip] = names.find(s, aliases(Part::Thigh), &[]).map(at);
        found[knee] = names.find(s, aliases(Part::Knee), &[]).map(at);
        // SMPL's own naming calls the toe joint `foot`: it is the toe wherever an `ankle` exists.
        let ankle_index = names.find(s, aliases(Part::Ankle), &[]);
        found[ankle] = ankle_index.map(at);
        let mut toe_bases = aliases(Part::Toe).to_vec();
        toe_bases.push("foot");
        found[foot] = names.find(s, &toe_bases, ankle_index.as_slice()).map(at);
        let (collar_bases, arm_bases): (&[&str], Vec<&str>) = if smpl_shoulder_naming {
            (&["collar", "clavicle"], vec!["shoulder", "upperarm", "arm"])
        } else {
            (
                &["clavicle", "collar", "shoulder"],
                aliases(Part::UpperArm).to_vec(),
            )
        };
        found[collar] = names.find(s, collar_bases, &[]).map(at);
        found[shoulder] = names.find(s, &arm_bases, &[]).map(at);
        found[elbow] = names.find(s, aliases(Part::Elbow), &[]).map(at);
        let wrist_index = names.find(s, aliases(Part::Wrist), &[]);
        found[wrist] = wrist_index.map(at);
        let hand_index = wrist_index.and_then(|w| names.find(s, aliases(Part::HandEnd), &[w]));
        found[hand] = match (hand_index, wrist_index, found[elbow]) {
            (Some(h), _, _) => Some(at(h)),
            // No knuckle joint: the wrist pushed on along the forearm by 35 % (as for the Bandai rig).
            (None, Some(w), Some((e, _, _))) => Some((e, w, 1.35)),
            _ => None,
        };
    }
    let neck = names.find(None, aliases(Part::Neck), &[]);
    found[joint::NECK] = neck.map(at);
    found[joint::HEAD] = names.find(None, aliases(Part::Head), &[]).map(at);

    let rest = rest_positions(bvh);
    let length = |a: usize, b: usize| (rest[a] - rest[b]).norm();
    let mut stature = 0.0f64;
    if let (Some(head), Some((ankle, _, _))) = (
        found[joint::HEAD].map(|s| s.0),
        found[joint::LEFT_ANKLE].or(found[joint::RIGHT_ANKLE]),
    ) {
        stature = length(head, ankle);
    }
    // The spine: the path from the pelvis up to the neck (or to the collars' parent), zero-length joints dropped.
    if let Some(neck) = neck {
        let mut path = Vec::new();
        let mut at_joint = bvh.joints[neck].parent;
        while let Some(j) = at_joint {
            if j == pelvis_index {
                break;
            }
            path.push(j);
            at_joint = bvh.joints[j].parent;
        }
        path.reverse();
        let tiny = 1e-3 * stature.max(1e-9);
        path.retain(|&j| bvh.joints[j].offset.norm() > tiny);
        let p = pelvis_index;
        let [s1, s2, s3] = match path.as_slice() {
            [] => [(p, neck, 0.25), (p, neck, 0.5), (p, neck, 0.75)],
            [a] => [(p, *a, 0.5), at(*a), (*a, neck, 0.5)],
            [a, b] => [(p, *a, 0.5), at(*a), at(*b)],
            [first, .., last] => [at(*first), at(path[path.len() / 2]), at(*last)],
        };
        if path.len() >= 3 && path.len() % 2 == 0 {
            // An even count has no middle joint: take the midpoint of the two middle ones.
            let (a, b) = (path[path.len() / 2 - 1], path[path.len() / 2]);
            found[joint::SPINE2] = Some((a, b, 0.5));
        } else {
            found[joint::SPINE2] = Some(s2);
        }
        found[joint::SPINE1] = Some(s1);
        found[joint::SPINE3] = Some(s3);
        // A rig without collar bones: halfway between the spine top and the upper arm.
        for (collar, shoulder) in [
            (joint::LEFT_COLLAR, joint::LEFT_SHOULDER),
            (joint::RIGHT_COLLAR, joint::RIGHT_SHOULDER),
        ] {
            if found[collar].is_none()
                && let Some((arm, _, _)) = found[shoulder]
            {
                found[collar] = Some((s3.0, arm, 0.5));
            }
        }
    }
    let missing: Vec<&'static str> = (0..JOINT_COUNT)
        .filter(|&j| found[j].is_none())
        .map(|j| JOINT_NAMES[j])
        .collect();
    if !missing.is_empty() {
        return Err(MotionError::Unmappable {
            file: bvh.path.clone(),
            missing: missing.join(", "),
            joints: bvh
                .joints
                .iter()
                .map(|j| j.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    let sources: Vec<Source> = found.iter().map(|s| s.unwrap_or((0, 0, 0.0))).collect();
    // Up: the axis the pelvis → neck direction follows at rest.
    let up = found[joint::NECK]
        .map(|(n, _, _)| rest[n] - rest[pelvis_index])
        .unwrap_or_else(Vector3::y);
    let z_up = up.z.abs() > up.y.abs();
    Ok(HumanoidMap {
        sources,
        metres_per_unit: metres_per_unit(stature),
        z_up,
    })
}

/// Metres per file unit from the rest pose's head-to-ankle distance (about 1.45 m for an adult): metres,
/// centimetres, inches, the cgspeed CMU unit (0.05644 m) or millimetres, whichever makes it most human.
fn metres_per_unit(head_to_ankle: f64) -> f64 {
    const TYPICAL_M: f64 = 1.45;
    if !(head_to_ankle.is_finite() && head_to_ankle > 0.0) {
        return 0.01;
    }
    [1.0, 0.01, 0.0254, 0.05644, 0.001]
        .into_iter()
        .min_by(|a, b| {
            let off = |s: f64| (head_to_ankle * s / TYPICAL_M).ln().abs();
            off(*a).total_cmp(&off(*b))
        })
        .unwrap_or(0.01)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_split_into_side_and_base() {
        let cases = [
            ("LeftUpLeg", Some(Side::Left), "upleg"),
            ("mixamorig:RightForeArm", Some(Side::Right), "forearm"),
            ("UpperArm_L", Some(Side::Left), "upperarm"),
            ("CC_Base_R_Thigh", Some(Side::Right), "thigh"),
            ("lhumerus", Some(Side::Left), "humerus"),
            ("rhand", Some(Side::Right), "hand"),
            ("left_knee", Some(Side::Left), "knee"),
            ("LFingers", Some(Side::Left), "fingers"),
            ("Chest2", None, "chest2"),
            ("lowerneck", None, "lowerneck"),
            ("Hips", None, "hips"),
            ("root", None, "root"),
        ];
        for (name, side, base) in cases {
            assert_eq!(normalise(name), (side, base.to_string()), "{name}");
        }
    }

    /// BVH text of a hierarchy given as (name, parent, offset) in file order, one frame of zero motion.
    fn bvh_text(joints: &[(&str, Option<usize>, [f64; 3])]) -> String {
        fn write(
            joints: &[(&str, Option<usize>, [f64; 3])],
            at: usize,
            depth: usize,
            out: &mut String,
        ) {
            let pad = "  ".repeat(depth);
            let (name, parent, [x, y, z]) = joints[at];
            let keyword = if parent.is_none() { "ROOT" } else { "JOINT" };
            out.push_str(&format!(
                "{pad}{keyword} {name}\n{pad}{{\n{pad}  OFFSET {x} {y} {z}\n"
            ));
            if parent.is_none() {
                out.push_str(&format!(
                    "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
                ));
            } else {
                out.push_str(&format!(
                    "{pad}  CHANNELS 3 Zrotation Xrotation Yrotation\n"
                ));
            }
            let children: Vec<usize> = (0..joints.len())
                .filter(|&c| joints[c].1 == Some(at))
                .collect();
            if children.is_empty() {
                out.push_str(&format!(
                    "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 1 0\n{pad}  }}\n"
                ));
            }
            for c in children {
                write(joints, c, depth + 1, out);
            }
            out.push_str(&format!("{pad}}}\n"));
        }
        let mut text = String::from("HIERARCHY\n");
        write(joints, 0, 0, &mut text);
        let channels = 6 + 3 * (joints.len() - 1);
        text.push_str(&format!(
            "MOTION\nFrames: 2\nFrame Time: 0.0333333\n{}\n{}\n",
            vec!["0"; channels].join(" "),
            vec!["0"; channels].join(" ")
        ));
        text
    }

    /// A humanoid in centimetres, Y-up, named by `name(part)`: pelvis, spine of `spine` joints, neck, head, and
    /// per side collar, upper arm, forearm, hand, [knuckle], thigh, shin, foot, toe.
    fn humanoid(name: &dyn Fn(&str) -> String, spine: usize, knuckle: bool) -> String {
        let mut joints: Vec<(String, Option<usize>, [f64; 3])> =
            vec![(name("hips"), None, [0.0, 95.0, 0.0])];
        let mut parent = 0;
        for k in 0..spine {
            joints.push((name(&format!("spine{k}")), Some(parent), [0.0, 12.0, 0.0]));
            parent = joints.len() - 1;
        }
        let chest = parent;
        joints.push((name("neck"), Some(chest), [0.0, 15.0, 0.0]));
        let neck = joints.len() - 1;
        joints.push((name("head"), Some(neck), [0.0, 10.0, 0.0]));
        for (side, x) in [("l", 1.0), ("r", -1.0)] {
            let part = |p: &str| name(&format!("{side}{p}"));
            joints.push((part("collar"), Some(chest), [x * 5.0, 10.0, 0.0]));
            let collar = joints.len() - 1;
            joints.push((part("upperarm"), Some(collar), [x * 12.0, 0.0, 0.0]));
            joints.push((
                part("forearm"),
                Some(joints.len() - 1),
                [x * 26.0, 0.0, 0.0],
            ));
            joints.push((part("hand"), Some(joints.len() - 1), [x * 25.0, 0.0, 0.0]));
            if knuckle {
                joints.push((part("knuckle"), Some(joints.len() - 1), [x * 8.0, 0.0, 0.0]));
            }
            joints.push((part("thigh"), Some(0), [x * 9.0, -8.0, 0.0]));
            joints.push((part("shin"), Some(joints.len() - 1), [0.0, -40.0, 0.0]));
            joints.push((part("foot"), Some(joints.len() - 1), [0.0, -42.0, 0.0]));
            joints.push((part("toe"), Some(joints.len() - 1), [0.0, -5.0, 12.0]));
        }
        let borrowed: Vec<(&str, Option<usize>, [f64; 3])> = joints
            .iter()
            .map(|(n, p, o)| (n.as_str(), *p, *o))
            .collect();
        bvh_text(&borrowed)
    }

    fn load(text: &str) -> Result<crate::motion::Clip, MotionError> {
        let bvh = Bvh::parse(std::path::Path::new("synthetic.bvh"), text)?;
        crate::motion::clip_from_bvh(&bvh)
    }

    fn check_body(clip: &crate::motion::Clip) {
        let pose = &clip.frames[0];
        let lengths = crate::skeleton::bone_lengths(pose);
        // Shin 0.40 m, thigh-to-ankle etc.: the legs and arms came out in metres, on the right sides.
        assert!(
            (lengths[joint::LEFT_ANKLE - 1] - 0.42).abs() < 1e-9,
            "{lengths:?}"
        );
        assert!((lengths[joint::RIGHT_ELBOW - 1] - 0.26).abs() < 1e-9);
        assert!(
            pose[joint::LEFT_HIP].y > pose[joint::RIGHT_HIP].y,
            "left is +y"
        );
        assert!(
            pose[joint::HEAD].z > pose[joint::NECK].z
                && pose[joint::NECK].z > pose[joint::PELVIS].z
        );
        assert!(
            pose[joint::SPINE1].z < pose[joint::SPINE2].z
                && pose[joint::SPINE2].z < pose[joint::SPINE3].z
        );
    }

    fn mixamo_name(part: &str) -> String {
        let table = [
            ("hips", "Hips"),
            ("spine0", "Spine"),
            ("spine1", "Spine1"),
            ("spine2", "Spine2"),
            ("neck", "Neck"),
            ("head", "Head"),
        ];
        if let Some((_, n)) = table.iter().find(|(p, _)| *p == part) {
            return format!("mixamorig:{n}");
        }
        let (side, rest) = part.split_at(1);
        let side = if side == "l" { "Left" } else { "Right" };
        let base = match rest {
            "collar" => "Shoulder",
            "upperarm" => "Arm",
            "forearm" => "ForeArm",
            "hand" => "Hand",
            "knuckle" => "HandMiddle1",
            "thigh" => "UpLeg",
            "shin" => "Leg",
            "foot" => "Foot",
            _ => "ToeBase",
        };
        format!("mixamorig:{side}{base}")
    }

    #[test]
    fn mixamo_cmu_asf_and_smpl_named_rigs_map_onto_smpl() {
        // Mixamo: namespace prefix, LeftShoulder is the collar, LeftHandMiddle1 the knuckle.
        let mixamo = mixamo_name;
        check_body(&load(&humanoid(&mixamo, 3, true)).unwrap());
        // ASF-converted CMU: LeftHip / LeftKnee / LeftAnkle, Chest and Chest2, lowerneck, lhand as the knuckle,
        // LeftCollar present so LeftShoulder is the upper arm.
        let asf = |part: &str| {
            let table = [
                ("hips", "Hips"),
                ("spine0", "Chest"),
                ("spine1", "Chest2"),
                ("neck", "lowerneck"),
                ("head", "Head"),
            ];
            if let Some((_, n)) = table.iter().find(|(p, _)| *p == part) {
                return n.to_string();
            }
            let (side, rest) = part.split_at(1);
            let long = if side == "l" { "Left" } else { "Right" };
            match rest {
                "collar" => format!("{long}Collar"),
                "upperarm" => format!("{long}Shoulder"),
                "forearm" => format!("{long}Elbow"),
                "hand" => format!("{long}Wrist"),
                "knuckle" => format!("{side}hand"),
                "thigh" => format!("{long}Hip"),
                "shin" => format!("{long}Knee"),
                "foot" => format!("{long}Ankle"),
                _ => format!("{long}Toe"),
            }
        };
        check_body(&load(&humanoid(&asf, 2, true)).unwrap());
        // SMPL's own names: `left_shoulder` is the upper arm, `left_foot` the toe, no knuckle beyond `left_hand`.
        let smpl = |part: &str| {
            let table = [
                ("hips", "pelvis"),
                ("spine0", "spine1"),
                ("spine1", "spine2"),
                ("spine2", "spine3"),
                ("neck", "neck"),
                ("head", "head"),
            ];
            if let Some((_, n)) = table.iter().find(|(p, _)| *p == part) {
                return n.to_string();
            }
            let (side, rest) = part.split_at(1);
            let long = if side == "l" { "left" } else { "right" };
            let base = match rest {
                "collar" => "collar",
                "upperarm" => "shoulder",
                "forearm" => "elbow",
                "hand" => "wrist",
                "knuckle" => "hand",
                "thigh" => "hip",
                "shin" => "knee",
                "foot" => "ankle",
                _ => "foot",
            };
            format!("{long}_{base}")
        };
        check_body(&load(&humanoid(&smpl, 3, true)).unwrap());
        // Bandai-style suffixes without a knuckle joint: the hand is extrapolated along the forearm.
        let suffixed = |part: &str| {
            let table = [
                ("hips", "Hips"),
                ("spine0", "Spine"),
                ("neck", "Neck"),
                ("head", "Head"),
            ];
            if let Some((_, n)) = table.iter().find(|(p, _)| *p == part) {
                return n.to_string();
            }
            let (side, rest) = part.split_at(1);
            let base = match rest {
                "collar" => "Clavicle",
                "upperarm" => "UpperArm",
                "forearm" => "LowerArm",
                "hand" => "Hand",
                "thigh" => "UpperLeg",
                "shin" => "LowerLeg",
                "foot" => "Foot",
                _ => "Toes",
            };
            format!("{base}_{}", side.to_uppercase())
        };
        let clip = load(&humanoid(&suffixed, 1, false)).unwrap();
        check_body(&clip);
        let pose = &clip.frames[0];
        let hand = (pose[joint::LEFT_HAND] - pose[joint::LEFT_WRIST]).norm();
        assert!(
            (hand - 0.35 * 0.25).abs() < 1e-9,
            "extrapolated hand {hand}"
        );
    }

    #[test]
    fn a_file_it_cannot_map_names_the_smpl_joints_without_a_match() {
        let armless = |part: &str| {
            if part.ends_with("upperarm") || part.ends_with("forearm") {
                format!("{part}_tentacle")
            } else {
                mixamo_name(part)
            }
        };
        let error = load(&humanoid(&armless, 2, true)).unwrap_err().to_string();
        let missing = error
            .split("no joint found for ")
            .nth(1)
            .and_then(|rest| rest.split(" (").next())
            .unwrap_or_default();
        assert_eq!(
            missing, "left_shoulder, right_shoulder, left_elbow, right_elbow",
            "{error}"
        );
    }

    #[test]
    fn units_follow_the_height() {
        assert_eq!(metres_per_unit(145.0), 0.01);
        assert_eq!(metres_per_unit(1.5), 1.0);
        assert_eq!(metres_per_unit(26.0), 0.05644);
        assert_eq!(metres_per_unit(57.0), 0.0254);
    }
}
