//! Validated short names that are safe as one chunk of a Zenoh key expression: node names,
//! CAN bus names and robot namespaces.
//!
//! The rule is deliberately narrow: 1 to 32 characters from `[a-z0-9_-]`. That excludes every
//! character with a meaning in key expressions (`/`, `*`, `$`, `?`, `#`) and every character
//! a shell, a file name or a metric label would need quoting for.

use serde::{Deserialize, Serialize};

/// Longest name, in characters (and bytes: names are ASCII).
pub const MAX_NAME_LEN: usize = 32;

/// Why a name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The name is the empty string.
    #[error("name is empty")]
    Empty,
    /// The name is longer than [`MAX_NAME_LEN`].
    #[error("name has {len} characters, at most {max} allowed")]
    TooLong {
        /// Length of the refused name, in bytes.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The name contains a character outside `[a-z0-9_-]`.
    #[error("name contains {ch:?} at byte {index}; only [a-z0-9_-] allowed")]
    BadChar {
        /// The first offending character.
        ch: char,
        /// Its byte offset.
        index: usize,
    },
}

/// Checks `s` against the name rule (see the module docs).
pub fn check_name(s: &str) -> Result<(), NameError> {
    if s.is_empty() {
        return Err(NameError::Empty);
    }
    if s.len() > MAX_NAME_LEN {
        return Err(NameError::TooLong {
            len: s.len(),
            max: MAX_NAME_LEN,
        });
    }
    match s
        .char_indices()
        .find(|&(_, c)| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-'))
    {
        Some((index, ch)) => Err(NameError::BadChar { ch, index }),
        None => Ok(()),
    }
}

macro_rules! chunk_name {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        ///
        /// Serialised as a plain string; deserialisation re-checks the rule. Held inline
        /// (at most [`MAX_NAME_LEN`] ASCII bytes): making, copying, encoding or decoding a
        /// name never allocates, so the headers of the hot messages cost nothing on the heap.
        #[derive(Clone)]
        pub struct $name {
            len: u8,
            bytes: [u8; MAX_NAME_LEN],
        }

        impl $name {
            /// A name, refused unless it follows the rule in [`check_name`].
            pub fn new(s: &str) -> Result<Self, NameError> {
                check_name(s)?;
                let mut bytes = [0u8; MAX_NAME_LEN];
                bytes[..s.len()].copy_from_slice(s.as_bytes());
                Ok(Self {
                    len: s.len() as u8,
                    bytes,
                })
            }

            /// The name as a string slice.
            pub fn as_str(&self) -> &str {
                // Only `new` writes the bytes, and only after `check_name` (ASCII).
                std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or_default()
            }
        }

        impl std::fmt::Debug for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_tuple(stringify!($name)).field(&self.as_str()).finish()
            }
        }

        impl PartialEq for $name {
            fn eq(&self, other: &Self) -> bool {
                self.as_str() == other.as_str()
            }
        }

        impl Eq for $name {}

        impl PartialOrd for $name {
            fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
                Some(self.cmp(other))
            }
        }

        impl Ord for $name {
            fn cmp(&self, other: &Self) -> std::cmp::Ordering {
                self.as_str().cmp(other.as_str())
            }
        }

        impl std::hash::Hash for $name {
            fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
                self.as_str().hash(state)
            }
        }

        impl schemars::JsonSchema for $name {
            fn schema_name() -> std::borrow::Cow<'static, str> {
                stringify!($name).into()
            }
            fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
                schemars::json_schema!({
                    "type": "string",
                    "pattern": "^[a-z0-9_-]{1,32}$",
                    "description": "1 to 32 characters from [a-z0-9_-]"
                })
            }
        }

        impl Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct V;
                impl serde::de::Visitor<'_> for V {
                    type Value = $name;
                    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                        f.write_str("a name of 1 to 32 characters from [a-z0-9_-]")
                    }
                    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<$name, E> {
                        $name::new(v).map_err(E::custom)
                    }
                }
                d.deserialize_str(V)
            }
        }

        impl TryFrom<String> for $name {
            type Error = NameError;
            fn try_from(s: String) -> Result<Self, Self::Error> {
                Self::new(&s)
            }
        }

        impl TryFrom<&str> for $name {
            type Error = NameError;
            fn try_from(s: &str) -> Result<Self, Self::Error> {
                Self::new(s)
            }
        }

        impl std::str::FromStr for $name {
            type Err = NameError;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                Self::new(s)
            }
        }

        impl From<$name> for String {
            fn from(n: $name) -> String {
                n.as_str().to_owned()
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                self.as_str()
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

chunk_name!(
    /// The name of a node (`arm`, `guide`, `base`, `teleop`, `sim`, ...): the `source` of
    /// every header and the last chunk of its `diag`, `alive` and `param` keys.
    NodeName
);

chunk_name!(
    /// The name of a CAN bus (`can0`, `irl1`): the `<bus>` chunk of the simulated-bus keys.
    BusName
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_the_rule() {
        for ok in ["a", "arm", "base-node_2", "0", &"x".repeat(32)] {
            assert!(NodeName::new(ok).is_ok(), "{ok}");
        }
    }

    #[test]
    fn refuses_outside_the_rule() {
        assert_eq!(NodeName::new(""), Err(NameError::Empty));
        assert_eq!(
            NodeName::new(&"x".repeat(33)),
            Err(NameError::TooLong { len: 33, max: 32 })
        );
        for (bad, ch) in [
            ("a/b", '/'),
            ("a*", '*'),
            ("$x", '$'),
            ("Arm", 'A'),
            ("a b", ' '),
            ("é", 'é'),
            ("a?", '?'),
            ("a#", '#'),
            ("a.b", '.'),
        ] {
            match NodeName::new(bad) {
                Err(NameError::BadChar { ch: c, .. }) => assert_eq!(c, ch, "{bad}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    #[test]
    fn deserialisation_rechecks() {
        let good = cbor4ii::serde::to_vec(Vec::new(), &"guide").unwrap();
        let n: BusName = cbor4ii::serde::from_slice(&good).unwrap();
        assert_eq!(n.as_str(), "guide");
        let bad = cbor4ii::serde::to_vec(Vec::new(), &"no/slash").unwrap();
        assert!(cbor4ii::serde::from_slice::<NodeName>(&bad).is_err());
        // Not a string at all, and a string one byte too long.
        let num = cbor4ii::serde::to_vec(Vec::new(), &7u8).unwrap();
        assert!(cbor4ii::serde::from_slice::<NodeName>(&num).is_err());
        let long = cbor4ii::serde::to_vec(Vec::new(), &"x".repeat(33)).unwrap();
        assert!(cbor4ii::serde::from_slice::<NodeName>(&long).is_err());
        // Round trip of the longest name, as a plain CBOR text string.
        let max = NodeName::new(&"z".repeat(32)).unwrap();
        let bytes = cbor4ii::serde::to_vec(Vec::new(), &max).unwrap();
        assert_eq!(
            bytes,
            cbor4ii::serde::to_vec(Vec::new(), &"z".repeat(32)).unwrap()
        );
        assert_eq!(cbor4ii::serde::from_slice::<NodeName>(&bytes).unwrap(), max);
    }

    #[test]
    fn equality_order_and_hash_are_the_strings() {
        use std::collections::BTreeSet;
        use std::hash::{BuildHasher, RandomState};
        let names = ["guide", "arm", "base", "arm-left", "a"];
        let set: BTreeSet<NodeName> = names.iter().map(|n| NodeName::new(n).unwrap()).collect();
        let mut want = names.to_vec();
        want.sort();
        assert_eq!(set.iter().map(NodeName::as_str).collect::<Vec<_>>(), want);
        let h = RandomState::new();
        let a = NodeName::new("arm").unwrap();
        assert_eq!(h.hash_one(&a), h.hash_one("arm"));
        assert_eq!(a, NodeName::new("arm").unwrap());
        assert_ne!(a, NodeName::new("arm-left").unwrap());
        assert_eq!(format!("{a:?}"), "NodeName(\"arm\")");
        assert_eq!(String::from(a), "arm");
    }
}
