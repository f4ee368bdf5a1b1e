//! `balanced-sim run`: the robot as a process on the bus. Two emulated ODrive axes and an IMU
//! exchange CANSimple frames with the daemon; the torques they apply drive the nonlinear plant
//! of `control`, integrated in real time; the ground truth is published over iceoryx2. The
//! drives' power side (`power`: battery, motor currents and temperatures) is stepped with the
//! same torques and the wheels' rates, and the axes report it and trip on it as ODrives do.
//!
//! Until both axes first reach closed-loop control the robot is held upright at rest (it
//! stands on its stand); from then on it is free, and time zero of the disturbance is that
//! moment, as time zero of the daemon's reference is.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use control::{Model, PlantState, Torques};
use drivers::{
    AnyBus, AxisState, BusSpec, CanFrame, Direction, Message, NodeMap, OdriveFirmware, Wheel,
    WheelDrive,
};
use ipc_types::services::{create_topic, node};
use ipc_types::{ServiceNames, TruthSample};
// CLOCK_MONOTONIC: the clock the daemon stamps its samples with.
use os::clock::monotonic_ns;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use sim::{Disturbance, MAX_PLANT_STEP_S};

use crate::drives::{self, Axis, Cadence};
use crate::power::PowerModel;
use crate::sim_config::{DisturbanceProfile, SimConfig};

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
    /// These frames are no longer sent from this many seconds after the robot leaves its stand.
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
    fn step(&mut self, h: f64, u: Torques) {
        if !self.released {
            return;
        }
        if self.fallen {
            self.t += h;
            return;
        }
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
    }
}

/// A wheel's angle and rate relative to the body, rad and rad/s, as its encoder sees them;
/// `side` is 1 for the right wheel, −1 for the left.
fn wheel_motion(p: &PlantState, side: f64, r: f64, d_bar: f64) -> (f64, f64) {
    let angle = (p.x + side * p.delta * d_bar / 2.0) / r - p.theta;
    let rate = (p.v + side * p.omega * d_bar / 2.0) / r - p.theta_dot;
    (angle, rate)
}

/// Runs until `stop` is set.
pub fn run(cfg: &SimConfig, spec: &BusSpec, scenario: Scenario, stop: &AtomicBool) -> Result<()> {
    run_with_faults(cfg, spec, scenario, Faults::default(), stop)
}

/// Runs until `stop` is set, injecting `faults`.
pub fn run_with_faults(
    cfg: &SimConfig,
    spec: &BusSpec,
    scenario: Scenario,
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
    let model = Model::new(cfg.robot);
    let mut robot = Robot {
        model,
        state: PlantState::default(),
        released: false,
        fallen: false,
        t: 0.0,
        disturbance: scenario.disturbance(cfg),
        fallen_rad: cfg.plant.fallen_rad,
    };
    let s = &cfg.sensors;
    let mut rng = StdRng::seed_from_u64(s.seed);
    let noise: Vec<Option<Normal<f64>>> = s
        .imu_noise_std
        .iter()
        .map(|std| {
            if *std > 0.0 {
                Normal::new(0.0, *std).ok()
            } else {
                None
            }
        })
        .collect();
    let noisy = |i: usize, value: f64, rng: &mut StdRng| -> f32 {
        let n = noise[i].map_or(0.0, |n| n.sample(rng));
        (value + s.imu_bias[i] + n) as f32
    };
    let quantise = |turns: f32| -> f32 {
        if s.encoder_counts_per_turn == 0 {
            turns
        } else {
            let c = s.encoder_counts_per_turn as f32;
            (turns * c).floor() / c
        }
    };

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
    let mut seq = 0u64;
    let mut step = 0u64;
    let (r, d_bar) = (cfg.robot.r, cfg.robot.d_bar);
    // CLOCK_MONOTONIC after the last period whose frames were all sent; silence not yet begun.
    let mut frames_sent_ns = 0u64;
    let mut silent = false;
    tracing::info!(bus = %spec, rate_hz = cfg.rate_hz, ?scenario, ?faults, prefix = names.prefix(), "balanced-sim running");
    let [right, left] = [0, 1].map(|i| power.axis(i));
    tracing::info!(bus_v = right.bus_voltage_v, soc = power.battery().soc(), motor_c = ?[right.motor_c, left.motor_c], fet_c = ?[right.fet_c, left.fet_c], dead_motor = ?power.dead_motor(), "power side");

    while !stop.load(Ordering::Relaxed) {
        let now_ns = started.elapsed().as_nanos() as u64;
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
        if !robot.released && axes.iter().all(|a| a.state == AxisState::ClosedLoopControl) {
            robot.released = true;
            tracing::info!("drives armed: the robot leaves its stand");
        }
        // The drives' own limit is at the wheel; a dead motor produces none of its command.
        let motor_limit = (d.torque_limit_nm / f64::from(d.gear_ratio)) as f32;
        let commanded = axes.map(|a| f64::from(a.applied_motor_torque(motor_limit)));
        let tau = [0, 1].map(|i| {
            let produced = power.produced_torque(i, commanded[i]) as f32;
            f64::from(wheels[i].motor_nm_to_wheel_nm(produced))
        });
        robot.step(
            h,
            Torques {
                c_theta: 0.5 * (tau[0] + tau[1]),
                c_delta: 0.5 * (tau[0] - tau[1]),
            },
        );

        let silence = faults
            .silence
            .filter(|(_, after_s)| robot.released && robot.t >= *after_s)
            .map(|(which, _)| which);
        if let (Some(which), false) = (silence, silent) {
            silent = true;
            // The daemon took the last of these frames off the bus no earlier than this.
            tracing::warn!(
                silence = ?which,
                t_sim = robot.t,
                last_frame_ns = frames_sent_ns,
                "fault injection: frames no longer sent"
            );
        }

        // Sensors, after the step: what the robot looks like now.
        let p = robot.state;
        let wheel = [1.0, -1.0].map(|side| wheel_motion(&p, side, r, d_bar));
        let motor_turns_s =
            [0, 1].map(|i| f64::from(wheels[i].wheel_rad_s_to_motor_vel(wheel[i].1 as f32)));
        power.step(h, commanded, motor_turns_s);
        drives::update_from_power(&mut axes, &power, robot.t);
        let dist = if robot.released {
            robot.disturbance.at(robot.t)
        } else {
            [0.0; 3]
        };
        let imu_pitch = Message::ImuPitch {
            pitch_rad: noisy(0, p.theta, &mut rng),
            pitch_rate_rad_s: noisy(1, p.theta_dot, &mut rng),
        };
        let imu_yaw = Message::ImuYaw {
            yaw_rad: p.delta as f32,
            yaw_rate_rad_s: noisy(2, p.omega, &mut rng),
        };
        if !silence.is_some_and(Silence::imu) {
            to_daemon.push(step, imu_pitch.encode(), &mut rng);
            to_daemon.push(step, imu_yaw.encode(), &mut rng);
        }
        for (i, (angle, rate)) in wheel.into_iter().enumerate() {
            let m = Message::EncoderEstimates {
                node: axes[i].node,
                pos_turns: quantise(wheels[i].wheel_rad_to_motor_turns(angle as f32)),
                vel_turns_s: wheels[i].wheel_rad_s_to_motor_vel(rate as f32),
            };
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
        while let Some(frame) = to_daemon.due(step) {
            let _ = bus.send(&frame);
        }
        if !silent {
            frames_sent_ns = monotonic_ns();
        }

        let _ = truth.send_copy(TruthSample {
            seq,
            t_ns: monotonic_ns(),
            t_sim: robot.t,
            x: p.x,
            v: p.v,
            theta: p.theta,
            theta_dot: p.theta_dot,
            delta: p.delta,
            omega: p.omega,
            x_world: p.px,
            y_world: p.py,
            d: dist,
            tau_right: tau[0],
            tau_left: tau[1],
        });
        seq += 1;
        step += 1;

        next += period;
        match next.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            // Late: no catch-up burst; the plant steps by h per period regardless.
            None => next = Instant::now(),
        }
    }
    let (lowest_bus_v, peak_battery_a) = power.extremes();
    let b = power.battery();
    tracing::info!(
        steps = step,
        fallen = robot.fallen,
        soc = b.soc(),
        bus_v = b.terminal_v(),
        lowest_bus_v,
        peak_battery_a,
        "balanced-sim stopped"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivers::CanId;

    fn frame(i: u8) -> CanFrame {
        CanFrame::new_data(CanId::Standard(0x100), &[i]).unwrap()
    }

    fn impairment(
        latency_periods: u32,
        loss: f64,
        duplicate: f64,
        reorder: f64,
    ) -> crate::sim_config::SimBusConfig {
        crate::sim_config::SimBusConfig {
            latency_periods,
            loss,
            duplicate,
            reorder,
        }
    }

    #[test]
    fn the_link_duplicates_and_reorders_what_it_is_told_to() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut link = Link::new(impairment(0, 0.0, 0.2, 0.0));
        for step in 0..10_000u64 {
            link.push(step, frame(0), &mut rng);
        }
        let n = std::iter::from_fn(|| link.due(u64::MAX)).count();
        assert!((n as f64 / 10_000.0 - 1.2).abs() < 0.02, "{n} delivered");
        let mut link = Link::new(impairment(0, 0.0, 0.0, 0.3));
        for i in 0..200u64 {
            link.push(i, frame(i as u8), &mut rng);
        }
        let order: Vec<u8> = std::iter::from_fn(|| link.due(u64::MAX))
            .map(|f| f.data()[0])
            .collect();
        assert_eq!(order.len(), 200, "nothing lost");
        let swapped = order.windows(2).filter(|w| w[1] < w[0]).count();
        assert!(swapped > 20 && swapped < 100, "{swapped} inversions");
    }

    #[test]
    fn the_link_delays_by_whole_periods_in_order() {
        let mut rng = StdRng::seed_from_u64(1);
        let mut link = Link::new(impairment(3, 0.0, 0.0, 0.0));
        for step in 0..5u64 {
            link.push(step, frame(step as u8), &mut rng);
        }
        assert!(link.due(2).is_none(), "nothing before 3 periods");
        assert_eq!(link.due(3).map(|f| f.data()[0]), Some(0));
        assert!(link.due(3).is_none());
        let late: Vec<u8> = std::iter::from_fn(|| link.due(10))
            .map(|f| f.data()[0])
            .collect();
        assert_eq!(late, [1, 2, 3, 4]);
    }

    #[test]
    fn the_link_loses_the_configured_fraction() {
        let mut rng = StdRng::seed_from_u64(7);
        let mut link = Link::new(impairment(0, 0.1, 0.0, 0.0));
        for step in 0..20_000u64 {
            link.push(step, frame(0), &mut rng);
        }
        let delivered = std::iter::from_fn(|| link.due(u64::MAX)).count();
        let lost = 1.0 - delivered as f64 / 20_000.0;
        assert!((lost - 0.1).abs() < 0.01, "lost {lost}");
    }

    #[test]
    fn silence_names_its_frames() {
        assert!(Silence::Imu.imu() && !Silence::Imu.encoder(0) && !Silence::Imu.encoder(1));
        assert!(Silence::EncoderRight.encoder(0) && !Silence::EncoderRight.encoder(1));
        assert!(!Silence::EncoderLeft.encoder(0) && Silence::EncoderLeft.encoder(1));
        assert!(Silence::Encoders.encoder(0) && Silence::Encoders.encoder(1));
        assert!(!Silence::Encoders.imu());
    }

    #[test]
    fn a_held_robot_stays_put_and_a_fallen_one_lies_still() {
        let cfg = control::paper_defaults();
        let mut robot = Robot {
            model: Model::new(cfg.robot),
            state: PlantState::default(),
            released: false,
            fallen: false,
            t: 0.0,
            disturbance: Disturbance::Paper { scale: 1.0 },
            fallen_rad: 1.5,
        };
        robot.step(
            1e-3,
            Torques {
                c_theta: 1.0,
                c_delta: 0.0,
            },
        );
        assert_eq!(
            (robot.state, robot.t),
            (PlantState::default(), 0.0),
            "on its stand"
        );
        robot.released = true;
        for _ in 0..5000 {
            robot.step(1e-3, Torques::default());
        }
        assert!(robot.fallen, "no torque: it falls");
        assert_eq!(robot.state.theta.abs(), 1.5);
        assert_eq!((robot.state.theta_dot, robot.state.v), (0.0, 0.0));
    }
}
