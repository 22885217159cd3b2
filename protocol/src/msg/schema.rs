//! A JSON Schema for each message (draft 2020-12, generated from the types by `schemars`), and
//! which message a key carries. A recording's MCAP channels carry these as their schema
//! records (docs/VISUALISATION.md, "MCAP recordings").
//!
//! The messages are CBOR; a schema describes a payload as its JSON equivalent (RFC 8949
//! §6.1): maps with text keys are objects, arrays are arrays, floats and integers numbers,
//! `null` null, and a byte string (a CAN frame's data) a base64url string.

use super::{
    ArmWrench, BaseState, CanFrames, CmdVel, Diagnostics, EStop, JointState, Message, ParamReply,
    ParamSet, SimClock, SimGamepad, SimTickDone, SimTruth,
};

/// The "kind" of `<ns>/sim/summary`: the simulator's run summary, JSON (not a CBOR message).
pub const SIM_SUMMARY_KIND: &str = "sim_summary";

/// The message kind ([`Message::KIND`], or [`SIM_SUMMARY_KIND`]) that a key carries, given
/// the key without its namespace (`base/state`, `torso/arm/left/wrench`); `None` for a key
/// no handguide node puts.
///
/// ```
/// use handguide_protocol::msg::schema::kind_of_key;
/// assert_eq!(kind_of_key("torso/arm/left/joint_state"), Some("joint_state"));
/// assert_eq!(kind_of_key("sim/can/base/from_devices"), Some("can_frames"));
/// assert_eq!(kind_of_key("alive/base"), None);
/// ```
pub fn kind_of_key(key_in_namespace: &str) -> Option<&'static str> {
    let c: Vec<&str> = key_in_namespace.split('/').collect();
    Some(match c.as_slice() {
        ["torso", "arm", _, "joint_state"] => JointState::KIND,
        ["torso", "arm", _, "wrench"] => ArmWrench::KIND,
        ["cmd_vel", _] => CmdVel::KIND,
        ["base", "state"] => BaseState::KIND,
        ["estop"] => EStop::KIND,
        ["diag", _] => Diagnostics::KIND,
        ["sim", "clock"] => SimClock::KIND,
        ["sim", "truth"] => SimTruth::KIND,
        ["sim", "gamepad"] => SimGamepad::KIND,
        ["sim", "tick_done", _] => SimTickDone::KIND,
        ["sim", "can", _, _] => CanFrames::KIND,
        ["sim", "summary"] => SIM_SUMMARY_KIND,
        _ => return None,
    })
}

/// The JSON Schema (as JSON text) of the CBOR message of kind `kind`; `None` for an unknown
/// kind and for [`SIM_SUMMARY_KIND`] (JSON, self-describing).
pub fn json_schema(kind: &str) -> Option<String> {
    let schema = match kind {
        JointState::KIND => schemars::schema_for!(JointState),
        ArmWrench::KIND => schemars::schema_for!(ArmWrench),
        CmdVel::KIND => schemars::schema_for!(CmdVel),
        BaseState::KIND => schemars::schema_for!(BaseState),
        EStop::KIND => schemars::schema_for!(EStop),
        Diagnostics::KIND => schemars::schema_for!(Diagnostics),
        SimClock::KIND => schemars::schema_for!(SimClock),
        SimTruth::KIND => schemars::schema_for!(SimTruth),
        SimGamepad::KIND => schemars::schema_for!(SimGamepad),
        SimTickDone::KIND => schemars::schema_for!(SimTickDone),
        CanFrames::KIND => schemars::schema_for!(CanFrames),
        ParamSet::KIND => schemars::schema_for!(ParamSet),
        ParamReply::KIND => schemars::schema_for!(ParamReply),
        _ => return None,
    };
    Some(schema.as_value().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec;
    use crate::msg::arbitrary;
    use proptest::prelude::*;

    /// CBOR as JSON, by RFC 8949 §6.1 (byte strings as base64url, unpadded).
    fn cbor_to_json(v: cbor4ii::core::Value) -> serde_json::Value {
        use cbor4ii::core::Value as C;
        use serde_json::Value as J;
        match v {
            C::Null => J::Null,
            C::Bool(b) => J::Bool(b),
            C::Integer(i) => match (u64::try_from(i), i64::try_from(i)) {
                (Ok(u), _) => J::from(u),
                (_, Ok(s)) => J::from(s),
                _ => J::Null,
            },
            C::Float(f) => serde_json::Number::from_f64(f).map_or(J::Null, J::Number),
            C::Bytes(b) => J::String(base64url(&b)),
            C::Text(s) => J::String(s),
            C::Array(a) => J::Array(a.into_iter().map(cbor_to_json).collect()),
            C::Map(m) => J::Object(
                m.into_iter()
                    .map(|(k, v)| match k {
                        C::Text(k) => (k, cbor_to_json(v)),
                        other => (format!("{other:?}"), cbor_to_json(v)),
                    })
                    .collect(),
            ),
            C::Tag(_, v) => cbor_to_json(*v),
            _ => J::Null,
        }
    }

    fn base64url(b: &[u8]) -> String {
        const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";
        let mut s = String::new();
        for chunk in b.chunks(3) {
            let n = chunk
                .iter()
                .enumerate()
                .fold(0u32, |n, (i, x)| n | u32::from(*x) << (16 - 8 * i));
            for i in 0..=chunk.len() {
                s.push(A[(n >> (18 - 6 * i) & 63) as usize] as char);
            }
        }
        s
    }

    fn validator(kind: &str) -> jsonschema::Validator {
        let text = json_schema(kind).unwrap_or_else(|| panic!("no schema for {kind}"));
        let schema: serde_json::Value = serde_json::from_str(&text).unwrap();
        jsonschema::validator_for(&schema).unwrap()
    }

    fn as_json<M: Message>(m: &M) -> serde_json::Value {
        let bytes = codec::encode(m).unwrap();
        cbor_to_json(cbor4ii::serde::from_slice(&bytes).unwrap())
    }

    fn assert_valid<M: Message>(v: &jsonschema::Validator, m: &M) {
        let j = as_json(m);
        let errors: Vec<String> = v.iter_errors(&j).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "{}: {errors:?}\n{j}", M::KIND);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Every message the wire bounds allow, encoded as the nodes encode it, satisfies
        /// its kind's schema (checked by an independent validator, the `jsonschema` crate).
        #[test]
        fn every_encoded_message_satisfies_its_schema(
            js in arbitrary::joint_state(),
            w in arbitrary::arm_wrench(),
            c in arbitrary::cmd_vel(),
            b in arbitrary::base_state(),
            e in arbitrary::estop(),
            d in arbitrary::diagnostics(),
            ck in arbitrary::sim_clock(),
            g in arbitrary::sim_gamepad(),
            t in arbitrary::sim_truth(),
            f in arbitrary::can_frames(),
            ps in arbitrary::param_set(),
            pr in arbitrary::param_reply(),
        ) {
            assert_valid(&validator(JointState::KIND), &js);
            assert_valid(&validator(ArmWrench::KIND), &w);
            assert_valid(&validator(CmdVel::KIND), &c);
            assert_valid(&validator(BaseState::KIND), &b);
            assert_valid(&validator(EStop::KIND), &e);
            assert_valid(&validator(Diagnostics::KIND), &d);
            assert_valid(&validator(SimClock::KIND), &ck);
            assert_valid(&validator(SimGamepad::KIND), &g);
            assert_valid(&validator(SimTruth::KIND), &t);
            assert_valid(&validator(CanFrames::KIND), &f);
            assert_valid(&validator(ParamSet::KIND), &ps);
            assert_valid(&validator(ParamReply::KIND), &pr);
        }
    }

    #[test]
    fn a_schema_refuses_what_its_message_is_not() {
        let v = validator(CmdVel::KIND);
        let c = CmdVel {
            header: crate::Header::new(crate::NodeName::new("guide").unwrap(), 1, 2),
            source: crate::msg::CmdSource::Guide,
            x_mps: 0.1,
            y_mps: 0.0,
            yaw_radps: 0.0,
        };
        let good = as_json(&c);
        assert!(v.is_valid(&good));
        let mut missing = good.clone();
        missing.as_object_mut().unwrap().remove("x_mps");
        assert!(!v.is_valid(&missing));
        let mut wrong = good.clone();
        wrong["source"] = serde_json::json!("nobody");
        assert!(!v.is_valid(&wrong));
        let mut name = good;
        name["header"]["source"] = serde_json::json!("Has/Slash");
        assert!(!v.is_valid(&name));
        assert_eq!(base64url(&[0xfb, 0xff]), "-_8");
        assert!(json_schema(SIM_SUMMARY_KIND).is_none());
    }

    #[test]
    fn every_key_a_node_puts_has_a_kind_with_a_schema() {
        use crate::keys::{CanDirection, KeySpace};
        use crate::msg::{ArmSide, CmdSource};
        let k = KeySpace::new("irl1").unwrap();
        let node = crate::NodeName::new("base").unwrap();
        let bus = crate::BusName::new("torso").unwrap();
        let keys = [
            k.joint_state(ArmSide::Left),
            k.wrench(ArmSide::Right),
            k.cmd_vel(CmdSource::Teleop),
            k.base_state(),
            k.estop(),
            k.diag(&node),
            k.sim_clock(),
            k.sim_truth(),
            k.sim_gamepad(),
            k.sim_tick_done(&node),
            k.can_bus(&bus, CanDirection::FromDevices),
        ];
        for key in keys {
            let rest = key.strip_prefix("irl1/").unwrap();
            let kind = kind_of_key(rest).unwrap_or_else(|| panic!("{key}"));
            assert!(json_schema(kind).is_some(), "{key}: {kind}");
        }
        assert_eq!(
            kind_of_key(k.sim_summary().strip_prefix("irl1/").unwrap()),
            Some(SIM_SUMMARY_KIND)
        );
    }
}
