//! The one error a value of the controller's configuration is refused with, and the checks the
//! typed sections ([`crate::config`]) and the robot parameters ([`crate::params`]) share.

use thiserror::Error;

/// A value outside what the controller can run, naming its key (`section.name`) so that the
/// owner of the file can find it.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{key} {reason}")]
pub struct Invalid {
    pub key: String,
    pub reason: String,
}

/// Rejects a value that is not finite and strictly positive, naming `section.name`.
pub fn positive(section: &str, name: &str, value: f64) -> Result<(), Invalid> {
    if !value.is_finite() {
        return Err(invalid(
            section,
            name,
            format!("must be a finite number (got {value})"),
        ));
    }
    if value <= 0.0 {
        return Err(invalid(section, name, format!("must be > 0 (got {value})")));
    }
    Ok(())
}

/// The error for `section.name` (just `name` at the top level of a file).
pub fn invalid(section: &str, name: &str, reason: String) -> Invalid {
    Invalid {
        key: if section.is_empty() {
            name.to_string()
        } else {
            format!("{section}.{name}")
        },
        reason,
    }
}
