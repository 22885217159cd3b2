//! What the bridge does with a sample on the ROS 2 `cmd_vel` topic: pure, no I/O, so every
//! refusal is unit-tested (docs/ROS2.md, "Driving").

use handguide_protocol::msg::{CmdSource, CmdVel};
use handguide_protocol::ros2::convert;
use handguide_protocol::ros2::msgs::{RosMessage, Twist};
use handguide_protocol::ros2::rmw::Attachment;
use handguide_protocol::ros2::types;
use handguide_protocol::{NodeName, Sequencer};

/// Why a `cmd_vel` sample was not forwarded; each is counted under [`Refusal::counter`].
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// Another message type on the topic (a `TwistStamped`, say): its DDS type name.
    WrongType(String),
    /// Not a plain-CDR `geometry_msgs/Twist`.
    Malformed(String),
    /// No rmw_zenoh attachment, or not its 33 bytes (rmw_zenoh itself drops such samples).
    NoAttachment,
    /// Sent longer ago than the freshness window allows (`age_ns`), by its attachment's
    /// source time, or stamped further ahead than allowed (`age_ns` negative).
    Stale {
        /// Receive time − source time, ns.
        age_ns: i128,
    },
    /// A non-planar component, a non-finite value, a speed beyond the protocol's bounds.
    Refused(String),
}

impl Refusal {
    /// Its diagnostics counter.
    pub fn counter(&self) -> &'static str {
        match self {
            Refusal::WrongType(_) => "ros2.cmd_vel.wrong_type",
            Refusal::Malformed(_) | Refusal::NoAttachment => "ros2.cmd_vel.malformed",
            Refusal::Stale { .. } => "ros2.cmd_vel.stale",
            Refusal::Refused(_) => "ros2.cmd_vel.refused",
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::WrongType(t) => write!(f, "type {t}: only geometry_msgs/msg/Twist drives"),
            Refusal::Malformed(e) => write!(f, "not a geometry_msgs/msg/Twist: {e}"),
            Refusal::NoAttachment => f.write_str("no rmw_zenoh attachment"),
            Refusal::Stale { age_ns } => write!(
                f,
                "sent {:.1} ms {} (by its source time)",
                (*age_ns as f64).abs() * 1e-6,
                if *age_ns >= 0 { "ago" } else { "ahead" }
            ),
            Refusal::Refused(e) => f.write_str(e),
        }
    }
}

/// The freshness window of a forwarded command, by the ROS 2 sender's source time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Oldest accepted, ns (the base's own `max_age_ms`: 100 ms).
    pub max_age_ns: u64,
    /// Furthest ahead accepted, ns (the base's `max_future_ms`: 20 ms).
    pub max_future_ns: u64,
}

/// Turns `cmd_vel` samples into commands of one source with a sequence of their own.
#[derive(Debug, Clone)]
pub struct CmdForwarder {
    source: CmdSource,
    sequencer: Sequencer,
    /// `Some` on the wall clock (the ROS 2 hosts' clocks are comparable with ours); `None`
    /// on the simulator's clock, where a ROS 2 sender's wall-clock source time means
    /// nothing: the command is then stamped on arrival.
    window: Option<Window>,
}

impl CmdForwarder {
    /// A forwarder for `source`, its commands' headers from `node`.
    pub fn new(source: CmdSource, node: NodeName, window: Option<Window>) -> Self {
        CmdForwarder {
            source,
            sequencer: Sequencer::new(node),
            window,
        }
    }

    /// One sample on the `cmd_vel` topic: its key's type chunk (`geometry_msgs::msg::dds_::
    /// Twist_`), payload and attachment, received at `now_ns` on the bridge's clock. A
    /// forwarded command is stamped with its sender's source time (wall clock: a delayed
    /// command cannot extend its own life, the base judges it by when it was sent) or with
    /// `now_ns` (simulated clock), and spends the next sequence number; a refused one spends
    /// none.
    pub fn forward(
        &mut self,
        type_chunk: &str,
        payload: &[u8],
        attachment: Option<&[u8]>,
        now_ns: u64,
    ) -> Result<CmdVel, Refusal> {
        if type_chunk != types::TWIST.dds_name() {
            return Err(Refusal::WrongType(type_chunk.to_owned()));
        }
        let twist = Twist::from_cdr(payload).map_err(|e| Refusal::Malformed(e.to_string()))?;
        let attachment = attachment
            .and_then(|a| Attachment::decode(a).ok())
            .ok_or(Refusal::NoAttachment)?;
        let stamp_ns = match self.window {
            None => now_ns,
            Some(w) => {
                let age_ns = i128::from(now_ns) - i128::from(attachment.source_timestamp_ns);
                if age_ns > i128::from(w.max_age_ns) || -age_ns > i128::from(w.max_future_ns) {
                    return Err(Refusal::Stale { age_ns });
                }
                // Within the window, so non-negative and at most `now + max_future`.
                u64::try_from(attachment.source_timestamp_ns)
                    .unwrap_or(now_ns)
                    .min(now_ns)
            }
        };
        let mut next = self.sequencer.clone();
        let cmd = convert::cmd_vel(&twist, self.source, next.next_header(stamp_ns))
            .map_err(|e| Refusal::Refused(e.to_string()))?;
        self.sequencer = next;
        Ok(cmd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const NOW: u64 = 1_700_000_000_000 * MS;
    const TWIST_T: &str = "geometry_msgs::msg::dds_::Twist_";

    fn forwarder(window: bool) -> CmdForwarder {
        CmdForwarder::new(
            CmdSource::Nav,
            NodeName::new("ros2").unwrap(),
            window.then_some(Window {
                max_age_ns: 100 * MS,
                max_future_ns: 20 * MS,
            }),
        )
    }

    fn twist(x: f64, yaw: f64) -> Vec<u8> {
        let mut t = Twist::default();
        t.linear.x = x;
        t.angular.z = yaw;
        t.to_cdr()
    }

    fn sent_at(ns: u64) -> Vec<u8> {
        Attachment {
            sequence_number: 1,
            source_timestamp_ns: ns as i64,
            source_gid: [3; 16],
        }
        .encode()
        .to_vec()
    }

    #[test]
    fn a_fresh_twist_is_a_nav_command_stamped_when_it_was_sent() {
        let mut f = forwarder(true);
        let c = f
            .forward(
                TWIST_T,
                &twist(0.3, -0.2),
                Some(&sent_at(NOW - 30 * MS)),
                NOW,
            )
            .unwrap();
        assert_eq!(
            (c.x_mps, c.yaw_radps, c.source),
            (0.3, -0.2, CmdSource::Nav)
        );
        assert_eq!(c.header.stamp_ns, NOW - 30 * MS);
        // Sent slightly ahead of our clock: stamped now, not in the future.
        let c2 = f
            .forward(TWIST_T, &twist(0.1, 0.0), Some(&sent_at(NOW + 5 * MS)), NOW)
            .unwrap();
        assert_eq!(c2.header.stamp_ns, NOW);
        assert_eq!(c2.header.seq, c.header.seq + 1);
    }

    #[test]
    fn every_refusal_is_named_and_spends_no_sequence_number() {
        let mut f = forwarder(true);
        let fresh = sent_at(NOW);
        // (type chunk, payload, attachment, the counter it lands in)
        type Case = (&'static str, Vec<u8>, Option<Vec<u8>>, &'static str);
        let cases: Vec<Case> = vec![
            (
                "geometry_msgs::msg::dds_::TwistStamped_",
                twist(0.1, 0.0),
                Some(fresh.clone()),
                "ros2.cmd_vel.wrong_type",
            ),
            (
                TWIST_T,
                vec![0, 1, 0, 0, 1],
                Some(fresh.clone()),
                "ros2.cmd_vel.malformed",
            ),
            (TWIST_T, twist(0.1, 0.0), None, "ros2.cmd_vel.malformed"),
            (
                TWIST_T,
                twist(0.1, 0.0),
                Some(vec![1; 20]),
                "ros2.cmd_vel.malformed",
            ),
            (
                TWIST_T,
                twist(0.1, 0.0),
                Some(sent_at(NOW - 101 * MS)),
                "ros2.cmd_vel.stale",
            ),
            (
                TWIST_T,
                twist(0.1, 0.0),
                Some(sent_at(NOW + 21 * MS)),
                "ros2.cmd_vel.stale",
            ),
            (
                TWIST_T,
                twist(f64::NAN, 0.0),
                Some(fresh.clone()),
                "ros2.cmd_vel.refused",
            ),
            (
                TWIST_T,
                twist(40.0, 0.0),
                Some(fresh.clone()),
                "ros2.cmd_vel.refused",
            ),
        ];
        for (ty, payload, att, counter) in cases {
            let e = f.forward(ty, &payload, att.as_deref(), NOW).unwrap_err();
            assert_eq!(e.counter(), counter, "{e}");
            assert!(!e.to_string().is_empty());
        }
        let mut roll = Twist::default();
        roll.angular.x = 0.2;
        let e = f
            .forward(TWIST_T, &roll.to_cdr(), Some(&fresh), NOW)
            .unwrap_err();
        assert_eq!(e.counter(), "ros2.cmd_vel.refused");
        assert_eq!(
            f.forward(TWIST_T, &twist(0.1, 0.0), Some(&fresh), NOW)
                .unwrap()
                .header
                .seq,
            0,
            "the first command sent has the first sequence number"
        );
    }

    #[test]
    fn on_the_simulators_clock_the_senders_wall_time_is_not_judged() {
        let mut f = forwarder(false);
        let c = f
            .forward(TWIST_T, &twist(0.2, 0.0), Some(&sent_at(NOW)), 5 * MS)
            .unwrap();
        assert_eq!(c.header.stamp_ns, 5 * MS);
    }
}
