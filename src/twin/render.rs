//! Offscreen PNG frames of the twin: MuJoCo's renderer on an EGL device context (mujoco-rs opens the EGL device
//! platform itself, so no display and no environment variable is needed; Mesa's software driver works headless).

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

use super::{Twin, TwinError, model, poses};
use crate::arm::kinematics::{EndEffector, Kinematics};

/// The scene's fixed camera used when it has one; otherwise MuJoCo's free camera looks at the model's centre.
pub const CAMERA: &str = "overview";

/// Draws frames of one twin; keeps the GL context between frames.
pub struct FrameWriter {
    renderer: MjRenderer,
}

impl std::fmt::Debug for FrameWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameWriter").finish_non_exhaustive()
    }
}

impl FrameWriter {
    /// Starts an offscreen renderer for `twin`'s model, frames `width` × `height` px, through [`CAMERA`].
    pub fn new(twin: &Twin, width: u32, height: u32) -> Result<Self, TwinError> {
        let model = twin.model();
        let camera = match model.name_to_id(MjtObjBase::mjOBJ_CAMERA, CAMERA) {
            Some(id) => MjvCamera::new_fixed(id),
            None => MjvCamera::new_free(model),
        };
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .camera(camera)
            .png_compression(mujoco_rs::renderer::png::Compression::High)
            .build(model)
            .map_err(|error| TwinError::Render {
                message: format!("cannot start the offscreen renderer ({width}x{height}): {error}"),
            })?;
        Ok(Self { renderer })
    }

    /// Renders the twin's current state and writes it to `path` as PNG.
    pub fn write_png(&mut self, twin: &mut Twin, path: &Path) -> Result<(), TwinError> {
        let render_error = |error: RendererError| TwinError::Render {
            message: format!("{}: {error}", path.display()),
        };
        self.renderer
            .sync_data(twin.data_mut())
            .map_err(render_error)?;
        self.renderer.render().map_err(render_error)?;
        self.renderer.save_rgb(path).map_err(render_error)
    }
}

/// Renders named poses ([`poses`]; `all` for every one) of the arm from `urdf` on the desk scene into
/// `out/twin_<name>.png`, `width` × `height` px; returns the files written. What `esfp twin render` runs.
pub fn render_poses(
    out: &Path,
    requested: &[String],
    width: u32,
    height: u32,
    urdf: &Path,
    effector: EndEffector,
) -> Result<Vec<PathBuf>, TwinError> {
    let fail = |message: String| TwinError::Render { message };
    let names: Vec<&str> = if requested.iter().any(|name| name == "all") {
        poses::names()
    } else {
        requested.iter().map(String::as_str).collect()
    };
    let mut chosen = Vec::new();
    for name in names {
        let (target_mm, wrist_deg) = poses::find(name).ok_or_else(|| TwinError::UnknownPose {
            name: name.to_string(),
            known: format!("{}, all", poses::names().join(", ")),
        })?;
        chosen.push((name, target_mm, wrist_deg));
    }
    let mut twin = Twin::desk(&model::default_scene_path(), urdf, effector)?;
    // MuJoCo renders into the scene's offscreen buffer, whose size scenes/desk.xml sets.
    let global = &twin.model().vis().global;
    let (max_width, max_height) = (
        global.offwidth.max(16) as u32,
        global.offheight.max(16) as u32,
    );
    if !(16..=max_width).contains(&width) || !(16..=max_height).contains(&height) {
        return Err(TwinError::RenderSize {
            width,
            height,
            max_width,
            max_height,
        });
    }
    std::fs::create_dir_all(out).map_err(|source| TwinError::Output {
        path: out.to_path_buf(),
        source,
    })?;
    let kinematics = Kinematics::new(effector);
    let mut writer = FrameWriter::new(&twin, width, height)?;
    let mut written = Vec::new();
    for (name, target_mm, wrist_deg) in chosen {
        let joints = kinematics.inverse(&target_mm).map_err(|_| {
            fail(format!(
                "pose `{name}` is not reachable with this end effector"
            ))
        })?;
        twin.set_pose(&joints, wrist_deg);
        let path = out.join(format!("twin_{name}.png"));
        writer.write_png(&mut twin, &path)?;
        written.push(path);
    }
    Ok(written)
}
