//! The binary's exit codes, in one place (documented in docs/exit-codes.md).
//!
//! Subcommands return `anyhow` errors; [`code_for`] walks each error's chain and picks the code from the first
//! error it recognises: the library's typed errors (joint files, BVH, URDF, configuration, video sources, the
//! session and its sinks, the safety gate) and the markers below, which subcommands attach with
//! `.context(...)` where the type alone does not tell (an output path, an interrupted run).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use esfp::arm::link::SinkError;
use esfp::arm::session::SessionError;

/// Why the program stopped, as a process exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    Success = 0,
    /// Anything not classified below (a bug, an environment problem).
    Failure = 1,
    /// Command-line usage: clap exits with this code itself, before any subcommand runs; also a command line
    /// whose outputs would overwrite its inputs.
    Usage = 2,
    /// An input file is missing, empty, of the wrong format or malformed (joints, video, images, BVH, URDF,
    /// configuration, command log).
    Input = 3,
    /// An output (summary, joint file, command log, recording) cannot be written.
    Output = 4,
    /// The arm or its port: missing, busy, vanished, not a uArm, silent, or refusing a start-up command.
    Device = 5,
    /// The safety gate refused a command; the run stopped and only the safe stop was sent.
    Safety = 6,
    /// Ctrl-C or SIGTERM; the arm was stopped first.
    Interrupted = 130,
}

impl Exit {
    pub fn code(self) -> ExitCode {
        ExitCode::from(self as u8)
    }
}

/// Context marker: writing `path` failed.
#[derive(Debug, Clone)]
pub struct OutputPath(pub PathBuf);

impl std::fmt::Display for OutputPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot write {}", self.0.display())
    }
}

/// Context marker: reading the input `path` failed.
#[derive(Debug, Clone)]
pub struct InputPath(pub PathBuf);

impl std::fmt::Display for InputPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot use the input {}", self.0.display())
    }
}

/// Error marker with an explicit class (for failures only a subcommand can classify).
#[derive(Debug, Clone, thiserror::Error)]
#[error("{message}")]
pub struct Classified {
    pub exit: Exit,
    pub message: String,
}

impl Classified {
    pub fn new(exit: Exit, message: impl Into<String>) -> Self {
        Classified {
            exit,
            message: message.into(),
        }
    }
}

/// The exit code for a session failure (the run's device or the safety gate).
pub fn session_exit(error: &SessionError) -> Exit {
    match error {
        SessionError::Unsafe { .. } => Exit::Safety,
        SessionError::Link(sink) => sink_exit(sink),
        SessionError::Encode(_) => Exit::Safety,
        _ => Exit::Device,
    }
}

fn sink_exit(error: &SinkError) -> Exit {
    match error {
        SinkError::Log { .. } => Exit::Output,
        _ => Exit::Device,
    }
}

/// The message for an error: each cause of its chain once. Many library errors already write their cause into
/// their own message (`cannot read X: {source}`) and also expose it as their source, so printing the chain as it
/// is (`{:#}`) would repeat the same words once per level; a cause whose text the message already holds adds
/// nothing.
pub fn message(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

/// The exit code for an error.
pub fn code_for(error: &anyhow::Error) -> Exit {
    // Markers first: they are the subcommand's own judgement.
    if let Some(marked) = error.downcast_ref::<Classified>() {
        return marked.exit;
    }
    if error.downcast_ref::<OutputPath>().is_some() {
        return Exit::Output;
    }
    if error.downcast_ref::<InputPath>().is_some() {
        return Exit::Input;
    }
    for cause in error.chain() {
        if let Some(marked) = cause.downcast_ref::<Classified>() {
            return marked.exit;
        }
        // A camera that is missing or fails is a device, as `esfp run --camera` reports it.
        if let Some(esfp::estimate::source::SourceError::Camera { .. }) = cause.downcast_ref() {
            return Exit::Device;
        }
        if let Some(session) = cause.downcast_ref::<SessionError>() {
            return session_exit(session);
        }
        if let Some(sink) = cause.downcast_ref::<SinkError>() {
            return sink_exit(sink);
        }
        if let Some(pipeline) = cause.downcast_ref::<esfp::pipeline::PipelineError>() {
            return match pipeline {
                esfp::pipeline::PipelineError::Twin(_) => Exit::Failure,
                _ => Exit::Input,
            };
        }
        // The library's transparent variants hide their inner error from the chain, so they are judged here.
        if let Some(benchmark) = cause.downcast_ref::<esfp::metrics::benchmark::BenchmarkError>() {
            use esfp::metrics::benchmark::BenchmarkError as B;
            return match benchmark {
                B::MethodOutput { .. } | B::ThreadPanicked => Exit::Failure,
                B::Outputs { .. } => Exit::Output,
                _ => Exit::Input,
            };
        }
        if let Some(export) = cause.downcast_ref::<esfp::motion::export::ExportError>() {
            return match export {
                esfp::motion::export::ExportError::Write { .. } => Exit::Output,
                _ => Exit::Input,
            };
        }
        if let Some(demo) = cause.downcast_ref::<esfp::demo::DemoError>() {
            use esfp::demo::DemoError as D;
            match demo {
                D::Write { .. } | D::Record(_) => return Exit::Output,
                // A name the configuration got wrong; a learned model that cannot load is the environment's.
                D::NoiseProfile(_)
                | D::Smoother(esfp::smooth::SmoothError::UnknownMethod { .. }) => {
                    return Exit::Input;
                }
                _ => {}
            }
        }
        if let Some(soak) = cause.downcast_ref::<esfp::arm::soak::SoakError>() {
            use esfp::arm::soak::SoakError as S;
            return match soak {
                S::Setting { .. } | S::Retarget(_) | S::Clip { .. } => Exit::Input,
                S::Session(session) => session_exit(session),
                _ => Exit::Failure,
            };
        }
        // A recording is an output; an address that names no viewer is the user's input.
        if let Some(record) = cause.downcast_ref::<esfp::record::RecordError>() {
            use esfp::record::RecordError as R;
            return match record {
                R::BadUrl { .. } => Exit::Input,
                R::Unavailable | R::WriterGone | R::Read { .. } | R::Decode { .. } => Exit::Failure,
                _ => Exit::Output,
            };
        }
        // A smoother name nobody knows is the user's (command line or configuration); a learned model that cannot
        // load is the environment's.
        if let Some(smooth) = cause.downcast_ref::<esfp::smooth::SmoothError>() {
            return match smooth {
                esfp::smooth::SmoothError::UnknownMethod { .. } => Exit::Input,
                _ => Exit::Failure,
            };
        }
        if let Some(twin) = cause.downcast_ref::<esfp::twin::TwinError>() {
            return match twin {
                esfp::twin::TwinError::Read { .. }
                | esfp::twin::TwinError::Urdf { .. }
                | esfp::twin::TwinError::MissingJoint { .. }
                | esfp::twin::TwinError::MissingLink { .. }
                | esfp::twin::TwinError::BadJoint { .. }
                | esfp::twin::TwinError::GeometryMismatch { .. }
                | esfp::twin::TwinError::UnknownPose { .. }
                | esfp::twin::TwinError::RenderSize { .. } => Exit::Input,
                esfp::twin::TwinError::Output { .. } => Exit::Output,
                _ => Exit::Failure,
            };
        }
        if cause
            .downcast_ref::<esfp::estimate::joints_file::JointsFileError>()
            .is_some()
            || cause.downcast_ref::<esfp::motion::MotionError>().is_some()
            || cause
                .downcast_ref::<esfp::twin::replay::ReplayError>()
                .is_some()
            || cause
                .downcast_ref::<esfp::retarget::ConfigError>()
                .is_some()
            || cause.downcast_ref::<toml::de::Error>().is_some()
            || cause
                .downcast_ref::<esfp::config::ConfigFileError>()
                .is_some()
            || cause
                .downcast_ref::<esfp::estimate::source::SourceError>()
                .is_some()
            || cause
                .downcast_ref::<esfp::estimate::EstimateError>()
                .is_some_and(|e| !matches!(e, esfp::estimate::EstimateError::BlazePose(_)))
        {
            return Exit::Input;
        }
    }
    Exit::Failure
}

/// Refuses a command line whose outputs would overwrite one of its inputs or each other: each entry is the option
/// as the user typed it and its path (inputs that are not files, such as a camera, are left out by the caller).
pub fn distinct_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    for (k, (name, output)) in outputs.iter().enumerate() {
        let clash = inputs
            .iter()
            .map(|(other, path)| (other, path, "the input"))
            .chain(
                outputs[..k]
                    .iter()
                    .map(|(other, path)| (other, path, "the output")),
            )
            .find(|(_, path, _)| esfp::files::same_file(output, path));
        if let Some((other, _, role)) = clash {
            return Err(Classified::new(
                Exit::Usage,
                format!(
                    "{name} {} is also {role} {other}: give each output its own file",
                    output.display()
                ),
            )
            .into());
        }
    }
    Ok(())
}

/// [`esfp::files::check_writable`]; a failure names the output path.
pub fn check_writable(path: &Path) -> anyhow::Result<()> {
    use anyhow::Context;
    esfp::files::check_writable(path).with_context(|| OutputPath(path.to_path_buf()))
}

/// Writes `text` atomically ([`esfp::files::write_atomically`]); a failure names the output path.
pub fn write_atomically(path: &Path, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    esfp::files::write_atomically(path, text.as_bytes())
        .with_context(|| OutputPath(path.to_path_buf()))
}
