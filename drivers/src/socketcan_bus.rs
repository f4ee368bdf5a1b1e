//! SocketCAN back-end: `can0` on the robot, `vcan0` in tests.
//!
//! The socket is non-blocking, receives only the identifiers the endpoint consumes (kernel
//! filters), receives every class of error frame (counted, and turned into [`BusState`]), and
//! does not get its own frames back. Receive-queue overflows are counted from the kernel's
//! `SO_RXQ_OVFL` counter, which the kernel hands over with the next frame it queues. ENOBUFS on write (transmit queue full, e.g. nothing acknowledging on a
//! real bus) is counted and returned as [`SendError::NoBufferSpace`].
//!
//! `send`/`try_recv`/`recv_timeout` are plain `write`/`recvmsg`/`ppoll` calls on stack buffers;
//! `recv_batch`/`send_batch` are one `recvmmsg`/`sendmmsg` for up to 16 frames (`mmsg`).

use core::mem::{size_of, MaybeUninit};
use core::time::Duration;
use std::io;
use std::os::fd::AsRawFd;
use std::time::Instant;

use socketcan::{CanFilter, CanSocket, Socket, SocketOptions};
use thiserror::Error;

use crate::bus::{BusState, BusStats, CanBus, RecvError, SendError};
use crate::frame::{CanFrame, CanId};

mod mmsg;

// linux/can/error.h: error classes in can_id, controller status in data[1].
const CAN_ERR_CRTL: u32 = 0x0000_0004;
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
const CAN_ERR_CRTL_RX_OVERFLOW: u8 = 0x01;
const CAN_ERR_CRTL_TX_OVERFLOW: u8 = 0x02;
const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
const CAN_ERR_CRTL_ACTIVE: u8 = 0x40;
// asm-generic/socket.h (x86, arm, riscv; mips and sparc differ and are not targets here).
const SO_RXQ_OVFL: libc::c_int = 40;

/// Why a SocketCAN endpoint could not be opened or configured.
#[derive(Debug, Error)]
pub enum SocketCanOpenError {
    /// No such interface, no CAN support in the kernel, or no permission.
    #[error("cannot open CAN interface {iface:?}: {source}")]
    Open {
        /// Interface name.
        iface: String,
        /// OS error.
        #[source]
        source: io::Error,
    },
    /// A socket option could not be set.
    #[error("cannot configure CAN socket on {iface:?} ({what}): {source}")]
    Configure {
        /// Interface name.
        iface: String,
        /// Which option.
        what: &'static str,
        /// OS error.
        #[source]
        source: io::Error,
    },
    /// More receive filters than the kernel accepts (CAN_RAW_FILTER_MAX = 512).
    #[error("{0} receive filters requested, at most 512 are supported")]
    TooManyFilters(usize),
}

/// Which frames the kernel delivers to this endpoint.
#[derive(Debug, Clone, Copy)]
pub enum RxFilter<'a> {
    /// Every data and remote frame (tools, loggers).
    All,
    /// Exactly these identifiers (data and remote frames), nothing else.
    Ids(&'a [CanId]),
}

/// A SocketCAN endpoint.
#[derive(Debug)]
pub struct SocketCanBus {
    sock: CanSocket,
    iface: String,
    stats: BusStats,
    state: BusState,
    last_ovfl: u32,
}

fn filter_for(id: CanId) -> CanFilter {
    match id {
        // Including the EFF flag in the mask keeps extended frames with the same low bits out.
        CanId::Standard(i) => CanFilter::new(i as u32, libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG),
        CanId::Extended(i) => CanFilter::new(
            i | libc::CAN_EFF_FLAG,
            libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG,
        ),
    }
}

/// Counts a failed write and maps its errno.
fn account_send_errno(stats: &mut BusStats, errno: i32) -> SendError {
    stats.errors += 1;
    match errno {
        libc::ENOBUFS => {
            stats.enobufs += 1;
            SendError::NoBufferSpace
        }
        libc::EAGAIN => SendError::WouldBlock,
        libc::ENETDOWN | libc::ENETUNREACH => SendError::NetworkDown,
        e => SendError::Os(e),
    }
}

/// Counts a failed receive and maps its errno; `None` when it only means "nothing queued".
fn account_recv_errno(stats: &mut BusStats, errno: i32) -> Option<RecvError> {
    match errno {
        libc::EAGAIN | libc::EINTR => None,
        libc::ENETDOWN => {
            stats.errors += 1;
            Some(RecvError::NetworkDown)
        }
        e => {
            stats.errors += 1;
            Some(RecvError::Os(e))
        }
    }
}

/// Control data of one received message: room for the `SO_RXQ_OVFL` count.
const CMSG_LEN: usize = 32;
#[repr(C, align(8))]
#[derive(Clone, Copy)]
struct Cmsg([u8; CMSG_LEN]);

/// Counts an error frame and derives the controller state from it.
fn apply_error_frame(stats: &mut BusStats, state: &mut BusState, cf: &libc::can_frame) {
    stats.error_frames += 1;
    let class = cf.can_id & libc::CAN_ERR_MASK;
    if class & CAN_ERR_BUSOFF != 0 {
        *state = BusState::BusOff;
        return;
    }
    if class & CAN_ERR_RESTARTED != 0 {
        *state = BusState::ErrorActive;
    }
    if class & CAN_ERR_CRTL != 0 {
        let status = cf.data[1];
        if status & (CAN_ERR_CRTL_RX_OVERFLOW | CAN_ERR_CRTL_TX_OVERFLOW) != 0 {
            stats.drops += 1;
        }
        if status & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE) != 0 {
            *state = BusState::ErrorPassive;
        } else if status & CAN_ERR_CRTL_ACTIVE != 0 {
            *state = BusState::ErrorActive;
        }
    }
}

impl SocketCanBus {
    /// Opens `iface` (e.g. `can0`, `vcan0`) with the given receive filter.
    pub fn open(iface: &str, filter: RxFilter<'_>) -> Result<Self, SocketCanOpenError> {
        let sock = CanSocket::open(iface).map_err(|source| SocketCanOpenError::Open {
            iface: iface.to_owned(),
            source,
        })?;
        let cfg = |what: &'static str| {
            let iface = iface.to_owned();
            move |source| SocketCanOpenError::Configure {
                iface,
                what,
                source,
            }
        };
        match filter {
            RxFilter::All => sock.set_filter_accept_all().map_err(cfg("filters"))?,
            RxFilter::Ids(ids) => {
                if ids.len() > 512 {
                    return Err(SocketCanOpenError::TooManyFilters(ids.len()));
                }
                if ids.is_empty() {
                    sock.set_filter_drop_all().map_err(cfg("filters"))?;
                } else {
                    let filters: Vec<CanFilter> = ids.iter().map(|&i| filter_for(i)).collect();
                    sock.set_filters(&filters).map_err(cfg("filters"))?;
                }
            }
        }
        sock.set_error_filter_accept_all()
            .map_err(cfg("error filter"))?;
        // Loopback stays on so that other local endpoints (the simulator on vcan) see our
        // frames; our own socket must not.
        sock.set_loopback(true).map_err(cfg("loopback"))?;
        sock.set_recv_own_msgs(false)
            .map_err(cfg("recv_own_msgs"))?;
        sock.set_nonblocking(true).map_err(cfg("non-blocking"))?;
        let one: libc::c_int = 1;
        // SAFETY: valid fd, option value is a c_int living across the call.
        let rc = unsafe {
            libc::setsockopt(
                sock.as_raw_fd(),
                libc::SOL_SOCKET,
                SO_RXQ_OVFL,
                (&one as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc != 0 {
            return Err(cfg("SO_RXQ_OVFL")(io::Error::last_os_error()));
        }
        Ok(SocketCanBus {
            sock,
            iface: iface.to_owned(),
            stats: BusStats::default(),
            state: BusState::ErrorActive,
            last_ovfl: 0,
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Sets the kernel receive buffer size (bytes). Mainly for tests of overflow counting.
    pub fn set_recv_buffer(&self, bytes: usize) -> io::Result<()> {
        let v = bytes.min(i32::MAX as usize) as libc::c_int;
        // SAFETY: valid fd, option value is a c_int living across the call.
        let rc = unsafe {
            libc::setsockopt(
                self.sock.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&v as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    }

    /// Takes the kernel's receive-queue overflow count from a received message's control data.
    fn take_overflow_count(&mut self, msg: &libc::msghdr) {
        // SAFETY: walking the control buffer the kernel just filled, with libc's macros.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == SO_RXQ_OVFL {
                    let ovfl = core::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>());
                    self.stats.drops += ovfl.wrapping_sub(self.last_ovfl) as u64;
                    self.last_ovfl = ovfl;
                }
                c = libc::CMSG_NXTHDR(msg, c);
            }
        }
    }

    /// One non-blocking `recvmsg`. `Ok(None)` when the queue is empty.
    fn recv_raw(&mut self) -> Result<Option<libc::can_frame>, RecvError> {
        let mut cf = MaybeUninit::<libc::can_frame>::zeroed();
        let mut cbuf = Cmsg([0; CMSG_LEN]);
        let mut iov = libc::iovec {
            iov_base: cf.as_mut_ptr().cast(),
            iov_len: size_of::<libc::can_frame>(),
        };
        // SAFETY: msghdr is plain data; all pointers set below outlive the recvmsg call.
        let mut msg: libc::msghdr = unsafe { core::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = cbuf.0.as_mut_ptr().cast();
        msg.msg_controllen = cbuf.0.len() as _;
        // SAFETY: valid fd and msghdr.
        let n = unsafe { libc::recvmsg(self.sock.as_raw_fd(), &mut msg, libc::MSG_DONTWAIT) };
        if n < 0 {
            let errno = io::Error::last_os_error().raw_os_error().unwrap_or(0);
            return account_recv_errno(&mut self.stats, errno).map_or(Ok(None), Err);
        }
        self.take_overflow_count(&msg);
        if n as usize != size_of::<libc::can_frame>() {
            self.stats.errors += 1;
            return Err(RecvError::Malformed("not a classic CAN frame"));
        }
        // SAFETY: the kernel wrote a whole can_frame (checked length), and zeroed() covers
        // the rest.
        Ok(Some(unsafe { cf.assume_init() }))
    }

    /// A received `can_frame` as the caller's frame; `None` for an error frame (counted, and
    /// turned into the controller state).
    fn accept(&mut self, cf: &libc::can_frame) -> Result<Option<CanFrame>, RecvError> {
        if cf.can_id & libc::CAN_ERR_FLAG != 0 {
            apply_error_frame(&mut self.stats, &mut self.state, cf);
            return Ok(None);
        }
        let f = Self::convert(cf).inspect_err(|_| self.stats.errors += 1)?;
        self.stats.frames_in += 1;
        Ok(Some(f))
    }

    fn convert(cf: &libc::can_frame) -> Result<CanFrame, RecvError> {
        let id = if cf.can_id & libc::CAN_EFF_FLAG != 0 {
            CanId::Extended(cf.can_id & libc::CAN_EFF_MASK)
        } else {
            CanId::Standard((cf.can_id & libc::CAN_SFF_MASK) as u16)
        };
        let len = cf.can_dlc.min(8);
        let f = if cf.can_id & libc::CAN_RTR_FLAG != 0 {
            CanFrame::new_remote(id, len)
        } else {
            CanFrame::new_data(id, &cf.data[..len as usize])
        };
        f.map_err(|_| RecvError::Malformed("bad frame"))
    }
}

/// The kernel's `can_frame` of `frame`.
fn raw_of(frame: &CanFrame) -> libc::can_frame {
    // SAFETY: can_frame is plain data; zero is a valid bit pattern.
    let mut cf: libc::can_frame = unsafe { core::mem::zeroed() };
    cf.can_id = match frame.id() {
        CanId::Standard(i) => i as u32,
        CanId::Extended(i) => i | libc::CAN_EFF_FLAG,
    };
    if frame.is_remote() {
        cf.can_id |= libc::CAN_RTR_FLAG;
    }
    cf.can_dlc = frame.dlc();
    let d = frame.data();
    cf.data[..d.len()].copy_from_slice(d);
    cf
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let cf = raw_of(frame);
        // SAFETY: writing exactly one can_frame from a live stack value.
        let n = unsafe {
            libc::write(
                self.sock.as_raw_fd(),
                (&cf as *const libc::can_frame).cast(),
                size_of::<libc::can_frame>(),
            )
        };
        if n == size_of::<libc::can_frame>() as isize {
            self.stats.frames_out += 1;
            Ok(())
        } else if n < 0 {
            let errno = io::Error::last_os_error().raw_os_error().unwrap_or(0);
            Err(account_send_errno(&mut self.stats, errno))
        } else {
            self.stats.errors += 1;
            Err(SendError::Os(libc::EIO))
        }
    }

    fn recv_batch(&mut self, out: &mut [CanFrame]) -> Result<usize, RecvError> {
        self.recv_mmsg(out)
    }

    fn send_batch(&mut self, frames: &[CanFrame], results: &mut [Result<(), SendError>]) {
        self.send_mmsg(frames, results);
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        while let Some(cf) = self.recv_raw()? {
            if let Some(f) = self.accept(&cf)? {
                return Ok(Some(f));
            }
        }
        Ok(None)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, RecvError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.try_recv()? {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let left = deadline - now;
            let ts = libc::timespec {
                tv_sec: left.as_secs() as libc::time_t,
                tv_nsec: left.subsec_nanos() as libc::c_long,
            };
            let mut pfd = libc::pollfd {
                fd: self.sock.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd, valid timespec, no signal mask change.
            let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
            if rc < 0 {
                let errno = io::Error::last_os_error().raw_os_error().unwrap_or(0);
                if errno != libc::EINTR {
                    self.stats.errors += 1;
                    return Err(RecvError::Os(errno));
                }
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    fn state(&self) -> BusState {
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_missing_interface_is_a_typed_error() {
        let e = SocketCanBus::open("nosuchcan9", RxFilter::All).unwrap_err();
        assert!(matches!(e, SocketCanOpenError::Open { .. }), "{e}");
    }

    fn err_frame(class: u32, ctrl: u8) -> libc::can_frame {
        // SAFETY: plain data.
        let mut cf: libc::can_frame = unsafe { core::mem::zeroed() };
        cf.can_id = libc::CAN_ERR_FLAG | class;
        cf.can_dlc = 8;
        cf.data[1] = ctrl;
        cf
    }

    #[test]
    fn error_frames_drive_the_state() {
        let mut stats = BusStats::default();
        let mut state = BusState::ErrorActive;
        let mut feed = |class, ctrl| {
            apply_error_frame(&mut stats, &mut state, &err_frame(class, ctrl));
            state
        };
        assert_eq!(
            feed(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE),
            BusState::ErrorPassive
        );
        assert_eq!(
            feed(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE),
            BusState::ErrorActive
        );
        assert_eq!(feed(CAN_ERR_BUSOFF, 0), BusState::BusOff);
        assert_eq!(feed(CAN_ERR_RESTARTED, 0), BusState::ErrorActive);
        assert_eq!(
            feed(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW),
            BusState::ErrorActive
        );
        assert_eq!(stats.error_frames, 5);
        assert_eq!(stats.drops, 1);
    }

    #[test]
    fn enobufs_is_counted_and_distinct() {
        let mut stats = BusStats::default();
        assert_eq!(
            account_send_errno(&mut stats, libc::ENOBUFS),
            SendError::NoBufferSpace
        );
        assert_eq!(
            account_send_errno(&mut stats, libc::EAGAIN),
            SendError::WouldBlock
        );
        assert_eq!(
            account_send_errno(&mut stats, libc::ENETDOWN),
            SendError::NetworkDown
        );
        assert_eq!(
            account_send_errno(&mut stats, libc::EIO),
            SendError::Os(libc::EIO)
        );
        assert_eq!(stats.enobufs, 1);
        assert_eq!(stats.errors, 4);
    }
}
