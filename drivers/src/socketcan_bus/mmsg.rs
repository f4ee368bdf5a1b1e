//! A period's frames in one system call each way: `recvmmsg` takes what the kernel has queued,
//! `sendmmsg` writes the period's commands, up to [`BATCH`] frames a call. The buffers are on
//! the stack, sized for one call, and only the entries a call uses are filled in.

use core::mem::{size_of, MaybeUninit};
use std::io;
use std::os::fd::AsRawFd;

use super::{account_recv_errno, account_send_errno, raw_of, Cmsg, SocketCanBus, CMSG_LEN};
use crate::bus::{RecvError, SendError};
use crate::frame::CanFrame;

/// Frames per system call. A period has about six (four sensor frames and two torques); a
/// larger request is served by as many calls as it needs.
pub const BATCH: usize = 16;

const FRAME_LEN: usize = size_of::<libc::can_frame>();

/// The `iovec`s and `mmsghdr`s of one call.
struct Vectors {
    iovs: [MaybeUninit<libc::iovec>; BATCH],
    msgs: [MaybeUninit<libc::mmsghdr>; BATCH],
}

impl Vectors {
    fn new() -> Self {
        Self {
            iovs: [const { MaybeUninit::uninit() }; BATCH],
            msgs: [const { MaybeUninit::uninit() }; BATCH],
        }
    }

    /// Points the first `n` messages at `frames[..n]` (and `cmsgs[..n]` when given); returns
    /// the message vector for the call.
    fn point(
        &mut self,
        frames: &mut [MaybeUninit<libc::can_frame>; BATCH],
        mut cmsgs: Option<&mut [Cmsg; BATCH]>,
        n: usize,
    ) -> *mut libc::mmsghdr {
        for k in 0..n {
            let iov = self.iovs[k].write(libc::iovec {
                iov_base: frames[k].as_mut_ptr().cast(),
                iov_len: FRAME_LEN,
            });
            // SAFETY: mmsghdr is plain data; zero is a valid bit pattern.
            let mut m: libc::mmsghdr = unsafe { core::mem::zeroed() };
            m.msg_hdr.msg_iov = iov;
            m.msg_hdr.msg_iovlen = 1;
            if let Some(c) = cmsgs.as_deref_mut() {
                m.msg_hdr.msg_control = c[k].0.as_mut_ptr().cast();
                m.msg_hdr.msg_controllen = CMSG_LEN as _;
            }
            self.msgs[k].write(m);
        }
        self.msgs.as_mut_ptr().cast()
    }

    /// Message `k` after the call. Only for `k` below the `n` of [`Vectors::point`].
    fn msg(&self, k: usize) -> &libc::mmsghdr {
        // SAFETY: written by `point` for every k < n, the only indices callers pass.
        unsafe { self.msgs[k].assume_init_ref() }
    }
}

impl SocketCanBus {
    /// [`crate::CanBus::recv_batch`]: `recvmmsg` until `out` is full or a call comes back
    /// short (the queue is empty). Error frames are counted and left out; a message that is not
    /// a classic frame is counted as an error and left out, so that the frames after it in the
    /// same call are not lost.
    pub(super) fn recv_mmsg(&mut self, out: &mut [CanFrame]) -> Result<usize, RecvError> {
        let mut n = 0;
        while n < out.len() {
            let want = (out.len() - n).min(BATCH);
            let mut frames = [const { MaybeUninit::<libc::can_frame>::zeroed() }; BATCH];
            let mut cmsgs = [Cmsg([0; CMSG_LEN]); BATCH];
            let mut v = Vectors::new();
            let msgs = v.point(&mut frames, Some(&mut cmsgs), want);
            // SAFETY: `want` messages point at live buffers of this frame; no timeout.
            let got = unsafe {
                libc::recvmmsg(
                    self.sock.as_raw_fd(),
                    msgs,
                    want as libc::c_uint,
                    libc::MSG_DONTWAIT,
                    core::ptr::null_mut(),
                )
            };
            if got < 0 {
                let errno = io::Error::last_os_error().raw_os_error().unwrap_or(0);
                match account_recv_errno(&mut self.stats, errno) {
                    Some(e) if n == 0 => return Err(e),
                    _ => break,
                }
            }
            let got = got as usize;
            for (k, frame) in frames.iter().enumerate().take(got) {
                let m = v.msg(k);
                self.take_overflow_count(&m.msg_hdr);
                if m.msg_len as usize != FRAME_LEN {
                    self.stats.errors += 1;
                    continue;
                }
                // SAFETY: the kernel wrote a whole can_frame (checked length) over zeroes.
                let cf = unsafe { frame.assume_init_ref() };
                if let Ok(Some(f)) = self.accept(cf) {
                    out[n] = f;
                    n += 1;
                }
            }
            if got < want {
                break;
            }
        }
        Ok(n)
    }

    /// [`crate::CanBus::send_batch`]: `sendmmsg` from the first frame not yet sent. A call
    /// that fails (-1) fails its first frame only, which is recorded and skipped, so that an
    /// ENOBUFS is counted per frame as separate writes would count it. A call that stops
    /// early without an error (the kernel drops the error of a message after the first) is
    /// followed by one from the frame it stopped at, which reports that frame's error: such
    /// a frame is tried twice, the only case where a frame is.
    pub(super) fn send_mmsg(&mut self, frames: &[CanFrame], results: &mut [Result<(), SendError>]) {
        let total = frames.len().min(results.len());
        let mut i = 0;
        while i < total {
            let want = (total - i).min(BATCH);
            let mut raw = [const { MaybeUninit::<libc::can_frame>::uninit() }; BATCH];
            for (slot, f) in raw.iter_mut().zip(&frames[i..i + want]) {
                slot.write(raw_of(f));
            }
            let mut v = Vectors::new();
            let msgs = v.point(&mut raw, None, want);
            // SAFETY: `want` messages point at initialised frames of this stack frame.
            let sent = unsafe {
                libc::sendmmsg(
                    self.sock.as_raw_fd(),
                    msgs,
                    want as libc::c_uint,
                    libc::MSG_DONTWAIT,
                )
            };
            if sent < 0 {
                let errno = io::Error::last_os_error().raw_os_error().unwrap_or(0);
                results[i] = Err(account_send_errno(&mut self.stats, errno));
                i += 1;
                continue;
            }
            let sent = (sent as usize).min(want);
            for (k, r) in results[i..i + sent].iter_mut().enumerate() {
                *r = if v.msg(k).msg_len as usize == FRAME_LEN {
                    self.stats.frames_out += 1;
                    Ok(())
                } else {
                    self.stats.errors += 1;
                    Err(SendError::Os(libc::EIO))
                };
            }
            if sent == 0 {
                // Nothing sent and no error: not something the kernel does; never spin on it.
                self.stats.errors += 1;
                results[i] = Err(SendError::Os(libc::EIO));
                i += 1;
            }
            i += sent;
        }
    }
}
