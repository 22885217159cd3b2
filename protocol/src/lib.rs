//! # handguide-protocol
//!
//! The single source of truth for everything handguide puts on a wire: Zenoh message types
//! and their CBOR codec, key expressions, CAN frame layouts, and the robot description that
//! gives them meaning. Pure data and validation: no Zenoh, no tokio, no sockets.

pub mod can;
pub mod robot;
