//! The default viewer layout sent with every recording (a rerun blueprint): the 3D scene on
//! the left; forces, velocities, clearance (tabs also for steering, operator, CAN bus load,
//! latency, diagnostics, the monitor's counters) and the event log (tabs also for the
//! steering, base and node status and the run summary) on the right; the time panel on
//! `sim_time` (it and the blueprint and selection panels collapsed), following the newest data (a finished recording opens at its end, with the
//! whole trail and every plot; press play or drag the cursor to replay). The viewer's
//! "reset blueprint" comes back to it.

use re_sdk::blueprint::components::{PanelState, PlayState};
use re_sdk::blueprint::{
    Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial3DView, Tabs, TextDocumentView,
    TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use super::paths;

/// The layout described above, time panel on `sim_time`.
pub fn default_blueprint() -> Blueprint {
    default_blueprint_on(paths::SIM_TIME)
}

/// The layout described above with the time panel on `timeline` (the monitor of a real
/// robot: `log_time`).
pub fn default_blueprint_on(timeline: &str) -> Blueprint {
    let series = |name: &str, origin: &str| TimeSeriesView::new(name).with_origin(origin).into();
    let right = Vertical::new([
        series("forces |f| (N): red applied, blue estimated", "plots/force"),
        series("forward velocity x (m/s)", "plots/velocity/x"),
        series("yaw rate (rad/s)", "plots/velocity/yaw"),
        Tabs::new([
            series("clearance (m)", "plots/clearance"),
            series("lateral velocity y (m/s)", "plots/velocity/y"),
            series("steering", "plots/steering"),
            series("operator", "plots/operator"),
            series("CAN bus load", paths::PLOT_CAN_BUS_LOAD),
            series("latency (ms)", paths::PLOT_LATENCY),
            series("diagnostics", paths::PLOT_DIAG),
            series("monitor", paths::PLOT_MONITOR),
        ])
        .into(),
        Tabs::new([
            TextLogView::new("events").with_origin(paths::EVENTS).into(),
            TextDocumentView::new("steering state")
                .with_origin(paths::STATUS_STEERING)
                .into(),
            TextDocumentView::new("base")
                .with_origin(paths::STATUS_BASE)
                .into(),
            TextDocumentView::new("nodes")
                .with_origin(paths::STATUS_NODES)
                .into(),
            TextDocumentView::new("run summary")
                .with_origin(paths::SUMMARY)
                .into(),
        ])
        .into(),
    ])
    .with_row_shares([1.0, 1.0, 1.0, 1.0, 1.0]);
    let root = Horizontal::new([
        Spatial3DView::new("scene").with_origin(paths::WORLD).into(),
        right.into(),
    ])
    .with_column_shares([3.0, 2.0]);
    Blueprint::new(root)
        .with_auto_views(false)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline(timeline)
                .with_play_state(PlayState::Following),
        )
}
