//! `<ns>/estop`: the latched emergency stop.

use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::header::Header;
use crate::validate::{ValidationError, check_len};

/// What an [`EStop`] message asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EStopAction {
    /// Stop now and latch: zero wheel speed, arms to their safe state. Wire: `"engage"`.
    Engage,
    /// Clear the latch. Motion still needs fresh commands afterwards. Wire: `"reset"`.
    Reset,
}

/// An emergency-stop request. The stop latches on `Engage` and is cleared only by an
/// explicit `Reset`; silence clears nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct EStop {
    /// Envelope.
    pub header: Header,
    /// Engage or reset.
    pub action: EStopAction,
    /// Why, for the logs (UTF-8, at most [`bounds::MAX_REASON_BYTES`] bytes; may be empty).
    pub reason: String,
}

impl Message for EStop {
    const KIND: &'static str = "estop";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_len("reason", self.reason.len(), 0, bounds::MAX_REASON_BYTES)
    }
}
