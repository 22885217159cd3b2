//! `<ns>/diag/<node>`: counters and gauges a node publishes about itself (about 1 Hz).
//!
//! Names are dotted lower-case words (`rx.stale`). The well-known ones are in [`names`];
//! a node may add its own, and may qualify a well-known name with a topic in front
//! (`joint_state.rx.stale`, `cmd_vel.latency_p99_s`) when it tracks several.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::header::Header;
use crate::validate::{ValidationError, check, check_dotted_name, check_len, invalid};

/// Well-known metric names. Counters count since the node started; gauges are the latest
/// value over the reporting window. Units are in the names.
pub mod names {
    /// Counter: payloads larger than the codec's size limit, dropped unparsed.
    pub const RX_OVERSIZE: &str = "rx.oversize";
    /// Counter: payloads with another schema version.
    pub const RX_UNKNOWN_SCHEMA: &str = "rx.unknown_schema";
    /// Counter: payloads that are not a well-formed message.
    pub const RX_MALFORMED: &str = "rx.malformed";
    /// Counter: well-formed messages with non-finite or out-of-range values.
    pub const RX_INVALID: &str = "rx.invalid";
    /// Counter: messages older than the receiver accepts.
    pub const RX_STALE: &str = "rx.stale";
    /// Counter: messages stamped further in the future than the receiver accepts.
    pub const RX_FUTURE: &str = "rx.future";
    /// Counter: messages whose sequence number was already seen (duplicates, replays).
    pub const RX_DUPLICATE: &str = "rx.duplicate";
    /// Counter: messages missed, from gaps in sequence numbers.
    pub const RX_GAP: &str = "rx.gap";
    /// Counter: messages received and accepted.
    pub const RX_ACCEPTED: &str = "rx.accepted";
    /// Counter: messages the node could not send (queue full, encoder refusal).
    pub const TX_DROPPED: &str = "tx.dropped";
    /// Counter: control periods that overran their deadline.
    pub const LOOP_MISSED_PERIODS: &str = "loop.missed_periods";
    /// Counter: command watchdog expiries (base stopped for lack of fresh commands).
    pub const WATCHDOG_TRIPS: &str = "watchdog.trips";
    /// Counter: reorientation stops of the base.
    pub const REORIENTATION_STOPS: &str = "base.reorientation_stops";
    /// Counter: CAN frames sent.
    pub const CAN_TX_FRAMES: &str = "can.tx_frames";
    /// Counter: CAN frames received.
    pub const CAN_RX_FRAMES: &str = "can.rx_frames";
    /// Counter: CAN frames received that did not decode (wrong length, reserved bits, ...).
    pub const CAN_RX_INVALID: &str = "can.rx_invalid";
    /// Counter: CAN error frames seen.
    pub const CAN_ERROR_FRAMES: &str = "can.error_frames";
    /// Counter: bus-off events.
    pub const CAN_BUS_OFF: &str = "can.bus_off";
    /// Counter: CAN devices declared silent (no heartbeat within the timeout).
    pub const CAN_DEVICE_SILENT: &str = "can.device_silent";
    /// Counter: commands refused before reaching CAN (non-finite or out of range).
    pub const CAN_TX_REFUSED: &str = "can.tx_refused";

    /// Gauge: achieved control-loop rate, Hz.
    pub const LOOP_RATE_HZ: &str = "loop.rate_hz";
    /// Gauge: 99th-percentile control-loop period jitter (|actual − nominal period|), s.
    pub const LOOP_JITTER_P99_S: &str = "loop.jitter_p99_s";
    /// Gauge: the longest run of missed control periods (one late step) in the window.
    pub const LOOP_MAX_MISSED_RUN: &str = "loop.max_missed_run";
    /// Gauge: receive rate of the node's main input, Hz.
    pub const RX_RATE_HZ: &str = "rx.rate_hz";
    /// Gauge: median age of received messages at arrival (receiver clock − stamp), s.
    pub const LATENCY_P50_S: &str = "latency_p50_s";
    /// Gauge: 99th-percentile age of received messages at arrival, s.
    pub const LATENCY_P99_S: &str = "latency_p99_s";
    /// Gauge: CAN bus load over the window, fraction of the bit time (0 to 1).
    pub const CAN_BUS_LOAD: &str = "can.bus_load";
    /// Gauge: simulation real-time factor (simulated s per wall s).
    pub const SIM_REAL_TIME_FACTOR: &str = "sim.real_time_factor";
}

/// A monotonic count.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Counter {
    /// Metric name (dotted words of `[a-z0-9_]`, at most 64 bytes).
    pub name: String,
    /// Count since the node started.
    pub value: u64,
}

/// A sampled value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Gauge {
    /// Metric name (dotted words of `[a-z0-9_]`, at most 64 bytes), unit in the name.
    pub name: String,
    /// The value, in the unit its name gives. Finite.
    pub value: f64,
}

/// A node's self-report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Diagnostics {
    /// Envelope.
    pub header: Header,
    /// Time since the node started, s.
    pub uptime_s: f64,
    /// Counters, names unique.
    pub counters: Vec<Counter>,
    /// Gauges, names unique.
    pub gauges: Vec<Gauge>,
}

impl Diagnostics {
    /// The counter called `name`, if present.
    pub fn counter(&self, name: &str) -> Option<u64> {
        self.counters
            .iter()
            .find(|c| c.name == name)
            .map(|c| c.value)
    }

    /// The gauge called `name`, if present.
    pub fn gauge(&self, name: &str) -> Option<f64> {
        self.gauges.iter().find(|g| g.name == name).map(|g| g.value)
    }
}

fn check_names<'a>(
    field: &str,
    names: impl ExactSizeIterator<Item = &'a str>,
) -> Result<(), ValidationError> {
    check_len(field, names.len(), 0, bounds::MAX_METRICS)?;
    let mut seen = BTreeSet::new();
    for (i, name) in names.enumerate() {
        let path = format!("{field}[{i}].name");
        check_dotted_name(&path, name, bounds::MAX_DOTTED_NAME_BYTES)?;
        if !seen.insert(name) {
            return Err(invalid(path, format!("{name:?} appears twice")));
        }
    }
    Ok(())
}

impl Message for Diagnostics {
    const KIND: &'static str = "diagnostics";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check("uptime_s", self.uptime_s, bounds::UPTIME_S)?;
        check_names("counters", self.counters.iter().map(|c| c.name.as_str()))?;
        check_names("gauges", self.gauges.iter().map(|g| g.name.as_str()))?;
        for (i, g) in self.gauges.iter().enumerate() {
            check(&format!("gauges[{i}].value"), g.value, bounds::FINITE)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::name::NodeName;

    fn diag() -> Diagnostics {
        Diagnostics {
            header: Header::new(NodeName::new("base").unwrap(), 0, 0),
            uptime_s: 1.0,
            counters: vec![Counter {
                name: names::RX_STALE.into(),
                value: 3,
            }],
            gauges: vec![Gauge {
                name: names::CAN_BUS_LOAD.into(),
                value: 0.55,
            }],
        }
    }

    #[test]
    fn well_known_names_are_valid() {
        for n in [
            names::RX_OVERSIZE,
            names::RX_UNKNOWN_SCHEMA,
            names::RX_MALFORMED,
            names::RX_INVALID,
            names::RX_STALE,
            names::RX_FUTURE,
            names::RX_DUPLICATE,
            names::RX_GAP,
            names::RX_ACCEPTED,
            names::TX_DROPPED,
            names::LOOP_MISSED_PERIODS,
            names::WATCHDOG_TRIPS,
            names::REORIENTATION_STOPS,
            names::CAN_TX_FRAMES,
            names::CAN_RX_FRAMES,
            names::CAN_RX_INVALID,
            names::CAN_ERROR_FRAMES,
            names::CAN_BUS_OFF,
            names::CAN_DEVICE_SILENT,
            names::CAN_TX_REFUSED,
            names::LOOP_RATE_HZ,
            names::LOOP_JITTER_P99_S,
            names::LOOP_MAX_MISSED_RUN,
            names::RX_RATE_HZ,
            names::LATENCY_P50_S,
            names::LATENCY_P99_S,
            names::CAN_BUS_LOAD,
            names::SIM_REAL_TIME_FACTOR,
        ] {
            assert!(
                check_dotted_name("n", n, bounds::MAX_DOTTED_NAME_BYTES).is_ok(),
                "{n}"
            );
        }
    }

    #[test]
    fn lookup_and_duplicates() {
        let mut d = diag();
        assert_eq!(d.counter(names::RX_STALE), Some(3));
        assert_eq!(d.gauge(names::CAN_BUS_LOAD), Some(0.55));
        assert!(d.validate().is_ok());
        d.counters.push(d.counters[0].clone());
        assert!(matches!(
            d.validate(),
            Err(ValidationError::Invalid { field, .. }) if field == "counters[1].name"
        ));
    }
}
