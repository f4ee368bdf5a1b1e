//! balanced-sim: the robot as a process on the bus, the offline lock-step simulator, and the
//! controller study run on it.

pub mod drives;
pub mod imu;
pub mod offline;
pub mod power;
pub mod realtime;
pub mod sim_config;
pub mod stand;
pub mod study;
