//! The daemon's telemetry to another computer, over Zenoh through iceoryx2's own link tunnel
//! (docs/remote.md): which services cross ([`services`]), what a Zenoh configuration must say
//! and what the robot's access control admits ([`policy`]), the link that moves the samples
//! ([`link`]), and the commands of a viewer allowed to drive ([`drive`]), beside it in the same
//! Zenoh session.

pub mod drive;
pub mod link;
pub mod policy;
pub mod services;
