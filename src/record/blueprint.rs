//! The layout a recording opens on: the robot's 3-D scene (arm, target, tool) above the performer's, and on the
//! right the video over the tracking-error, latency and event plots.

use super::sdk::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, TimeSeriesView, Vertical,
};

use super::paths;

/// Names of the views, for tests and for the screenshot script's expectations.
pub const VIEW_ROBOT: &str = "Arm, target and tool (robot frame, mm)";
/// Title of the performer's 3-D view.
pub const VIEW_HUMAN: &str = "Performer (human frame, m)";
/// Title of the input video's view.
pub const VIEW_VIDEO: &str = "Video";
/// Title of the tracking-error plot.
pub const VIEW_ERROR: &str = "Tracking error (mm)";
/// Title of the latency plot.
pub const VIEW_LATENCY: &str = "Latency (ms)";
/// Title of the plot of clipped ticks, E22 rejections and frames/s.
pub const VIEW_EVENTS: &str = "Clip events, E22 rejections, frames/s";

/// The layout embedded in every recording: the two 3-D scenes on the left, the video and the plots on the right.
pub fn default_blueprint() -> Blueprint {
    let scenes: ContainerLike = Vertical::new([
        Spatial3DView::new(VIEW_ROBOT)
            .with_origin(paths::ROBOT)
            .into(),
        Spatial3DView::new(VIEW_HUMAN)
            .with_origin(paths::HUMAN)
            .into(),
    ])
    .with_row_shares([0.62, 0.38])
    .into();
    let plots: ContainerLike = Vertical::new([
        Spatial2DView::new(VIEW_VIDEO)
            .with_origin(paths::VIDEO)
            .into(),
        TimeSeriesView::new(VIEW_ERROR)
            .with_origin(paths::SERIES_TRACKING_ERROR)
            .into(),
        TimeSeriesView::new(VIEW_LATENCY)
            .with_origin("series/latency_ms")
            .into(),
        TimeSeriesView::new(VIEW_EVENTS)
            .with_contents([
                "series/events/**".to_string(),
                paths::SERIES_FPS.to_string(),
            ])
            .into(),
    ])
    .with_row_shares([0.34, 0.26, 0.2, 0.2])
    .into();
    Blueprint::new(Horizontal::new([scenes, plots]).with_column_shares([0.58, 0.42]))
        .with_auto_views(false)
}
