//! The simulated CAN bus, tunnelled over Zenoh: frames to the devices go out as
//! [`CanFrames`] batches on `<ns>/sim/can/<bus>/to_devices`; what the devices send arrives on
//! `<ns>/sim/can/<bus>/from_devices`. One `send` call is one batch.
//!
//! A batch is handed to the node once the node's clock has reached the batch's stamp (the
//! simulated time at which the simulator put it): in lockstep the simulator may run ahead
//! of a node that promised it would not send before its next exchange
//! (`SimTickDone::sim_quiet_through_ns`), and the node must still read at each step what the
//! bus delivered by then, no more (docs/NODES.md, "Lockstep simulation"). On wall time
//! every stamp is long past, and batches are handed over as they come.

use std::sync::Arc;

use handguide_protocol::can::CanFrame;
use handguide_protocol::keys::{CanDirection, KeySpace};
use handguide_protocol::msg::{CanFrames, StampedCanFrame};
use handguide_protocol::{BusName, Header, NodeName};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use super::{CanBackend, CanEvent, CanIoError};
use crate::clock::Clock;
use crate::io::{Counters, Publisher, decode_counted};

/// A node's end of a simulated bus.
pub struct SimZenohCanBackend {
    name: String,
    bus: BusName,
    publisher: Publisher<CanFrames>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    clock: Arc<dyn Clock>,
    /// Tunnel payloads that did not decode, by counter name.
    pub counters: Counters,
    /// When the last batch from the devices arrived (monotonic), for the silence warning.
    last_rx: Option<std::time::Instant>,
    /// The sender's stamp of the last batch that decoded, to tell, after a silence, whether
    /// the devices stopped sending (their stamps jump too) or the tunnel held their batches
    /// back (consecutive stamps arriving late, in a burst).
    last_sent_ns: Option<u64>,
    /// Frames received but stamped after the node's clock, with their batch's stamp, oldest
    /// first.
    early: std::collections::VecDeque<(u64, CanFrame)>,
}

/// A gap between two batches from the simulated devices longer than this is logged: the
/// devices send at least every 5 ms, so such a gap is the tunnel (or the simulator) stalling.
const TUNNEL_GAP_WARNING: std::time::Duration = std::time::Duration::from_millis(100);

impl std::fmt::Debug for SimZenohCanBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimZenohCanBackend")
            .field("name", &self.name)
            .finish()
    }
}

impl SimZenohCanBackend {
    /// Declares the tunnel's publisher and subscriber for `bus`, sending as `source`.
    pub async fn open(
        session: &zenoh::Session,
        keys: &KeySpace,
        bus: BusName,
        source: NodeName,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, CanIoError> {
        let z = |e: zenoh::Error| CanIoError::Zenoh(e.to_string());
        let publisher =
            Publisher::declare(session, keys.can_bus(&bus, CanDirection::ToDevices), source)
                .await
                .map_err(z)?;
        let subscriber = session
            .declare_subscriber(keys.can_bus(&bus, CanDirection::FromDevices))
            .await
            .map_err(z)?;
        Ok(SimZenohCanBackend {
            name: format!("sim:{}", bus.as_str()),
            bus,
            publisher,
            subscriber,
            clock,
            counters: Counters::default(),
            last_rx: None,
            last_sent_ns: None,
            early: std::collections::VecDeque::new(),
        })
    }

    /// Unpacks one batch into the frames waiting for the node's clock; returns the silence
    /// before it when that was longer than the warning threshold, with how far the
    /// sender's stamps moved over it.
    fn unpack(&mut self, sample: &Sample) -> Option<Silence> {
        let now = std::time::Instant::now();
        let gap = self
            .last_rx
            .map(|t| now - t)
            .filter(|gap| *gap > TUNNEL_GAP_WARNING);
        self.last_rx = Some(now);
        let bytes = sample.payload().to_bytes();
        let mut sent_gap_ns = None;
        if let Some(batch) = decode_counted::<CanFrames>(&bytes, &mut self.counters) {
            let sent = batch.header.stamp_ns;
            sent_gap_ns = self.last_sent_ns.map(|last| sent.saturating_sub(last));
            self.last_sent_ns = Some(sent);
            if batch.bus == self.bus {
                self.early
                    .extend(batch.frames.into_iter().map(|f| (sent, f.frame)));
            } else {
                self.counters.incr("can.rx_wrong_bus");
            }
        }
        gap.map(|gap| Silence { gap, sent_gap_ns })
    }

    /// Logs a silence of the tunnel: how long, how far the sender's clock moved meanwhile, and
    /// how many batches then arrived at once (a burst of consecutive stamps: they were held
    /// back on the way; one batch whose stamp jumped as far: the sender was silent).
    fn warn_silence(&self, silence: Silence, burst: usize) {
        tracing::warn!(
            bus = self.bus.as_str(),
            gap_ms = silence.gap.as_millis() as u64,
            sender_gap_ms = silence.sent_gap_ns.map(|ns| ns / 1_000_000),
            burst,
            "simulated CAN tunnel was silent"
        );
    }
}

/// A silence of the tunnel longer than [`TUNNEL_GAP_WARNING`].
#[derive(Debug, Clone, Copy)]
struct Silence {
    gap: std::time::Duration,
    sent_gap_ns: Option<u64>,
}

impl CanBackend for SimZenohCanBackend {
    fn name(&self) -> &str {
        &self.name
    }

    async fn send(&mut self, frames: &[CanFrame]) -> Result<(), CanIoError> {
        let now = self.clock.now_ns();
        let batch = CanFrames {
            header: Header::new(self.publisher_source(), 0, now),
            bus: self.bus.clone(),
            frames: frames
                .iter()
                .map(|f| StampedCanFrame {
                    stamp_ns: now,
                    frame: *f,
                })
                .collect(),
        };
        self.publisher
            .put(batch, now)
            .await
            .map_err(|e| CanIoError::Zenoh(e.to_string()))
    }

    async fn recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        loop {
            let sample = self
                .subscriber
                .recv_async()
                .await
                .map_err(|_| CanIoError::Closed)?;
            let mut out = Vec::new();
            let silence = self.unpack(&sample);
            let more = self.drain(&mut out)?;
            if let Some(silence) = silence {
                self.warn_silence(silence, 1 + more);
            }
            if !out.is_empty() {
                return Ok(out);
            }
        }
    }

    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        let mut out = Vec::new();
        self.drain(&mut out)?;
        Ok(out)
    }

    fn counters(&self) -> Option<&Counters> {
        Some(&self.counters)
    }
}

impl SimZenohCanBackend {
    /// Unpacks every batch already queued, then hands over in `out` the frames stamped at
    /// or before the node's clock; returns how many batches there were. A silence ending in
    /// them is logged with the number of batches that came after it in the same drain.
    fn drain(&mut self, out: &mut Vec<CanEvent>) -> Result<usize, CanIoError> {
        let mut n = 0;
        let mut silence = None;
        while let Some(sample) = self.subscriber.try_recv().map_err(|_| CanIoError::Closed)? {
            n += 1;
            if let Some(s) = self.unpack(&sample) {
                silence = Some((s, n));
            }
        }
        if let Some((s, at)) = silence {
            self.warn_silence(s, 1 + n - at);
        }
        let now = self.clock.now_ns();
        while let Some((stamp, frame)) = self.early.front().copied() {
            if stamp > now {
                break;
            }
            self.early.pop_front();
            out.push(CanEvent::Frame(frame));
        }
        Ok(n)
    }

    fn publisher_source(&self) -> NodeName {
        // The publisher overwrites the header; any valid name will do here.
        NodeName::new("x").unwrap_or_else(|_| unreachable!("\"x\" is a valid node name"))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::clock::ManualClock;
    use handguide_protocol::can::{DeviceFrame, JointFeedback, NodeId};

    const MS: u64 = 1_000_000;

    fn frame(n: u8) -> CanFrame {
        JointFeedback {
            position_rad: 0.0,
            velocity_radps: 0.0,
            torque_nm: 0.0,
            status: Default::default(),
        }
        .encode(NodeId::new(n).unwrap())
        .unwrap()
    }

    /// The simulator ran ahead (lockstep, on the arm's promise): batches stamped 1, 2 and
    /// 3 ms are all in the tunnel while the node is still at its 1 ms step. Each step gets
    /// what was stamped by its time, in order, and nothing is lost.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_batch_waits_until_the_nodes_clock_reaches_its_stamp() {
        let session = zenoh::open(crate::zenoh_config::loopback_config(None, &[]).unwrap())
            .await
            .unwrap();
        let keys = KeySpace::new("hg-tunnel-test").unwrap();
        let bus = BusName::new("torso").unwrap();
        let clock = ManualClock::at(MS);
        let mut can = SimZenohCanBackend::open(
            &session,
            &keys,
            bus.clone(),
            NodeName::new("arm").unwrap(),
            Arc::new(clock.clone()),
        )
        .await
        .unwrap();
        let sim = NodeName::new("sim").unwrap();
        let mut devices = Publisher::<CanFrames>::declare(
            &session,
            keys.can_bus(&bus, CanDirection::FromDevices),
            sim.clone(),
        )
        .await
        .unwrap();
        for (k, n) in [(1u64, 1u8), (2, 2), (3, 3)] {
            let batch = CanFrames {
                header: Header::new(sim.clone(), 0, k * MS),
                bus: bus.clone(),
                frames: vec![StampedCanFrame {
                    stamp_ns: k * MS,
                    frame: frame(n),
                }],
            };
            devices.put(batch, k * MS).await.unwrap();
        }
        // Everything has arrived once the 3 ms batch is in (one publisher, in order).
        let mut got = Vec::new();
        for _ in 0..200 {
            got.extend(can.try_recv().unwrap());
            if can.early.iter().any(|(s, _)| *s == 3 * MS) {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
        let frames = |events: &[CanEvent]| -> Vec<CanFrame> {
            events
                .iter()
                .map(|e| match e {
                    CanEvent::Frame(f) => *f,
                    _ => panic!("not a frame"),
                })
                .collect()
        };
        assert_eq!(
            frames(&got),
            [frame(1)],
            "the 1 ms step reads the 1 ms batch only"
        );
        clock.advance(MS);
        assert_eq!(frames(&can.try_recv().unwrap()), [frame(2)]);
        assert!(can.try_recv().unwrap().is_empty(), "nothing twice");
        clock.advance(5 * MS);
        assert_eq!(frames(&can.try_recv().unwrap()), [frame(3)]);
        assert!(can.early.is_empty());
        session.close().await.unwrap();
    }
}
