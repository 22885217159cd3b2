//! The TOML world file: raw structures as parsed, and their validation into a [`World`].

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use super::{ConvexPolygon, Path, Pose2, Region, World};

/// A world file that could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The file could not be read.
    #[error("cannot read world file {path}: {source}")]
    Io {
        /// The path that was read.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed or a key is missing, unknown or of the wrong type.
    #[error("world file does not parse: {0}")]
    Parse(String),
    /// A field has a value that cannot be right.
    #[error("world file field `{field}` {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `walls[2].to_m`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> WorldError {
    WorldError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

fn finite(field: &str, values: &[f64]) -> Result<(), WorldError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(invalid(field, format!("must be finite, has {v}"))),
        None => Ok(()),
    }
}

fn positive(field: &str, values: &[f64]) -> Result<(), WorldError> {
    finite(field, values)?;
    match values.iter().find(|v| **v <= 0.0) {
        Some(v) => Err(invalid(field, format!("must be > 0, has {v}"))),
        None => Ok(()),
    }
}

/// A wall segment as written in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// Unique name.
    pub name: String,
    /// One end.
    pub from_m: [f64; 2],
    /// The other end.
    pub to_m: [f64; 2],
}

/// A solid rectangle as written in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Unique name.
    pub name: String,
    /// Centre.
    pub center_m: [f64; 2],
    /// Full extents along the box's own x and y axes.
    pub size_m: [f64; 2],
    /// Rotation of the box's x axis from world x.
    #[serde(default)]
    pub yaw_rad: f64,
}

impl BoxSpec {
    /// The box's outline.
    pub fn polygon(&self) -> ConvexPolygon {
        ConvexPolygon::rectangle(Point2::from(self.center_m), self.size_m, self.yaw_rad)
    }
}

/// A world file as parsed, before validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldFile {
    /// World name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Wall segments.
    #[serde(default)]
    pub walls: Vec<WallSpec>,
    /// Solid rectangles.
    #[serde(default)]
    pub boxes: Vec<BoxSpec>,
    /// Named poses.
    #[serde(default)]
    pub poses: BTreeMap<String, Pose2>,
    /// Named regions.
    #[serde(default)]
    pub regions: BTreeMap<String, Region>,
    /// Named paths.
    #[serde(default)]
    pub paths: BTreeMap<String, Path>,
}

impl WorldFile {
    /// Checks every field and builds the world.
    pub fn into_world(self) -> Result<World, WorldError> {
        self.validate()?;
        let mut world = World::empty(self.name);
        world.description = self.description;
        for w in self.walls {
            world.add_wall(w.name, Point2::from(w.from_m), Point2::from(w.to_m));
        }
        for b in self.boxes {
            world.add_box(b);
        }
        world.poses = self.poses;
        world.regions = self.regions;
        world.paths = self.paths;
        Ok(world)
    }

    /// Checks every field for values that cannot be right.
    pub fn validate(&self) -> Result<(), WorldError> {
        if self.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty"));
        }
        let mut names = BTreeSet::new();
        for (i, w) in self.walls.iter().enumerate() {
            let f = format!("walls[{i}]");
            unique_name(&mut names, &format!("{f}.name"), &w.name)?;
            finite(&format!("{f}.from_m"), &w.from_m)?;
            finite(&format!("{f}.to_m"), &w.to_m)?;
            if w.from_m == w.to_m {
                return Err(invalid(format!("{f}.to_m"), "must differ from from_m"));
            }
        }
        for (i, b) in self.boxes.iter().enumerate() {
            let f = format!("boxes[{i}]");
            unique_name(&mut names, &format!("{f}.name"), &b.name)?;
            finite(&format!("{f}.center_m"), &b.center_m)?;
            positive(&format!("{f}.size_m"), &b.size_m)?;
            finite(&format!("{f}.yaw_rad"), &[b.yaw_rad])?;
        }
        for (name, p) in &self.poses {
            let f = format!("poses.{name}");
            finite(&format!("{f}.x_m"), &[p.x_m])?;
            finite(&format!("{f}.y_m"), &[p.y_m])?;
            finite(&format!("{f}.yaw_rad"), &[p.yaw_rad])?;
        }
        for (name, r) in &self.regions {
            validate_region(&format!("regions.{name}"), r)?;
        }
        for (name, p) in &self.paths {
            let f = format!("paths.{name}.waypoints_m");
            if p.waypoints_m.len() < 2 {
                return Err(invalid(f, "needs at least 2 waypoints"));
            }
            for (k, w) in p.waypoints_m.iter().enumerate() {
                finite(&format!("{f}[{k}]"), w)?;
            }
        }
        Ok(())
    }
}

fn unique_name(names: &mut BTreeSet<String>, field: &str, name: &str) -> Result<(), WorldError> {
    if name.trim().is_empty() {
        return Err(invalid(field, "must not be empty"));
    }
    if !names.insert(name.to_string()) {
        return Err(invalid(
            field,
            format!("`{name}` is already the name of another wall or box"),
        ));
    }
    Ok(())
}

fn validate_region(f: &str, r: &Region) -> Result<(), WorldError> {
    match r {
        Region::Circle { center_m, radius_m } => {
            finite(&format!("{f}.center_m"), center_m)?;
            positive(&format!("{f}.radius_m"), &[*radius_m])
        }
        Region::Box { min_m, max_m } => {
            finite(&format!("{f}.min_m"), min_m)?;
            finite(&format!("{f}.max_m"), max_m)?;
            if max_m[0] <= min_m[0] || max_m[1] <= min_m[1] {
                return Err(invalid(
                    format!("{f}.max_m"),
                    format!("must exceed min_m in both coordinates ({max_m:?} vs {min_m:?})"),
                ));
            }
            Ok(())
        }
    }
}
