//! Builds the twin's MuJoCo model from `assets/uarm_swift_pro.urdf` at run time.
//!
//! urdf-rs reads and validates the URDF (every joint the twin needs, with the right type, axis and parents, and a
//! geometry that agrees with [`Kinematics`]); MuJoCo's own URDF importer turns it into an [`MjSpec`]; this module
//! then adds what a URDF cannot say: position actuators on the four driven joints, the fixed-tendon equalities
//! that close the rear parallelogram, stiff solver settings on the level-keeping mimic, a tool site where the
//! firmware puts the tool point, sensors, a `home` keyframe and Menagerie-style default classes.
//! `scenes/desk.xml` includes the result under the name [`ARM_MJCF_NAME`].

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_auxiliary::MjVfs;
use mujoco_rs::wrappers::mj_editing::{MjSpec, MjtLimited, PositionConfig};

use super::TwinError;
use super::joints::{self, DrivenJoints, UrdfJoints};
use crate::arm::kinematics::{EndEffector, Kinematics};

/// The file name the scene includes and `esfp twin export-mjcf` suggests.
pub const ARM_MJCF_NAME: &str = "uarm_swift_pro.xml";
/// Default class of every element the twin adds (Menagerie names the root class after the robot).
pub const ROOT_CLASS: &str = "uarm_swift_pro";
/// The site at the tool point, on the flange at the end effector's offsets.
pub const TOOL_SITE: &str = "tool";
/// Body the tool site rides on: the flange the parallelogram keeps level.
pub const FLANGE_BODY: &str = "wrist";
/// The base's body, whose frame is the robot frame the tool point is given in.
pub const BASE_BODY: &str = "base_link";
/// The keyframe with the arm at the firmware's home position, servos holding there.
pub const HOME_KEY: &str = "home";
/// Sensor reporting the tool point in the base frame, metres.
pub const TOOL_SENSOR: &str = "tool_pos";

/// Physics step. The loop equalities use a 4 ms time constant, which MuJoCo accepts down to 2 steps.
pub const TIMESTEP_S: f64 = 0.002;

/// Stiff enough that the parallelogram holds to ~1e-4 rad under the arm's own weight (see PLATFORM.md).
const LOOP_SOLREF: [f64; 2] = [0.004, 1.0];
const LOOP_SOLIMP: [f64; 5] = [0.99, 0.999, 0.001, 0.5, 2.0];

/// A stepper (or the wrist servo) seen as a stiff position servo. Steppers do not sag: the gain keeps the gravity
/// droop of the tool point under 0.2 mm; the armature stands in for the geared rotor inertia, which dominates
/// the light links and sets the servo's bandwidth (√(kp/armature) ≈ 220 rad/s, critically damped).
struct Servo {
    joint: &'static str,
    kp_nm_per_rad: f64,
    armature_kg_m2: f64,
    force_limit_nm: f64,
}

const SERVOS: [Servo; 4] = [
    Servo {
        joint: joints::BASE_YAW,
        kp_nm_per_rad: 100.0,
        armature_kg_m2: 0.002,
        force_limit_nm: 6.0,
    },
    Servo {
        joint: joints::SHOULDER,
        kp_nm_per_rad: 100.0,
        armature_kg_m2: 0.002,
        force_limit_nm: 6.0,
    },
    Servo {
        joint: joints::CRANK,
        kp_nm_per_rad: 100.0,
        armature_kg_m2: 0.002,
        force_limit_nm: 6.0,
    },
    Servo {
        joint: joints::WRIST_YAW,
        kp_nm_per_rad: 5.0,
        armature_kg_m2: 1e-4,
        force_limit_nm: 1.0,
    },
];

/// Friction in the passive pins; small, but it keeps the linkage from ringing.
const PASSIVE_DAMPING_NMS_PER_RAD: f64 = 0.001;

/// Fixed tendons `Σ coef·q` that the linkage holds at zero: `(tendon name, [(joint, coef)])`.
const LOOP_TENDONS: [(&str, [(&str, f64); 3]); 2] = [
    // The upper arm's absolute pitch equals the crank's: elbow = crank − shoulder.
    (
        "upper_arm_parallelogram",
        [
            (joints::ELBOW, 1.0),
            (joints::SHOULDER, 1.0),
            (joints::CRANK, -1.0),
        ],
    ),
    // The rear rod stays parallel to the lower arm: rear_rod = shoulder − crank.
    (
        "rear_rod_parallelogram",
        [
            (joints::REAR_ROD, 1.0),
            (joints::SHOULDER, -1.0),
            (joints::CRANK, 1.0),
        ],
    ),
];

/// What the URDF must contain: `(joint, parent link, child link, axis)`.
const EXPECTED_JOINTS: [(&str, &str, &str, [f64; 3]); 7] = [
    (joints::BASE_YAW, "base_link", "turntable", [0.0, 0.0, 1.0]),
    (joints::SHOULDER, "turntable", "lower_arm", [0.0, 1.0, 0.0]),
    (joints::CRANK, "turntable", "crank", [0.0, 1.0, 0.0]),
    (joints::ELBOW, "lower_arm", "upper_arm", [0.0, 1.0, 0.0]),
    (joints::REAR_ROD, "crank", "rear_rod", [0.0, 1.0, 0.0]),
    (
        joints::WRIST_PITCH,
        "upper_arm",
        FLANGE_BODY,
        [0.0, 1.0, 0.0],
    ),
    (
        joints::WRIST_YAW,
        FLANGE_BODY,
        "end_effector",
        [0.0, 0.0, 1.0],
    ),
];

/// How closely the URDF's lengths must match the firmware's, metres.
const GEOMETRY_TOLERANCE_M: f64 = 1e-6;

/// The URDF that ships with the crate.
pub fn default_urdf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/uarm_swift_pro.urdf")
}

/// The desk scene that ships with the crate.
pub fn default_scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/desk.xml")
}

/// Reads the URDF with urdf-rs and checks that it describes the arm the twin expects.
pub fn read_urdf(path: &Path) -> Result<urdf_rs::Robot, TwinError> {
    let text = std::fs::read_to_string(path).map_err(|source| TwinError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf(&text, path)
}

/// Parses URDF text and checks it like [`read_urdf`]; `path` only names the source in errors.
pub fn parse_urdf(text: &str, path: &Path) -> Result<urdf_rs::Robot, TwinError> {
    let robot = urdf_rs::read_from_string(text).map_err(|error| TwinError::Urdf {
        path: path.to_path_buf(),
        message: error.to_string(),
    })?;
    validate(&robot, path)?;
    Ok(robot)
}

fn validate(robot: &urdf_rs::Robot, path: &Path) -> Result<(), TwinError> {
    let find = |name: &str| robot.joints.iter().find(|joint| joint.name == name);
    for (name, parent, child, axis) in EXPECTED_JOINTS {
        let joint = find(name).ok_or_else(|| TwinError::MissingJoint {
            path: path.to_path_buf(),
            joint: name.to_string(),
        })?;
        if joint.joint_type != urdf_rs::JointType::Revolute {
            return Err(TwinError::BadJoint {
                path: path.to_path_buf(),
                joint: name.to_string(),
                problem: format!("is {:?}, the twin needs a revolute joint", joint.joint_type),
            });
        }
        if joint.parent.link != parent || joint.child.link != child {
            return Err(TwinError::BadJoint {
                path: path.to_path_buf(),
                joint: name.to_string(),
                problem: format!(
                    "connects {} -> {}, the twin needs {parent} -> {child}",
                    joint.parent.link, joint.child.link
                ),
            });
        }
        let found = joint.axis.xyz.0;
        if found
            .iter()
            .zip(axis)
            .any(|(found, wanted)| (found - wanted).abs() > 1e-9)
        {
            return Err(TwinError::BadJoint {
                path: path.to_path_buf(),
                joint: name.to_string(),
                problem: format!("has axis {found:?}, the twin needs {axis:?}"),
            });
        }
        if joint.origin.rpy.0.iter().any(|angle| angle.abs() > 1e-12) {
            return Err(TwinError::BadJoint {
                path: path.to_path_buf(),
                joint: name.to_string(),
                problem: "has a non-zero rpy; the joint mapping in src/twin/joints.rs assumes aligned frames"
                    .to_string(),
            });
        }
        let (lower, upper) = (joint.limit.lower, joint.limit.upper);
        if lower.is_nan() || upper.is_nan() || lower >= upper {
            return Err(TwinError::BadJoint {
                path: path.to_path_buf(),
                joint: name.to_string(),
                problem: format!(
                    "has limits [{}, {}]; the lower must be below the upper",
                    joint.limit.lower, joint.limit.upper
                ),
            });
        }
    }
    let mimic_ok = find(joints::WRIST_PITCH)
        .and_then(|joint| joint.mimic.as_ref())
        .is_some_and(|mimic| {
            mimic.joint == joints::CRANK
                && mimic.multiplier.unwrap_or(1.0) == -1.0
                && mimic.offset.unwrap_or(0.0) == 0.0
        });
    if !mimic_ok {
        return Err(TwinError::BadJoint {
            path: path.to_path_buf(),
            joint: joints::WRIST_PITCH.to_string(),
            problem:
                "must mimic crank with multiplier -1 and offset 0 (that keeps the flange level)"
                    .to_string(),
        });
    }

    // The twin's lengths come from the URDF, the firmware's from `Kinematics`; they must be the same arm.
    let origin = |name: &str| {
        find(name)
            .map(|joint| joint.origin.xyz.0)
            .unwrap_or_default()
    };
    let metres = |mm: f64| mm / 1000.0;
    let checks = [
        (
            "shoulder height (base_yaw z + shoulder z)",
            origin(joints::BASE_YAW)[2] + origin(joints::SHOULDER)[2],
            metres(Kinematics::SHOULDER_HEIGHT_MM),
        ),
        (
            "shoulder forward offset (shoulder x)",
            origin(joints::SHOULDER)[0],
            metres(Kinematics::SHOULDER_FORWARD_MM),
        ),
        (
            "lower arm (elbow z)",
            origin(joints::ELBOW)[2],
            metres(Kinematics::LOWER_ARM_MM),
        ),
        (
            "upper arm (wrist_pitch x)",
            origin(joints::WRIST_PITCH)[0],
            metres(Kinematics::UPPER_ARM_MM),
        ),
        (
            "crank on the shoulder axis (crank x)",
            origin(joints::CRANK)[0],
            origin(joints::SHOULDER)[0],
        ),
        (
            "crank on the shoulder axis (crank z)",
            origin(joints::CRANK)[2],
            origin(joints::SHOULDER)[2],
        ),
    ];
    for (what, urdf_m, firmware_m) in checks {
        if (urdf_m - firmware_m).abs() > GEOMETRY_TOLERANCE_M {
            return Err(TwinError::GeometryMismatch {
                path: path.to_path_buf(),
                what,
                urdf_mm: urdf_m * 1000.0,
                firmware_mm: firmware_m * 1000.0,
            });
        }
    }
    Ok(())
}

/// The arm alone as an [`MjSpec`], ready to compile, with the tool site placed for `effector`.
pub fn arm_spec(urdf: &Path, effector: EndEffector) -> Result<MjSpec, TwinError> {
    let robot = read_urdf(urdf)?;
    let mujoco_error = |error: MjEditError| TwinError::Mujoco {
        path: urdf.to_path_buf(),
        message: error.to_string(),
    };
    let mut spec = MjSpec::from_xml(urdf).map_err(mujoco_error)?;
    spec.set_modelname(&robot.name);

    let option = spec.option_mut();
    option.timestep = TIMESTEP_S;
    option.integrator = MjtIntegrator::mjINT_IMPLICITFAST as i32;

    add_default_classes(&mut spec);
    configure_joints(&mut spec, urdf)?;
    classify_geoms(&mut spec);
    add_loop_constraints(&mut spec, urdf)?;
    add_actuators(&mut spec, &robot, urdf)?;
    add_tool_site(&mut spec, effector, urdf)?;
    add_sensors(&mut spec);
    add_home_keyframe(&mut spec, effector)?;
    Ok(spec)
}

fn add_default_classes(spec: &mut MjSpec) {
    let root = spec.add_default(ROOT_CLASS, None);
    *root.joint_mut().damping_mut() = [0.0; 3];
    let driven = spec.add_default("driven", Some(ROOT_CLASS));
    driven.joint_mut().set_armature(SERVOS[0].armature_kg_m2);
    let passive = spec.add_default("passive", Some(ROOT_CLASS));
    let mut damping = [0.0; 3];
    damping[0] = PASSIVE_DAMPING_NMS_PER_RAD;
    *passive.joint_mut().damping_mut() = damping;
    let visual = spec.add_default("visual", Some(ROOT_CLASS));
    let geom = visual.geom_mut();
    geom.set_contype(0);
    geom.set_conaffinity(0);
    geom.set_group(2);
    geom.set_density(0.0);
    let collision = spec.add_default("collision", Some(ROOT_CLASS));
    collision.geom_mut().set_group(3);
}

fn configure_joints(spec: &mut MjSpec, urdf: &Path) -> Result<(), TwinError> {
    for name in joints::ALL {
        let joint = spec
            .joint_mut(name)
            .ok_or_else(|| TwinError::MissingJoint {
                path: urdf.to_path_buf(),
                joint: name.to_string(),
            })?;
        let mut damping = [0.0; 3];
        match SERVOS.iter().find(|servo| servo.joint == name) {
            Some(servo) => {
                joint.set_armature(servo.armature_kg_m2);
                let _ = joint.set_default("driven");
            }
            None => {
                damping[0] = PASSIVE_DAMPING_NMS_PER_RAD;
                let _ = joint.set_default("passive");
            }
        }
        *joint.damping_mut() = damping;
    }
    Ok(())
}

/// URDF visuals arrive as group-1 geoms without contacts, collisions as group-0 geoms; Menagerie puts them in
/// groups 2 and 3 under `visual` and `collision` classes.
fn classify_geoms(spec: &mut MjSpec) {
    for geom in spec.geom_iter_mut() {
        if geom.contype() == 0 && geom.conaffinity() == 0 {
            geom.set_group(2);
            let _ = geom.set_default("visual");
        } else {
            geom.set_group(3);
            let _ = geom.set_default("collision");
        }
    }
}

fn add_loop_constraints(spec: &mut MjSpec, urdf: &Path) -> Result<(), TwinError> {
    for (tendon_name, terms) in LOOP_TENDONS {
        let tendon = spec.add_tendon();
        tendon
            .set_name(tendon_name)
            .map_err(|error| TwinError::Mujoco {
                path: urdf.to_path_buf(),
                message: format!("tendon {tendon_name}: {error}"),
            })?;
        for (joint, coef) in terms {
            tendon.wrap_joint(joint, coef);
        }
        let equality = spec.add_equality();
        equality.set_type(MjtEq::mjEQ_TENDON);
        equality.set_objtype(MjtObjBase::mjOBJ_TENDON);
        equality.set_name1(tendon_name);
        // polycoef all zero: the tendon keeps its qpos0 length, which is zero because every joint is zero there.
        *equality.data_mut() = [0.0; 12];
        *equality.solref_mut() = LOOP_SOLREF;
        *equality.solimp_mut() = LOOP_SOLIMP;
        let _ = equality.set_default(ROOT_CLASS);
    }
    // The URDF's mimic (wrist_pitch = −crank) becomes a joint equality; make it as stiff as the loops.
    for equality in spec.equality_iter_mut() {
        if equality.type_() == MjtEq::mjEQ_JOINT && equality.name1() == joints::WRIST_PITCH {
            *equality.solref_mut() = LOOP_SOLREF;
            *equality.solimp_mut() = LOOP_SOLIMP;
            let _ = equality.set_name("flange_level");
        }
    }
    Ok(())
}

fn add_actuators(spec: &mut MjSpec, robot: &urdf_rs::Robot, urdf: &Path) -> Result<(), TwinError> {
    for servo in &SERVOS {
        let range = robot
            .joints
            .iter()
            .find(|joint| joint.name == servo.joint)
            .map(|joint| [joint.limit.lower, joint.limit.upper])
            .ok_or_else(|| TwinError::MissingJoint {
                path: urdf.to_path_buf(),
                joint: servo.joint.to_string(),
            })?;
        let actuator = spec.add_actuator();
        actuator.set_trntype(MjtTrn::mjTRN_JOINT);
        actuator.set_target(servo.joint);
        let _ = actuator.set_name(servo.joint);
        actuator
            .set_to_position(
                PositionConfig::default()
                    .with_kp(servo.kp_nm_per_rad)
                    .with_dampratio(1.0),
            )
            .map_err(|error| TwinError::Mujoco {
                path: urdf.to_path_buf(),
                message: format!("actuator {}: {error}", servo.joint),
            })?;
        actuator.set_ctrllimited(MjtLimited::mjLIMITED_TRUE);
        *actuator.ctrlrange_mut() = range;
        actuator.set_forcelimited(MjtLimited::mjLIMITED_TRUE);
        *actuator.forcerange_mut() = [-servo.force_limit_nm, servo.force_limit_nm];
        let _ = actuator.set_default("driven");
    }
    Ok(())
}

fn add_tool_site(spec: &mut MjSpec, effector: EndEffector, urdf: &Path) -> Result<(), TwinError> {
    let flange = spec
        .body_mut(FLANGE_BODY)
        .ok_or_else(|| TwinError::MissingLink {
            path: urdf.to_path_buf(),
            link: FLANGE_BODY.to_string(),
        })?;
    // The flange frame sits at the wrist pivot and stays level, so the firmware's offsets apply as they are.
    let site = flange.add_site();
    let _ = site.set_name(TOOL_SITE);
    *site.pos_mut() = [
        effector.front_offset_mm() / 1000.0,
        0.0,
        -effector.height_offset_mm() / 1000.0,
    ];
    *site.size_mut() = [0.004, 0.0, 0.0];
    *site.rgba_mut() = [1.0, 0.3, 0.1, 1.0];
    Ok(())
}

fn add_sensors(spec: &mut MjSpec) {
    for name in joints::ALL {
        let sensor = spec.add_sensor();
        sensor.set_type(MjtSensor::mjSENS_JOINTPOS);
        sensor.set_objtype(MjtObjBase::mjOBJ_JOINT);
        sensor.set_objname(name);
        let _ = sensor.set_name(&format!("{name}_pos"));
    }
    let sensor = spec.add_sensor();
    sensor.set_type(MjtSensor::mjSENS_FRAMEPOS);
    sensor.set_objtype(MjtObjBase::mjOBJ_SITE);
    sensor.set_objname(TOOL_SITE);
    sensor.set_reftype(MjtObjBase::mjOBJ_BODY);
    sensor.set_refname(BASE_BODY);
    let _ = sensor.set_name(TOOL_SENSOR);
}

fn add_home_keyframe(spec: &mut MjSpec, effector: EndEffector) -> Result<(), TwinError> {
    let firmware = Kinematics::new(effector)
        .inverse(&Kinematics::HOME_MM)
        .map_err(|error| TwinError::HomeUnreachable {
            message: error.to_string(),
        })?;
    let urdf_joints = UrdfJoints::from_firmware(&firmware, joints::WRIST_CENTRE_DEG);
    let driven = DrivenJoints::from_firmware(&firmware, joints::WRIST_CENTRE_DEG);
    // The keyframe's qpos follows the model's joint order, which the URDF importer takes from the body tree.
    let order: Vec<String> = spec
        .joint_iter()
        .map(|joint| joint.name().to_string())
        .collect();
    let named = urdf_joints.named();
    let qpos: Vec<f64> = order
        .iter()
        .map(|name| {
            named
                .iter()
                .find(|(joint, _)| joint == name)
                .map(|(_, position)| *position)
                .unwrap_or(0.0)
        })
        .collect();
    let key = spec.add_key();
    let _ = key.set_name(HOME_KEY);
    key.set_qpos(&qpos);
    key.set_ctrl(&driven.as_array());
    Ok(())
}

/// The arm alone, compiled.
pub fn arm_model(urdf: &Path, effector: EndEffector) -> Result<MjModel, TwinError> {
    arm_spec(urdf, effector)?
        .compile()
        .map_err(|error| TwinError::Mujoco {
            path: urdf.to_path_buf(),
            message: error.to_string(),
        })
}

/// The arm alone as MJCF text that stock MuJoCo loads.
pub fn arm_mjcf(urdf: &Path, effector: EndEffector) -> Result<String, TwinError> {
    let mut spec = arm_spec(urdf, effector)?;
    save(&mut spec, urdf)
}

fn save(spec: &mut MjSpec, path: &Path) -> Result<String, TwinError> {
    let mujoco_error = |error: MjEditError| TwinError::Mujoco {
        path: path.to_path_buf(),
        message: error.to_string(),
    };
    // Saving needs a compiled spec.
    spec.compile().map_err(mujoco_error)?;
    let mut capacity = 1 << 16;
    loop {
        match spec.save_xml_string(capacity) {
            Ok(text) => return Ok(text),
            Err(MjEditError::XmlBufferTooSmall { required_size }) if required_size >= capacity => {
                capacity = required_size + 1;
            }
            Err(error) => return Err(mujoco_error(error)),
        }
    }
}

/// The desk scene with the arm included, as a spec: the scene file and the generated arm model are served to
/// MuJoCo from memory, so the scene's `<include file="uarm_swift_pro.xml"/>` resolves without a file on disk.
pub fn scene_spec(scene: &Path, urdf: &Path, effector: EndEffector) -> Result<MjSpec, TwinError> {
    let arm = arm_mjcf(urdf, effector)?;
    let scene_text = std::fs::read_to_string(scene).map_err(|source| TwinError::Read {
        path: scene.to_path_buf(),
        source,
    })?;
    let scene_error = |message: String| TwinError::Mujoco {
        path: scene.to_path_buf(),
        message,
    };
    let mut vfs = MjVfs::new();
    vfs.add_from_buffer(ARM_MJCF_NAME, arm.as_bytes())
        .map_err(|error| scene_error(error.to_string()))?;
    vfs.add_from_buffer(SCENE_VFS_NAME, scene_text.as_bytes())
        .map_err(|error| scene_error(error.to_string()))?;
    MjSpec::from_xml_vfs(SCENE_VFS_NAME, &vfs).map_err(|error| scene_error(error.to_string()))
}

const SCENE_VFS_NAME: &str = "scene.xml";

/// The desk scene with the arm, compiled.
pub fn scene_model(scene: &Path, urdf: &Path, effector: EndEffector) -> Result<MjModel, TwinError> {
    scene_spec(scene, urdf, effector)?
        .compile()
        .map_err(|error| TwinError::Mujoco {
            path: scene.to_path_buf(),
            message: error.to_string(),
        })
}

/// The desk scene with the arm as one self-contained MJCF file.
pub fn scene_mjcf(scene: &Path, urdf: &Path, effector: EndEffector) -> Result<String, TwinError> {
    let mut spec = scene_spec(scene, urdf, effector)?;
    save(&mut spec, scene)
}
