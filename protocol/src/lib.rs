//! # handguide-protocol
//!
//! The single source of truth for everything handguide puts on a wire: Zenoh message types
//! and their CBOR codec, key expressions, CAN frame layouts, and the robot description that
//! gives them meaning. Pure data and validation: no Zenoh, no tokio, no sockets.
//!
//! - [`header`]: the envelope every message carries, and the schema version.
//! - [`msg`]: the messages, each with its wire bounds.
//! - [`codec`]: CBOR encode/decode with size, schema and bounds checks; freshness and
//!   sequence tracking for receivers.
//! - [`keys`]: key-expression builders under one robot namespace.
//! - [`can`]: CAN frames, bit timing, IRL-1 frame layouts and the bus schedule.
//! - [`robot`]: the robot description.
//! - [`ros2`]: ROS 2 interop: CDR messages, type hashes, rmw_zenoh key expressions.
//!
//! The wire format is specified for other languages in `docs/PROTOCOL.md`.

pub mod can;
pub mod codec;
pub mod header;
pub mod keys;
pub mod msg;
pub mod name;
pub mod robot;
pub mod ros2;
pub mod validate;

pub use header::{Header, SCHEMA_VERSION, Sequencer};
pub use msg::Message;
pub use name::{BusName, NameError, NodeName};
pub use validate::ValidationError;
