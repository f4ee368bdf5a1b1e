//! The telemetry part of the daemon: a thread that moves what the control loop left in its
//! rings (states, observer samples, events, bus frames) into iceoryx2, and logs the loop's transitions, so
//! that neither publishing nor logging ever runs on the real-time thread.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use ipc_types::{Cause, EventSample, Mode};
use thiserror::Error;

use crate::ipc::Publishers;

/// Why the publisher thread could not be started.
#[derive(Debug, Error)]
#[error("spawning the publisher thread")]
pub struct TelemetryError(#[source] std::io::Error);

/// The running publisher thread.
pub struct Telemetry {
    done: Arc<AtomicBool>,
    thread: JoinHandle<(u64, u64)>,
}

/// One log line per transition of the loop; a fault at error level.
fn log_event(e: &EventSample) {
    let from = Mode::try_from(e.from).map_or("?", |m| m.name());
    let to = Mode::try_from(e.to).map_or("?", |m| m.name());
    let cause = Cause::try_from(e.cause).map_or("?", |c| c.name());
    let detail = e.detail.as_str();
    let health = matches!(
        Cause::try_from(e.cause),
        Ok(Cause::LowBattery | Cause::OverTemperature | Cause::MotorStall | Cause::TelemetryStale)
    );
    if to == Mode::Fault.name() && e.from != e.to {
        tracing::error!(from, to, cause, "fault: {detail}");
    } else if health {
        tracing::warn!(from, to, cause, "health: {detail}");
    } else {
        tracing::info!(from, to, cause, "{detail}");
    }
}

impl Telemetry {
    /// Starts pumping `publishers` every millisecond they have nothing to move.
    pub fn start(mut publishers: Publishers) -> Result<Self, TelemetryError> {
        let done = Arc::new(AtomicBool::new(false));
        let finished = Arc::clone(&done);
        let thread = std::thread::Builder::new()
            .name("balanced-pub".into())
            .spawn(move || {
                let mut drops_told = 0;
                let mut told_at = std::time::Instant::now();
                loop {
                    let finished = finished.load(Ordering::Acquire);
                    // At most once a second, the frames the loop could not hand over.
                    let drops = publishers.frame_drops.get();
                    if drops > drops_told && told_at.elapsed() >= Duration::from_secs(1) {
                        tracing::warn!(
                            frame_drops = drops,
                            "bus frames dropped on a full frame ring, not logged"
                        );
                        drops_told = drops;
                        told_at = std::time::Instant::now();
                    }
                    if publishers.pump(log_event) == 0 {
                        if finished {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                (publishers.lost, publishers.frame_drops.get())
            })
            .map_err(TelemetryError)?;
        Ok(Self { done, thread })
    }

    /// Publishes what is left once the loop has ended (its last events included), then ends.
    /// Returns how many samples iceoryx2 could not take, and how many frames the loop's side
    /// dropped on a full frame ring.
    pub fn stop(self) -> (u64, u64) {
        self.done.store(true, Ordering::Release);
        self.thread.join().unwrap_or((0, 0))
    }
}
