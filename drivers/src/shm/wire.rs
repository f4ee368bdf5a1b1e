//! What an shm bus sample carries: the frames one endpoint wrote in one call, up to [`SLOTS`],
//! so that a control period's writes cost one iceoryx2 loan and delivery and its reads one
//! receive per writer. Each frame keeps its own per-sender sequence number (the sample's first
//! plus its index), which is how a receiver counts the frames it lost.

use iceoryx2::prelude::*;

use crate::bus::RecvError;
use crate::frame::{CanFrame, CanId};

/// Frames in one sample. A period of the daemon writes two or three, of the simulator four to
/// eight; a larger batch is split over several samples.
pub const SLOTS: usize = 8;

pub(super) const FLAG_EXTENDED: u8 = 1 << 0;
pub(super) const FLAG_RTR: u8 = 1 << 1;
/// Reserved for CAN FD frames; classic endpoints reject such slots.
pub(super) const FLAG_FD: u8 = 1 << 2;
/// A CAN error frame: `id` is the error class, `data[..8]` the error bytes.
pub(super) const FLAG_ERROR: u8 = 1 << 3;

/// One frame in a sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("balanced::drivers::ShmFrameSlot.v2")]
pub struct ShmFrameSlot {
    /// Raw identifier (11 or 29 bits), or the error class of an error frame.
    pub id: u32,
    /// `FLAG_*` bits.
    pub flags: u8,
    /// Data length (DLC for RTR frames).
    pub len: u8,
    /// Explicit padding, always zero.
    pub reserved: [u8; 2],
    /// Payload: a classic frame's 8 bytes. Only the used slots are read, so a sample is three
    /// cache lines to write and to read; CAN FD would be a payload version of its own.
    pub data: [u8; 8],
}

/// The sample on the wire. `type_name` is explicit so that separately built processes agree,
/// and versioned: an endpoint of the one-frame layout (`ShmCanFrame.v1`) is refused at open.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("balanced::drivers::ShmCanFrames.v2")]
pub struct ShmCanFrames {
    /// Unique id of the sending endpoint.
    pub sender: u64,
    /// Per-sender sequence number of the first frame (starting at 0); frame k has `seq + k`.
    pub seq: u64,
    /// Slots used, 1..=[`SLOTS`].
    pub count: u32,
    /// Explicit padding, always zero.
    pub reserved: u32,
    /// The frames, in the order they were written; slots from `count` on are zero.
    pub frames: [ShmFrameSlot; SLOTS],
}

impl ShmFrameSlot {
    pub(super) const EMPTY: ShmFrameSlot = ShmFrameSlot {
        id: 0,
        flags: 0,
        len: 0,
        reserved: [0; 2],
        data: [0; 8],
    };

    pub(super) fn of(frame: &CanFrame) -> Self {
        let mut s = ShmFrameSlot {
            id: frame.id().raw(),
            len: frame.dlc(),
            ..Self::EMPTY
        };
        if frame.id().is_extended() {
            s.flags |= FLAG_EXTENDED;
        }
        if frame.is_remote() {
            s.flags |= FLAG_RTR;
        }
        let d = frame.data();
        s.data[..d.len()].copy_from_slice(d);
        s
    }

    pub(super) fn error(class: u32, bytes: [u8; 8]) -> Self {
        let mut s = ShmFrameSlot {
            id: class,
            flags: FLAG_ERROR,
            len: 8,
            ..Self::EMPTY
        };
        s.data[..8].copy_from_slice(&bytes);
        s
    }

    pub(super) fn frame(&self) -> Result<CanFrame, RecvError> {
        if self.flags & FLAG_FD != 0 {
            return Err(RecvError::Malformed("CAN FD sample on a classic endpoint"));
        }
        let id = if self.flags & FLAG_EXTENDED != 0 {
            CanId::extended(self.id)
        } else if self.id <= 0x7FF {
            CanId::standard(self.id as u16)
        } else {
            return Err(RecvError::Malformed("standard id above 0x7FF"));
        }
        .map_err(|_| RecvError::Malformed("identifier out of range"))?;
        let f = if self.flags & FLAG_RTR != 0 {
            CanFrame::new_remote(id, self.len)
        } else {
            let len = self.len as usize;
            if len > self.data.len() {
                return Err(RecvError::Malformed("length above 8"));
            }
            CanFrame::new_data(id, &self.data[..len])
        };
        f.map_err(|_| RecvError::Malformed("bad length"))
    }
}

/// Small fixed table of the next sequence number expected per sender, for drop counting.
pub(super) struct SeqTracker {
    slots: [(u64, u64); 32],
    used: usize,
    next_evict: usize,
}

impl SeqTracker {
    pub(super) const fn new() -> Self {
        SeqTracker {
            slots: [(0, 0); 32],
            used: 0,
            next_evict: 0,
        }
    }

    /// Records `count` frames from `sender` numbered from `seq`; returns how many frames of
    /// that sender were skipped before them.
    pub(super) fn observe(&mut self, sender: u64, seq: u64, count: u64) -> u64 {
        let next = seq.wrapping_add(count);
        for slot in &mut self.slots[..self.used] {
            if slot.0 == sender {
                let lost = seq.saturating_sub(slot.1);
                slot.1 = next;
                return lost;
            }
        }
        // First frame from this sender since we joined: nothing to compare against.
        let idx = if self.used < self.slots.len() {
            self.used += 1;
            self.used - 1
        } else {
            let i = self.next_evict;
            self.next_evict = (self.next_evict + 1) % self.slots.len();
            i
        };
        self.slots[idx] = (sender, next);
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_tracker_counts_gaps_per_sender() {
        let mut t = SeqTracker::new();
        assert_eq!(t.observe(7, 5, 1), 0); // joined late: no loss counted
        assert_eq!(t.observe(7, 6, 3), 0); // 6, 7, 8
        assert_eq!(t.observe(9, 0, 1), 0);
        assert_eq!(t.observe(7, 12, 1), 3); // 9, 10, 11 lost
        assert_eq!(t.observe(9, 1, 8), 0);
        assert_eq!(t.observe(9, 9, 1), 0);
        for s in 100..200 {
            t.observe(s, 0, 1);
        }
        // Evicted senders restart without a bogus loss.
        assert_eq!(t.observe(7, 50, 1), 0);
    }

    #[test]
    fn layout_is_pinned() {
        use core::mem::{offset_of, size_of};
        assert_eq!(size_of::<ShmFrameSlot>(), 16);
        assert_eq!(offset_of!(ShmFrameSlot, data), 8);
        assert_eq!(size_of::<ShmCanFrames>(), 24 + SLOTS * 16);
        assert_eq!(offset_of!(ShmCanFrames, seq), 8);
        assert_eq!(offset_of!(ShmCanFrames, count), 16);
        assert_eq!(offset_of!(ShmCanFrames, frames), 24);
    }

    #[test]
    fn slots_round_trip_frames() {
        let frames = [
            CanFrame::new_data(CanId::Standard(0x7FF), &[1, 2, 3]).unwrap(),
            CanFrame::new_remote(CanId::Extended(0x1ABC_DEF0), 4).unwrap(),
            CanFrame::new_data(CanId::Standard(0), &[]).unwrap(),
        ];
        for f in frames {
            assert_eq!(ShmFrameSlot::of(&f).frame(), Ok(f));
        }
        let bad = ShmFrameSlot {
            id: 0x800,
            ..ShmFrameSlot::EMPTY
        };
        assert!(bad.frame().is_err(), "a standard id above 0x7FF");
        let fd = ShmFrameSlot {
            flags: FLAG_FD,
            ..ShmFrameSlot::EMPTY
        };
        assert!(fd.frame().is_err(), "a CAN FD slot");
    }
}
