//! The latency harness's parts: exact order statistics, cyclictest as the machine's floor, and
//! a subscriber that checks the daemon's published loop statistics against the timing of every
//! period it publishes. `balanced-latency` (src/main.rs) runs them; docs/benchmarks.md tells how.

pub mod cyclictest;
pub mod dist;
pub mod window;
