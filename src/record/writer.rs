//! The writer thread: turns [`RecordEvent`]s into rerun archetypes on the `frame` and `time` timelines.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::mpsc::Receiver;
use std::time::Instant;

use super::sdk::{
    Boxes3D, Color, Ellipsoids3D, EncodedImage, LineStrip2D, LineStrip3D, LineStrips2D,
    LineStrips3D, Points2D, Points3D, Quaternion, RecordingStream, Rgba32, Scalars, SeriesLines,
    TextDocument, ViewCoordinates,
};
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion, Vector3};

use super::arm::{chain_in_robot_mm, joints_from_tool};
use super::paths;
use super::report::RunSeries;
use super::{Finished, RecordError, RecordEvent, RecordStats, RecorderSettings, SkeletonSource};
use crate::pipeline::TickReport;
use crate::skeleton::{JOINT_COUNT, Pose, bones, joint};

const RAW_COLOR: Color = rgb(230, 140, 40);
const SMOOTHED_COLOR: Color = rgb(60, 150, 230);
const TARGET_COLOR: Color = rgb(220, 50, 50);
const TOOL_COLOR: Color = rgb(40, 180, 90);
const GOAL_COLOR: Color = rgb(240, 160, 40);
const ARM_COLOR: Color = rgb(200, 200, 210);
const COVARIANCE_COLOR: Color = Color(Rgba32::from_unmultiplied_rgba(60, 150, 230, 90));

/// The joints whose covariance is drawn: both arms.
const ARM_JOINTS: [usize; 6] = [
    joint::LEFT_SHOULDER,
    joint::RIGHT_SHOULDER,
    joint::LEFT_ELBOW,
    joint::RIGHT_ELBOW,
    joint::LEFT_WRIST,
    joint::RIGHT_WRIST,
];

const fn rgb(r: u8, g: u8, b: u8) -> Color {
    Color(Rgba32::from_rgb(r, g, b))
}

/// How long the end of a recording waits for its destinations to take everything.
const FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

struct Writer {
    stream: RecordingStream,
    settings: RecorderSettings,
    stats: RecordStats,
    target_trail: VecDeque<[f32; 3]>,
    tool_trail: VecDeque<[f32; 3]>,
    tick_walls: VecDeque<Instant>,
    last_skeleton_frame: Option<usize>,
    series: RunSeries,
}

pub(super) fn run(
    stream: RecordingStream,
    settings: RecorderSettings,
    events: Receiver<RecordEvent>,
    path: &Path,
) -> Result<Finished, RecordError> {
    let mut writer = Writer {
        stream,
        settings,
        stats: RecordStats::default(),
        target_trail: VecDeque::new(),
        tool_trail: VecDeque::new(),
        tick_walls: VecDeque::new(),
        last_skeleton_frame: None,
        series: RunSeries::default(),
    };
    let mut outcome = writer.log_statics();
    // Keep draining after a failure so the sender never blocks or grows without bound; the first error wins.
    for event in events {
        if outcome.is_ok() {
            outcome = writer.log_event(event);
        }
    }
    // A viewer or server that never answers would hold the flush (and the stream's own drop, which flushes again
    // without a limit) for ever, and the run with it, after the arm is long home: wait a bounded time, and on
    // failure leave the stream's threads to the process's exit instead of joining them.
    let flushed = writer
        .stream
        .flush_with_timeout(FLUSH_TIMEOUT)
        .map_err(|error| RecordError::Flush {
            path: path.to_path_buf(),
            message: format!(
                "{error} (the viewer or server did not take the recording within {} s)",
                FLUSH_TIMEOUT.as_secs()
            ),
        });
    if flushed.is_err() {
        std::mem::forget(writer.stream);
    }
    outcome?;
    flushed?;
    Ok(Finished {
        stats: writer.stats,
        series: writer.series,
    })
}

fn log_error(entity: &str) -> impl FnOnce(super::sdk::RecordingStreamError) -> RecordError + '_ {
    move |source| RecordError::Log {
        entity: entity.to_string(),
        source,
    }
}

fn point(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn is_finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

impl Writer {
    fn log(
        &self,
        entity: &str,
        archetype: &impl super::sdk::AsComponents,
    ) -> Result<(), RecordError> {
        self.stream
            .log(entity, archetype)
            .map_err(log_error(entity))
    }

    fn log_static(
        &self,
        entity: &str,
        archetype: &impl super::sdk::AsComponents,
    ) -> Result<(), RecordError> {
        self.stream
            .log_static(entity, archetype)
            .map_err(log_error(entity))
    }

    fn set_time(&self, frame_index: u64, t_s: f64) {
        self.stream.set_time_sequence(
            paths::TIMELINE_FRAME,
            i64::try_from(frame_index).unwrap_or(i64::MAX),
        );
        self.stream.set_duration_secs(paths::TIMELINE_TIME, t_s);
    }

    fn log_statics(&self) -> Result<(), RecordError> {
        // Only our two timelines: the wall clock of logging would differ between identical runs.
        self.stream.set_log_time_enabled(false);
        self.stream.set_log_tick_enabled(false);
        self.log_static(paths::HUMAN, &ViewCoordinates::FLU())?;
        self.log_static(paths::ROBOT, &ViewCoordinates::FLU())?;
        self.log_static(
            paths::ROBOT_REACHABLE,
            &super::reach_boundary::line_strips(),
        )?;
        let series = [
            (
                paths::SERIES_TRACKING_ERROR,
                "tracking error (mm)",
                TARGET_COLOR,
            ),
            (paths::SERIES_CLIPPED, "clipped tick", rgb(230, 170, 30)),
            (
                paths::SERIES_REJECTED_E22,
                "E22 rejections",
                rgb(200, 40, 200),
            ),
            (
                paths::SERIES_LATENCY_COMMAND,
                "command → ack (ms)",
                rgb(90, 120, 230),
            ),
            (
                paths::SERIES_LATENCY_TICK,
                "tick work (ms)",
                rgb(40, 170, 170),
            ),
            (paths::SERIES_FPS, "ticks/s (wall)", rgb(120, 120, 120)),
        ];
        for (entity, name, color) in series {
            self.log_static(
                entity,
                &SeriesLines::new().with_names([name]).with_colors([color]),
            )?;
        }
        Ok(())
    }

    fn log_event(&mut self, event: RecordEvent) -> Result<(), RecordError> {
        match event {
            RecordEvent::Tick { report, wall } => self.log_tick(&report, wall),
            RecordEvent::Skeletons {
                frame_index,
                t_s,
                raw_in_human,
                smoothed_in_human,
                covariance_in_human_m2,
            } => {
                self.set_time(frame_index, t_s);
                self.stats.skeleton_frames += 1;
                if let Some(raw) = &raw_in_human {
                    self.log_skeleton(raw, SkeletonSource::Raw)?;
                }
                if let Some(smoothed) = &smoothed_in_human {
                    self.log_skeleton(smoothed, SkeletonSource::Smoothed)?;
                    if let Some(covariance) = &covariance_in_human_m2 {
                        self.log_covariance(smoothed, covariance)?;
                    }
                }
                Ok(())
            }
            RecordEvent::Video {
                frame_index,
                t_s,
                width,
                height,
                rgb,
                joints_in_image_px,
            } => {
                self.set_time(frame_index, t_s);
                self.log_video(width, height, rgb, joints_in_image_px.as_deref())
            }
            RecordEvent::StageLatency {
                frame_index,
                t_s,
                stage,
                latency_ms,
            } => {
                self.set_time(frame_index, t_s);
                let entity = format!("series/latency_ms/{stage}");
                self.log(&entity, &Scalars::single(latency_ms))
            }
            RecordEvent::Summary { markdown } => {
                self.log_static(paths::SUMMARY, &TextDocument::from_markdown(markdown))
            }
        }
    }

    fn log_tick(&mut self, report: &TickReport, wall: Instant) -> Result<(), RecordError> {
        self.stats.ticks += 1;
        self.series.push(report);
        self.set_time(report.frame_index as u64, report.t_s);
        // A frame is drawn once, by the first tick that takes it.
        if self.last_skeleton_frame != Some(report.frame_index)
            && let Some(frame) = &report.frame
        {
            self.last_skeleton_frame = Some(report.frame_index);
            self.stats.skeleton_frames += 1;
            self.log_skeleton(&frame.joints_in_human, self.settings.tick_skeleton)?;
            if let Some(covariance) = &frame.covariance_in_human_m2 {
                self.log_covariance(&frame.joints_in_human, covariance)?;
            }
        }
        if let Some(mapped) = report.retarget.mapped_in_robot_mm.filter(is_finite) {
            push_trail(
                &mut self.target_trail,
                point(&mapped),
                self.settings.trail_length,
            );
            self.log(
                paths::ROBOT_TARGET,
                &Points3D::new([point(&mapped)])
                    .with_radii([6.0])
                    .with_colors([TARGET_COLOR])
                    .with_labels(["target"]),
            )?;
            self.log(
                paths::ROBOT_TARGET_TRAIL,
                &LineStrips3D::new([LineStrip3D::from_iter(self.target_trail.iter().copied())])
                    .with_radii([1.2])
                    .with_colors([TARGET_COLOR]),
            )?;
        }
        if let Some(goal) = report.retarget.goal_in_robot_mm.filter(is_finite) {
            self.log(
                paths::ROBOT_GOAL,
                &Points3D::new([point(&goal)])
                    .with_radii([4.0])
                    .with_colors([GOAL_COLOR]),
            )?;
        }
        if let Some(tool) = report.tool_in_robot_mm.filter(is_finite) {
            push_trail(
                &mut self.tool_trail,
                point(&tool),
                self.settings.trail_length,
            );
            self.log(
                paths::ROBOT_TOOL,
                &Points3D::new([point(&tool)])
                    .with_radii([5.0])
                    .with_colors([TOOL_COLOR])
                    .with_labels(["tool"]),
            )?;
            self.log(
                paths::ROBOT_TOOL_TRAIL,
                &LineStrips3D::new([LineStrip3D::from_iter(self.tool_trail.iter().copied())])
                    .with_radii([1.2])
                    .with_colors([TOOL_COLOR]),
            )?;
            self.log_arm(&tool)?;
        }
        if let Some(sample) = &report.tracking {
            self.stats.tracking_samples += 1;
            self.log(
                paths::SERIES_TRACKING_ERROR,
                &Scalars::single(sample.error_mm()),
            )?;
        }
        self.log(
            paths::SERIES_CLIPPED,
            &Scalars::single(if report.retarget.clipped { 1.0 } else { 0.0 }),
        )?;
        self.log(
            paths::SERIES_REJECTED_E22,
            &Scalars::single(f64::from(report.rejected_e22)),
        )?;
        for latency in &report.latencies_ms {
            self.log(paths::SERIES_LATENCY_COMMAND, &Scalars::single(*latency))?;
        }
        self.log(
            paths::SERIES_LATENCY_TICK,
            &Scalars::single(report.work_s * 1e3),
        )?;
        self.tick_walls.push_back(wall);
        while self.tick_walls.len() > self.settings.fps_window.max(2) {
            self.tick_walls.pop_front();
        }
        if let (Some(first), Some(last)) = (self.tick_walls.front(), self.tick_walls.back()) {
            let span = last.duration_since(*first).as_secs_f64();
            if self.tick_walls.len() >= 2 && span > 0.0 {
                let fps = (self.tick_walls.len() - 1) as f64 / span;
                self.log(paths::SERIES_FPS, &Scalars::single(fps))?;
            }
        }
        Ok(())
    }

    fn log_skeleton(&self, pose: &Pose, source: SkeletonSource) -> Result<(), RecordError> {
        let (joints_path, bones_path, color) = match source {
            SkeletonSource::Smoothed => (
                paths::HUMAN_SMOOTHED_JOINTS,
                paths::HUMAN_SMOOTHED_BONES,
                SMOOTHED_COLOR,
            ),
            _ => (paths::HUMAN_RAW_JOINTS, paths::HUMAN_RAW_BONES, RAW_COLOR),
        };
        self.log(
            joints_path,
            &Points3D::new(pose.iter().map(point))
                .with_radii([0.02])
                .with_colors([color]),
        )?;
        let strips: Vec<LineStrip3D> = bones()
            .filter(|(parent, child)| {
                pose.get(*parent).is_some_and(is_finite) && pose.get(*child).is_some_and(is_finite)
            })
            .filter_map(|(parent, child)| {
                Some(LineStrip3D::from_iter([
                    point(pose.get(parent)?),
                    point(pose.get(child)?),
                ]))
            })
            .collect();
        self.log(
            bones_path,
            &LineStrips3D::new(strips)
                .with_radii([0.008])
                .with_colors([color]),
        )
    }

    fn log_covariance(
        &self,
        pose: &Pose,
        covariance: &[Matrix3<f64>; JOINT_COUNT],
    ) -> Result<(), RecordError> {
        let mut centers = Vec::new();
        let mut half_sizes = Vec::new();
        let mut rotations = Vec::new();
        for joint in ARM_JOINTS {
            let (Some(center), Some(sigma)) = (pose.get(joint), covariance.get(joint)) else {
                continue;
            };
            if let Some((half, rotation)) = one_sigma_ellipsoid(sigma) {
                centers.push(point(center));
                half_sizes.push(half);
                rotations.push(rotation);
            }
        }
        self.log(
            paths::HUMAN_COVARIANCE,
            &Ellipsoids3D::from_centers_and_half_sizes(centers, half_sizes)
                .with_quaternions(rotations)
                .with_colors([COVARIANCE_COLOR]),
        )
    }

    fn log_arm(&self, tool: &Vector3<f64>) -> Result<(), RecordError> {
        let kinematics = self.settings.kinematics;
        let Some(joints) = joints_from_tool(&kinematics, tool) else {
            return Ok(());
        };
        let chain = chain_in_robot_mm(&kinematics, &joints).map(|p| point(&p));
        self.log(
            paths::ROBOT_ARM_LINKS,
            &LineStrips3D::new([LineStrip3D::from_iter(chain)])
                .with_radii([6.0])
                .with_colors([ARM_COLOR]),
        )?;
        self.log(
            paths::ROBOT_ARM_JOINTS,
            &Points3D::new(chain)
                .with_radii([9.0])
                .with_colors([rgb(90, 90, 100)])
                .with_labels(super::arm::CHAIN_POINTS),
        )?;
        // The base: a plate and the turntable column up to the shoulder, turned with B.
        let base_turn = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            (joints.base_deg - 90.0).to_radians(),
        );
        let column_top = chain[1][2];
        self.log(
            paths::ROBOT_ARM_BASE,
            &Boxes3D::from_centers_and_half_sizes(
                [[0.0, 0.0, 10.0], [0.0, 0.0, column_top / 2.0]],
                [[70.0, 70.0, 10.0], [35.0, 45.0, column_top / 2.0]],
            )
            .with_quaternions([Quaternion::IDENTITY, quaternion(&base_turn)])
            .with_colors([rgb(70, 70, 80), ARM_COLOR]),
        )
    }

    fn log_video(
        &mut self,
        width: u32,
        height: u32,
        rgb: Vec<u8>,
        joints_in_image_px: Option<&[[f64; 2]; JOINT_COUNT]>,
    ) -> Result<(), RecordError> {
        let Some(image) = image::RgbImage::from_raw(width, height, rgb) else {
            return Ok(());
        };
        let scale = if width > self.settings.video_width_px {
            f64::from(self.settings.video_width_px) / f64::from(width)
        } else {
            1.0
        };
        let (small_w, small_h) = (
            ((f64::from(width) * scale).round() as u32).max(1),
            ((f64::from(height) * scale).round() as u32).max(1),
        );
        let small = if scale < 1.0 {
            image::imageops::resize(
                &image,
                small_w,
                small_h,
                image::imageops::FilterType::Triangle,
            )
        } else {
            image
        };
        let mut jpeg = Vec::new();
        let encoded =
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 80).encode_image(&small);
        if encoded.is_err() {
            return Ok(());
        }
        self.stats.video_frames += 1;
        self.log(
            paths::VIDEO_IMAGE,
            &EncodedImage::from_file_contents(jpeg).with_media_type(super::sdk::MediaType::jpeg()),
        )?;
        if let Some(joints) = joints_in_image_px {
            let scaled: Vec<[f32; 2]> = joints
                .iter()
                .map(|[x, y]| [(x * scale) as f32, (y * scale) as f32])
                .collect();
            self.log(
                paths::VIDEO_LANDMARKS,
                &Points2D::new(scaled.iter().copied())
                    .with_radii([2.5])
                    .with_colors([RAW_COLOR]),
            )?;
            let strips: Vec<LineStrip2D> = bones()
                .filter_map(|(parent, child)| {
                    let (a, b) = (scaled.get(parent)?, scaled.get(child)?);
                    (a.iter().chain(b).all(|c| c.is_finite()))
                        .then(|| LineStrip2D::from_iter([*a, *b]))
                })
                .collect();
            self.log(
                &format!("{}/bones", paths::VIDEO_LANDMARKS),
                &LineStrips2D::new(strips)
                    .with_radii([1.0])
                    .with_colors([RAW_COLOR]),
            )?;
        }
        Ok(())
    }
}

fn push_trail(trail: &mut VecDeque<[f32; 3]>, p: [f32; 3], length: usize) {
    trail.push_back(p);
    while trail.len() > length.max(1) {
        trail.pop_front();
    }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
}

/// Half axes (1 σ, same unit as the pose) and orientation of a covariance's ellipsoid; `None` when it is not a
/// finite positive semi-definite matrix.
pub(super) fn one_sigma_ellipsoid(covariance: &Matrix3<f64>) -> Option<([f32; 3], Quaternion)> {
    if !covariance.iter().all(|c| c.is_finite()) {
        return None;
    }
    let symmetric = (covariance + covariance.transpose()) * 0.5;
    let eigen = SymmetricEigen::new(symmetric);
    if eigen.eigenvalues.iter().any(|v| *v < -1e-12) {
        return None;
    }
    let mut axes = eigen.eigenvectors;
    // Eigenvectors may form a left-handed basis; a rotation needs a right-handed one.
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-axes.column(2)));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    let half = eigen.eigenvalues.map(|v| v.max(0.0).sqrt() as f32);
    Some(([half.x, half.y, half.z], quaternion(&rotation)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_axes_are_the_standard_deviations_along_the_principal_directions() {
        // σ = 3 cm along (1, 1, 0)/√2, 1 cm along (1, −1, 0)/√2, 2 cm along z.
        let u = Vector3::new(1.0, 1.0, 0.0).normalize();
        let v = Vector3::new(1.0, -1.0, 0.0).normalize();
        let w = Vector3::z();
        let covariance =
            u * u.transpose() * 9e-4 + v * v.transpose() * 1e-4 + w * w.transpose() * 4e-4;
        let (half, q) = one_sigma_ellipsoid(&covariance).unwrap();
        let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f64::from(q.0[3]),
            f64::from(q.0[0]),
            f64::from(q.0[1]),
            f64::from(q.0[2]),
        ));
        for (axis, sigma) in [Vector3::x(), Vector3::y(), Vector3::z()].iter().zip(half) {
            let direction = rotation * axis;
            let variance = (direction.transpose() * covariance * direction)[0];
            assert!((variance.sqrt() - f64::from(sigma)).abs() < 1e-6);
        }
        let mut sorted = half;
        sorted.sort_by(f32::total_cmp);
        assert!((sorted[0] - 0.01).abs() < 1e-6 && (sorted[2] - 0.03).abs() < 1e-6);
    }

    #[test]
    fn broken_covariances_draw_nothing() {
        assert!(one_sigma_ellipsoid(&Matrix3::from_element(f64::NAN)).is_none());
        assert!(one_sigma_ellipsoid(&(-Matrix3::identity())).is_none());
    }
}
