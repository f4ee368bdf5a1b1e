//! A CAN frame as a [`FrameSample`] and back: the daemon's loop hands every frame it takes off
//! the bus or writes as a sample; a replay and a log viewer turn the recorded samples into
//! frames again.

use ipc_types::{FrameDirection, FrameSample};

use crate::{CanFrame, CanId, FrameError};

/// The payload of one frame the loop received or sent: frame number `seq`, taken off the bus
/// or written at `t_ns`, in control period `period`. Plain stores: it runs in the cycle.
pub fn frame_sample(
    seq: u64,
    t_ns: u64,
    period: u64,
    direction: FrameDirection,
    frame: &CanFrame,
) -> FrameSample {
    let mut data = [0u8; 8];
    let bytes = frame.data();
    data[..bytes.len()].copy_from_slice(bytes);
    let id = frame.id();
    FrameSample {
        seq,
        t_ns,
        period,
        id: id.raw(),
        direction: direction.code(),
        extended: id.is_extended() as u8,
        rtr: frame.is_remote() as u8,
        dlc: frame.dlc(),
        data,
    }
}

/// The frame a [`FrameSample`] holds (the inverse of [`frame_sample`]), for a replay.
pub fn frame_of(sample: &FrameSample) -> Result<CanFrame, FrameError> {
    let id = if sample.extended != 0 {
        CanId::extended(sample.id)?
    } else {
        CanId::standard(u16::try_from(sample.id).unwrap_or(u16::MAX))?
    };
    if sample.rtr != 0 {
        CanFrame::new_remote(id, sample.dlc)
    } else {
        let len = usize::from(sample.dlc.min(8));
        CanFrame::new_data(id, &sample.data[..len])
    }
}
