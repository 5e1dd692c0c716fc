//! Random bytes and random G-code-like lines never panic the emulator or the reply parser, and every reply the
//! emulator prints is one the parser understands.
use esfp::arm::emulator::{Emulator, EmulatorConfig, IdealPlant};
use esfp::arm::{Kinematics, Reply};
use proptest::prelude::*;

/// Lines that look like G-code: a known or random command word, then letters with odd numbers.
fn gcode_like() -> impl Strategy<Value = String> {
    let word = prop_oneof![
        prop::sample::select(vec![
            "G0", "G1", "G2201", "G2202", "G2203", "G2204", "G2205", "G2004", "M17", "M2019",
            "M2000", "M2120", "M2122", "M2200", "M2220", "M2221", "M2222", "M2231", "M2232",
            "M2400", "P2200", "P2201", "P2205", "P2220", "P2221", "P2400", "G9", "M", "X"
        ])
        .prop_map(str::to_owned),
        "[A-Za-z#$@]{0,2}[0-9]{0,5}",
    ];
    let value = prop_oneof![
        (-1000.0..1000.0f64).prop_map(|v| format!("{v:.3}")),
        Just("nan".to_owned()),
        Just("1e400".to_owned()),
        Just("-".to_owned()),
        Just(String::new()),
        "[0-9.+-]{1,8}",
    ];
    let param = (
        prop::sample::select(vec![
            'X', 'Y', 'Z', 'F', 'S', 'R', 'H', 'N', 'V', 'P', 'B', 'L', 'q',
        ]),
        value,
    )
        .prop_map(|(l, v)| format!("{l}{v}"));
    (
        prop::option::of(0u64..20_000),
        word,
        prop::collection::vec(param, 0..5),
    )
        .prop_map(|(id, word, params)| {
            let id = id.map(|n| format!("#{n} ")).unwrap_or_default();
            format!("{id}{word} {}", params.join(" "))
        })
}

fn check_replies(replies: &[String]) -> Result<(), TestCaseError> {
    for reply in replies {
        prop_assert!(
            !matches!(Reply::parse(reply), Reply::Other(_)),
            "the emulator printed {reply:?}, which the parser does not recognise"
        );
    }
    Ok(())
}

proptest! {
    #[test]
    fn random_bytes_never_panic(lines in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..80), 1..20),
                                steps in prop::collection::vec(0.0..0.5f64, 1..20)) {
        let mut emulator = Emulator::new(IdealPlant::at_home(), EmulatorConfig::default());
        for (bytes, dt) in lines.iter().zip(steps.iter().cycle()) {
            let line = String::from_utf8_lossy(bytes);
            let _ = Reply::parse(&line);
            check_replies(&emulator.receive_line(&line))?;
            check_replies(&emulator.advance(*dt))?;
        }
    }

    #[test]
    fn random_gcode_never_panics_and_the_arm_stays_in_limits(
        lines in prop::collection::vec(gcode_like(), 1..30),
        steps in prop::collection::vec(prop_oneof![0.0..0.2f64, Just(f64::NAN), Just(-1.0)], 1..10),
    ) {
        let mut emulator = Emulator::new(IdealPlant::at_home(), EmulatorConfig::default());
        for (line, dt) in lines.iter().zip(steps.iter().cycle()) {
            check_replies(&emulator.receive_line(line))?;
            check_replies(&emulator.advance(*dt))?;
            let joints = emulator.commanded_joints();
            prop_assert!(joints.is_finite());
            prop_assert!(Kinematics::default().check_limits(&joints).is_ok(), "{joints:?} after {line:?}");
            prop_assert!(emulator.queue_len() <= 4);
            prop_assert!(emulator.planner_len() <= 12);
        }
    }
}
