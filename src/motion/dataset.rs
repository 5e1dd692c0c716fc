//! The shared motion data: where it is, its archives extracted on first use, and the splits by performer.
//!
//! Splits follow the performers, never the clips (see ../shared/data/README.md): Bandai Namco dataset 2's styles
//! fall into three hip-offset groups, most likely three people. Test = {feminine, youthful}, validation =
//! {masculine, normal}, train = {active, elderly, exhausted} plus all of Bandai Namco dataset 1 and the iClone CMU
//! clips. The raw 31-joint CMU file (trial 01_01) is left out of every split: the same trial is in the iClone set.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::{Clip, MotionError};

/// A dataset split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Split {
    /// What the learned smoother is trained on.
    Train,
    /// What settings and checkpoints are chosen on.
    Validation,
    /// Held out: what the benchmark reports.
    Test,
}

impl Split {
    /// The split's name on the command line and in file names (`train`, `validation`, `test`).
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }

    /// Bandai Namco dataset 2 styles in this split.
    pub fn ds2_styles(self) -> &'static [&'static str] {
        match self {
            Split::Train => &["active", "elderly", "exhausted"],
            Split::Validation => &["masculine", "normal"],
            Split::Test => &["feminine", "youthful"],
        }
    }
}

impl std::str::FromStr for Split {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "train" => Ok(Split::Train),
            "validation" | "val" => Ok(Split::Validation),
            "test" => Ok(Split::Test),
            other => Err(format!("unknown split `{other}` (train, validation, test)")),
        }
    }
}

/// The shared data folder: `ESFP_DATA` if set, else `../shared/data` next to the source tree.
pub fn data_dir() -> PathBuf {
    match std::env::var_os("ESFP_DATA") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")),
    }
}

/// Bandai Namco Research Motion dataset 1, relative to the data folder.
pub const BANDAI_DS1_ARCHIVE: &str =
    "mocap/bandai_namco/Bandai-Namco-Research-Motiondataset-1.tar.xz";
/// Bandai Namco Research Motion dataset 2 (styles), relative to the data folder.
pub const BANDAI_DS2_ARCHIVE: &str =
    "mocap/bandai_namco/Bandai-Namco-Research-Motiondataset-2.tar.xz";
/// CMU subjects 01–07 retargeted onto iClone's CC_Base rig, relative to the data folder.
pub const CMU_ICLONE_ARCHIVE: &str = "mocap/cmu/IClone-CMU-Mocap_subjects01-07_CCBase.tar.xz";
/// CMU trial 01_01 on the raw 31-joint skeleton: in no split (the same trial is in the iClone set).
pub const CMU_RAW31_FILE: &str = "mocap/cmu/cmu_01_01_raw31.bvh";
/// Twenty raw dataset-2 clips of the `normal` style, for fast tests.
pub const DS2_NORMAL_SUBSET: &str = "mocap/bandai_namco/ds2_normal_subset";

/// The folder an archive is extracted to, extracting it first if needed.
///
/// Extraction goes into a temporary sibling folder that is renamed into place only when `tar` succeeded, so a
/// folder that exists is always complete.
pub fn extracted(archive: &Path) -> Result<PathBuf, MotionError> {
    let file_name = archive
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = file_name.trim_end_matches(".tar.xz").to_string();
    let cache = crate::native::shared_cache_dir().join("mocap");
    let target = cache.join(&stem);
    if target.is_dir() {
        return Ok(target);
    }
    if !archive.is_file() {
        return Err(MotionError::MissingData {
            path: archive.to_path_buf(),
        });
    }
    let fail = |message: String| MotionError::Extract {
        archive: archive.to_path_buf(),
        message,
    };
    std::fs::create_dir_all(&cache)
        .map_err(|e| fail(format!("cannot create {}: {e}", cache.display())))?;
    let temporary = cache.join(format!(".{stem}.partial-{}", std::process::id()));
    if temporary.exists() {
        std::fs::remove_dir_all(&temporary).map_err(|e| fail(e.to_string()))?;
    }
    std::fs::create_dir_all(&temporary).map_err(|e| fail(e.to_string()))?;
    eprintln!(
        "extracting {} into {} (once)",
        archive.display(),
        target.display()
    );
    let status = Command::new("tar")
        .arg("-xJf")
        .arg(archive)
        .arg("-C")
        .arg(&temporary)
        .status()
        .map_err(|e| fail(format!("cannot run tar: {e}")))?;
    if !status.success() {
        let _ = std::fs::remove_dir_all(&temporary);
        return Err(fail(format!("tar exited with {status}")));
    }
    match std::fs::rename(&temporary, &target) {
        Ok(()) => Ok(target),
        // Another process finished the same extraction first: use theirs.
        Err(_) if target.is_dir() => {
            let _ = std::fs::remove_dir_all(&temporary);
            Ok(target)
        }
        Err(e) => Err(fail(format!(
            "cannot move the extracted files into place: {e}"
        ))),
    }
}

/// The style of a Bandai Namco file name `dataset-N_<content>_<style>_<take>.bvh`.
pub fn bandai_style(path: &Path) -> Option<String> {
    let stem = path.file_stem()?.to_str()?;
    let parts: Vec<&str> = stem.split('_').collect();
    (parts.len() >= 4).then(|| parts[parts.len() - 2].to_string())
}

/// The BVH files of a split, sorted within each source.
pub fn split_files(split: Split) -> Result<Vec<PathBuf>, MotionError> {
    let data = data_dir();
    let ds2 = super::bvh_files(&extracted(&data.join(BANDAI_DS2_ARCHIVE))?)?;
    let styles = split.ds2_styles();
    let mut files: Vec<PathBuf> = ds2
        .into_iter()
        .filter(|f| bandai_style(f).is_some_and(|s| styles.contains(&s.as_str())))
        .collect();
    if split == Split::Train {
        files.extend(super::bvh_files(&extracted(
            &data.join(BANDAI_DS1_ARCHIVE),
        )?)?);
        files.extend(super::bvh_files(&extracted(
            &data.join(CMU_ICLONE_ARCHIVE),
        )?)?);
    }
    Ok(files)
}

/// Loads the clips of `paths` (BVH files or folders, any known rig) or, when `paths` is empty, of `split`, cut to
/// `max_frames` frames in total (clips in order, the last one cut); a progress bar on stderr when `show_progress`.
/// The first bad file stops the loading with its name and line.
pub fn load_clips(
    paths: &[PathBuf],
    split: Split,
    max_frames: Option<usize>,
    show_progress: bool,
) -> Result<Vec<Clip>, MotionError> {
    let files = if paths.is_empty() {
        split_files(split)?
    } else {
        let mut files = Vec::new();
        for path in paths {
            let found = super::bvh_files(path)?;
            if found.is_empty() {
                return Err(MotionError::NoBvhFiles { path: path.clone() });
            }
            files.extend(found);
        }
        files
    };
    let mut clips = Vec::new();
    let mut total = 0;
    let bar = crate::progress::bar(files.len() as u64, "loading", show_progress);
    for file in &files {
        if max_frames.is_some_and(|limit| total >= limit) {
            break;
        }
        let mut clip = super::load_bvh(file)?;
        if let Some(limit) = max_frames {
            clip.truncate(limit - total);
        }
        total += clip.frames.len();
        clips.push(clip);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(clips)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn styles_are_read_from_bandai_names_and_splits_are_disjoint() {
        let style = bandai_style(Path::new("x/dataset-2_walk-turn-left_feminine_012.bvh"));
        assert_eq!(style.as_deref(), Some("feminine"));
        let mut all: Vec<&str> = [Split::Train, Split::Validation, Split::Test]
            .iter()
            .flat_map(|s| s.ds2_styles().iter().copied())
            .collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 7);
    }
}
