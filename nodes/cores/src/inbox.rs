//! Typed messages as bytes, with no transport: [`Outbox`] stamps and encodes on the way out;
//! [`Inbox`] decodes, checks freshness and sequence, and counts every refusal on the way in.
//!
//! Both sides are pure (bytes and the node's time in, bytes or a message out), so every
//! rejection path is unit-tested without a session, and the same bytes go through the same
//! checks whether a Zenoh subscriber or the in-process runner delivers them.

use std::collections::BTreeMap;
use std::marker::PhantomData;

use handguide_protocol::codec::{self, DecodeError, Freshness, SeqTracker, SeqVerdict};
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{Counter, Diagnostics, Gauge, Message};
use handguide_protocol::{NodeName, Sequencer};

/// Counters of one node, by metric name (well-known names from
/// [`names`](handguide_protocol::msg::diag::names), or node-specific dotted names).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    values: BTreeMap<String, u64>,
}

impl Counters {
    /// Adds `by` to `name`.
    pub fn add(&mut self, name: &str, by: u64) {
        // A counter seen before is bumped in place: no key allocated per count.
        let v = match self.values.get_mut(name) {
            Some(v) => v,
            None => self.values.entry(name.to_owned()).or_insert(0),
        };
        *v = v.saturating_add(by);
    }

    /// Adds one to `name`.
    pub fn incr(&mut self, name: &str) {
        self.add(name, 1);
    }

    /// The value of `name` (0 if never counted).
    pub fn get(&self, name: &str) -> u64 {
        self.values.get(name).copied().unwrap_or(0)
    }

    /// Every counter, by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, u64)> {
        self.values.iter().map(|(k, v)| (k.as_str(), *v))
    }

    /// A diagnostics message with these counters and `gauges` (non-finite gauges dropped).
    pub fn to_diagnostics(&self, uptime_s: f64, gauges: &[(&str, f64)]) -> Diagnostics {
        Diagnostics {
            header: handguide_protocol::Header::new(placeholder_name(), 0, 0),
            uptime_s: uptime_s.clamp(0.0, 1.0e10),
            counters: self
                .iter()
                .map(|(name, value)| Counter {
                    name: name.to_owned(),
                    value,
                })
                .collect(),
            gauges: gauges
                .iter()
                .filter(|(_, v)| v.is_finite())
                .map(|(name, value)| Gauge {
                    name: (*name).to_owned(),
                    value: *value,
                })
                .collect(),
        }
    }
}

/// A valid name for headers that [`Outbox::seal`] overwrites before sending.
fn placeholder_name() -> NodeName {
    // "x" is a valid node name; the Result is never an error.
    NodeName::new("x").unwrap_or_else(|_| unreachable!("\"x\" is a valid node name"))
}

/// The freshness window of a receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FreshnessWindow {
    /// Oldest stamp accepted, ns behind the receiver's clock.
    pub max_age_ns: u64,
    /// Furthest stamp accepted, ns ahead of the receiver's clock (clock offset tolerance).
    pub max_future_ns: u64,
}

/// Why a received payload was not accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// It did not decode (size, schema, shape, values).
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// Its stamp is too old or too far ahead.
    #[error(transparent)]
    Freshness(#[from] Freshness),
    /// Its sequence number was seen already (duplicate or replay).
    #[error("sequence: {0:?}")]
    Sequence(SeqVerdict),
}

impl Rejection {
    /// The diagnostics counter this refusal increments.
    pub fn counter_name(&self) -> &'static str {
        match self {
            Rejection::Decode(e) => e.counter_name(),
            Rejection::Freshness(f) => f.counter_name(),
            Rejection::Sequence(v) => v.counter().map_or(names::RX_DUPLICATE, |(n, _)| n),
        }
    }
}

/// The receive path of one key expression carrying messages of type `M`: decode (with the
/// codec's size, schema, shape and value checks), freshness against the node's clock, then
/// sequence tracking. Each outcome is counted in the [`Counters`] passed in.
#[derive(Debug, Clone)]
pub struct Inbox<M> {
    window: FreshnessWindow,
    tracker: SeqTracker,
    _msg: PhantomData<fn() -> M>,
}

impl<M: Message> Inbox<M> {
    /// An inbox with the given freshness window.
    pub fn new(window: FreshnessWindow) -> Self {
        Inbox {
            window,
            tracker: SeqTracker::default(),
            _msg: PhantomData,
        }
    }

    /// Decodes `bytes` into a message and checks it; never panics, whatever the bytes.
    pub fn accept(
        &mut self,
        bytes: &[u8],
        now_ns: u64,
        counters: &mut Counters,
    ) -> Result<M, Rejection> {
        let result = self.check(bytes, now_ns, counters);
        match &result {
            Ok(_) => counters.incr(names::RX_ACCEPTED),
            Err(r) => counters.incr(r.counter_name()),
        }
        result
    }

    fn check(
        &mut self,
        bytes: &[u8],
        now_ns: u64,
        counters: &mut Counters,
    ) -> Result<M, Rejection> {
        let msg: M = codec::decode(bytes)?;
        let h = msg.header();
        codec::freshness(
            h.stamp_ns,
            now_ns,
            self.window.max_age_ns,
            self.window.max_future_ns,
        )?;
        let verdict = self.tracker.observe(h);
        if !verdict.is_accepted() {
            return Err(Rejection::Sequence(verdict));
        }
        if let Some((name, by)) = verdict.counter() {
            counters.add(name, by);
        }
        Ok(msg)
    }
}

/// Whether something taken in at `t_ns` is at most `max_age_ns` old at `now_ns`. A `t_ns`
/// after `now_ns` means the node's clock went backward since: its age is unknown, so it is
/// not fresh (with a saturating age it would stay "fresh" until the clock caught up, and a
/// node would act on it for as long as the clock had jumped).
pub fn fresh_at(now_ns: u64, t_ns: u64, max_age_ns: u64) -> bool {
    now_ns >= t_ns && now_ns - t_ns <= max_age_ns
}

/// Decodes without freshness or sequence checks (for messages that must be obeyed even if
/// late, such as an e-stop engage), counting decode failures.
pub fn decode_counted<M: Message>(bytes: &[u8], counters: &mut Counters) -> Option<M> {
    match codec::decode::<M>(bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            counters.incr(e.counter_name());
            None
        }
    }
}

/// The sending side of one key: each [`Outbox::seal`] stamps the next header (source,
/// sequence, the node's time) and encodes. A transport (a Zenoh publisher, the in-process
/// runner) sends the bytes.
#[derive(Debug, Clone)]
pub struct Outbox<M> {
    sequencer: Sequencer,
    _msg: PhantomData<fn(M)>,
}

impl<M: Message> Outbox<M> {
    /// An outbox for messages sent by `source`, sequence numbers from 0.
    pub fn new(source: NodeName) -> Self {
        Outbox {
            sequencer: Sequencer::new(source),
            _msg: PhantomData,
        }
    }

    /// Stamps `msg` with the next header at `now_ns` and encodes it. An error is a bug in
    /// the sender (a value the codec refuses); the caller counts
    /// [`names::TX_DROPPED`].
    pub fn seal(&mut self, mut msg: M, now_ns: u64) -> Result<Vec<u8>, codec::EncodeError> {
        *msg.header_mut() = self.sequencer.next_header(now_ns);
        codec::encode(&msg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::Header;
    use handguide_protocol::msg::{CmdSource, CmdVel};

    const MS: u64 = 1_000_000;

    fn cmd(seq: u64, stamp: u64, x: f64) -> CmdVel {
        CmdVel {
            header: Header::new(NodeName::new("guide").unwrap(), seq, stamp),
            source: CmdSource::Guide,
            x_mps: x,
            y_mps: 0.0,
            yaw_radps: 0.0,
        }
    }

    fn inbox() -> Inbox<CmdVel> {
        Inbox::new(FreshnessWindow {
            max_age_ns: 100 * MS,
            max_future_ns: 20 * MS,
        })
    }

    fn raw(c: &CmdVel) -> Vec<u8> {
        // Bypass encode's validation to produce hostile payloads.
        cbor4ii_like(c)
    }

    /// CBOR of a message without validation (the codec refuses to encode NaN).
    fn cbor4ii_like(c: &CmdVel) -> Vec<u8> {
        let mut ok = c.clone();
        ok.x_mps = 0.125; // a value with an exact, findable encoding
        let bytes = codec::encode(&ok).unwrap();
        let needle = 0.125f64.to_be_bytes();
        let pos = bytes.windows(8).position(|w| w == needle).unwrap();
        let mut out = bytes.clone();
        out[pos..pos + 8].copy_from_slice(&c.x_mps.to_be_bytes());
        out
    }

    #[test]
    fn every_rejection_is_counted_by_name() {
        let mut ib = inbox();
        let mut n = Counters::default();
        let now = 1_000 * MS;
        let good = codec::encode(&cmd(0, now, 0.2)).unwrap();
        assert!(ib.accept(&good, now, &mut n).is_ok());
        // Duplicate.
        assert!(matches!(
            ib.accept(&good, now, &mut n),
            Err(Rejection::Sequence(SeqVerdict::Duplicate))
        ));
        // Garbage, empty, oversize.
        assert!(ib.accept(&[0xde, 0xad, 0xbe, 0xef], now, &mut n).is_err());
        assert!(ib.accept(&[], now, &mut n).is_err());
        let big = vec![0u8; codec::MAX_PAYLOAD_BYTES + 1];
        assert!(ib.accept(&big, now, &mut n).is_err());
        // NaN and out of range.
        assert!(
            ib.accept(&raw(&cmd(1, now, f64::NAN)), now, &mut n)
                .is_err()
        );
        assert!(ib.accept(&raw(&cmd(2, now, 50.0)), now, &mut n).is_err());
        // Stale and future.
        let stale = codec::encode(&cmd(3, now - 101 * MS, 0.2)).unwrap();
        assert!(ib.accept(&stale, now, &mut n).is_err());
        let future = codec::encode(&cmd(4, now + 21 * MS, 0.2)).unwrap();
        assert!(ib.accept(&future, now, &mut n).is_err());
        // Wrong schema.
        let mut c = cmd(5, now, 0.2);
        c.header.schema = 99;
        let bytes = cbor4ii::serde::to_vec(Vec::new(), &c).unwrap();
        assert!(matches!(
            ib.accept(&bytes, now, &mut n),
            Err(Rejection::Decode(DecodeError::UnknownSchema { found: 99 }))
        ));
        // A gap is accepted and counted.
        let next = codec::encode(&cmd(9, now, 0.2)).unwrap();
        assert!(ib.accept(&next, now, &mut n).is_ok());

        assert_eq!(n.get(names::RX_ACCEPTED), 2);
        assert_eq!(n.get(names::RX_DUPLICATE), 1);
        assert_eq!(n.get(names::RX_MALFORMED), 2);
        assert_eq!(n.get(names::RX_OVERSIZE), 1);
        assert_eq!(n.get(names::RX_INVALID), 2);
        assert_eq!(n.get(names::RX_STALE), 1);
        assert_eq!(n.get(names::RX_FUTURE), 1);
        assert_eq!(n.get(names::RX_UNKNOWN_SCHEMA), 1);
        assert_eq!(n.get(names::RX_GAP), 8);
        let d = n.to_diagnostics(1.0, &[("loop.rate_hz", 100.0), ("bad", f64::NAN)]);
        assert_eq!(d.counter(names::RX_STALE), Some(1));
        assert_eq!(d.gauges.len(), 1);
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        let mut ib = inbox();
        let mut n = Counters::default();
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for len in 0..2000usize {
            let bytes: Vec<u8> = (0..len % 97)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            let _ = ib.accept(&bytes, 0, &mut n);
        }
        assert_eq!(n.get(names::RX_ACCEPTED), 0);
    }
}
