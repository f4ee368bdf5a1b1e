//! `balanced-sim run`: the robot as a process on the bus. Two emulated ODrive axes and an IMU
//! exchange CANSimple frames with the daemon; the torques they apply drive the nonlinear plant
//! of `control`, integrated in real time; the ground truth is published over iceoryx2. The
//! drives' power side (`power`: battery, motor currents and temperatures) is stepped with the
//! same torques and the wheels' rates, and the axes report it and trip on it as ODrives do.
//!
//! Until both axes first reach closed-loop control the robot is held upright at rest (it
//! stands on its stand); from then on it is free, and time zero of the disturbance is that
//! moment, as time zero of the daemon's reference is. With `--stand` it never leaves the stand:
//! the wheels turn in the air (`stand`).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use control::{Model, PlantState, Torques};
use drivers::{
    AnyBus, AxisState, BusSpec, CanFrame, Direction, Message, NodeId, NodeMap, OdriveFirmware,
    Wheel, WheelDrive,
};
use ipc_types::services::{create_topic, node};
use ipc_types::{ServiceNames, TruthSample};
// CLOCK_MONOTONIC: the clock the daemon stamps its samples with.
use os::clock::monotonic_ns;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use sim::{Disturbance, MAX_PLANT_STEP_S};

use crate::drives::{self, Axis, Cadence};

/// Frames written per call; a period with more (answers piling up) takes several.
const OUT_FRAMES: usize = 32;
use crate::imu::Imu;
use crate::power::PowerModel;
use crate::sim_config::{DisturbanceProfile, SimConfig};
use crate::stand::{self, HandTurn, Stand};

/// Named scenarios: the disturbance acting on the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenario {
    /// The paper's case 1 disturbances (the reference is the daemon's).
    Line,
    /// The paper's case 2 disturbances (the reference is the daemon's).
    Circle,
    /// As configured in the file's `[disturbance]`.
    Config,
    /// No disturbance.
    Calm,
    /// A push forward: a pitch disturbance step of 3 rad/s² after 5 s.
    Push,
    /// The paper's disturbances ×30: more than the controller can hold.
    Fall,
}

impl Scenario {
    fn disturbance(self, cfg: &SimConfig) -> Disturbance {
        let d = &cfg.disturbance;
        match self {
            Scenario::Line | Scenario::Circle => Disturbance::Paper { scale: 1.0 },
            Scenario::Calm => Disturbance::None,
            Scenario::Push => Disturbance::Step {
                at_s: 5.0,
                d: [0.0, 3.0, 0.0],
            },
            Scenario::Fall => Disturbance::Paper { scale: 30.0 },
            Scenario::Config => match d.profile {
                DisturbanceProfile::Paper => Disturbance::Paper { scale: d.scale },
                DisturbanceProfile::None => Disturbance::None,
                DisturbanceProfile::Step => Disturbance::Step {
                    at_s: d.step_at_s,
                    d: d.step,
                },
            },
        }
    }
}

/// Sensor frames the simulator can stop sending (fault injection).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Silence {
    /// Both IMU frames (pitch and yaw).
    Imu,
    /// The right axis's encoder estimates.
    EncoderRight,
    /// The left axis's encoder estimates.
    EncoderLeft,
    /// Both axes' encoder estimates.
    Encoders,
}

impl Silence {
    fn imu(self) -> bool {
        self == Silence::Imu
    }

    /// Whether the encoder of axis `i` (0 right, 1 left) is silenced.
    fn encoder(self, i: usize) -> bool {
        matches!(
            (self, i),
            (Silence::Encoders, _) | (Silence::EncoderRight, 0) | (Silence::EncoderLeft, 1)
        )
    }
}

/// Faults injected by the simulator.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// These frames are no longer sent from this many seconds after the robot leaves its stand
    /// (on the stand, `--stand`: after the start).
    pub silence: Option<(Silence, f64)>,
}

/// Frames in flight on the emulated link: delayed by whole periods, some lost.
struct Link {
    queue: VecDeque<(u64, CanFrame)>,
    latency: u64,
    impairment: crate::sim_config::SimBusConfig,
}

impl Link {
    fn new(impairment: crate::sim_config::SimBusConfig) -> Self {
        Self {
            queue: VecDeque::with_capacity(1024),
            latency: impairment.latency_periods as u64,
            impairment,
        }
    }

    /// Puts a frame on the link: lost, duplicated, or swapped with the one before it, each with
    /// its configured probability.
    fn push(&mut self, step: u64, frame: CanFrame, rng: &mut StdRng) {
        let p = &self.impairment;
        if p.loss > 0.0 && rng.random_bool(p.loss) {
            return;
        }
        let entry = (step + self.latency, frame);
        if p.reorder > 0.0 && !self.queue.is_empty() && rng.random_bool(p.reorder) {
            // Overtakes the previous frame (which then arrives with this one's timing).
            let previous = self.queue.len() - 1;
            self.queue.insert(previous, entry);
            let last = self.queue.len() - 1;
            self.queue[last].0 = entry.0;
        } else {
            self.queue.push_back(entry);
        }
        if p.duplicate > 0.0 && rng.random_bool(p.duplicate) {
            self.queue.push_back(entry);
        }
    }

    fn due(&mut self, step: u64) -> Option<CanFrame> {
        match self.queue.front() {
            Some((at, _)) if *at <= step => self.queue.pop_front().map(|(_, f)| f),
            _ => None,
        }
    }
}

/// The plant and what the robot is physically doing.
struct Robot {
    model: Model,
    state: PlantState,
    /// On its stand until the drives first arm.
    released: bool,
    fallen: bool,
    /// Time since release, s.
    t: f64,
    disturbance: Disturbance,
    fallen_rad: f64,
}

impl Robot {
    /// One period under the wheel torques `tau` (right, left); returns what the drivetrain puts
    /// on the wheels at the period's start (`tau` itself when it is ideal).
    fn step(&mut self, h: f64, tau: [f64; 2]) -> [f64; 2] {
        let drivetrain = self.model.drivetrain();
        let applied = if drivetrain.is_ideal() {
            tau
        } else {
            drivetrain.wheel_torques(tau, self.model.relative_wheel_rates(&self.state))
        };
        if !self.released {
            return applied;
        }
        if self.fallen {
            self.t += h;
            return applied;
        }
        let u = Torques::from_wheels(tau);
        let substeps = ((h / MAX_PLANT_STEP_S).ceil() as usize).max(1);
        let hs = h / substeps as f64;
        let dist = self.disturbance;
        for j in 0..substeps {
            self.state = self
                .model
                .rk4_step(&self.state, self.t + j as f64 * hs, hs, u, |t| dist.at(t));
        }
        self.t += h;
        if !self.state.is_finite() || self.state.theta.abs() >= self.fallen_rad {
            // On the floor: the body rests at the fall angle, the wheels stop.
            self.fallen = true;
            let side = if self.state.theta.is_sign_negative() {
                -1.0
            } else {
                1.0
            };
            self.state.theta = side * self.fallen_rad;
            self.state.theta_dot = 0.0;
            self.state.v = 0.0;
            self.state.omega = 0.0;
        }
        applied
    }
}

/// What the drives' torques act on: the free robot, or the stand with its wheels in the air
/// and the operator's hand turns arriving from standard input.
enum Plant {
    Free(Robot),
    Stand {
        stand: Stand,
        hands: Receiver<HandTurn>,
    },
}

impl Plant {
    /// Both axes reached closed-loop control for the first time.
    fn armed(&mut self) {
        match self {
            Plant::Free(robot) => {
                robot.released = true;
                tracing::info!("drives armed: the robot leaves its stand");
            }
            Plant::Stand { .. } => tracing::info!("drives armed: the wheels turn on the stand"),
        }
    }

    /// One period under the wheel torques `tau`; the torques on the wheels.
    fn step(&mut self, h: f64, tau: [f64; 2]) -> [f64; 2] {
        match self {
            Plant::Free(robot) => robot.step(h, tau),
            Plant::Stand { stand, hands } => {
                while let Ok(turn) = hands.try_recv() {
                    tracing::info!(wheel = ?turn.wheel, sense = ?turn.sense, rate_rad_s = turn.rate_rad_s(), hold_s = stand::HAND_HOLD_S, t_sim = stand.t(), "a hand turns the wheel");
                    stand.hand_turn(turn);
                }
                stand.step(h, tau)
            }
        }
    }

    /// The simulator's time, s: since release for the free robot, since the start on the stand.
    fn t(&self) -> f64 {
        match self {
            Plant::Free(robot) => robot.t,
            Plant::Stand { stand, .. } => stand.t(),
        }
    }

    /// The time fault injection counts from, once it counts.
    fn fault_clock(&self) -> Option<f64> {
        match self {
            Plant::Free(robot) => robot.released.then_some(robot.t),
            Plant::Stand { stand, .. } => Some(stand.t()),
        }
    }

    /// The body now.
    fn body(&self) -> PlantState {
        match self {
            Plant::Free(robot) => robot.state,
            Plant::Stand { stand, .. } => stand.body(),
        }
    }

    /// Each wheel's angle and rate relative to the body, right and left.
    fn wheels(&self) -> [(f64, f64); 2] {
        match self {
            Plant::Free(robot) => {
                let (angles, rates) = (
                    robot.model.relative_wheel_angles(&robot.state),
                    robot.model.relative_wheel_rates(&robot.state),
                );
                [(angles[0], rates[0]), (angles[1], rates[1])]
            }
            Plant::Stand { stand, .. } => stand.wheels().map(|w| (w.angle, w.rate)),
        }
    }

    /// The disturbance acting now.
    fn disturbance(&self) -> [f64; 3] {
        match self {
            Plant::Free(robot) if robot.released => robot.disturbance.at(robot.t),
            _ => [0.0; 3],
        }
    }

    fn fallen(&self) -> bool {
        matches!(self, Plant::Free(robot) if robot.fallen)
    }
}

/// The Get_Encoder_Estimates frame of axis `node` for its wheel's angle and rate (rad, rad/s,
/// positive forward), through the simulator's own direction and gear; positions quantised to
/// `counts_per_turn` (0: exact).
pub fn encoder_estimates(
    drive: &WheelDrive,
    node: NodeId,
    (angle, rate): (f64, f64),
    counts_per_turn: u32,
) -> Message {
    let turns = drive.wheel_rad_to_motor_turns(angle as f32);
    let pos_turns = if counts_per_turn == 0 {
        turns
    } else {
        let c = counts_per_turn as f32;
        (turns * c).floor() / c
    };
    Message::EncoderEstimates {
        node,
        pos_turns,
        vel_turns_s: drive.wheel_rad_s_to_motor_vel(rate as f32),
    }
}

/// Runs until `stop` is set.
pub fn run(cfg: &SimConfig, spec: &BusSpec, scenario: Scenario, stop: &AtomicBool) -> Result<()> {
    run_with_faults(cfg, spec, scenario, Faults::default(), stop)
}

/// Runs the free robot until `stop` is set, injecting `faults`.
pub fn run_with_faults(
    cfg: &SimConfig,
    spec: &BusSpec,
    scenario: Scenario,
    faults: Faults,
    stop: &AtomicBool,
) -> Result<()> {
    tracing::info!(?scenario, "the plant: the robot, held until the drives arm");
    let robot = Robot {
        model: Model::new(cfg.robot).with_drivetrain(cfg.drivetrain),
        state: PlantState::default(),
        released: false,
        fallen: false,
        t: 0.0,
        disturbance: scenario.disturbance(cfg),
        fallen_rad: cfg.plant.fallen_rad,
    };
    run_plant(cfg, spec, Plant::Free(robot), faults, stop)
}

/// Runs the robot on its stand until `stop` is set (`--stand`), injecting `faults`; hand turns
/// arrive on `hands`.
pub fn run_on_stand(
    cfg: &SimConfig,
    spec: &BusSpec,
    faults: Faults,
    hands: Receiver<HandTurn>,
    stop: &AtomicBool,
) -> Result<()> {
    let stand = Stand::new(cfg.plant.stand_pitch_rad, cfg.robot.jr, cfg.drivetrain);
    tracing::info!(
        pitch_rad = stand.pitch_rad,
        "the plant: on its stand, the wheels free (stdin: turn right|left forward|backward)"
    );
    run_plant(cfg, spec, Plant::Stand { stand, hands }, faults, stop)
}

fn run_plant(
    cfg: &SimConfig,
    spec: &BusSpec,
    mut plant: Plant,
    faults: Faults,
    stop: &AtomicBool,
) -> Result<()> {
    let d = &cfg.drives;
    let nodes = NodeMap::new(d.right_node, d.left_node, OdriveFirmware::V0_6).context("drives")?;
    let wheel = |dir: i8| {
        WheelDrive::new(
            Direction::from_sign(dir).unwrap_or(Direction::Forward),
            d.gear_ratio,
        )
    };
    let wheels = [wheel(d.right_direction)?, wheel(d.left_direction)?];
    let mut bus: AnyBus = spec.open(
        &format!("balanced-sim-{}", std::process::id()),
        &nodes.drives_rx_ids(),
    )?;

    let names = ServiceNames::new(&cfg.ipc.prefix)?;
    let ipc = node(&format!("balanced-sim-{}", std::process::id()))?;
    let truth = create_topic::<TruthSample>(&ipc, &names)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("truth publisher: {e:?}"))?;

    let mut axes = [
        Axis::new(nodes.node(Wheel::Right)),
        Axis::new(nodes.node(Wheel::Left)),
    ];
    let s = &cfg.sensors;
    let mut rng = StdRng::seed_from_u64(s.seed);
    let imu = Imu::new(s);

    let h = 1.0 / cfg.rate_hz;
    let period = Duration::from_secs_f64(h);
    let watchdog_ns = (d.watchdog_timeout_ms * 1e6) as u64;
    let heartbeat = Cadence::new(d.heartbeat_interval_ms, h);
    let telemetry = Cadence::new(cfg.power.telemetry_interval_ms, h);
    let mut power = PowerModel::new(&cfg.power);
    drives::update_from_power(&mut axes, &power, 0.0);
    let mut to_sim = Link::new(cfg.bus);
    let mut to_daemon = Link::new(cfg.bus);
    let started = Instant::now();
    let mut next = started;
    // The previous step's start: the plant integrates the wall time since, as the world does.
    let mut stepped_ns: Option<u64> = None;
    let mut seq = 0u64;
    let mut step = 0u64;
    let mut armed = false;
    // CLOCK_MONOTONIC after the last period whose frames were all sent; silence not yet begun.
    let mut frames_sent_ns = 0u64;
    let mut silent = false;
    tracing::info!(bus = %spec, rate_hz = cfg.rate_hz, ?faults, prefix = names.prefix(), "balanced-sim running");
    let [right, left] = [0, 1].map(|i| power.axis(i));
    tracing::info!(bus_v = right.bus_voltage_v, soc = power.battery().soc(), motor_c = ?[right.motor_c, left.motor_c], fet_c = ?[right.fet_c, left.fet_c], dead_motor = ?power.dead_motor(), "power side");

    while !stop.load(Ordering::Relaxed) {
        let now_ns = started.elapsed().as_nanos() as u64;
        let dt = world_step(stepped_ns, now_ns, h);
        stepped_ns = Some(now_ns);
        for _ in 0..256 {
            match bus.try_recv() {
                Ok(Some(frame)) => to_sim.push(step, frame, &mut rng),
                _ => break,
            }
        }
        while let Some(frame) = to_sim.due(step) {
            let Ok(message) = Message::decode(&frame, &nodes) else {
                continue;
            };
            for axis in axes.iter_mut() {
                if let Some(answer) = axis.on_message(&message, now_ns) {
                    to_daemon.push(step, answer.encode(), &mut rng);
                }
            }
        }
        for axis in axes.iter_mut() {
            axis.tick(now_ns, watchdog_ns);
        }
        if !armed && axes.iter().all(|a| a.state == AxisState::ClosedLoopControl) {
            armed = true;
            plant.armed();
        }
        // The drives' own limit is at the wheel; a dead motor produces none of its command.
        let motor_limit = (d.torque_limit_nm / f64::from(d.gear_ratio)) as f32;
        let commanded = axes.map(|a| f64::from(a.applied_motor_torque(motor_limit)));
        let tau = [0, 1].map(|i| {
            let produced = power.produced_torque(i, commanded[i]) as f32;
            f64::from(wheels[i].motor_nm_to_wheel_nm(produced))
        });
        let applied = plant.step(dt, tau);

        let silence = faults
            .silence
            .filter(|(_, after_s)| plant.fault_clock().is_some_and(|t| t >= *after_s))
            .map(|(which, _)| which);
        if let (Some(which), false) = (silence, silent) {
            silent = true;
            // The daemon took the last of these frames off the bus no earlier than this.
            tracing::warn!(
                silence = ?which,
                t_sim = plant.t(),
                last_frame_ns = frames_sent_ns,
                "fault injection: frames no longer sent"
            );
        }

        // Sensors, after the step: what the robot looks like now.
        let p = plant.body();
        let wheel = plant.wheels();
        let motor_turns_s =
            [0, 1].map(|i| f64::from(wheels[i].wheel_rad_s_to_motor_vel(wheel[i].1 as f32)));
        power.step(dt, commanded, motor_turns_s);
        drives::update_from_power(&mut axes, &power, plant.t());
        let dist = plant.disturbance();
        let imu_frames = imu.frames([p.theta, p.theta_dot], [p.delta, p.omega], &mut rng);
        if !silence.is_some_and(Silence::imu) {
            for m in imu_frames {
                to_daemon.push(step, m.encode(), &mut rng);
            }
        }
        for (i, motion) in wheel.into_iter().enumerate() {
            let m = encoder_estimates(&wheels[i], axes[i].node, motion, s.encoder_counts_per_turn);
            if !silence.is_some_and(|s| s.encoder(i)) {
                to_daemon.push(step, m.encode(), &mut rng);
            }
            if heartbeat.due(step) {
                to_daemon.push(step, axes[i].heartbeat().encode(), &mut rng);
            }
            if telemetry.due(step) {
                for m in axes[i].telemetry() {
                    to_daemon.push(step, m.encode(), &mut rng);
                }
            }
        }
        // The period's frames in one write, as the daemon writes its own (one shm sample).
        let mut out = [CanFrame::EMPTY; OUT_FRAMES];
        let mut results = [Ok(()); OUT_FRAMES];
        let mut n = 0;
        while let Some(frame) = to_daemon.due(step) {
            out[n] = frame;
            n += 1;
            if n == OUT_FRAMES {
                bus.send_batch(&out, &mut results);
                n = 0;
            }
        }
        bus.send_batch(&out[..n], &mut results[..n]);
        if !silent {
            frames_sent_ns = monotonic_ns();
        }

        let _ = truth.send_copy(TruthSample {
            seq,
            t_ns: monotonic_ns(),
            t_sim: plant.t(),
            x: p.x,
            v: p.v,
            theta: p.theta,
            theta_dot: p.theta_dot,
            delta: p.delta,
            omega: p.omega,
            x_world: p.px,
            y_world: p.py,
            d: dist,
            tau_right: applied[0],
            tau_left: applied[1],
        });
        seq += 1;
        step += 1;

        next += period;
        match next.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            // Late: no catch-up burst; the next step integrates the longer time it covers.
            None => next = Instant::now(),
        }
    }
    let (lowest_bus_v, peak_battery_a) = power.extremes();
    let b = power.battery();
    tracing::info!(
        steps = step,
        fallen = plant.fallen(),
        soc = b.soc(),
        bus_v = b.terminal_v(),
        lowest_bus_v,
        peak_battery_a,
        "balanced-sim stopped"
    );
    Ok(())
}

/// The longest wall time one step integrates, s: a stall of the simulator itself (it is not
/// the robot's computer) is not worth a step longer than this.
pub const MAX_WORLD_STEP_S: f64 = 0.1;

/// The time the plant integrates in a step starting at `now_ns`: the wall time since the
/// previous step's start (`h` for the first), at most [`MAX_WORLD_STEP_S`]. The robot's world
/// does not slow down when a computer is late, so the plant follows the clock, not its period
/// count: a daemon whose periods are late or missed then sees the robot move as much as the
/// time that passed.
pub fn world_step(prev_ns: Option<u64>, now_ns: u64, h: f64) -> f64 {
    match prev_ns {
        Some(prev) => (now_ns.saturating_sub(prev) as f64 * 1e-9).min(MAX_WORLD_STEP_S),
        None => h,
    }
}

#[cfg(test)]
mod tests;
