//! The loop's side of the bus writes: a period's frames queued in a fixed outbox and written
//! in one call at the end of the step, each frame handed to the sink as it went out, and the
//! back-end's error counters taken into the loop's.

use drivers::{frame_sample, AxisState, CanBus, CanFrame, Message, SendError, Wheel};
use ipc_types::FrameDirection;

use super::{wheel_index, ControlLoop, Sink};
use crate::rt::Clock;
use crate::safety::{arm_messages, Decision};

/// At most this many frames are written per period. No period can write more than 20: two
/// torques and two zero torques, two mode refreshes, for each drive an e-stop, an idle and the
/// four arming messages, and two telemetry requests.
pub const MAX_FRAMES_OUT: usize = 32;

/// The frames of one period, written together at its end.
pub(super) struct Outbox {
    pub(super) frames: [CanFrame; MAX_FRAMES_OUT],
    pub(super) len: usize,
}

impl Outbox {
    pub(super) const fn new() -> Self {
        Self {
            frames: [CanFrame::EMPTY; MAX_FRAMES_OUT],
            len: 0,
        }
    }

    /// Queues `frame`; false when the outbox is full.
    fn push(&mut self, frame: CanFrame) -> bool {
        let Some(slot) = self.frames.get_mut(self.len) else {
            return false;
        };
        *slot = frame;
        self.len += 1;
        true
    }
}

impl<B: CanBus> ControlLoop<B> {
    /// Hands one frame of this period to the sink, numbered.
    pub(super) fn hand_frame(
        &mut self,
        direction: FrameDirection,
        frame: &drivers::CanFrame,
        t_ns: u64,
        sink: &mut impl Sink,
    ) {
        sink.frame(&frame_sample(
            self.frame_seq,
            t_ns,
            self.seq,
            direction,
            frame,
        ));
        self.frame_seq += 1;
    }

    /// Queues a frame for the period's one write ([`ControlLoop::flush`]).
    pub(super) fn send(&mut self, message: Message) {
        if !self.outbox.push(message.encode()) {
            // More than a period ever writes: a fault of the loop, counted, never blocking.
            self.stats.counters.bus_errors += 1;
        }
    }

    /// Writes the period's frames in one call (one sendmmsg on SocketCAN), in the order they
    /// were queued, and hands each frame written to the sink.
    pub(super) fn flush(&mut self, clock: &impl Clock, sink: &mut impl Sink) {
        let n = self.outbox.len;
        let mut results = [Ok(()); MAX_FRAMES_OUT];
        self.bus
            .send_batch(&self.outbox.frames[..n], &mut results[..n]);
        for (k, result) in results[..n].iter().enumerate() {
            match result {
                Ok(()) => {
                    self.stats.counters.frames_out += 1;
                    let frame = self.outbox.frames[k];
                    self.hand_frame(FrameDirection::Tx, &frame, clock.now(), sink);
                }
                // Nothing acknowledges (or the bus is saturated): counted, survived.
                Err(SendError::NoBufferSpace) => self.stats.counters.enobufs += 1,
                Err(_) => self.stats.counters.bus_errors += 1,
            }
        }
        self.outbox.len = 0;
    }

    pub(super) fn send_torques(&mut self, right_nm: f64, left_nm: f64) {
        for (wheel, tau) in [(Wheel::Right, right_nm), (Wheel::Left, left_nm)] {
            let i = wheel_index(wheel);
            let torque_nm = self.setup.wheels[i].wheel_nm_to_motor_nm(tau as f32);
            self.telemetry[i].torque_command_nm = torque_nm;
            self.send(Message::SetInputTorque {
                node: self.setup.nodes.node(wheel),
                torque_nm,
            });
        }
    }

    pub(super) fn send_drive_commands(&mut self, d: &Decision) {
        for wheel in [Wheel::Right, Wheel::Left] {
            let node = self.setup.nodes.node(wheel);
            if d.drives.estop {
                self.send(Message::Estop { node });
            }
            if d.drives.idle {
                self.send(Message::SetAxisState {
                    node,
                    state: AxisState::Idle,
                });
            }
            if d.drives.arm {
                for m in arm_messages(node) {
                    self.send(m);
                }
            }
        }
    }

    /// Takes the back-end's counters into the loop's: frames lost before the loop could read
    /// them (receive queue overflow) are only known there. Returns the bus errors since the
    /// previous period.
    pub(super) fn bus_errors_since_last(&mut self) -> u32 {
        let bus = self.bus.stats();
        self.stats.counters.drops = bus.drops;
        let total = bus.errors + self.stats.counters.bus_errors;
        let new = total.saturating_sub(self.errors_seen);
        self.errors_seen = total;
        new.min(u32::MAX as u64) as u32
    }
}
