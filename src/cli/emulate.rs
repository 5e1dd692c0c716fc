//! `esfp emulate`: the firmware emulator on a pseudo-terminal, in real time, until interrupted.
//!
//! A serial client (the SDK, `esfp run --real /dev/pts/N`, `picocom`) opens the printed slave path and talks to it
//! as to the arm.

use std::io::Write;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use esfp::arm::emulator::pty::{PtyServer, Traffic};
use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant, Plant};
use esfp::arm::kinematics::EndEffector;
use esfp::twin::{Twin, model};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlantKind {
    /// Joints follow the setpoint (instantly, or with --lag-s).
    Ideal,
    /// The MuJoCo twin (servo actuators on the simulated arm), from --urdf.
    Twin,
}

#[derive(Debug, Args)]
pub struct EmulateArgs {
    /// What the emulated firmware drives.
    #[arg(long, value_enum, default_value_t = PlantKind::Ideal)]
    plant: PlantKind,
    /// First-order time constant of the ideal plant, s (0: it follows instantly).
    #[arg(long, default_value_t = 0.0)]
    lag_s: f64,
    /// URDF of the twin plant (default: the shipped assets/uarm_swift_pro.urdf).
    #[arg(long)]
    urdf: Option<std::path::PathBuf>,
    /// Print every line received and sent on stderr.
    #[arg(long)]
    verbose: bool,
}

fn make_plant(args: &EmulateArgs) -> Result<Box<dyn Plant>> {
    match args.plant {
        PlantKind::Ideal => {
            if !(args.lag_s.is_finite() && args.lag_s >= 0.0) {
                anyhow::bail!(
                    "--lag-s must be a non-negative number of seconds, got {}",
                    args.lag_s
                );
            }
            let mut plant = IdealPlant::at_home();
            plant.time_constant_s = args.lag_s;
            Ok(Box::new(plant))
        }
        PlantKind::Twin => {
            let urdf = args.urdf.clone().unwrap_or_else(model::default_urdf_path);
            let twin = Twin::arm(&urdf, EndEffector::Normal)
                .with_context(|| format!("cannot build the twin from {}", urdf.display()))?;
            Ok(Box::new(twin))
        }
    }
}

pub fn run(args: EmulateArgs) -> Result<()> {
    let plant = make_plant(&args)?;
    let interrupted = esfp::interrupt::flag()?;
    let mut server = PtyServer::open(Emulator::new(plant, EmulatorConfig::default()))?;
    println!("pty: {}", server.slave_path());
    std::io::stdout().flush().ok();
    let verbose = args.verbose;
    server.serve(interrupted, &mut |traffic| match traffic {
        Traffic::Received(line) if verbose => eprintln!("> {line}"),
        Traffic::Sent(line) if verbose => eprintln!("< {line}"),
        _ => {}
    })?;
    let emulator = server.emulator();
    let counters = emulator.counters();
    eprintln!(
        "esfp emulate: interrupted after {:.1} s: {} lines, {} accepted ({} moves), {} E21, {} E22, {} E26, {} lost, {} unknown",
        emulator.time_s(),
        counters.lines,
        counters.accepted,
        counters.accepted_moves,
        counters.rejected_e21,
        counters.rejected_e22,
        counters.rejected_e26,
        counters.lost_lines,
        counters.unknown
    );
    Ok(())
}
