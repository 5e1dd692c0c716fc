//! `esfp emulate`: the firmware emulator on a pseudo-terminal, in real time, until interrupted.
//!
//! A serial client (the SDK, `esfp run --real /dev/pts/N`, `picocom`) opens the printed slave path and talks to it
//! as to the arm.

use std::io::{ErrorKind, Read, Write};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant, Plant};
use esfp::arm::kinematics::EndEffector;
use esfp::twin::{Twin, model};
use serialport::{SerialPort, TTYPort};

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
    let mut emulator = Emulator::new(plant, EmulatorConfig::default());
    let interrupted = esfp::interrupt::flag()?;
    // The slave end stays open here too, so that a client closing it does not end the emulator (reads on the
    // master would fail with EIO while no slave is open).
    let (mut master, slave) = TTYPort::pair().context("cannot create a pseudo-terminal")?;
    let slave_path = slave
        .name()
        .context("the pseudo-terminal has no slave path")?;
    master
        .set_timeout(Duration::from_millis(2))
        .context("cannot set the pseudo-terminal's read timeout")?;
    println!("pty: {slave_path}");
    std::io::stdout().flush().ok();
    // A board that just reset greets whoever opens the port.
    for line in Emulator::<Box<dyn Plant>>::boot_lines() {
        master
            .write_all(format!("{line}\n").as_bytes())
            .with_context(|| format!("writing to {slave_path}"))?;
    }

    let mut pending = Vec::<u8>::new();
    let mut buffer = [0u8; 1024];
    let mut last = Instant::now();
    while !interrupted.load(Ordering::SeqCst) {
        let mut output = Vec::new();
        match master.read(&mut buffer) {
            Ok(count) => pending.extend_from_slice(&buffer[..count]),
            Err(error)
                if matches!(
                    error.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) => {}
            Err(error) => return Err(error).context(format!("reading from {slave_path}")),
        }
        while let Some(end) = pending.iter().position(|&b| b == b'\n' || b == b'\r') {
            let line: Vec<u8> = pending.drain(..=end).collect();
            let text = String::from_utf8_lossy(&line);
            let text = text.trim_end_matches(['\n', '\r']);
            if text.is_empty() {
                continue;
            }
            if args.verbose {
                eprintln!("> {text}");
            }
            output.extend(emulator.receive_line(text));
        }
        // A line without an end that keeps growing is noise; the firmware's buffer is far smaller.
        if pending.len() > 4096 {
            pending.clear();
        }
        let now = Instant::now();
        output.extend(emulator.advance(now.duration_since(last).as_secs_f64()));
        last = now;
        for line in output {
            if args.verbose {
                eprintln!("< {line}");
            }
            master
                .write_all(format!("{line}\n").as_bytes())
                .with_context(|| format!("writing to {slave_path}"))?;
        }
    }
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
    drop(slave);
    Ok(())
}
