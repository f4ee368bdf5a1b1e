//! Zero-copy payloads and service names shared by every balanced process (docs/daemon.md, "IPC (iceoryx2)").
//!
//! Every process must be built against the same iceoryx2 version (the workspace pins one).

pub mod config_doc;
pub mod histogram;
pub mod instance;
pub mod payloads;
pub mod root;
pub mod services;
pub mod text;

pub use payloads::*;
pub use services::{IpcError, ServiceNames, Svc, Topic, DEFAULT_PREFIX};
pub use text::FixedText;
