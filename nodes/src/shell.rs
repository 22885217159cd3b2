//! What every node's shell shares, written once (as a framework owns a node's lifecycle):
//! the node's name and keys, its liveliness token `<ns>/alive/<node>`, its parameter
//! queryable `<ns>/param/<node>`, its diagnostics `<ns>/diag/<node>` on a wall-clock
//! window, and the last diagnostics at shutdown. A node file keeps only what makes it that
//! node: its core's loop body, its own keys and its inputs.

use std::time::{Duration, Instant};

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{Diagnostics, Message};
use zenoh::liveliness::LivelinessToken;

use crate::gauges::LoopMeter;
use crate::io::{Counters, Publisher};
use crate::params::{ParamServer, merge_counters};
use crate::runtime::NodeError;

/// A gap between two control steps at least this long (in wall time) is logged as a stall:
/// a node that stops stepping this long is noticed by its consumers' watchdogs.
const STALL_WARNING: Duration = Duration::from_millis(100);

/// One node's session-level set-up and its diagnostics (see the module docs).
pub struct NodeShell {
    keys: KeySpace,
    node: NodeName,
    session: zenoh::Session,
    /// The parameter queryable; the node's loop serves its queries between steps.
    pub params: ParamServer,
    diag: Publisher<Diagnostics>,
    token: Option<LivelinessToken>,
    start: Instant,
    /// The loop's period and diagnostics window (missed periods, achieved rate).
    pub meter: LoopMeter,
    /// The shell's own counters (`tx.dropped`, `loop.missed_periods`, CAN I/O errors).
    pub counters: Counters,
}

impl std::fmt::Debug for NodeShell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NodeShell")
            .field("node", &self.node.as_str())
            .finish()
    }
}

fn cfg(e: impl std::fmt::Display) -> NodeError {
    NodeError::Config(e.to_string())
}

impl NodeShell {
    /// Declares the node `node` of robot `namespace` on `session`: diagnostics publisher,
    /// parameter queryable, liveliness token. `period` is the node's control period,
    /// `diag_period_ms` its diagnostics window.
    pub async fn open(
        session: &zenoh::Session,
        namespace: &str,
        node: &str,
        period: Duration,
        diag_period_ms: u64,
    ) -> Result<Self, NodeError> {
        let keys = KeySpace::new(namespace).map_err(cfg)?;
        let node = NodeName::new(node).map_err(cfg)?;
        let diag = Publisher::declare(session, keys.diag(&node), node.clone())
            .await
            .map_err(NodeError::zenoh)?;
        let params = ParamServer::declare(session, &keys, &node)
            .await
            .map_err(NodeError::zenoh)?;
        let token = session
            .liveliness()
            .declare_token(keys.alive(&node))
            .await
            .map_err(NodeError::zenoh)?;
        let start = Instant::now();
        Ok(NodeShell {
            keys,
            node,
            session: session.clone(),
            params,
            diag,
            token: Some(token),
            start,
            meter: LoopMeter::new(period, Duration::from_millis(diag_period_ms.max(10)), start),
            counters: Counters::default(),
        })
    }

    /// The robot's keys.
    pub fn keys(&self) -> &KeySpace {
        &self.keys
    }

    /// The node's name.
    pub fn node(&self) -> &NodeName {
        &self.node
    }

    /// A publisher of `M` on `key` for this node.
    pub async fn publisher<M: Message>(&self, key: String) -> Result<Publisher<M>, NodeError> {
        Publisher::declare(&self.session, key, self.node.clone())
            .await
            .map_err(NodeError::zenoh)
    }

    /// Puts `msg` through `publisher` at `now_ns`, counting a failure as `tx.dropped`.
    /// Returns whether it was sent.
    pub async fn put<M: Message>(
        &mut self,
        publisher: &mut Publisher<M>,
        msg: M,
        now_ns: u64,
    ) -> bool {
        let ok = publisher.put(msg, now_ns).await.is_ok();
        if !ok {
            self.counters.incr(names::TX_DROPPED);
        }
        ok
    }

    /// Marks the start of a control step (wall time), counting the periods missed since the
    /// last one as `loop.missed_periods`.
    pub fn tick(&mut self) {
        let missed = self.meter.tick(Instant::now());
        if missed > 0 {
            self.counters.add(names::LOOP_MISSED_PERIODS, missed);
        }
        if self
            .meter
            .period()
            .saturating_mul(missed.min(u64::from(u32::MAX)) as u32)
            >= STALL_WARNING
        {
            tracing::warn!(
                node = self.node.as_str(),
                missed_periods = missed,
                "control loop stalled"
            );
        }
    }

    /// Whether a diagnostics window has closed (wall time).
    pub fn diag_due(&mut self) -> bool {
        self.meter.diag_due(Instant::now())
    }

    /// The achieved loop rate over the last closed window, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.meter.rate_hz()
    }

    fn diagnostics(&self, node_counters: &Counters, gauges: &[(&str, f64)]) -> Diagnostics {
        let mut all = node_counters.clone();
        for (n, v) in self.counters.iter() {
            all.add(n, v);
        }
        merge_counters(&mut all, &self.params.counters);
        // Every node's loop jitter and longest missed run, beside the node's own gauges.
        let mut with_loop: Vec<(&str, f64)> = gauges.to_vec();
        with_loop.extend(self.meter.loop_gauges());
        all.to_diagnostics(self.start.elapsed().as_secs_f64(), &with_loop)
    }

    /// Publishes `<ns>/diag/<node>`: the node's counters, the shell's, the parameter
    /// server's (as `param.*`), and `gauges`.
    pub async fn publish_diag(
        &mut self,
        node_counters: &Counters,
        gauges: &[(&str, f64)],
        now_ns: u64,
    ) {
        let d = self.diagnostics(node_counters, gauges);
        if self.diag.put(d, now_ns).await.is_err() {
            self.counters.incr(names::TX_DROPPED);
        }
    }

    /// The last diagnostics (with the loop rate), then the liveliness token withdrawn.
    /// Returns every counter.
    pub async fn finish(mut self, node_counters: &Counters, now_ns: u64) -> Vec<(String, u64)> {
        let d = self.diagnostics(node_counters, &[(names::LOOP_RATE_HZ, self.rate_hz())]);
        let all = d
            .counters
            .iter()
            .map(|c| (c.name.clone(), c.value))
            .collect();
        let _ = self.diag.put(d, now_ns).await;
        if let Some(t) = self.token.take() {
            let _ = t.undeclare().await;
        }
        all
    }
}
