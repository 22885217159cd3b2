//! # handguide-sim
//!
//! The deterministic simulator: it plays IRL-1's hardware (CAN devices, arm and base physics)
//! and the people around it, so the node cores run against it unchanged: in process
//! ([`runner`]) or as the real nodes over Zenoh (the `handguide` crate's sim node).

pub mod arm_plant;
pub mod base_plant;
pub mod canbus;
pub mod clock;
pub mod devices;
pub mod hardware;
pub mod people;
pub mod runner;
pub mod scenario;
pub mod smoothness;
pub mod study;
pub mod summary;
pub mod world;
