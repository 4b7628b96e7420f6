//! The range checks every section's `validate` uses; each error names its dotted key.

use super::ConfigError;
use crate::units::Joint3;

/// A refusal of the value at `key`.
pub(crate) fn invalid<T>(key: &str, reason: String) -> Result<T, ConfigError> {
    Err(ConfigError::Invalid {
        origin: None,
        key: key.to_owned(),
        reason,
    })
}

/// `v` must be finite.
pub(crate) fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        invalid(key, format!("must be a finite number, got {v}"))
    }
}

/// Both coordinates must be finite.
pub(crate) fn finite2(key: &str, v: [f64; 2]) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        finite(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

/// Every joint must be finite.
pub(crate) fn finite3(key: &str, v: Joint3) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        finite(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

/// `v` must be finite and above 0.
pub(crate) fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        invalid(key, format!("must be greater than 0, got {v}"))
    }
}

/// `v` must be finite and at least 0.
pub(crate) fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        invalid(key, format!("must be 0 or greater, got {v}"))
    }
}

/// Every joint's value must be finite and above 0.
pub(crate) fn positive3(key: &str, v: Joint3) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        positive(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

/// Every joint's value must be finite and at least 0.
pub(crate) fn non_negative3(key: &str, v: Joint3) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        non_negative(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

/// A `[low, high]` range of the operator's draws: low at least 0 (above 0 if
/// `strictly_positive`), high finite and not below low.
pub(crate) fn pair(key: &str, p: [f64; 2], strictly_positive: bool) -> Result<(), ConfigError> {
    if strictly_positive {
        positive(&format!("{key}[0]"), p[0])?;
    } else {
        non_negative(&format!("{key}[0]"), p[0])?;
    }
    finite(&format!("{key}[1]"), p[1])?;
    if p[0] > p[1] {
        return invalid(
            key,
            format!("low ({}) must not exceed high ({})", p[0], p[1]),
        );
    }
    Ok(())
}

/// A whole number of at least 1.
pub(crate) fn at_least_one(key: &str, v: u64) -> Result<(), ConfigError> {
    if v == 0 {
        return invalid(key, "must be at least 1, got 0".into());
    }
    Ok(())
}

/// A text that must not be empty.
pub(crate) fn not_empty(key: &str, v: &str) -> Result<(), ConfigError> {
    if v.is_empty() {
        return invalid(key, "must not be empty".into());
    }
    Ok(())
}
