//! `esfp twin ...`: export the MuJoCo model, replay a command log through emulator + twin, render pictures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};

use esfp::arm::kinematics::EndEffector;
use esfp::twin::{Twin, model, replay};

#[derive(Args)]
pub struct TwinArgs {
    #[command(subcommand)]
    command: TwinCommand,
    /// The arm's URDF (default: the one that ships in assets/).
    #[arg(long, global = true)]
    urdf: Option<PathBuf>,
    /// End effector whose tool point the twin's tool site marks.
    #[arg(long, global = true, value_enum, default_value_t = Effector::Normal)]
    effector: Effector,
}

#[derive(Subcommand)]
enum TwinCommand {
    /// Write the MuJoCo model generated from the URDF (loads in stock MuJoCo).
    ExportMjcf {
        /// Output MJCF file. Name it scenes/uarm_swift_pro.xml to open scenes/desk.xml in MuJoCo's viewer.
        out: PathBuf,
        /// Write the whole desk scene with the arm as one self-contained file instead of the arm alone.
        #[arg(long)]
        scene: bool,
    },
    /// Replay a G-code command log through the firmware emulator driving the twin; write the checks as JSON.
    Replay {
        /// Command log: one G-code line per line, optional `t=<seconds> ` prefix and `;` comment.
        file: PathBuf,
        /// Where to write the JSON report.
        #[arg(long)]
        json: PathBuf,
        /// Exit non-zero on any violation (unreached target, E21 or E22 rejection, a line the firmware does not know,
        /// joint-limit contact).
        #[arg(long)]
        strict: bool,
        /// Time after each move's nominal end before its reach is judged, s.
        #[arg(long, default_value_t = 0.3)]
        settle_s: f64,
        /// How close the tool site must get to each accepted target, mm.
        #[arg(long, default_value_t = 2.0)]
        tolerance_mm: f64,
    },
    /// Render PNG frames of the arm on the desk (offscreen; EGL on Mesa works without a display).
    Render {
        /// Output folder (created if missing); frames are named twin_<pose>.png.
        #[arg(long)]
        out: PathBuf,
        /// Named pose to show (home, reach, high, desk) or `all`; repeat for several.
        #[arg(long = "pose", default_value = "home")]
        poses: Vec<String>,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 480)]
        height: u32,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Effector {
    Normal,
    Laser,
    #[value(name = "3d-print")]
    Printing3d,
    Pen,
}

impl From<Effector> for EndEffector {
    fn from(effector: Effector) -> Self {
        match effector {
            Effector::Normal => EndEffector::Normal,
            Effector::Laser => EndEffector::Laser,
            Effector::Printing3d => EndEffector::Printing3d,
            Effector::Pen => EndEffector::Pen,
        }
    }
}

pub fn run(args: TwinArgs) -> Result<()> {
    let urdf = args.urdf.unwrap_or_else(model::default_urdf_path);
    let effector = EndEffector::from(args.effector);
    match args.command {
        TwinCommand::ExportMjcf { out, scene } => export(&out, scene, &urdf, effector),
        TwinCommand::Replay {
            file,
            json,
            strict,
            settle_s,
            tolerance_mm,
        } => {
            use super::exit::{Classified, Exit};
            // Settings out of range are the input's exit code, as `esfp run --rate 0` is.
            if !(settle_s >= 0.0 && settle_s.is_finite()) {
                return Err(Classified::new(
                    Exit::Input,
                    format!("--settle-s must be a non-negative number of seconds, got {settle_s}"),
                )
                .into());
            }
            if !(tolerance_mm > 0.0 && tolerance_mm.is_finite()) {
                return Err(Classified::new(
                    Exit::Input,
                    format!("--tolerance-mm must be a positive number of mm, got {tolerance_mm}"),
                )
                .into());
            }
            let settings = replay::ReplaySettings {
                settle_s,
                tolerance_mm,
                ..replay::ReplaySettings::default()
            };
            replay_log(&file, &json, strict, &settings, &urdf, effector)
        }
        TwinCommand::Render {
            out,
            poses,
            width,
            height,
        } => render(&out, &poses, (width, height), &urdf, effector),
    }
}

fn export(out: &Path, scene: bool, urdf: &Path, effector: EndEffector) -> Result<()> {
    let text = if scene {
        model::scene_mjcf(&model::default_scene_path(), urdf, effector)?
    } else {
        model::arm_mjcf(urdf, effector)?
    };
    super::exit::write_atomically(out, &text)?;
    println!(
        "wrote {} ({})",
        out.display(),
        if scene {
            "desk scene with the arm"
        } else {
            "arm model"
        }
    );
    Ok(())
}

fn replay_log(
    file: &Path,
    json: &Path,
    strict: bool,
    settings: &replay::ReplaySettings,
    urdf: &Path,
    effector: EndEffector,
) -> Result<()> {
    let lines = replay::read_log(file)?;
    let twin = Twin::arm(urdf, effector)?;
    let report = replay::replay(&lines, twin, settings);
    let text = serde_json::to_string_pretty(&report).context("cannot encode the report")?;
    super::exit::write_atomically(json, &(text + "\n"))?;
    // Refusals other than E22 are rare enough that the line names them only when there are some.
    let mut refused = String::new();
    if report.rejected_e21 > 0 {
        refused += &format!(", {} bad parameters (E21)", report.rejected_e21);
    }
    if report.unknown_commands > 0 {
        refused += &format!(", {} not firmware commands", report.unknown_commands);
    }
    println!(
        "{}: {} commands, {} accepted, {} rejected (E22){refused}, {} of {} checked moves missed their target (worst {:.3} mm), {:.0}x real time",
        file.display(),
        report.commands,
        report.accepted,
        report.rejected_e22,
        report.reach_violations,
        report.reach_checked,
        report.max_reach_error_mm,
        report.sim_realtime_factor
    );
    if report.commands > 0 && report.unknown_commands == report.commands {
        return Err(super::exit::Classified::new(
            super::exit::Exit::Input,
            format!(
                "{}: none of its {} line(s) is a command the firmware knows; is it a G-code log (`esfp run --log`, \
                 `esfp demo`)?",
                file.display(),
                report.commands
            ),
        )
        .into());
    }
    let violations = report.violations();
    if strict && !violations.is_empty() {
        bail!(
            "{} violates the checks: {}",
            file.display(),
            violations.join("; ")
        );
    }
    Ok(())
}

#[cfg(feature = "render")]
fn render(
    out: &Path,
    poses: &[String],
    size: (u32, u32),
    urdf: &Path,
    effector: EndEffector,
) -> Result<()> {
    for path in esfp::twin::render::render_poses(out, poses, size.0, size.1, urdf, effector)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(not(feature = "render"))]
fn render(_: &Path, _: &[String], _: (u32, u32), _: &Path, _: EndEffector) -> Result<()> {
    bail!("this esfp was built without the `render` feature; rebuild with `--features render`")
}
