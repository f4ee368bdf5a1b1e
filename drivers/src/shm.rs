//! A CAN bus emulated over an iceoryx2 publish/subscribe service.
//!
//! Every endpoint on a bus has one publisher and one subscriber on the service
//! `balanced/bus/<NAME>`; it sees every frame of the others and, like a CAN controller, never
//! its own (each sample carries the sender's id, which the receiver filters). A slow endpoint
//! loses the oldest frames of its bounded queue ("safe overflow"), never blocks the senders; the
//! loss shows in [`BusStats::drops`] through per-sender sequence numbers.
//!
//! CAN error frames travel on the bus too ([`ShmBus::send_error_frame`], a sample with the error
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
use crate::frame::{CanFrame, CanId};

/// Prefix of every shm bus service name.
pub const SERVICE_PREFIX: &str = "balanced/bus/";

const FLAG_EXTENDED: u8 = 1 << 0;
const FLAG_RTR: u8 = 1 << 1;
/// Reserved for CAN FD frames; classic endpoints reject such samples.
const FLAG_FD: u8 = 1 << 2;
/// A CAN error frame: `id` is the error class, `data[..8]` the error bytes.
const FLAG_ERROR: u8 = 1 << 3;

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

/// The sample on the wire. `type_name` is explicit so that separately built processes agree.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("balanced::drivers::ShmCanFrame.v1")]
pub struct ShmCanFrame {
    /// Unique id of the sending endpoint.
    pub sender: u64,
    /// Per-sender sequence number, starting at 0.
    pub seq: u64,
    /// Raw identifier (11 or 29 bits).
    pub id: u32,
    /// `FLAG_*` bits.
    pub flags: u8,
    /// Data length (DLC for RTR frames).
    pub len: u8,
    /// Explicit padding, always zero.
    pub reserved: [u8; 2],
    /// Payload; 64 bytes so that CAN FD fits without a layout change.
    pub data: [u8; 64],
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

/// Small fixed table of the last sequence number seen per sender, for drop counting.
struct SeqTracker {
    slots: [(u64, u64); 32],
    used: usize,
    next_evict: usize,
}

impl SeqTracker {
    const fn new() -> Self {
        SeqTracker {
            slots: [(0, 0); 32],
            used: 0,
            next_evict: 0,
        }
    }

    /// Records `seq` from `sender`; returns how many frames of that sender were skipped.
    fn observe(&mut self, sender: u64, seq: u64) -> u64 {
        for slot in &mut self.slots[..self.used] {
            if slot.0 == sender {
                let lost = seq.saturating_sub(slot.1);
                slot.1 = seq.wrapping_add(1);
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
        self.slots[idx] = (sender, seq.wrapping_add(1));
        0
    }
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
    publisher: Publisher<Svc, ShmCanFrame, ()>,
    subscriber: Subscriber<Svc, ShmCanFrame, ()>,
    _node: Node<Svc>,
    sender: u64,
    seq: u64,
    tracker: SeqTracker,
    stats: BusStats,
    state: BusState,
    dead_nodes_cleaned: u64,
    service: String,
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
            .publish_subscribe::<ShmCanFrame>()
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
        let mut payload = [0u8; 64];
        payload[..8].copy_from_slice(&data);
        let s = ShmCanFrame {
            sender: self.sender,
            seq: self.seq,
            id: class & CAN_ERR_MASK,
            flags: FLAG_ERROR,
            len: 8,
            reserved: [0; 2],
            data: payload,
        };
        self.publish(s)
    }

    fn publish(&mut self, s: ShmCanFrame) -> Result<(), SendError> {
        match self.publisher.send_copy(s) {
            Ok(_) => {
                self.seq += 1;
                self.stats.frames_out += 1;
                Ok(())
            }
            Err(_) => {
                self.stats.errors += 1;
                Err(SendError::Shm("iceoryx2 publisher failed to deliver"))
            }
        }
    }

    fn to_frame(s: &ShmCanFrame) -> Result<CanFrame, RecvError> {
        if s.flags & FLAG_FD != 0 {
            return Err(RecvError::Malformed("CAN FD sample on a classic endpoint"));
        }
        let id = if s.flags & FLAG_EXTENDED != 0 {
            CanId::extended(s.id)
        } else if s.id <= 0x7FF {
            CanId::standard(s.id as u16)
        } else {
            return Err(RecvError::Malformed("standard id above 0x7FF"));
        }
        .map_err(|_| RecvError::Malformed("identifier out of range"))?;
        let f = if s.flags & FLAG_RTR != 0 {
            CanFrame::new_remote(id, s.len)
        } else {
            let len = s.len as usize;
            if len > 8 {
                return Err(RecvError::Malformed("length above 8"));
            }
            CanFrame::new_data(id, &s.data[..len])
        };
        f.map_err(|_| RecvError::Malformed("bad length"))
    }
}

impl CanBus for ShmBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let mut s = ShmCanFrame {
            sender: self.sender,
            seq: self.seq,
            id: frame.id().raw(),
            flags: 0,
            len: frame.dlc(),
            reserved: [0; 2],
            data: [0; 64],
        };
        if frame.id().is_extended() {
            s.flags |= FLAG_EXTENDED;
        }
        if frame.is_remote() {
            s.flags |= FLAG_RTR;
        }
        let d = frame.data();
        s.data[..d.len()].copy_from_slice(d);
        self.publish(s)
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(None),
                Err(_) => {
                    self.stats.errors += 1;
                    return Err(RecvError::Shm("iceoryx2 subscriber failed to receive"));
                }
            };
            let payload = *sample.payload();
            drop(sample);
            if payload.sender == self.sender {
                continue;
            }
            self.stats.drops += self.tracker.observe(payload.sender, payload.seq);
            if payload.flags & FLAG_ERROR != 0 {
                let mut data = [0u8; 8];
                data.copy_from_slice(&payload.data[..8]);
                apply_error_frame(&mut self.stats, &mut self.state, payload.id, &data);
                continue;
            }
            return match Self::to_frame(&payload) {
                Ok(f) => {
                    self.stats.frames_in += 1;
                    Ok(Some(f))
                }
                Err(e) => {
                    self.stats.errors += 1;
                    Err(e)
                }
            };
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

    #[test]
    fn seq_tracker_counts_gaps_per_sender() {
        let mut t = SeqTracker::new();
        assert_eq!(t.observe(7, 5), 0); // joined late: no loss counted
        assert_eq!(t.observe(7, 6), 0);
        assert_eq!(t.observe(9, 0), 0);
        assert_eq!(t.observe(7, 10), 3);
        assert_eq!(t.observe(9, 1), 0);
        for s in 100..200 {
            t.observe(s, 0);
        }
        // Evicted senders restart without a bogus loss.
        assert_eq!(t.observe(7, 50), 0);
    }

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
