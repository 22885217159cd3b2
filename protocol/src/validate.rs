//! Validation of decoded (and to-be-encoded) values: the typed error and the small checks
//! every message's `validate` is built from.
//!
//! Field paths are dotted and indexed the way a reader would write them:
//! `wheels[2].speed_mps`, `force_base_n[0]`, `header.schema`.

/// A closed interval of acceptable values, in the unit of the field it bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Smallest acceptable value.
    pub min: f64,
    /// Largest acceptable value.
    pub max: f64,
}

impl Range {
    /// `[-limit, limit]`.
    pub const fn symmetric(limit: f64) -> Self {
        Range {
            min: -limit,
            max: limit,
        }
    }

    /// `[0, max]`.
    pub const fn up_to(max: f64) -> Self {
        Range { min: 0.0, max }
    }

    /// Whether `v` lies in the interval (false for NaN).
    pub fn contains(&self, v: f64) -> bool {
        v >= self.min && v <= self.max
    }
}

/// Why a message is not acceptable although it parsed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// A float is NaN or infinite.
    #[error("field `{field}` is not finite")]
    NonFinite {
        /// Path of the field.
        field: String,
    },
    /// A float is finite but outside its wire bounds.
    #[error("field `{field}` = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Path of the field.
        field: String,
        /// The refused value.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A list or string has a length outside its bounds.
    #[error("field `{field}` has length {len}, expected {min}..={max}")]
    Length {
        /// Path of the field.
        field: String,
        /// The refused length (elements, or bytes for strings).
        len: usize,
        /// Shortest acceptable.
        min: usize,
        /// Longest acceptable.
        max: usize,
    },
    /// Anything else: a wrong schema number, lists whose lengths must match, a bad name.
    #[error("field `{field}`: {reason}")]
    Invalid {
        /// Path of the field.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

impl ValidationError {
    /// The same error with `prefix.` put in front of its field path (for nested structs:
    /// `speed_mps` inside `wheels[2]` becomes `wheels[2].speed_mps`).
    pub fn within(self, prefix: &str) -> Self {
        let join = |field: String| format!("{prefix}.{field}");
        match self {
            ValidationError::NonFinite { field } => {
                ValidationError::NonFinite { field: join(field) }
            }
            ValidationError::OutOfRange {
                field,
                value,
                min,
                max,
            } => ValidationError::OutOfRange {
                field: join(field),
                value,
                min,
                max,
            },
            ValidationError::Length {
                field,
                len,
                min,
                max,
            } => ValidationError::Length {
                field: join(field),
                len,
                min,
                max,
            },
            ValidationError::Invalid { field, reason } => ValidationError::Invalid {
                field: join(field),
                reason,
            },
        }
    }

    /// The path of the offending field.
    pub fn field(&self) -> &str {
        match self {
            ValidationError::NonFinite { field }
            | ValidationError::OutOfRange { field, .. }
            | ValidationError::Length { field, .. }
            | ValidationError::Invalid { field, .. } => field,
        }
    }
}

/// Checks that `v` is finite and within `range`.
pub(crate) fn check(field: &str, v: f64, range: Range) -> Result<(), ValidationError> {
    if !v.is_finite() {
        return Err(ValidationError::NonFinite {
            field: field.to_owned(),
        });
    }
    if !range.contains(v) {
        return Err(ValidationError::OutOfRange {
            field: field.to_owned(),
            value: v,
            min: range.min,
            max: range.max,
        });
    }
    Ok(())
}

/// Checks every element of `values` (paths `field[i]`).
pub(crate) fn check_all(field: &str, values: &[f64], range: Range) -> Result<(), ValidationError> {
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() || !range.contains(v) {
            return check(&format!("{field}[{i}]"), v, range);
        }
    }
    Ok(())
}

/// Checks a length (of a list, or of a string in bytes).
pub(crate) fn check_len(
    field: &str,
    len: usize,
    min: usize,
    max: usize,
) -> Result<(), ValidationError> {
    if (min..=max).contains(&len) {
        Ok(())
    } else {
        Err(ValidationError::Length {
            field: field.to_owned(),
            len,
            min,
            max,
        })
    }
}

/// An [`ValidationError::Invalid`] for `field`.
pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ValidationError {
    ValidationError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Checks a metric or parameter name: 1..=`max` bytes of `[a-z0-9_.]`, dots separating
/// non-empty words (`rx.stale`, `guidance.k_f_m_per_ns`).
pub(crate) fn check_dotted_name(field: &str, s: &str, max: usize) -> Result<(), ValidationError> {
    check_len(field, s.len(), 1, max)?;
    if let Some(c) = s
        .chars()
        .find(|&c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '.'))
    {
        return Err(invalid(
            field,
            format!("character {c:?} outside [a-z0-9_.]"),
        ));
    }
    if s.split('.').any(str::is_empty) {
        return Err(invalid(field, "empty word between dots"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_classifies() {
        let r = Range::symmetric(1.0);
        assert!(check("x", 1.0, r).is_ok());
        assert!(check("x", -1.0, r).is_ok());
        assert!(matches!(
            check("x", f64::NAN, r),
            Err(ValidationError::NonFinite { .. })
        ));
        assert!(matches!(
            check("x", f64::NEG_INFINITY, r),
            Err(ValidationError::NonFinite { .. })
        ));
        assert!(matches!(
            check("x", 1.5, r),
            Err(ValidationError::OutOfRange { value, .. }) if value == 1.5
        ));
    }

    #[test]
    fn check_all_names_the_index() {
        let e = check_all("v", &[0.0, 0.0, f64::NAN], Range::up_to(1.0)).unwrap_err();
        assert_eq!(
            e,
            ValidationError::NonFinite {
                field: "v[2]".into()
            }
        );
    }

    #[test]
    fn within_prefixes_the_path() {
        let e = check("speed_mps", f64::NAN, Range::up_to(1.0))
            .unwrap_err()
            .within("wheels[2]");
        assert_eq!(e.field(), "wheels[2].speed_mps");
    }

    #[test]
    fn dotted_names() {
        assert!(check_dotted_name("n", "rx.stale", 64).is_ok());
        assert!(check_dotted_name("n", "a", 64).is_ok());
        for bad in ["", ".a", "a.", "a..b", "A", "a/b", "a*"] {
            assert!(check_dotted_name("n", bad, 64).is_err(), "{bad}");
        }
        assert!(check_dotted_name("n", "abcd", 3).is_err());
    }
}
