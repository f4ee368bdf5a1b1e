//! A CAN bus emulated over an iceoryx2 publish/subscribe service.
//!
//! Every endpoint on a bus has one publisher and one subscriber on the service
//! `balanced/bus/<NAME>`; it sees every frame of the others and, like a CAN controller, never
//! its own (each sample carries the sender's id, which the receiver filters). A sample carries
//! the frames of one write call, up to [`SLOTS`] ([`ShmCanFrames`]): a control period's writes
//! are one iceoryx2 delivery, and its drain one receive per writer. A slow endpoint
//! loses the oldest frames of its bounded queue ("safe overflow"), never blocks the senders; the
//! loss shows in [`BusStats::drops`] through per-sender sequence numbers.
//!
//! CAN error frames travel on the bus too ([`ShmBus::send_error_frame`], a slot with the error
//! flag: `id` holds the error class bits and `data` the eight error bytes, as SocketCAN encodes
//! them). A receiving endpoint counts them in [`BusStats::error_frames`], never hands them to the
//! caller, and derives [`CanBus::state`] from them as a SocketCAN controller does: bus-off on
//! `CAN_ERR_BUSOFF`, error-passive from the controller status byte, error-active again on
//! `CAN_ERR_RESTARTED`. That is how a fault of the bus is injected in tests.
//!
//! Opening first removes the resources of dead nodes (crashed processes), so a crash leaves
//! nothing that keeps a new endpoint from joining.

use core::sync::atomic::{AtomicU32, Ordering};
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use ipc_types::IpcError;
use thiserror::Error;

use crate::bus::{BusState, BusStats, CanBus, RecvError, SendError};
use crate::frame::CanFrame;

mod wire;

use wire::{SeqTracker, FLAG_ERROR};
pub use wire::{ShmCanFrames, ShmFrameSlot, SLOTS};

/// Prefix of every shm bus service name.
pub const SERVICE_PREFIX: &str = "balanced/bus/";

/// Error class bits of an error frame (`linux/can/error.h`).
/// Controller problem; the status is in `data[1]`.
pub const CAN_ERR_CRTL: u32 = 0x0000_0004;
/// The controller went bus-off.
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
/// The controller was restarted after bus-off.
pub const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
/// Mask of the error class bits.
const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;
/// Controller status bits in `data[1]` of a [`CAN_ERR_CRTL`] error frame.
pub const CAN_ERR_CRTL_RX_OVERFLOW: u8 = 0x01;
/// Transmit buffer overflow.
pub const CAN_ERR_CRTL_TX_OVERFLOW: u8 = 0x02;
/// Receive error counter above 127.
pub const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
/// Transmit error counter above 127.
pub const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
/// Back to error-active.
pub const CAN_ERR_CRTL_ACTIVE: u8 = 0x40;

/// Counts an error frame and derives the controller state from it, as the SocketCAN back-end
/// does.
fn apply_error_frame(stats: &mut BusStats, state: &mut BusState, class: u32, data: &[u8; 8]) {
    stats.error_frames += 1;
    let class = class & CAN_ERR_MASK;
    if class & CAN_ERR_BUSOFF != 0 {
        *state = BusState::BusOff;
        return;
    }
    if class & CAN_ERR_RESTARTED != 0 {
        *state = BusState::ErrorActive;
    }
    if class & CAN_ERR_CRTL != 0 {
        let status = data[1];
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

/// Sizes of the iceoryx2 service. When the service exists already these are minimums.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShmBusConfig {
    /// Endpoints (nodes) that may be on the bus at once.
    pub max_nodes: usize,
    /// Frames an endpoint can hold before it loses the oldest.
    pub queue_len: usize,
}

impl Default for ShmBusConfig {
    /// 16 endpoints (daemon, simulator, logger and 8 monitors leave room) and 256 frames.
    fn default() -> Self {
        ShmBusConfig {
            max_nodes: 16,
            queue_len: 256,
        }
    }
}

/// Why an shm bus could not be opened.
#[derive(Debug, Error)]
pub enum ShmOpenError {
    /// A bus name that [`crate::spec::check_shm_name`] refuses.
    #[error("invalid shm bus: {0}")]
    BusName(#[from] crate::spec::BusNameError),
    /// Bus or endpoint name not usable as an iceoryx2 name.
    #[error("invalid shm bus or endpoint name {0:?}")]
    InvalidName(String),
    /// The bus (or the iceoryx2 resources) belong to another user.
    #[error(
        "no permission to open shm bus {service:?}: it was created by another user \
         (iceoryx2 resources are private to their creator)"
    )]
    PermissionDenied {
        /// Service name.
        service: String,
    },
    /// The existing bus was created with other, incompatible settings or payload type.
    #[error("shm bus {service:?} exists with incompatible settings: {detail}")]
    Incompatible {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// All endpoint slots are taken by live nodes.
    #[error("shm bus {service:?} is full ({max_nodes} endpoints)")]
    Full {
        /// Service name.
        service: String,
        /// Size it was opened with.
        max_nodes: usize,
    },
    /// The iceoryx2 root or node could not be used.
    #[error(transparent)]
    Ipc(Box<IpcError>),
    /// Any other iceoryx2 failure.
    #[error("cannot open shm bus {service:?}: {detail}")]
    Other {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
}

static ENDPOINT_COUNTER: AtomicU32 = AtomicU32::new(0);

fn new_sender_id() -> u64 {
    // Unique among live endpoints: pid plus a per-process counter.
    ((std::process::id() as u64) << 32) | ENDPOINT_COUNTER.fetch_add(1, Ordering::Relaxed) as u64
}

type Svc = ipc_threadsafe::Service;

/// One endpoint on a shared-memory CAN bus.
pub struct ShmBus {
    // Ports before the node: they must be dropped first.
    publisher: Publisher<Svc, ShmCanFrames, ()>,
    subscriber: Subscriber<Svc, ShmCanFrames, ()>,
    _node: Node<Svc>,
    sender: u64,
    seq: u64,
    tracker: SeqTracker,
    stats: BusStats,
    state: BusState,
    dead_nodes_cleaned: u64,
    service: String,
    /// The frames of the last sample received that the caller has not taken yet.
    pending: [CanFrame; SLOTS],
    pending_len: usize,
    pending_next: usize,
}

impl core::fmt::Debug for ShmBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ShmBus")
            .field("service", &self.service)
            .field("sender", &self.sender)
            .field("stats", &self.stats)
            .finish()
    }
}

fn map_open_error(
    e: PublishSubscribeOpenOrCreateError,
    service: &str,
    cfg: &ShmBusConfig,
) -> ShmOpenError {
    use PublishSubscribeOpenError as O;
    let service = service.to_owned();
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => match o {
            O::InsufficientPermissions => ShmOpenError::PermissionDenied { service },
            O::ExceedsMaxNumberOfNodes => ShmOpenError::Full {
                service,
                max_nodes: cfg.max_nodes,
            },
            O::IncompatibleTypes
            | O::IncompatibleMessagingPattern
            | O::IncompatibleAttributes
            | O::DoesNotSupportRequestedMinBufferSize
            | O::DoesNotSupportRequestedMinHistorySize
            | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | O::DoesNotSupportRequestedAmountOfPublishers
            | O::DoesNotSupportRequestedAmountOfSubscribers
            | O::DoesNotSupportRequestedAmountOfNodes
            | O::IncompatibleOverflowBehavior => ShmOpenError::Incompatible {
                service,
                detail: format!("{o:?}"),
            },
            other => ShmOpenError::Other {
                service,
                detail: format!("{other:?}"),
            },
        },
        other => {
            let detail = format!("{other:?}");
            if detail.contains("InsufficientPermissions") {
                ShmOpenError::PermissionDenied { service }
            } else {
                ShmOpenError::Other { service, detail }
            }
        }
    }
}

impl ShmBus {
    /// Joins the bus `bus` (service `balanced/bus/<bus>`) as endpoint `endpoint`, creating the
    /// bus if nobody has yet. Removes the leftovers of dead nodes first.
    pub fn open(bus: &str, endpoint: &str, cfg: ShmBusConfig) -> Result<Self, ShmOpenError> {
        crate::spec::check_shm_name(bus)?;
        let service = format!("{SERVICE_PREFIX}{bus}");
        let service_name =
            ServiceName::new(&service).map_err(|_| ShmOpenError::InvalidName(service.clone()))?;
        // The same iceoryx2 root as every other balanced process (ipc_types::root).
        let node = ipc_types::services::node_without_cleanup(endpoint).map_err(|e| match e {
            IpcError::InvalidName(name) => ShmOpenError::InvalidName(name),
            other => ShmOpenError::Ipc(Box::new(other)),
        })?;
        let cleaned = node.try_cleanup_dead_nodes();

        let port_slots = cfg.max_nodes.max(1);
        let factory = node
            .service_builder(&service_name)
            .publish_subscribe::<ShmCanFrames>()
            .max_nodes(port_slots)
            .max_publishers(port_slots)
            .max_subscribers(port_slots)
            .subscriber_max_buffer_size(cfg.queue_len.max(1))
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| map_open_error(e, &service, &cfg))?;

        let other = |what: &str, d: String| ShmOpenError::Other {
            service: service.clone(),
            detail: format!("{what}: {d}"),
        };
        let publisher = factory
            .publisher_builder()
            .create()
            .map_err(|e| other("publisher", format!("{e:?}")))?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(cfg.queue_len.max(1))
            .create()
            .map_err(|e| other("subscriber", format!("{e:?}")))?;

        Ok(ShmBus {
            publisher,
            subscriber,
            _node: node,
            sender: new_sender_id(),
            seq: 0,
            tracker: SeqTracker::new(),
            stats: BusStats::default(),
            state: BusState::ErrorActive,
            dead_nodes_cleaned: cleaned.cleanups,
            service,
            pending: [CanFrame::EMPTY; SLOTS],
            pending_len: 0,
            pending_next: 0,
        })
    }

    /// The iceoryx2 service name of this bus.
    pub fn service_name(&self) -> &str {
        &self.service
    }

    /// How many dead nodes' resources were removed when this endpoint joined.
    pub fn dead_nodes_cleaned(&self) -> u64 {
        self.dead_nodes_cleaned
    }

    /// Sends a CAN error frame of class `class` (`CAN_ERR_*` bits) with the error bytes `data`
    /// to the other endpoints, as a controller on the bus would report it to its host. Every
    /// receiver counts it and updates its [`CanBus::state`]; none hands it to its caller.
    pub fn send_error_frame(&mut self, class: u32, data: [u8; 8]) -> Result<(), SendError> {
        self.publish(&[ShmFrameSlot::error(class & CAN_ERR_MASK, data)])
    }

    /// Sends `slots` (1..=[`SLOTS`]) as one sample, numbered from the endpoint's next
    /// sequence number.
    fn publish(&mut self, slots: &[ShmFrameSlot]) -> Result<(), SendError> {
        let mut s = ShmCanFrames {
            sender: self.sender,
            seq: self.seq,
            count: slots.len() as u32,
            reserved: 0,
            frames: [ShmFrameSlot::EMPTY; SLOTS],
        };
        s.frames[..slots.len()].copy_from_slice(slots);
        let n = slots.len() as u64;
        match self.publisher.send_copy(s) {
            Ok(_) => {
                self.seq += n;
                self.stats.frames_out += n;
                Ok(())
            }
            Err(_) => {
                self.stats.errors += n;
                Err(SendError::Shm("iceoryx2 publisher failed to deliver"))
            }
        }
    }

    /// Receives the next sample of another endpoint into `pending`; false when there is none.
    /// Error frames are counted and applied; a malformed slot is counted and left out, and is
    /// the error returned only when the sample had no frame to hand out.
    fn fill_pending(&mut self) -> Result<bool, RecvError> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(false),
                Err(_) => {
                    self.stats.errors += 1;
                    return Err(RecvError::Shm("iceoryx2 subscriber failed to receive"));
                }
            };
            let p = sample.payload();
            if p.sender == self.sender {
                continue;
            }
            let count = p.count as usize;
            if count > SLOTS {
                self.stats.errors += 1;
                return Err(RecvError::Malformed("more frames than a sample holds"));
            }
            self.stats.drops += self.tracker.observe(p.sender, p.seq, count as u64);
            self.pending_len = 0;
            self.pending_next = 0;
            let mut malformed = None;
            for slot in &p.frames[..count] {
                if slot.flags & FLAG_ERROR != 0 {
                    apply_error_frame(&mut self.stats, &mut self.state, slot.id, &slot.data);
                    continue;
                }
                match slot.frame() {
                    Ok(f) => {
                        self.pending[self.pending_len] = f;
                        self.pending_len += 1;
                    }
                    Err(e) => {
                        self.stats.errors += 1;
                        malformed = Some(e);
                    }
                }
            }
            drop(sample);
            if self.pending_len > 0 {
                return Ok(true);
            }
            if let Some(e) = malformed {
                return Err(e);
            }
        }
    }
}

impl CanBus for ShmBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        self.publish(&[ShmFrameSlot::of(frame)])
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        if self.pending_next == self.pending_len && !self.fill_pending()? {
            return Ok(None);
        }
        let f = self.pending[self.pending_next];
        self.pending_next += 1;
        self.stats.frames_in += 1;
        Ok(Some(f))
    }

    /// One receive per sample of another endpoint (each holds one write call's frames), and
    /// the empty one that ends the drain.
    fn recv_batch(&mut self, out: &mut [CanFrame]) -> Result<usize, RecvError> {
        let mut n = 0;
        while n < out.len() {
            if self.pending_next == self.pending_len {
                match self.fill_pending() {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(e) if n == 0 => return Err(e),
                    Err(_) => break,
                }
            }
            let k = (self.pending_len - self.pending_next).min(out.len() - n);
            out[n..n + k].copy_from_slice(&self.pending[self.pending_next..self.pending_next + k]);
            self.pending_next += k;
            n += k;
        }
        self.stats.frames_in += n as u64;
        Ok(n)
    }

    /// One sample per [`SLOTS`] frames: the frames of a sample succeed or fail together.
    fn send_batch(&mut self, frames: &[CanFrame], results: &mut [Result<(), SendError>]) {
        let total = frames.len().min(results.len());
        for (chunk, res) in frames[..total]
            .chunks(SLOTS)
            .zip(results[..total].chunks_mut(SLOTS))
        {
            let mut slots = [ShmFrameSlot::EMPTY; SLOTS];
            for (slot, f) in slots.iter_mut().zip(chunk) {
                *slot = ShmFrameSlot::of(f);
            }
            let outcome = self.publish(&slots[..chunk.len()]);
            res.fill(outcome);
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, RecvError> {
        // iceoryx2 pub/sub has no blocking receive; poll, yielding first (lowest latency),
        // then sleeping briefly so a waiting process does not burn a core.
        let deadline = Instant::now() + timeout;
        let mut spins = 0u32;
        loop {
            if let Some(f) = self.try_recv()? {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if spins < 64 {
                spins += 1;
                std::thread::yield_now();
            } else {
                std::thread::sleep((deadline - now).min(Duration::from_micros(50)));
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    fn state(&self) -> BusState {
        // Shared memory has no fault confinement of its own: only error frames change this.
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    #[test]
    fn error_frames_drive_the_state_and_are_not_handed_out() {
        let bus = format!("unit-errframe-{}", std::process::id());
        let open = |who: &str| {
            ShmBus::open(
                &bus,
                &format!("{who}-{}", std::process::id()),
                ShmBusConfig::default(),
            )
            .unwrap()
        };
        let mut rx = open("rx");
        let mut tx = open("tx");
        let data = CanFrame::new_data(CanId::standard(0x123).unwrap(), &[1, 2]).unwrap();
        let next = |rx: &mut ShmBus| rx.recv_timeout(Duration::from_secs(2)).unwrap();

        assert_eq!(rx.state(), BusState::ErrorActive);
        // Error-passive from the controller status, then a data frame passes as usual.
        let mut passive = [0u8; 8];
        passive[1] = CAN_ERR_CRTL_RX_PASSIVE;
        tx.send_error_frame(CAN_ERR_CRTL, passive).unwrap();
        tx.send(&data).unwrap();
        assert_eq!(next(&mut rx), Some(data), "the error frame is not a frame");
        assert_eq!(rx.state(), BusState::ErrorPassive);

        tx.send_error_frame(CAN_ERR_BUSOFF, [0; 8]).unwrap();
        tx.send(&data).unwrap();
        assert_eq!(next(&mut rx), Some(data));
        assert_eq!(rx.state(), BusState::BusOff);
        // A controller status of error-active ends it, as SocketCAN reports it.
        tx.send_error_frame(CAN_ERR_CRTL, [0, CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0])
            .unwrap();
        tx.send(&data).unwrap();
        assert_eq!(next(&mut rx), Some(data));
        assert_eq!(rx.state(), BusState::ErrorActive, "CRTL active clears");
        tx.send_error_frame(CAN_ERR_BUSOFF, [0; 8]).unwrap();
        tx.send_error_frame(CAN_ERR_RESTARTED, [0; 8]).unwrap();
        tx.send(&data).unwrap();
        assert_eq!(next(&mut rx), Some(data));
        assert_eq!(rx.state(), BusState::ErrorActive, "restarted after bus-off");

        let st = rx.stats();
        assert_eq!(st.error_frames, 5);
        assert_eq!(st.frames_in, 4);
        assert_eq!(st.errors, 0);
        assert_eq!(st.drops, 0);
        // The sender's own state is untouched: it never receives its own frames.
        assert_eq!(tx.state(), BusState::ErrorActive);
        assert_eq!(tx.stats().frames_out, 9);
    }
}
