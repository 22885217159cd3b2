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
use handguide_protocol::msg::{ParamReply, ParamSet, ParamValue};
use handguide_protocol::{Header, NodeName, Sequencer, codec};
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{Query, Queryable};

use handguide_protocol::robot::RobotDescription;

use crate::io::{Counters, FreshnessWindow, Inbox};
use crate::runtime::NodeError;

const MS: u64 = 1_000_000;

/// A parameter change a core refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParamError {
    /// No parameter of that name.
    #[error("unknown parameter `{0}`")]
    Unknown(String),
    /// The value has the wrong type.
    #[error("`{name}` takes {expected}")]
    WrongType {
        /// The parameter.
        name: String,
        /// `a number`, `true or false`, `one of paper, exact_axial, exact`.
        expected: &'static str,
    },
    /// The core's setter refused the value.
    #[error("{0}")]
    Refused(String),
}

/// The run-time parameters of a node's core.
pub trait Params {
    /// Every parameter name, in a stable order.
    fn param_names(&self) -> Vec<String>;

    /// The value in force, `None` if there is no such parameter.
    fn get_param(&self, name: &str) -> Option<ParamValue>;

    /// Validates and applies a new value through the core's setters; on error nothing
    /// changes.
    fn set_param(&mut self, name: &str, value: &ParamValue) -> Result<(), ParamError>;
}

/// A number, or [`ParamError::WrongType`].
pub fn as_f64(name: &str, v: &ParamValue) -> Result<f64, ParamError> {
    match v {
        ParamValue::F64(x) => Ok(*x),
        _ => Err(ParamError::WrongType {
            name: name.to_owned(),
            expected: "a number ({\"f64\": x})",
        }),
    }
}

/// A switch, or [`ParamError::WrongType`].
pub fn as_bool(name: &str, v: &ParamValue) -> Result<bool, ParamError> {
    match v {
        ParamValue::Bool(b) => Ok(*b),
        _ => Err(ParamError::WrongType {
            name: name.to_owned(),
            expected: "true or false ({\"bool\": b})",
        }),
    }
}

/// A text, or [`ParamError::WrongType`].
pub fn as_text<'v>(name: &str, v: &'v ParamValue) -> Result<&'v str, ParamError> {
    match v {
        ParamValue::Text(t) => Ok(t),
        _ => Err(ParamError::WrongType {
            name: name.to_owned(),
            expected: "a word ({\"text\": w})",
        }),
    }
}

/// `Err(Refused)` unless `lo <= v <= hi` (and finite).
pub fn check_range(name: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ParamError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(ParamError::Refused(format!(
            "`{name}` = {v} is out of range [{lo}, {hi}]"
        )))
    }
}

/// A parameter request, as read from a query.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamRequest {
    /// Get one parameter (`Some`) or all of them.
    Get(Option<String>),
    /// Set one parameter.
    Set(ParamSet),
}

/// What to send back: replies (headers to be stamped), or one error reply.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamAnswer {
    /// One reply per parameter concerned.
    Replies(Vec<(String, Option<ParamValue>, Option<String>)>),
    /// The request cannot be answered with a [`ParamReply`].
    Error(String),
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= handguide_protocol::msg::bounds::MAX_DOTTED_NAME_BYTES
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '.')
        && !name.split('.').any(str::is_empty)
}

fn clip_reason(mut s: String) -> String {
    let max = handguide_protocol::msg::bounds::MAX_REASON_BYTES;
    if s.len() > max {
        let mut cut = max - 3;
        while !s.is_char_boundary(cut) {
            cut -= 1;
        }
        s.truncate(cut);
        s.push_str("...");
    }
    s
}

/// The pure answer to `request` from `target` (a set is applied to it).
pub fn answer(target: &mut dyn Params, request: &ParamRequest) -> ParamAnswer {
    match request {
        ParamRequest::Get(None) => ParamAnswer::Replies(
            target
                .param_names()
                .into_iter()
                .map(|n| {
                    let v = target.get_param(&n);
                    (n, v, None)
                })
                .collect(),
        ),
        ParamRequest::Get(Some(name)) => {
            if !valid_name(name) {
                return ParamAnswer::Error(format!("{name:?} is not a parameter name"));
            }
            match target.get_param(name) {
                Some(v) => ParamAnswer::Replies(vec![(name.clone(), Some(v), None)]),
                None => ParamAnswer::Replies(vec![(
                    name.clone(),
                    None,
                    Some(ParamError::Unknown(name.clone()).to_string()),
                )]),
            }
        }
        ParamRequest::Set(set) => {
            let result = match target.get_param(&set.name) {
                None => Err(ParamError::Unknown(set.name.clone())),
                Some(_) => target.set_param(&set.name, &set.value),
            };
            let now = target.get_param(&set.name);
            let error = result.err().map(|e| clip_reason(e.to_string()));
            ParamAnswer::Replies(vec![(set.name.clone(), now, error)])
        }
    }
}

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

/// Adds a parameter server's counters to a node's, under `param.` (so parameter sets do not
/// count as the node's data messages).
pub fn merge_counters(all: &mut Counters, params: &Counters) {
    for (n, v) in params.iter() {
        if n.starts_with("param.") {
            all.add(n, v);
        } else {
            all.add(&format!("param.{n}"), v);
        }
    }
}

/// A header for a [`ParamSet`] built by a client (tools, tests).
pub fn set_request(
    source: NodeName,
    seq: u64,
    now_ns: u64,
    name: &str,
    value: ParamValue,
) -> ParamSet {
    ParamSet {
        header: Header::new(source, seq, now_ns),
        name: name.to_owned(),
        value,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Two {
        gain: f64,
        on: bool,
    }

    impl Params for Two {
        fn param_names(&self) -> Vec<String> {
            vec!["a.gain".into(), "a.on".into()]
        }
        fn get_param(&self, name: &str) -> Option<ParamValue> {
            match name {
                "a.gain" => Some(ParamValue::F64(self.gain)),
                "a.on" => Some(ParamValue::Bool(self.on)),
                _ => None,
            }
        }
        fn set_param(&mut self, name: &str, v: &ParamValue) -> Result<(), ParamError> {
            match name {
                "a.gain" => self.gain = check_range(name, as_f64(name, v)?, 0.0, 1.0)?,
                "a.on" => self.on = as_bool(name, v)?,
                _ => return Err(ParamError::Unknown(name.into())),
            }
            Ok(())
        }
    }

    fn set(name: &str, v: ParamValue) -> ParamRequest {
        ParamRequest::Set(set_request(NodeName::new("t").unwrap(), 0, 0, name, v))
    }

    #[test]
    fn get_set_and_refusals() {
        let mut t = Two::default();
        let ParamAnswer::Replies(all) = answer(&mut t, &ParamRequest::Get(None)) else {
            panic!()
        };
        assert_eq!(all.len(), 2);
        assert_eq!(
            answer(&mut t, &set("a.gain", ParamValue::F64(0.5))),
            ParamAnswer::Replies(vec![("a.gain".into(), Some(ParamValue::F64(0.5)), None)])
        );
        // Out of range and wrong type: error, value unchanged.
        for bad in [ParamValue::F64(-1.0), ParamValue::Text("x".into())] {
            let ParamAnswer::Replies(r) = answer(&mut t, &set("a.gain", bad)) else {
                panic!()
            };
            assert_eq!(r[0].1, Some(ParamValue::F64(0.5)));
            assert!(r[0].2.is_some());
        }
        // Unknown: error and no value.
        let ParamAnswer::Replies(r) = answer(&mut t, &set("a.nope", ParamValue::Bool(true))) else {
            panic!()
        };
        assert_eq!((r[0].1.clone(), r[0].2.is_some()), (None, true));
        let ParamAnswer::Replies(r) = answer(&mut t, &ParamRequest::Get(Some("b.x".into()))) else {
            panic!()
        };
        assert!(r[0].2.as_deref().unwrap().contains("unknown"));
        // A name that cannot go into a reply.
        assert!(matches!(
            answer(&mut t, &ParamRequest::Get(Some("Bad-Name".into()))),
            ParamAnswer::Error(_)
        ));
        assert!(clip_reason("é".repeat(300)).len() <= 256);
    }
}
