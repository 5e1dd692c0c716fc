//! A small BVH reader: the joint hierarchy, the motion channels, and forward kinematics to joint positions.
//!
//! Conventions that matter here (they differ between exporters): a joint's local transform is
//! translation · R(c₁) · R(c₂) · R(c₃) with the rotation channels in the order the file lists them, angles in
//! degrees; position channels, where a joint has them, replace its OFFSET (the Bandai Namco files give every joint
//! six channels whose positions equal the offsets). Positions come out in the file's units and axes.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::MotionError;

/// One motion channel of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// `Xposition`: translation along the file's x axis, in the file's length unit.
    PositionX,
    /// `Yposition`: translation along the file's y axis.
    PositionY,
    /// `Zposition`: translation along the file's z axis.
    PositionZ,
    /// `Xrotation`: rotation about the file's x axis, degrees.
    RotationX,
    /// `Yrotation`: rotation about the file's y axis, degrees.
    RotationY,
    /// `Zrotation`: rotation about the file's z axis, degrees.
    RotationZ,
}

/// A joint of the hierarchy, in file order (parents before children).
#[derive(Clone, Debug)]
pub struct BvhJoint {
    /// The joint's name as written after `ROOT` / `JOINT` (`End Site`s are not joints here).
    pub name: String,
    /// Index of the parent joint in [`Bvh::joints`]; `None` for the root.
    pub parent: Option<usize>,
    /// `OFFSET` from the parent's origin, in the file's length unit and axes.
    pub offset: Vector3<f64>,
    /// The joint's channels in the order its frame values come.
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel in a frame's row.
    pub first_channel: usize,
}

/// A parsed BVH file.
#[derive(Clone, Debug)]
pub struct Bvh {
    /// The file it was read from (for messages).
    pub path: PathBuf,
    /// The hierarchy, parents before children.
    pub joints: Vec<BvhJoint>,
    /// `Frame Time`, s per frame (positive, at most a second).
    pub frame_time_s: f64,
    /// One row of channel values per frame.
    pub frames: Vec<Vec<f64>>,
}

struct Tokens<'a> {
    path: &'a Path,
    items: Vec<(usize, &'a str)>,
    next: usize,
}

impl<'a> Tokens<'a> {
    fn new(path: &'a Path, text: &'a str) -> Self {
        let items = text
            .lines()
            .enumerate()
            .flat_map(|(line, content)| {
                content.split_whitespace().map(move |word| (line + 1, word))
            })
            .collect();
        Tokens {
            path,
            items,
            next: 0,
        }
    }

    fn line(&self) -> usize {
        self.items
            .get(self.next)
            .or_else(|| self.items.last())
            .map_or(1, |(line, _)| *line)
    }

    fn error(&self, message: impl Into<String>) -> MotionError {
        MotionError::Malformed {
            file: self.path.to_path_buf(),
            line: self.line(),
            message: message.into(),
        }
    }

    fn peek(&self) -> Option<&'a str> {
        self.items.get(self.next).map(|(_, word)| *word)
    }

    fn word(&mut self, what: &str) -> Result<&'a str, MotionError> {
        match self.items.get(self.next) {
            Some((_, word)) => {
                self.next += 1;
                Ok(word)
            }
            None => Err(self.error(format!("the file ends where {what} was expected"))),
        }
    }

    fn expect(&mut self, keyword: &str) -> Result<(), MotionError> {
        let found = self.word(&format!("`{keyword}`"))?;
        if found.eq_ignore_ascii_case(keyword) {
            Ok(())
        } else {
            self.next -= 1;
            Err(self.error(format!("expected `{keyword}`, found `{found}`")))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, MotionError> {
        let found = self.word(what)?;
        match found.parse::<f64>() {
            Ok(value) if value.is_finite() => Ok(value),
            _ => {
                self.next -= 1;
                Err(self.error(format!("expected a number for {what}, found `{found}`")))
            }
        }
    }

    fn count(&mut self, what: &str) -> Result<usize, MotionError> {
        let found = self.word(what)?;
        found.parse::<usize>().map_err(|_| {
            self.next -= 1;
            self.error(format!("expected a count for {what}, found `{found}`"))
        })
    }
}

fn parse_channel(word: &str) -> Option<Channel> {
    match word.to_ascii_lowercase().as_str() {
        "xposition" => Some(Channel::PositionX),
        "yposition" => Some(Channel::PositionY),
        "zposition" => Some(Channel::PositionZ),
        "xrotation" => Some(Channel::RotationX),
        "yrotation" => Some(Channel::RotationY),
        "zrotation" => Some(Channel::RotationZ),
        _ => None,
    }
}

/// Longest frame time accepted, s.
pub const MAX_FRAME_TIME_S: f64 = 1.0;

impl Bvh {
    /// Reads and parses a BVH file.
    pub fn load(path: &Path) -> Result<Bvh, MotionError> {
        let text = std::fs::read_to_string(path).map_err(|source| MotionError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Bvh::parse(path, &text)
    }

    /// Parses BVH text; `path` only names the source in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Bvh, MotionError> {
        let mut tokens = Tokens::new(path, text);
        tokens.expect("HIERARCHY")?;
        let mut joints: Vec<BvhJoint> = Vec::new();
        let mut channel_count = 0;
        // Open braces: Some(joint) for a joint's block, None for an End Site.
        let mut open: Vec<Option<usize>> = Vec::new();
        loop {
            let keyword = tokens.word("a joint, `End Site` or `MOTION`")?;
            match keyword.to_ascii_uppercase().as_str() {
                "ROOT" | "JOINT" => {
                    let is_root = keyword.eq_ignore_ascii_case("ROOT");
                    if is_root != open.is_empty() {
                        return Err(tokens.error(if is_root {
                            "ROOT inside another joint"
                        } else {
                            "JOINT outside any ROOT"
                        }));
                    }
                    if is_root && !joints.is_empty() {
                        return Err(tokens.error("more than one ROOT is not supported"));
                    }
                    let name = tokens.word("a joint name")?.to_string();
                    let parent = open.last().copied().flatten();
                    if !open.is_empty() && parent.is_none() {
                        return Err(tokens.error("a joint inside an End Site"));
                    }
                    tokens.expect("{")?;
                    tokens.expect("OFFSET")?;
                    let offset = Vector3::new(
                        tokens.number("OFFSET x")?,
                        tokens.number("OFFSET y")?,
                        tokens.number("OFFSET z")?,
                    );
                    let mut channels = Vec::new();
                    if tokens
                        .peek()
                        .is_some_and(|w| w.eq_ignore_ascii_case("CHANNELS"))
                    {
                        tokens.expect("CHANNELS")?;
                        let count = tokens.count("the number of channels")?;
                        if count > 6 {
                            return Err(
                                tokens.error(format!("{count} channels on one joint (at most 6)"))
                            );
                        }
                        for _ in 0..count {
                            let word = tokens.word("a channel name")?;
                            match parse_channel(word) {
                                Some(channel) => channels.push(channel),
                                None => {
                                    tokens.next -= 1;
                                    return Err(tokens.error(format!("unknown channel `{word}`")));
                                }
                            }
                        }
                    }
                    joints.push(BvhJoint {
                        name,
                        parent,
                        offset,
                        first_channel: channel_count,
                        channels,
                    });
                    channel_count += joints.last().map_or(0, |j| j.channels.len());
                    open.push(Some(joints.len() - 1));
                }
                "END" => {
                    tokens.expect("Site")?;
                    tokens.expect("{")?;
                    tokens.expect("OFFSET")?;
                    for axis in ["x", "y", "z"] {
                        tokens.number(&format!("End Site OFFSET {axis}"))?;
                    }
                    open.push(None);
                }
                "}" => {
                    if open.pop().is_none() {
                        tokens.next -= 1;
                        return Err(tokens.error("unbalanced `}`"));
                    }
                }
                "MOTION" => {
                    if !open.is_empty() {
                        tokens.next -= 1;
                        return Err(tokens.error("MOTION before the hierarchy's braces are closed"));
                    }
                    break;
                }
                other => {
                    tokens.next -= 1;
                    return Err(tokens.error(format!("unexpected `{other}` in the hierarchy")));
                }
            }
        }
        if joints.is_empty() {
            return Err(tokens.error("the hierarchy has no joints"));
        }
        tokens.expect("Frames:")?;
        let frame_count = tokens.count("the frame count")?;
        tokens.expect("Frame")?;
        tokens.expect("Time:")?;
        let frame_time_s = tokens.number("the frame time")?;
        if frame_time_s <= 0.0 {
            tokens.next -= 1;
            return Err(tokens.error(format!("frame time {frame_time_s} s is not positive")));
        }
        // Resampling to the target rate makes (frames × frame time × rate) poses: an absurd frame time (found by
        // the fuzzer: 1540841 s) would ask for terabytes. Motion capture is never slower than 1 frame per second.
        if !frame_time_s.is_finite() || frame_time_s > MAX_FRAME_TIME_S {
            tokens.next -= 1;
            return Err(tokens.error(format!(
                "frame time {frame_time_s} s is longer than {MAX_FRAME_TIME_S} s"
            )));
        }
        // The count is only a claim until the rows are there; do not reserve for a huge one.
        let mut frames = Vec::with_capacity(frame_count.min(100_000));
        for frame in 0..frame_count {
            let mut row = Vec::with_capacity(channel_count);
            for _ in 0..channel_count {
                row.push(tokens.number(&format!("a channel value of frame {frame}"))?);
            }
            frames.push(row);
        }
        if let Some(extra) = tokens.peek() {
            return Err(tokens.error(format!(
                "unexpected `{extra}` after the {frame_count} frames the header announces"
            )));
        }
        Ok(Bvh {
            path: path.to_path_buf(),
            joints,
            frame_time_s,
            frames,
        })
    }

    /// Index of a joint by name.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Global transform of every joint at one frame, in the file's units and axes.
    pub fn global_transforms(&self, frame: &[f64]) -> Vec<Isometry3<f64>> {
        let mut globals: Vec<Isometry3<f64>> = Vec::with_capacity(self.joints.len());
        for joint in &self.joints {
            let mut translation = joint.offset;
            let mut rotation = UnitQuaternion::identity();
            for (k, channel) in joint.channels.iter().enumerate() {
                let value = frame.get(joint.first_channel + k).copied().unwrap_or(0.0);
                let angle = value.to_radians();
                match channel {
                    Channel::PositionX => translation.x = value,
                    Channel::PositionY => translation.y = value,
                    Channel::PositionZ => translation.z = value,
                    Channel::RotationX => {
                        rotation *= UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle)
                    }
                    Channel::RotationY => {
                        rotation *= UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle)
                    }
                    Channel::RotationZ => {
                        rotation *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
                    }
                }
            }
            let local = Isometry3::from_parts(Translation3::from(translation), rotation);
            let global = match joint.parent.and_then(|p| globals.get(p)) {
                Some(parent) => parent * local,
                None => local,
            };
            globals.push(global);
        }
        globals
    }

    /// Position of every joint at one frame, in the file's units and axes.
    pub fn joint_positions(&self, frame: &[f64]) -> Vec<Vector3<f64>> {
        self.global_transforms(frame)
            .iter()
            .map(|t| t.transform_point(&Point3::origin()).coords)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_BONES: &str = "HIERARCHY
ROOT a
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT b
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT c
    {
      OFFSET 0 2 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0 0 0 0 0 0 0 0 0 0
10 0 0 90 0 0 0 0 0 0 0 0
";

    #[test]
    fn forward_kinematics_reproduces_hand_computed_positions() {
        let bvh = Bvh::parse(Path::new("two.bvh"), TWO_BONES).unwrap();
        assert_eq!(bvh.joints.len(), 3);
        let rest = bvh.joint_positions(&bvh.frames[0]);
        assert!((rest[2] - Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12);
        // Root moved by 10 along x and turned 90° about z: (1,0,0) -> (0,1,0), (0,2,0) -> (-2,0,0).
        let moved = bvh.joint_positions(&bvh.frames[1]);
        assert!((moved[1] - Vector3::new(10.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((moved[2] - Vector3::new(8.0, 1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn malformed_files_give_errors_naming_the_line() {
        let truncated = TWO_BONES.replace("10 0 0 90 0 0 0 0 0 0 0 0\n", "10 0 0 90\n");
        let error = Bvh::parse(Path::new("cut.bvh"), &truncated).unwrap_err();
        let text = error.to_string();
        assert!(text.contains("cut.bvh") && text.contains(":25:"), "{text}");
        let garbage = TWO_BONES.replace("OFFSET 0 2 0", "OFFSET 0 two 0");
        let text = Bvh::parse(Path::new("g.bvh"), &garbage)
            .unwrap_err()
            .to_string();
        assert!(text.contains(":12:") && text.contains("`two`"), "{text}");
        for broken in [
            "",
            "HIERARCHY",
            "HIERARCHY\nROOT a\n{\n",
            "MOTION\nFrames: 1",
        ] {
            assert!(Bvh::parse(Path::new("x.bvh"), broken).is_err());
        }
    }
}
