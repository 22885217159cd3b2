//! The arm joint module emulator.

use handguide_protocol::can::{
    CanFrame, CanLayoutError, DeviceFrame, DeviceStatus, FaultCode, FunctionCode, JointCommand,
    JointFeedback, JointGains, NodeId, NodeState, TORSO_HOST,
};
use handguide_protocol::robot::JointDescription;

use super::common::{Addressed, ModuleCore};
use super::{CanDevice, DEFAULT_BRAKE_FULL_TORQUE_RADPS, ModuleCounters, ModuleTiming};

/// What a joint module does with its actuator when it is not following commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointSafeState {
    /// Power stage off: zero torque.
    ZeroTorque,
    /// Passive damping `τ = −b q̇`, with `b` = the joint's maximum torque divided by
    /// `full_torque_at_radps` (so the brake saturates at that speed).
    Brake {
        /// Speed at which the brake torque reaches the joint's limit, rad/s (> 0).
        full_torque_at_radps: f64,
    },
}

impl Default for JointSafeState {
    /// The brake, saturating at [`DEFAULT_BRAKE_FULL_TORQUE_RADPS`] (see the module docs
    /// for why a brake rather than zero torque).
    fn default() -> Self {
        JointSafeState::Brake {
            full_torque_at_radps: DEFAULT_BRAKE_FULL_TORQUE_RADPS,
        }
    }
}

/// How a joint module drives its actuator now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointMode {
    /// Power stage off (zero torque): no brake configured, or a sensor fault.
    Off,
    /// Safe state: passive damping `τ = −b q̇`.
    Brake {
        /// `b`, N·m·s/rad.
        damping_nms_per_rad: f64,
    },
    /// Following the host's torque setpoint.
    Torque,
    /// Following the host's feed-forward torque through the local impedance loop
    /// `τ = τ_cmd + k (q_ref − q) − d q̇`.
    Impedance {
        /// The loop's gains and reference.
        gains: JointGains,
    },
}

/// What the runner applies to the joint each physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointActuation {
    /// Torque the power stage applies, N·m (within the joint's limit, computed from the
    /// latest sensors).
    pub torque_nm: f64,
    /// Why that torque.
    pub mode: JointMode,
    /// The torque was clamped to the joint's limit, or the joint is outside its range.
    pub limited: bool,
}

/// What the physics measured at the joint (the module's encoder and torque sensor).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointSensors {
    /// Joint angle, rad.
    pub position_rad: f64,
    /// Joint speed, rad/s.
    pub velocity_radps: f64,
    /// Measured joint torque, N·m.
    pub torque_nm: f64,
}

impl JointSensors {
    fn is_finite(&self) -> bool {
        self.position_rad.is_finite()
            && self.velocity_radps.is_finite()
            && self.torque_nm.is_finite()
    }
}

/// Settings of one joint module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointModuleConfig {
    /// Rates and timeouts.
    pub timing: ModuleTiming,
    /// The host whose heartbeat the module watches ([`TORSO_HOST`]).
    pub host: NodeId,
    /// Lowest joint angle, rad.
    pub min_rad: f64,
    /// Highest joint angle, rad.
    pub max_rad: f64,
    /// Largest torque the module applies, N·m; larger setpoints are refused.
    pub max_torque_nm: f64,
    /// Safe-state brake `b`, N·m·s/rad; 0 for zero torque.
    pub brake_damping_nms_per_rad: f64,
}

impl JointModuleConfig {
    /// The module of a described joint, with default timing and `safe` as its safe state.
    pub fn for_joint(joint: &JointDescription, safe: JointSafeState) -> Self {
        let max_torque_nm = joint.limits.max_torque_nm;
        let brake_damping_nms_per_rad = match safe {
            JointSafeState::ZeroTorque => 0.0,
            JointSafeState::Brake {
                full_torque_at_radps,
            } if full_torque_at_radps > 0.0 && full_torque_at_radps.is_finite() => {
                max_torque_nm / full_torque_at_radps
            }
            JointSafeState::Brake { .. } => 0.0,
        };
        JointModuleConfig {
            timing: ModuleTiming::default(),
            host: TORSO_HOST,
            min_rad: joint.limits.min_rad,
            max_rad: joint.limits.max_rad,
            max_torque_nm,
            brake_damping_nms_per_rad,
        }
    }
}

/// An arm joint module: takes [`JointCommand`] and [`JointGains`] for its node id and the
/// broadcast node commands; sends [`JointFeedback`] at its feedback rate and a heartbeat.
/// See the [module docs](super) for the state machine and the timeouts.
#[derive(Debug, Clone)]
pub struct JointModuleEmulator {
    core: ModuleCore,
    config: JointModuleConfig,
    command: JointCommand,
    gains: JointGains,
    sensors: JointSensors,
}

/// Slack on range checks of decoded values (they are multiples of a resolution step).
const RANGE_SLACK: f64 = 1e-9;

impl JointModuleEmulator {
    /// A module with node id `node`, in `Boot`, with zero gains.
    pub fn new(node: NodeId, config: JointModuleConfig) -> Self {
        JointModuleEmulator {
            core: ModuleCore::new(node, config.host, config.timing),
            config,
            command: JointCommand::default(),
            gains: JointGains::default(),
            sensors: JointSensors::default(),
        }
    }

    /// The module of a described joint (its `can_node`), default timing and safe state.
    pub fn from_description(joint: &JointDescription) -> Result<Self, CanLayoutError> {
        let node = NodeId::new(joint.can_node)?;
        Ok(Self::new(
            node,
            JointModuleConfig::for_joint(joint, JointSafeState::default()),
        ))
    }

    /// The settings.
    pub fn config(&self) -> &JointModuleConfig {
        &self.config
    }

    /// The gains of the local impedance loop (zero: pure torque actuator).
    pub fn gains(&self) -> JointGains {
        self.gains
    }

    /// The latest measurements.
    pub fn sensors(&self) -> JointSensors {
        self.sensors
    }

    /// Whether the power stage follows the host's commands right now.
    pub fn enabled(&self) -> bool {
        self.core.following() && self.command.enable
    }

    /// What the power stage applies now, from the latest sensors. Read it every physics
    /// step.
    pub fn actuator_command(&self) -> JointActuation {
        let s = self.sensors;
        let max = self.config.max_torque_nm;
        let out_of_range = s.position_rad < self.config.min_rad - RANGE_SLACK
            || s.position_rad > self.config.max_rad + RANGE_SLACK;
        if self.core.fault() == FaultCode::EncoderError {
            return JointActuation {
                torque_nm: 0.0,
                mode: JointMode::Off,
                limited: out_of_range,
            };
        }
        let (raw, mode) = if self.enabled() {
            let g = self.gains;
            if g.stiffness_nm_per_rad != 0.0 || g.damping_nms_per_rad != 0.0 {
                let tau = self.command.torque_nm
                    + g.stiffness_nm_per_rad * (g.reference_rad - s.position_rad)
                    - g.damping_nms_per_rad * s.velocity_radps;
                (tau, JointMode::Impedance { gains: g })
            } else {
                (self.command.torque_nm, JointMode::Torque)
            }
        } else if self.config.brake_damping_nms_per_rad > 0.0 {
            let b = self.config.brake_damping_nms_per_rad;
            (
                -b * s.velocity_radps,
                JointMode::Brake {
                    damping_nms_per_rad: b,
                },
            )
        } else {
            (0.0, JointMode::Off)
        };
        JointActuation {
            torque_nm: raw.clamp(-max, max),
            mode,
            limited: raw.abs() > max || out_of_range,
        }
    }

    /// Takes the physics' latest measurements. Non-finite ones are not stored and put the
    /// module in fault (`EncoderError`, zero torque).
    pub fn update_sensors(&mut self, sensors: JointSensors) {
        if sensors.is_finite() {
            self.sensors = sensors;
        } else {
            self.core.enter_fault(FaultCode::EncoderError);
        }
    }

    fn feedback(&self) -> JointFeedback {
        let act = self.actuator_command();
        JointFeedback {
            position_rad: self.sensors.position_rad,
            velocity_radps: self.sensors.velocity_radps,
            torque_nm: self.sensors.torque_nm,
            status: DeviceStatus {
                enabled: self.enabled(),
                fault: self.core.state() == NodeState::Fault,
                limited: act.limited,
                command_timeout: self.core.fault() == FaultCode::CommandTimeout,
            },
        }
    }

    fn command(&mut self, frame: &CanFrame, at_ns: u64) {
        let counters = self.core.counters_mut();
        let Ok((_, cmd)) = JointCommand::decode(frame) else {
            counters.rx_invalid += 1;
            return;
        };
        if cmd.torque_nm.abs() > self.config.max_torque_nm + RANGE_SLACK {
            counters.rx_out_of_range += 1;
            return;
        }
        if self.core.accept_command(at_ns) {
            self.command = cmd;
        }
    }

    fn set_gains(&mut self, frame: &CanFrame) {
        let counters = self.core.counters_mut();
        let Ok((_, gains)) = JointGains::decode(frame) else {
            counters.rx_invalid += 1;
            return;
        };
        let r = gains.reference_rad;
        if r < self.config.min_rad - RANGE_SLACK || r > self.config.max_rad + RANGE_SLACK {
            counters.rx_out_of_range += 1;
            return;
        }
        counters.gains_applied += 1;
        self.gains = gains;
    }
}

impl CanDevice for JointModuleEmulator {
    fn node(&self) -> NodeId {
        self.core.node()
    }

    fn receive(&mut self, frame: &CanFrame, at_ns: u64) {
        if let Addressed::Mine(function) = self.core.dispatch(frame, at_ns) {
            match function {
                f if f == FunctionCode::JointCommand as u8 => self.command(frame, at_ns),
                f if f == FunctionCode::JointGains as u8 => self.set_gains(frame),
                // Our own feedback or heartbeat id from someone else, a wheel layout, or an
                // unassigned function code: nothing a joint module acts on.
                _ => self.core.counters_mut().rx_invalid += 1,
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
        self.command = JointCommand::default();
        self.gains = JointGains::default();
    }
}
