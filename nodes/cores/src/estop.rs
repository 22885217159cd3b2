//! The one e-stop policy of every actuating node (arm, base): an **engage** is obeyed
//! whenever it decodes (late, repeated or out of sequence is still a stop); a **reset** must
//! pass the full receive checks (freshness against the node's clock, sequence), so a
//! recorded or delayed reset can never release a robot.

use handguide_protocol::msg::{EStop, EStopAction};

use crate::inbox::{Counters, FreshnessWindow, Inbox, decode_counted};

/// The receive side of `<ns>/estop` for one node.
#[derive(Debug, Clone)]
pub struct EStopGate {
    reset: Inbox<EStop>,
    /// Decode failures and reset refusals, by counter name (reported as `estop.*`).
    pub counters: Counters,
}

impl EStopGate {
    /// A gate whose resets must be fresh within `window`.
    pub fn new(window: FreshnessWindow) -> Self {
        EStopGate {
            reset: Inbox::new(window),
            counters: Counters::default(),
        }
    }

    /// The e-stop message to obey, if `bytes` is one (see the module docs), received at
    /// `now_ns`.
    pub fn accept(&mut self, bytes: &[u8], now_ns: u64) -> Option<EStop> {
        let e = decode_counted::<EStop>(bytes, &mut self.counters)?;
        match e.action {
            EStopAction::Engage => {
                tracing::warn!(reason = %e.reason, from = %e.header.source.as_str(), "e-stop engaged");
                Some(e)
            }
            EStopAction::Reset => match self.reset.accept(bytes, now_ns, &mut self.counters) {
                Ok(e) => {
                    tracing::info!(from = %e.header.source.as_str(), "e-stop reset");
                    Some(e)
                }
                Err(err) => {
                    tracing::warn!(error = %err, "e-stop reset refused");
                    None
                }
            },
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use handguide_protocol::msg::diag::names;
    use handguide_protocol::{Header, NodeName, codec};

    const MS: u64 = 1_000_000;

    fn estop(action: EStopAction, seq: u64, stamp_ns: u64) -> Vec<u8> {
        codec::encode(&EStop {
            header: Header::new(NodeName::new("teleop").unwrap(), seq, stamp_ns),
            action,
            reason: "test".into(),
        })
        .unwrap()
    }

    #[test]
    fn engage_is_obeyed_late_and_repeated_reset_only_when_fresh_and_new() {
        let mut g = EStopGate::new(FreshnessWindow {
            max_age_ns: 100 * MS,
            max_future_ns: 20 * MS,
        });
        let now = 10_000 * MS;
        // A 5 s old engage, twice: a stop both times.
        let old = estop(EStopAction::Engage, 0, now - 5_000 * MS);
        assert!(g.accept(&old, now).is_some());
        assert!(g.accept(&old, now).is_some());
        // A stale reset and a future one: refused.
        assert!(
            g.accept(&estop(EStopAction::Reset, 1, now - 200 * MS), now)
                .is_none()
        );
        assert!(
            g.accept(&estop(EStopAction::Reset, 2, now + 50 * MS), now)
                .is_none()
        );
        // A fresh reset: obeyed once; the same bytes again (a replay): refused.
        let fresh = estop(EStopAction::Reset, 3, now);
        assert_eq!(
            g.accept(&fresh, now).map(|e| e.action),
            Some(EStopAction::Reset)
        );
        assert!(g.accept(&fresh, now).is_none());
        // Garbage: counted, not obeyed.
        assert!(g.accept(&[0xff, 0x00], now).is_none());
        assert_eq!(g.counters.get(names::RX_STALE), 1);
        assert_eq!(g.counters.get(names::RX_FUTURE), 1);
        assert_eq!(g.counters.get(names::RX_DUPLICATE), 1);
        assert_eq!(g.counters.get(names::RX_MALFORMED), 1);
    }
}
