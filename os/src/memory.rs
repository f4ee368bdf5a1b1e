//! Memory that never page-faults in the control loop: the whole process locked in RAM, and the
//! stack of the real-time thread faulted in before the loop starts.

use nix::sys::mman::{mlockall, MlockAllFlags};
use thiserror::Error;

use crate::{errno_text, Errno};

/// Size of one prefault frame; the prefault recurses `bytes / PREFAULT_CHUNK` times.
const PREFAULT_CHUNK: usize = 16 * 1024;

/// Page stride for touching memory. 4 KiB is the smallest page size Linux uses, so touching every
/// 4 KiB faults in every page whatever the real page size is.
const TOUCH_STRIDE: usize = 4096;

/// `mlockall` was refused.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
#[error("mlockall failed: {}", errno_text(*.0))]
pub struct LockError(
    /// EPERM: no CAP_IPC_LOCK and RLIMIT_MEMLOCK is 0; ENOMEM: the limit is too small.
    pub Errno,
);

/// The calling thread's stack bounds could not be read.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
#[error("cannot size the stack: {}", errno_text(*.0))]
pub struct StackError(pub Errno);

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: every page of the process, now and later, stays in RAM.
pub fn lock_all() -> Result<(), LockError> {
    mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(LockError)
}

/// Bytes between the current stack position and the lowest address of this thread's stack.
pub fn stack_bytes_left() -> Result<usize, StackError> {
    // nix does not wrap pthread_getattr_np / pthread_attr_getstack.
    // SAFETY: pthread_attr_t is plain data that pthread_getattr_np fully initialises.
    let mut attr: libc::pthread_attr_t = unsafe { std::mem::zeroed() };
    // SAFETY: pthread_self() is the calling thread; attr is valid for writing.
    let rc = unsafe { libc::pthread_getattr_np(libc::pthread_self(), &mut attr) };
    if rc != 0 {
        return Err(StackError(Errno::from_raw(rc)));
    }
    let mut low: *mut libc::c_void = std::ptr::null_mut();
    let mut size: libc::size_t = 0;
    // SAFETY: attr was initialised above; low and size are valid for writing.
    let rc = unsafe { libc::pthread_attr_getstack(&attr, &mut low, &mut size) };
    // SAFETY: attr was initialised by pthread_getattr_np and is destroyed exactly once.
    unsafe { libc::pthread_attr_destroy(&mut attr) };
    if rc != 0 {
        return Err(StackError(Errno::from_raw(rc)));
    }
    let here = std::hint::black_box(0u8);
    let sp = &here as *const u8 as usize;
    Ok(sp.saturating_sub(low as usize))
}

/// Faults in `bytes` of stack below the caller, so the loop that runs there later takes no page
/// fault. The caller checks with [`stack_bytes_left`] that the stack is that deep.
pub fn prefault_stack(bytes: usize) {
    std::hint::black_box(prefault_frames(bytes));
}

/// Recurses through fixed-size frames, each touched once per page with volatile writes the
/// optimiser cannot drop.
#[inline(never)]
fn prefault_frames(bytes: usize) -> u8 {
    let mut frame = [0u8; PREFAULT_CHUNK];
    for i in (0..PREFAULT_CHUNK).step_by(TOUCH_STRIDE) {
        // SAFETY: the pointer comes from a live &mut to an element of `frame`.
        unsafe { std::ptr::write_volatile(&mut frame[i], 1) };
    }
    let deeper = if bytes > PREFAULT_CHUNK {
        prefault_frames(bytes - PREFAULT_CHUNK)
    } else {
        0
    };
    // Using the frame after the recursive call keeps the call from becoming a tail call.
    std::hint::black_box(&frame)[0].wrapping_add(deeper)
}
