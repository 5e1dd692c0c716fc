//! `esfp dataset export`: a split as one float32 `.npy` array plus a JSON index, for the training scripts.
//!
//! `<split>.npy` holds every frame of every clip (and of its mirror image, with `mirror`) as float32
//! `[frames, 24, 3]`, body frame, metres, 30 fps, C order; `<split>.json` says where each clip starts, the joint
//! names and parents, the body layouts of the data's rigs, and the constants by which the estimator places the
//! joints BlazePose has no landmark for — so the training reads every such fact from here, not from a copy.

use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use super::dataset::{
    CMU_ICLONE_ARCHIVE, CMU_RAW31_FILE, DS2_NORMAL_SUBSET, Split, data_dir, extracted, split_files,
};
use super::{Clip, MotionError, TARGET_FPS, bvh_files, load_bvh};
use crate::skeleton::{JOINT_COUNT, JOINT_NAMES, PARENTS, Pose, forward_kinematics_from_offsets};

/// Why an export could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The split's data could not be loaded.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// An output file or folder could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file or folder.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Clips in the index (mirror images counted).
    pub clips: usize,
    /// Frames in the array.
    pub frames: usize,
    /// The `.npy` array.
    pub npy: PathBuf,
    /// The JSON index.
    pub json: PathBuf,
    /// Rig templates left out, each with its reason (a missing or unreadable file of the shared data).
    pub warnings: Vec<String>,
}

#[derive(Serialize)]
struct ClipEntry {
    name: String,
    start: usize,
    frames: usize,
    mirrored: bool,
}

/// One body layout the training can retarget its clips onto: a pose as the loader makes it from that rig.
#[derive(Serialize)]
struct RigTemplate {
    name: &'static str,
    /// Where the pose comes from (a file's first frame, or the SMPL rest offsets).
    source: String,
    /// SMPL-24 joints, body frame, metres.
    pose: Vec<[f64; 3]>,
}

/// The constants by which `estimate::smpl` places the joints BlazePose has no landmark for, so the training can
/// give a clip the estimator's layout (pelvis at mid-hip, a straight spine) from this one source.
#[derive(Serialize)]
struct BlazeposeLayout {
    spine_fractions: [f64; 3],
    collar_toward_shoulder: f64,
    collar_toward_pelvis: f64,
    neck_toward_ears: f64,
}

#[derive(Serialize)]
struct Index {
    fps: f64,
    joint_names: Vec<&'static str>,
    parents: Vec<i64>,
    clips: Vec<ClipEntry>,
    rig_templates: Vec<RigTemplate>,
    blazepose_layout: BlazeposeLayout,
}

fn as_rows(pose: &Pose) -> Vec<[f64; 3]> {
    pose.iter().map(|p| [p.x, p.y, p.z]).collect()
}

/// The SMPL rest skeleton (the demo's) and the first frame of one file per rig of the shared data. A rig whose file
/// is missing is left out with a warning: the templates widen the training's bodies, they are not its data.
fn rig_templates(warnings: &mut Vec<String>) -> Vec<RigTemplate> {
    let rest: [Vector3<f64>; JOINT_COUNT] =
        std::array::from_fn(|j| Vector3::from(super::procedural::SMPL_REST_OFFSETS[j]));
    let smpl = forward_kinematics_from_offsets(
        Vector3::new(0.0, 0.0, 0.95),
        &[UnitQuaternion::identity(); JOINT_COUNT],
        &rest,
    );
    let mut templates = vec![RigTemplate {
        name: "smpl_rest",
        source: "motion::procedural::SMPL_REST_OFFSETS".to_string(),
        pose: as_rows(&smpl),
    }];
    let data = data_dir();
    let first_in = |folder: Result<PathBuf, MotionError>| -> Option<PathBuf> {
        bvh_files(&folder.ok()?).ok()?.into_iter().next()
    };
    let candidates = [
        ("bandai_namco", first_in(Ok(data.join(DS2_NORMAL_SUBSET)))),
        (
            "cc_base",
            first_in(extracted(&data.join(CMU_ICLONE_ARCHIVE))),
        ),
        ("cmu31", Some(data.join(CMU_RAW31_FILE))),
    ];
    for (name, file) in candidates {
        let loaded = file.as_deref().map(load_bvh);
        match (file, loaded) {
            (Some(file), Some(Ok(clip))) if !clip.frames.is_empty() => {
                templates.push(RigTemplate {
                    name,
                    source: file.display().to_string(),
                    pose: as_rows(&clip.frames[0]),
                })
            }
            (file, loaded) => warnings.push(format!(
                "no {name} rig template ({}): {}",
                file.map_or_else(|| "no file".to_string(), |f| f.display().to_string()),
                loaded
                    .and_then(Result::err)
                    .map_or_else(String::new, |e| e.to_string())
            )),
        }
    }
    templates
}

fn blazepose_layout() -> BlazeposeLayout {
    use crate::estimate::smpl;
    BlazeposeLayout {
        spine_fractions: [
            smpl::SPINE1_FRACTION,
            smpl::SPINE2_FRACTION,
            smpl::SPINE3_FRACTION,
        ],
        collar_toward_shoulder: smpl::COLLAR_TOWARD_SHOULDER,
        collar_toward_pelvis: smpl::COLLAR_TOWARD_PELVIS,
        neck_toward_ears: smpl::NECK_TOWARD_EARS,
    }
}

/// Loads the clips of a split (all, or the first `max_clips`), with a progress bar when `show_progress`.
pub fn load_split(
    split: Split,
    max_clips: Option<usize>,
    show_progress: bool,
) -> Result<Vec<Clip>, MotionError> {
    let mut files = split_files(split)?;
    if let Some(limit) = max_clips {
        files.truncate(limit);
    }
    let bar = crate::progress::bar(files.len() as u64, "loading", show_progress);
    let mut clips = Vec::with_capacity(files.len());
    for file in &files {
        clips.push(load_bvh(file)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(clips)
}

/// Writes `<out>/<split>.npy` and `<out>/<split>.json` for the first `max_clips` clips of `split` (all when
/// `None`), each followed by its mirror image when `mirror`; creates `out` if missing.
pub fn export_split(
    split: Split,
    out: &Path,
    mirror: bool,
    max_clips: Option<usize>,
    show_progress: bool,
) -> Result<ExportSummary, ExportError> {
    let clips = load_split(split, max_clips, show_progress)?;
    export_clips(&clips, split.name(), out, mirror)
}

/// Writes `<out>/<name>.npy` and `<out>/<name>.json` for `clips` (any clips the loaders read, the demo's too), in
/// the format of [`export_split`]: what the analysis scripts read when a clip is in no split.
pub fn export_clips(
    clips: &[Clip],
    name: &str,
    out: &Path,
    mirror: bool,
) -> Result<ExportSummary, ExportError> {
    std::fs::create_dir_all(out).map_err(|source| ExportError::Write {
        path: out.to_path_buf(),
        source,
    })?;
    let mut rows: Vec<&Pose> = Vec::new();
    let mut entries = Vec::new();
    let mirrored: Vec<Clip> = if mirror {
        clips.iter().map(Clip::mirror).collect()
    } else {
        Vec::new()
    };
    for (k, clip) in clips.iter().enumerate() {
        let mut versions = vec![(clip, false)];
        if let Some(mirror) = mirrored.get(k) {
            versions.push((mirror, true));
        }
        for (version, is_mirror) in versions {
            entries.push(ClipEntry {
                name: version.name.clone(),
                start: rows.len(),
                frames: version.frames.len(),
                mirrored: is_mirror,
            });
            rows.extend(version.frames.iter());
        }
    }
    let npy = out.join(format!("{name}.npy"));
    write_file(&npy, &npy_bytes(&rows))?;
    let mut warnings = Vec::new();
    let index = Index {
        fps: TARGET_FPS,
        joint_names: JOINT_NAMES.to_vec(),
        parents: PARENTS.iter().map(|p| p.map_or(-1, |p| p as i64)).collect(),
        clips: entries,
        rig_templates: rig_templates(&mut warnings),
        blazepose_layout: blazepose_layout(),
    };
    let json = out.join(format!("{name}.json"));
    // The index holds only strings and finite numbers, which JSON always encodes.
    let text = serde_json::to_string_pretty(&index).unwrap_or_default();
    write_file(&json, text.as_bytes())?;
    Ok(ExportSummary {
        clips: index.clips.len(),
        frames: rows.len(),
        npy,
        json,
        warnings,
    })
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    crate::files::write_atomically(path, bytes).map_err(|source| ExportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Poses as a NumPy format 1.0 file: little-endian float32, C order, shape `[frames, 24, 3]`.
pub fn npy_bytes(rows: &[&Pose]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {JOINT_COUNT}, 3), }}",
        rows.len()
    );
    // Magic (6) + version (2) + length (2) + header + newline must be a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    // The header is under 128 bytes for any frame count a usize can hold, far below format 1.0's 65535.
    let header_length = header.len() as u16;
    let mut bytes = Vec::with_capacity(10 + header.len() + rows.len() * JOINT_COUNT * 12);
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&header_length.to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for pose in rows {
        for joint in pose.iter() {
            for value in joint.iter() {
                bytes.extend_from_slice(&(*value as f32).to_le_bytes());
            }
        }
    }
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The layout NumPy's format 1.0 specification fixes: magic, version, little-endian header length, a header
    /// padded with spaces to a 64-byte boundary and ended by a newline, then the data.
    #[test]
    fn npy_header_follows_the_format_specification() {
        let pose: Pose = std::array::from_fn(|j| Vector3::new(j as f64, 0.5, -1.0));
        let bytes = npy_bytes(&[&pose, &pose]);
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let header_length = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_length) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_length]).unwrap();
        assert!(header.ends_with('\n'));
        assert!(header.contains("'shape': (2, 24, 3)"), "{header}");
        assert_eq!(bytes.len(), 10 + header_length + 2 * 24 * 3 * 4);
        let third = f32::from_le_bytes(bytes[10 + header_length + 8..][..4].try_into().unwrap());
        assert_eq!(third, -1.0);
    }
}
