//! `esfp eval` and `esfp dataset export` end to end on small inputs.

use std::path::Path;

const SUBSET: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/mocap/bandai_namco/ds2_normal_subset"
);

use crate::util::esfp;

#[test]
fn eval_writes_the_report_schema_and_ranks_savgol_below_noisy() {
    let clip = Path::new(SUBSET).join("dataset-2_walk_normal_001.bvh");
    if !clip.is_file() {
        crate::util::skip(&format!("{} is missing", clip.display()));
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("eval.json");
    let png = dir.path().join("eval.png");
    let md = dir.path().join("eval.md");
    let status = esfp()
        .args([
            "eval",
            "--profile",
            "complex",
            "--methods",
            "clean,noisy,savgol,kalman",
            "--seed",
            "7",
        ])
        .arg("--clips")
        .arg(&clip)
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&png)
        .arg("--markdown")
        .arg(&md)
        .args(["--max-frames", "100"])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["fps"], 30.0);
    assert_eq!(report["frames"], 100);
    assert_eq!(report["clips"], 1);
    assert_eq!(report["seed"], 7);
    assert_eq!(report["profile"], "complex");
    let methods = report["methods"].as_array().unwrap();
    let get = |name: &str, key: &str| {
        methods.iter().find(|m| m["name"] == name).unwrap()[key]
            .as_f64()
            .unwrap()
    };
    assert_eq!(get("clean", "mpjpe_mm"), 0.0);
    assert!(get("savgol", "mpjpe_mm") < 0.7 * get("noisy", "mpjpe_mm"));
    assert_eq!(
        methods.iter().find(|m| m["name"] == "savgol").unwrap()["lookahead_frames"],
        7
    );
    for key in [
        "pa_mpjpe_mm",
        "rr_mpjpe_mm",
        "mean_accel",
        "mean_jerk",
        "accel_error_mm",
        "bone_mae_mm",
        "bone_std_mm",
        "ms_per_frame",
    ] {
        assert!(get("noisy", key).is_finite(), "{key}");
    }
    assert!(
        methods.iter().find(|m| m["name"] == "kalman").unwrap()["covariance"]["coverage_95"]
            .is_number()
    );
    assert!(image::open(&png).unwrap().width() > 100);
    assert!(
        std::fs::read_to_string(&md)
            .unwrap()
            .contains("| savgol | 7 |")
    );
}

#[test]
fn a_joint_file_too_short_for_the_measures_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("short.json");
    // 0.1 s of the demo at 30 fps: three frames with a person.
    crate::util::demo_joints(&path, 0.1, true);
    let report = dir.path().join("x.json");
    let output = esfp()
        .args(["eval", "--methods", "savgol", "--joints"])
        .arg(&path)
        .arg("--json")
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    // Three frames leave the jerk undefined: a report of NaN would look like a result.
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("too short to evaluate") && stderr.contains("3 frame(s)"),
        "{stderr}"
    );
    assert!(!report.exists());
}

#[test]
fn a_malformed_clip_or_unknown_method_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.bvh");
    std::fs::write(
        &bad,
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Wobble\n}\n",
    )
    .unwrap();
    let output = esfp()
        .arg("eval")
        .arg("--clips")
        .arg(&bad)
        .arg("--json")
        .arg(dir.path().join("x.json"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("bad.bvh:5") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let output = esfp()
        .args(["eval", "--methods", "nonsense", "--clips"])
        .arg(&bad)
        .arg("--json")
        .arg(dir.path().join("x.json"))
        .output()
        .unwrap();
    assert!(!output.status.success());
}

#[test]
fn dataset_export_writes_a_numpy_array_and_its_index() {
    if !Path::new(SUBSET).is_dir() {
        crate::util::skip(&format!("{SUBSET} is missing"));
        return;
    }
    // The export reads (and on first use extracts) the dataset-2 archive; two clips keep it quick after that.
    let dir = tempfile::tempdir().unwrap();
    let output = esfp()
        .args([
            "dataset",
            "export",
            "--split",
            "test",
            "--max-clips",
            "2",
            "--mirror",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        panic!("esfp dataset export failed on data that is present: {stderr}");
    }
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("test.json")).unwrap())
            .unwrap();
    let clips = index["clips"].as_array().unwrap();
    assert_eq!(clips.len(), 4);
    assert_eq!(clips[1]["mirrored"], true);
    assert_eq!(index["joint_names"].as_array().unwrap().len(), 24);
    let total: u64 = clips.iter().map(|c| c["frames"].as_u64().unwrap()).sum();
    let bytes = std::fs::read(dir.path().join("test.npy")).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
    let header_length = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    assert_eq!((10 + header_length) % 64, 0);
    let header = std::str::from_utf8(&bytes[10..10 + header_length]).unwrap();
    assert!(
        header.contains(&format!("'shape': ({total}, 24, 3)")),
        "{header}"
    );
    assert_eq!(
        bytes.len() - 10 - header_length,
        total as usize * 24 * 3 * 4
    );
}

/// The shape `[frames, 24, 3]` an exported `.npy` header states, and the frames the index lists.
fn exported_frames(dir: &Path, name: &str) -> (String, u64) {
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap())
            .unwrap();
    let listed = index["clips"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["frames"].as_u64().unwrap())
        .sum();
    let bytes = std::fs::read(dir.join(format!("{name}.npy"))).unwrap();
    let header_length = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + header_length])
        .unwrap()
        .to_string();
    (header, listed)
}

#[test]
fn dataset_export_writes_given_clips_and_the_demo_in_the_split_format() {
    let dir = tempfile::tempdir().unwrap();
    let output = esfp()
        .args([
            "dataset", "export", "--demo", "--mirror", "--name", "demo", "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let (header, listed) = exported_frames(dir.path(), "demo");
    let demo_frames = esfp::motion::procedural::demo_clip().frames.len() as u64;
    assert_eq!(listed, 2 * demo_frames);
    assert!(
        header.contains(&format!("'shape': ({listed}, 24, 3)")),
        "{header}"
    );

    // A BVH file given by path joins the same export, in the order given.
    let clip = Path::new(SUBSET).join("dataset-2_walk_normal_001.bvh");
    if clip.is_file() {
        let output = esfp()
            .args(["dataset", "export", "--demo", "--clips"])
            .arg(&clip)
            .arg("--out")
            .arg(dir.path())
            .output()
            .unwrap();
        assert!(output.status.success());
        let index: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("clips.json")).unwrap())
                .unwrap();
        let names: Vec<&str> = index["clips"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["name"].as_str().unwrap())
            .collect();
        assert_eq!(names.len(), 2);
        assert!(names[0].contains("walk_normal_001"), "{names:?}");
    } else {
        crate::util::skip(&format!("{} is missing", clip.display()));
    }

    // What a user can get wrong: a path that is not there, a split beside clips, a name that is a path.
    let missing = dir.path().join("no-such.bvh");
    let output = esfp()
        .args(["dataset", "export", "--clips"])
        .arg(&missing)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("no-such.bvh: no such file or folder") && !stderr.contains("panicked"),
        "{stderr}"
    );
    for args in [
        &["--split", "test", "--demo"][..],
        &["--demo", "--name", "../escape"][..],
        &[][..],
    ] {
        let output = esfp()
            .args(["dataset", "export"])
            .args(args)
            .arg("--out")
            .arg(dir.path())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            !output.status.success() && !stderr.contains("panicked"),
            "{args:?}: {stderr}"
        );
    }
    assert!(!dir.path().join("escape.npy").exists());
    assert!(!dir.path().parent().unwrap().join("escape.npy").exists());
}

/// Mean joint distance between two joint files' posed frames, mm.
fn mean_distance_mm(a: &Path, b: &Path) -> f64 {
    let (a, b) = (
        esfp::pipeline::Motion::from_joints_file(a).unwrap(),
        esfp::pipeline::Motion::from_joints_file(b).unwrap(),
    );
    assert_eq!(a.frames.len(), b.frames.len());
    let (mut sum, mut count) = (0.0, 0);
    for (a, b) in a.frames.iter().zip(&b.frames) {
        let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
        for (p, q) in a.joints_in_human.iter().zip(&b.joints_in_human) {
            sum += (p - q).norm();
            count += 1;
        }
    }
    sum / count as f64 * 1e3
}

#[test]
fn eval_outputs_are_the_trajectories_it_measured() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("eval.json");
    let outputs = dir.path().join("trajectories");
    crate::util::succeeds(
        esfp()
            .args(["eval", "--demo", "--profile", "blazepose"])
            .args([
                "--max-frames",
                "120",
                "--methods",
                "noisy,savgol,kalman-rts",
            ])
            .arg("--json")
            .arg(&json)
            .arg("--outputs")
            .arg(&outputs),
    );
    let report = crate::util::read_json(&json);
    let clip = std::fs::read_dir(&outputs)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    assert!(
        clip.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("000_demo"),
        "{}",
        clip.display()
    );
    // The truth read back is the demo clip itself, and each method's file is what its MPJPE was measured on
    // (to the files' 0.01 mm).
    let demo = esfp::motion::procedural::demo_clip();
    let truth = esfp::pipeline::Motion::from_joints_file(&clip.join("truth.json")).unwrap();
    assert_eq!(truth.frames.len(), 120);
    for (read, frame) in truth.frames.iter().zip(&demo.frames) {
        for (p, q) in read.as_ref().unwrap().joints_in_human.iter().zip(frame) {
            assert!((p - q).norm() < 1e-5);
        }
    }
    for method in report["methods"].as_array().unwrap() {
        let name = method["name"].as_str().unwrap();
        let measured =
            mean_distance_mm(&clip.join(format!("{name}.json")), &clip.join("truth.json"));
        let reported = method["mpjpe_mm"].as_f64().unwrap();
        assert!(
            (measured - reported).abs() < 0.02,
            "{name}: {measured} vs {reported}"
        );
    }
    let kalman = esfp::estimate::joints_file::read(clip.join("kalman-rts.json")).unwrap();
    assert!(
        kalman
            .frames
            .iter()
            .all(|f| f.pose.as_ref().unwrap().covariance_in_camera_m2.is_some())
    );

    // A folder that cannot be made is found before anything is evaluated.
    let output = esfp()
        .args(["eval", "--demo", "--methods", "savgol", "--json"])
        .arg(dir.path().join("x.json"))
        .args(["--outputs", "/proc/esfp/trajectories"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(4));
    assert!(!dir.path().join("x.json").exists());
}
