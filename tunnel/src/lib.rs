//! The daemon's telemetry to another computer, over Zenoh through iceoryx2's own link tunnel
//! (docs/remote.md): which services cross ([`services`]), what a Zenoh configuration must say
//! ([`policy`]), and the link that moves the samples ([`link`]).

pub mod link;
pub mod policy;
pub mod services;
