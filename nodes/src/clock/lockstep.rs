//! The node side of lockstep simulation: a [`Clock`] that follows `<ns>/sim/clock` and
//! takes part in the lockstep protocol, and the [`Ticker`] every node loop waits on.
//!
//! Protocol (full argument in `docs/NODES.md`, "Lockstep simulation"):
//!
//! * The simulator publishes `SimClock(t_k)` for tick `k` after the CAN frames due by `t_k`;
//!   in lockstep only for the ticks somebody waits for (a tick every live participant has
//!   acknowledged or promised is left out: the arm takes it with the next published one).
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
//!   10 physics steps instead of ten). A node running straight on into its next step
//!   sends only the later acknowledgement (`Participant::take_ack`). A tick heard between
//!   steps (joining) is acknowledged the same way at once. The simulator advances when
//!   every live participant has acknowledged the tick.
//! * A node that joins late first acknowledges `t − 1 ns` for the first tick `t` it hears
//!   (it has published nothing stamped before `t`), so nobody waits for its past.
//! * While it waits, the simulator publishes the tick's clock again every 20 ms; a node that
//!   hears a tick again publishes its latest acknowledgement again, whatever it covers. A
//!   node that joined after that acknowledgement was put never got it (Zenoh routes a
//!   publication to the subscribers it knows when it is put), and a joining predecessor
//!   needs its successors' acknowledgements of the previous tick to step.
//!
//! The same clock works when the simulator paces to wall time (`--realtime`): it simply
//! does not wait for the acknowledgements. The clock may then overtake a step before the
//! node could take it; the node takes it late, at its own time (never skips it), and takes
//! the latest step its predecessors have covered, not the latest the clock has reached
//! (docs/NODES.md, "Running the simulation": both rules were once wrong).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{SimClock, SimTickDone};
use handguide_protocol::{Header, NodeName, codec};
use tokio::sync::mpsc;
use tokio::time::{Interval, MissedTickBehavior};
use zenoh::sample::SampleKind;

use crate::clock::deadline::DeadlineTicker;
use crate::clock::{Clock, SimClockFollower};
use crate::io::{Counters, Publisher};

/// The lockstep order of this stack's nodes (data flow: joints → gamepad → estimates →
/// commands): the in-process runner's order.
pub const DEFAULT_ORDER: [&str; 4] = handguide_sim::runner::LOCKSTEP_ORDER;

/// How far past what its successors have covered a node may step when the simulator
/// paces to wall time (in lockstep a node never gets that far ahead). With the successor
/// periods of the deployed stack (10 ms: guide and base; 20 ms: teleop) this keeps every
/// message at most 20 ms ahead of its receiver's clock, the deployed `max_future_ms`
/// (docs/NODES.md, "Running the simulation"). When acknowledgements take longer than the
/// lead allows (about 3 ms each here), the nodes fall behind the clock rather than refuse
/// each other's messages.
pub const REALTIME_LEAD_NS: u64 = 10_000_000;

/// Why a freshness window of `max_future_ms` is too narrow for a node stepping every
/// `period_ns` on the simulator's clock, if it is. Paced to wall time, a message reaches a
/// node up to its own period plus [`REALTIME_LEAD_NS`] ahead of its clock; a window
/// narrower than that refuses messages that are on time. Node configs with `clock = "sim"`
/// are refused at start-up with this reason.
pub fn sim_window_too_narrow(period_ns: u64, max_future_ms: u64) -> Option<String> {
    let min_ms = period_ns
        .saturating_add(REALTIME_LEAD_NS)
        .div_ceil(1_000_000);
    (max_future_ms < min_ms).then(|| {
        format!(
            "{max_future_ms} ms is narrower than {min_ms} ms, the node's period ({} ms) plus              the realtime lead ({} ms): on the simulator's clock (`clock = \"sim\"`) messages              arrive up to that far ahead when it paces to wall time, and would be refused              (docs/NODES.md, \"Realtime\")",
            period_ns as f64 / 1e6,
            REALTIME_LEAD_NS / 1_000_000
        )
    })
}

/// What the participant hears, handed over from Zenoh's receive callbacks (decoded there)
/// to the node loop's ticker, in arrival order.
enum Heard {
    Clock(u64),
    Ack(NodeName, u64),
    /// A liveliness token of a node: appeared (`true`) or went.
    Alive(String, bool),
    /// A node's lockstep ready token ([`MeshTokens`]): appeared or went.
    Ready(String, bool),
    /// A clock or acknowledgement that did not decode: the counter it counts in.
    Undecodable(&'static str),
}

/// One acknowledgement to publish: `SimTickDone { tick_ns, sim_quiet_through_ns }`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Ack {
    tick_ns: u64,
    quiet_through_ns: Option<u64>,
}

/// A node's side of the lockstep protocol, run by its [`Ticker`] in the node loop's own
/// task: what Zenoh's callbacks heard, the [`Participant`] state machine, its
/// acknowledgements and mesh tokens. Until the loop creates its ticker, what is heard
/// waits in the channel (every lockstep node creates one at start-up).
pub struct TickSource {
    me: NodeName,
    participant: Participant,
    heard: mpsc::UnboundedReceiver<Heard>,
    release: mpsc::UnboundedReceiver<u64>,
    ack_pub: Publisher<SimTickDone>,
    mesh: MeshTokens,
    /// The node loop registered and its ready token is not declared yet.
    mesh_due: bool,
    /// A step released and not yet taken: the loop polls its inputs first.
    released: Option<u64>,
    /// Clocks and acknowledgements that did not decode, by counter.
    counters: Counters,
    /// The node's clock, moved to a step's time when the loop takes the step.
    clock: SimClockFollower,
    /// Held for their callbacks: dropping them undeclares them.
    _subscribers: [zenoh::pubsub::Subscriber<()>; 4],
}

impl std::fmt::Debug for TickSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TickSource")
            .field("me", &self.me)
            .field("released", &self.released)
            .field("now_ns", &self.clock.now_ns())
            .finish_non_exhaustive()
    }
}

impl TickSource {
    /// The node loop created its ticker: it steps every `period_ns`.
    fn register(&mut self, period_ns: u64) {
        self.participant.on_register(period_ns);
        self.mesh_due = true;
    }

    async fn hear(&mut self, h: Heard) {
        match h {
            Heard::Clock(t) => self.participant.on_clock(t),
            Heard::Ack(source, t) => self.participant.on_ack(source.as_str(), t),
            Heard::Alive(name, put) => self.participant.on_alive(&name, put),
            Heard::Ready(name, put) => self.mesh.on_ready(&name, put).await,
            Heard::Undecodable(counter) => self.counters.incr(counter),
        }
    }

    /// Publishes the acknowledgement due now, if any.
    async fn publish_ack(&mut self) {
        if let Some(a) = self.participant.take_ack() {
            let t = a.tick_ns;
            let msg = SimTickDone {
                header: Header::new(self.me.clone(), 0, t),
                tick_ns: t,
                sim_quiet_through_ns: a.quiet_through_ns,
            };
            if let Err(e) = self.ack_pub.put(msg, t).await {
                self.counters
                    .incr(handguide_protocol::msg::diag::names::TX_DROPPED);
                tracing::warn!(error = %e, "lockstep acknowledgement not sent");
            }
        }
    }

    /// Runs the protocol until the participant releases a step, and returns it.
    /// Cancel-safe: a step released when the future is dropped is kept for the next call.
    ///
    /// A released step is returned only after the task has been polled once more. The
    /// message that releases a step (the clock, a predecessor's acknowledgement) arrived
    /// on its link after everything its sender published for the step, and those messages
    /// are in the node's data subscribers by now; the node loop polls them before its
    /// ticker (`select!` with `biased`), so yielding once lets it consume them, against
    /// the frozen clock, before the step.
    async fn next_step(&mut self) -> u64 {
        if self.mesh_due {
            self.mesh_due = false;
            self.mesh.on_register().await;
        }
        loop {
            if let Some(t) = self.released.take() {
                return t;
            }
            while let Ok(h) = self.heard.try_recv() {
                self.hear(h).await;
            }
            self.participant.progress();
            self.publish_ack().await;
            if let Ok(t) = self.release.try_recv() {
                self.released = Some(t);
                tokio::task::yield_now().await;
                continue;
            }
            match self.heard.recv().await {
                Some(h) => self.hear(h).await,
                None => std::future::pending::<()>().await,
            }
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

/// One node's side of the protocol as a state machine with no I/O: events in (the
/// simulator's clock, acknowledgements, liveliness, the loop's registration and "step
/// over"), released steps out on `release`, acknowledgements to publish in `outbox`.
struct Participant {
    me: String,
    order: Vec<String>,
    alive: BTreeSet<String>,
    acks: BTreeMap<String, u64>,
    latest: Option<u64>,
    acked: Option<u64>,
    /// The promise sent with the latest acknowledgement, if any.
    acked_quiet: Option<u64>,
    period_ns: Option<u64>,
    in_step: Option<u64>,
    follower: SimClockFollower,
    release: mpsc::UnboundedSender<u64>,
    /// Acknowledgements to publish, in order.
    outbox: Vec<Ack>,
}

impl Participant {
    fn new(
        me: &str,
        order: &[&str],
        follower: SimClockFollower,
        release: mpsc::UnboundedSender<u64>,
    ) -> Participant {
        Participant {
            me: me.to_owned(),
            order: order.iter().map(|s| (*s).to_owned()).collect(),
            alive: BTreeSet::new(),
            acks: BTreeMap::new(),
            latest: None,
            acked: None,
            acked_quiet: None,
            period_ns: None,
            in_step: None,
            follower,
            release,
            outbox: Vec::new(),
        }
    }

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

    fn ack(&mut self, t: u64) {
        self.ack_promising(t, None);
    }

    /// Acknowledges `t` and promises nothing the simulator reads through `quiet` (kept only
    /// if it goes beyond `t`).
    fn ack_promising(&mut self, t: u64, quiet: Option<u64>) {
        let quiet = quiet.filter(|q| *q > t);
        self.acked = Some(t);
        self.acked_quiet = quiet;
        self.outbox.push(Ack {
            tick_ns: t,
            quiet_through_ns: quiet,
        });
    }

    /// The node loop created its ticker: it steps every `period_ns`.
    fn on_register(&mut self, period_ns: u64) {
        self.period_ns = Some(period_ns.max(1));
    }

    /// The node loop asked for its next tick: the step at `t` is over; it sends nothing
    /// the simulator reads before `quiet_until` (if given).
    fn on_done(&mut self, t: u64, quiet_until: Option<u64>) {
        if self.in_step == Some(t) {
            self.in_step = None;
            let through = self.done_through(t);
            self.ack_promising(through, quiet_until.map(|q| q.saturating_sub(1)));
        }
    }

    /// `SimClock(t)` heard.
    fn on_clock(&mut self, t: u64) {
        if self.latest == Some(t)
            && let Some(a) = self.acked
        {
            // A tick heard again: the simulator is waiting, for us or for somebody who may
            // not have heard our latest acknowledgement (a peer that joined after we sent
            // it: Zenoh routes a publication only to the subscribers known when it is
            // put). Say it again, whatever it is: a successor's acknowledgement of the
            // previous tick is what a joining predecessor needs to step this one.
            self.outbox.push(Ack {
                tick_ns: a,
                quiet_through_ns: self.acked_quiet,
            });
        }
        if self.latest.is_none_or(|l| t > l) {
            self.latest = Some(t);
        }
    }

    /// The acknowledgement to publish now, if any: the latest in the outbox, once no step
    /// is in progress. While the node runs straight on from one step into the next (the
    /// arm taking the ticks up to the simulator's next published one), each step's
    /// acknowledgement is superseded by the next before anybody could use it (nobody waits
    /// for this node meanwhile: the simulator has its promise, and its successors wait for
    /// a step it has not reached), so only the last goes out: one per burst instead of one
    /// per step. Acknowledgements only grow, so the latest covers every one it replaces.
    fn take_ack(&mut self) -> Option<Ack> {
        if self.in_step.is_some() {
            return None;
        }
        let latest = self.outbox.pop();
        self.outbox.clear();
        latest
    }

    /// `SimTickDone(tick)` heard from `source`.
    fn on_ack(&mut self, source: &str, tick_ns: u64) {
        // A known source's entry is updated in place: no key allocated per acknowledgement.
        match self.acks.get_mut(source) {
            Some(e) => *e = (*e).max(tick_ns),
            None => {
                self.acks.insert(source.to_owned(), tick_ns);
            }
        }
    }

    /// A liveliness token of `name` appeared (`true`) or went.
    fn on_alive(&mut self, name: &str, alive: bool) {
        if alive {
            self.alive.insert(name.to_owned());
        } else {
            self.alive.remove(name);
            self.acks.remove(name);
        }
    }

    /// The latest instant every live predecessor has acknowledged (`u64::MAX` with none);
    /// `None` while one has acknowledged nothing yet.
    fn predecessors_covered(&self) -> Option<u64> {
        let mine = self.position(&self.me)?;
        self.order[..mine]
            .iter()
            .filter(|p| self.alive.contains(*p))
            .try_fold(u64::MAX, |m, p| self.acks.get(p).map(|a| m.min(*a)))
    }

    /// The latest instant every live successor that has acknowledged anything has
    /// acknowledged (`None` with none: [`Participant::ready`] decides then).
    fn successors_covered(&self) -> Option<u64> {
        let mine = self.position(&self.me)?;
        self.order[mine + 1..]
            .iter()
            .filter(|n| self.alive.contains(*n))
            .filter_map(|n| self.acks.get(n).copied())
            .min()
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
    fn progress(&mut self) {
        while self.in_step.is_none() {
            let Some(t) = self.latest else { return };
            if self.acked.is_some_and(|a| a >= t) {
                return;
            }
            if self.acked.is_none() && t > 0 && self.period_ns.is_some() {
                // Joining: nothing of ours is stamped before t.
                self.ack(t - 1);
            }
            let Some(p) = self.period_ns else {
                // No ticker yet (the node loop is starting): follow the clock but do not
                // acknowledge, so the simulator waits for the loop and the run starts the
                // same way whatever the start-up timing.
                self.follower.advance_to(t);
                return;
            };
            // The latest step due by `t`. In lockstep it is `t` itself or a step already
            // taken.
            let due = t / p * p;
            if self.acked.is_some_and(|a| a >= due) {
                // Between steps: nothing of ours is due before the next one.
                let through = self.done_through(t);
                self.ack(through);
                continue;
            }
            // When the simulator paces to wall time it does not wait: the clock may be past
            // a step before this node could take it. The step is then taken late, not
            // skipped (a skipped step left the node's clock periods behind its
            // predecessors', whose commands it then refused as future-stamped), and it is
            // the latest step the predecessors have covered, not the latest the clock has
            // reached (which the predecessors, waiting for this node's acknowledgement of
            // its previous step, may never reach first). In lockstep both are `t`.
            let Some(covered) = self.predecessors_covered() else {
                return;
            };
            let mut s = due.min(covered / p * p);
            // The simulator runs ahead of this node only as far as the node lets it (its
            // acknowledgement, or its promise beyond it): then the steps are taken one by
            // one, none skipped, whatever arrived meanwhile (a node's own schedule counts
            // its steps: the arm's exchange ticks). A clock beyond that means the simulator
            // paces to wall time, and the latest step is taken (above).
            if let Some(a) = self.acked {
                let lets_pass = self.acked_quiet.map_or(a, |q| q.max(a));
                if t <= lets_pass.saturating_add(1) {
                    s = s.min((a / p + 1).saturating_mul(p));
                }
            }
            // Nor further than [`REALTIME_LEAD_NS`] past what every live successor has
            // covered: a successor that acknowledged `x` has taken its step before
            // `x + 1`, one of its periods before at most, so what this node publishes at
            // `s` is then at most a successor period plus the lead ahead of that
            // successor's clock (the freshness bound, docs/NODES.md). In lockstep `s` is
            // always the step after this node's acknowledgement and this changes nothing;
            // pacing to wall time, a node whose successor lags used to step at the
            // clock's latest time, as far ahead of the successor as the clock had run.
            if let Some(x) = self.successors_covered() {
                s = s.min(x.saturating_add(1).saturating_add(REALTIME_LEAD_NS) / p * p);
            }
            if self.acked.is_some_and(|a| a >= s) || !self.ready(s) {
                return;
            }
            // The clock moves when the node loop takes the step (`Ticker::tick`).
            self.in_step = Some(s);
            if self.release.send(s).is_err() {
                return;
            }
        }
    }
}

impl LockstepClock {
    /// Subscribes to the simulator's clock, the acknowledgements and the liveliness tokens
    /// for node `me` with the lockstep `order`. What they hear is decoded in Zenoh's
    /// callbacks and handled by the node loop's [`Ticker`] (no task of its own: a message
    /// that releases a step wakes the node loop directly).
    pub async fn start(
        session: &zenoh::Session,
        keys: &KeySpace,
        me: &NodeName,
        order: &[&str],
    ) -> Result<Arc<LockstepClock>, zenoh::Error> {
        let (heard_tx, heard_rx) = mpsc::unbounded_channel();
        let tx = heard_tx.clone();
        let clock_sub = session
            .declare_subscriber(keys.sim_clock())
            .callback(move |s| {
                let _ = tx.send(match codec::decode::<SimClock>(&s.payload().to_bytes()) {
                    Ok(m) => Heard::Clock(m.sim_time_ns),
                    Err(e) => Heard::Undecodable(e.counter_name()),
                });
            })
            .await?;
        let tx = heard_tx.clone();
        let ack_sub = session
            .declare_subscriber(keys.sim_tick_done_any())
            .callback(move |s| {
                let _ = tx.send(
                    match codec::decode::<SimTickDone>(&s.payload().to_bytes()) {
                        Ok(m) => Heard::Ack(m.header.source, m.tick_ns),
                        Err(e) => Heard::Undecodable(e.counter_name()),
                    },
                );
            })
            .await?;
        let alive_sub =
            token_subscriber(session, keys.alive_any(), heard_tx.clone(), Heard::Alive).await?;
        let ready_sub =
            token_subscriber(session, keys.sim_ready_any(), heard_tx, Heard::Ready).await?;
        let ack_pub = Publisher::declare(session, keys.sim_tick_done(me), me.clone()).await?;
        let mesh = MeshTokens::new(session.clone(), keys.clone(), me.clone());
        let (release_tx, release_rx) = mpsc::unbounded_channel();
        let follower = SimClockFollower::new();
        let participant = Participant::new(me.as_str(), order, follower.clone(), release_tx);
        Ok(Arc::new(LockstepClock {
            now: follower.clone(),
            source: Mutex::new(Some(TickSource {
                me: me.clone(),
                participant,
                heard: heard_rx,
                release: release_rx,
                ack_pub,
                mesh,
                mesh_due: false,
                released: None,
                counters: Counters::default(),
                clock: follower,
                _subscribers: [clock_sub, ack_sub, alive_sub, ready_sub],
            })),
        }))
    }
}

/// A liveliness subscriber (with history) on `key` handing each token's last key segment
/// (the node's name) and whether it appeared to the ticker as `heard(name, appeared)`.
async fn token_subscriber(
    session: &zenoh::Session,
    key: String,
    tx: mpsc::UnboundedSender<Heard>,
    heard: fn(String, bool) -> Heard,
) -> Result<zenoh::pubsub::Subscriber<()>, zenoh::Error> {
    session
        .liveliness()
        .declare_subscriber(key)
        .history(true)
        .callback(move |s| {
            if let Some(name) = s.key_expr().as_str().rsplit('/').next() {
                let _ = tx.send(heard(name.to_owned(), s.kind() == SampleKind::Put));
            }
        })
        .await
}

/// The liveliness tokens by which a participant tells the simulator whom it sees, so that
/// the first tick waits for a complete mesh (docs/NODES.md, "Lockstep simulation", Start):
/// once the node's loop waits on its `Ticker` (which it creates once every subscriber of the node
/// is declared), `<ns>/sim/ready/<me>`; and for every other node whose ready token it
/// sees, `<ns>/sim/sees/<me>/<other>`. Seeing `other`'s ready token means a direct link to
/// `other` (peers do not forward) over which `other`'s liveliness token and subscribers,
/// declared before it, have arrived: what `me` publishes from then on reaches `other`, and
/// `me` waits for `other` where the lockstep order says so. A token that cannot be
/// declared is logged; the simulator then waits for it and names it when it gives up.
struct MeshTokens {
    session: zenoh::Session,
    keys: KeySpace,
    me: NodeName,
    registered: Option<zenoh::liveliness::LivelinessToken>,
    ready: BTreeSet<String>,
    sees: BTreeMap<String, zenoh::liveliness::LivelinessToken>,
}

impl MeshTokens {
    fn new(session: zenoh::Session, keys: KeySpace, me: NodeName) -> Self {
        MeshTokens {
            session,
            keys,
            me,
            registered: None,
            ready: BTreeSet::new(),
            sees: BTreeMap::new(),
        }
    }

    async fn declare(&self, key: String) -> Option<zenoh::liveliness::LivelinessToken> {
        match self.session.liveliness().declare_token(key.clone()).await {
            Ok(t) => Some(t),
            Err(e) => {
                tracing::warn!(key, error = %e, "lockstep: liveliness token not declared");
                None
            }
        }
    }

    async fn on_register(&mut self) {
        if self.registered.is_some() {
            return;
        }
        self.registered = self.declare(self.keys.sim_ready(&self.me)).await;
        let seen: Vec<String> = self.ready.iter().cloned().collect();
        for other in seen {
            self.see(&other).await;
        }
    }

    async fn on_ready(&mut self, other: &str, put: bool) {
        if other == self.me.as_str() {
            return;
        }
        if put {
            self.ready.insert(other.to_owned());
            if self.registered.is_some() {
                self.see(other).await;
            }
        } else {
            self.ready.remove(other);
            // Dropping the token undeclares it.
            self.sees.remove(other);
        }
    }

    async fn see(&mut self, other: &str) {
        if self.sees.contains_key(other) {
            return;
        }
        let Ok(name) = NodeName::new(other) else {
            return;
        };
        if let Some(t) = self.declare(self.keys.sim_sees(&self.me, &name)).await {
            self.sees.insert(other.to_owned(), t);
        }
    }
}

/// `node` (a node's counters) plus `tick`'s own, each prefixed `lockstep.`: what a node
/// publishes in its diagnostics, so that junk on the lockstep keys is counted too.
pub fn with_ticker_counters(mut node: Counters, tick: &Ticker) -> Counters {
    if let Some(c) = tick.counters() {
        for (name, v) in c.iter() {
            node.add(&format!("lockstep.{name}"), v);
        }
    }
    node
}

/// What a node loop waits on for its next control step: wall-clock deadlines, or the
/// simulator's released steps in lockstep. Cancel-safe (use it in `select!`).
#[derive(Debug)]
pub enum Ticker {
    /// Wall time: absolute deadlines from a thread of the ticker's own
    /// ([`DeadlineTicker`]; missed deadlines are skipped).
    Deadline(DeadlineTicker),
    /// Wall time on the runtime's timer (1 ms resolution; missed ticks are skipped): only
    /// if the OS refused the deadline thread.
    Wall(Interval),
    /// Steps released by the lockstep participant.
    Sim {
        /// The node's side of the protocol, run while the loop waits for its step.
        source: Box<TickSource>,
        /// The step in progress (acknowledged when the next tick is asked for).
        in_step: Option<u64>,
        /// The step's promise ([`Ticker::promise_quiet_until`]), sent with its
        /// acknowledgement.
        quiet_until: Option<u64>,
    },
}

impl Ticker {
    /// A ticker of `period` for a node reading `clock`: simulator-driven when the clock
    /// takes part in lockstep, wall time otherwise.
    pub fn new(clock: &Arc<dyn Clock>, period: Duration) -> Ticker {
        match clock.tick_source() {
            Some(mut source) => {
                let ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX);
                source.register(ns);
                Ticker::Sim {
                    source: Box::new(source),
                    in_step: None,
                    quiet_until: None,
                }
            }
            None => match DeadlineTicker::start("hg-tick", period) {
                Ok(t) => Ticker::Deadline(t),
                Err(e) => {
                    tracing::warn!(
                        error = %e,
                        "no thread for the loop's deadlines: stepping on the runtime's 1 ms timer"
                    );
                    let mut i = tokio::time::interval(period);
                    i.set_missed_tick_behavior(MissedTickBehavior::Skip);
                    Ticker::Wall(i)
                }
            },
        }
    }

    /// The lockstep side's own counters (clocks and acknowledgements that did not decode,
    /// acknowledgements not sent), `None` on wall time; a node reports them in its
    /// diagnostics as `lockstep.<name>` ([`with_ticker_counters`]).
    pub fn counters(&self) -> Option<&Counters> {
        match self {
            Ticker::Sim { source, .. } => Some(&source.counters),
            Ticker::Deadline(_) | Ticker::Wall(_) => None,
        }
    }

    /// Promises, for the step in progress, that the node will put nothing the simulator
    /// reads (CAN frames to the simulated devices) stamped before `t_ns`, whatever it hears
    /// meanwhile; sent with the step's acknowledgement (`SimTickDone::sim_quiet_through_ns`),
    /// so the simulator steps the bus up to it without waiting for this node. Only a node
    /// whose every other publication the simulator ignores may promise (the arm: its joint
    /// states go to the guide). No-op on wall time.
    pub fn promise_quiet_until(&mut self, t_ns: u64) {
        if let Ticker::Sim {
            in_step: Some(_),
            quiet_until,
            ..
        } = self
        {
            *quiet_until = Some(t_ns);
        }
    }

    /// Waits for the next step. In lockstep, asking for it ends the previous step, and the
    /// node's side of the protocol runs while it waits ([`TickSource`]).
    pub async fn tick(&mut self) {
        match self {
            Ticker::Deadline(t) => {
                t.tick().await;
            }
            Ticker::Wall(i) => {
                i.tick().await;
            }
            Ticker::Sim {
                source,
                in_step,
                quiet_until,
            } => {
                if let Some(t) = in_step.take() {
                    source.participant.on_done(t, quiet_until.take());
                }
                let t = source.next_step().await;
                source.clock.advance_to(t);
                *in_step = Some(t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The participant state machine over a fake network of three nodes and a simulator that
    //! loses the acknowledgements put before a link exists, as Zenoh does for a peer whose
    //! subscriber it has not yet heard of.

    #![allow(clippy::unwrap_used)]

    use std::collections::VecDeque;

    use super::*;

    const MS: u64 = 1_000_000;
    const ORDER: [&str; 3] = ["arm", "guide", "base"];

    fn period_of(name: &str) -> u64 {
        if name == "arm" { MS } else { 10 * MS }
    }

    struct Node {
        name: String,
        p: Participant,
        released: mpsc::UnboundedReceiver<u64>,
        /// Acknowledgements it published.
        sent: usize,
    }

    enum Ev {
        Clock(u64),
        Ack(String, u64),
    }

    /// Nodes, the simulator's view of their acknowledgements, the steps each took, and the
    /// nodes that their peers' acknowledgements do not reach yet (a link not up).
    #[derive(Default)]
    struct Net {
        nodes: Vec<Node>,
        unreachable: BTreeSet<String>,
        sim_acks: BTreeMap<String, u64>,
        steps: BTreeMap<String, Vec<u64>>,
        /// The simulator node's rule in lockstep: a tick every node has already
        /// acknowledged or promised is not published.
        skip_covered: bool,
        /// Ticks whose clock was published.
        published: Vec<u64>,
    }

    impl Net {
        /// The three nodes started, the simulator skipping the covered ticks or not.
        fn all(skip_covered: bool) -> Net {
            let mut net = Net {
                skip_covered,
                ..Net::default()
            };
            for n in ORDER {
                net.start(n);
            }
            net
        }

        fn start(&mut self, name: &str) {
            let (tx, rx) = mpsc::unbounded_channel();
            let mut p = Participant::new(name, &ORDER, SimClockFollower::new(), tx);
            p.on_register(period_of(name));
            p.on_alive(name, true);
            for n in &mut self.nodes {
                n.p.on_alive(name, true);
                p.on_alive(&n.name, true);
            }
            self.nodes.push(Node {
                name: name.to_owned(),
                p,
                released: rx,
                sent: 0,
            });
        }

        fn kill(&mut self, name: &str) {
            self.nodes.retain(|n| n.name != name);
            self.sim_acks.remove(name);
            for n in &mut self.nodes {
                n.p.on_alive(name, false);
            }
        }

        fn deliver(&mut self, mut queue: VecDeque<(usize, Ev)>) {
            while let Some((i, ev)) = queue.pop_front() {
                let n = &mut self.nodes[i];
                match ev {
                    Ev::Clock(t) => n.p.on_clock(t),
                    Ev::Ack(source, t) => n.p.on_ack(&source, t),
                }
                // The node loop takes each released step at once and asks for the next.
                loop {
                    n.p.progress();
                    let Ok(t) = n.released.try_recv() else { break };
                    self.steps.entry(n.name.clone()).or_default().push(t);
                    // The arm's frames go out every 5 ms (its exchange ticks): it promises
                    // nothing the simulator reads before the next one.
                    let promise = (n.name == "arm").then(|| (t / (5 * MS) + 1) * 5 * MS);
                    n.p.on_done(t, promise);
                }
                let from = n.name.clone();
                if let Some(ack) = n.p.take_ack() {
                    n.sent += 1;
                    let t = ack.tick_ns;
                    let a = self.sim_acks.entry(from.clone()).or_insert(0);
                    *a = (*a).max(t).max(ack.quiet_through_ns.unwrap_or(0));
                    for (j, m) in self.nodes.iter().enumerate() {
                        if j != i && !self.unreachable.contains(&m.name) {
                            queue.push_back((j, Ev::Ack(from.clone(), t)));
                        }
                    }
                }
            }
        }

        fn done(&self, t: u64) -> bool {
            self.nodes
                .iter()
                .all(|n| self.sim_acks.get(&n.name).is_some_and(|a| *a >= t))
        }

        /// The simulator's tick `t`: publish the clock, wait, say it again every 20 ms (five
        /// times at most; links come up before the first repeat). Whether it was released.
        fn tick(&mut self, t: u64) -> bool {
            if self.skip_covered && self.done(t) {
                return true;
            }
            self.published.push(t);
            for attempt in 0..6 {
                if attempt > 0 {
                    self.unreachable.clear();
                }
                let q = (0..self.nodes.len()).map(|i| (i, Ev::Clock(t))).collect();
                self.deliver(q);
                if self.done(t) {
                    return true;
                }
            }
            false
        }

        fn run(&mut self, from_ms: u64, to_ms: u64) {
            for k in from_ms..to_ms {
                assert!(self.tick(k * MS), "lockstep stalled at {k} ms");
            }
        }

        fn steps_from(&self, name: &str, from_ms: u64) -> Vec<u64> {
            self.steps[name]
                .iter()
                .copied()
                .filter(|t| *t >= from_ms * MS)
                .collect()
        }
    }

    fn every(period_ms: u64, from_ms: u64, to_ms: u64) -> Vec<u64> {
        (from_ms..to_ms)
            .step_by(period_ms as usize)
            .map(|k| k * MS)
            .collect()
    }

    fn ticks(outbox: &[Ack]) -> Vec<u64> {
        outbox.iter().map(|a| a.tick_ns).collect()
    }

    /// The arm's promise reaches the simulator with its acknowledgement: after the arm's
    /// step at 0 the simulator may pass every tick up to the next exchange at 5 ms without
    /// hearing from the arm again, and no further.
    #[test]
    fn the_arms_promise_lets_the_simulator_pass_the_ticks_up_to_its_next_exchange() {
        let mut net = Net::default();
        net.start("arm");
        assert!(net.tick(0));
        assert_eq!(net.steps["arm"], [0]);
        assert!(net.done(4 * MS) && net.done(5 * MS - 1));
        assert!(!net.done(5 * MS));
        // The promise goes with the acknowledgement it was made with, and again when the
        // clock repeats.
        let (tx, _rx) = mpsc::unbounded_channel();
        let mut p = Participant::new("arm", &ORDER, SimClockFollower::new(), tx);
        p.on_register(MS);
        p.on_alive("arm", true);
        p.on_clock(0);
        p.progress();
        p.on_done(0, Some(5 * MS));
        assert_eq!(
            p.outbox,
            [Ack {
                tick_ns: MS - 1,
                quiet_through_ns: Some(5 * MS - 1)
            }]
        );
        p.outbox.clear();
        p.on_clock(0);
        assert_eq!(p.outbox[0].quiet_through_ns, Some(5 * MS - 1));
        // A promise no later than the acknowledgement itself is not sent.
        p.outbox.clear();
        p.on_clock(MS);
        p.progress();
        p.on_done(MS, Some(2 * MS));
        assert_eq!(p.outbox[0].quiet_through_ns, None);
    }

    /// The simulator ran ahead on the arm's promise: the clocks of 1 to 4 ms arrive in a
    /// burst before the arm's loop has taken its 1 ms step. The arm takes 1, 2, 3 and 4 ms
    /// in order (skipping to 4 ms moved its exchange ticks and changed the run: found by
    /// `tests/one_stack.rs`); without a promise a clock that far ahead means pacing to
    /// wall time, and the latest step is taken.
    #[test]
    fn a_node_that_promised_takes_every_step_when_the_clock_runs_ahead() {
        for promise in [true, false] {
            let (tx, mut rx) = mpsc::unbounded_channel();
            let mut p = Participant::new("arm", &ORDER, SimClockFollower::new(), tx);
            p.on_register(MS);
            p.on_alive("arm", true);
            p.on_clock(0);
            p.progress();
            assert_eq!(rx.try_recv().unwrap(), 0);
            p.on_done(0, promise.then_some(5 * MS));
            for k in 1..=4 {
                p.on_clock(k * MS);
            }
            let mut steps = Vec::new();
            loop {
                p.progress();
                let Ok(t) = rx.try_recv() else { break };
                steps.push(t);
                p.on_done(t, promise.then_some(5 * MS));
            }
            if promise {
                assert_eq!(steps, [MS, 2 * MS, 3 * MS, 4 * MS]);
            } else {
                assert_eq!(steps, [4 * MS]);
            }
        }
    }

    /// The simulator publishes only the ticks somebody waits for (its lockstep rule,
    /// `sim_node`), and a node running straight on through several steps sends only the
    /// last one's acknowledgement: every node still takes every step of its period, in
    /// order, and per 10 ms the simulator publishes 2 clocks instead of 10 and the arm
    /// sends 2 acknowledgements instead of 10.
    #[test]
    fn the_ticks_nobody_waits_for_are_not_published_and_no_step_is_lost() {
        let mut sent = BTreeMap::new();
        for skip in [false, true] {
            let mut net = Net::all(skip);
            net.run(0, 200);
            // The steps the clock of 199 ms released; the arm's up to the last published
            // tick (195 ms) when the simulator skips: it takes 196..199 with the next clock.
            let arm_to = if skip { 196 } else { 200 };
            assert_eq!(net.steps["arm"], every(1, 0, arm_to), "skip {skip}");
            assert_eq!(net.steps["guide"], every(10, 0, 200), "skip {skip}");
            assert_eq!(net.steps["base"], every(10, 0, 200), "skip {skip}");
            if skip {
                assert_eq!(net.published, every(5, 0, 200));
            } else {
                assert_eq!(net.published, every(1, 0, 200));
            }
            let arm = net.nodes.iter().find(|n| n.name == "arm").map(|n| n.sent);
            sent.insert(skip, arm);
        }
        assert_eq!(sent[&false], Some(200));
        assert_eq!(sent[&true], Some(40));
    }

    #[test]
    fn every_node_steps_at_every_multiple_of_its_period() {
        let mut net = Net::default();
        for n in ORDER {
            net.start(n);
        }
        net.run(0, 50);
        assert_eq!(net.steps["arm"], every(1, 0, 50));
        assert_eq!(net.steps["guide"], every(10, 0, 50));
        assert_eq!(net.steps["base"], every(10, 0, 50));
    }

    /// Runs all three nodes to `killed_ms`, kills `node`, runs on without it to
    /// `restart_ms`, restarts it out of its peers' reach until the clock's first repeat
    /// (what they put before it subscribed is lost to it), and runs to `end_ms`. Then every
    /// node stepped at every multiple of its period from `from_ms` on, `node` none while it
    /// was gone.
    /// Both ways: the simulator publishing every tick, and only those somebody waits for
    /// (then a node takes the steps up to the last published tick).
    fn restart_and_check(node: &str, from_ms: u64, killed_ms: u64, restart_ms: u64, end_ms: u64) {
        for skip in [false, true] {
            let mut net = Net::all(skip);
            net.run(0, killed_ms);
            // Killed before the ticks after the last published one reached it.
            let last_before = net.published.last().copied().unwrap_or(0);
            net.kill(node);
            net.run(killed_ms, restart_ms);
            net.start(node);
            net.unreachable.insert(node.into());
            net.run(restart_ms, end_ms);
            let last = net.published.last().copied().unwrap_or(0);
            for n in ORDER {
                let p = period_of(n) / MS;
                let mut expected = if n == node {
                    let mut before = every(p, from_ms, killed_ms);
                    before.retain(|t| *t <= last_before);
                    [before, every(p, restart_ms, end_ms)].concat()
                } else {
                    every(p, from_ms, end_ms)
                };
                expected.retain(|t| *t <= last);
                assert_eq!(net.steps_from(n, from_ms), expected, "{n}, skip {skip}");
            }
        }
    }

    /// The stall `tests/multiprocess.rs` found: a guide restarted at 700 ms has never heard
    /// the base's acknowledgement of 699.999999 ms (put before the guide existed). The base
    /// waits for the guide's step at 700 ms, the guide for the base's acknowledgement of
    /// the previous tick. The base must say it again when the simulator repeats the clock,
    /// although it has not acknowledged the repeated tick itself.
    #[test]
    fn a_restarted_middle_node_rejoins_although_it_missed_its_successors_acknowledgement() {
        restart_and_check("guide", 690, 695, 700, 800);
    }

    /// The same for the first node in the order (an arm restarted at 1.75 s).
    #[test]
    fn a_restarted_first_node_rejoins_although_it_missed_every_acknowledgement() {
        restart_and_check("arm", 1700, 1740, 1750, 1800);
    }

    /// The base (10 ms) of the three-node order, every node alive, and its released steps.
    fn base_participant() -> (Participant, mpsc::UnboundedReceiver<u64>) {
        let (tx, rx) = mpsc::unbounded_channel();
        let mut p = Participant::new("base", &ORDER, SimClockFollower::new(), tx);
        p.on_register(10 * MS);
        for n in ORDER {
            p.on_alive(n, true);
        }
        (p, rx)
    }

    #[test]
    fn a_waiting_node_repeats_its_latest_acknowledgement_when_the_clock_repeats() {
        let (mut p, _rx) = base_participant();
        p.on_clock(690 * MS);
        p.on_ack("arm", 690 * MS);
        p.on_ack("guide", 690 * MS);
        p.progress();
        p.on_done(690 * MS, None);
        // Joining at 690 ms (nothing before it), then done with 690 ms.
        assert_eq!(ticks(&p.outbox), [690 * MS - 1, 700 * MS - 1]);
        p.outbox.clear();
        p.on_clock(700 * MS);
        p.progress();
        assert!(p.outbox.is_empty(), "{:?}", p.outbox);
        p.on_clock(700 * MS); // the simulator waits and says it again
        p.progress();
        assert_eq!(ticks(&p.outbox), [700 * MS - 1]);
    }

    /// Pacing to wall time, the simulator does not wait: tick 701 ms may come before the
    /// guide has acknowledged 700 ms. The base must still take its 700 ms step when the
    /// guide's acknowledgement comes (it used to skip it, acknowledging through 709.999 ms,
    /// and its clock fell periods behind the guide's).
    #[test]
    fn a_step_overtaken_by_the_clock_is_taken_late_not_skipped() {
        let (mut p, mut rx) = base_participant();
        p.on_clock(690 * MS);
        p.on_ack("arm", 690 * MS);
        p.on_ack("guide", 700 * MS - 1);
        p.progress();
        assert_eq!(rx.try_recv().unwrap(), 690 * MS);
        p.on_done(690 * MS, None);
        p.outbox.clear();
        p.on_clock(700 * MS);
        p.on_ack("arm", 700 * MS);
        p.progress();
        assert!(rx.try_recv().is_err(), "the guide has not done 700 ms yet");
        p.on_clock(701 * MS);
        p.progress();
        assert!(rx.try_recv().is_err());
        assert!(
            p.outbox.is_empty(),
            "acknowledged past a step it did not take"
        );
        p.on_ack("guide", 710 * MS - 1);
        p.progress();
        assert_eq!(
            rx.try_recv().unwrap(),
            700 * MS,
            "the late step, at its own time"
        );
        p.on_done(700 * MS, None);
        assert_eq!(ticks(&p.outbox), [710 * MS - 1]);
    }

    /// The four nodes of the stack with the simulator pacing to wall time: a clock tick every
    /// 1 ms that nobody waits for, every acknowledgement arriving `delay_ms` ticks after it
    /// was put. Returns the steps each node took in 2 s and how far each node's
    /// acknowledgements are behind the clock at the end.
    fn realtime(delay_ms: u64) -> ([usize; 4], [u64; 4]) {
        let order = ["arm", "teleop", "guide", "base"];
        let periods = [MS, 20 * MS, 10 * MS, 10 * MS];
        let mut nodes: Vec<(Participant, mpsc::UnboundedReceiver<u64>)> = order
            .iter()
            .zip(periods)
            .map(|(n, period)| {
                let (tx, rx) = mpsc::unbounded_channel();
                let mut p = Participant::new(n, &order, SimClockFollower::new(), tx);
                p.on_register(period);
                for m in order {
                    p.on_alive(m, true);
                }
                (p, rx)
            })
            .collect();
        let mut steps = [0; 4];
        let mut last: [Option<u64>; 4] = [None; 4];
        let mut in_flight: Vec<(u64, usize, u64)> = Vec::new();
        let end_ms = 2000;
        for k in 0..end_ms {
            let (due, later) = in_flight.into_iter().partition(|(at, _, _)| *at <= k);
            in_flight = later;
            let due: Vec<(u64, usize, u64)> = due;
            for (_, from, a) in due {
                for (j, (p, _)) in nodes.iter_mut().enumerate() {
                    if j != from {
                        p.on_ack(order[from], a);
                    }
                }
            }
            for (i, (p, rx)) in nodes.iter_mut().enumerate() {
                p.on_clock(k * MS);
                p.progress();
                while let Ok(t) = rx.try_recv() {
                    steps[i] += 1;
                    // The freshness bound (docs/NODES.md, "Running the simulation"): a
                    // step is at most a later node's period plus `REALTIME_LEAD_NS` ahead
                    // of that node's clock (its latest step), and at most 20 ms ahead of
                    // the guide's and base's, their `max_future_ms`, so what it publishes
                    // is never refused as future-stamped.
                    for j in i + 1..order.len() {
                        if let Some(l) = last[j] {
                            assert!(
                                t <= l + periods[j] + REALTIME_LEAD_NS
                                    && (j == 1 || t <= l + 20 * MS),
                                "{} stepped at {} ms, {} ms ahead of {}'s clock (ack delay {delay_ms} ms)",
                                order[i],
                                t / MS,
                                (t - l) / MS,
                                order[j]
                            );
                        }
                    }
                    last[i] = Some(t);
                    p.on_done(t, None);
                    p.progress();
                }
                if let Some(a) = p.take_ack() {
                    in_flight.push((k + delay_ms, i, a.tick_ns));
                }
            }
        }
        let lag = std::array::from_fn(|i| {
            ((end_ms - 1) * MS).saturating_sub(nodes[i].0.acked.unwrap_or(0))
        });
        (steps, lag)
    }

    /// Realtime pacing with slow links (up to 3 ms per acknowledgement): every 10 and 20 ms
    /// node keeps (almost) every step, and nobody is left behind; with 5 ms the
    /// acknowledgements cannot cross the chain within the freshness window, and the nodes
    /// fall behind the clock, still stepping, rather than run ahead of their successors.
    /// At every delay no step is further ahead of a later node's clock than that node's
    /// period plus [`REALTIME_LEAD_NS`], 20 ms for the guide and base (checked in
    /// [`realtime`] at every step). The earlier rules skipped the steps the clock
    /// overtook; took a late step at the clock's latest time, which deadlocked (the base
    /// waited for the guide to reach it, the arm for the base's previous step); and let a
    /// node step at the clock's latest time once its successors had covered its previous
    /// step, which put the arm 35 ms and the guide 30 ms ahead of the base at 5 ms (the
    /// guide's `rx.future` refusals of a loaded realtime run).
    #[test]
    fn realtime_pacing_keeps_the_slower_nodes_steps_and_never_deadlocks() {
        for delay_ms in [0, 1, 3, 5] {
            let (steps, lag) = realtime(delay_ms);
            println!("ack delay {delay_ms} ms: steps {steps:?}, lag {lag:?} ns");
            assert!(steps.iter().all(|n| *n >= 60), "{steps:?} at {delay_ms} ms");
            if delay_ms <= 3 {
                assert!(steps[1] >= 95, "teleop {steps:?} at {delay_ms} ms");
                assert!(
                    steps[2] >= 195 && steps[3] >= 195,
                    "{steps:?} at {delay_ms} ms"
                );
                assert!(lag.iter().all(|l| *l < 60 * MS), "left behind: {lag:?}");
            }
        }
    }

    /// A loopback session and the guide's lockstep clock and 10 ms ticker on it, in
    /// namespace `ns`.
    async fn guide_ticker(ns: &str) -> (zenoh::Session, KeySpace, Arc<dyn Clock>, Ticker) {
        let session = zenoh::open(crate::zenoh_config::loopback_config(None, &[]).unwrap())
            .await
            .unwrap();
        let keys = KeySpace::new(ns).unwrap();
        let clock: Arc<dyn Clock> =
            LockstepClock::start(&session, &keys, &NodeName::new("guide").unwrap(), &ORDER)
                .await
                .unwrap();
        let ticker = Ticker::new(&clock, Duration::from_millis(10));
        (session, keys, clock, ticker)
    }

    /// The node loop polls its data subscribers before its ticker; a step released by a
    /// message that arrived just after one of those polls must not be taken in the same
    /// poll, or the inputs its sender published before that message (already in the
    /// subscriber) would be read after the step instead of before it. The ticker returns a
    /// released step only at its next poll, and keeps it if it is dropped meanwhile (the
    /// loop's `select!` drops it to handle the input).
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_released_step_is_taken_only_after_the_loop_could_read_its_inputs() {
        use std::future::Future;
        use std::task::{Context, Poll, Waker};

        let (_session, _keys, clock, mut ticker) = guide_ticker("hg-lockstep-test").await;
        let arm = NodeName::new("arm").unwrap();
        // What Zenoh's callbacks would hand over, in the order they would.
        let (heard, rx) = mpsc::unbounded_channel();
        let Ticker::Sim { source, .. } = &mut ticker else {
            panic!("not a lockstep ticker")
        };
        source.heard = rx;
        heard.send(Heard::Alive("arm".into(), true)).unwrap();
        heard.send(Heard::Clock(10 * MS)).unwrap();
        let mut cx = Context::from_waker(Waker::noop());
        {
            let mut tick = std::pin::pin!(ticker.tick());
            assert!(
                tick.as_mut().poll(&mut cx).is_pending(),
                "stepped before the arm acknowledged"
            );
            // The arm's joint states of step 0 are in the guide's subscriber now; its
            // acknowledgement, put after them, arrives.
            heard.send(Heard::Ack(arm.clone(), 10 * MS)).unwrap();
            assert!(
                tick.as_mut().poll(&mut cx).is_pending(),
                "the step was taken in the poll that released it"
            );
            // The loop's `select!` polls the subscriber first, reads the joint states and
            // drops the ticker's future.
        }
        assert_eq!(
            clock.now_ns(),
            0,
            "the clock moved before the step was taken"
        );
        {
            let mut tick = std::pin::pin!(ticker.tick());
            assert_eq!(
                tick.as_mut().poll(&mut cx),
                Poll::Ready(()),
                "the released step was lost with the dropped future"
            );
        }
        assert_eq!(clock.now_ns(), 10 * MS);
        let Ticker::Sim { in_step, .. } = &ticker else {
            unreachable!()
        };
        assert_eq!(*in_step, Some(10 * MS));
    }

    /// Junk on the clock and acknowledgement keys, through Zenoh's callbacks: counted by the
    /// ticker, and reported beside the node's counters as `lockstep.<name>`; no step.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn junk_on_the_lockstep_keys_is_counted_and_reported() {
        let (session, keys, clock, mut ticker) = guide_ticker("hg-lockstep-junk").await;
        session
            .put(keys.sim_clock(), vec![0xffu8; 3])
            .await
            .unwrap();
        session
            .put(
                keys.sim_tick_done(&NodeName::new("arm").unwrap()),
                b"not cbor".to_vec(),
            )
            .await
            .unwrap();
        let counted = |t: &Ticker| t.counters().map_or(0, |c| c.iter().map(|(_, v)| v).sum());
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while counted(&ticker) < 2 && std::time::Instant::now() < deadline {
            assert!(
                tokio::time::timeout(Duration::from_millis(20), ticker.tick())
                    .await
                    .is_err(),
                "junk released a step"
            );
        }
        assert_eq!(counted(&ticker), 2, "{:?}", ticker.counters());
        let mut node = Counters::default();
        node.incr("rx.ok");
        let all = with_ticker_counters(node, &ticker);
        let mut lockstep = 0;
        for (name, v) in all.iter() {
            match name.strip_prefix("lockstep.") {
                Some(n) => {
                    assert!(n.starts_with("rx."), "{name}");
                    lockstep += v;
                }
                None => assert_eq!((name, v), ("rx.ok", 1)),
            }
        }
        assert_eq!(lockstep, 2);
        assert_eq!(clock.now_ns(), 0);
    }
}
