//! The wheel module emulator (one steering and one drive motor).

use handguide_protocol::can::{
    BASE_HOST, CanFrame, CanLayoutError, DeviceFrame, DeviceStatus, FaultCode, FunctionCode,
    NodeId, NodeState, WheelCommand, WheelFeedback,
};
use handguide_protocol::robot::WheelDescription;

use super::common::{Addressed, ModuleCore};
use super::{CanDevice, ModuleCounters, ModuleTiming};

/// What the runner commands the base plant's wheel with, each physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelActuation {
    /// Steer angle setpoint, rad.
    pub steer_rad: f64,
    /// Contact-point speed setpoint, m/s (0 whenever the module is not following commands).
    pub drive_mps: f64,
    /// The module follows the host's commands (false: zero drive, steering held).
    pub enabled: bool,
}

/// What the physics measured at the wheel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelSensors {
    /// Steer angle, rad.
    pub steer_rad: f64,
    /// Contact-point speed, m/s.
    pub drive_mps: f64,
    /// Steering motor torque, N·m.
    pub steer_torque_nm: f64,
}

impl WheelSensors {
    fn is_finite(&self) -> bool {
        self.steer_rad.is_finite() && self.drive_mps.is_finite() && self.steer_torque_nm.is_finite()
    }
}

/// Settings of one wheel module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelModuleConfig {
    /// Rates and timeouts.
    pub timing: ModuleTiming,
    /// The host whose heartbeat the module watches ([`BASE_HOST`]).
    pub host: NodeId,
    /// Lowest steer angle (chassis stop), rad.
    pub steer_min_rad: f64,
    /// Highest steer angle, rad.
    pub steer_max_rad: f64,
    /// Largest contact-point speed, m/s; faster setpoints are refused.
    pub max_drive_mps: f64,
}

impl WheelModuleConfig {
    /// The module of a described wheel, with default timing.
    pub fn for_wheel(wheel: &WheelDescription) -> Self {
        WheelModuleConfig {
            timing: ModuleTiming::default(),
            host: BASE_HOST,
            steer_min_rad: wheel.steer_min_rad,
            steer_max_rad: wheel.steer_max_rad,
            max_drive_mps: wheel.max_drive_speed_mps,
        }
    }
}

/// Slack on range checks of decoded values.
const RANGE_SLACK: f64 = 1e-9;

/// A wheel module: takes [`WheelCommand`] for its node id and the broadcast node commands;
/// sends [`WheelFeedback`] at its feedback rate and a heartbeat. Whenever it does not follow
/// commands (timeout, stop, fault, disabled, boot) it commands zero drive speed and holds the
/// steer angle it last measured while following them. See the [module docs](super).
#[derive(Debug, Clone)]
pub struct WheelModuleEmulator {
    core: ModuleCore,
    config: WheelModuleConfig,
    command: WheelCommand,
    sensors: WheelSensors,
    /// Steer angle to hold; `None` until the first measurement.
    held_steer_rad: Option<f64>,
}

impl WheelModuleEmulator {
    /// A module with node id `node`, in `Boot`.
    pub fn new(node: NodeId, config: WheelModuleConfig) -> Self {
        WheelModuleEmulator {
            core: ModuleCore::new(node, config.host, config.timing),
            config,
            command: WheelCommand::default(),
            sensors: WheelSensors::default(),
            held_steer_rad: None,
        }
    }

    /// The module of a described wheel (its `can_node`), default timing.
    pub fn from_description(wheel: &WheelDescription) -> Result<Self, CanLayoutError> {
        let node = NodeId::new(wheel.can_node)?;
        Ok(Self::new(node, WheelModuleConfig::for_wheel(wheel)))
    }

    /// The settings.
    pub fn config(&self) -> &WheelModuleConfig {
        &self.config
    }

    /// The latest measurements.
    pub fn sensors(&self) -> WheelSensors {
        self.sensors
    }

    /// Whether the module follows the host's commands right now.
    pub fn enabled(&self) -> bool {
        self.core.following() && self.command.enable
    }

    /// The setpoints the module servoes to now. Read it every physics step.
    pub fn setpoint(&self) -> WheelActuation {
        if self.enabled() {
            WheelActuation {
                steer_rad: self.command.steer_rad,
                drive_mps: self.command.drive_mps,
                enabled: true,
            }
        } else {
            WheelActuation {
                steer_rad: self.held_steer_rad.unwrap_or(self.sensors.steer_rad),
                drive_mps: 0.0,
                enabled: false,
            }
        }
    }

    /// Takes the physics' latest measurements. Non-finite ones are not stored and put the
    /// module in fault (`EncoderError`: zero drive, steering held).
    pub fn update_sensors(&mut self, sensors: WheelSensors) {
        if !sensors.is_finite() {
            self.core.enter_fault(FaultCode::EncoderError);
            return;
        }
        self.sensors = sensors;
        if self.enabled() || self.held_steer_rad.is_none() {
            self.held_steer_rad = Some(sensors.steer_rad);
        }
    }

    fn feedback(&self) -> WheelFeedback {
        let s = self.sensors;
        WheelFeedback {
            steer_rad: s.steer_rad,
            drive_mps: s.drive_mps,
            steer_torque_nm: s.steer_torque_nm,
            status: DeviceStatus {
                enabled: self.enabled(),
                fault: self.core.state() == NodeState::Fault,
                limited: s.steer_rad < self.config.steer_min_rad - RANGE_SLACK
                    || s.steer_rad > self.config.steer_max_rad + RANGE_SLACK,
                command_timeout: self.core.fault() == FaultCode::CommandTimeout,
            },
        }
    }

    fn command(&mut self, frame: &CanFrame, at_ns: u64) {
        let counters = self.core.counters_mut();
        let Ok((_, cmd)) = WheelCommand::decode(frame) else {
            counters.rx_invalid += 1;
            return;
        };
        let c = &self.config;
        if cmd.steer_rad < c.steer_min_rad - RANGE_SLACK
            || cmd.steer_rad > c.steer_max_rad + RANGE_SLACK
            || cmd.drive_mps.abs() > c.max_drive_mps + RANGE_SLACK
        {
            counters.rx_out_of_range += 1;
            return;
        }
        if self.core.accept_command(at_ns) {
            self.command = cmd;
        }
    }
}

impl CanDevice for WheelModuleEmulator {
    fn node(&self) -> NodeId {
        self.core.node()
    }

    fn receive(&mut self, frame: &CanFrame, at_ns: u64) {
        if let Addressed::Mine(function) = self.core.dispatch(frame, at_ns) {
            if function == FunctionCode::WheelCommand as u8 {
                self.command(frame, at_ns);
            } else {
                self.core.counters_mut().rx_invalid += 1;
            }
        }
    }

    fn poll(&mut self, now_ns: u64, out: &mut Vec<(u64, CanFrame)>) {
        let heartbeat = self.core.poll_heartbeat(now_ns);
        for due in self.core.poll_feedback(now_ns) {
            match self.feedback().encode(self.core.node()) {
                Ok(frame) => {
                    self.core.counters_mut().feedback_sent += 1;
                    out.push((due, frame));
                }
                Err(_) => self.core.counters_mut().tx_encode_errors += 1,
            }
        }
        out.extend(heartbeat);
    }

    fn next_due_ns(&self) -> Option<u64> {
        self.core.next_due_ns()
    }

    fn inject_fault(&mut self, code: FaultCode) {
        self.core.enter_fault(code);
    }

    fn tx_refused(&mut self) {
        self.core.counters_mut().tx_refused += 1;
    }

    fn state(&self) -> NodeState {
        self.core.state()
    }

    fn fault(&self) -> FaultCode {
        self.core.fault()
    }

    fn counters(&self) -> &ModuleCounters {
        self.core.counters()
    }

    fn restart(&mut self, now_ns: u64) {
        self.core.restart(now_ns);
        self.command = WheelCommand::default();
        self.held_steer_rad = Some(self.sensors.steer_rad);
    }
}
