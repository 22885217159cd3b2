//! Which message a key carries: the monitor's key expressions and the pure routing of a
//! received key to a [`Topic`].

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{ArmSide, CmdSource};

/// What a key under the robot's namespace carries, as far as the monitor is concerned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Topic {
    /// `<ns>/torso/arm/<side>/joint_state`.
    JointState(ArmSide),
    /// `<ns>/torso/arm/<side>/wrench`.
    Wrench(ArmSide),
    /// `<ns>/cmd_vel/<source>`.
    CmdVel(CmdSource),
    /// `<ns>/base/state`.
    BaseState,
    /// `<ns>/estop`.
    EStop,
    /// `<ns>/diag/<node>`.
    Diagnostics(String),
    /// `<ns>/sim/clock`.
    SimClock,
    /// `<ns>/sim/truth`.
    SimTruth,
    /// `<ns>/sim/summary` (JSON, not a CBOR message).
    SimSummary,
    /// `<ns>/alive/<node>` (a liveliness token).
    Alive(String),
}

/// The key expressions the monitor subscribes to (data; liveliness is
/// [`KeySpace::alive_any`]). Not `<ns>/**`: the CAN tunnel and the lockstep
/// acknowledgements are of no use to a viewer and are the bulk of a simulation's traffic.
pub fn subscriptions(keys: &KeySpace) -> Vec<String> {
    let mut v = Vec::new();
    for side in ArmSide::BOTH {
        v.push(keys.joint_state(side));
        v.push(keys.wrench(side));
    }
    v.extend([
        keys.cmd_vel_any(),
        keys.base_state(),
        keys.estop(),
        keys.diag_any(),
        keys.sim_clock(),
        keys.sim_truth(),
        keys.sim_summary(),
    ]);
    v
}

/// The key without the namespace and its slash (`base/state`), or `None` when it is not under
/// `keys`' namespace.
pub fn key_in_namespace<'a>(keys: &KeySpace, key: &'a str) -> Option<&'a str> {
    key.strip_prefix(keys.namespace())?.strip_prefix('/')
}

/// The topic of `key`, or `None` for a key the monitor does not show (another namespace, an
/// unknown source or node name).
///
/// ```
/// use handguide::monitor::route::{Topic, route};
/// use handguide_protocol::keys::KeySpace;
/// use handguide_protocol::msg::{ArmSide, CmdSource};
///
/// let keys = KeySpace::new("irl1").unwrap();
/// assert_eq!(route(&keys, "irl1/base/state"), Some(Topic::BaseState));
/// assert_eq!(route(&keys, "irl1/cmd_vel/teleop"), Some(Topic::CmdVel(CmdSource::Teleop)));
/// assert_eq!(route(&keys, "irl1/torso/arm/left/wrench"), Some(Topic::Wrench(ArmSide::Left)));
/// assert_eq!(route(&keys, "irl1/alive/base"), Some(Topic::Alive("base".into())));
/// assert_eq!(route(&keys, "irl2/base/state"), None);
/// assert_eq!(route(&keys, "irl1/cmd_vel/nobody"), None);
/// ```
pub fn route(keys: &KeySpace, key: &str) -> Option<Topic> {
    let rest = key_in_namespace(keys, key)?;
    let chunks: Vec<&str> = rest.split('/').collect();
    let side = |s: &str| ArmSide::BOTH.into_iter().find(|side| side.to_string() == s);
    let node = |s: &str| NodeName::new(s).ok().map(|_| s.to_owned());
    match chunks.as_slice() {
        ["torso", "arm", s, "joint_state"] => side(s).map(Topic::JointState),
        ["torso", "arm", s, "wrench"] => side(s).map(Topic::Wrench),
        ["cmd_vel", source] => source.parse().ok().map(Topic::CmdVel),
        ["base", "state"] => Some(Topic::BaseState),
        ["estop"] => Some(Topic::EStop),
        ["diag", n] => node(n).map(Topic::Diagnostics),
        ["sim", "clock"] => Some(Topic::SimClock),
        ["sim", "truth"] => Some(Topic::SimTruth),
        ["sim", "summary"] => Some(Topic::SimSummary),
        ["alive", n] => node(n).map(Topic::Alive),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_subscription_routes_to_a_topic() {
        let keys = KeySpace::new("ns9").unwrap();
        for k in subscriptions(&keys) {
            // Wildcard keys stand for a family: substitute a member.
            let k = k
                .replace("cmd_vel/*", "cmd_vel/guide")
                .replace("diag/*", "diag/arm");
            assert!(route(&keys, &k).is_some(), "{k}");
        }
        assert_eq!(
            route(&keys, &keys.diag(&NodeName::new("arm").unwrap())),
            Some(Topic::Diagnostics("arm".into()))
        );
        assert_eq!(
            route(&keys, &keys.joint_state(ArmSide::Right)),
            Some(Topic::JointState(ArmSide::Right))
        );
    }

    #[test]
    fn foreign_and_partial_keys_are_not_routed() {
        let keys = KeySpace::new("ns9").unwrap();
        for k in [
            "ns9",
            "ns9/",
            "ns90/base/state",
            "ns9/base",
            "ns9/base/state/extra",
            "ns9/torso/arm/middle/wrench",
            "ns9/sim/can/base/to_devices",
            "other/ns9/base/state",
        ] {
            assert_eq!(route(&keys, k), None, "{k}");
        }
        assert_eq!(
            key_in_namespace(&keys, "ns9/base/state"),
            Some("base/state")
        );
        assert_eq!(key_in_namespace(&keys, "ns90/base/state"), None);
    }
}
