//! The back-end independent bus interface.

use core::time::Duration;

use thiserror::Error;

use crate::frame::CanFrame;

/// Counters of one bus endpoint. All counts since the endpoint was opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames handed to the caller by `try_recv`/`recv_timeout`.
    pub frames_in: u64,
    /// Frames accepted for transmission by `send`.
    pub frames_out: u64,
    /// CAN error frames received (controller problems, bus-off, ...).
    pub error_frames: u64,
    /// Failed sends and receives (every `Err` returned, ENOBUFS included).
    pub errors: u64,
    /// Frames lost before the caller could read them (receive queue overflow).
    pub drops: u64,
    /// Sends refused with ENOBUFS (transmit queue full, typically nothing acknowledging).
    pub enobufs: u64,
}

/// Fault confinement state of the controller, as far as the back-end can tell.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum BusState {
    /// Normal operation.
    #[default]
    ErrorActive,
    /// Error counters above 127: the controller still talks but may not signal errors.
    ErrorPassive,
    /// Error counter above 255: the controller is off the bus until restarted.
    BusOff,
}

/// Why a frame could not be sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SendError {
    /// The kernel's transmit queue is full (ENOBUFS): nothing acknowledges, or the bus is
    /// saturated. Counted in [`BusStats::enobufs`]; the caller should drop the frame and go on.
    #[error("transmit queue full (ENOBUFS)")]
    NoBufferSpace,
    /// The socket would block (EAGAIN).
    #[error("transmit would block")]
    WouldBlock,
    /// The controller is bus-off (ENETDOWN) or the interface is down.
    #[error("network down or controller bus-off")]
    NetworkDown,
    /// The frame cannot be carried by this back-end (e.g. a filtered or invalid identifier).
    #[error("frame not supported by this bus: {0}")]
    Unsupported(&'static str),
    /// Any other operating-system error, by errno.
    #[error("send failed: errno {0}")]
    Os(i32),
    /// The shared-memory transport failed.
    #[error("shm bus send failed: {0}")]
    Shm(&'static str),
}

/// Why receiving failed. Timeouts and empty queues are not errors (`Ok(None)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RecvError {
    /// The interface went down.
    #[error("network down")]
    NetworkDown,
    /// Any other operating-system error, by errno.
    #[error("receive failed: errno {0}")]
    Os(i32),
    /// A frame arrived that the back-end cannot represent (e.g. a CAN FD frame on a classic
    /// endpoint, or a corrupt shm sample).
    #[error("malformed frame received: {0}")]
    Malformed(&'static str),
    /// The shared-memory transport failed.
    #[error("shm bus receive failed: {0}")]
    Shm(&'static str),
}

/// A CAN bus endpoint. Implementations never allocate in `send`, `try_recv` or
/// `recv_timeout`, so the control loop can use them on its real-time thread.
///
/// Like CAN, an endpoint never receives the frames it sent itself.
pub trait CanBus {
    /// Queues one frame for transmission without blocking.
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError>;
    /// Returns the next received frame, or `None` at once if there is none.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError>;
    /// Waits at most `timeout` for the next frame; `None` when the time is up.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, RecvError>;
    /// Takes the frames already received, at most `out.len()`, into the front of `out` without
    /// blocking, and returns how many: what a period's drain asks for in one call (one
    /// `recvmmsg` on SocketCAN). Stops at the first failure; that failure is returned only
    /// when it came before any frame (it is counted in [`BusStats`] either way).
    fn recv_batch(&mut self, out: &mut [CanFrame]) -> Result<usize, RecvError> {
        let mut n = 0;
        while n < out.len() {
            match self.try_recv() {
                Ok(Some(frame)) => {
                    out[n] = frame;
                    n += 1;
                }
                Ok(None) => break,
                Err(e) if n == 0 => return Err(e),
                Err(_) => break,
            }
        }
        Ok(n)
    }
    /// Queues `frames` for transmission in their order without blocking, and writes each
    /// one's outcome to the same index of `results` (frames beyond `results` are not sent): a
    /// period's writes in one call (one `sendmmsg` on SocketCAN). A failed frame does not stop
    /// the ones after it.
    fn send_batch(&mut self, frames: &[CanFrame], results: &mut [Result<(), SendError>]) {
        for (frame, result) in frames.iter().zip(results.iter_mut()) {
            *result = self.send(frame);
        }
    }
    /// The endpoint's counters.
    fn stats(&self) -> BusStats;
    /// The controller's fault confinement state.
    fn state(&self) -> BusState;
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        (**self).send(frame)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        (**self).try_recv()
    }
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, RecvError> {
        (**self).recv_timeout(timeout)
    }
    fn recv_batch(&mut self, out: &mut [CanFrame]) -> Result<usize, RecvError> {
        (**self).recv_batch(out)
    }
    fn send_batch(&mut self, frames: &[CanFrame], results: &mut [Result<(), SendError>]) {
        (**self).send_batch(frames, results)
    }
    fn stats(&self) -> BusStats {
        (**self).stats()
    }
    fn state(&self) -> BusState {
        (**self).state()
    }
}
