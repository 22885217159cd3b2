//! Colours and sizes (the legend of `docs/VISUALISATION.md`).
//!
//! Forces follow one rule everywhere, in 3D and in the plots: **red is the true applied
//! force, blue is the estimate** (its components `f_A` light blue, `f_S` violet). Twists:
//! **yellow requested (and guide), green executed, white actual**; teleop cyan, nav and
//! scripted grey-blue.

use re_sdk_types::components::Color;
use re_sdk_types::datatypes::Rgba32;

const fn rgb(r: u8, g: u8, b: u8) -> Color {
    Color(Rgba32::from_rgb(r, g, b))
}

const fn rgba(r: u8, g: u8, b: u8, a: u8) -> Color {
    Color(Rgba32::from_unmultiplied_rgba(r, g, b, a))
}

/// Walls.
pub const WALL: Color = rgb(150, 150, 150);
/// The door opening.
pub const DOOR: Color = rgb(60, 200, 90);
/// Goal regions.
pub const REGION: Color = rgb(240, 200, 40);
/// Guide paths.
pub const PATH: Color = rgb(170, 90, 220);
/// Named poses.
pub const POSE: Color = rgb(200, 200, 200);
/// The guiding person (monitor, from the simulator's truth).
pub const GUIDE: Color = rgb(255, 170, 200);
/// Base trail.
pub const TRAIL: Color = rgb(120, 255, 120);
/// Base footprint (translucent box) and outline.
pub const BASE: Color = rgba(70, 110, 160, 160);
/// Mast and shoulder bar.
pub const BODY: Color = rgb(110, 110, 130);
/// Wheel contact points and headings.
pub const WHEEL: Color = rgb(30, 30, 30);
/// Wheel drive-speed arrows.
pub const WHEEL_DRIVE: Color = rgb(255, 150, 0);
/// Commanded wheel drive arrows (monitor).
pub const WHEEL_DRIVE_CMD: Color = rgba(255, 220, 120, 200);
/// ICR point and rays.
pub const ICR: Color = rgb(220, 40, 200);
/// Arm links.
pub const ARM: Color = rgb(190, 190, 200);
/// Grippers.
pub const GRIPPER: Color = rgb(250, 250, 250);
/// True applied force (arrows and plots).
pub const FORCE_APPLIED: Color = rgb(230, 40, 40);
/// Estimated force (arrows and plots).
pub const FORCE_ESTIMATED: Color = rgb(0, 160, 255);
/// The `f_A` component of the estimate.
pub const FORCE_F_A: Color = rgb(130, 210, 255);
/// The `f_S` component of the estimate.
pub const FORCE_F_S: Color = rgb(170, 110, 255);
/// Requested twist.
pub const TWIST_REQUESTED: Color = rgb(255, 210, 0);
/// Executed twist.
pub const TWIST_EXECUTED: Color = rgb(0, 200, 100);
/// Actual twist.
pub const TWIST_ACTUAL: Color = rgb(240, 240, 240);
/// The teleop command.
pub const TWIST_TELEOP: Color = rgb(0, 230, 230);
/// Other command sources (nav, scripted).
pub const TWIST_OTHER: Color = rgb(130, 150, 200);
/// Neutral scalar series (clearance, progress, states).
pub const SERIES: Color = rgb(120, 200, 255);

/// Colour of a twist source (`requested`, `executed`, `actual`, or a command source).
pub fn twist(source: &str) -> Color {
    match source {
        "requested" | "guide" => TWIST_REQUESTED,
        "executed" => TWIST_EXECUTED,
        "teleop" => TWIST_TELEOP,
        "actual" => TWIST_ACTUAL,
        _ => TWIST_OTHER,
    }
}

/// Nominal height of the base box drawn over the footprint (the description is planar).
pub const BASE_HEIGHT_M: f32 = 0.30;
/// Radius of wall lines.
pub const WALL_RADIUS_M: f32 = 0.03;
/// Radius of arm link lines.
pub const ARM_RADIUS_M: f32 = 0.025;
/// Radius of gripper points (the clearance disc of the simulator).
pub const GRIPPER_RADIUS_M: f32 = 0.05;
/// Radius of thin lines (paths, outlines, rays, headings).
pub const THIN_RADIUS_M: f32 = 0.008;
/// Radius of arrows.
pub const ARROW_RADIUS_M: f32 = 0.015;
/// Radius of the base trail.
pub const TRAIL_RADIUS_M: f32 = 0.02;
/// Height above the floor at which twist arrows are drawn.
pub const TWIST_HEIGHT_M: f32 = BASE_HEIGHT_M + 0.05;
