//! `<ns>/sim/can/<bus>/<dir>`: the simulated CAN bus tunnelled over Zenoh, so a node on one
//! machine can talk to device emulators on another exactly as it would over SocketCAN.

use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::can::CanFrame;
use crate::header::Header;
use crate::name::BusName;
use crate::validate::{ValidationError, check_len};

/// A frame with the time it was put on (or taken off) the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StampedCanFrame {
    /// Bus time of the frame's end of transmission, ns, from the bus model's clock.
    pub stamp_ns: u64,
    /// The frame.
    pub frame: CanFrame,
}

/// A batch of frames, in bus order (the order arbitration put them on the wire).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CanFrames {
    /// Envelope.
    pub header: Header,
    /// Which bus; equals the `<bus>` chunk of the key.
    pub bus: BusName,
    /// The frames (at most [`bounds::MAX_CAN_FRAMES`]).
    pub frames: Vec<StampedCanFrame>,
}

impl Message for CanFrames {
    const KIND: &'static str = "can_frames";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_len("frames", self.frames.len(), 0, bounds::MAX_CAN_FRAMES)
    }
}
