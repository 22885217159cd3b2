//! The base node's loop body, pure: command payloads on `<ns>/cmd_vel/<source>` and e-stop
//! payloads in, checked at the door (decode, freshness, sequence; an engage is obeyed
//! whenever it decodes), the wheel frames and the base state out at each step. The node
//! shell (`handguide node base`) feeds it from Zenoh and its CAN backend; the simulator's
//! in-process runner feeds it the same bytes and frames.

use handguide_protocol::can::CanFrame;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{BaseState, CmdSource, CmdVel, OdometryStatus};

use super::{BaseCore, WheelFault};
use crate::can::CanEvent;
use crate::estop::EStopGate;
use crate::inbox::{Counters, FreshnessWindow, Inbox};

const MS: u64 = 1_000_000;

/// What one step sends.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseStepOut {
    /// The wheel command frames (and a heartbeat when due), in order.
    pub frames: Vec<CanFrame>,
    /// `<ns>/base/state` (header to be stamped by the sender).
    pub state: BaseState,
}

/// The base node without its I/O: the [`BaseCore`], one inbox per command source, the
/// e-stop gate.
#[derive(Debug, Clone)]
pub struct BaseLoop {
    core: BaseCore,
    window: FreshnessWindow,
    cmd: [Option<Inbox<CmdVel>>; 4],
    estop: EStopGate,
    counters: Counters,
    /// The core's output buffer, kept between steps (its frame buffer is reused).
    scratch: Option<super::BaseOutput>,
}

impl BaseLoop {
    /// The loop of `core`: commands and e-stop resets must be fresh within `window`.
    pub fn new(core: BaseCore, window: FreshnessWindow) -> Self {
        BaseLoop {
            core,
            window,
            cmd: [None, None, None, None],
            estop: EStopGate::new(window),
            counters: Counters::default(),
            scratch: None,
        }
    }

    /// The core.
    pub fn core(&self) -> &BaseCore {
        &self.core
    }

    /// The core, for parameter changes between steps.
    pub fn core_mut(&mut self) -> &mut BaseCore {
        &mut self.core
    }

    /// A payload on `<ns>/cmd_vel/<source>` (`source` is the key's last chunk), received at
    /// `now_ns`. Returns the stamp of an accepted command (for latency statistics).
    pub fn on_cmd(&mut self, source: &str, bytes: &[u8], now_ns: u64) -> Option<u64> {
        let Ok(source) = source.parse::<CmdSource>() else {
            self.counters.incr("cmd_vel.unknown_source");
            return None;
        };
        let i = CmdSource::ALL
            .iter()
            .position(|s| *s == source)
            .unwrap_or(0);
        let window = self.window;
        let inbox = self.cmd[i].get_or_insert_with(|| Inbox::new(window));
        match inbox.accept(bytes, now_ns, &mut self.counters) {
            Ok(cmd) if cmd.source == source => {
                self.core.on_cmd(&cmd, now_ns);
                Some(cmd.header.stamp_ns)
            }
            Ok(_) => {
                self.counters.incr("cmd_vel.source_mismatch");
                None
            }
            Err(e) => {
                tracing::debug!(%source, error = %e, "command refused");
                None
            }
        }
    }

    /// A payload on `<ns>/estop`, received at `now_ns`. When it newly latches the e-stop the
    /// base does not wait for its tick: the stop frames to send now are returned.
    pub fn on_estop(&mut self, bytes: &[u8], now_ns: u64) -> Option<Vec<CanFrame>> {
        let e = self.estop.accept(bytes, now_ns)?;
        let was = self.core.estop_latched();
        self.core.on_estop(&e);
        (self.core.estop_latched() && !was).then(|| self.core.step(now_ns).frames)
    }

    /// One control step at `now_ns`: the CAN events read since the last step, in order,
    /// then the core's step.
    pub fn step(&mut self, events: impl IntoIterator<Item = CanEvent>, now_ns: u64) -> BaseStepOut {
        let mut out = BaseStepOut {
            frames: Vec::new(),
            state: self.core.state(),
        };
        self.step_into(events, now_ns, &mut out);
        out
    }

    /// [`BaseLoop::step`] into `out` (overwritten, its frame buffer reused): what the node
    /// and the simulator call every step, allocating nothing in steady state.
    pub fn step_into(
        &mut self,
        events: impl IntoIterator<Item = CanEvent>,
        now_ns: u64,
        result: &mut BaseStepOut,
    ) {
        if let Some(gap_ns) = self.core.stalled_for_ns(now_ns) {
            tracing::warn!(
                gap_ms = gap_ns / 1_000_000,
                "the base's own step came late (longer than the wheel timeout): wheels stopped, \
                 commands cleared, wheel supervision restarted (every module must be heard anew)"
            );
        }
        for ev in events {
            match ev {
                CanEvent::Frame(f) => self.core.on_can_frame(&f),
                CanEvent::Error {
                    bus_off,
                    description,
                } => {
                    tracing::warn!(%description, "CAN error frame");
                    self.core.on_can_error(bus_off);
                }
                CanEvent::Unsupported(_) => self.counters.incr(names::CAN_RX_INVALID),
            }
        }
        let odometry_before = self.core.odometry_status();
        let out = match &mut self.scratch {
            Some(out) => {
                self.core.step_into(now_ns, out);
                out
            }
            None => self.scratch.insert(self.core.step(now_ns)),
        };
        let odometry = self.core.odometry_status();
        if odometry != odometry_before {
            match odometry {
                OdometryStatus::Stale => {
                    tracing::warn!("wheel feedback stale: odometry held, twist reads zero")
                }
                OdometryStatus::Tracking => tracing::info!("odometry tracking"),
                OdometryStatus::NoFeedback => {}
            }
        }
        if out.refused {
            tracing::error!("wheel command refused by the output check; stop sent");
        }
        match out.new_wheel_fault {
            Some(WheelFault::Silent { node, silent_ns }) => tracing::warn!(
                wheel_node = node.get(),
                silent_ms = silent_ns / MS,
                "wheel module silent: all wheels stopped, latched until an e-stop reset"
            ),
            Some(WheelFault::Missing { node }) => tracing::error!(
                wheel_node = node.get(),
                "wheel module never heard from: the base drives nothing until every module \
                 has been heard"
            ),
            Some(WheelFault::BusOff) => tracing::warn!(
                "base CAN controller bus-off: all wheels stopped, latched until an e-stop reset"
            ),
            Some(WheelFault::Module { node, fault }) => tracing::warn!(
                wheel_node = node.get(),
                fault = ?fault,
                "wheel module in a fault of its own: all wheels stopped, latched until an e-stop \
                 reset (which resets the module)"
            ),
            None => {}
        }
        result.frames.clear();
        result.frames.extend_from_slice(&out.frames);
        result.state = self.core.state();
    }

    /// The stop batch sent at shutdown: zero speed, headings held, power stages disabled.
    pub fn shutdown_frames(&mut self) -> Vec<CanFrame> {
        self.core.shutdown_frames()
    }

    /// Every counter of the loop and its core (e-stop ones as `estop.*`).
    pub fn counters(&self) -> Counters {
        let mut all = self.counters.clone();
        for (n, v) in self.estop.counters.iter() {
            all.add(&format!("estop.{n}"), v);
        }
        for (n, v) in self.core.counters().iter() {
            all.add(n, v);
        }
        all
    }
}
