//! Motion loading on the real shared data: rig maps, left/right, units, bone lengths, frame rate.

use std::path::{Path, PathBuf};

use esfp::motion::{self, Clip, TARGET_FPS, bvh::Bvh};
use esfp::skeleton::{BONE_COUNT, bone_lengths, joint};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

fn subset_file(name: &str) -> Option<PathBuf> {
    let path = Path::new(DATA)
        .join("mocap/bandai_namco/ds2_normal_subset")
        .join(name);
    if path.is_file() {
        Some(path)
    } else {
        crate::util::skip(&format!("{} is missing", path.display()));
        None
    }
}

/// Largest spread (max − min) of any bone's length over the clip, metres.
fn worst_bone_spread(clip: &Clip) -> f64 {
    let lengths: Vec<_> = clip.frames.iter().map(bone_lengths).collect();
    (0..BONE_COUNT)
        .map(|b| {
            let (lo, hi) = lengths.iter().fold((f64::MAX, f64::MIN), |(lo, hi), l| {
                (lo.min(l[b]), hi.max(l[b]))
            });
            hi - lo
        })
        .fold(0.0, f64::max)
}

/// Path length of a joint over the clip.
fn travel(clip: &Clip, j: usize) -> f64 {
    clip.frames
        .windows(2)
        .map(|w| (w[1][j] - w[0][j]).norm())
        .sum()
}

#[test]
fn waving_hand_is_the_performers_own() {
    for (file, waving, resting) in [
        (
            "dataset-2_wave-right-hand_normal_001.bvh",
            joint::RIGHT_WRIST,
            joint::LEFT_WRIST,
        ),
        (
            "dataset-2_wave-right-hand_normal_002.bvh",
            joint::RIGHT_WRIST,
            joint::LEFT_WRIST,
        ),
        (
            "dataset-2_wave-left-hand_normal_001.bvh",
            joint::LEFT_WRIST,
            joint::RIGHT_WRIST,
        ),
    ] {
        let Some(path) = subset_file(file) else {
            return;
        };
        let clip = motion::load_bvh(&path).unwrap();
        assert!(
            travel(&clip, waving) > 3.0 * travel(&clip, resting),
            "{file}: waving {:.2} m vs resting {:.2} m",
            travel(&clip, waving),
            travel(&clip, resting)
        );
        // The waving hand ends up above the head at some point; the other stays low.
        let top = |j: usize| clip.frames.iter().map(|p| p[j].z).fold(f64::MIN, f64::max);
        assert!(top(waving) > top(joint::HEAD) - 0.1 && top(resting) < top(joint::PELVIS) + 0.2);
        // The mirror image waves the other hand.
        let mirrored = clip.mirror();
        assert!((travel(&mirrored, resting) - travel(&clip, waving)).abs() < 1e-9);
    }
}

#[test]
fn bandai_clip_is_upright_metric_forward_and_rigid() {
    let Some(path) = subset_file("dataset-2_walk_normal_001.bvh") else {
        return;
    };
    let clip = motion::load_bvh(&path).unwrap();
    assert_eq!(clip.fps, TARGET_FPS);
    let first = &clip.frames[0];
    // Metres, z up: head 1.3–1.8 m, pelvis 0.8–1.1 m, feet near the floor.
    assert!(
        (1.3..1.8).contains(&first[joint::HEAD].z),
        "head {}",
        first[joint::HEAD].z
    );
    assert!((0.8..1.1).contains(&first[joint::PELVIS].z));
    assert!(first[joint::LEFT_ANKLE].z < 0.2);
    // The performer's left is +y and walking goes forward (+x): a mirrored or rotated import fails here.
    assert!(first[joint::LEFT_HIP].y > first[joint::RIGHT_HIP].y);
    let last = clip.frames.last().unwrap();
    assert!(
        last[joint::PELVIS].x > 1.0,
        "walked {} m forward",
        last[joint::PELVIS].x
    );
    let spread = worst_bone_spread(&clip);
    assert!(spread < 1e-4, "a bone length varies by {spread} m");
}

#[test]
fn bvh_forward_kinematics_matches_offsets_at_rest() {
    let Some(path) = subset_file("dataset-2_run_normal_001.bvh") else {
        return;
    };
    let bvh = Bvh::load(&path).unwrap();
    // With all rotation channels zero and positions equal to the offsets, a joint sits at the sum of the
    // offsets along its chain.
    let mut rest: Vec<f64> = vec![0.0; bvh.frames[0].len()];
    for j in &bvh.joints {
        for (k, c) in j.channels.iter().enumerate() {
            use esfp::motion::bvh::Channel::*;
            rest[j.first_channel + k] = match c {
                PositionX => j.offset.x,
                PositionY => j.offset.y,
                PositionZ => j.offset.z,
                _ => 0.0,
            };
        }
    }
    let positions = bvh.joint_positions(&rest);
    for (i, j) in bvh.joints.iter().enumerate() {
        let mut expected = j.offset;
        let mut parent = j.parent;
        while let Some(p) = parent {
            expected += bvh.joints[p].offset;
            parent = bvh.joints[p].parent;
        }
        assert!((positions[i] - expected).norm() < 1e-9, "{}", j.name);
    }
}

#[test]
fn other_rigs_load_at_30_fps_with_rigid_bones() {
    let raw = Path::new(DATA).join("mocap/cmu/cmu_01_01_raw31.bvh");
    if !raw.is_file() {
        crate::util::skip(&format!("{} is missing", raw.display()));
        return;
    }
    let clip = motion::load_bvh(&raw).unwrap();
    // 2,752 frames at 120 fps cover 22.93 s: 688 frames at 30 fps.
    assert_eq!(clip.frames.len(), 688);
    let first = &clip.frames[0];
    assert!(
        (1.3..1.9).contains(&first[joint::HEAD].z),
        "head {}",
        first[joint::HEAD].z
    );
    assert!(first[joint::LEFT_HIP].y > first[joint::RIGHT_HIP].y);
    let spread = worst_bone_spread(&clip);
    assert!(spread < 1e-4, "a bone length varies by {spread} m");
}

#[test]
fn a_namespaced_crlf_tab_indented_copy_loads_as_the_same_clip() {
    let raw = Path::new(DATA).join("mocap/cmu/cmu_01_01_raw31.bvh");
    if !raw.is_file() {
        crate::util::skip(&format!("{} is missing", raw.display()));
        return;
    }
    let text = std::fs::read_to_string(&raw).unwrap();
    // How other tools write the same file: a namespace on every joint, Windows line ends, tabs.
    let copy: String = text
        .lines()
        .map(|line| {
            let indent = line.len() - line.trim_start().len();
            let line = line.trim_start();
            let line = match line.split_once(' ') {
                Some((keyword @ ("ROOT" | "JOINT"), name)) => format!("{keyword} take1:{name}"),
                _ => line.to_string(),
            };
            format!("{}{line}\r\n", "\t".repeat(indent / 2))
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("copy.bvh");
    std::fs::write(&path, copy).unwrap();
    let original = motion::load_bvh(&raw).unwrap();
    let loaded = motion::load_bvh(&path).unwrap();
    assert_eq!(loaded.frames.len(), original.frames.len());
    let worst = loaded
        .frames
        .iter()
        .zip(&original.frames)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(p, q)| (p - q).norm()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "the copy differs by {worst} m");
}

#[test]
fn malformed_bvh_is_an_error_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.bvh");
    std::fs::write(&path, "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n}\n").unwrap();
    let error = motion::load_bvh(&path).unwrap_err().to_string();
    assert!(error.contains("broken.bvh:4"), "{error}");
    let missing = motion::load_bvh(&dir.path().join("absent.bvh"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("absent.bvh"), "{missing}");
}

#[test]
fn cc_base_clips_are_upright_and_rigid_when_extracted() {
    let archive = motion::dataset::data_dir().join(motion::dataset::CMU_ICLONE_ARCHIVE);
    if !archive.is_file() {
        crate::util::skip(&format!("{} is missing", archive.display()));
        return;
    }
    // Extracted once into the shared cache, as the dataset export does.
    let folder = motion::dataset::extracted(&archive).unwrap();
    let files = motion::bvh_files(&folder).unwrap();
    assert!(!files.is_empty(), "{} holds no BVH file", folder.display());
    for file in files.iter().take(3) {
        let clip = motion::load_bvh(file).unwrap();
        let first = &clip.frames[0];
        // Upright and in metres: the head 0.4–0.8 m above the pelvis (subject 1 starts on playground
        // equipment, so heights over z = 0 say nothing here).
        let head_over_pelvis = first[joint::HEAD].z - first[joint::PELVIS].z;
        assert!(
            (0.4..0.8).contains(&head_over_pelvis),
            "{}: head {head_over_pelvis} m up",
            file.display()
        );
        assert!(first[joint::LEFT_HIP].y > first[joint::RIGHT_HIP].y);
        let spread = worst_bone_spread(&clip);
        assert!(
            spread < 1e-4,
            "{}: a bone length varies by {spread} m",
            file.display()
        );
    }
}
