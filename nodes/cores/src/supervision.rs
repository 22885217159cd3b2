//! The host side of heartbeat supervision: which devices have fallen silent.
//!
//! Pure (no bus, no clock): feed it the frames a host receives with their receive time and
//! poll it with the host's time. It depends only on the protocol crate, so the hosts' nodes
//! can use it as it is.

use handguide_protocol::can::heartbeat::{HEARTBEAT_TIMEOUT_NS, Heartbeat};
use handguide_protocol::can::id::split_id;
use handguide_protocol::can::{CanFrame, DeviceFrame, FunctionCode, NodeId};

/// Consecutive heartbeats with an unchanged counter after which a device is reported hung
/// (its CAN controller still sends, its firmware does not run).
pub const HUNG_AFTER_REPEATS: u32 = 3;

/// What the monitor knows about one device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceHealth {
    /// The device.
    pub node: NodeId,
    /// Receive time of its last heartbeat.
    pub last_heartbeat_ns: Option<u64>,
    /// Its last heartbeat.
    pub last: Option<Heartbeat>,
    /// Declared silent at the last poll (and not heard since).
    pub silent: bool,
    /// Its counter has not moved for [`HUNG_AFTER_REPEATS`] heartbeats.
    pub hung: bool,
    /// Consecutive heartbeats that repeated the previous counter.
    pub repeats: u32,
    /// Times it was declared silent.
    pub lost_count: u64,
}

/// A change the monitor noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MonitorEvent {
    /// No heartbeat for longer than the timeout.
    Lost {
        /// The device.
        node: NodeId,
        /// Its last heartbeat's receive time (`None`: never heard).
        last_heartbeat_ns: Option<u64>,
        /// Poll time at which the silence was noticed.
        at_ns: u64,
    },
    /// A lost device's heartbeat is back.
    Recovered {
        /// The device.
        node: NodeId,
        /// Receive time of the heartbeat.
        at_ns: u64,
    },
    /// The device's heartbeat counter is stuck.
    Hung {
        /// The device.
        node: NodeId,
        /// Receive time of the heartbeat that made it [`HUNG_AFTER_REPEATS`].
        at_ns: u64,
    },
}

/// Tracks the heartbeats of a fixed set of devices and reports each one silent for more than
/// the timeout (by default `HEARTBEAT_TIMEOUT_NS`, 300 ms: three heartbeat periods).
///
/// ```
/// use handguide_protocol::can::{DeviceFrame, Heartbeat, NodeId};
/// use handguide_cores::supervision::{HostMonitor, MonitorEvent};
///
/// let node = NodeId::new(3).unwrap();
/// let mut monitor = HostMonitor::new([node], 0);
/// monitor.observe(&Heartbeat::default().encode(node).unwrap(), 100_000_000);
/// assert!(monitor.poll(400_000_000).is_empty()); // exactly 300 ms: not yet
/// assert!(matches!(monitor.poll(400_000_001)[..], [MonitorEvent::Lost { .. }]));
/// ```
#[derive(Debug, Clone)]
pub struct HostMonitor {
    timeout_ns: u64,
    start_ns: u64,
    devices: Vec<DeviceHealth>,
    events: Vec<MonitorEvent>,
    invalid_heartbeats: u64,
    lost_total: u64,
}

impl HostMonitor {
    /// Watches `devices` from `start_ns` on (a device never heard is lost once the timeout
    /// has passed since then), with the protocol's 300 ms timeout.
    pub fn new(devices: impl IntoIterator<Item = NodeId>, start_ns: u64) -> Self {
        Self::with_timeout(devices, start_ns, HEARTBEAT_TIMEOUT_NS)
    }

    /// As [`new`](Self::new) with another timeout.
    pub fn with_timeout(
        devices: impl IntoIterator<Item = NodeId>,
        start_ns: u64,
        timeout_ns: u64,
    ) -> Self {
        let mut nodes: Vec<NodeId> = devices.into_iter().collect();
        nodes.sort();
        nodes.dedup();
        HostMonitor {
            timeout_ns,
            start_ns,
            devices: nodes
                .into_iter()
                .map(|node| DeviceHealth {
                    node,
                    last_heartbeat_ns: None,
                    last: None,
                    silent: false,
                    hung: false,
                    repeats: 0,
                    lost_count: 0,
                })
                .collect(),
            events: Vec::new(),
            invalid_heartbeats: 0,
            lost_total: 0,
        }
    }

    /// Looks at a frame the host received at `at_ns`; true if it was a heartbeat of a watched
    /// device. Malformed heartbeats of watched devices are counted, not believed.
    pub fn observe(&mut self, frame: &CanFrame, at_ns: u64) -> bool {
        let (function, node) = split_id(frame.id());
        if function != FunctionCode::Heartbeat as u8 || !self.watches_raw(node) {
            return false;
        }
        match Heartbeat::decode(frame) {
            Ok((node, hb)) => {
                self.on_heartbeat(node, hb, at_ns);
                true
            }
            Err(_) => {
                self.invalid_heartbeats += 1;
                false
            }
        }
    }

    fn watches_raw(&self, node: u8) -> bool {
        self.devices.iter().any(|d| d.node.get() == node)
    }

    /// Records a decoded heartbeat of `node` received at `at_ns` (ignored if not watched).
    pub fn on_heartbeat(&mut self, node: NodeId, hb: Heartbeat, at_ns: u64) {
        let Some(d) = self.devices.iter_mut().find(|d| d.node == node) else {
            return;
        };
        if d.silent {
            d.silent = false;
            self.events.push(MonitorEvent::Recovered { node, at_ns });
        }
        match d.last {
            Some(prev) if prev.counter == hb.counter => {
                d.repeats += 1;
                if d.repeats >= HUNG_AFTER_REPEATS && !d.hung {
                    d.hung = true;
                    self.events.push(MonitorEvent::Hung { node, at_ns });
                }
            }
            _ => {
                d.repeats = 0;
                d.hung = false;
            }
        }
        d.last = Some(hb);
        d.last_heartbeat_ns = Some(at_ns);
    }

    /// Declares silent every device not heard for more than the timeout at `now_ns`, and
    /// returns what changed since the last poll (losses, recoveries, hangs) in order.
    pub fn poll(&mut self, now_ns: u64) -> Vec<MonitorEvent> {
        let (timeout, start) = (self.timeout_ns, self.start_ns);
        for d in &mut self.devices {
            let since = d.last_heartbeat_ns.unwrap_or(start);
            if !d.silent && now_ns.saturating_sub(since) > timeout {
                d.silent = true;
                d.lost_count += 1;
                self.lost_total += 1;
                self.events.push(MonitorEvent::Lost {
                    node: d.node,
                    last_heartbeat_ns: d.last_heartbeat_ns,
                    at_ns: now_ns,
                });
            }
        }
        std::mem::take(&mut self.events)
    }

    /// Whether `node` is silent at `now_ns` (without recording anything); false if not
    /// watched.
    pub fn is_silent(&self, node: NodeId, now_ns: u64) -> bool {
        self.devices.iter().any(|d| {
            d.node == node
                && now_ns.saturating_sub(d.last_heartbeat_ns.unwrap_or(self.start_ns))
                    > self.timeout_ns
        })
    }

    /// The devices silent at `now_ns`.
    pub fn silent_nodes(&self, now_ns: u64) -> Vec<NodeId> {
        self.devices
            .iter()
            .map(|d| d.node)
            .filter(|&n| self.is_silent(n, now_ns))
            .collect()
    }

    /// What is known about `node`.
    pub fn health(&self, node: NodeId) -> Option<&DeviceHealth> {
        self.devices.iter().find(|d| d.node == node)
    }

    /// Every watched device, by node id.
    pub fn devices(&self) -> &[DeviceHealth] {
        &self.devices
    }

    /// Losses declared so far, all devices (the hosts' `can.device_silent` counter).
    pub fn lost_total(&self) -> u64 {
        self.lost_total
    }

    /// Malformed heartbeats from watched devices.
    pub fn invalid_heartbeats(&self) -> u64 {
        self.invalid_heartbeats
    }

    /// The silence timeout, ns.
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }
}
