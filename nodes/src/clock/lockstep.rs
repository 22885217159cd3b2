//! The node side of lockstep simulation: a [`Clock`] that follows `<ns>/sim/clock` and
//! takes part in the lockstep protocol, and the [`Ticker`] every node loop waits on.
//!
//! Protocol (full argument in `docs/NODES.md`, "Lockstep simulation"):
//!
//! * The simulator publishes `SimClock(t_k)` for tick `k` after the CAN frames due by `t_k`.
//! * Participants are ordered (data-flow order, [`DEFAULT_ORDER`]: arm, teleop, guide, base).
//!   A node whose period divides `t_k` *steps* at `t_k` once it has heard `SimClock(t_k)`,
//!   the acknowledgement of `t_k` from every live participant before it in the order, and of
//!   the previous tick from every live participant after it. Its clock moves to `t_k` when
//!   its loop takes the step ([`Ticker::tick`] returns) and reads `t_k` until its next
//!   step, so whatever it handles between two steps is judged against its last step's time,
//!   whatever the arrival order: a message that arrives before the step is released (every
//!   message published before the acknowledgements that release it) is handled first (the
//!   node loops poll their subscribers before the ticker) at the previous step's time. The
//!   in-process runner (`handguide_sim::runner`) delivers by the same rule.
//! * When the step is over (the node loop asks for the next tick), it publishes
//!   `SimTickDone(t_next − 1 ns)` on `<ns>/sim/tick_done/<node>`, `t_next` being its next
//!   step time: an acknowledgement of `x` says "I have published everything I will publish
//!   stamped up to `x`", and a node publishes only at its steps, so the ticks between its
//!   steps need no message of their own (a 100 Hz node sends one acknowledgement per
//!   10 physics steps instead of ten). A tick heard between steps (joining) is
//!   acknowledged the same way at once. The simulator advances when every live participant
//!   has acknowledged the tick.
//! * A node that joins late first acknowledges `t − 1 ns` for the first tick `t` it hears
//!   (it has published nothing stamped before `t`), so nobody waits for its past.
//!
//! The same clock works when the simulator paces to wall time (`--realtime`): it simply
//! does not wait for the acknowledgements.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{SimClock, SimTickDone};
use handguide_protocol::{Header, NodeName};
use tokio::sync::mpsc;
use tokio::time::{Interval, MissedTickBehavior};
use zenoh::sample::SampleKind;

use crate::clock::{Clock, SimClockFollower};
use crate::io::{Counters, Publisher, decode_counted};

/// The lockstep order of this stack's nodes (data flow: joints → gamepad → estimates →
/// commands): the in-process runner's order.
pub const DEFAULT_ORDER: [&str; 4] = handguide_sim::runner::LOCKSTEP_ORDER;

enum Ctl {
    Register(u64),
    Done(u64),
}

/// What a node's [`Ticker`] gets from its [`LockstepClock`]: released steps, and the way
/// to say a step is over.
#[derive(Debug)]
pub struct TickSource {
    release: mpsc::UnboundedReceiver<u64>,
    ctl: mpsc::UnboundedSender<Ctl>,
    /// The node's clock, moved to a step's time when the loop takes the step.
    clock: SimClockFollower,
}

impl std::fmt::Debug for Ctl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ctl::Register(p) => write!(f, "Register({p})"),
            Ctl::Done(t) => write!(f, "Done({t})"),
        }
    }
}

/// A clock driven by the simulator that takes part in lockstep (see the module docs).
#[derive(Debug)]
pub struct LockstepClock {
    now: SimClockFollower,
    source: Mutex<Option<TickSource>>,
}

impl Clock for LockstepClock {
    fn now_ns(&self) -> u64 {
        self.now.now_ns()
    }

    fn tick_source(&self) -> Option<TickSource> {
        self.source.lock().ok().and_then(|mut s| s.take())
    }
}

struct Participant {
    me: String,
    order: Vec<String>,
    alive: BTreeSet<String>,
    acks: BTreeMap<String, u64>,
    latest: Option<u64>,
    acked: Option<u64>,
    period_ns: Option<u64>,
    in_step: Option<u64>,
    follower: SimClockFollower,
    release: mpsc::UnboundedSender<u64>,
    ack_pub: Publisher<SimTickDone>,
    me_name: NodeName,
}

impl Participant {
    fn position(&self, name: &str) -> Option<usize> {
        self.order.iter().position(|n| n == name)
    }

    /// The last instant before this node's next step after `t`: what it acknowledges when
    /// it is done with `t`.
    fn done_through(&self, t: u64) -> u64 {
        match self.period_ns {
            Some(p) => (t / p + 1).saturating_mul(p) - 1,
            None => t,
        }
    }

    async fn ack(&mut self, t: u64) {
        let msg = SimTickDone {
            header: Header::new(self.me_name.clone(), 0, t),
            tick_ns: t,
        };
        if let Err(e) = self.ack_pub.put(msg, t).await {
            tracing::warn!(error = %e, "lockstep acknowledgement not sent");
        }
    }

    fn ready(&self, t: u64) -> bool {
        let mine = self.position(&self.me);
        self.order.iter().enumerate().all(|(i, p)| {
            if *p == self.me || !self.alive.contains(p) {
                return true;
            }
            let acked = self.acks.get(p).copied();
            match mine {
                Some(m) if i < m => acked.is_some_and(|a| a >= t),
                _ => match self.acked {
                    Some(prev) => acked.is_some_and(|a| a >= prev),
                    None => true,
                },
            }
        })
    }

    /// Moves on as far as the state allows.
    async fn progress(&mut self) {
        while self.in_step.is_none() {
            let Some(t) = self.latest else { return };
            if self.acked.is_some_and(|a| a >= t) {
                return;
            }
            if self.acked.is_none() && t > 0 && self.period_ns.is_some() {
                // Joining: nothing of ours is stamped before t.
                self.ack(t - 1).await;
                self.acked = Some(t - 1);
            }
            let Some(p) = self.period_ns else {
                // No ticker yet (the node loop is starting): follow the clock but do not
                // acknowledge, so the simulator waits for the loop and the run starts the
                // same way whatever the start-up timing.
                self.follower.advance_to(t);
                return;
            };
            if !t.is_multiple_of(p) {
                let through = self.done_through(t);
                self.ack(through).await;
                self.acked = Some(through);
                continue;
            }
            if !self.ready(t) {
                return;
            }
            // The clock moves when the node loop takes the step (`Ticker::tick`).
            self.in_step = Some(t);
            if self.release.send(t).is_err() {
                return;
            }
        }
    }
}

impl LockstepClock {
    /// Subscribes to the simulator's clock, the acknowledgements and the liveliness tokens,
    /// and starts the participant task for node `me` with the lockstep `order`.
    pub async fn start(
        session: &zenoh::Session,
        keys: &KeySpace,
        me: &NodeName,
        order: &[&str],
    ) -> Result<Arc<LockstepClock>, zenoh::Error> {
        let clock_sub = session.declare_subscriber(keys.sim_clock()).await?;
        let ack_sub = session.declare_subscriber(keys.sim_tick_done_any()).await?;
        let alive_sub = session
            .liveliness()
            .declare_subscriber(keys.alive_any())
            .history(true)
            .await?;
        let ack_pub = Publisher::declare(session, keys.sim_tick_done(me), me.clone()).await?;
        let (release_tx, release_rx) = mpsc::unbounded_channel();
        let (ctl_tx, mut ctl_rx) = mpsc::unbounded_channel();
        let follower = SimClockFollower::new();
        let mut p = Participant {
            me: me.as_str().to_owned(),
            order: order.iter().map(|s| (*s).to_owned()).collect(),
            alive: BTreeSet::new(),
            acks: BTreeMap::new(),
            latest: None,
            acked: None,
            period_ns: None,
            in_step: None,
            follower: follower.clone(),
            release: release_tx,
            ack_pub,
            me_name: me.clone(),
        };
        tokio::spawn(async move {
            let mut counters = Counters::default();
            loop {
                tokio::select! {
                    c = ctl_rx.recv() => match c {
                        Some(Ctl::Register(period)) => p.period_ns = Some(period.max(1)),
                        Some(Ctl::Done(t)) => {
                            if p.in_step == Some(t) {
                                p.in_step = None;
                                let through = p.done_through(t);
                                p.ack(through).await;
                                p.acked = Some(through);
                            }
                        }
                        None => break,
                    },
                    s = clock_sub.recv_async() => {
                        let Ok(s) = s else { break };
                        if let Some(m) = decode_counted::<SimClock>(&s.payload().to_bytes(), &mut counters) {
                            let t = m.sim_time_ns;
                            if p.latest == Some(t)
                                && let Some(a) = p.acked.filter(|a| *a >= t)
                                && p.in_step.is_none()
                            {
                                // A tick heard again: the simulator is waiting
                                // (retransmission); say it again.
                                p.ack(a).await;
                            }
                            if p.latest.is_none_or(|l| t > l) {
                                p.latest = Some(t);
                            }
                        }
                    }
                    s = ack_sub.recv_async() => {
                        let Ok(s) = s else { break };
                        if let Some(m) = decode_counted::<SimTickDone>(&s.payload().to_bytes(), &mut counters) {
                            let e = p.acks.entry(m.header.source.as_str().to_owned()).or_insert(0);
                            *e = (*e).max(m.tick_ns);
                        }
                    }
                    s = alive_sub.recv_async() => {
                        let Ok(s) = s else { break };
                        if let Some(name) = s.key_expr().as_str().rsplit('/').next() {
                            match s.kind() {
                                SampleKind::Put => { p.alive.insert(name.to_owned()); }
                                SampleKind::Delete => {
                                    p.alive.remove(name);
                                    p.acks.remove(name);
                                }
                            }
                        }
                    }
                }
                p.progress().await;
            }
        });
        Ok(Arc::new(LockstepClock {
            now: follower.clone(),
            source: Mutex::new(Some(TickSource {
                release: release_rx,
                ctl: ctl_tx,
                clock: follower,
            })),
        }))
    }
}

/// What a node loop waits on for its next control step: a wall-clock interval, or the
/// simulator's released steps in lockstep. Cancel-safe (use it in `select!`).
#[derive(Debug)]
pub enum Ticker {
    /// Wall time (missed ticks are skipped).
    Wall(Interval),
    /// Steps released by the lockstep participant.
    Sim {
        /// Released steps and the done channel.
        source: TickSource,
        /// The step in progress (acknowledged when the next tick is asked for).
        in_step: Option<u64>,
    },
}

impl Ticker {
    /// A ticker of `period` for a node reading `clock`: simulator-driven when the clock
    /// takes part in lockstep, wall time otherwise.
    pub fn new(clock: &Arc<dyn Clock>, period: Duration) -> Ticker {
        match clock.tick_source() {
            Some(source) => {
                let ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX);
                let _ = source.ctl.send(Ctl::Register(ns));
                Ticker::Sim {
                    source,
                    in_step: None,
                }
            }
            None => {
                let mut i = tokio::time::interval(period);
                i.set_missed_tick_behavior(MissedTickBehavior::Skip);
                Ticker::Wall(i)
            }
        }
    }

    /// Waits for the next step. In lockstep, asking for it ends the previous step.
    pub async fn tick(&mut self) {
        match self {
            Ticker::Wall(i) => {
                i.tick().await;
            }
            Ticker::Sim { source, in_step } => {
                if let Some(t) = in_step.take() {
                    let _ = source.ctl.send(Ctl::Done(t));
                }
                match source.release.recv().await {
                    Some(t) => {
                        source.clock.advance_to(t);
                        *in_step = Some(t);
                    }
                    None => std::future::pending::<()>().await,
                }
            }
        }
    }
}
