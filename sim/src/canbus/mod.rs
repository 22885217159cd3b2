//! A simulated classic CAN bus: bit timing with real stuffing, id arbitration, load
//! statistics and seeded fault injection. Pure and deterministic: no clock, no threads; the
//! caller passes time in nanoseconds and the same seed with the same inputs gives the same
//! trace.
//!
//! # Model
//!
//! * Nodes [`attach`](CanBus::attach) by name and get a [`NodeId`]. Each has a transmit queue
//!   and a receive queue. [`transmit`](CanBus::transmit) queues a frame at a time `at_ns`
//!   (which may lie in the future); [`advance_to`](CanBus::advance_to) runs the bus up to a
//!   time; [`recv`](CanBus::recv) / [`drain`](CanBus::drain) take what arrived.
//! * A frame occupies the bus for [`timing::frame_bits`] bits (its actual stuff bits, the
//!   3-bit intermission included) at the configured bitrate. Receivers get a
//!   [`StampedFrame`] stamped with the instant the frame ended on the wire (after the
//!   intermission: the earliest instant the next frame could start). The sender does not
//!   receive its own frame.
//! * Arbitration: whenever the bus is idle, every node that is not bus-off or suspended
//!   offers one frame queued at or before that instant (the head of its FIFO, or its lowest
//!   id, per [`TxQueuePolicy`]); the lowest id wins, the others wait for the next idle
//!   instant. Two nodes offering the same id is a configuration error on a real bus (both
//!   would transmit and collide in the data field): here the node attached first wins and the
//!   event is counted in [`BusStats::arbitration_ties`].
//! * Time semantics of `advance_to(t)`: every frame ending at or before `t` is delivered, and
//!   transmissions start at idle instants strictly before `t`, so frames queued at exactly
//!   `t` after the call still take part in the arbitration at `t`. A frame stamped before the
//!   bus's current time is queued at the current time (counted as a late submission).
//!
//! # Faults and fault confinement
//!
//! Each transmission attempt draws from a [`ChaCha8Rng`] owned by the bus:
//! * with [`FaultConfig::error_probability`] (or when [`inject_errors`](CanBus::inject_errors)
//!   forced it) the attempt is corrupted at a uniformly drawn bit between the start of frame
//!   and the end of frame, followed by an error frame of 14..=20 bits (6-bit error flag, up to
//!   6 bits of superposed flags, 8-bit delimiter) and the 3-bit intermission; nothing is
//!   delivered and the frame stays queued for automatic retransmission;
//! * otherwise with [`FaultConfig::drop_probability`] the frame is lost for every receiver
//!   while its sender counts it as sent.
//!
//! Error counters follow CAN fault confinement roughly: the sender's TEC rises by 8 per
//! error and falls by 1 per success; each receiver's REC rises by 1 per error frame and falls
//! by 1 per frame received. TEC or REC ≥ 128 makes a node error-passive (after each of its
//! transmissions it then waits 8 extra bit times, "suspend transmission", before it may offer
//! another frame); TEC ≥ 256 makes it bus-off: its queue is discarded, it neither sends nor
//! receives until [`reset_node`](CanBus::reset_node). Not modelled: acknowledgement errors (a
//! lone node transmits fine), bit errors from identical ids, the 128 × 11 recessive bits of
//! automatic bus-off recovery.
//!
//! # Example
//!
//! ```
//! use handguide_protocol::can::{CanFrame, CanId, timing};
//! use handguide_sim::canbus::{BusConfig, CanBus};
//!
//! let mut bus = CanBus::new(BusConfig::default()).unwrap();
//! let joint = bus.attach("joint1").unwrap();
//! let base = bus.attach("base").unwrap();
//! let frame = CanFrame::new(CanId::new(0x101).unwrap(), &[1, 2, 3, 4]).unwrap();
//! bus.transmit(joint, frame, 0).unwrap();
//! bus.advance_to(1_000_000);
//! let got = bus.recv(base).unwrap();
//! assert_eq!(got.frame, frame);
//! assert_eq!(got.end_ns, timing::bits_to_ns(timing::frame_bits(&frame), 1_000_000));
//! ```

mod config;
mod stats;
#[cfg(test)]
mod tests;

use std::collections::VecDeque;

use handguide_protocol::can::{CanFrame, CanId, timing};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use config::{BusConfig, ConfigError, FaultConfig, TxQueuePolicy};
use stats::LoadWindow;
pub use stats::{BusStats, NodeStats};

/// Bits of the intermission that follows every frame and error frame.
pub const INTERMISSION_BITS: u32 = 3;
/// Shortest error frame: 6-bit error flag and 8-bit delimiter.
pub const ERROR_FRAME_MIN_BITS: u32 = 14;
/// Longest error frame: flags of other nodes superposed for up to 6 more bits.
pub const ERROR_FRAME_MAX_BITS: u32 = 20;
/// Extra bit times an error-passive node waits after its own transmission.
pub const SUSPEND_TRANSMISSION_BITS: u32 = 8;
/// TEC or REC at which a node becomes error-passive.
pub const ERROR_PASSIVE_LIMIT: u16 = 128;
/// TEC at which a node goes bus-off.
pub const BUS_OFF_LIMIT: u16 = 256;

/// A node on a [`CanBus`], as returned by [`CanBus::attach`]. Only meaningful on the bus that
/// issued it; the index is the attach order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct NodeId(pub u32);

impl NodeId {
    fn index(self) -> usize {
        self.0 as usize
    }
}

/// A frame as a receiver got it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StampedFrame {
    /// The frame.
    pub frame: CanFrame,
    /// The node that sent it.
    pub source: NodeId,
    /// Bus time of its start of frame.
    pub start_ns: u64,
    /// Bus time at which it ended on the wire (intermission included).
    pub end_ns: u64,
}

/// CAN fault-confinement state of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorState {
    /// Normal operation.
    ErrorActive,
    /// TEC or REC ≥ 128: still sends and receives, waits after its own transmissions.
    ErrorPassive,
    /// TEC ≥ 256 or forced: sends and receives nothing until reset.
    BusOff,
}

/// Something that happened on the bus (recorded when [`BusConfig::record_events`] is set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum BusEvent {
    /// A frame completed and reached the receivers.
    Delivered {
        /// Sender.
        source: NodeId,
        /// Identifier.
        id: CanId,
        /// Start of frame.
        start_ns: u64,
        /// End on the wire.
        end_ns: u64,
        /// Bits occupied.
        bits: u32,
    },
    /// A frame completed but the fault injector dropped it for every receiver.
    Dropped {
        /// Sender.
        source: NodeId,
        /// Identifier.
        id: CanId,
        /// Start of frame.
        start_ns: u64,
        /// End on the wire.
        end_ns: u64,
        /// Bits occupied.
        bits: u32,
    },
    /// An attempt was destroyed by an error frame; the frame will be retransmitted.
    ErrorFrame {
        /// Sender of the corrupted frame.
        source: NodeId,
        /// Its identifier.
        id: CanId,
        /// Start of the attempt.
        start_ns: u64,
        /// End of the error frame's intermission.
        end_ns: u64,
        /// Bits occupied by the partial frame, the error frame and the intermission.
        bits: u32,
        /// The sender's TEC after the error.
        tec: u16,
    },
    /// A node changed fault-confinement state.
    StateChanged {
        /// The node.
        node: NodeId,
        /// Its new state.
        state: ErrorState,
        /// Bus time of the change.
        at_ns: u64,
    },
}

/// Why a bus operation was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// The id was not issued by this bus.
    #[error("no node {0:?} on this bus")]
    UnknownNode(NodeId),
    /// A node with that name is already attached.
    #[error("a node named `{0}` is already attached")]
    DuplicateName(String),
    /// The node is bus-off: it cannot send until reset.
    #[error("node `{0}` is bus-off")]
    BusOff(String),
    /// The node's transmit queue is full.
    #[error("transmit queue of node `{name}` is full ({capacity} frames)")]
    TxQueueFull {
        /// The node's name.
        name: String,
        /// The configured capacity.
        capacity: usize,
    },
}

/// A frame waiting in a node's transmit queue.
#[derive(Debug, Clone, Copy)]
struct Pending {
    frame: CanFrame,
    queued_ns: u64,
    seq: u64,
    bits: u32,
}

/// One attached node.
#[derive(Debug, Clone)]
struct Node {
    policy: TxQueuePolicy,
    /// Sorted by `(queued_ns, seq)`.
    tx: VecDeque<Pending>,
    rx: VecDeque<StampedFrame>,
    silent: bool,
    suspended_until_ns: u64,
    forced_errors: u32,
    stats: NodeStats,
}

impl Node {
    fn can_transmit(&self) -> bool {
        self.stats.state != ErrorState::BusOff
    }

    /// The frame this node offers to an arbitration at `at_ns`.
    fn offer(&self, at_ns: u64) -> Option<&Pending> {
        if !self.can_transmit() || self.suspended_until_ns > at_ns {
            return None;
        }
        match self.policy {
            TxQueuePolicy::Fifo => self.tx.front().filter(|p| p.queued_ns <= at_ns),
            TxQueuePolicy::LowestIdFirst => self
                .tx
                .iter()
                .take_while(|p| p.queued_ns <= at_ns)
                .min_by_key(|p| (p.frame.id(), p.seq)),
        }
    }

    /// The earliest instant at which this node will offer a frame.
    fn ready_at(&self) -> Option<u64> {
        if !self.can_transmit() {
            return None;
        }
        let first = self.tx.front()?.queued_ns;
        Some(first.max(self.suspended_until_ns))
    }
}

/// What will happen to the attempt on the wire, drawn when it starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Delivered,
    Dropped,
    Error,
}

/// The attempt currently on the wire.
#[derive(Debug, Clone, Copy)]
struct Occupation {
    source: usize,
    pending: Pending,
    start_ns: u64,
    end_ns: u64,
    bits: u32,
    outcome: Outcome,
}

/// Running totals of the bus.
#[derive(Debug, Clone, Copy, Default)]
struct Totals {
    frames: u64,
    bits: u64,
    error_frames: u64,
    error_bits: u64,
    frames_dropped: u64,
    arbitration_ties: u64,
    busy_ns: u64,
}

/// The simulated bus. See the [module documentation](self) for the model.
#[derive(Debug, Clone)]
pub struct CanBus {
    config: BusConfig,
    rng: ChaCha8Rng,
    nodes: Vec<Node>,
    now_ns: u64,
    idle_since_ns: u64,
    current: Option<Occupation>,
    /// True when everything due at or before `now_ns` has been run: nothing on the wire ends
    /// by then and nothing can start before it. A frame queued since is queued at `now_ns`
    /// or later, so this only goes false when a node is reset (its frames may then be ready
    /// again from before `now_ns`).
    settled: bool,
    next_seq: u64,
    totals: Totals,
    window: LoadWindow,
    events: Vec<BusEvent>,
}

impl Default for CanBus {
    /// A 1 Mbps bus without faults, seed 0.
    fn default() -> Self {
        Self::with_valid_config(BusConfig::default())
    }
}

impl CanBus {
    /// A bus with `config`, refused if a value cannot be right.
    pub fn new(config: BusConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self::with_valid_config(config))
    }

    fn with_valid_config(config: BusConfig) -> Self {
        CanBus {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            nodes: Vec::new(),
            now_ns: 0,
            idle_since_ns: 0,
            current: None,
            settled: true,
            next_seq: 0,
            totals: Totals::default(),
            window: LoadWindow::default(),
            events: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BusConfig {
        &self.config
    }

    /// Time `frame` occupies this bus when sent without error (stuffing and intermission
    /// included).
    pub fn frame_duration_ns(&self, frame: &CanFrame) -> u64 {
        timing::bits_to_ns(timing::frame_bits(frame), self.config.bitrate_bps)
    }

    /// The bus time up to which the bus has run.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }

    // ----- nodes -----------------------------------------------------------------------------

    /// Attaches a node with a FIFO transmit queue. Names must be unique on a bus.
    pub fn attach(&mut self, name: impl Into<String>) -> Result<NodeId, BusError> {
        self.attach_with(name, TxQueuePolicy::Fifo)
    }

    /// Attaches a node whose controller picks frames by `policy`.
    pub fn attach_with(
        &mut self,
        name: impl Into<String>,
        policy: TxQueuePolicy,
    ) -> Result<NodeId, BusError> {
        let name = name.into();
        if self.node_id(&name).is_some() {
            return Err(BusError::DuplicateName(name));
        }
        let id = NodeId(self.nodes.len() as u32);
        self.nodes.push(Node {
            policy,
            tx: VecDeque::new(),
            rx: VecDeque::new(),
            silent: false,
            suspended_until_ns: 0,
            forced_errors: 0,
            stats: NodeStats::new(name),
        });
        Ok(id)
    }

    /// The node attached under `name`.
    pub fn node_id(&self, name: &str) -> Option<NodeId> {
        self.nodes
            .iter()
            .position(|n| n.stats.name == name)
            .map(|i| NodeId(i as u32))
    }

    /// The name `node` attached with.
    pub fn node_name(&self, node: NodeId) -> Option<&str> {
        self.nodes.get(node.index()).map(|n| n.stats.name.as_str())
    }

    /// Every attached node, in attach order.
    pub fn node_ids(&self) -> impl Iterator<Item = NodeId> + '_ {
        (0..self.nodes.len()).map(|i| NodeId(i as u32))
    }

    fn node(&self, node: NodeId) -> Result<&Node, BusError> {
        self.nodes
            .get(node.index())
            .ok_or(BusError::UnknownNode(node))
    }

    fn node_mut(&mut self, node: NodeId) -> Result<&mut Node, BusError> {
        self.nodes
            .get_mut(node.index())
            .ok_or(BusError::UnknownNode(node))
    }

    // ----- traffic ---------------------------------------------------------------------------

    /// Queues `frame` for transmission by `node` from bus time `at_ns` on. A silent node
    /// accepts and swallows it. Refused if the node is bus-off or its queue is full.
    pub fn transmit(&mut self, node: NodeId, frame: CanFrame, at_ns: u64) -> Result<(), BusError> {
        let now = self.now_ns;
        let capacity = self.config.tx_queue_capacity;
        let seq = self.next_seq;
        let n = self.node_mut(node)?;
        if !n.can_transmit() {
            return Err(BusError::BusOff(n.stats.name.clone()));
        }
        if n.silent {
            n.stats.frames_suppressed += 1;
            return Ok(());
        }
        if n.tx.len() >= capacity {
            return Err(BusError::TxQueueFull {
                name: n.stats.name.clone(),
                capacity,
            });
        }
        if at_ns < now {
            n.stats.late_submissions += 1;
        }
        let queued_ns = at_ns.max(now);
        let pos = n.tx.partition_point(|p| p.queued_ns <= queued_ns);
        n.tx.insert(
            pos,
            Pending {
                frame,
                queued_ns,
                seq,
                bits: timing::frame_bits(&frame),
            },
        );
        self.next_seq += 1;
        Ok(())
    }

    /// Takes the oldest frame `node` has received (`None` if none, or if the id is unknown).
    pub fn recv(&mut self, node: NodeId) -> Option<StampedFrame> {
        self.nodes.get_mut(node.index())?.rx.pop_front()
    }

    /// Takes every frame `node` has received, oldest first.
    pub fn drain(&mut self, node: NodeId) -> Vec<StampedFrame> {
        self.nodes
            .get_mut(node.index())
            .map(|n| n.rx.drain(..).collect())
            .unwrap_or_default()
    }

    /// Frames waiting in `node`'s transmit queue (the one on the wire included).
    pub fn tx_pending(&self, node: NodeId) -> usize {
        self.nodes.get(node.index()).map_or(0, |n| n.tx.len())
    }

    /// Frames waiting in `node`'s receive queue.
    pub fn rx_pending(&self, node: NodeId) -> usize {
        self.nodes.get(node.index()).map_or(0, |n| n.rx.len())
    }

    // ----- running ---------------------------------------------------------------------------

    /// Runs the bus up to `t_ns`: delivers every frame ending at or before it and starts
    /// transmissions at idle instants strictly before it. Going backwards does nothing.
    pub fn advance_to(&mut self, t_ns: u64) {
        // Every emulator runs the bus to the same instant before it polls: after the first,
        // there is nothing left to run (docs/PERFORMANCE.md, "Four more cuts that keep every
        // result").
        if self.settled && t_ns <= self.now_ns {
            debug_assert!(self.current.is_none_or(|occ| occ.end_ns > self.now_ns));
            debug_assert!(
                self.current.is_some() || self.next_arbitration_ns().is_none_or(|s| s >= t_ns)
            );
            return;
        }
        loop {
            if let Some(occ) = self.current {
                if occ.end_ns > t_ns {
                    break;
                }
                self.current = None;
                self.idle_since_ns = occ.end_ns;
                self.complete(occ);
                continue;
            }
            match self.next_arbitration_ns() {
                Some(s) if s < t_ns => self.start_transmission(s),
                _ => break,
            }
        }
        if t_ns >= self.now_ns {
            self.settled = true;
        }
        self.now_ns = self.now_ns.max(t_ns);
        self.window
            .prune(self.now_ns.saturating_sub(self.config.load_window_ns));
    }

    /// Bus time of the next thing that will happen with the frames queued so far: the end of
    /// the attempt on the wire, or the start of the next one. `None` when nothing is queued.
    pub fn next_event_ns(&self) -> Option<u64> {
        match &self.current {
            Some(occ) => Some(occ.end_ns),
            None => self.next_arbitration_ns(),
        }
    }

    /// Runs the bus to the end of the next attempt on the wire and returns that time, or
    /// `None` (without moving) when nothing is queued.
    pub fn step(&mut self) -> Option<u64> {
        let end = match &self.current {
            Some(occ) => occ.end_ns,
            None => {
                let start = self.next_arbitration_ns()?;
                // Start it now (a frame queued later at the same instant can no longer join).
                self.advance_to(start + 1);
                self.current.map_or(start, |occ| occ.end_ns)
            }
        };
        self.advance_to(end);
        Some(end)
    }

    /// The next idle instant at which some node offers a frame.
    fn next_arbitration_ns(&self) -> Option<u64> {
        let ready = self.nodes.iter().filter_map(Node::ready_at).min()?;
        Some(ready.max(self.idle_since_ns))
    }

    /// Arbitrates at `at_ns` (the bus is idle) and puts the winner on the wire.
    fn start_transmission(&mut self, at_ns: u64) {
        // One pass: the lowest identifier wins, the node attached first among equals (a
        // tie is counted when another node offers the winning identifier too).
        let mut winner: Option<(usize, &Pending)> = None;
        let mut tie = false;
        for (i, node) in self.nodes.iter().enumerate() {
            let Some(p) = node.offer(at_ns) else {
                continue;
            };
            match winner {
                Some((_, w)) if p.frame.id() > w.frame.id() => {}
                Some((_, w)) if p.frame.id() == w.frame.id() => tie = true,
                _ => {
                    winner = Some((i, p));
                    tie = false;
                }
            }
        }
        let Some((source, &pending)) = winner else {
            return;
        };
        if tie {
            self.totals.arbitration_ties += 1;
        }
        let outcome = self.draw_outcome(source);
        let bits = match outcome {
            Outcome::Error => self.draw_error_bits(pending.bits),
            Outcome::Delivered | Outcome::Dropped => pending.bits,
        };
        self.current = Some(Occupation {
            source,
            pending,
            start_ns: at_ns,
            end_ns: at_ns + timing::bits_to_ns(bits, self.config.bitrate_bps),
            bits,
            outcome,
        });
    }

    /// Draws the fate of an attempt by `source`. Both uniforms are always drawn so the
    /// sequence does not depend on which faults are enabled.
    fn draw_outcome(&mut self, source: usize) -> Outcome {
        let u_error: f64 = self.rng.random();
        let u_drop: f64 = self.rng.random();
        let node = &mut self.nodes[source];
        if node.forced_errors > 0 {
            node.forced_errors -= 1;
            Outcome::Error
        } else if u_error < self.config.faults.error_probability {
            Outcome::Error
        } else if u_drop < self.config.faults.drop_probability {
            Outcome::Dropped
        } else {
            Outcome::Delivered
        }
    }

    /// Bits a corrupted attempt of a `frame_bits`-bit frame occupies: the frame up to a
    /// uniformly drawn bit (start of frame to the last bit of end of frame), the error frame,
    /// the intermission.
    fn draw_error_bits(&mut self, frame_bits: u32) -> u32 {
        let last_bit = frame_bits - INTERMISSION_BITS;
        let partial = self.rng.random_range(1..=last_bit);
        let flag = self
            .rng
            .random_range(ERROR_FRAME_MIN_BITS..=ERROR_FRAME_MAX_BITS);
        partial + flag + INTERMISSION_BITS
    }

    /// Books a finished attempt.
    fn complete(&mut self, occ: Occupation) {
        let duration = occ.end_ns - occ.start_ns;
        self.totals.busy_ns += duration;
        self.window.push(occ.start_ns, occ.end_ns);
        match occ.outcome {
            Outcome::Delivered | Outcome::Dropped => self.complete_frame(occ),
            Outcome::Error => self.complete_error(occ),
        }
        if self.nodes[occ.source].stats.state == ErrorState::ErrorPassive {
            self.nodes[occ.source].suspended_until_ns =
                occ.end_ns + timing::bits_to_ns(SUSPEND_TRANSMISSION_BITS, self.config.bitrate_bps);
        }
    }

    fn complete_frame(&mut self, occ: Occupation) {
        let delivered = occ.outcome == Outcome::Delivered;
        let latency = occ.end_ns - occ.pending.queued_ns;
        let src = &mut self.nodes[occ.source];
        src.tx.retain(|p| p.seq != occ.pending.seq);
        src.stats.frames_sent += 1;
        src.stats.bits_sent += u64::from(occ.bits);
        src.stats.max_queue_latency_ns = src.stats.max_queue_latency_ns.max(latency);
        src.stats.total_queue_latency_ns += latency;
        src.stats.tec = src.stats.tec.saturating_sub(1);
        self.totals.frames += 1;
        self.totals.bits += u64::from(occ.bits);
        let id = occ.pending.frame.id();
        let (start_ns, end_ns, bits, source) = (
            occ.start_ns,
            occ.end_ns,
            occ.bits,
            NodeId(occ.source as u32),
        );
        if delivered {
            self.deliver(occ);
            self.record(BusEvent::Delivered {
                source,
                id,
                start_ns,
                end_ns,
                bits,
            });
        } else {
            self.nodes[occ.source].stats.frames_dropped += 1;
            self.totals.frames_dropped += 1;
            self.record(BusEvent::Dropped {
                source,
                id,
                start_ns,
                end_ns,
                bits,
            });
        }
        self.update_state(occ.source, occ.end_ns);
    }

    fn deliver(&mut self, occ: Occupation) {
        let stamped = StampedFrame {
            frame: occ.pending.frame,
            source: NodeId(occ.source as u32),
            start_ns: occ.start_ns,
            end_ns: occ.end_ns,
        };
        let capacity = self.config.rx_queue_capacity;
        for i in 0..self.nodes.len() {
            let n = &mut self.nodes[i];
            if i == occ.source || !n.can_transmit() {
                continue;
            }
            n.stats.rec = n.stats.rec.saturating_sub(1);
            if n.rx.len() >= capacity {
                n.stats.rx_overflows += 1;
            } else {
                n.rx.push_back(stamped);
                n.stats.frames_received += 1;
            }
            self.update_state(i, occ.end_ns);
        }
    }

    fn complete_error(&mut self, occ: Occupation) {
        self.totals.error_frames += 1;
        self.totals.error_bits += u64::from(occ.bits);
        let src = &mut self.nodes[occ.source];
        src.stats.tx_errors += 1;
        src.stats.tec = src.stats.tec.saturating_add(8);
        let tec = src.stats.tec;
        self.record(BusEvent::ErrorFrame {
            source: NodeId(occ.source as u32),
            id: occ.pending.frame.id(),
            start_ns: occ.start_ns,
            end_ns: occ.end_ns,
            bits: occ.bits,
            tec,
        });
        for i in 0..self.nodes.len() {
            if i != occ.source && self.nodes[i].can_transmit() {
                let rec = &mut self.nodes[i].stats.rec;
                *rec = rec.saturating_add(1).min(255);
                self.update_state(i, occ.end_ns);
            }
        }
        self.update_state(occ.source, occ.end_ns);
    }

    /// Re-derives a node's fault-confinement state from its counters (bus-off is left only
    /// by a reset).
    fn update_state(&mut self, index: usize, at_ns: u64) {
        let stats = &self.nodes[index].stats;
        let state = if stats.state == ErrorState::BusOff || stats.tec >= BUS_OFF_LIMIT {
            ErrorState::BusOff
        } else if stats.tec >= ERROR_PASSIVE_LIMIT || stats.rec >= ERROR_PASSIVE_LIMIT {
            ErrorState::ErrorPassive
        } else {
            ErrorState::ErrorActive
        };
        self.set_state(index, state, at_ns);
    }

    fn set_state(&mut self, index: usize, state: ErrorState, at_ns: u64) {
        let node = &mut self.nodes[index];
        if node.stats.state == state {
            return;
        }
        node.stats.state = state;
        if state == ErrorState::BusOff {
            node.stats.bus_off_count += 1;
            node.stats.frames_discarded += node.tx.len() as u64;
            node.tx.clear();
            node.forced_errors = 0;
        }
        self.record(BusEvent::StateChanged {
            node: NodeId(index as u32),
            state,
            at_ns,
        });
    }

    fn record(&mut self, event: BusEvent) {
        if self.config.record_events {
            self.events.push(event);
        }
    }

    // ----- faults ----------------------------------------------------------------------------

    /// Replaces the fault probabilities (from the next attempt on).
    pub fn set_faults(&mut self, faults: FaultConfig) -> Result<(), ConfigError> {
        faults.validate()?;
        self.config.faults = faults;
        Ok(())
    }

    /// Makes the next `count` transmission attempts of `node` fail with an error frame.
    pub fn inject_errors(&mut self, node: NodeId, count: u32) -> Result<(), BusError> {
        self.node_mut(node)?.forced_errors += count;
        Ok(())
    }

    /// Puts `node` bus-off now: its queue is discarded and it neither sends nor receives
    /// until [`reset_node`](Self::reset_node). A frame it has on the wire still completes.
    pub fn force_bus_off(&mut self, node: NodeId) -> Result<(), BusError> {
        self.node(node)?;
        let at = self.now_ns;
        self.set_state(node.index(), ErrorState::BusOff, at);
        Ok(())
    }

    /// Brings `node` back error-active with zeroed counters (what a controller restart or
    /// bus-off recovery does).
    pub fn reset_node(&mut self, node: NodeId) -> Result<(), BusError> {
        let n = self.node_mut(node)?;
        n.stats.tec = 0;
        n.stats.rec = 0;
        n.suspended_until_ns = 0;
        // Its queued frames may now be ready from before `now_ns`.
        self.settled = false;
        let at = self.now_ns;
        self.set_state(node.index(), ErrorState::ErrorActive, at);
        Ok(())
    }

    /// Makes `node` silent (attached and receiving, but every frame it is asked to send is
    /// swallowed: a dead module's transmitter) or talkative again. Frames already queued are
    /// discarded when it falls silent.
    pub fn set_silent(&mut self, node: NodeId, silent: bool) -> Result<(), BusError> {
        let n = self.node_mut(node)?;
        if silent && !n.silent {
            n.stats.frames_suppressed += n.tx.len() as u64;
            n.tx.clear();
        }
        n.silent = silent;
        Ok(())
    }

    /// Fault-confinement state of `node`.
    pub fn error_state(&self, node: NodeId) -> Result<ErrorState, BusError> {
        Ok(self.node(node)?.stats.state)
    }

    // ----- statistics ------------------------------------------------------------------------

    /// Counters of `node`.
    pub fn node_stats(&self, node: NodeId) -> Result<&NodeStats, BusError> {
        Ok(&self.node(node)?.stats)
    }

    /// A snapshot of the bus's counters and loads at [`now_ns`](Self::now_ns).
    pub fn stats(&self) -> BusStats {
        let now = self.now_ns;
        let in_progress = self
            .current
            .filter(|occ| occ.start_ns < now)
            .map(|occ| (occ.start_ns, occ.end_ns.min(now)));
        let busy_ns = self.totals.busy_ns + in_progress.map_or(0, |(s, e)| e - s);
        let from = now.saturating_sub(self.config.load_window_ns);
        let window_busy = self.window.busy_in(from, now, in_progress);
        BusStats {
            now_ns: now,
            bitrate_bps: self.config.bitrate_bps,
            frames: self.totals.frames,
            bits: self.totals.bits,
            error_frames: self.totals.error_frames,
            error_bits: self.totals.error_bits,
            frames_dropped: self.totals.frames_dropped,
            arbitration_ties: self.totals.arbitration_ties,
            busy_ns,
            load_run: ratio(busy_ns, now),
            load_window: ratio(window_busy, now - from),
            max_queue_latency_ns: self
                .nodes
                .iter()
                .map(|n| n.stats.max_queue_latency_ns)
                .max()
                .unwrap_or(0),
            nodes: self.nodes.iter().map(|n| n.stats.clone()).collect(),
        }
    }

    /// Takes the recorded events (empty unless [`BusConfig::record_events`] is set).
    pub fn take_events(&mut self) -> Vec<BusEvent> {
        std::mem::take(&mut self.events)
    }
}

fn ratio(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}
