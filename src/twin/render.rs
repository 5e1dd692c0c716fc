//! Offscreen PNG frames of the twin: MuJoCo's renderer on an EGL device context (mujoco-rs opens the EGL device
//! platform itself, so no display and no environment variable is needed; Mesa's software driver works headless).

use std::path::Path;

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

use super::{Twin, TwinError};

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
