//! Configuration of a simulated bus: bitrate, seed, queue sizes, load window and faults.

use serde::{Deserialize, Serialize};

/// How a node picks which of its queued frames enters the next arbitration. Real controllers
/// vary: a single FIFO (SocketCAN's default queueing discipline, most simple MCUs) or several
/// mailboxes sent lowest id first (bxCAN, MCP2515 with priorities).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TxQueuePolicy {
    /// Frames leave in the order they were queued (by queue time, then call order): a
    /// high-priority frame can wait behind a low-priority one of the same node (priority
    /// inversion, as on a real FIFO controller).
    #[default]
    Fifo,
    /// Among the node's frames queued at or before the arbitration instant, the lowest id is
    /// offered (ties: the earliest queued).
    LowestIdFirst,
}

/// Probabilities of injected faults, drawn per transmission attempt from the bus's seeded
/// generator.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Fraction of frames lost for every receiver; the transmitter believes it sent them (its
    /// counters count them as sent and the bus is occupied for the whole frame).
    pub drop_probability: f64,
    /// Fraction of transmission attempts corrupted: the attempt is cut short by an error frame
    /// and retransmitted (see [`crate::canbus`] for the timing).
    pub error_probability: f64,
}

/// Settings of a [`crate::canbus::CanBus`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BusConfig {
    /// Nominal bitrate (IRL-1: 1 Mbps).
    pub bitrate_bps: u32,
    /// Seed of the fault generator: the same seed and the same inputs give the same trace.
    pub seed: u64,
    /// Length of the sliding window of [`crate::canbus::BusStats::load_window`].
    pub load_window_ns: u64,
    /// Frames a node may have waiting to be sent; more are refused with
    /// [`crate::canbus::BusError::TxQueueFull`].
    pub tx_queue_capacity: usize,
    /// Frames a node's receive queue holds; further frames are dropped for that node and
    /// counted in [`crate::canbus::NodeStats::rx_overflows`] (like a full socket buffer).
    pub rx_queue_capacity: usize,
    /// Injected faults.
    pub faults: FaultConfig,
    /// Keep a log of [`crate::canbus::BusEvent`]s (take it with `take_events`). Off by
    /// default: a long run would otherwise grow it without bound.
    pub record_events: bool,
}

impl Default for BusConfig {
    fn default() -> Self {
        BusConfig {
            bitrate_bps: 1_000_000,
            seed: 0,
            load_window_ns: 100_000_000,
            tx_queue_capacity: 256,
            rx_queue_capacity: 4096,
            faults: FaultConfig::default(),
            record_events: false,
        }
    }
}

/// A configuration value that cannot be right.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("bus configuration field `{field}` {reason}")]
pub struct ConfigError {
    /// Dotted name of the field, e.g. `faults.drop_probability`.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

fn probability(field: &'static str, p: f64) -> Result<(), ConfigError> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            reason: format!("must be a probability in [0, 1], is {p}"),
        })
    }
}

fn nonzero(field: &'static str, v: u64) -> Result<(), ConfigError> {
    if v > 0 {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            reason: "must be > 0".into(),
        })
    }
}

impl FaultConfig {
    /// Checks that both values are probabilities.
    pub fn validate(&self) -> Result<(), ConfigError> {
        probability("faults.drop_probability", self.drop_probability)?;
        probability("faults.error_probability", self.error_probability)
    }
}

impl BusConfig {
    /// Checks every field; [`crate::canbus::CanBus::new`] calls it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        nonzero("bitrate_bps", u64::from(self.bitrate_bps))?;
        nonzero("load_window_ns", self.load_window_ns)?;
        nonzero("tx_queue_capacity", self.tx_queue_capacity as u64)?;
        nonzero("rx_queue_capacity", self.rx_queue_capacity as u64)?;
        self.faults.validate()
    }
}
