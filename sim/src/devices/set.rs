//! All of a robot's device emulators on one bus.

use handguide_protocol::can::{CanFrame, CanLayoutError, FaultCode, NodeId};
use handguide_protocol::robot::{ArmSide, RobotDescription};

use super::{
    CanDevice, JointActuation, JointModuleConfig, JointModuleEmulator, JointSafeState,
    JointSensors, ModuleTiming, WheelActuation, WheelModuleConfig, WheelModuleEmulator,
    WheelSensors,
};
use crate::canbus::{BusError, CanBus, ErrorState, NodeId as BusNode};

/// Why a [`DeviceSet`] could not be built or a hook not applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// A described module's `can_node` is not a valid node id.
    #[error("device `{name}`: {source}")]
    BadNode {
        /// The device's bus name.
        name: String,
        /// Why.
        source: CanLayoutError,
    },
    /// The bus refused (duplicate name, unknown node).
    #[error(transparent)]
    Bus(#[from] BusError),
    /// No emulator with this node id.
    #[error("no device with node id {0}")]
    UnknownDevice(u8),
    /// A sensor slice does not have one entry per device.
    #[error("expected {expected} sensor readings, got {found}")]
    SensorCount {
        /// Devices.
        expected: usize,
        /// Readings given.
        found: usize,
    },
}

/// Settings of every emulator in a [`DeviceSet`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceSetConfig {
    /// Rates and timeouts of the joint modules.
    pub joint_timing: ModuleTiming,
    /// Rates and timeouts of the wheel modules.
    pub wheel_timing: ModuleTiming,
    /// What a joint does when not following commands.
    pub joint_safe_state: JointSafeState,
}

/// One emulator and its place on the bus.
#[derive(Debug, Clone)]
struct Slot<E> {
    name: String,
    bus_node: BusNode,
    device: E,
}

/// The joint and wheel module emulators of a described robot, each attached to a
/// [`CanBus`] as its own node (named `joint_<side>_<joint>` and `wheel_<wheel>`).
#[derive(Debug, Clone)]
pub struct DeviceSet {
    /// Left arm joints then right arm joints, each in description order.
    joints: Vec<Slot<JointModuleEmulator>>,
    left_joints: usize,
    wheels: Vec<Slot<WheelModuleEmulator>>,
    scratch: Vec<(u64, CanFrame)>,
}

/// Runs one emulator on `bus` up to `now_ns`: runs the bus to `now_ns`, hands the emulator
/// every frame it received (with its end-of-frame time), notes a bus-off controller as a
/// `BusError` fault, and queues the frames it has due, each at the instant it was due.
pub fn step_device(bus: &mut CanBus, bus_node: BusNode, device: &mut dyn CanDevice, now_ns: u64) {
    let mut out = Vec::new();
    step_into(bus, bus_node, device, now_ns, &mut out);
}

fn step_into(
    bus: &mut CanBus,
    bus_node: BusNode,
    device: &mut dyn CanDevice,
    now_ns: u64,
    out: &mut Vec<(u64, CanFrame)>,
) {
    bus.advance_to(now_ns);
    while let Some(rx) = bus.recv(bus_node) {
        device.receive(&rx.frame, rx.end_ns);
    }
    if bus.error_state(bus_node) == Ok(ErrorState::BusOff) {
        device.inject_fault(FaultCode::BusError);
    }
    out.clear();
    device.poll(now_ns, out);
    for &(at_ns, frame) in out.iter() {
        if bus.transmit(bus_node, frame, at_ns).is_err() {
            device.tx_refused();
        }
    }
}

impl DeviceSet {
    /// Builds one emulator per arm joint (left arm first) and per wheel of `desc`, and
    /// attaches each to `bus`.
    pub fn new(
        desc: &RobotDescription,
        bus: &mut CanBus,
        config: DeviceSetConfig,
    ) -> Result<Self, DeviceError> {
        let mut joints = Vec::new();
        for side in ArmSide::BOTH {
            for j in &desc.arms.get(side).joints {
                let name = format!("joint_{}_{}", side.as_str(), j.name);
                let node = NodeId::new(j.can_node).map_err(|source| DeviceError::BadNode {
                    name: name.clone(),
                    source,
                })?;
                let cfg = JointModuleConfig {
                    timing: config.joint_timing,
                    ..JointModuleConfig::for_joint(j, config.joint_safe_state)
                };
                let bus_node = bus.attach(name.clone())?;
                joints.push(Slot {
                    name,
                    bus_node,
                    device: JointModuleEmulator::new(node, cfg),
                });
            }
        }
        let mut wheels = Vec::new();
        for w in &desc.base.wheels {
            let name = format!("wheel_{}", w.name);
            let node = NodeId::new(w.can_node).map_err(|source| DeviceError::BadNode {
                name: name.clone(),
                source,
            })?;
            let cfg = WheelModuleConfig {
                timing: config.wheel_timing,
                ..WheelModuleConfig::for_wheel(w)
            };
            let bus_node = bus.attach(name.clone())?;
            wheels.push(Slot {
                name,
                bus_node,
                device: WheelModuleEmulator::new(node, cfg),
            });
        }
        Ok(DeviceSet {
            joints,
            left_joints: desc.arms.left.joints.len(),
            wheels,
            scratch: Vec::new(),
        })
    }

    /// Runs the bus to `now_ns`, delivers what each emulator received, and queues the frames
    /// they have due. Call it at the physics rate (or at every [`next_due_ns`]).
    ///
    /// [`next_due_ns`]: Self::next_due_ns
    pub fn step(&mut self, bus: &mut CanBus, now_ns: u64) {
        let out = &mut self.scratch;
        for s in &mut self.joints {
            step_into(bus, s.bus_node, &mut s.device, now_ns, out);
        }
        for s in &mut self.wheels {
            step_into(bus, s.bus_node, &mut s.device, now_ns, out);
        }
    }

    /// The earliest instant any emulator has something due.
    pub fn next_due_ns(&self) -> Option<u64> {
        self.devices().filter_map(|(_, _, d)| d.next_due_ns()).min()
    }

    /// Every emulator as `(bus name, bus node, device)`, joints then wheels.
    pub fn devices(&self) -> impl Iterator<Item = (&str, BusNode, &dyn CanDevice)> {
        let joints = self
            .joints
            .iter()
            .map(|s| (s.name.as_str(), s.bus_node, &s.device as &dyn CanDevice));
        let wheels = self
            .wheels
            .iter()
            .map(|s| (s.name.as_str(), s.bus_node, &s.device as &dyn CanDevice));
        joints.chain(wheels)
    }

    /// The node ids of every emulator (for a [`HostMonitor`](super::HostMonitor)).
    pub fn nodes(&self) -> Vec<NodeId> {
        self.devices().map(|(_, _, d)| d.node()).collect()
    }

    fn arm_range(&self, side: ArmSide) -> std::ops::Range<usize> {
        match side {
            ArmSide::Left => 0..self.left_joints,
            ArmSide::Right => self.left_joints..self.joints.len(),
        }
    }

    /// The joint modules of one arm, in description order.
    pub fn arm(&self, side: ArmSide) -> impl Iterator<Item = &JointModuleEmulator> {
        self.joints[self.arm_range(side)].iter().map(|s| &s.device)
    }

    /// Joint `index` (description order) of arm `side`.
    pub fn joint(&self, side: ArmSide, index: usize) -> Option<&JointModuleEmulator> {
        self.joints[self.arm_range(side)]
            .get(index)
            .map(|s| &s.device)
    }

    /// Joint `index` of arm `side`, mutably.
    pub fn joint_mut(&mut self, side: ArmSide, index: usize) -> Option<&mut JointModuleEmulator> {
        let range = self.arm_range(side);
        self.joints[range].get_mut(index).map(|s| &mut s.device)
    }

    /// Wheel `index` (description order).
    pub fn wheel(&self, index: usize) -> Option<&WheelModuleEmulator> {
        self.wheels.get(index).map(|s| &s.device)
    }

    /// Wheel `index`, mutably.
    pub fn wheel_mut(&mut self, index: usize) -> Option<&mut WheelModuleEmulator> {
        self.wheels.get_mut(index).map(|s| &mut s.device)
    }

    /// The wheel modules, in description order.
    pub fn wheels(&self) -> impl Iterator<Item = &WheelModuleEmulator> {
        self.wheels.iter().map(|s| &s.device)
    }

    /// What each joint of arm `side` applies now (description order).
    pub fn arm_actuation(&self, side: ArmSide) -> Vec<JointActuation> {
        self.arm(side)
            .map(JointModuleEmulator::actuator_command)
            .collect()
    }

    /// Feeds arm `side`'s measurements back, one per joint in description order.
    pub fn update_arm_sensors(
        &mut self,
        side: ArmSide,
        sensors: &[JointSensors],
    ) -> Result<(), DeviceError> {
        let range = self.arm_range(side);
        let slots = &mut self.joints[range];
        if slots.len() != sensors.len() {
            return Err(DeviceError::SensorCount {
                expected: slots.len(),
                found: sensors.len(),
            });
        }
        for (s, &m) in slots.iter_mut().zip(sensors) {
            s.device.update_sensors(m);
        }
        Ok(())
    }

    /// What each wheel servoes to now (description order).
    pub fn wheel_setpoints(&self) -> Vec<WheelActuation> {
        self.wheels().map(WheelModuleEmulator::setpoint).collect()
    }

    /// Feeds the wheels' measurements back, one per wheel in description order.
    pub fn update_wheel_sensors(&mut self, sensors: &[WheelSensors]) -> Result<(), DeviceError> {
        if self.wheels.len() != sensors.len() {
            return Err(DeviceError::SensorCount {
                expected: self.wheels.len(),
                found: sensors.len(),
            });
        }
        for (s, &m) in self.wheels.iter_mut().zip(sensors) {
            s.device.update_sensors(m);
        }
        Ok(())
    }

    /// The bus node of the emulator with node id `node`.
    pub fn bus_node(&self, node: NodeId) -> Option<BusNode> {
        self.devices()
            .find(|(_, _, d)| d.node() == node)
            .map(|(_, b, _)| b)
    }

    /// The emulator with node id `node`.
    pub fn device(&self, node: NodeId) -> Option<&dyn CanDevice> {
        self.devices()
            .find(|(_, _, d)| d.node() == node)
            .map(|(_, _, d)| d)
    }

    fn device_mut(&mut self, node: NodeId) -> Result<(&mut dyn CanDevice, BusNode), DeviceError> {
        let joints = self
            .joints
            .iter_mut()
            .map(|s| (&mut s.device as &mut dyn CanDevice, s.bus_node));
        let wheels = self
            .wheels
            .iter_mut()
            .map(|s| (&mut s.device as &mut dyn CanDevice, s.bus_node));
        joints
            .chain(wheels)
            .find(|(d, _)| d.node() == node)
            .ok_or(DeviceError::UnknownDevice(node.get()))
    }

    // ----- fault hooks ---------------------------------------------------------------------

    /// Makes a device's transmitter silent (it still receives and acts on commands), or
    /// talkative again: a dead module as its host sees it.
    pub fn set_silent(
        &mut self,
        bus: &mut CanBus,
        node: NodeId,
        silent: bool,
    ) -> Result<(), DeviceError> {
        let (_, b) = self.device_mut(node)?;
        Ok(bus.set_silent(b, silent)?)
    }

    /// Puts a device's controller bus-off: it neither sends nor receives; at its next step
    /// it faults with `BusError` (and, receiving nothing, it would time out anyway).
    pub fn force_bus_off(&mut self, bus: &mut CanBus, node: NodeId) -> Result<(), DeviceError> {
        let (_, b) = self.device_mut(node)?;
        Ok(bus.force_bus_off(b)?)
    }

    /// Brings a device's controller back from bus-off (the module stays in fault until a
    /// reset-fault node command).
    pub fn reset_bus_node(&mut self, bus: &mut CanBus, node: NodeId) -> Result<(), DeviceError> {
        let (_, b) = self.device_mut(node)?;
        Ok(bus.reset_node(b)?)
    }

    /// Puts a device in fault with `code` (over-temperature, encoder error, ...).
    pub fn inject_fault(&mut self, node: NodeId, code: FaultCode) -> Result<(), DeviceError> {
        self.device_mut(node)?.0.inject_fault(code);
        Ok(())
    }

    /// Power-cycles a device at `now_ns`: back to `Boot`, commands and gains forgotten.
    pub fn restart(&mut self, node: NodeId, now_ns: u64) -> Result<(), DeviceError> {
        self.device_mut(node)?.0.restart(now_ns);
        Ok(())
    }
}
