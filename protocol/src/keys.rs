//! Key expressions, all under one robot namespace so several robots share a network without
//! hearing each other. Nodes build keys here, never from literals.
//!
//! | builder | key |
//! |---|---|
//! | [`joint_state`](KeySpace::joint_state) | `<ns>/torso/arm/<left\|right>/joint_state` |
//! | [`wrench`](KeySpace::wrench) | `<ns>/torso/arm/<left\|right>/wrench` |
//! | [`cmd_vel`](KeySpace::cmd_vel) | `<ns>/cmd_vel/<source>` |
//! | [`base_state`](KeySpace::base_state) | `<ns>/base/state` |
//! | [`estop`](KeySpace::estop) | `<ns>/estop` |
//! | [`diag`](KeySpace::diag) | `<ns>/diag/<node>` |
//! | [`alive`](KeySpace::alive) | `<ns>/alive/<node>` (liveliness token) |
//! | [`param`](KeySpace::param) | `<ns>/param/<node>` (queryable) |
//! | [`sim_clock`](KeySpace::sim_clock) | `<ns>/sim/clock` |
//! | [`sim_truth`](KeySpace::sim_truth) | `<ns>/sim/truth` |
//! | [`can_bus`](KeySpace::can_bus) | `<ns>/sim/can/<bus>/<to_devices\|from_devices>` |
//!
//! Every chunk is either a fixed word or a validated [`NodeName`]/[`BusName`]/namespace, so
//! no key contains a wildcard or an empty chunk; only the `*_any` builders return wildcard
//! expressions, for subscribers.

use crate::msg::{ArmSide, CmdSource};
use crate::name::{BusName, NameError, NodeName, check_name};

/// Selector argument naming the parameter of a get query on [`KeySpace::param`].
pub const PARAM_NAME_ARG: &str = "name";

/// A namespace that is not a valid key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid key namespace {namespace:?}: {source}")]
pub struct KeyError {
    /// The refused namespace.
    pub namespace: String,
    /// Why.
    pub source: NameError,
}

/// Direction of tunnelled CAN traffic, seen from the devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanDirection {
    /// Frames the hosts send to the devices. Key chunk `to_devices`.
    ToDevices,
    /// Frames the devices send to the hosts. Key chunk `from_devices`.
    FromDevices,
}

impl CanDirection {
    /// The key chunk.
    pub fn as_str(self) -> &'static str {
        match self {
            CanDirection::ToDevices => "to_devices",
            CanDirection::FromDevices => "from_devices",
        }
    }
}

/// The key builders of one robot namespace.
///
/// ```
/// use handguide_protocol::keys::KeySpace;
/// use handguide_protocol::msg::{ArmSide, CmdSource};
///
/// let keys = KeySpace::new("irl1").unwrap();
/// assert_eq!(keys.cmd_vel(CmdSource::Guide), "irl1/cmd_vel/guide");
/// assert_eq!(keys.joint_state(ArmSide::Left), "irl1/torso/arm/left/joint_state");
/// assert!(KeySpace::new("irl1/*").is_err());
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct KeySpace {
    ns: String,
}

impl KeySpace {
    /// A key space under `namespace` (one chunk, rule of [`check_name`], e.g. `irl1`).
    pub fn new(namespace: &str) -> Result<Self, KeyError> {
        check_name(namespace).map_err(|source| KeyError {
            namespace: namespace.to_owned(),
            source,
        })?;
        Ok(KeySpace {
            ns: namespace.to_owned(),
        })
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.ns
    }

    fn key(&self, rest: &[&str]) -> String {
        let mut k = self.ns.clone();
        for chunk in rest {
            k.push('/');
            k.push_str(chunk);
        }
        k
    }

    /// `<ns>/torso/arm/<side>/joint_state`.
    pub fn joint_state(&self, side: ArmSide) -> String {
        self.key(&["torso", "arm", side.as_str(), "joint_state"])
    }

    /// `<ns>/torso/arm/<side>/wrench`.
    pub fn wrench(&self, side: ArmSide) -> String {
        self.key(&["torso", "arm", side.as_str(), "wrench"])
    }

    /// `<ns>/cmd_vel/<source>`.
    pub fn cmd_vel(&self, source: CmdSource) -> String {
        self.key(&["cmd_vel", source.as_str()])
    }

    /// `<ns>/cmd_vel/*`: every command source (the base node's subscription).
    pub fn cmd_vel_any(&self) -> String {
        self.key(&["cmd_vel", "*"])
    }

    /// `<ns>/base/state`.
    pub fn base_state(&self) -> String {
        self.key(&["base", "state"])
    }

    /// `<ns>/estop`.
    pub fn estop(&self) -> String {
        self.key(&["estop"])
    }

    /// `<ns>/diag/<node>`.
    pub fn diag(&self, node: &NodeName) -> String {
        self.key(&["diag", node.as_str()])
    }

    /// `<ns>/diag/*`.
    pub fn diag_any(&self) -> String {
        self.key(&["diag", "*"])
    }

    /// `<ns>/alive/<node>`: the node's liveliness token.
    pub fn alive(&self, node: &NodeName) -> String {
        self.key(&["alive", node.as_str()])
    }

    /// `<ns>/alive/*`.
    pub fn alive_any(&self) -> String {
        self.key(&["alive", "*"])
    }

    /// `<ns>/param/<node>`: the node's parameter queryable (see [`crate::msg::ParamSet`]).
    pub fn param(&self, node: &NodeName) -> String {
        self.key(&["param", node.as_str()])
    }

    /// `<ns>/param/<node>?name=<param>`: a selector to get one parameter (`None`: all).
    pub fn param_get_selector(&self, node: &NodeName, param: Option<&str>) -> String {
        match param {
            Some(p) => format!("{}?{PARAM_NAME_ARG}={p}", self.param(node)),
            None => self.param(node),
        }
    }

    /// `<ns>/sim/clock`.
    pub fn sim_clock(&self) -> String {
        self.key(&["sim", "clock"])
    }

    /// `<ns>/sim/tick_done/<node>`: a node's lockstep acknowledgement.
    pub fn sim_tick_done(&self, node: &NodeName) -> String {
        self.key(&["sim", "tick_done", node.as_str()])
    }

    /// `<ns>/sim/tick_done/*`: every node's lockstep acknowledgement.
    pub fn sim_tick_done_any(&self) -> String {
        self.key(&["sim", "tick_done", "*"])
    }

    /// `<ns>/sim/ready/<node>`: a lockstep participant's liveliness token, declared once the
    /// node's loop has started (every subscriber of the node declared before it), and the
    /// simulator's once its own subscribers are (docs/NODES.md, "Lockstep simulation").
    pub fn sim_ready(&self, node: &NodeName) -> String {
        self.key(&["sim", "ready", node.as_str()])
    }

    /// `<ns>/sim/ready/*`.
    pub fn sim_ready_any(&self) -> String {
        self.key(&["sim", "ready", "*"])
    }

    /// `<ns>/sim/sees/<node>/<other>`: a liveliness token `node` holds while it sees
    /// `other`'s [`sim_ready`](Self::sim_ready) token, i.e. while it has a direct link to
    /// `other` and every subscriber `other` declared before it.
    pub fn sim_sees(&self, node: &NodeName, other: &NodeName) -> String {
        self.key(&["sim", "sees", node.as_str(), other.as_str()])
    }

    /// `<ns>/sim/sees/*/*`.
    pub fn sim_sees_any(&self) -> String {
        self.key(&["sim", "sees", "*", "*"])
    }

    /// `<ns>/sim/gamepad`: the simulated gamepad's input events (a teleop node with
    /// `device = "sim"` reads them).
    pub fn sim_gamepad(&self) -> String {
        self.key(&["sim", "gamepad"])
    }

    /// `<ns>/sim/summary`: the simulator's final run summary (JSON).
    pub fn sim_summary(&self) -> String {
        self.key(&["sim", "summary"])
    }

    /// `<ns>/sim/truth`.
    pub fn sim_truth(&self) -> String {
        self.key(&["sim", "truth"])
    }

    /// `<ns>/sim/can/<bus>/<dir>`: one direction of a simulated CAN bus.
    pub fn can_bus(&self, bus: &BusName, dir: CanDirection) -> String {
        self.key(&["sim", "can", bus.as_str(), dir.as_str()])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Zenoh's intersection rule for the subset used here: `*` matches exactly one chunk,
    /// `**` any number of chunks (tests only; the crate has no Zenoh dependency).
    fn intersects(a: &[&str], b: &[&str]) -> bool {
        match (a.first(), b.first()) {
            (None, None) => true,
            (Some(&"**"), _) => intersects(&a[1..], b) || (!b.is_empty() && intersects(a, &b[1..])),
            (_, Some(&"**")) => intersects(b, a),
            (Some(x), Some(y)) => {
                (*x == "*" || *y == "*" || x == y) && intersects(&a[1..], &b[1..])
            }
            _ => false,
        }
    }

    fn ke_intersects(a: &str, b: &str) -> bool {
        let a: Vec<&str> = a.split('/').collect();
        let b: Vec<&str> = b.split('/').collect();
        intersects(&a, &b)
    }

    fn concrete(ks: &KeySpace) -> Vec<String> {
        let node = NodeName::new("guide").unwrap();
        let bus = BusName::new("can0").unwrap();
        let mut keys = vec![
            ks.base_state(),
            ks.estop(),
            ks.diag(&node),
            ks.alive(&node),
            ks.param(&node),
            ks.sim_clock(),
            ks.sim_truth(),
            ks.sim_ready(&node),
            ks.sim_sees(&node, &NodeName::new("arm").unwrap()),
            ks.can_bus(&bus, CanDirection::ToDevices),
            ks.can_bus(&bus, CanDirection::FromDevices),
        ];
        for side in ArmSide::BOTH {
            keys.push(ks.joint_state(side));
            keys.push(ks.wrench(side));
        }
        for s in CmdSource::ALL {
            keys.push(ks.cmd_vel(s));
        }
        keys
    }

    fn wildcards(ks: &KeySpace) -> Vec<String> {
        vec![
            ks.cmd_vel_any(),
            ks.diag_any(),
            ks.alive_any(),
            ks.sim_ready_any(),
            ks.sim_sees_any(),
        ]
    }

    #[test]
    fn layout() {
        let ks = KeySpace::new("irl1").unwrap();
        assert_eq!(
            ks.joint_state(ArmSide::Left),
            "irl1/torso/arm/left/joint_state"
        );
        assert_eq!(ks.wrench(ArmSide::Right), "irl1/torso/arm/right/wrench");
        assert_eq!(ks.cmd_vel(CmdSource::Teleop), "irl1/cmd_vel/teleop");
        assert_eq!(ks.cmd_vel_any(), "irl1/cmd_vel/*");
        assert_eq!(ks.base_state(), "irl1/base/state");
        assert_eq!(ks.estop(), "irl1/estop");
        let n = NodeName::new("base").unwrap();
        assert_eq!(ks.diag(&n), "irl1/diag/base");
        assert_eq!(ks.alive(&n), "irl1/alive/base");
        assert_eq!(ks.param(&n), "irl1/param/base");
        assert_eq!(
            ks.param_get_selector(&n, Some("guidance.k_f_m_per_ns")),
            "irl1/param/base?name=guidance.k_f_m_per_ns"
        );
        assert_eq!(ks.sim_clock(), "irl1/sim/clock");
        assert_eq!(ks.sim_truth(), "irl1/sim/truth");
        assert_eq!(ks.sim_ready(&n), "irl1/sim/ready/base");
        assert_eq!(
            ks.sim_sees(&n, &NodeName::new("arm").unwrap()),
            "irl1/sim/sees/base/arm"
        );
        assert_eq!(
            ks.can_bus(&BusName::new("can0").unwrap(), CanDirection::FromDevices),
            "irl1/sim/can/can0/from_devices"
        );
    }

    #[test]
    fn namespace_is_one_valid_chunk() {
        for bad in ["", "a/b", "*", "**", "a*", "$x", "Irl1", "x?y"] {
            assert!(KeySpace::new(bad).is_err(), "{bad}");
        }
        assert_eq!(KeySpace::new("lab-2").unwrap().namespace(), "lab-2");
    }

    #[test]
    fn no_wildcards_or_empty_chunks() {
        let ks = KeySpace::new("irl1").unwrap();
        let keys = concrete(&ks);
        for k in &keys {
            assert!(k.split('/').all(|c| !c.is_empty()), "{k}");
            assert!(!k.contains(['*', '$', '?', '#']), "{k}");
        }
        // And they are pairwise distinct: no two topics share a key.
        for (i, a) in keys.iter().enumerate() {
            for b in &keys[i + 1..] {
                assert!(!ke_intersects(a, b), "{a} ~ {b}");
            }
        }
    }

    #[test]
    fn wildcards_match_their_family_only() {
        let ks = KeySpace::new("irl1").unwrap();
        let keys = concrete(&ks);
        let n = NodeName::new("guide").unwrap();
        let family = [
            (ks.cmd_vel_any(), "irl1/cmd_vel/"),
            (ks.diag_any(), "irl1/diag/"),
            (ks.alive_any(), "irl1/alive/"),
            (ks.sim_ready_any(), "irl1/sim/ready/"),
            (ks.sim_sees_any(), "irl1/sim/sees/"),
        ];
        for (wild, prefix) in family {
            for k in &keys {
                assert_eq!(
                    ke_intersects(&wild, k),
                    k.starts_with(prefix),
                    "{wild} ~ {k}"
                );
            }
        }
        assert!(ke_intersects(&ks.diag_any(), &ks.diag(&n)));
    }

    #[test]
    fn namespaces_never_overlap() {
        let a = KeySpace::new("irl1").unwrap();
        let b = KeySpace::new("irl1-b").unwrap();
        let all_a: Vec<String> = concrete(&a).into_iter().chain(wildcards(&a)).collect();
        let all_b: Vec<String> = concrete(&b).into_iter().chain(wildcards(&b)).collect();
        for ka in &all_a {
            for kb in &all_b {
                assert!(!ke_intersects(ka, kb), "{ka} ~ {kb}");
            }
        }
    }

    #[test]
    fn test_matcher_follows_zenoh_rules() {
        assert!(ke_intersects("a/*/c", "a/b/c"));
        assert!(!ke_intersects("a/*", "a/b/c"));
        assert!(ke_intersects("a/**", "a/b/c"));
        assert!(ke_intersects("a/**", "a"));
        assert!(!ke_intersects("a/b", "x/b"));
    }
}
