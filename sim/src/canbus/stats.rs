//! Counters of a simulated bus and of each node, and the sliding-window load meter.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::ErrorState;

/// Counters of one attached node. Snapshots are cheap to clone and serialise (for the
/// `diag` topic).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeStats {
    /// The name the node attached with.
    pub name: String,
    /// Frames that completed on the wire (dropped ones included: the sender cannot tell).
    pub frames_sent: u64,
    /// Bits of those frames (stuffing and intermission included).
    pub bits_sent: u64,
    /// Frames delivered into this node's receive queue.
    pub frames_received: u64,
    /// Frames lost because this node's receive queue was full.
    pub rx_overflows: u64,
    /// This node's transmission attempts destroyed by an error frame.
    pub tx_errors: u64,
    /// Frames this node sent that the fault injector then dropped for all receivers.
    pub frames_dropped: u64,
    /// Queued frames thrown away when the node went bus-off.
    pub frames_discarded: u64,
    /// Frames accepted and swallowed while the node was silent.
    pub frames_suppressed: u64,
    /// Frames stamped earlier than the bus's current time, queued at the current time instead.
    pub late_submissions: u64,
    /// Largest time from queueing to the end of the frame on the wire.
    pub max_queue_latency_ns: u64,
    /// Sum of those latencies (divide by `frames_sent` for the mean).
    pub total_queue_latency_ns: u64,
    /// Times the node entered bus-off.
    pub bus_off_count: u64,
    /// Transmit error counter (CAN fault confinement).
    pub tec: u16,
    /// Receive error counter.
    pub rec: u16,
    /// Fault-confinement state.
    pub state: ErrorState,
}

impl NodeStats {
    pub(super) fn new(name: String) -> Self {
        NodeStats {
            name,
            frames_sent: 0,
            bits_sent: 0,
            frames_received: 0,
            rx_overflows: 0,
            tx_errors: 0,
            frames_dropped: 0,
            frames_discarded: 0,
            frames_suppressed: 0,
            late_submissions: 0,
            max_queue_latency_ns: 0,
            total_queue_latency_ns: 0,
            bus_off_count: 0,
            tec: 0,
            rec: 0,
            state: ErrorState::ErrorActive,
        }
    }
}

/// A snapshot of the whole bus at [`BusStats::now_ns`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BusStats {
    /// Bus time of the snapshot.
    pub now_ns: u64,
    /// Bitrate the figures refer to.
    pub bitrate_bps: u32,
    /// Frames that completed on the wire (dropped ones included).
    pub frames: u64,
    /// Bits of those frames.
    pub bits: u64,
    /// Error frames (corrupted attempts).
    pub error_frames: u64,
    /// Bits the corrupted attempts and their error frames occupied.
    pub error_bits: u64,
    /// Frames the fault injector dropped.
    pub frames_dropped: u64,
    /// Arbitrations where two nodes offered the same id (impossible on a correct bus; the
    /// node attached first won).
    pub arbitration_ties: u64,
    /// Time the bus was not idle since time 0, up to `now_ns` (a frame in progress counts
    /// up to `now_ns`).
    pub busy_ns: u64,
    /// `busy_ns / now_ns`: load over the whole run.
    pub load_run: f64,
    /// Busy fraction of the last `load_window_ns` (or of the run so far if shorter).
    pub load_window: f64,
    /// Largest queue-to-end-of-frame latency over all nodes.
    pub max_queue_latency_ns: u64,
    /// Per-node counters, in attach order ([`super::NodeId`] index).
    pub nodes: Vec<NodeStats>,
}

/// Busy intervals of the last window, for the sliding load figure.
#[derive(Debug, Clone, Default)]
pub(super) struct LoadWindow {
    intervals: VecDeque<(u64, u64)>,
}

impl LoadWindow {
    /// Records that the bus was busy over `[start, end)`.
    pub(super) fn push(&mut self, start: u64, end: u64) {
        self.intervals.push_back((start, end));
    }

    /// Forgets intervals that ended before `horizon`.
    pub(super) fn prune(&mut self, horizon: u64) {
        while self
            .intervals
            .front()
            .is_some_and(|&(_, end)| end <= horizon)
        {
            self.intervals.pop_front();
        }
    }

    /// Busy time inside `[from, to)`, counting `extra` (a frame in progress) too.
    pub(super) fn busy_in(&self, from: u64, to: u64, extra: Option<(u64, u64)>) -> u64 {
        self.intervals
            .iter()
            .copied()
            .chain(extra)
            .map(|(s, e)| e.min(to).saturating_sub(s.max(from)))
            .sum()
    }
}
