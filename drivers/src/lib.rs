//! Everything between a typed robot message and a frame on a CAN bus.
//!
//! - [`CanBus`]: the back-end independent endpoint, implemented by [`SocketCanBus`] (the kernel's
//!   SocketCAN: `can0` on the robot, `vcan0` in tests) and [`ShmBus`] (a CAN bus emulated over
//!   iceoryx2 shared memory, for machines without CAN).
//! - [`codec`]: ODrive CANSimple (firmware 0.6.x) and IMU frames as one [`Message`] enum.
//! - [`units`]: the single conversion point between drive and wheel units.
//!
//! Nothing on the send/receive paths allocates.

#![deny(missing_docs)]

pub mod bus;
pub mod codec;
pub mod frame;
pub mod sample;
pub mod shm;
pub mod socketcan_bus;
pub mod spec;

pub mod units;

pub use bus::{BusState, BusStats, CanBus, RecvError, SendError};
pub use codec::{
    AxisState, CodecConfigError, ControlMode, DecodeError, InputMode, Message, NodeId, NodeMap,
    OdriveFirmware, ProcedureResult, Signals, Wheel, IMU_PITCH_ID, IMU_YAW_ID, MAX_SIGNALS,
};
pub use frame::{CanFrame, CanId, FrameError};
pub use sample::{frame_of, frame_sample};
pub use shm::{ShmBus, ShmBusConfig, ShmOpenError};
pub use socketcan_bus::{RxFilter, SocketCanBus, SocketCanOpenError};
pub use spec::{AnyBus, BusNameError, BusSpec, BusSpecError, OpenError};

pub use units::{Direction, ImuMounting, WheelDrive};
