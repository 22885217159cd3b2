//! Linux SocketCAN through the `socketcan` crate's tokio socket. Only the frame conversion is
//! tested here (no vcan on the build machine); a real-bus test belongs behind a feature with
//! a script that sets up `vcan0`.

use handguide_protocol::can::{CanFrame, CanId};
use socketcan::{EmbeddedFrame, Id, StandardId};

use super::{CanBackend, CanEvent, CanIoError};

/// A SocketCAN interface (`can0`, `vcan0`).
pub struct SocketCanBackend {
    name: String,
    socket: socketcan::tokio::CanSocket,
}

impl std::fmt::Debug for SocketCanBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanBackend")
            .field("name", &self.name)
            .finish()
    }
}

impl SocketCanBackend {
    /// Opens `ifname` (non-blocking, registered with the tokio reactor).
    pub fn open(ifname: &str) -> Result<Self, CanIoError> {
        let socket = socketcan::tokio::CanSocket::open(ifname)?;
        Ok(SocketCanBackend {
            name: format!("socketcan:{ifname}"),
            socket,
        })
    }
}

/// Our frame as a SocketCAN data frame (standard id).
pub fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame, CanIoError> {
    let id = StandardId::new(frame.id().raw())
        .ok_or_else(|| CanIoError::Frame(format!("id {:#x}", frame.id().raw())))?;
    socketcan::CanFrame::new(id, frame.data())
        .ok_or_else(|| CanIoError::Frame(format!("{} data bytes", frame.data().len())))
}

/// A SocketCAN frame as an event: data frames with standard ids become [`CanFrame`]s, error
/// frames are reported, the rest is unsupported.
pub fn from_socketcan(frame: &socketcan::CanFrame) -> CanEvent {
    match frame {
        socketcan::CanFrame::Data(d) => match d.id() {
            Id::Standard(id) => match CanId::new(id.as_raw()).map(|id| CanFrame::new(id, d.data()))
            {
                Ok(Ok(f)) => CanEvent::Frame(f),
                _ => CanEvent::Unsupported("bad standard frame"),
            },
            Id::Extended(_) => CanEvent::Unsupported("extended id"),
        },
        socketcan::CanFrame::Remote(_) => CanEvent::Unsupported("remote frame"),
        socketcan::CanFrame::Error(e) => {
            let err = e.into_error();
            CanEvent::Error {
                bus_off: err
                    .causes()
                    .any(|c| matches!(c, socketcan::ErrorCause::BusOff)),
                description: err.to_string(),
            }
        }
    }
}

impl CanBackend for SocketCanBackend {
    fn name(&self) -> &str {
        &self.name
    }

    async fn send(&mut self, frames: &[CanFrame]) -> Result<(), CanIoError> {
        for f in frames {
            self.socket.write_frame(to_socketcan(f)?).await?;
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        let first = self.socket.read_frame().await?;
        let mut out = vec![from_socketcan(&first)];
        out.extend(self.try_recv()?);
        Ok(out)
    }

    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        let mut out = Vec::new();
        loop {
            match self.socket.try_read_frame() {
                Ok(f) => out.push(from_socketcan(&f)),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(out),
                Err(e) => return Err(e.into()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::ExtendedId;

    #[test]
    fn data_frames_round_trip() {
        for (id, data) in [
            (0x000u16, &[][..]),
            (0x109, &[1, 2, 3, 4, 5][..]),
            (0x7FF, &[9; 8][..]),
        ] {
            let ours = CanFrame::new(CanId::new(id).unwrap(), data).unwrap();
            let theirs = to_socketcan(&ours).unwrap();
            assert_eq!(theirs.id(), Id::Standard(StandardId::new(id).unwrap()));
            assert_eq!(from_socketcan(&theirs), CanEvent::Frame(ours));
        }
    }

    #[test]
    fn other_frames_are_not_data() {
        let ext = socketcan::CanFrame::new(ExtendedId::new(0x1234_5678).unwrap(), &[1]).unwrap();
        assert_eq!(from_socketcan(&ext), CanEvent::Unsupported("extended id"));
        let remote = socketcan::CanFrame::new_remote(StandardId::new(5).unwrap(), 2).unwrap();
        assert_eq!(
            from_socketcan(&remote),
            CanEvent::Unsupported("remote frame")
        );
        let err = socketcan::CanErrorFrame::new_error(0x40, &[0; 8]).unwrap();
        assert!(matches!(
            from_socketcan(&socketcan::CanFrame::Error(err)),
            CanEvent::Error { bus_off: true, .. }
        ));
    }
}
