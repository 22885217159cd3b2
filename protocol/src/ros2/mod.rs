//! ROS 2 interop: handguide's state as ROS 2 messages on the key expressions of rmw_zenoh
//! (ROS 2's Zenoh middleware), so a ROS 2 system sees the robot with `ros2 topic list/echo`
//! and can drive it with a `geometry_msgs/Twist`; and the same messages as MCAP `cdr`
//! channels (docs/ROS2.md). Pure: the node that puts them on Zenoh is `handguide ros2`.
//!
//! - [`types`]: the message types field by field, their RIHS01 type hashes, DDS names and
//!   `ros2msg` schema texts;
//! - [`cdr`]: plain little-endian CDR, written and read with checks;
//! - [`msgs`]: the messages as structs, with their CDR form;
//! - [`rmw`]: rmw_zenoh's key expressions, liveliness tokens, QoS strings, attachment;
//! - [`convert`]: handguide's messages to ROS 2 messages, and `cmd_vel` to a command.

pub mod cdr;
pub mod convert;
pub mod msgs;
pub mod rmw;
pub mod types;

#[cfg(test)]
mod tests;
