//! The teleop node's loop body, pure: gamepad input (a real device's evdev events, or the
//! simulator's gamepad on `<ns>/sim/gamepad`) in, the teleop command out at each step. The
//! node shell (`handguide node teleop`) feeds it from its device reader or Zenoh; the
//! simulator's in-process runner feeds it the same bytes.

use handguide_protocol::msg::{CmdSource, CmdVel, SimGamepad};
use handguide_protocol::{Header, NodeName};

use super::TeleopCore;
use super::input::RawEvent;
use crate::inbox::{Counters, FreshnessWindow, Inbox};

const MS: u64 = 1_000_000;

/// Freshness of the simulated gamepad's messages at the teleop node: stamped at most 100 ms
/// behind or 20 ms ahead of the node's clock (as every other command path).
pub const SIM_GAMEPAD_WINDOW: FreshnessWindow = FreshnessWindow {
    max_age_ns: 100 * MS,
    max_future_ns: 20 * MS,
};

/// The teleop node without its I/O.
#[derive(Debug, Clone)]
pub struct TeleopLoop {
    core: TeleopCore,
    sim: Inbox<SimGamepad>,
    counters: Counters,
}

fn placeholder() -> NodeName {
    NodeName::new("teleop").unwrap_or_else(|_| unreachable!("\"teleop\" is a valid node name"))
}

impl TeleopLoop {
    /// The loop of `core`; simulated gamepad messages must be fresh within `window`.
    pub fn new(core: TeleopCore, window: FreshnessWindow) -> Self {
        TeleopLoop {
            core,
            sim: Inbox::new(window),
            counters: Counters::default(),
        }
    }

    /// The core.
    pub fn core(&self) -> &TeleopCore {
        &self.core
    }

    /// The core, for device events and parameter changes between steps.
    pub fn core_mut(&mut self) -> &mut TeleopCore {
        &mut self.core
    }

    /// A payload on `<ns>/sim/gamepad`, received at `now_ns`: the first accepted one attaches
    /// the simulated gamepad, every accepted one hands its events to the core.
    pub fn on_sim_gamepad(&mut self, bytes: &[u8], now_ns: u64) {
        match self.sim.accept(bytes, now_ns, &mut self.counters) {
            Ok(m) => {
                if !self.core.connected() {
                    tracing::info!("simulated gamepad attached");
                    self.core.on_connected(now_ns);
                }
                let events: Vec<RawEvent> = m
                    .events
                    .iter()
                    .map(|e| RawEvent::new(e.kind, e.code, e.value))
                    .collect();
                self.core.on_events(&events, now_ns);
            }
            Err(e) => tracing::debug!(error = %e, "simulated gamepad message refused"),
        }
    }

    /// One step at `now_ns`: the command to publish, if any.
    pub fn step(&mut self, now_ns: u64) -> Option<CmdVel> {
        self.core.step(now_ns).map(|t| CmdVel {
            header: Header::new(placeholder(), 0, now_ns),
            source: CmdSource::Teleop,
            x_mps: t.x_mps,
            y_mps: t.y_mps,
            yaw_radps: t.yaw_radps,
        })
    }

    /// Every counter of the loop and its core.
    pub fn counters(&self) -> Counters {
        let mut all = self.counters.clone();
        for (n, v) in self.core.counters().iter() {
            all.add(n, v);
        }
        all
    }
}
