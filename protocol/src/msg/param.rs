//! Run-time parameters, served by each node's queryable on `<ns>/param/<node>`.
//!
//! - Get: a query with no payload; the selector argument `name=<param>` asks for one
//!   parameter, no argument for all of them. One [`ParamReply`] per parameter.
//! - Set: a query whose payload is a [`ParamSet`]. One [`ParamReply`] with the value now in
//!   force, or with `error` saying why the value was refused (the old value stays).
//!
//! Parameter names are dotted lower-case words (`guidance.k_f_m_per_ns`), unit in the name.

use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::header::Header;
use crate::validate::{ValidationError, check, check_dotted_name, check_len, invalid};

/// A parameter value. On the wire, a one-entry map: `{"f64": 0.03}`, `{"bool": true}`,
/// `{"text": "paper"}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ParamValue {
    /// A number (finite), in the unit the parameter's name gives.
    F64(f64),
    /// A switch.
    Bool(bool),
    /// A word or short text (at most [`bounds::MAX_TEXT_BYTES`] bytes of UTF-8).
    Text(String),
}

impl ParamValue {
    /// Checks a number is finite and a text is not too long.
    pub fn validate(&self) -> Result<(), ValidationError> {
        match self {
            ParamValue::F64(v) => check("f64", *v, bounds::FINITE),
            ParamValue::Bool(_) => Ok(()),
            ParamValue::Text(t) => check_len("text", t.len(), 0, bounds::MAX_TEXT_BYTES),
        }
    }
}

fn check_param_name(name: &str) -> Result<(), ValidationError> {
    check_dotted_name("name", name, bounds::MAX_DOTTED_NAME_BYTES)
}

/// A request to change one parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ParamSet {
    /// Envelope.
    pub header: Header,
    /// Parameter name.
    pub name: String,
    /// The new value.
    pub value: ParamValue,
}

impl Message for ParamSet {
    const KIND: &'static str = "param_set";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_param_name(&self.name)?;
        self.value.validate().map_err(|e| e.within("value"))
    }
}

/// A node's answer to a get or set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ParamReply {
    /// Envelope.
    pub header: Header,
    /// Parameter name.
    pub name: String,
    /// The value in force (absent if the parameter does not exist).
    pub value: Option<ParamValue>,
    /// Why a get or set failed (unknown name, wrong type, out of range); absent on success.
    pub error: Option<String>,
}

impl Message for ParamReply {
    const KIND: &'static str = "param_reply";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_param_name(&self.name)?;
        if let Some(v) = &self.value {
            v.validate().map_err(|e| e.within("value"))?;
        }
        if let Some(e) = &self.error {
            check_len("error", e.len(), 0, bounds::MAX_REASON_BYTES)?;
        }
        if self.value.is_none() && self.error.is_none() {
            return Err(invalid(
                "value",
                "a reply carries a value, an error or both",
            ));
        }
        Ok(())
    }
}
