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
        /// Serialised as a plain string; deserialisation re-checks the rule.
        #[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(String);

        impl $name {
            /// A name, refused unless it follows the rule in [`check_name`].
            pub fn new(s: &str) -> Result<Self, NameError> {
                check_name(s)?;
                Ok(Self(s.to_owned()))
            }

            /// The name as a string slice.
            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl TryFrom<String> for $name {
            type Error = NameError;
            fn try_from(s: String) -> Result<Self, Self::Error> {
                check_name(&s)?;
                Ok(Self(s))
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
                n.0
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(&self.0)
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
    }
}
