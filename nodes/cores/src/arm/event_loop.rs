//! The arm node's loop body, pure: what the node does with each input (an e-stop message,
//! the CAN events read since the last tick) and at each control tick. The node shell
//! (`handguide node arm`) feeds it from Zenoh and its CAN backend; the simulator's
//! in-process runner feeds it the same bytes and frames.

use handguide_protocol::can::CanFrame;
use handguide_protocol::msg::EStopAction;
use handguide_protocol::msg::diag::names;

use super::{ArmCore, ArmTick};
use crate::can::CanEvent;
use crate::estop::EStopGate;
use crate::inbox::{Counters, FreshnessWindow};

/// The arm node without its I/O: the [`ArmCore`] and its e-stop gate.
#[derive(Debug, Clone)]
pub struct ArmLoop {
    core: ArmCore,
    estop: EStopGate,
    counters: Counters,
}

impl ArmLoop {
    /// The loop of `core`; e-stop resets must be fresh within `estop_window`.
    pub fn new(core: ArmCore, estop_window: FreshnessWindow) -> Self {
        ArmLoop {
            core,
            estop: EStopGate::new(estop_window),
            counters: Counters::default(),
        }
    }

    /// The core.
    pub fn core(&self) -> &ArmCore {
        &self.core
    }

    /// The core, for parameter changes between ticks.
    pub fn core_mut(&mut self) -> &mut ArmCore {
        &mut self.core
    }

    /// A payload on `<ns>/estop`, received at `now_ns` (the next tick sends the stop).
    pub fn on_estop(&mut self, bytes: &[u8], now_ns: u64) {
        if let Some(e) = self.estop.accept(bytes, now_ns) {
            if e.action == EStopAction::Reset && self.core.estop_latched() {
                tracing::info!("joints started again");
            }
            self.core.on_estop(&e);
        }
    }

    /// One control tick at `now_ns`: the CAN events read since the last tick, in order,
    /// then the core's tick.
    pub fn step(&mut self, events: impl IntoIterator<Item = CanEvent>, now_ns: u64) -> ArmTick {
        let mut out = ArmTick::default();
        self.step_into(events, now_ns, &mut out);
        out
    }

    /// [`ArmLoop::step`] into `out` (cleared first), reusing its buffers: what the node and
    /// the simulator call every tick, allocating nothing in steady state.
    pub fn step_into(
        &mut self,
        events: impl IntoIterator<Item = CanEvent>,
        now_ns: u64,
        out: &mut ArmTick,
    ) {
        for ev in events {
            match ev {
                CanEvent::Frame(f) => self.core.on_can_frame(&f, now_ns),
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
        self.core.tick_into(now_ns, out);
    }

    /// Every joint to its safe state (sent at shutdown).
    pub fn shutdown_frames(&self) -> Vec<CanFrame> {
        self.core.shutdown_frames()
    }

    /// Every counter of the loop and its core (e-stop ones as `estop.*`).
    pub fn counters(&self) -> Counters {
        let mut all = Counters::default();
        for (n, v) in self.estop.counters.iter() {
            all.add(&format!("estop.{n}"), v);
        }
        for (n, v) in self.core.counters().iter().chain(self.counters.iter()) {
            all.add(n, v);
        }
        all
    }
}
