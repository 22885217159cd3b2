//! Where a node's CAN frames go: the robot's SocketCAN interface, the simulated bus tunnelled
//! over Zenoh, an in-process bus of ideal wheel modules, or an in-process loopback for
//! tests. The node logic never knows which; the node config picks one with a string
//! (`socketcan:can0`, `sim:base`, `ideal`, `loopback`).

mod ideal;
mod loopback;
mod sim_zenoh;
mod socketcan;

use std::future::Future;
use std::str::FromStr;

use handguide_protocol::BusName;
use handguide_protocol::can::CanFrame;

pub use ideal::{IdealWheelsBackend, ideal_wheel_replies};
pub use loopback::{LoopbackBackend, LoopbackPeer};
pub use sim_zenoh::SimZenohCanBackend;
pub use socketcan::{SocketCanBackend, from_socketcan, to_socketcan};

pub use handguide_cores::can::CanEvent;

/// A failure of the backend itself (not of one frame).
#[derive(Debug, thiserror::Error)]
pub enum CanIoError {
    /// The socket failed.
    #[error("CAN I/O: {0}")]
    Io(#[from] std::io::Error),
    /// Zenoh failed (simulated bus).
    #[error("simulated CAN bus over zenoh: {0}")]
    Zenoh(String),
    /// The other end is gone.
    #[error("CAN backend closed")]
    Closed,
    /// A frame could not be converted for this backend.
    #[error("CAN frame refused by the backend: {0}")]
    Frame(String),
}

/// A CAN bus as seen by a node.
pub trait CanBackend: Send {
    /// Human name (`socketcan:can0`), for logs.
    fn name(&self) -> &str;

    /// Sends `frames`, in order.
    fn send(&mut self, frames: &[CanFrame]) -> impl Future<Output = Result<(), CanIoError>> + Send;

    /// Waits for at least one event, then returns every event already there.
    fn recv(&mut self) -> impl Future<Output = Result<Vec<CanEvent>, CanIoError>> + Send;

    /// Every event already there, without waiting (possibly none).
    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError>;

    /// The backend's own counters (payloads of a tunnel that did not decode), if it keeps
    /// any; the nodes report them as `can.tunnel.<name>` ([`with_backend_counters`]).
    fn counters(&self) -> Option<&crate::io::Counters> {
        None
    }
}

/// `node` (a node core's counters) plus `can`'s own, each prefixed `can.tunnel.`: what a node
/// publishes in its diagnostics, so that junk on a CAN tunnel key is counted too.
pub fn with_backend_counters(
    mut node: crate::io::Counters,
    can: &impl CanBackend,
) -> crate::io::Counters {
    if let Some(c) = can.counters() {
        for (name, v) in c.iter() {
            node.add(&format!("can.tunnel.{name}"), v);
        }
    }
    node
}

/// Which backend a node config asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanBackendSpec {
    /// `socketcan:<ifname>`: a Linux SocketCAN interface.
    SocketCan(String),
    /// `sim:<bus>`: the simulated bus `<bus>` over Zenoh (`<ns>/sim/can/<bus>/...`).
    Sim(BusName),
    /// `ideal`: an in-process bus of ideal wheel modules (they answer every wheel command
    /// with feedback measuring exactly what it asked; base node only).
    Ideal,
    /// `loopback`: an in-process bus with nothing on it (tests supply the peer).
    Loopback,
}

/// A backend string that is not one of the forms above.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CAN backend {0:?}: expected `socketcan:<ifname>`, `sim:<bus>`, `ideal` or `loopback`")]
pub struct BadCanSpec(pub String);

impl FromStr for CanBackendSpec {
    type Err = BadCanSpec;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || BadCanSpec(s.to_owned());
        match s.split_once(':') {
            None if s == "loopback" => Ok(CanBackendSpec::Loopback),
            None if s == "ideal" => Ok(CanBackendSpec::Ideal),
            Some(("socketcan", ifname))
                if !ifname.is_empty()
                    && ifname.len() < 16
                    && ifname
                        .bytes()
                        .all(|b| b.is_ascii_alphanumeric() || b == b'_') =>
            {
                Ok(CanBackendSpec::SocketCan(ifname.to_owned()))
            }
            Some(("sim", bus)) => BusName::new(bus)
                .map(CanBackendSpec::Sim)
                .map_err(|_| bad()),
            _ => Err(bad()),
        }
    }
}

impl std::fmt::Display for CanBackendSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CanBackendSpec::SocketCan(i) => write!(f, "socketcan:{i}"),
            CanBackendSpec::Sim(b) => write!(f, "sim:{}", b.as_str()),
            CanBackendSpec::Loopback => f.write_str("loopback"),
            CanBackendSpec::Ideal => f.write_str("ideal"),
        }
    }
}

/// Any backend, chosen at run time (static dispatch over the four kinds).
#[derive(Debug)]
pub enum AnyCanBackend {
    /// Real bus.
    SocketCan(SocketCanBackend),
    /// Simulated bus over Zenoh (boxed: it is much larger than the others).
    Sim(Box<SimZenohCanBackend>),
    /// In-process loopback.
    Loopback(LoopbackBackend),
    /// In-process ideal wheel modules.
    Ideal(IdealWheelsBackend),
}

impl CanBackend for AnyCanBackend {
    fn name(&self) -> &str {
        match self {
            AnyCanBackend::SocketCan(b) => b.name(),
            AnyCanBackend::Sim(b) => b.name(),
            AnyCanBackend::Loopback(b) => b.name(),
            AnyCanBackend::Ideal(b) => b.name(),
        }
    }

    async fn send(&mut self, frames: &[CanFrame]) -> Result<(), CanIoError> {
        match self {
            AnyCanBackend::SocketCan(b) => b.send(frames).await,
            AnyCanBackend::Sim(b) => b.send(frames).await,
            AnyCanBackend::Loopback(b) => b.send(frames).await,
            AnyCanBackend::Ideal(b) => b.send(frames).await,
        }
    }

    async fn recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        match self {
            AnyCanBackend::SocketCan(b) => b.recv().await,
            AnyCanBackend::Sim(b) => b.recv().await,
            AnyCanBackend::Loopback(b) => b.recv().await,
            AnyCanBackend::Ideal(b) => b.recv().await,
        }
    }

    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        match self {
            AnyCanBackend::SocketCan(b) => b.try_recv(),
            AnyCanBackend::Sim(b) => b.try_recv(),
            AnyCanBackend::Loopback(b) => b.try_recv(),
            AnyCanBackend::Ideal(b) => b.try_recv(),
        }
    }

    fn counters(&self) -> Option<&crate::io::Counters> {
        match self {
            AnyCanBackend::SocketCan(b) => b.counters(),
            AnyCanBackend::Sim(b) => b.counters(),
            AnyCanBackend::Loopback(b) => b.counters(),
            AnyCanBackend::Ideal(b) => b.counters(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_print() {
        for s in [
            "socketcan:can0",
            "sim:base",
            "loopback",
            "ideal",
            "socketcan:vcan_1",
        ] {
            assert_eq!(s.parse::<CanBackendSpec>().unwrap().to_string(), s);
        }
        for bad in [
            "",
            "can0",
            "socketcan:",
            "sim:",
            "sim:a/b",
            "tcp:x",
            "loopback:x",
            "socketcan:averyveryverylongname",
        ] {
            assert!(bad.parse::<CanBackendSpec>().is_err(), "{bad}");
        }
    }
}
