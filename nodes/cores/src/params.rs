//! Run-time parameters, the pure part: what a core implements ([`Params`]: list, get,
//! validated set) and the request → replies logic ([`answer`]), tested without a
//! transport. The nodes serve it on a Zenoh queryable (`<ns>/param/<node>`); the simulator
//! sets a scenario's controller options through the same [`Params::set_param`].

use handguide_protocol::msg::{ParamSet, ParamValue};
use handguide_protocol::{Header, NodeName};

use crate::inbox::Counters;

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
    /// The request cannot be answered with a `ParamReply`.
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

/// `s` cut to the protocol's reason length, an ellipsis marking the cut.
pub fn clip_reason(mut s: String) -> String {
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
