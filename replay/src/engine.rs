//! The daemon's control loop on a recording: [`ReplayBus`] hands each period the frames the
//! loop took off the bus in it (and reports the bus errors and bus-off state it saw),
//! [`ScriptClock`] answers every clock read of the cycle with the time recorded for it, and
//! [`Replayer`] runs [`ControlLoop::cycle`] once per recorded period with the period's
//! wake-up and input.

use std::cell::Cell;
use std::collections::VecDeque;
use std::time::Duration;

use daemon::config::DaemonConfig;
use daemon::control_loop::{is_sensor_reading, ControlLoop, Input, Sink};
use daemon::rt::{Clock, Tick};
use drivers::{
    frame_of, BusState, BusStats, CanBus, CanFrame, Message, NodeMap, RecvError, SendError,
};
use ipc_types::{
    EventSample, FrameDirection, FrameSample, HealthSample, LoopInput, ObserverSample, StateSample,
    NO_SENSOR_FRAME,
};

use crate::log::Period;

/// The bus as the loop saw it in the period being replayed.
#[derive(Debug, Default)]
pub struct ReplayBus {
    rx: VecDeque<CanFrame>,
    /// Bus errors so far (the loop takes the difference each period).
    errors: u64,
    bus_off: bool,
}

impl CanBus for ReplayBus {
    /// Every write succeeds: a write the real bus refused is not in the recording.
    fn send(&mut self, _frame: &CanFrame) -> Result<(), SendError> {
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        Ok(self.rx.pop_front())
    }
    fn recv_timeout(&mut self, _timeout: Duration) -> Result<Option<CanFrame>, RecvError> {
        Ok(self.rx.pop_front())
    }
    fn stats(&self) -> BusStats {
        BusStats {
            errors: self.errors,
            ..BusStats::default()
        }
    }
    fn state(&self) -> BusState {
        if self.bus_off {
            BusState::BusOff
        } else {
            BusState::ErrorActive
        }
    }
}

/// A clock that returns a prepared sequence of readings, then the last one again.
#[derive(Debug, Default)]
pub struct ScriptClock {
    reads: Vec<u64>,
    next: Cell<usize>,
}

impl ScriptClock {
    fn load(&mut self, reads: impl IntoIterator<Item = u64>) {
        self.reads.clear();
        self.reads.extend(reads);
        self.next.set(0);
    }
}

impl Clock for ScriptClock {
    fn now(&self) -> u64 {
        let k = self.next.get();
        self.next.set(k + 1);
        self.reads
            .get(k)
            .or(self.reads.last())
            .copied()
            .unwrap_or(0)
    }
    fn sleep_until(&self, _deadline_ns: u64) {}
}

/// What the loop produced in one period.
#[derive(Debug, Default)]
pub struct PeriodOutput {
    pub states: Vec<StateSample>,
    pub observers: Vec<ObserverSample>,
    pub events: Vec<EventSample>,
    pub frames: Vec<FrameSample>,
    pub health: Vec<HealthSample>,
}

impl PeriodOutput {
    fn clear(&mut self) {
        self.states.clear();
        self.observers.clear();
        self.events.clear();
        self.frames.clear();
        self.health.clear();
    }
}

impl Sink for PeriodOutput {
    fn state(&mut self, sample: &StateSample) {
        self.states.push(*sample);
    }
    fn observer(&mut self, sample: &ObserverSample) {
        self.observers.push(*sample);
    }
    fn event(&mut self, sample: &EventSample) {
        self.events.push(*sample);
    }
    fn frame(&mut self, sample: &FrameSample) {
        self.frames.push(*sample);
    }
    fn health(&mut self, sample: &HealthSample) {
        self.health.push(*sample);
    }
}

/// The input the loop was handed in a recorded period; an unknown code is no input.
fn input_of(state: &StateSample) -> Option<Input> {
    let kind = LoopInput::try_from(state.input).ok()?;
    Input::from_recorded(kind, state.input_v, state.input_omega)
}

/// The loop of one configuration, run on recorded periods.
pub struct Replayer {
    lp: ControlLoop<ReplayBus>,
    nodes: NodeMap,
    clock: ScriptClock,
    out: PeriodOutput,
}

impl Replayer {
    pub fn new(cfg: &DaemonConfig) -> Self {
        let setup = daemon::run::loop_setup(cfg);
        Self {
            nodes: setup.nodes,
            lp: ControlLoop::new(ReplayBus::default(), setup),
            clock: ScriptClock::default(),
            out: PeriodOutput::default(),
        }
    }

    /// Runs the loop on one recorded period; returns what it produced. A recorded frame that
    /// is not a CAN frame is handed as nothing (and shows as a difference).
    pub fn step(&mut self, period: &Period) -> &PeriodOutput {
        let state = StateSample::from(&period.state);
        let frames = &period.frames;
        let rx = |f: &&FrameSample| f.direction == FrameDirection::Rx.code();

        // The cycle reads the clock at its start, once per frame taken, once per frame
        // written and once when the torques are out; the recording has the frames' times and
        // the two durations that fix the other two readings.
        let mut last_sensor = None;
        let bus = self.lp.bus_mut();
        bus.rx.clear();
        for f in frames.iter().filter(rx) {
            if let Ok(frame) = frame_of(f) {
                if Message::decode(&frame, &self.nodes)
                    .is_ok_and(|m| is_sensor_reading(&m, &self.nodes))
                {
                    last_sensor = Some(f.t_ns);
                }
                bus.rx.push_back(frame);
            }
        }
        bus.errors += u64::from(state.bus_errors);
        bus.bus_off = state.bus_off != 0;
        let compute = u64::from(state.compute_ns);
        let written = match (last_sensor, state.sense_to_act_ns) {
            (Some(at), s2a) if s2a != NO_SENSOR_FRAME => at + u64::from(s2a),
            _ => state.t_ns + compute,
        };
        let start = written.saturating_sub(compute);
        self.clock.load(
            std::iter::once(start)
                .chain(frames.iter().filter(rx).map(|f| f.t_ns))
                .chain(frames.iter().filter(|f| !rx(f)).map(|f| f.t_ns))
                .chain(std::iter::once(written)),
        );

        let latency = u64::from(state.wake_latency_ns);
        let tick = Tick {
            seq: state.seq,
            deadline_ns: state.t_ns.saturating_sub(latency),
            woke_ns: state.t_ns,
            latency_ns: latency,
            missed: u64::from(state.missed_periods),
        };
        self.out.clear();
        self.lp
            .cycle(&tick, input_of(&state), &self.clock, &mut self.out);
        &self.out
    }
}
