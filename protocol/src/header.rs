//! The header every message starts with: schema version, source node, sequence number and
//! send time.

use serde::{Deserialize, Serialize};

use crate::name::NodeName;
use crate::validate::{ValidationError, invalid};

/// The wire schema this crate speaks. Bumped on every incompatible change (see
/// `docs/PROTOCOL.md`, "Versioning"); receivers drop messages with any other value.
pub const SCHEMA_VERSION: u16 = 1;

/// Envelope fields common to every message.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Header {
    /// Wire schema version; [`SCHEMA_VERSION`] for everything this crate sends.
    pub schema: u16,
    /// The node that sent the message.
    pub source: NodeName,
    /// Per-publisher counter: +1 for each message the source publishes on one key
    /// expression, from 0 at the node's start (a restart starts again from 0).
    pub seq: u64,
    /// Send time, nanoseconds, from the sending node's injected clock (wall clock since the
    /// Unix epoch on the robot, simulated time in simulation).
    pub stamp_ns: u64,
}

impl Header {
    /// A header of the current schema.
    pub fn new(source: NodeName, seq: u64, stamp_ns: u64) -> Self {
        Header {
            schema: SCHEMA_VERSION,
            source,
            seq,
            stamp_ns,
        }
    }

    /// Refuses a header whose schema is not [`SCHEMA_VERSION`].
    pub fn validate(&self) -> Result<(), ValidationError> {
        if self.schema == SCHEMA_VERSION {
            Ok(())
        } else {
            Err(invalid(
                "header.schema",
                format!("is {}, this build speaks {SCHEMA_VERSION}", self.schema),
            ))
        }
    }
}

/// Stamps consecutive headers for one publisher: the source name once, `seq` counting up.
#[derive(Debug, Clone)]
pub struct Sequencer {
    source: NodeName,
    next_seq: u64,
}

impl Sequencer {
    /// A sequencer whose first header has `seq == 0`.
    pub fn new(source: NodeName) -> Self {
        Sequencer {
            source,
            next_seq: 0,
        }
    }

    /// The next header, stamped `stamp_ns` (read from the node's clock by the caller).
    pub fn next_header(&mut self, stamp_ns: u64) -> Header {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        Header::new(self.source.clone(), seq, stamp_ns)
    }

    /// The source name every header carries.
    pub fn source(&self) -> &NodeName {
        &self.source
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequencer_counts_from_zero() {
        let mut s = Sequencer::new(NodeName::new("guide").unwrap());
        let a = s.next_header(10);
        let b = s.next_header(20);
        assert_eq!((a.seq, b.seq), (0, 1));
        assert_eq!(b.stamp_ns, 20);
        assert_eq!(a.schema, SCHEMA_VERSION);
        assert_eq!(s.source().as_str(), "guide");
        assert!(a.validate().is_ok());
    }

    #[test]
    fn wrong_schema_is_invalid() {
        let mut h = Header::new(NodeName::new("x").unwrap(), 0, 0);
        h.schema = 2;
        assert!(h.validate().is_err());
    }
}
