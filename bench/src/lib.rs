//! The latency harness's parts: exact order statistics, cyclictest as the machine's floor, a
//! subscriber that checks the daemon's published loop statistics against the timing of every
//! period it publishes, and two subscribers that time the state samples' crossing to another
//! iceoryx2 domain through the tunnel. `balanced-latency` (src/main.rs) runs them;
//! docs/benchmarks.md tells how.

pub mod crossing;
pub mod cyclictest;
pub mod dist;
pub mod window;
