//! The guide node's loop body, pure: both arms' joint-state payloads in (checked at the
//! door: a joint state older than the staleness limit is useless), the guide's command and
//! the wrenches out at each step. The node shell (`handguide node guide`) feeds it from
//! Zenoh; the simulator's in-process runner feeds it the same bytes.

use handguide_protocol::msg::{ArmSide, ArmWrench, CmdSource, CmdVel, JointState};
use handguide_protocol::{Header, NodeName};

use super::GuideCore;
use crate::inbox::{Counters, FreshnessWindow, Inbox};

/// What one step publishes (headers to be stamped by the sender).
#[derive(Debug, Clone, PartialEq)]
pub struct GuideOutput {
    /// `<ns>/cmd_vel/guide`; `None`: publish nothing (both arms stale).
    pub cmd: Option<CmdVel>,
    /// `<ns>/torso/arm/<side>/wrench` of each fresh arm, `[left, right]`.
    pub wrenches: [Option<ArmWrench>; 2],
}

/// The guide node without its I/O: the [`GuideCore`] and its joint-state inboxes.
#[derive(Debug, Clone)]
pub struct GuideLoop {
    core: GuideCore,
    inbox: [Inbox<JointState>; 2],
    counters: Counters,
    silent: bool,
}

fn placeholder() -> NodeName {
    NodeName::new("guide").unwrap_or_else(|_| unreachable!("\"guide\" is a valid node name"))
}

impl GuideLoop {
    /// The loop of `core`: joint states older than its staleness limit or stamped more than
    /// `max_future_ns` ahead of the node's clock are refused.
    pub fn new(core: GuideCore, max_future_ns: u64) -> Self {
        let window = FreshnessWindow {
            max_age_ns: core.config().stale_ns,
            max_future_ns,
        };
        GuideLoop {
            core,
            inbox: [Inbox::new(window), Inbox::new(window)],
            counters: Counters::default(),
            silent: true,
        }
    }

    /// The core.
    pub fn core(&self) -> &GuideCore {
        &self.core
    }

    /// The core, for parameter changes between steps.
    pub fn core_mut(&mut self) -> &mut GuideCore {
        &mut self.core
    }

    /// A payload on `side`'s joint-state key, received at `now_ns`. Returns the stamp of an
    /// accepted joint state (for latency statistics).
    pub fn on_joint_state(&mut self, side: ArmSide, bytes: &[u8], now_ns: u64) -> Option<u64> {
        let i = ArmSide::BOTH.iter().position(|s| *s == side).unwrap_or(0);
        match self.inbox[i].accept(bytes, now_ns, &mut self.counters) {
            Ok(js) if js.side == side => {
                self.core.on_joint_state(&js, now_ns);
                Some(js.header.stamp_ns)
            }
            Ok(_) => {
                self.counters.incr("joint_state.side_mismatch");
                None
            }
            Err(e) => {
                tracing::debug!(%side, error = %e, "joint state refused");
                None
            }
        }
    }

    /// One step at `now_ns`.
    pub fn step(&mut self, now_ns: u64) -> GuideOutput {
        let out = self.core.step(now_ns);
        let cmd = out.cmd.map(|t| CmdVel {
            header: Header::new(placeholder(), 0, now_ns),
            source: CmdSource::Guide,
            x_mps: t.x_mps,
            y_mps: t.y_mps,
            yaw_radps: t.yaw_radps,
        });
        match (&cmd, self.silent) {
            (Some(_), true) => tracing::info!("fresh joint states: publishing guide commands"),
            (None, false) => tracing::warn!("both arms' joint states stale: no guide commands"),
            _ => {}
        }
        self.silent = cmd.is_none();
        GuideOutput {
            cmd,
            wrenches: out.wrenches,
        }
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
