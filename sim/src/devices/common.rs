//! What both module kinds share: the state machine, the two watchdogs, the heartbeat and
//! the feedback schedule, and the first sorting of received frames.

use handguide_protocol::can::heartbeat::Heartbeat;
use handguide_protocol::can::id::{NODE_COMMAND_ID, split_id};
use handguide_protocol::can::{
    CanFrame, DeviceFrame, FaultCode, FunctionCode, NodeAction, NodeCommand, NodeId, NodeState,
};

use super::{MAX_FEEDBACK_CATCH_UP, ModuleCounters, ModuleTiming};

/// What a received frame is to a module, once the core has handled its part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Addressed {
    /// Carries this module's node id with this raw function code: the emulator decodes it.
    Mine(u8),
    /// Handled by the core (node command, host heartbeat) or not for this module.
    Done,
}

/// The shared part of a module.
#[derive(Debug, Clone)]
pub(super) struct ModuleCore {
    node: NodeId,
    host: NodeId,
    timing: ModuleTiming,
    state: NodeState,
    fault: FaultCode,
    heartbeat_counter: u8,
    next_heartbeat_ns: Option<u64>,
    next_feedback_ns: Option<u64>,
    /// Last valid command since entering `Operational`; `None` disarms the watchdog.
    last_command_ns: Option<u64>,
    last_host_heartbeat_ns: Option<u64>,
    counters: ModuleCounters,
}

impl ModuleCore {
    pub(super) fn new(node: NodeId, host: NodeId, timing: ModuleTiming) -> Self {
        ModuleCore {
            node,
            host,
            timing,
            state: NodeState::Boot,
            fault: FaultCode::None,
            heartbeat_counter: 0,
            next_heartbeat_ns: None,
            next_feedback_ns: None,
            last_command_ns: None,
            last_host_heartbeat_ns: None,
            counters: ModuleCounters::default(),
        }
    }

    pub(super) fn node(&self) -> NodeId {
        self.node
    }

    pub(super) fn state(&self) -> NodeState {
        self.state
    }

    pub(super) fn fault(&self) -> FaultCode {
        self.fault
    }

    pub(super) fn counters(&self) -> &ModuleCounters {
        &self.counters
    }

    pub(super) fn counters_mut(&mut self) -> &mut ModuleCounters {
        &mut self.counters
    }

    /// Operational with a valid command received since: the stored command is current.
    pub(super) fn following(&self) -> bool {
        self.state == NodeState::Operational && self.last_command_ns.is_some()
    }

    /// Enters `Fault` with `code` unless already there (the first fault is the cause).
    pub(super) fn enter_fault(&mut self, code: FaultCode) {
        if code == FaultCode::None || self.state == NodeState::Fault {
            return;
        }
        self.state = NodeState::Fault;
        self.fault = code;
        self.last_command_ns = None;
        self.counters.faults += 1;
    }

    fn command_deadline_ns(&self) -> Option<u64> {
        if self.state != NodeState::Operational {
            return None;
        }
        self.last_command_ns
            .map(|t| t.saturating_add(self.timing.command_timeout_ns))
    }

    fn host_deadline_ns(&self) -> Option<u64> {
        if self.state == NodeState::Fault {
            return None;
        }
        let timeout = self.timing.host_timeout_ns?;
        self.last_host_heartbeat_ns
            .map(|t| t.saturating_add(timeout))
    }

    /// Trips the watchdogs whose deadline is at or before `now_ns`, earliest first.
    pub(super) fn check_timeouts(&mut self, now_ns: u64) {
        // The earliest due; of two due at once, the command timeout (`min_by_key` keeps the
        // first of equals). No allocation: this runs for every frame a module sees.
        let due = [
            self.command_deadline_ns()
                .map(|t| (t, FaultCode::CommandTimeout)),
            self.host_deadline_ns().map(|t| (t, FaultCode::HostSilent)),
        ]
        .into_iter()
        .flatten()
        .filter(|(t, _)| *t <= now_ns)
        .min_by_key(|(t, _)| *t);
        if let Some((_, code)) = due {
            self.enter_fault(code);
        }
    }

    /// Counts `frame`, trips the watchdogs due by `at_ns`, handles node commands and the
    /// host's heartbeat, and says whether the emulator has to look at the frame.
    pub(super) fn dispatch(&mut self, frame: &CanFrame, at_ns: u64) -> Addressed {
        self.counters.frames_seen += 1;
        self.check_timeouts(at_ns);
        if frame.id() == NODE_COMMAND_ID {
            match NodeCommand::decode(frame) {
                Ok(cmd) if cmd.applies_to(self.node) => self.node_command(cmd),
                Ok(_) => {}
                Err(_) => self.counters.rx_invalid += 1,
            }
            return Addressed::Done;
        }
        let (function, node) = split_id(frame.id());
        if node == self.host.get() && function == FunctionCode::Heartbeat as u8 {
            match Heartbeat::decode(frame) {
                Ok(_) => self.host_heartbeat(at_ns),
                Err(_) => self.counters.rx_invalid += 1,
            }
            return Addressed::Done;
        }
        if node == self.node.get() {
            Addressed::Mine(function)
        } else {
            Addressed::Done
        }
    }

    fn host_heartbeat(&mut self, at_ns: u64) {
        self.last_host_heartbeat_ns = Some(at_ns);
        if self.state == NodeState::Boot {
            self.state = NodeState::Operational;
        }
    }

    fn node_command(&mut self, cmd: NodeCommand) {
        self.counters.node_commands += 1;
        match cmd.action {
            NodeAction::Start => {
                if matches!(self.state, NodeState::Boot | NodeState::Stopped) {
                    self.state = NodeState::Operational;
                    self.last_command_ns = None;
                }
            }
            NodeAction::Stop => {
                if self.state != NodeState::Fault {
                    self.state = NodeState::Stopped;
                    self.last_command_ns = None;
                }
            }
            NodeAction::ResetFault => {
                if self.state == NodeState::Fault {
                    self.state = NodeState::Stopped;
                    self.fault = FaultCode::None;
                }
            }
        }
    }

    /// Takes a valid, in-range command received at `at_ns`: true if the emulator must apply
    /// it (the module is, or now becomes, operational), false if it is refused.
    pub(super) fn accept_command(&mut self, at_ns: u64) -> bool {
        match self.state {
            NodeState::Boot | NodeState::Operational => {
                self.state = NodeState::Operational;
                self.last_command_ns = Some(at_ns);
                self.counters.commands_applied += 1;
                true
            }
            NodeState::Stopped | NodeState::Fault => {
                self.counters.rx_ignored += 1;
                false
            }
        }
    }

    /// Runs the watchdogs to `now_ns` and returns the heartbeat due, if any (a missed one is
    /// not sent late: the next goes out on the period grid).
    pub(super) fn poll_heartbeat(&mut self, now_ns: u64) -> Option<(u64, CanFrame)> {
        self.check_timeouts(now_ns);
        let period = self.timing.heartbeat_period_ns;
        let next = *self
            .next_heartbeat_ns
            .get_or_insert(now_ns.saturating_add(self.timing.phase_ns));
        if period == 0 || next > now_ns {
            return None;
        }
        let missed = (now_ns - next) / period;
        self.next_heartbeat_ns = Some(next + (missed + 1) * period);
        let hb = Heartbeat {
            state: self.state,
            fault: self.fault,
            counter: self.heartbeat_counter,
        };
        self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1);
        match hb.encode(self.node) {
            Ok(frame) => {
                self.counters.heartbeats_sent += 1;
                Some((next, frame))
            }
            Err(_) => {
                self.counters.tx_encode_errors += 1;
                None
            }
        }
    }

    /// The instants at which feedback is due up to `now_ns` (at most
    /// [`MAX_FEEDBACK_CATCH_UP`]; older ones are skipped and counted).
    pub(super) fn poll_feedback(&mut self, now_ns: u64) -> Vec<u64> {
        let period = self.timing.feedback_period_ns;
        let next = *self
            .next_feedback_ns
            .get_or_insert(now_ns.saturating_add(self.timing.phase_ns));
        if period == 0 || next > now_ns {
            return Vec::new();
        }
        let due = (now_ns - next) / period + 1;
        self.next_feedback_ns = Some(next + due * period);
        let sent = due.min(u64::from(MAX_FEEDBACK_CATCH_UP));
        self.counters.feedback_skipped += due - sent;
        (due - sent..due).map(|k| next + k * period).collect()
    }

    pub(super) fn next_due_ns(&self) -> Option<u64> {
        let frames = [self.next_heartbeat_ns, self.next_feedback_ns];
        if frames.iter().any(Option::is_none) {
            // Not polled yet: it will start its schedule at the first poll.
            return Some(0);
        }
        frames
            .into_iter()
            .chain([self.command_deadline_ns(), self.host_deadline_ns()])
            .flatten()
            .min()
    }

    pub(super) fn restart(&mut self, now_ns: u64) {
        let counters = self.counters;
        *self = ModuleCore::new(self.node, self.host, self.timing);
        self.counters = counters;
        self.next_heartbeat_ns = Some(now_ns.saturating_add(self.timing.phase_ns));
        self.next_feedback_ns = Some(now_ns.saturating_add(self.timing.phase_ns));
    }
}
