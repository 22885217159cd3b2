//! Run-time parameters: every node serves a Zenoh queryable on `<ns>/param/<node>`
//! (protocol: `msg::param`), and its core says what its parameters are and validates each
//! change through its own setters.
//!
//! - [`Params`]: what a core implements (list, get, validated set).
//! - [`answer`]: the pure request → replies logic, tested without Zenoh.
//! - [`ParamServer`]: the queryable; the node's loop takes each [`Query`] from it and calls
//!   [`ParamServer::serve`] with its core, so parameters change between two control steps,
//!   never during one, and the core needs no lock.
//!
//! Get: a query with no payload, selector argument `name=<param>` for one parameter, none for
//! all of them; one [`ParamReply`] each, all on the key `<ns>/param/<node>` (so a client
//! asking for all must turn zenoh's reply consolidation off, `ConsolidationMode::None`). Set: a query whose payload is a [`ParamSet`] (checked
//! like any received message: decode, freshness, sequence); one [`ParamReply`] with the value
//! in force and, if the value was refused, `error` saying why (the old value stays). A query
//! that cannot be answered with a `ParamReply` (undecodable payload, a name that is not a
//! parameter name) gets a Zenoh error reply with the reason as text.
//!
//! The start-up parameters come from each node's TOML file: [`load_toml`], [`load_robot`].

use handguide_protocol::keys::{KeySpace, PARAM_NAME_ARG};
use handguide_protocol::msg::{ParamReply, ParamSet};
use handguide_protocol::{NodeName, Sequencer, codec};
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{Query, Queryable};

use handguide_protocol::robot::RobotDescription;

use crate::io::{Counters, FreshnessWindow, Inbox};
use crate::runtime::NodeError;

pub use handguide_cores::params::{
    ParamAnswer, ParamError, ParamRequest, Params, answer, as_bool, as_f64, as_text, check_range,
    clip_reason, merge_counters, set_request,
};

const MS: u64 = 1_000_000;

/// The queryable of one node's parameters.
pub struct ParamServer {
    queryable: Queryable<FifoChannelHandler<Query>>,
    key: String,
    sequencer: Sequencer,
    sets: Inbox<ParamSet>,
    /// Requests refused before reaching the core, by counter name (`param.*`, `rx.*`).
    pub counters: Counters,
}

impl std::fmt::Debug for ParamServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParamServer")
            .field("key", &self.key)
            .finish()
    }
}

/// Freshness window of a set: wide (a person at a terminal on another synchronised machine),
/// but a recorded set cannot be replayed much later.
pub const PARAM_SET_WINDOW: FreshnessWindow = FreshnessWindow {
    max_age_ns: 2_000 * MS,
    max_future_ns: 2_000 * MS,
};

impl ParamServer {
    /// Declares `<ns>/param/<node>`.
    pub async fn declare(
        session: &zenoh::Session,
        keys: &KeySpace,
        node: &NodeName,
    ) -> Result<Self, zenoh::Error> {
        let key = keys.param(node);
        let queryable = session.declare_queryable(key.clone()).await?;
        Ok(ParamServer {
            queryable,
            key,
            sequencer: Sequencer::new(node.clone()),
            sets: Inbox::new(PARAM_SET_WINDOW),
            counters: Counters::default(),
        })
    }

    /// The next query (for the node's `select!`); `None` once the queryable is closed.
    pub async fn recv(&self) -> Option<Query> {
        self.queryable.recv_async().await.ok()
    }

    /// Reads a query into a request, or the reason it cannot be one.
    pub fn request(&mut self, query: &Query, now_ns: u64) -> Result<ParamRequest, String> {
        match query.payload() {
            Some(p) if !p.is_empty() => {
                let bytes = p.to_bytes();
                self.sets
                    .accept(&bytes, now_ns, &mut self.counters)
                    .map(ParamRequest::Set)
                    .map_err(|e| format!("parameter set refused: {e}"))
            }
            _ => Ok(ParamRequest::Get(
                query.parameters().get(PARAM_NAME_ARG).map(str::to_owned),
            )),
        }
    }

    /// Answers `query` from `target` (applying a set), stamping replies at `now_ns`.
    pub async fn serve<P: Params + Send>(&mut self, query: Query, target: &mut P, now_ns: u64) {
        let answer = match self.request(&query, now_ns) {
            Ok(req) => {
                if let ParamRequest::Set(s) = &req {
                    tracing::info!(name = %s.name, value = ?s.value, from = %s.header.source.as_str(), "parameter set");
                }
                answer(target, &req)
            }
            Err(e) => ParamAnswer::Error(e),
        };
        match answer {
            ParamAnswer::Replies(replies) => {
                for (name, value, error) in replies {
                    if let Some(e) = &error {
                        self.counters.incr("param.refused");
                        tracing::warn!(%name, error = %e, "parameter request refused");
                    }
                    let reply = ParamReply {
                        header: self.sequencer.next_header(now_ns),
                        name,
                        value,
                        error,
                    };
                    match codec::encode(&reply) {
                        Ok(bytes) => {
                            if let Err(e) = query.reply(self.key.clone(), bytes).await {
                                tracing::warn!(error = %e, "parameter reply failed");
                            }
                        }
                        Err(e) => {
                            self.counters.incr("param.encode_failed");
                            tracing::error!(error = %e, "parameter reply did not encode");
                        }
                    }
                }
            }
            ParamAnswer::Error(reason) => {
                self.counters.incr("param.bad_request");
                let _ = query.reply_err(clip_reason(reason)).await;
            }
        }
    }
}

/// Reads a node's TOML config file (its start-up parameters) into `T`.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, NodeError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| NodeError::Config(format!("{}: {e}", path.display())))?;
    toml::from_str(&text).map_err(|e| NodeError::Config(format!("{}: {e}", path.display())))
}

/// The robot description file, or the built-in IRL-1 when `path` is `None`.
pub fn load_robot(path: Option<&std::path::Path>) -> Result<RobotDescription, NodeError> {
    match path {
        Some(p) => RobotDescription::load(p)
            .map_err(|e| NodeError::Config(format!("{}: {e}", p.display()))),
        None => Ok(RobotDescription::irl1()),
    }
}
