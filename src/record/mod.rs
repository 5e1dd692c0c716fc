//! Recordings of a run: a rerun `.rrd` with the performer, the arm, the target and the tool, scalar series and the
//! input video, plus a `report.md` with plots next to it.
//!
//! The command loop only moves its data into a channel ([`Recorder::tick`], [`Recorder::send`]); a writer thread
//! owns the rerun stream and does every conversion and logging call, so recording costs the loop one channel send
//! per tick. Entity paths and timelines are in [`paths`]; the viewer layout in `blueprint`.
//!
//! The rerun parts (the writer, the layout, reading back) need the `record` cargo feature; without it
//! [`Recorder::create`] says so, and the rest (arm primitives, reports and plots) still works.

pub mod arm;
#[cfg(feature = "record")]
pub mod blueprint;
#[cfg(feature = "record")]
pub mod inspect;
pub mod paths;
pub mod plot;
pub mod reach_boundary;
pub mod reach_plot;
pub mod report;
#[cfg(feature = "record")]
mod writer;

/// rerun's SDK under one name: the recording stream, blueprints and log types of `re_sdk`, the archetypes,
/// components and datatypes of `re_sdk_types` (what the `rerun` facade crate re-exports).
#[cfg(feature = "record")]
pub(crate) mod sdk {
    pub use re_sdk::*;
    pub use re_sdk_types::archetypes::*;
    pub use re_sdk_types::components::{Color, LineStrip2D, LineStrip3D, MediaType};
    pub use re_sdk_types::datatypes::{Quaternion, Rgba32};
}

use std::path::{Path, PathBuf};
#[cfg(feature = "record")]
use std::sync::mpsc;
#[cfg(feature = "record")]
use std::thread::JoinHandle;
use std::time::Instant;

use nalgebra::Matrix3;

use crate::arm::kinematics::Kinematics;
use crate::pipeline::TickReport;
use crate::skeleton::{JOINT_COUNT, Pose};

/// ` PATH`, or nothing for a recording without a file (a viewer's).
fn named(path: &Path) -> String {
    if path.as_os_str().is_empty() {
        String::new()
    } else {
        format!(" {}", path.display())
    }
}

/// Where `--record` writes when no file is named: `recordings/<stem>.rrd`.
pub fn default_recording_path(stem: &str) -> PathBuf {
    PathBuf::from("recordings").join(format!("{stem}.rrd"))
}

/// Why a recording or a report could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// This build has no recordings: it was compiled without the `record` feature.
    #[error(
        "this esfp was built without recordings; rebuild it with `cargo build --features record` to use --record"
    )]
    Unavailable,
    /// The SDK could not open the recording's destinations (the file, the viewer or server, the spawned viewer).
    #[cfg(feature = "record")]
    #[error("cannot create the recording {}: {source}", path.display())]
    Create {
        /// The recording file, or the destinations in words when there is no file.
        path: PathBuf,
        /// The SDK's error.
        #[source]
        source: sdk::RecordingStreamError,
    },
    /// A folder for a recording or a report could not be created.
    #[error("cannot create the folder {}: {source}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The SDK refused to log an entity into the recording.
    #[cfg(feature = "record")]
    #[error("logging `{entity}` into the recording failed: {source}")]
    Log {
        /// The entity path that was being logged.
        entity: String,
        /// The SDK's error.
        #[source]
        source: sdk::RecordingStreamError,
    },
    /// Flushing the recording's destinations at the end of the run failed.
    #[error("flushing the recording{} failed: {message}", named(path))]
    Flush {
        /// The recording file (empty when the recording has none).
        path: PathBuf,
        /// The SDK's error, in words.
        message: String,
    },
    /// The recording target names no file, no viewer or server to connect to and no viewer to spawn.
    #[error("a recording needs a destination: a file, --connect or --spawn")]
    NoDestination,
    /// `--connect` names no viewer or server the SDK can stream to.
    #[error(
        "`{url}` is not the address of a rerun viewer or server (expected e.g. {})",
        RecordTarget::DEFAULT_URL
    )]
    BadUrl {
        /// The address as given.
        url: String,
    },
    /// The writer thread panicked or ended without handing back its result.
    #[error("the recording's writer thread stopped unexpectedly")]
    WriterGone,
    /// A recording file could not be opened for reading back.
    #[error("cannot read the recording {}: {source}", path.display())]
    Read {
        /// The recording file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A recording file could not be decoded as a rerun stream.
    #[error("{} is not a readable rerun recording: {message}", path.display())]
    Decode {
        /// The recording file.
        path: PathBuf,
        /// The decoder's error, in words.
        message: String,
    },
    /// A file could not be written, or the writer thread could not be started.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file being written (the recording's when the writer thread failed to start).
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error("cannot draw the plot {}: {message}", path.display())]
    Plot {
        /// The PNG being drawn (empty when no font for the plots could be registered).
        path: PathBuf,
        /// What went wrong, in words.
        message: String,
    },
    /// A plot's image could not be encoded or saved.
    #[error("cannot encode the image {}: {source}", path.display())]
    Image {
        /// The PNG file.
        path: PathBuf,
        /// The image library's error.
        #[source]
        source: image::ImageError,
    },
}

/// What the input skeleton of a run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum SkeletonSource {
    /// The estimator's joints as they are (a joint file, no smoother in the chain).
    #[default]
    Raw,
    /// A smoother's output.
    Smoothed,
}

/// Settings of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderSettings {
    /// What the frames handed over with the ticks are.
    pub tick_skeleton: SkeletonSource,
    /// Kinematics used to pose the arm from the twin's tool.
    pub kinematics: Kinematics,
    /// Video frames are downscaled to at most this width, px.
    pub video_width_px: u32,
    /// Trails keep this many past positions.
    pub trail_length: usize,
    /// Ticks over which frames/s is averaged.
    pub fps_window: usize,
    /// A name for the recording in the viewer.
    pub name: String,
}

impl Default for RecorderSettings {
    fn default() -> Self {
        RecorderSettings {
            tick_skeleton: SkeletonSource::Raw,
            kinematics: Kinematics::default(),
            video_width_px: 320,
            trail_length: 90,
            fps_window: 30,
            name: "esfp run".to_string(),
        }
    }
}

/// One thing to record. Everything is owned so that it can cross to the writer thread.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum RecordEvent {
    /// One command tick of the run loop; `wall` is when the loop handed it over.
    Tick {
        /// What the tick saw and did (boxed: it is most of an event's size).
        report: Box<TickReport>,
        /// When the loop handed it over.
        wall: Instant,
    },
    /// The skeletons of one input frame: the estimator's and the smoother's, either may be missing.
    Skeletons {
        /// Index of the input frame (the `frame` timeline).
        frame_index: u64,
        /// Time of the frame since the run started, s (the `time` timeline).
        t_s: f64,
        /// The estimator's joints, human frame, m.
        raw_in_human: Option<Box<Pose>>,
        /// The smoother's joints, human frame, m.
        smoothed_in_human: Option<Box<Pose>>,
        /// Per-joint covariance of the smoothed joints, human frame, m².
        covariance_in_human_m2: Option<Box<[Matrix3<f64>; JOINT_COUNT]>>,
    },
    /// One video frame, RGB8, full size (the writer downscales it), with the 2-D joints found in it.
    Video {
        /// Index of the input frame (the `frame` timeline).
        frame_index: u64,
        /// Time of the frame since the run started, s (the `time` timeline).
        t_s: f64,
        /// Width of the frame, px.
        width: u32,
        /// Height of the frame, px.
        height: u32,
        /// The pixels, row by row, three bytes (R, G, B) each.
        rgb: Vec<u8>,
        /// The 2-D joints in the frame's pixel coordinates, when the estimator gives them.
        joints_in_image_px: Option<Box<[[f64; 2]; JOINT_COUNT]>>,
    },
    /// A stage's latency, ms, plotted under `series/latency_ms/<stage>`.
    StageLatency {
        /// Index of the input frame (the `frame` timeline).
        frame_index: u64,
        /// Time of the frame since the run started, s (the `time` timeline).
        t_s: f64,
        /// Name of the stage, the last part of the entity path (e.g. `estimate`).
        stage: &'static str,
        /// The stage's latency, ms.
        latency_ms: f64,
    },
    /// The run summary, markdown, logged once (static).
    Summary {
        /// The summary's markdown text.
        markdown: String,
    },
}

/// What the writer logged, for messages and checks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Command ticks logged.
    pub ticks: u64,
    /// Skeleton frames logged (from skeleton events and from ticks carrying a new frame).
    pub skeleton_frames: u64,
    /// Video frames logged.
    pub video_frames: u64,
    /// Tracking-error samples logged.
    pub tracking_samples: u64,
}

/// What [`Recorder::finish`] hands back: the counts and the series a report plots.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Finished {
    /// What the writer logged.
    pub stats: RecordStats,
    /// The per-tick positions and tracking errors a run report plots.
    pub series: report::RunSeries,
}

/// Where a recording goes: a file, a running viewer or server (`rerun+http://HOST:PORT/proxy`), a viewer
/// spawned for the run; any of them together.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordTarget {
    /// The `.rrd` file to write, if any.
    pub file: Option<PathBuf>,
    /// The URL of a running viewer or server to stream to, if any.
    pub connect: Option<String>,
    /// Whether to spawn a viewer for the run and stream to it.
    pub spawn: bool,
}

impl RecordTarget {
    /// The rerun SDK's default address of a local viewer or server.
    pub const DEFAULT_URL: &'static str = "rerun+http://127.0.0.1:9876/proxy";

    /// Whether the target has no destination at all.
    pub fn is_empty(&self) -> bool {
        self.file.is_none() && self.connect.is_none() && !self.spawn
    }

    /// The destinations in words.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(file) = &self.file {
            parts.push(file.display().to_string());
        }
        if let Some(url) = &self.connect {
            parts.push(url.clone());
        }
        if self.spawn {
            parts.push("a spawned viewer".to_string());
        }
        parts.join(" + ")
    }
}

/// A recording being written. Dropping it without [`Recorder::finish`] still ends the writer, but loses the
/// error report.
#[cfg(feature = "record")]
pub struct Recorder {
    path: PathBuf,
    file: bool,
    sender: Option<mpsc::Sender<RecordEvent>>,
    worker: Option<JoinHandle<Result<Finished, RecordError>>>,
}

#[cfg(feature = "record")]
impl Recorder {
    /// Opens `path` (creating its folder) and starts the writer thread; the default layout is embedded.
    pub fn create(path: &Path, settings: RecorderSettings) -> Result<Self, RecordError> {
        Self::open(
            &RecordTarget {
                file: Some(path.to_path_buf()),
                ..RecordTarget::default()
            },
            settings,
        )
    }

    /// Opens every destination of `target` at once (a file, a running viewer or server, a viewer spawned here),
    /// through the SDK's own sinks, and starts the writer thread. Everything is written while the run goes.
    pub fn open(target: &RecordTarget, settings: RecorderSettings) -> Result<Self, RecordError> {
        let path = target.file.clone().unwrap_or_default();
        let create_error = |source| RecordError::Create {
            path: target
                .file
                .clone()
                .unwrap_or_else(|| PathBuf::from(target.describe())),
            source,
        };
        if let Some(parent) = target
            .file
            .as_deref()
            .and_then(Path::parent)
            .filter(|p| !p.as_os_str().is_empty())
        {
            std::fs::create_dir_all(parent).map_err(|source| RecordError::Folder {
                path: parent.to_path_buf(),
                source,
            })?;
        }
        if let Some(url) = &target.connect
            && url.parse::<sdk::external::re_uri::RedapUri>().is_err()
        {
            return Err(RecordError::BadUrl { url: url.clone() });
        }
        let builder = sdk::RecordingStreamBuilder::new("esfp")
            .recording_name(settings.name.clone())
            .with_blueprint(blueprint::default_blueprint());
        let connect_url = if target.spawn {
            // The SDK's own spawn: a viewer from PATH (or the one already listening on the port).
            let spawned =
                sdk::spawn(&sdk::SpawnOptions::default()).map_err(|e| create_error(e.into()))?;
            Some(format!("rerun+http://127.0.0.1:{}/proxy", spawned.port))
        } else {
            target.connect.clone()
        };
        let stream = match (&target.file, connect_url) {
            (Some(file), None) => builder.save(file).map_err(create_error)?,
            (None, Some(url)) => builder.connect_grpc_opts(url).map_err(create_error)?,
            (Some(file), Some(url)) => {
                let uri = match url.parse::<sdk::external::re_uri::RedapUri>() {
                    Ok(sdk::external::re_uri::RedapUri::Proxy(uri)) => uri,
                    _ => return Err(create_error(sdk::RecordingStreamError::NotAProxyEndpoint)),
                };
                let file_sink =
                    sdk::sink::FileSink::new(file).map_err(|e| create_error(e.into()))?;
                let sinks: Vec<Box<dyn sdk::sink::LogSink>> =
                    vec![Box::new(file_sink), Box::new(sdk::sink::GrpcSink::new(uri))];
                builder.set_sinks(sinks).map_err(create_error)?
            }
            (None, None) => return Err(RecordError::NoDestination),
        };
        let (sender, receiver) = mpsc::channel();
        let worker_path = path.clone();
        let worker = std::thread::Builder::new()
            .name("esfp-record".to_string())
            .spawn(move || writer::run(stream, settings, receiver, &worker_path))
            .map_err(|source| RecordError::Write {
                path: path.clone(),
                source,
            })?;
        Ok(Recorder {
            path,
            file: target.file.is_some(),
            sender: Some(sender),
            worker: Some(worker),
        })
    }

    /// The recording file, when the target has one (a viewer-only recording has none).
    pub fn file(&self) -> Option<&Path> {
        self.file.then_some(self.path.as_path())
    }

    /// The recording file's path; empty for a viewer-only recording (see [`Recorder::file`]).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Hands an event to the writer; never blocks. Events after a writer failure are dropped (the failure is
    /// reported by [`Recorder::finish`]).
    pub fn send(&self, event: RecordEvent) {
        if let Some(sender) = &self.sender {
            let _ = sender.send(event);
        }
    }

    /// Hands over one tick of the run loop, stamped with the wall clock (for frames/s).
    pub fn tick(&self, report: TickReport) {
        self.send(RecordEvent::Tick {
            report: Box::new(report),
            wall: Instant::now(),
        });
    }

    /// Waits for the writer to log everything and close the file.
    pub fn finish(mut self) -> Result<Finished, RecordError> {
        self.sender.take();
        match self.worker.take() {
            Some(worker) => worker.join().map_err(|_| RecordError::WriterGone)?,
            None => Err(RecordError::WriterGone),
        }
    }
}

#[cfg(feature = "record")]
impl Drop for Recorder {
    fn drop(&mut self) {
        self.sender.take();
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// Without the `record` feature there is no writer: creating a recording fails with [`RecordError::Unavailable`].
#[cfg(not(feature = "record"))]
pub struct Recorder {
    path: PathBuf,
}

#[cfg(not(feature = "record"))]
impl Recorder {
    pub fn create(_path: &Path, _settings: RecorderSettings) -> Result<Self, RecordError> {
        Err(RecordError::Unavailable)
    }

    pub fn open(_target: &RecordTarget, _settings: RecorderSettings) -> Result<Self, RecordError> {
        Err(RecordError::Unavailable)
    }

    pub fn file(&self) -> Option<&Path> {
        None
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn send(&self, _event: RecordEvent) {}

    pub fn tick(&self, report: TickReport) {
        self.send(RecordEvent::Tick {
            report: Box::new(report),
            wall: Instant::now(),
        });
    }

    pub fn finish(self) -> Result<Finished, RecordError> {
        Err(RecordError::Unavailable)
    }
}

/// Ends a run's recording: logs the summary into it, waits for the writer, and writes the report folder next to
/// it (when the recording has a file). Returns what was logged and the report's path.
pub fn finish_run(
    recorder: Recorder,
    title: &str,
    summary: &serde_json::Value,
) -> Result<(Finished, Option<PathBuf>), RecordError> {
    recorder.send(RecordEvent::Summary {
        markdown: format!("# {title}\n\n{}", report::summary_markdown(summary)),
    });
    let path = recorder.file().map(Path::to_path_buf);
    let finished = recorder.finish()?;
    let report = match path {
        Some(path) => Some(report::write_run_report(
            &path,
            title,
            summary,
            &finished.series,
        )?),
        None => None,
    };
    Ok((finished, report))
}
