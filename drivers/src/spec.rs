//! `--bus can:IFACE | shm:NAME`: which back-end, and opening it.

use thiserror::Error;

use crate::bus::CanBus;
use crate::frame::CanId;
use crate::shm::{ShmBus, ShmBusConfig, ShmOpenError};
use crate::socketcan_bus::{RxFilter, SocketCanBus, SocketCanOpenError};

/// Which back-end and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// SocketCAN interface (`can0`, `vcan0`).
    Can(String),
    /// Shared-memory bus name.
    Shm(String),
}

/// Why a bus specification was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BusSpecError {
    /// Neither `can:…` nor `shm:…`.
    #[error("bus {0:?} must be can:IFACE or shm:NAME")]
    Form(String),
    /// Nothing after the colon.
    #[error("bus {0:?} has an empty name")]
    Empty(String),
    /// A name the back-end cannot use.
    #[error("bus {spec:?}: {problem}")]
    Name {
        /// The whole specification as given.
        spec: String,
        /// What is wrong with its name.
        problem: BusNameError,
    },
}

/// What is wrong with a bus name (the part after `can:` or `shm:`).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BusNameError {
    /// Empty.
    #[error("the name is empty")]
    Empty,
    /// Longer than the back-end allows.
    #[error("{kind} name {name:?} is {len} bytes long; at most {max} are allowed")]
    TooLong {
        /// "CAN interface" or "shm bus".
        kind: &'static str,
        /// The name.
        name: String,
        /// Its length, bytes.
        len: usize,
        /// The most allowed.
        max: usize,
    },
    /// A character the back-end does not accept.
    #[error("{kind} name {name:?} contains {bad:?}; {allowed}")]
    Character {
        /// "CAN interface" or "shm bus".
        kind: &'static str,
        /// The name.
        name: String,
        /// The first offending character.
        bad: char,
        /// Which characters are allowed.
        allowed: &'static str,
    },
    /// `.` or `..`, which the kernel refuses as interface names.
    #[error("{0:?} is not a CAN interface name")]
    Dots(String),
}

/// Longest SocketCAN interface name: IFNAMSIZ (16) less the terminating NUL.
pub const MAX_CAN_IFACE_LEN: usize = 15;
/// Longest shm bus name (the same bound as an IPC instance prefix).
pub const MAX_SHM_NAME_LEN: usize = 64;

/// What one back-end accepts as a name.
struct NameRule {
    kind: &'static str,
    max: usize,
    allowed: fn(char) -> bool,
    allowed_text: &'static str,
}

impl NameRule {
    fn check(&self, name: &str) -> Result<(), BusNameError> {
        if name.is_empty() {
            return Err(BusNameError::Empty);
        }
        if name.len() > self.max {
            return Err(BusNameError::TooLong {
                kind: self.kind,
                name: name.to_string(),
                len: name.len(),
                max: self.max,
            });
        }
        if let Some(bad) = name.chars().find(|&c| !(self.allowed)(c)) {
            return Err(BusNameError::Character {
                kind: self.kind,
                name: name.to_string(),
                bad,
                allowed: self.allowed_text,
            });
        }
        Ok(())
    }
}

/// Checks a SocketCAN interface name the way the kernel's `dev_valid_name` does: 1 to 15
/// bytes, not `.` or `..`, no `/`, `:` or whitespace (and, here, printable ASCII only, so
/// that error messages and logs show it as typed).
pub fn check_can_iface(name: &str) -> Result<(), BusNameError> {
    NameRule {
        kind: "CAN interface",
        max: MAX_CAN_IFACE_LEN,
        allowed: |c| c.is_ascii_graphic() && c != '/' && c != ':',
        allowed_text: "use printable ASCII without '/', ':' or spaces",
    }
    .check(name)?;
    if name == "." || name == ".." {
        return Err(BusNameError::Dots(name.to_string()));
    }
    Ok(())
}

/// Checks an shm bus name: 1 to 64 letters, digits, `-` and `_` (it becomes part of the
/// iceoryx2 service name `balanced/bus/NAME`, where `/` would nest and other characters
/// invite confusion between buses).
pub fn check_shm_name(name: &str) -> Result<(), BusNameError> {
    NameRule {
        kind: "shm bus",
        max: MAX_SHM_NAME_LEN,
        allowed: |c| c.is_ascii_alphanumeric() || c == '-' || c == '_',
        allowed_text: "use letters, digits, '-' and '_'",
    }
    .check(name)
}

/// Why a bus could not be opened.
#[derive(Debug, Error)]
pub enum OpenError {
    /// SocketCAN refused.
    #[error("CAN interface {iface}: {source}")]
    Can {
        /// Interface name.
        iface: String,
        /// The back-end's reason.
        #[source]
        source: SocketCanOpenError,
    },
    /// The shm bus refused.
    #[error("shm bus {bus}: {source}")]
    Shm {
        /// Bus name.
        bus: String,
        /// The back-end's reason.
        #[source]
        source: ShmOpenError,
    },
}

/// A bus endpoint of either back-end.
pub type AnyBus = Box<dyn CanBus + Send>;

impl BusSpec {
    /// Opens the bus as endpoint `endpoint` (the shm bus's node name), receiving exactly the
    /// identifiers `rx_ids` on SocketCAN (the shm bus delivers everything; decoders filter).
    pub fn open(&self, endpoint: &str, rx_ids: &[u16]) -> Result<AnyBus, OpenError> {
        Ok(match self {
            BusSpec::Can(iface) => {
                let mut ids = [CanId::Standard(0); 64];
                let n = rx_ids.len().min(ids.len());
                for (slot, id) in ids.iter_mut().zip(rx_ids) {
                    *slot = CanId::Standard(*id);
                }
                Box::new(
                    SocketCanBus::open(iface, RxFilter::Ids(&ids[..n])).map_err(|source| {
                        OpenError::Can {
                            iface: iface.clone(),
                            source,
                        }
                    })?,
                )
            }
            BusSpec::Shm(bus) => Box::new(
                ShmBus::open(bus, endpoint, ShmBusConfig::default()).map_err(|source| {
                    OpenError::Shm {
                        bus: bus.clone(),
                        source,
                    }
                })?,
            ),
        })
    }

    /// Parses `can:IFACE` or `shm:NAME`, refusing a name the back-end cannot use. Every
    /// program that takes a bus goes through here (or through [`BusSpec::can`] and
    /// [`BusSpec::shm`], which check the same way).
    pub fn parse(text: &str) -> Result<Self, BusSpecError> {
        let (kind, name) = text
            .split_once(':')
            .ok_or_else(|| BusSpecError::Form(text.to_string()))?;
        let spec = match kind {
            "can" => BusSpec::can(name),
            "shm" => BusSpec::shm(name),
            _ => return Err(BusSpecError::Form(text.to_string())),
        };
        spec.map_err(|problem| match problem {
            BusNameError::Empty => BusSpecError::Empty(text.to_string()),
            problem => BusSpecError::Name {
                spec: text.to_string(),
                problem,
            },
        })
    }

    /// The SocketCAN interface `iface`, if it is a valid interface name.
    pub fn can(iface: &str) -> Result<Self, BusNameError> {
        check_can_iface(iface)?;
        Ok(BusSpec::Can(iface.to_string()))
    }

    /// The shm bus `name`, if it is a valid bus name.
    pub fn shm(name: &str) -> Result<Self, BusNameError> {
        check_shm_name(name)?;
        Ok(BusSpec::Shm(name.to_string()))
    }
}

impl std::fmt::Display for BusSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BusSpec::Can(i) => write!(f, "can:{i}"),
            BusSpec::Shm(n) => write!(f, "shm:{n}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_forms_and_names_what_is_wrong() {
        assert_eq!(
            BusSpec::parse("can:vcan0"),
            Ok(BusSpec::Can("vcan0".into()))
        );
        assert_eq!(
            BusSpec::parse("shm:robot1"),
            Ok(BusSpec::Shm("robot1".into()))
        );
        assert_eq!(
            BusSpec::parse("can:"),
            Err(BusSpecError::Empty("can:".into()))
        );
        assert_eq!(
            BusSpec::parse("shm:"),
            Err(BusSpecError::Empty("shm:".into()))
        );
        assert_eq!(
            BusSpec::parse("vcan0"),
            Err(BusSpecError::Form("vcan0".into()))
        );
        assert_eq!(
            BusSpec::parse("udp:x"),
            Err(BusSpecError::Form("udp:x".into()))
        );
        assert_eq!(BusSpec::parse(""), Err(BusSpecError::Form("".into())));
        assert_eq!(BusSpec::parse(":x"), Err(BusSpecError::Form(":x".into())));
        assert_eq!(
            BusSpec::parse("SHM:x"),
            Err(BusSpecError::Form("SHM:x".into()))
        );
    }

    #[test]
    fn the_longest_valid_names_pass_and_one_byte_more_is_refused() {
        let iface = "c".repeat(MAX_CAN_IFACE_LEN);
        assert_eq!(
            BusSpec::parse(&format!("can:{iface}")),
            Ok(BusSpec::Can(iface.clone()))
        );
        let long = format!("can:{iface}x");
        let e = BusSpec::parse(&long).unwrap_err();
        assert!(
            matches!(
                &e,
                BusSpecError::Name {
                    problem: BusNameError::TooLong {
                        len: 16,
                        max: 15,
                        ..
                    },
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(e.to_string().contains(&long), "{e}");

        let name = "n".repeat(MAX_SHM_NAME_LEN);
        assert_eq!(
            BusSpec::parse(&format!("shm:{name}")),
            Ok(BusSpec::Shm(name.clone()))
        );
        let e = BusSpec::parse(&format!("shm:{name}n")).unwrap_err();
        assert!(
            matches!(
                &e,
                BusSpecError::Name {
                    problem: BusNameError::TooLong {
                        len: 65,
                        max: 64,
                        ..
                    },
                    ..
                }
            ),
            "{e:?}"
        );
    }

    #[test]
    fn malformed_names_are_refused_naming_the_character() {
        for (spec, bad) in [
            ("shm:a/b", '/'),
            ("shm:../x", '.'),
            ("shm:a b", ' '),
            ("shm:a:b", ':'),
            ("shm:bus\n", '\n'),
            ("shm:r\u{e9}seau", '\u{e9}'),
            ("shm:a\0", '\0'),
            ("can:vcan/0", '/'),
            ("can:vcan 0", ' '),
            ("can:a:b", ':'),
            ("can:\tcan0", '\t'),
            ("can:\u{e9}", '\u{e9}'),
        ] {
            let e = BusSpec::parse(spec).unwrap_err();
            match &e {
                BusSpecError::Name {
                    spec: s,
                    problem: BusNameError::Character { bad: b, .. },
                } => {
                    assert_eq!((s.as_str(), *b), (spec, bad), "{e}");
                }
                other => panic!("{spec:?}: {other:?}"),
            }
            let text = e.to_string();
            assert!(text.contains(&format!("{spec:?}")), "{text}");
            assert!(text.contains(&format!("{bad:?}")), "{text}");
        }
        for dots in ["can:.", "can:.."] {
            assert!(
                matches!(
                    BusSpec::parse(dots),
                    Err(BusSpecError::Name {
                        problem: BusNameError::Dots(_),
                        ..
                    })
                ),
                "{dots}"
            );
        }
    }

    #[test]
    fn names_the_parser_accepts_print_back_as_given() {
        for spec in [
            "can:can0",
            "can:vcan-test_1",
            "shm:e123-clients",
            "shm:A_b-9",
        ] {
            assert_eq!(BusSpec::parse(spec).unwrap().to_string(), spec);
        }
    }

    #[test]
    fn the_constructors_check_like_the_parser() {
        assert_eq!(BusSpec::shm(""), Err(BusNameError::Empty));
        assert_eq!(BusSpec::can(""), Err(BusNameError::Empty));
        assert!(BusSpec::shm("a/b").is_err());
        assert!(BusSpec::can("x".repeat(16).as_str()).is_err());
        assert_eq!(BusSpec::shm("ok-1"), Ok(BusSpec::Shm("ok-1".into())));
    }
}
