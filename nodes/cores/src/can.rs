//! What a node's CAN backend delivers to a core, whichever backend it is (SocketCAN on the
//! robot, the simulated bus over Zenoh, the simulator's bus in process, a loopback).

use handguide_protocol::can::CanFrame;

/// One event from the bus.
#[derive(Debug, Clone, PartialEq)]
pub enum CanEvent {
    /// A classic data frame with a standard id.
    Frame(CanFrame),
    /// An error frame from the controller.
    Error {
        /// The controller went bus-off.
        bus_off: bool,
        /// What the error frame says.
        description: String,
    },
    /// A frame this stack does not use (remote frame, extended id); counted, not obeyed.
    Unsupported(&'static str),
}
