//! `esfp estimate`: frames (video file, image folder or camera) → a joint file and a run summary.
//!
//! Exit codes as in `docs/exit-codes.md`: 0 when every frame was processed and at least one held a person (frames
//! without one are written as explicit no-pose frames); 3 (input) also when no frame held a person, after the joint
//! file and the summary were written in full. A truncated video yields the frames that could be decoded and a
//! warning.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use esfp::estimate::blazepose::{BlazePose, BlazePoseConfig};
use esfp::estimate::joints_file::{JointsMeta, JointsWriter};
use esfp::estimate::lifting::{CameraModel, DEFAULT_HORIZONTAL_FOV_DEG, Intrinsics};
use esfp::estimate::romp::{RompConfig, RompModel};
use esfp::estimate::source::{FrameSource, ImageFolderSource, Prefetch, VideoSource, open_camera};
use esfp::estimate::{BlazePoseModel, FrameEstimator, FrameModel, write_estimates};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// BlazePose GHUM (bundled by scripts/setup).
    Blazepose,
    /// A ROMP ONNX model given with --romp-model.
    Romp,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["video", "images", "camera"])))]
pub struct EstimateArgs {
    #[command(flatten)]
    pub source: crate::cli::run_frames::FrameSourceArgs,
    /// The joint file to write (.json or .csv; schema in docs/joints-file.md).
    #[arg(long, value_name = "JOINTS")]
    pub out: PathBuf,
    /// Also write a run summary {"frames","frames_with_pose","fps","detector_calls"} as JSON.
    #[arg(long, value_name = "SUMMARY.json")]
    pub json: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "blazepose")]
    pub backend: Backend,
    /// The ROMP ONNX model (with --backend romp).
    #[arg(long, value_name = "FILE")]
    pub romp_model: Option<PathBuf>,
    /// Horizontal field of view of the camera in degrees (ignored with --intrinsics).
    #[arg(long, default_value_t = DEFAULT_HORIZONTAL_FOV_DEG)]
    pub fov: f64,
    /// Calibrated intrinsics in pixels: fx,fy,cx,cy.
    #[arg(long, value_name = "FX,FY,CX,CY", value_delimiter = ',', num_args = 4)]
    pub intrinsics: Option<Vec<f64>>,
    /// Run the person detector on every frame instead of tracking (unrelated photos).
    #[arg(long)]
    pub no_tracking: bool,
    /// ONNX Runtime intra-op threads per network; 0: two where the machine has them (as `estimate.threads`).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Frame rate to assume for an image folder.
    #[arg(long, default_value_t = 30.0)]
    pub images_fps: f64,
    /// Stop after this many frames (cameras run until interrupted otherwise).
    #[arg(long, value_name = "N", value_parser = crate::cli::count::<u64>)]
    pub max_frames: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn camera_model(args: &EstimateArgs) -> anyhow::Result<CameraModel> {
    if let Some(values) = &args.intrinsics {
        let [fx, fy, cx, cy] = values[..] else {
            bail!("--intrinsics needs four numbers fx,fy,cx,cy");
        };
        if !(fx > 0.0 && fy > 0.0) {
            bail!("--intrinsics: focal lengths must be positive (got fx={fx}, fy={fy})");
        }
        return Ok(CameraModel::Fixed(Intrinsics { fx, fy, cx, cy }));
    }
    if !(args.fov > 1.0 && args.fov < 179.0) {
        bail!(
            "--fov {} is not a field of view in degrees (1..179)",
            args.fov
        );
    }
    Ok(CameraModel::HorizontalFov { degrees: args.fov })
}

/// Decoding runs on its own thread, a few frames ahead of inference.
const PREFETCH_DEPTH: usize = 3;

fn open_source(args: &EstimateArgs) -> anyhow::Result<(Prefetch, String)> {
    if let Some(video) = &args.source.video {
        let path = video.clone();
        // One decoder thread: the other core is busy with inference.
        let source = Prefetch::spawn(move || VideoSource::open(path, 1), PREFETCH_DEPTH)?;
        return Ok((source, video.display().to_string()));
    }
    if let Some(folder) = &args.source.images {
        let (path, fps) = (folder.clone(), args.images_fps);
        let source = Prefetch::spawn(move || ImageFolderSource::open(path, fps), PREFETCH_DEPTH)?;
        return Ok((source, folder.display().to_string()));
    }
    if let Some(index) = args.source.camera {
        let source = Prefetch::spawn(move || open_camera(index), 1)?;
        return Ok((source, format!("camera {index}")));
    }
    bail!("give one of --video, --images or --camera")
}

fn model(args: &EstimateArgs, camera: CameraModel) -> anyhow::Result<Box<dyn FrameModel>> {
    let threads = esfp::config::intra_threads(args.threads);
    Ok(match args.backend {
        Backend::Blazepose => {
            let config = BlazePoseConfig {
                tracking: !args.no_tracking,
                intra_threads: threads,
                ..BlazePoseConfig::default()
            };
            Box::new(BlazePoseModel::new(BlazePose::from_cache(config)?, camera))
        }
        Backend::Romp => {
            let Some(path) = &args.romp_model else {
                bail!(
                    "--backend romp needs --romp-model FILE (see docs/joints-file.md, section \"ROMP models\")"
                );
            };
            let config = RompConfig {
                intra_threads: threads,
                ..RompConfig::default()
            };
            Box::new(RompModel::open(path, config, camera)?)
        }
    })
}

pub fn run(args: EstimateArgs) -> anyhow::Result<()> {
    let input = (args.source.video.as_deref().map(|p| ("--video", p))).or(args
        .source
        .images
        .as_deref()
        .map(|p| ("--images", p)));
    let mut outputs = vec![("--out", args.out.as_path())];
    outputs.extend(args.json.as_deref().map(|p| ("--json", p)));
    super::exit::distinct_outputs(input.as_slice(), &outputs)?;
    let camera = camera_model(&args)?;
    // Models first: a missing model is reported before any decoding starts.
    let model = model(&args, camera)?;
    let (source, source_name) = open_source(&args)?;
    let announced_frames = source.frame_count_hint();
    let meta = JointsMeta {
        fps: source.fps_hint(),
        source: Some(source_name.clone()),
    };
    let mut estimator = FrameEstimator::new(source, model);
    let writer = JointsWriter::create(&args.out, &meta)
        .with_context(|| super::exit::OutputPath(args.out.clone()))?;
    let length = announced_frames.map(|n| args.max_frames.map_or(n, |m| m.min(n)));
    let progress = esfp::progress::frames(length, !args.quiet);
    let summary = write_estimates(&mut estimator, writer, args.max_frames, &progress)
        .with_context(|| format!("estimating poses in {source_name}"))?;
    if summary.frames == 0 {
        let _ = std::fs::remove_file(&args.out);
        return Err(super::exit::Classified::new(
            super::exit::Exit::Input,
            format!("{source_name}: no frame could be decoded"),
        )
        .into());
    }
    if let Some(announced) = announced_frames
        && args.max_frames.is_none()
        && summary.frames < announced
    {
        eprintln!(
            "esfp: warning: {source_name} announces {announced} frames but only {} could be decoded (truncated or damaged file?)",
            summary.frames
        );
    }
    let text = serde_json::to_string(&summary)?;
    if let Some(path) = &args.json {
        super::exit::write_atomically(path, &format!("{text}\n"))?;
    }
    println!("{text}");
    if summary.frames_with_pose == 0 {
        // The joint file is complete and honest (every frame a no-pose entry), but a run that found nobody is not
        // what the user asked for: say so with the input's exit code.
        return Err(super::exit::Classified::new(
            super::exit::Exit::Input,
            format!(
                "no person was found in any of the {} frames of {source_name} ({} holds them as no-pose frames)",
                summary.frames,
                args.out.display()
            ),
        )
        .into());
    }
    Ok(())
}
