//! `ideal`: an in-process bus whose wheel modules follow every command exactly. For running a
//! base node with no robot and no simulator (the networked tests' base host, a bench): the
//! base hears every wheel it drives, as on the robot, so its supervision (a module never
//! heard is missing, a silent one latches a stop) is the same code path as on the robot.
//!
//! Each wheel command frame is answered at once by the addressed module with a feedback frame
//! that measures exactly what was commanded (steer angle; speed, or zero when the command
//! disables the power stages) and an `Operational` heartbeat. Nothing else is answered, and
//! nothing is sent unprompted: a node that stops commanding stops hearing its modules.

use tokio::sync::mpsc;

use super::{CanBackend, CanEvent, CanIoError, LoopbackBackend, LoopbackPeer};
use handguide_protocol::can::{
    AnyFrame, CanFrame, DeviceFrame, DeviceStatus, Heartbeat, NodeState, WheelFeedback, decode_any,
};

/// The replies of ideal wheel modules to the frames a host sent, in order.
pub fn ideal_wheel_replies(sent: &[CanFrame]) -> Vec<CanFrame> {
    let mut out = Vec::new();
    for f in sent {
        let Ok(AnyFrame::WheelCommand(node, cmd)) = decode_any(f) else {
            continue;
        };
        let fb = WheelFeedback {
            steer_rad: cmd.steer_rad,
            drive_mps: if cmd.enable { cmd.drive_mps } else { 0.0 },
            steer_torque_nm: 0.0,
            status: DeviceStatus {
                enabled: cmd.enable,
                ..DeviceStatus::default()
            },
        };
        let hb = Heartbeat {
            state: NodeState::Operational,
            ..Heartbeat::default()
        };
        // (A real module's heartbeat counter advances; the base does not read it.)
        // The command decoded, so its fields fit the feedback's (same scales and ranges).
        if let (Ok(fb), Ok(hb)) = (fb.encode(node), hb.encode(node)) {
            out.extend([fb, hb]);
        }
    }
    out
}

/// The node's end of a bus of ideal wheel modules: a loopback bus whose peer is the modules.
#[derive(Debug)]
pub struct IdealWheelsBackend {
    bus: LoopbackBackend,
    /// The modules' replies into the bus (the host's frames are answered, not queued).
    replies: mpsc::UnboundedSender<CanEvent>,
}

impl IdealWheelsBackend {
    /// A bus with an ideal module behind every wheel node the host commands.
    pub fn new() -> Self {
        let (bus, LoopbackPeer { to_node, .. }) = LoopbackBackend::pair();
        IdealWheelsBackend {
            bus,
            replies: to_node,
        }
    }
}

impl Default for IdealWheelsBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl CanBackend for IdealWheelsBackend {
    fn name(&self) -> &str {
        "ideal"
    }

    async fn send(&mut self, frames: &[CanFrame]) -> Result<(), CanIoError> {
        for f in ideal_wheel_replies(frames) {
            self.replies
                .send(CanEvent::Frame(f))
                .map_err(|_| CanIoError::Closed)?;
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        self.bus.recv().await
    }

    fn try_recv(&mut self) -> Result<Vec<CanEvent>, CanIoError> {
        self.bus.try_recv()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::can::{JointCommand, NodeId, WheelCommand};

    #[tokio::test]
    async fn each_wheel_command_is_answered_by_its_module_with_what_it_asked() {
        let mut bus = IdealWheelsBackend::new();
        let n9 = NodeId::new(9).unwrap();
        let n12 = NodeId::new(12).unwrap();
        let go = WheelCommand {
            steer_rad: 0.25,
            drive_mps: -0.3,
            enable: true,
        };
        let off = WheelCommand {
            enable: false,
            ..go
        };
        let joint = JointCommand::default()
            .encode(NodeId::new(1).unwrap())
            .unwrap();
        bus.send(&[go.encode(n9).unwrap(), joint, off.encode(n12).unwrap()])
            .await
            .unwrap();
        let got: Vec<AnyFrame> = bus
            .recv()
            .await
            .unwrap()
            .into_iter()
            .map(|e| match e {
                CanEvent::Frame(f) => decode_any(&f).unwrap(),
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(
            got.len(),
            4,
            "feedback + heartbeat per wheel, nothing for the joint"
        );
        let fb = |i: usize| match got[i] {
            AnyFrame::WheelFeedback(n, fb) => (n, fb),
            ref other => panic!("{other:?}"),
        };
        let (n, a) = fb(0);
        assert_eq!(n, n9);
        assert!((a.steer_rad - 0.25).abs() < 1e-4 && (a.drive_mps + 0.3).abs() < 1e-4);
        let (n, b) = fb(2);
        assert_eq!(n, n12);
        assert_eq!(b.drive_mps, 0.0, "power stages off: no speed");
        assert!(
            matches!(got[1], AnyFrame::Heartbeat(n, hb) if n == n9 && hb.state == NodeState::Operational)
        );
        assert!(bus.try_recv().unwrap().is_empty(), "nothing unprompted");
    }
}
