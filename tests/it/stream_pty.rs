//! The serial path end to end without hardware: the firmware emulator sits on the master side of a
//! pseudo-terminal (in a thread, on the wall clock, like `esfp emulate`), the pipeline drives the slave side with
//! the serial driver. The emulator on the far side must get the same lines and move the same way as the
//! in-process twin does for the same motion; pulling the "cable" (closing the master) mid-run must end the run
//! with a clear message and a stop attempt, no panic.

use std::io::{Read, Write};
use std::sync::atomic::AtomicBool;
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::link::{EmulatorSink, LineDevice, RecorderSink, SerialSink, Sink};
use esfp::arm::session::{Clock, EndReason, Session, SessionConfig};
use esfp::pipeline::{HumanFrame, Motion, RunConfig, RunOutcome, run_motion};
use esfp::skeleton::{JOINT_COUNT, joint};
use nalgebra::Vector3;
use serialport::{SerialPort, TTYPort};

fn emulator() -> Emulator<IdealPlant> {
    Emulator::new(IdealPlant::at_home(), EmulatorConfig::default())
}

/// A forward-reaching right arm sweeping up and down and sideways: mostly reachable targets.
fn sweep(seconds: f64) -> Motion {
    let fps = 30.0;
    let frames = (0..(seconds * fps) as usize)
        .map(|i| {
            let t = i as f64 / fps;
            let phase = 2.0 * std::f64::consts::PI * 0.5 * t;
            let shoulder = Vector3::new(0.0, -0.2, 1.4);
            let elbow = shoulder + Vector3::new(0.25, -0.05, -0.05);
            let wrist = elbow + Vector3::new(0.2, 0.1 * phase.sin(), 0.15 * phase.cos());
            let mut pose = [Vector3::zeros(); JOINT_COUNT];
            pose[joint::RIGHT_SHOULDER] = shoulder;
            pose[joint::RIGHT_ELBOW] = elbow;
            pose[joint::RIGHT_WRIST] = wrist;
            pose[joint::RIGHT_HAND] = wrist + Vector3::new(0.07, 0.0, 0.0);
            Some(HumanFrame {
                joints_in_human: pose,
                covariance_in_human_m2: None,
            })
        })
        .collect();
    Motion { fps, frames }
}

/// What the far side saw: every line with its arrival time, and the tool over time (both since the far side
/// started).
struct FarSide {
    lines: Vec<(f64, String)>,
    tool: Vec<(f64, [f64; 3])>,
}

/// Serves the emulator on the master side until `stop` says so, or (when `hang_up_after` is given) closes the
/// master after that many received lines, like a pulled cable.
fn serve(mut master: TTYPort, stop: mpsc::Receiver<()>, hang_up_after: Option<usize>) -> FarSide {
    master.set_timeout(Duration::from_millis(1)).unwrap();
    let mut device = emulator();
    let started = Instant::now();
    let mut simulated_s = 0.0;
    let mut partial = Vec::new();
    let mut far = FarSide {
        lines: Vec::new(),
        tool: Vec::new(),
    };
    let mut buffer = [0_u8; 256];
    loop {
        if stop.try_recv().is_ok() {
            return far;
        }
        let now = started.elapsed().as_secs_f64();
        let mut out = device.advance(now - simulated_s);
        simulated_s = now;
        if let Some(tool) = LineDevice::tool_in_robot_mm(&device) {
            far.tool.push((now, tool));
        }
        if let Ok(count) = master.read(&mut buffer) {
            partial.extend_from_slice(&buffer[..count]);
        }
        while let Some(end) = partial.iter().position(|b| *b == b'\n') {
            let raw: Vec<u8> = partial.drain(..=end).collect();
            let line = String::from_utf8_lossy(&raw).trim().to_string();
            far.lines.push((now, line.clone()));
            out.extend(device.receive_line(&line));
            if hang_up_after.is_some_and(|n| far.lines.len() >= n) {
                drop(master);
                return far;
            }
        }
        for reply in out {
            master.write_all(format!("{reply}\n").as_bytes()).unwrap();
        }
    }
}

fn log_gcode(path: &std::path::Path) -> Vec<(f64, String)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|line| {
            let content = line.split(';').next().unwrap().trim();
            let rest = content.strip_prefix("t=").unwrap();
            let (time, gcode) = rest.split_once(' ').unwrap();
            (time.parse().unwrap(), gcode.to_string())
        })
        .collect()
}

/// Index of the first streamed move: the first G0 after the start-up's position query.
fn first_streamed_move(lines: &[String]) -> usize {
    let query = lines.iter().position(|l| l.ends_with("P2220")).unwrap();
    query
        + lines[query..]
            .iter()
            .position(|l| l.contains(" G0 "))
            .unwrap()
}

/// The equivalence runs stream at 30 Hz: there every move of the sweep is answered within its tick, so the
/// emulator behind the port (in wall time) and the in-process one (in simulated time) see the same lines. At the
/// default 40 Hz the arm is at times a tick behind, and which target a late answer lets through (the others are
/// superseded) then depends on how wall time falls between the pipeline's ticks.
fn equivalence_config() -> RunConfig {
    let mut config = crate::util::arm_only_run_config();
    config.retarget.command_rate_hz = 30.0;
    config
}

fn run_in_process(motion: &Motion, log: &std::path::Path) -> (RunOutcome, Vec<(f64, [f64; 3])>) {
    let mut session = Session::new(
        quick_return(),
        Box::new(EmulatorSink::new(emulator())),
        vec![Box::new(RecorderSink::create(log).unwrap()) as Box<dyn Sink>],
        Clock::simulated(),
    );
    let outcome = run_motion(
        motion,
        &equivalence_config(),
        &mut session,
        &AtomicBool::new(false),
    );
    let trajectory = session
        .twin_trajectory()
        .iter()
        .map(|s| (s.t_s, s.tool_in_robot_mm))
        .collect();
    (outcome, trajectory)
}

/// The default return home after the stop is slow; on the wall clock that would only make the test long.
/// The fastest return home the safety gate passes as a long move (`slow_feed_mm_min`).
fn quick_return() -> SessionConfig {
    SessionConfig {
        return_feed_mm_min: 2_000.0,
        ..SessionConfig::default()
    }
}

fn serial_session(slave: TTYPort, log: &std::path::Path) -> Session {
    let name = slave.name().unwrap_or_else(|| "pty".to_string());
    Session::new(
        quick_return(),
        Box::new(SerialSink::from_port(&name, Box::new(slave))),
        vec![
            Box::new(EmulatorSink::new(emulator())) as Box<dyn Sink>,
            Box::new(RecorderSink::create(log).unwrap()),
        ],
        Clock::wall(),
    )
}

#[test]
fn the_same_motion_gives_the_same_twin_trajectory_in_process_and_through_a_pseudo_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let motion = sweep(3.0);

    let local_log = dir.path().join("local.gcode");
    let (local, local_trajectory) = run_in_process(&motion, &local_log);
    assert_eq!(
        local.summary.end,
        EndReason::Finished,
        "{:?}",
        local.summary
    );

    // The serial driver on the slave side, the emulator on the master side in its own thread and in wall time,
    // the twin mirroring every line. The pipeline's clock is simulated and it waits for each answer from the
    // port, so load on the machine cannot change what is sent.
    let (master, slave) = TTYPort::pair().unwrap();
    let (stop_far, stop) = mpsc::channel();
    let far_thread = thread::spawn(move || serve(master, stop, None));
    let pty_log = dir.path().join("pty.gcode");
    let name = slave.name().unwrap_or_else(|| "pty".to_string());
    let mut session = Session::new(
        quick_return(),
        Box::new(SerialSink::from_port(&name, Box::new(slave))),
        vec![
            Box::new(EmulatorSink::new(emulator())) as Box<dyn Sink>,
            Box::new(RecorderSink::create(&pty_log).unwrap()),
        ],
        Clock::simulated(),
    );
    let remote = run_motion(
        &motion,
        &equivalence_config(),
        &mut session,
        &AtomicBool::new(false),
    );
    let remote_trajectory: Vec<(f64, [f64; 3])> = session
        .twin_trajectory()
        .iter()
        .map(|s| (s.t_s, s.tool_in_robot_mm))
        .collect();
    drop(session);
    stop_far.send(()).unwrap();
    let far = far_thread.join().unwrap();
    assert_eq!(
        remote.summary.end,
        EndReason::Finished,
        "{:?}",
        remote.summary
    );
    assert_eq!(remote.summary.twin_rejected_e22, Some(0));

    // The emulator behind the pty got exactly the lines the in-process twin got: same order, same ids, start-up
    // and stop included; and both runs logged the same lines at the same times.
    let local_entries = log_gcode(&local_log);
    let local_lines: Vec<String> = local_entries.iter().map(|(_, l)| l.clone()).collect();
    let far_lines: Vec<String> = far.lines.iter().map(|(_, l)| l.clone()).collect();
    assert_eq!(far_lines, local_lines);
    // Both logs have the same times from the first streamed move on (the start-up's waits may differ: the port
    // answers in its own time while the pipeline's clock stands still); allow for a constant shift anyway.
    let stop_index = local_lines
        .iter()
        .position(|l| l.ends_with("M2000"))
        .unwrap();
    let start_index = first_streamed_move(&local_lines);
    let pty_entries = log_gcode(&pty_log);
    let shift = local_entries[start_index].0 - pty_entries[start_index].0;
    // The quick stop goes out once a slot is free, that is when the device has answered the lines ahead of it,
    // which the far side does in its own wall time: its time is not compared, only that it comes in order.
    let last_move = stop_index - 1;
    assert!(pty_entries[stop_index].1.ends_with("M2000"));
    for (local_entry, pty_entry) in local_entries[start_index..=last_move]
        .iter()
        .zip(&pty_entries[start_index..=last_move])
    {
        assert_eq!(local_entry.1, pty_entry.1);
        assert!(
            (local_entry.0 - pty_entry.0 - shift).abs() < 2e-4,
            "{local_entry:?} {pty_entry:?}"
        );
    }
    assert_eq!(remote.summary.commands, local.summary.commands);
    assert_eq!(remote.summary.rejected_e22, 0);
    assert_eq!(remote.summary.timed_out, 0);

    // The same twin trajectory from the first streamed move to the last (afterwards the waits for the quick stop
    // and the way home run in the far side's wall time), with the same shift.
    let (start_s, stop_s) = (local_entries[start_index].0, local_entries[last_move].0);
    let window = |trajectory: &[(f64, [f64; 3])], shift: f64| -> Vec<(f64, [f64; 3])> {
        trajectory
            .iter()
            .map(|(t, p)| (t + shift, *p))
            .filter(|(t, _)| *t >= start_s - 1e-6 && *t <= stop_s + 1e-6)
            .collect()
    };
    let (a, b) = (
        window(&local_trajectory, 0.0),
        window(&remote_trajectory, shift),
    );
    assert!(a.len() > 60, "{}", a.len());
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|((ta, pa), (tb, pb))| {
            assert!((ta - tb).abs() < 1e-6, "{ta} {tb}");
            (Vector3::from(*pa) - Vector3::from(*pb)).norm()
        })
        .fold(0.0, f64::max);
    eprintln!(
        "pty vs in-process: {} twin samples, worst difference {worst:e} mm",
        a.len()
    );
    assert!(worst < 1e-6, "worst difference {worst} mm");
}

#[test]
fn closing_the_pseudo_terminal_mid_run_ends_cleanly_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let motion = sweep(3.0);
    let (master, slave) = TTYPort::pair().unwrap();
    let (_keep, stop) = mpsc::channel();
    // Start-up takes about a dozen lines; hang up once streaming is under way.
    let far_thread = thread::spawn(move || serve(master, stop, Some(40)));
    let mut session = serial_session(slave, &dir.path().join("cut.gcode"));
    let started = Instant::now();
    let outcome = run_motion(
        &motion,
        &crate::util::arm_only_run_config(),
        &mut session,
        &AtomicBool::new(false),
    );
    let far = far_thread.join().unwrap();
    assert_eq!(far.lines.len(), 40);
    let summary = &outcome.summary;
    let EndReason::Error(message) = &summary.end else {
        panic!("the run should end with an error, got {:?}", summary.end);
    };
    assert!(message.contains("disconnected"), "{message}");
    assert!(message.contains("cable"), "{message}");
    assert!(outcome.error.is_some());
    // The stop was attempted and failed on the dead port, without a burst of queued moves afterwards.
    assert!(!summary.stop.quick_stop_sent);
    assert!(!summary.stop.problems.is_empty());
    assert!(started.elapsed() < Duration::from_secs(10));
    eprintln!("message: {message}; stop: {:?}", summary.stop);
}

#[test]
fn a_device_that_is_not_a_uarm_is_named_and_refused() {
    let (mut master, slave) = TTYPort::pair().unwrap();
    // The far side prints something that is not the firmware's answer, and never a `$n` reply.
    let far_thread = thread::spawn(move || {
        master.set_timeout(Duration::from_millis(5)).unwrap();
        let mut buffer = [0_u8; 256];
        let started = Instant::now();
        while started.elapsed() < Duration::from_millis(1500) {
            let got_bytes = master.read(&mut buffer).is_ok_and(|count| count > 0);
            if got_bytes && master.write_all(b"READY> hello from a modem\n").is_err() {
                return;
            }
        }
    });
    let dir = tempfile::tempdir().unwrap();
    let name = slave.name().unwrap_or_else(|| "pty".to_string());
    let mut session = Session::new(
        SessionConfig {
            hello_timeout_s: 0.5,
            ..SessionConfig::default()
        },
        Box::new(SerialSink::from_port(&name, Box::new(slave))),
        vec![Box::new(RecorderSink::create(&dir.path().join("x.gcode")).unwrap()) as Box<dyn Sink>],
        Clock::wall(),
    );
    let outcome = run_motion(
        &sweep(1.0),
        &crate::util::arm_only_run_config(),
        &mut session,
        &AtomicBool::new(false),
    );
    far_thread.join().unwrap();
    let EndReason::Error(message) = &outcome.summary.end else {
        panic!("expected an error, got {:?}", outcome.summary.end);
    };
    assert!(message.contains("does not answer like a uArm"), "{message}");
    assert!(message.contains("P2203"), "{message}");
    assert_eq!(
        outcome.summary.commands, 0,
        "nothing is streamed to an unknown device"
    );
}
