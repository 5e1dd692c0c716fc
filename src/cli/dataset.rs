//! `esfp dataset export`: a split as one float32 .npy array plus a JSON index, for the training scripts.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde::Serialize;

use esfp::motion::{self, Clip, TARGET_FPS, dataset::Split};
use esfp::skeleton::{JOINT_COUNT, JOINT_NAMES, PARENTS, Pose};

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Write DIR/<split>.npy (float32 [frames, 24, 3], body frame, metres, 30 fps) and DIR/<split>.json.
    Export(ExportArgs),
}

#[derive(Args)]
pub struct ExportArgs {
    /// train, validation or test.
    #[arg(long)]
    split: Split,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Also write the left/right mirror image of every clip, right after it.
    #[arg(long)]
    mirror: bool,
    /// Use only the first N clips of the split (for quick runs).
    #[arg(long)]
    max_clips: Option<usize>,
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

/// The SMPL rest skeleton (the demo's) and the first frame of one file per rig of the shared data. A rig whose file
/// is missing is left out with a warning: the templates widen the training's bodies, they are not its data.
fn rig_templates() -> Vec<RigTemplate> {
    use esfp::motion::dataset::{
        CMU_ICLONE_ARCHIVE, CMU_RAW31_FILE, DS2_NORMAL_SUBSET, data_dir, extracted,
    };
    let rest: [nalgebra::Vector3<f64>; JOINT_COUNT] =
        std::array::from_fn(|j| nalgebra::Vector3::from(motion::procedural::SMPL_REST_OFFSETS[j]));
    let smpl = esfp::skeleton::forward_kinematics_from_offsets(
        nalgebra::Vector3::new(0.0, 0.0, 0.95),
        &[nalgebra::UnitQuaternion::identity(); JOINT_COUNT],
        &rest,
    );
    let mut templates = vec![RigTemplate {
        name: "smpl_rest",
        source: "motion::procedural::SMPL_REST_OFFSETS".to_string(),
        pose: smpl.iter().map(|p| [p.x, p.y, p.z]).collect(),
    }];
    let data = data_dir();
    let first_in = |folder: Result<PathBuf, motion::MotionError>| -> Option<PathBuf> {
        motion::bvh_files(&folder.ok()?).ok()?.into_iter().next()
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
        let loaded = file.as_deref().map(motion::load_bvh);
        match (file, loaded) {
            (Some(file), Some(Ok(clip))) if !clip.frames.is_empty() => {
                templates.push(RigTemplate {
                    name,
                    source: file.display().to_string(),
                    pose: clip.frames[0].iter().map(|p| [p.x, p.y, p.z]).collect(),
                })
            }
            (file, loaded) => eprintln!(
                "warning: no {name} rig template ({}): {}",
                file.map_or_else(|| "no file".to_string(), |f| f.display().to_string()),
                loaded
                    .and_then(Result::err)
                    .map_or_else(String::new, |e| e.to_string())
            ),
        }
    }
    templates
}

pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Export(args) => export(&args),
    }
}

/// Loads the clips of a split (all, or the first `max_clips`), with a progress bar.
pub fn load_split(split: Split, max_clips: Option<usize>) -> Result<Vec<Clip>> {
    let mut files = motion::dataset::split_files(split)?;
    if let Some(limit) = max_clips {
        files.truncate(limit);
    }
    load_files(&files)
}

/// Loads BVH files with a progress bar; the first bad file stops the run with its name and line.
pub fn load_files(files: &[PathBuf]) -> Result<Vec<Clip>> {
    let bar = indicatif::ProgressBar::new(files.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("loading {bar:40} {pos}/{len} clips {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut clips = Vec::with_capacity(files.len());
    for file in files {
        clips.push(motion::load_bvh(file)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(clips)
}

fn export(args: &ExportArgs) -> Result<()> {
    let clips = load_split(args.split, args.max_clips)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut rows: Vec<&Pose> = Vec::new();
    let mut entries = Vec::new();
    let mirrored: Vec<Clip> = if args.mirror {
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
    let name = args.split.name();
    let npy = args.out.join(format!("{name}.npy"));
    write_npy(&npy, &rows)?;
    let index = Index {
        fps: TARGET_FPS,
        joint_names: JOINT_NAMES.to_vec(),
        parents: PARENTS.iter().map(|p| p.map_or(-1, |p| p as i64)).collect(),
        clips: entries,
        rig_templates: rig_templates(),
        blazepose_layout: {
            use esfp::estimate::smpl;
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
        },
    };
    let json = args.out.join(format!("{name}.json"));
    let text = serde_json::to_string_pretty(&index)?;
    std::fs::write(&json, text).with_context(|| format!("cannot write {}", json.display()))?;
    println!(
        "{name}: {} clips, {} frames -> {} and {}",
        index.clips.len(),
        rows.len(),
        npy.display(),
        json.display()
    );
    Ok(())
}

/// Writes poses as a NumPy format 1.0 file: little-endian float32, C order, shape [frames, 24, 3].
pub fn write_npy(path: &Path, rows: &[&Pose]) -> Result<()> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {JOINT_COUNT}, 3), }}",
        rows.len()
    );
    // Magic (6) + version (2) + length (2) + header + newline must be a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let header_length = u16::try_from(header.len()).context("npy header too long")?;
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
    let mut file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    file.write_all(&bytes)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
