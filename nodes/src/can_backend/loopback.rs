//! An in-process CAN "bus" between a node and a test (or an embedded device emulator).

use handguide_protocol::can::CanFrame;
use tokio::sync::mpsc;

use super::{CanBackend, CanEvent, CanIoError};

/// The node's end. Sending to a peer that is gone is not an error (frames are dropped, as on
/// a bus with nobody listening).
#[derive(Debug)]
pub struct LoopbackBackend {
    to_peer: mpsc::UnboundedSender<CanFrame>,
    from_peer: mpsc::UnboundedReceiver<CanEvent>,
}

/// The test's end: sees what the node sent, injects what devices would send.
#[derive(Debug)]
pub struct LoopbackPeer {
    /// Frames the node sent, in order.
    pub from_node: mpsc::UnboundedReceiver<CanFrame>,
    /// Events to deliver to the node.
    pub to_node: mpsc::UnboundedSender<CanEvent>,
}

impl LoopbackBackend {
    /// A connected pair.
    pub fn pair() -> (LoopbackBackend, LoopbackPeer) {
        let (to_peer, from_node) = mpsc::unbounded_channel();
        let (to_node, from_peer) = mpsc::unbounded_channel();
        (
            LoopbackBackend { to_peer, from_peer },
            LoopbackPeer { from_node, to_node },
        )
    }
}

impl CanBackend for LoopbackBackend {
    fn name(&self) -> &str {
        "loopback"
    }

    async fn send(&mut self, frames: &[CanFrame]) -> Result<(), CanIoError> {
        for f in frames {
            // A closed peer is a bus with nobody on it.
            let _ = self.to_peer.send(*f);
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        let first = self.from_peer.recv().await.ok_or(CanIoError::Closed)?;
        let mut out = vec![first];
        out.extend(self.try_recv()?);
        Ok(out)
    }

    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        let mut out = Vec::new();
        while let Ok(e) = self.from_peer.try_recv() {
            out.push(e);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::can::CanId;

    #[tokio::test]
    async fn frames_cross_both_ways() {
        let (mut node, mut peer) = LoopbackBackend::pair();
        let f = CanFrame::new(CanId::new(0x109).unwrap(), &[1, 2, 3]).unwrap();
        node.send(&[f, f]).await.unwrap();
        assert_eq!(peer.from_node.recv().await, Some(f));
        assert_eq!(peer.from_node.recv().await, Some(f));
        assert!(node.try_recv().unwrap().is_empty());
        peer.to_node.send(CanEvent::Frame(f)).unwrap();
        peer.to_node.send(CanEvent::Unsupported("remote")).unwrap();
        assert_eq!(node.recv().await.unwrap().len(), 2);
        drop(peer);
        node.send(&[f]).await.unwrap();
        assert!(matches!(node.recv().await, Err(CanIoError::Closed)));
    }
}
