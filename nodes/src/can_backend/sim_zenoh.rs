//! The simulated CAN bus, tunnelled over Zenoh: frames to the devices go out as
//! [`CanFrames`] batches on `<ns>/sim/can/<bus>/to_devices`; what the devices send arrives on
//! `<ns>/sim/can/<bus>/from_devices`. One `send` call is one batch.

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
        })
    }

    fn unpack(&mut self, sample: &Sample, out: &mut Vec<CanEvent>) {
        let now = std::time::Instant::now();
        if let Some(gap) = self.last_rx.map(|t| now - t)
            && gap > TUNNEL_GAP_WARNING
        {
            tracing::warn!(
                bus = self.bus.as_str(),
                gap_ms = gap.as_millis() as u64,
                "simulated CAN tunnel was silent"
            );
        }
        self.last_rx = Some(now);
        let bytes = sample.payload().to_bytes();
        if let Some(batch) = decode_counted::<CanFrames>(&bytes, &mut self.counters) {
            if batch.bus == self.bus {
                out.extend(batch.frames.into_iter().map(|f| CanEvent::Frame(f.frame)));
            } else {
                self.counters.incr("can.rx_wrong_bus");
            }
        }
    }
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
            self.unpack(&sample, &mut out);
            out.extend(self.try_recv()?);
            if !out.is_empty() {
                return Ok(out);
            }
        }
    }

    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        let mut out = Vec::new();
        while let Some(sample) = self.subscriber.try_recv().map_err(|_| CanIoError::Closed)? {
            self.unpack(&sample, &mut out);
        }
        Ok(out)
    }
}

impl SimZenohCanBackend {
    fn publisher_source(&self) -> NodeName {
        // The publisher overwrites the header; any valid name will do here.
        NodeName::new("x").unwrap_or_else(|_| unreachable!("\"x\" is a valid node name"))
    }
}
