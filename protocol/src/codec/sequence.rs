//! Duplicate, replay and gap detection from header sequence numbers.
//!
//! Keep one [`SeqTracker`] per subscribed key expression: each publisher numbers its own
//! messages from 0 (see [`Header::seq`](crate::Header)), and the tracker follows each source
//! on that key separately. Pure bookkeeping, no clock and no I/O.

use std::collections::HashMap;

use crate::header::Header;
use crate::msg::diag::names;
use crate::name::NodeName;

/// What one message's sequence number says about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The first message seen from this source. Accept.
    First,
    /// The next number in order. Accept.
    Next,
    /// Newer, but `missed` messages in between never arrived. Accept (and count the gap).
    Gap {
        /// How many numbers were skipped.
        missed: u64,
    },
    /// A number not above the last one but with a later stamp: the source restarted and
    /// counts from 0 again. Accept; tracking starts over.
    Restarted,
    /// The same number as the last accepted message. Reject.
    Duplicate,
    /// An older number with a stamp no later than the last one: a replay or a message
    /// overtaken by a newer one. Reject.
    Replay,
}

impl SeqVerdict {
    /// Whether the message should be processed.
    pub fn is_accepted(self) -> bool {
        matches!(
            self,
            SeqVerdict::First | SeqVerdict::Next | SeqVerdict::Gap { .. } | SeqVerdict::Restarted
        )
    }

    /// The diagnostics counter this verdict feeds, if any, and by how much.
    pub fn counter(self) -> Option<(&'static str, u64)> {
        match self {
            SeqVerdict::Duplicate | SeqVerdict::Replay => Some((names::RX_DUPLICATE, 1)),
            SeqVerdict::Gap { missed } => Some((names::RX_GAP, missed)),
            SeqVerdict::First | SeqVerdict::Next | SeqVerdict::Restarted => None,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct SourceState {
    last_seq: u64,
    last_stamp_ns: u64,
    last_use: u64,
}

/// Per-source sequence state, bounded to a fixed number of sources (the least recently seen
/// is forgotten when a new one arrives and the table is full).
#[derive(Debug, Clone)]
pub struct SeqTracker {
    sources: HashMap<NodeName, SourceState>,
    capacity: usize,
    uses: u64,
}

impl Default for SeqTracker {
    fn default() -> Self {
        Self::new(Self::DEFAULT_CAPACITY)
    }
}

impl SeqTracker {
    /// Sources tracked by [`SeqTracker::default`].
    pub const DEFAULT_CAPACITY: usize = 64;

    /// A tracker that remembers at most `capacity` sources (at least one).
    pub fn new(capacity: usize) -> Self {
        SeqTracker {
            sources: HashMap::new(),
            capacity: capacity.max(1),
            uses: 0,
        }
    }

    /// Classifies the message with `header` and, if accepted, records it as the latest from
    /// its source.
    pub fn observe(&mut self, header: &Header) -> SeqVerdict {
        self.uses += 1;
        let (seq, stamp) = (header.seq, header.stamp_ns);
        let fresh = SourceState {
            last_seq: seq,
            last_stamp_ns: stamp,
            last_use: self.uses,
        };
        let Some(state) = self.sources.get_mut(&header.source) else {
            self.make_room();
            self.sources.insert(header.source.clone(), fresh);
            return SeqVerdict::First;
        };
        let verdict = if seq > state.last_seq {
            match seq - state.last_seq - 1 {
                0 => SeqVerdict::Next,
                missed => SeqVerdict::Gap { missed },
            }
        } else if stamp > state.last_stamp_ns {
            SeqVerdict::Restarted
        } else if seq == state.last_seq {
            SeqVerdict::Duplicate
        } else {
            SeqVerdict::Replay
        };
        if verdict.is_accepted() {
            *state = fresh;
        } else {
            state.last_use = self.uses;
        }
        verdict
    }

    /// Forgets a source (for example when its liveliness token disappears).
    pub fn forget(&mut self, source: &NodeName) {
        self.sources.remove(source);
    }

    /// Number of sources tracked.
    pub fn len(&self) -> usize {
        self.sources.len()
    }

    /// Whether no source is tracked.
    pub fn is_empty(&self) -> bool {
        self.sources.is_empty()
    }

    fn make_room(&mut self) {
        if self.sources.len() < self.capacity {
            return;
        }
        let oldest = self
            .sources
            .iter()
            .min_by_key(|(_, s)| s.last_use)
            .map(|(name, _)| name.clone());
        if let Some(name) = oldest {
            self.sources.remove(&name);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(src: &str, seq: u64, stamp: u64) -> Header {
        Header::new(NodeName::new(src).unwrap(), seq, stamp)
    }

    #[test]
    fn in_order_gap_duplicate_replay() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(&h("a", 5, 50)), SeqVerdict::First);
        assert_eq!(t.observe(&h("a", 6, 60)), SeqVerdict::Next);
        assert_eq!(t.observe(&h("a", 6, 60)), SeqVerdict::Duplicate);
        assert_eq!(t.observe(&h("a", 9, 90)), SeqVerdict::Gap { missed: 2 });
        assert_eq!(t.observe(&h("a", 7, 70)), SeqVerdict::Replay);
        assert_eq!(t.observe(&h("a", 10, 100)), SeqVerdict::Next);
        assert!(!SeqVerdict::Replay.is_accepted());
        assert!(!SeqVerdict::Duplicate.is_accepted());
        assert!(SeqVerdict::Gap { missed: 1 }.is_accepted());
        assert_eq!(SeqVerdict::Gap { missed: 2 }.counter(), Some(("rx.gap", 2)));
        assert_eq!(SeqVerdict::Replay.counter(), Some(("rx.duplicate", 1)));
        assert_eq!(SeqVerdict::Next.counter(), None);
    }

    #[test]
    fn restart_is_recognised_by_a_later_stamp() {
        let mut t = SeqTracker::default();
        t.observe(&h("a", 100, 1000));
        assert_eq!(t.observe(&h("a", 0, 2000)), SeqVerdict::Restarted);
        assert_eq!(t.observe(&h("a", 1, 2010)), SeqVerdict::Next);
        // An old message from before the restart is now a replay.
        assert_eq!(t.observe(&h("a", 0, 900)), SeqVerdict::Replay);
    }

    #[test]
    fn sources_are_independent() {
        let mut t = SeqTracker::default();
        t.observe(&h("a", 1, 10));
        assert_eq!(t.observe(&h("b", 1, 10)), SeqVerdict::First);
        assert_eq!(t.observe(&h("a", 2, 20)), SeqVerdict::Next);
        t.forget(&NodeName::new("a").unwrap());
        assert_eq!(t.observe(&h("a", 3, 30)), SeqVerdict::First);
    }

    #[test]
    fn capacity_evicts_the_least_recently_seen() {
        let mut t = SeqTracker::new(2);
        t.observe(&h("a", 0, 0));
        t.observe(&h("b", 0, 0));
        t.observe(&h("a", 1, 1));
        t.observe(&h("c", 0, 0)); // evicts b
        assert_eq!(t.len(), 2);
        assert_eq!(t.observe(&h("a", 2, 2)), SeqVerdict::Next);
        assert_eq!(t.observe(&h("b", 1, 1)), SeqVerdict::First);
    }

    #[test]
    fn seq_at_u64_max_does_not_overflow() {
        let mut t = SeqTracker::default();
        t.observe(&h("a", 0, 0));
        assert_eq!(
            t.observe(&h("a", u64::MAX, 1)),
            SeqVerdict::Gap {
                missed: u64::MAX - 1
            }
        );
    }
}
