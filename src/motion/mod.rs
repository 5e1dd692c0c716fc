//! Motion clips: 24 SMPL joints per frame in metres, in the body frame, at a known frame rate; BVH loading for the
//! three rigs of the shared data ([`Rig`], with their joint maps in the private `rigs`) and for any other humanoid
//! rig by name aliases and the hierarchy (the private `humanoid`: cgspeed and ASF-converted CMU, Mixamo,
//! SMPL-named, ...), and the dataset splits ([`dataset`]).
//!
//! Body frame: x forward, y left (the performer's left), z up, right-handed, metres. A loaded clip is turned about
//! z and shifted so that at its first frame the pelvis is above the origin and the performer faces +x (forward =
//! left-hip direction × up); the lowest joint of the clip touches z = 0, so clips are not root-relative unless asked.

pub mod bvh;
pub mod dataset;
pub mod export;
mod humanoid;
pub mod procedural;
mod rigs;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::skeleton::{MIRROR, Pose, joint};
pub use rigs::Rig;

/// The frame rate every loaded clip is resampled to.
pub const TARGET_FPS: f64 = 30.0;

/// Something wrong with a motion file or the motion data folders.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MotionError {
    /// A file or folder could not be read.
    #[error("cannot read {}: {source}", file.display())]
    Io {
        /// The file or folder.
        file: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Not a BVH file, or one that breaks the format (a missing keyword, a short frame row, a bad number).
    #[error("{}:{line}: malformed BVH: {message}", file.display())]
    Malformed {
        /// The BVH file.
        file: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// What was expected there.
        message: String,
    },
    /// A well-formed BVH whose joint names match none of the rigs of [`Rig`] nor the name-based mapping.
    #[error("{}: the joints match none of the known rigs (Bandai Namco, CC_Base, raw CMU); first joints: {first_joints}", file.display())]
    UnknownRig {
        /// The BVH file.
        file: PathBuf,
        /// The file's first joint names, comma-separated.
        first_joints: String,
    },
    /// The file looks like a known rig but lacks one of the joints its map reads.
    #[error("{}: the {rig} rig needs joint `{joint}`, which the file lacks", file.display())]
    MissingJoint {
        /// The BVH file.
        file: PathBuf,
        /// The rig it was recognised as.
        rig: &'static str,
        /// The rig joint that is missing.
        joint: &'static str,
    },
    /// The name-based mapping found no joint for some SMPL joints.
    #[error("{}: cannot map the skeleton onto SMPL-24: no joint found for {missing} (the file's joints: {joints})", file.display())]
    Unmappable {
        /// The BVH file.
        file: PathBuf,
        /// The SMPL joints without a match, comma-separated.
        missing: String,
        /// The file's joint names, comma-separated.
        joints: String,
    },
    /// The file declares no frames.
    #[error("{}: the clip has no frames", file.display())]
    Empty {
        /// The BVH file.
        file: PathBuf,
    },
    /// A dataset archive could not be unpacked into the cache.
    #[error("cannot extract {}: {message}", archive.display())]
    Extract {
        /// The archive.
        archive: PathBuf,
        /// What `tar` said.
        message: String,
    },
    /// A folder given as motion that holds no `.bvh` file.
    #[error("{} holds no .bvh files", path.display())]
    NoBvhFiles {
        /// The folder.
        path: PathBuf,
    },
    /// A motion file or folder given by path does not exist.
    #[error("{}: no such file or folder", path.display())]
    NotFound {
        /// The path as given.
        path: PathBuf,
    },
    /// A file or folder of `../shared/data` that a split needs is absent.
    #[error("{} is missing: the shared motion data is not where it should be", path.display())]
    MissingData {
        /// The missing path.
        path: PathBuf,
    },
}

/// A motion clip.
#[derive(Clone, Debug)]
pub struct Clip {
    /// Where it came from: the file stem, with `#mirror` for a mirrored copy.
    pub name: String,
    /// Frames per second (loaders resample to [`TARGET_FPS`]).
    pub fps: f64,
    /// Joints in the body frame, metres.
    pub frames: Vec<Pose>,
}

impl Clip {
    /// Every frame with the pelvis subtracted from every joint.
    pub fn root_relative(&self) -> Vec<Pose> {
        self.frames.iter().map(root_relative).collect()
    }

    /// The left/right mirror image: y → −y and every joint swapped with its mirror partner.
    pub fn mirror(&self) -> Clip {
        Clip {
            name: format!("{}#mirror", self.name),
            fps: self.fps,
            frames: self.frames.iter().map(mirror_pose).collect(),
        }
    }

    /// The clip linearly resampled to `fps` (a no-op when the rates agree to 0.01 %).
    pub fn resampled(&self, fps: f64) -> Clip {
        Clip {
            name: self.name.clone(),
            fps,
            frames: resample(&self.frames, self.fps, fps),
        }
    }

    /// Keeps at most `count` frames.
    pub fn truncate(&mut self, count: usize) {
        self.frames.truncate(count);
    }
}

/// `pose` with its pelvis subtracted from every joint.
pub fn root_relative(pose: &Pose) -> Pose {
    let root = pose[joint::PELVIS];
    pose.map(|p| p - root)
}

/// The mirror image of one pose (see [`Clip::mirror`]).
pub fn mirror_pose(pose: &Pose) -> Pose {
    std::array::from_fn(|j| {
        let source = pose[MIRROR[j]];
        Vector3::new(source.x, -source.y, source.z)
    })
}

/// Resampling of a pose sequence from `from_fps` to `to_fps`, covering the same time span: every n-th frame when
/// the rates are an integer n apart to 0.1 % (files round their frame time, e.g. 0.016667 s), else linear
/// interpolation (which shortens bones slightly on fast motion).
pub fn resample(frames: &[Pose], from_fps: f64, to_fps: f64) -> Vec<Pose> {
    let ratio = from_fps / to_fps;
    let stride = ratio.round();
    if frames.is_empty() {
        return Vec::new();
    }
    if stride >= 1.0 && (ratio - stride).abs() <= 1e-3 * ratio {
        return frames.iter().step_by(stride as usize).copied().collect();
    }
    let last = frames.len() - 1;
    let duration_s = last as f64 / from_fps;
    let count = (duration_s * to_fps + 1e-6).floor() as usize + 1;
    (0..count)
        .map(|k| {
            let source = k as f64 / to_fps * from_fps;
            let below = (source.floor() as usize).min(last);
            let above = (below + 1).min(last);
            let w = (source - below as f64).clamp(0.0, 1.0);
            std::array::from_fn(|j| frames[below][j] * (1.0 - w) + frames[above][j] * w)
        })
        .collect()
}

/// Loads a BVH file of any known rig as an SMPL-24 clip in the body frame at [`TARGET_FPS`].
pub fn load_bvh(path: &Path) -> Result<Clip, MotionError> {
    let bvh = bvh::Bvh::load(path)?;
    clip_from_bvh(&bvh)
}

/// Converts a parsed BVH to an SMPL-24 clip in the body frame at [`TARGET_FPS`].
pub fn clip_from_bvh(bvh: &bvh::Bvh) -> Result<Clip, MotionError> {
    // A namespace (`take1:Hips`, as Maya and MotionBuilder export) does not change the rig underneath.
    let names: Vec<&str> = bvh
        .joints
        .iter()
        .map(|j| j.name.rsplit(':').next().unwrap_or(&j.name))
        .collect();
    // The rigs of the shared data keep their tables (their in-between joints are chosen so every SMPL bone keeps
    // its length); any other humanoid goes through the alias-and-hierarchy map.
    let (sources, scale, z_up) = match Rig::detect(&names) {
        Some(rig) => (
            rigs::resolve(rig, |name| names.iter().position(|n| *n == name), &bvh.path)?,
            rig.metres_per_unit(),
            false,
        ),
        None => {
            let map = humanoid::map(bvh)?;
            (map.sources, map.metres_per_unit, map.z_up)
        }
    };
    if bvh.frames.is_empty() {
        return Err(MotionError::Empty {
            file: bvh.path.clone(),
        });
    }
    // Y-up files (all rigs of the shared data, Mixamo, CMU): (X, Y, Z) ↦ (Z, X, Y) is a proper rotation into
    // x forward, y left, z up; Z-up files are already up. The heading is fixed from the hips afterwards anyway.
    let to_z_up = |v: Vector3<f64>| {
        if z_up {
            v * scale
        } else {
            Vector3::new(v.z, v.x, v.y) * scale
        }
    };
    let mut frames: Vec<Pose> = bvh
        .frames
        .iter()
        .map(|row| {
            let positions = bvh.joint_positions(row);
            std::array::from_fn(|j| {
                let (from, to, t) = sources[j];
                let a = positions.get(from).copied().unwrap_or_default();
                let b = positions.get(to).copied().unwrap_or_default();
                to_z_up(a + (b - a) * t)
            })
        })
        .collect();
    face_forward(&mut frames);
    let name = bvh.path.file_stem().map_or_else(
        || bvh.path.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    );
    let clip = Clip {
        name,
        fps: 1.0 / bvh.frame_time_s,
        frames,
    };
    Ok(clip.resampled(TARGET_FPS))
}

/// Turns and shifts a sequence so that at its first frame the pelvis is above the origin and the performer
/// faces +x, and so that its lowest joint over the whole clip touches z = 0 (some CMU exports float or sink).
fn face_forward(frames: &mut [Pose]) {
    let Some(first) = frames.first() else { return };
    let mut left = first[joint::LEFT_HIP] - first[joint::RIGHT_HIP];
    left.z = 0.0;
    if left.norm() < 1e-9 {
        return;
    }
    let left = left.normalize();
    let up = Vector3::z();
    let forward = left.cross(&up);
    let body_from_world = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        forward.transpose(),
        left.transpose(),
        up.transpose(),
    ]));
    let mut origin = first[joint::PELVIS];
    origin.z = 0.0;
    for pose in frames.iter_mut() {
        for p in pose.iter_mut() {
            *p = body_from_world * (*p - origin);
        }
    }
    let floor = frames
        .iter()
        .flat_map(|pose| pose.iter().map(|p| p.z))
        .fold(f64::INFINITY, f64::min);
    if floor.is_finite() {
        for pose in frames.iter_mut() {
            for p in pose.iter_mut() {
                p.z -= floor;
            }
        }
    }
}

/// All BVH files under `path` (the file itself if it is one), sorted.
pub fn bvh_files(path: &Path) -> Result<Vec<PathBuf>, MotionError> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.exists() {
        return Err(MotionError::NotFound {
            path: path.to_path_buf(),
        });
    }
    let mut found = Vec::new();
    let mut pending = vec![path.to_path_buf()];
    while let Some(dir) = pending.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|source| MotionError::Io {
            file: dir.clone(),
            source,
        })?;
        for entry in entries {
            let entry = entry.map_err(|source| MotionError::Io {
                file: dir.clone(),
                source,
            })?;
            let entry_path = entry.path();
            if entry_path.is_dir() {
                pending.push(entry_path);
            } else if entry_path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("bvh"))
            {
                found.push(entry_path);
            }
        }
    }
    found.sort();
    Ok(found)
}
