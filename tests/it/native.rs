//! The native parts that `scripts/setup` installs really work: MuJoCo simulates, ONNX Runtime runs the converted
//! BlazePose landmark model on a real photo, and a missing cache is reported as such.

use std::process::Command;

use mujoco_rs::prelude::*;

/// A 1 kg body on a vertical slide joint with a site on it, falling freely under gravity.
const FALLING_BODY: &str = r#"
<mujoco>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>
  <worldbody>
    <body name="body" pos="0 0 1">
      <joint name="drop" type="slide" axis="0 0 1" damping="0"/>
      <geom type="sphere" size="0.05" mass="1" contype="0" conaffinity="0"/>
      <site name="marker" pos="0 0 0"/>
    </body>
  </worldbody>
</mujoco>
"#;

#[test]
fn mujoco_body_falls_as_gravity_says() {
    let model = MjModel::from_xml_string(FALLING_BODY).expect("model compiles");
    let mut data = model.make_data();
    data.forward();
    let start = data.site_xpos()[0][2];
    let steps = 500;
    for _ in 0..steps {
        data.step();
    }
    let t = steps as f64 * 0.001;
    let fallen = start - data.site_xpos()[0][2];
    let expected = 0.5 * 9.81 * t * t;
    // Semi-implicit Euler overshoots the continuous solution by g·t·dt/2 ≈ 2.5 mm here.
    assert!(
        (fallen - expected).abs() < 0.004,
        "fell {fallen} m in {t} s, physics says {expected} m"
    );
    assert!((data.time() - t).abs() < 1e-9);
}

#[test]
fn landmark_model_finds_the_person_in_a_real_photo() {
    let photo = match esfp::native::cached_file("the test photo", "images/grace_hopper.jpg") {
        Ok(path) => path,
        Err(error) => panic!("{error}"),
    };
    let environment = esfp::native::onnxruntime().expect("ONNX Runtime loads");
    let model =
        esfp::native::model_file("pose_landmark_full.onnx").expect("converted model present");
    let mut session = ort::session::Session::builder(environment)
        .and_then(|mut builder| builder.commit_from_file(&model))
        .expect("landmark model loads");

    // A square region of interest as the detector would place it for a portrait: centred low (the hips are below
    // the frame), 1.5× the photo's long side, edges replicated; sampled into the model's 256×256 RGB input in [0, 1].
    let image = image::open(&photo).expect("photo decodes").to_rgb8();
    let (width, height) = image.dimensions();
    let side = 1.5 * width.max(height) as f32;
    let (centre_x, centre_y) = (0.5 * width as f32, 0.8 * height as f32);
    let to_photo =
        |tensor_coordinate: f32, centre: f32| centre + (tensor_coordinate / 256.0 - 0.5) * side;
    let mut input = ndarray::Array4::<f32>::zeros((1, 256, 256, 3));
    for v in 0..256 {
        for u in 0..256 {
            let x = to_photo(u as f32 + 0.5, centre_x).clamp(0.0, width as f32 - 1.0);
            let y = to_photo(v as f32 + 0.5, centre_y).clamp(0.0, height as f32 - 1.0);
            let pixel = image.get_pixel(x as u32, y as u32);
            for c in 0..3 {
                input[[0, v, u, c]] = pixel[c] as f32 / 255.0;
            }
        }
    }
    let tensor = ort::value::Tensor::from_array(input).expect("input tensor");
    let outputs = session
        .run(ort::inputs!["input_1" => tensor])
        .expect("inference runs");
    let (_, landmarks) = outputs["Identity"]
        .try_extract_tensor::<f32>()
        .expect("landmarks");
    let (_, presence) = outputs["Identity_1"]
        .try_extract_tensor::<f32>()
        .expect("presence flag");
    assert!(
        presence[0] > 0.5,
        "pose presence {} should be above 0.5",
        presence[0]
    );

    // Nose = landmark 0, in pixels of the 256×256 input → back to photo pixels.
    let nose_x = to_photo(landmarks[0], centre_x);
    let nose_y = to_photo(landmarks[1], centre_y);
    // Her face spans about x 160..370, y 130..340 in the photo.
    assert!(
        (160.0..370.0).contains(&nose_x) && (130.0..340.0).contains(&nose_y),
        "nose at ({nose_x}, {nose_y})"
    );
}

#[test]
fn missing_cache_says_to_run_setup() {
    let empty = tempfile::tempdir().expect("temporary folder");
    let output = Command::new(env!("CARGO_BIN_EXE_esfp"))
        .arg("doctor")
        .env("ESFP_CACHE", empty.path())
        .env_remove("ESFP_ORT_DYLIB")
        .output()
        .expect("esfp starts");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("scripts/setup"), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "stderr: {stderr}");
}
