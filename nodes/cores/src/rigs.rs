//! Steady-state feeds of each core, for the benches (`benches/cycle.rs`) and the allocation
//! counts (`tests/allocations.rs`): the inputs the deployed nodes give a core in a normal
//! walk, prepared so that one [`ArmRig::cycle`], [`GuideRig::cycle`] or [`BaseRig::cycle`]
//! is exactly what the node does per period: the payloads decoded, the frames taken, the
//! step, nothing else. Payloads are encoded ahead (the encoding is the sender's cost).

use handguide_protocol::can::{
    DeviceFrame, DeviceStatus, FaultCode, Heartbeat, JointFeedback, NodeId, NodeState,
    WheelFeedback,
};
use handguide_protocol::codec;
use handguide_protocol::msg::{
    ArmSide, ArmWrench, BaseState, CmdSource, CmdVel, EstimatorMode, JointState, Message, Pose2,
    SteeringMode, Twist2, WheelState,
};
use handguide_protocol::robot::RobotDescription;
use handguide_protocol::{Header, NodeName};

use crate::arm::{ArmCore, ArmCoreConfig, ArmHealth, ArmLoop, ArmTick};
use crate::base::{BaseCore, BaseCoreConfig, BaseLoop, BaseStepOut};
use crate::can::CanEvent;
use crate::guide::{GuideCore, GuideCoreConfig, GuideLoop};
use crate::inbox::FreshnessWindow;

const MS: u64 = 1_000_000;
/// An arm at rest, slightly pulled (joint angles, rad): both arms, every cycle.
const POSE_RAD: [f64; 4] = [0.05, -0.4, 0.02, 0.85];
/// Cycles a rig runs before it counts as warm (start-up: modules heard, inboxes filled).
pub const WARM_UP: u64 = 300;

fn name(s: &str) -> NodeName {
    NodeName::new(s).unwrap_or_else(|e| unreachable!("{s:?}: {e}"))
}

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap_or_else(|e| unreachable!("{n}: {e}"))
}

/// The arm core at 1 kHz with a 200 Hz exchange, its eight joint modules operational and
/// feeding back every 5 ms, heartbeats every 100 ms.
#[derive(Debug)]
pub struct ArmRig {
    arm: ArmLoop,
    out: ArmTick,
    events: Vec<CanEvent>,
    now_ns: u64,
    k: u64,
}

impl Default for ArmRig {
    fn default() -> Self {
        Self::new()
    }
}

impl ArmRig {
    /// The IRL-1 arm core, defaults.
    pub fn new() -> Self {
        let robot = RobotDescription::irl1();
        let core = ArmCore::new(&robot, ArmCoreConfig::default())
            .unwrap_or_else(|e| unreachable!("the default arm core: {e}"));
        let window = FreshnessWindow {
            max_age_ns: 100 * MS,
            max_future_ns: 20 * MS,
        };
        ArmRig {
            arm: ArmLoop::new(core, window),
            out: ArmTick::default(),
            events: Vec::with_capacity(16),
            now_ns: 0,
            k: 0,
        }
    }

    /// Runs [`WARM_UP`] cycles.
    pub fn warm_up(&mut self) {
        for _ in 0..WARM_UP {
            self.cycle();
        }
    }

    /// One 1 ms tick: the frames the modules sent since the last (feedback every fifth tick,
    /// heartbeats every hundredth), then the tick. Returns the frames it sends.
    pub fn cycle(&mut self) -> usize {
        let k = self.k;
        if k % 5 == 2 {
            for first in [1u8, 5] {
                for (j, q) in POSE_RAD.iter().enumerate() {
                    let fb = JointFeedback {
                        position_rad: *q,
                        velocity_radps: 0.0,
                        torque_nm: 0.1,
                        status: DeviceStatus {
                            enabled: true,
                            ..DeviceStatus::default()
                        },
                    };
                    if let Ok(f) = fb.encode(node(first + j as u8)) {
                        self.events.push(CanEvent::Frame(f));
                    }
                }
            }
        }
        if k.is_multiple_of(100) {
            for n in 1..=8 {
                let hb = Heartbeat {
                    state: NodeState::Operational,
                    fault: FaultCode::None,
                    counter: (k / 100) as u8,
                };
                if let Ok(f) = hb.encode(node(n)) {
                    self.events.push(CanEvent::Frame(f));
                }
            }
        }
        self.arm
            .step_into(self.events.drain(..), self.now_ns, &mut self.out);
        self.now_ns += MS;
        self.k += 1;
        self.out.frames.len()
    }

    /// Both arms follow their feedback (the normal state of a walk).
    pub fn commanding(&self) -> bool {
        ArmSide::BOTH
            .iter()
            .all(|s| self.arm.core().health(*s) == Some(ArmHealth::Following))
    }
}

/// The guide core at 100 Hz, each step after both arms' joint states (stamped 1 ms
/// before it, as the arm publishes them).
#[derive(Debug)]
pub struct GuideRig {
    guide: GuideLoop,
    payloads: Vec<[Vec<u8>; 2]>,
    first: u64,
    k: usize,
    commanding: bool,
}

impl Default for GuideRig {
    fn default() -> Self {
        Self::new()
    }
}

/// Steps a guide rig prepares payloads for at a time (the first batch: the warm-up plus
/// this many).
pub const GUIDE_CYCLES: usize = 2000;

impl GuideRig {
    /// The IRL-1 guide core, defaults (the exact estimator and the admittance).
    pub fn new() -> Self {
        let robot = RobotDescription::irl1();
        let core = GuideCore::new(&robot, GuideCoreConfig::default())
            .unwrap_or_else(|e| unreachable!("the default guide core: {e}"));
        GuideRig {
            guide: GuideLoop::new(core, 20 * MS),
            payloads: guide_payloads(0, WARM_UP as usize + GUIDE_CYCLES),
            first: 0,
            k: 0,
            commanding: false,
        }
    }

    /// Runs [`WARM_UP`] cycles.
    pub fn warm_up(&mut self) {
        for _ in 0..WARM_UP {
            self.cycle();
        }
    }

    /// One 10 ms step: both joint states decoded and taken ([`GuideRig::feed`]), then the
    /// step ([`GuideRig::step`]).
    pub fn cycle(&mut self) {
        self.feed();
        self.step();
    }

    fn now_ns(&self) -> u64 {
        (self.first + self.k as u64 + 1) * 10 * MS
    }

    /// The next step's two joint states, decoded and taken. When the prepared payloads are
    /// used up, the next ones are encoded here (outside [`GuideRig::step`]).
    pub fn feed(&mut self) {
        if self.k == self.payloads.len() {
            self.first += self.k as u64;
            self.k = 0;
            self.payloads = guide_payloads(self.first, GUIDE_CYCLES);
        }
        let t = self.now_ns();
        let [left, right] = &self.payloads[self.k];
        self.guide.on_joint_state(ArmSide::Left, left, t);
        self.guide.on_joint_state(ArmSide::Right, right, t);
    }

    /// The step at the time of the last [`GuideRig::feed`]: estimation, guidance, the
    /// command and the wrenches.
    pub fn step(&mut self) {
        let out = self.guide.step(self.now_ns());
        self.commanding = out.cmd.is_some();
        self.k += 1;
    }

    /// The last step published a command.
    pub fn commanding(&self) -> bool {
        self.commanding
    }
}

/// Both arms' joint states for the guide's steps `first..first + n` (step `k` at
/// `(k + 1) × 10 ms`, its joint states stamped 1 ms before).
fn guide_payloads(first: u64, n: usize) -> Vec<[Vec<u8>; 2]> {
    (first..first + n as u64)
        .map(|k| {
            let stamp = (k + 1) * 10 * MS - MS;
            ArmSide::BOTH.map(|side| {
                codec::encode(&joint_state(side, k, stamp))
                    .unwrap_or_else(|e| unreachable!("a valid joint state: {e}"))
            })
        })
        .collect()
}

fn joint_state(side: ArmSide, seq: u64, stamp_ns: u64) -> JointState {
    JointState {
        header: Header::new(name("arm"), seq, stamp_ns),
        side,
        position_rad: POSE_RAD.into_iter().collect(),
        velocity_radps: [0.0; 4].into_iter().collect(),
        torque_nm: [0.1; 4].into_iter().collect(),
    }
}

/// The base core at 100 Hz driving on the guide's commands (one every step, stamped 1 ms
/// before it), its four wheel modules feeding back every 5 ms and heartbeating every 100.
#[derive(Debug)]
pub struct BaseRig {
    base: BaseLoop,
    out: BaseStepOut,
    payloads: Vec<Vec<u8>>,
    events: Vec<CanEvent>,
    wheel_nodes: Vec<u8>,
    k: usize,
    driving: bool,
}

impl Default for BaseRig {
    fn default() -> Self {
        Self::new()
    }
}

/// Steps a base rig prepares commands for (after the warm-up).
pub const BASE_CYCLES: usize = 2000;

impl BaseRig {
    /// The IRL-1 base core, defaults.
    pub fn new() -> Self {
        let robot = RobotDescription::irl1();
        let config = BaseCoreConfig::for_robot(&robot)
            .unwrap_or_else(|e| unreachable!("the default base config: {e}"));
        let core = BaseCore::new(&robot, config)
            .unwrap_or_else(|e| unreachable!("the default base core: {e}"));
        let window = FreshnessWindow {
            max_age_ns: 100 * MS,
            max_future_ns: 20 * MS,
        };
        let payloads = (0..WARM_UP as usize + BASE_CYCLES)
            .map(|k| {
                let stamp = (k as u64 + 1) * 10 * MS - MS;
                let cmd = CmdVel {
                    header: Header::new(name("guide"), k as u64, stamp),
                    source: CmdSource::Guide,
                    x_mps: 0.3,
                    y_mps: 0.0,
                    yaw_radps: 0.1,
                };
                codec::encode(&cmd).unwrap_or_else(|e| unreachable!("a valid command: {e}"))
            })
            .collect();
        let base = BaseLoop::new(core, window);
        BaseRig {
            out: BaseStepOut {
                frames: Vec::new(),
                state: base.core().state(),
            },
            base,
            payloads,
            events: Vec::with_capacity(16),
            wheel_nodes: robot.base.wheels.iter().map(|w| w.can_node).collect(),
            k: 0,
            driving: false,
        }
    }

    /// Runs [`WARM_UP`] cycles.
    pub fn warm_up(&mut self) {
        for _ in 0..WARM_UP {
            self.cycle();
        }
    }

    /// One 10 ms step: the command decoded and taken, the wheels' frames since the last
    /// step, then the step.
    ///
    /// # Panics
    /// After [`WARM_UP`] + [`BASE_CYCLES`] cycles (the prepared commands are used up).
    pub fn cycle(&mut self) {
        let k = self.k;
        let t = (k as u64 + 1) * 10 * MS;
        self.base.on_cmd("guide", &self.payloads[k], t);
        for &n in &self.wheel_nodes {
            for _ in 0..2 {
                if let Ok(f) = WheelFeedback::default().encode(node(n)) {
                    self.events.push(CanEvent::Frame(f));
                }
            }
            if k.is_multiple_of(10) {
                let hb = Heartbeat {
                    counter: (k / 10) as u8,
                    ..Heartbeat::default()
                };
                if let Ok(f) = hb.encode(node(n)) {
                    self.events.push(CanEvent::Frame(f));
                }
            }
        }
        self.base.step_into(self.events.drain(..), t, &mut self.out);
        self.driving =
            self.out.state.active_source == Some(CmdSource::Guide) && !self.out.frames.is_empty();
        self.k += 1;
    }

    /// The last step drove on the guide's command.
    pub fn driving(&self) -> bool {
        self.driving
    }
}

/// Sample messages of the hot keys, as the nodes publish them.
pub fn hot_messages() -> (JointState, CmdVel, ArmWrench, BaseState) {
    let js = joint_state(ArmSide::Left, 7, 1_000 * MS);
    let cmd = CmdVel {
        header: Header::new(name("guide"), 7, 1_000 * MS),
        source: CmdSource::Guide,
        x_mps: 0.3,
        y_mps: 0.0,
        yaw_radps: 0.1,
    };
    let wrench = ArmWrench {
        header: Header::new(name("guide"), 7, 1_000 * MS),
        side: ArmSide::Left,
        force_base_n: [12.0, -1.5, 0.3],
        torque_base_z_nm: 0.4,
        f_a_base_n: [11.0, -1.0, 0.2],
        f_s_base_n: [1.0, -0.5, 0.1],
        hand_in_base_m: [0.45, 0.2, 0.9],
        shoulder_tilt_rad: -0.4,
        pan_torque_nm: 0.5,
        mode: EstimatorMode::Exact,
        valid: true,
    };
    let state = BaseState {
        header: Header::new(name("base"), 7, 1_000 * MS),
        pose: Pose2 {
            x_m: 1.0,
            y_m: 0.5,
            yaw_rad: 0.2,
        },
        twist: Twist2 {
            x_mps: 0.3,
            y_mps: 0.0,
            yaw_radps: 0.1,
        },
        wheels: (0..4)
            .map(|_| WheelState {
                steer_rad: 0.1,
                speed_mps: 0.3,
                steer_cmd_rad: 0.1,
                speed_cmd_mps: 0.3,
            })
            .collect(),
        mode: SteeringMode::Driving,
        reorientation_count: 0,
        active_source: Some(CmdSource::Guide),
        estop_latched: false,
        odometry: None,
        wheel_fault: None,
    };
    (js, cmd, wrench, state)
}

/// A message kind and one CBOR encode + decode of a message of it.
pub type RoundTrip = (&'static str, Box<dyn FnMut()>);

/// One CBOR encode + decode of each hot message, by message kind.
pub fn codec_round_trips() -> Vec<RoundTrip> {
    fn trip<M: Message + PartialEq + 'static>(m: M) -> Box<dyn FnMut()> {
        Box::new(move || {
            let bytes = codec::encode(&m).unwrap_or_else(|e| unreachable!("{e}"));
            let back: M = codec::decode(&bytes).unwrap_or_else(|e| unreachable!("{e}"));
            assert!(back == m);
        })
    }
    let (js, cmd, wrench, state) = hot_messages();
    vec![
        ("joint_state", trip(js)),
        ("cmd_vel", trip(cmd)),
        ("wrench", trip(wrench)),
        ("base_state", trip(state)),
    ]
}
