//! `<ns>/sim/clock`, `<ns>/sim/truth` and `<ns>/sim/gamepad`: what only the simulator knows.

use serde::{Deserialize, Serialize};

use super::geometry::{Pose2, Twist2};
use super::{Message, bounds};
use crate::header::Header;
use crate::validate::{ValidationError, check, check_all, check_len};

/// The simulated clock. In simulation every node reads time from the latest of these
/// instead of the wall clock.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimClock {
    /// Envelope (its `stamp_ns` equals `sim_time_ns`).
    pub header: Header,
    /// Simulated time since the start of the run, ns.
    pub sim_time_ns: u64,
}

impl Message for SimClock {
    const KIND: &'static str = "sim_clock";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()
    }
}

/// A node's acknowledgement of a simulator tick (lockstep simulation,
/// `<ns>/sim/tick_done/<node>`): every message the node publishes stamped at or before
/// `tick_ns` has been put before this one. The simulator advances only when every
/// participating node has acknowledged the current tick, or promised it
/// (`sim_quiet_through_ns`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimTickDone {
    /// Envelope (`source` is the acknowledging node).
    pub header: Header,
    /// The `SimClock::sim_time_ns` acknowledged, ns.
    pub tick_ns: u64,
    /// A promise beyond `tick_ns`, ns: the node will put nothing the simulator reads (its
    /// CAN frames to the simulated devices) stamped at or before this, whatever it hears
    /// meanwhile. At least `tick_ns`; absent (null): no promise beyond `tick_ns`. The arm
    /// node, whose frames go out on its 200 Hz exchange ticks, promises up to its next one,
    /// so the simulator steps the ticks between without waiting for it (docs/NODES.md,
    /// "Lockstep simulation").
    #[serde(default)]
    pub sim_quiet_through_ns: Option<u64>,
}

impl SimTickDone {
    /// How far the simulator may go without this node: `tick_ns`, or the promise beyond it.
    pub fn sim_may_pass_ns(&self) -> u64 {
        self.sim_quiet_through_ns
            .map_or(self.tick_ns, |q| q.max(self.tick_ns))
    }
}

impl Message for SimTickDone {
    const KIND: &'static str = "sim_tick_done";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        match self.sim_quiet_through_ns {
            Some(q) if q < self.tick_ns => Err(ValidationError::Invalid {
                field: "sim_quiet_through_ns".into(),
                reason: format!("{q} is before tick_ns {}", self.tick_ns),
            }),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tick_done_tests {
    use super::*;
    use crate::NodeName;
    use crate::codec;

    #[test]
    fn tick_done_round_trips() {
        let m = SimTickDone {
            header: Header::new(NodeName::new("guide").unwrap(), 7, 5_000_000),
            tick_ns: 5_000_000,
            sim_quiet_through_ns: None,
        };
        let bytes = codec::encode(&m).unwrap();
        assert_eq!(codec::decode::<SimTickDone>(&bytes).unwrap(), m);
        assert!(codec::decode::<SimTickDone>(&bytes[..bytes.len() - 1]).is_err());
        assert_eq!(m.sim_may_pass_ns(), 5_000_000);
        let promised = SimTickDone {
            sim_quiet_through_ns: Some(9_999_999),
            ..m.clone()
        };
        let bytes = codec::encode(&promised).unwrap();
        assert_eq!(codec::decode::<SimTickDone>(&bytes).unwrap(), promised);
        assert_eq!(promised.sim_may_pass_ns(), 9_999_999);
    }

    /// A promise that ends before the acknowledged tick means nothing: refused.
    #[test]
    fn a_promise_before_the_tick_is_refused() {
        let m = SimTickDone {
            header: Header::new(NodeName::new("arm").unwrap(), 1, 5_000_000),
            tick_ns: 5_000_000,
            sim_quiet_through_ns: Some(4_999_999),
        };
        assert!(matches!(
            m.validate(),
            Err(ValidationError::Invalid { field, .. }) if field == "sim_quiet_through_ns"
        ));
    }

    /// A sender that predates the promise (no field at all) still decodes: no promise.
    #[test]
    fn an_acknowledgement_without_the_promise_decodes() {
        #[derive(serde::Serialize)]
        struct Old {
            header: Header,
            tick_ns: u64,
        }
        let old = Old {
            header: Header::new(NodeName::new("base").unwrap(), 2, 7),
            tick_ns: 7,
        };
        let bytes = cbor4ii::serde::to_vec(Vec::new(), &old).unwrap();
        let m = codec::decode::<SimTickDone>(&bytes).unwrap();
        assert_eq!(m.sim_quiet_through_ns, None);
        assert_eq!(m.sim_may_pass_ns(), 7);
    }
}

/// One Linux input event of a simulated gamepad (`struct input_event` without its
/// timestamp): what the kernel's evdev interface would deliver from a real device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct InputEvent {
    /// `EV_*` (`EV_SYN` 0, `EV_KEY` 1, `EV_ABS` 3).
    pub kind: u16,
    /// `ABS_*`, `BTN_*`, `SYN_*`.
    pub code: u16,
    /// Axis position in the device's raw range; 1/0 for a button press/release.
    pub value: i32,
}

/// The simulated gamepad (`<ns>/sim/gamepad`): the input events the simulator's gamepad
/// operator produced since the last message, in order, as a real F710 in XInput mode would
/// send them (only changed values, each report closed by `SYN_REPORT`). A teleop node whose
/// `device = "sim"` reads these instead of an evdev character device.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimGamepad {
    /// Envelope.
    pub header: Header,
    /// The events, oldest first (at most [`bounds::MAX_INPUT_EVENTS`]).
    pub events: Vec<InputEvent>,
}

impl Message for SimGamepad {
    const KIND: &'static str = "sim_gamepad";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_len("events", self.events.len(), 0, bounds::MAX_INPUT_EVENTS)
    }
}

#[cfg(test)]
mod gamepad_tests {
    use super::*;
    use crate::NodeName;
    use crate::codec;

    #[test]
    fn gamepad_round_trips_and_too_many_events_are_refused() {
        let ev = InputEvent {
            kind: 3,
            code: 4,
            value: -32768,
        };
        let m = SimGamepad {
            header: Header::new(NodeName::new("sim").unwrap(), 3, 10_000_000),
            events: vec![
                ev,
                InputEvent {
                    kind: 0,
                    code: 0,
                    value: 0,
                },
            ],
        };
        let bytes = codec::encode(&m).unwrap();
        assert_eq!(codec::decode::<SimGamepad>(&bytes).unwrap(), m);
        assert!(codec::decode::<SimGamepad>(&bytes[..bytes.len() - 1]).is_err());
        let big = SimGamepad {
            events: vec![ev; bounds::MAX_INPUT_EVENTS + 1],
            ..m
        };
        assert!(codec::encode(&big).is_err());
    }
}

/// A value per arm. On the wire: `{"left": ..., "right": ...}`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Sided<T> {
    /// The left arm's value.
    pub left: T,
    /// The right arm's value.
    pub right: T,
}

/// A wall as a line segment in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WallSegment {
    /// One end `[x, y]`, m.
    pub start_m: [f64; 2],
    /// The other end `[x, y]`, m.
    pub end_m: [f64; 2],
}

/// Ground truth of the simulated world, for monitoring and scoring; never an input to the
/// robot's own nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SimTruth {
    /// Envelope.
    pub header: Header,
    /// True pose of `{B}` in the world frame.
    pub pose: Pose2,
    /// True twist of `{B}`, in `{B}`.
    pub twist: Twist2,
    /// Force the person applies at each gripper, N, in `{B}`; absent when that hand is
    /// not held.
    pub applied_force_base_n: Sided<Option<[f64; 3]>>,
    /// The guiding person's position `[x, y]` in the world frame, m, if there is one.
    pub guide_xy_m: Option<[f64; 2]>,
    /// Smallest distance between the robot footprint and any wall, m.
    pub min_clearance_m: f64,
    /// Whether the footprint touches a wall now.
    pub collision: bool,
    /// The walls of the world (at most [`bounds::MAX_WALLS`]).
    pub walls: Vec<WallSegment>,
}

impl Message for SimTruth {
    const KIND: &'static str = "sim_truth";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        self.pose.validate().map_err(|e| e.within("pose"))?;
        self.twist.validate().map_err(|e| e.within("twist"))?;
        for (side, f) in [
            ("left", &self.applied_force_base_n.left),
            ("right", &self.applied_force_base_n.right),
        ] {
            if let Some(f) = f {
                check_all(&format!("applied_force_base_n.{side}"), f, bounds::FORCE_N)?;
            }
        }
        if let Some(xy) = &self.guide_xy_m {
            check_all("guide_xy_m", xy, bounds::WORLD_POSITION_M)?;
        }
        check("min_clearance_m", self.min_clearance_m, bounds::DISTANCE_M)?;
        check_len("walls", self.walls.len(), 0, bounds::MAX_WALLS)?;
        for (i, w) in self.walls.iter().enumerate() {
            check_all(
                &format!("walls[{i}].start_m"),
                &w.start_m,
                bounds::WORLD_POSITION_M,
            )?;
            check_all(
                &format!("walls[{i}].end_m"),
                &w.end_m,
                bounds::WORLD_POSITION_M,
            )?;
        }
        Ok(())
    }
}
