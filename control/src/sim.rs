//! The offline simulator core: plant and controller stepped in lock-step, deterministic.
//! The plant is integrated with RK4 at an internal step finer than the control period, the
//! torques held between control updates (zero-order hold, as a drive would). Any
//! [`TrackingLaw`] can be driven; [`Sensors`] adds measurement noise and latency between the
//! plant and the controller.

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use thiserror::Error;

use crate::controller::{Controller, Measurement};
use crate::kinematics::{pose_error, Pose};
use crate::law::TrackingLaw;
use crate::model::{Model, PlantState};
use crate::reference::Reference;

/// The disturbance D(t) added to the accelerations of (1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Disturbance {
    None,
    /// The paper's §IV: d1 = −0.2 sin 0.6t, d2 = −0.5 cos 0.8t, d3 = −0.3 sin 0.5t, times `scale`.
    Paper {
        scale: f64,
    },
    Constant([f64; 3]),
    /// Zero until `at_s`, then `d`.
    Step {
        at_s: f64,
        d: [f64; 3],
    },
}

impl Disturbance {
    pub fn at(&self, t: f64) -> [f64; 3] {
        match *self {
            Disturbance::None => [0.0; 3],
            Disturbance::Paper { scale } => [
                -0.2 * scale * (0.6 * t).sin(),
                -0.5 * scale * (0.8 * t).cos(),
                -0.3 * scale * (0.5 * t).sin(),
            ],
            Disturbance::Constant(d) => d,
            Disturbance::Step { at_s, d } => {
                if t >= at_s {
                    d
                } else {
                    [0.0; 3]
                }
            }
        }
    }
}

/// Standard deviations of white Gaussian noise added to each measured signal, and the seed of its
/// generator. The odometry pose is left exact: it is integrated from encoder counts, whose
/// quantisation error does not accumulate the way white noise on v would.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    /// σ of θ, rad.
    pub theta: f64,
    /// σ of θ̇, rad/s.
    pub theta_dot: f64,
    /// σ of v, m/s.
    pub v: f64,
    /// σ of ω, rad/s.
    pub omega: f64,
    pub seed: u64,
}

impl SensorNoise {
    /// A consumer-grade IMU and encoders read at 1 kHz: θ from a complementary filter to 0.1°
    /// (1.7 mrad), gyro rate noise 0.02 rad/s per sample (≈ 0.6 mrad/s/√Hz over a 500 Hz band),
    /// wheel speed from differenced encoder counts to 0.01 m/s, yaw rate 0.02 rad/s.
    pub const TYPICAL: SensorNoise = SensorNoise {
        theta: 1.7e-3,
        theta_dot: 0.02,
        v: 0.01,
        omega: 0.02,
        seed: 0x5eed,
    };
}

/// Most periods of measurement latency [`Sensors`] holds.
pub const MAX_LATENCY_PERIODS: usize = 7;
const RING: usize = MAX_LATENCY_PERIODS + 1;

/// Why a sensor model was refused.
#[derive(Debug, Error, PartialEq)]
pub enum SensorError {
    #[error("latency of {periods} periods exceeds the {MAX_LATENCY_PERIODS} the simulator holds")]
    Latency { periods: usize },
    #[error("noise sigma of {name} must be finite and >= 0 (got {value})")]
    Sigma { name: &'static str, value: f64 },
}

/// What stands between the plant and the controller: optional noise, then a latency of whole
/// periods — the controller sees, in period k, the (noisy) measurement taken in period k − n,
/// as when the sensor frames of a bus cycle arrive n cycles late; the torques it computes act
/// at once. Before n periods have passed it sees the first measurement (the robot at rest).
#[derive(Debug, Clone)]
pub struct Sensors {
    noise: Option<SensorNoise>,
    rng: ChaCha8Rng,
    latency: usize,
    /// The last `RING` measurements, a fixed-size ring (no allocation per period).
    ring: [Measurement; RING],
    taken: usize,
}

impl Sensors {
    /// Exact, immediate measurements.
    pub fn perfect() -> Self {
        Self {
            noise: None,
            rng: ChaCha8Rng::seed_from_u64(0),
            latency: 0,
            ring: [Measurement::default(); RING],
            taken: 0,
        }
    }

    pub fn new(noise: Option<SensorNoise>, latency_periods: usize) -> Result<Self, SensorError> {
        if latency_periods > MAX_LATENCY_PERIODS {
            return Err(SensorError::Latency {
                periods: latency_periods,
            });
        }
        if let Some(n) = noise {
            for (name, value) in [
                ("theta", n.theta),
                ("theta_dot", n.theta_dot),
                ("v", n.v),
                ("omega", n.omega),
            ] {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(SensorError::Sigma { name, value });
                }
            }
        }
        Ok(Self {
            noise,
            rng: ChaCha8Rng::seed_from_u64(noise.map_or(0, |n| n.seed)),
            latency: latency_periods,
            ..Self::perfect()
        })
    }

    /// The measurement the controller sees this period, given the true one.
    pub fn sense(&mut self, truth: Measurement) -> Measurement {
        let mut m = truth;
        if let Some(n) = self.noise {
            // A fixed order of draws, so a seed gives one noise sequence whatever the controller.
            let mut draw = |sigma: f64| -> f64 {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                sigma * z
            };
            m.theta += draw(n.theta);
            m.theta_dot += draw(n.theta_dot);
            m.v += draw(n.v);
            m.omega += draw(n.omega);
        }
        if self.latency == 0 {
            return m;
        }
        if self.taken == 0 {
            self.ring = [m; RING];
        }
        let k = self.taken % RING;
        self.ring[k] = m;
        self.taken += 1;
        self.ring[(k + RING - self.latency) % RING]
    }
}

/// One control period of a run; the columns of `trace.csv`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TraceRow {
    pub t: f64,
    /// True state; the pose errors are those of the true pose, not of what the controller saw.
    pub x_world: f64,
    pub y_world: f64,
    pub delta: f64,
    pub x_ref: f64,
    pub y_ref: f64,
    pub delta_ref: f64,
    pub x_e: f64,
    pub y_e: f64,
    pub delta_e: f64,
    pub v: f64,
    pub theta: f64,
    pub theta_dot: f64,
    pub omega: f64,
    pub v_c: f64,
    pub omega_c: f64,
    pub c_theta: f64,
    pub c_delta: f64,
    pub tau_right: f64,
    pub tau_left: f64,
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
    pub d1_hat: f64,
    pub d2_hat: f64,
    pub d3_hat: f64,
}

/// Summary of a run; the contents of `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub fell: bool,
    pub fell_at_s: Option<f64>,
    pub max_abs_theta: f64,
    pub x_e_rms_last10: f64,
    pub y_e_rms_last10: f64,
    pub delta_e_rms_last10: f64,
    pub x_e_final: f64,
    pub y_e_final: f64,
    pub delta_e_final: f64,
    pub d_err_max_last10: [f64; 3],
    pub c_theta_max: f64,
    pub c_delta_max: f64,
    pub chattering_index: f64,
    /// Largest |τ| either wheel was sent, N·m.
    pub tau_wheel_max: f64,
}

/// Largest plant integration step, s: a quarter of the 1 kHz period.
pub const MAX_PLANT_STEP_S: f64 = 2.5e-4;

/// Plant and controller in lock-step.
#[derive(Debug, Clone)]
pub struct OfflineSim<C = Controller> {
    plant: Model,
    controller: C,
    reference: Reference,
    disturbance: Disturbance,
    tilt_limit: f64,
    state: PlantState,
    t: f64,
    substeps: usize,
    fell_at: Option<f64>,
    sensors: Sensors,
}

impl<C: TrackingLaw> OfflineSim<C> {
    /// The robot starts at the origin, at rest, upright (paper §IV). Sensors are perfect.
    pub fn new(
        plant: Model,
        controller: C,
        reference: Reference,
        disturbance: Disturbance,
        tilt_limit: f64,
    ) -> Self {
        let substeps = ((controller.period() / MAX_PLANT_STEP_S).ceil() as usize).max(2);
        Self {
            plant,
            controller,
            reference,
            disturbance,
            tilt_limit,
            state: PlantState::default(),
            t: 0.0,
            substeps,
            fell_at: None,
            sensors: Sensors::perfect(),
        }
    }

    /// Replaces the perfect sensors.
    pub fn with_sensors(mut self, sensors: Sensors) -> Self {
        self.sensors = sensors;
        self
    }

    pub fn state(&self) -> &PlantState {
        &self.state
    }

    pub fn fell_at(&self) -> Option<f64> {
        self.fell_at
    }

    /// The true state as the controller's measurement would be with perfect sensors.
    fn measure(&self) -> Measurement {
        let s = &self.state;
        Measurement {
            pose: Pose {
                x: s.px,
                y: s.py,
                delta: s.delta,
            },
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
        }
    }

    /// One control period: measure, control, then integrate the plant over the period.
    /// Returns the row of this period, or `None` once the robot has fallen.
    pub fn step(&mut self) -> Option<TraceRow> {
        if self.fell_at.is_some() {
            return None;
        }
        let truth = self.measure();
        let m = self.sensors.sense(truth);
        let r = self.reference.sample();
        let out = self.controller.step(&m, &r);
        let d = self.disturbance.at(self.t);
        let s = self.state;
        let error = pose_error(truth.pose, r.pose);
        let row = TraceRow {
            t: self.t,
            x_world: s.px,
            y_world: s.py,
            delta: s.delta,
            x_ref: r.pose.x,
            y_ref: r.pose.y,
            delta_ref: r.pose.delta,
            x_e: error.x_e,
            y_e: error.y_e,
            delta_e: error.delta_e,
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
            v_c: out.command.v_c,
            omega_c: out.command.omega_c,
            c_theta: out.applied.c_theta,
            c_delta: out.applied.c_delta,
            tau_right: out.wheels.right,
            tau_left: out.wheels.left,
            d1: d[0],
            d2: d[1],
            d3: d[2],
            d1_hat: out.estimate.d_hat[0],
            d2_hat: out.estimate.d_hat[1],
            d3_hat: out.estimate.d_hat[2],
        };

        let h = self.controller.period();
        let hs = h / self.substeps as f64;
        let dist = self.disturbance;
        for j in 0..self.substeps {
            let t = self.t + j as f64 * hs;
            self.state = self
                .plant
                .rk4_step(&self.state, t, hs, out.applied, |t| dist.at(t));
        }
        self.reference.advance(h);
        self.t += h;
        if !self.state.is_finite() || self.state.theta.abs() > self.tilt_limit {
            self.fell_at = Some(self.t);
        }
        Some(row)
    }

    /// Runs for `duration` seconds (or until the robot falls), handing each row to `sink`.
    pub fn run(&mut self, duration: f64, mut sink: impl FnMut(&TraceRow)) {
        let n = (duration / self.controller.period()).round() as u64;
        for _ in 0..n {
            match self.step() {
                Some(row) => sink(&row),
                None => break,
            }
        }
    }
}

/// A run with the plant and the controller both built from `cfg`, the robot starting at the
/// origin at rest: its rows (one per period, until it falls) and its metrics.
pub fn simulate(
    cfg: &crate::config::ControlConfig,
    reference: Reference,
    disturbance: Disturbance,
    seconds: f64,
) -> (Vec<TraceRow>, Metrics) {
    let sim = OfflineSim::new(
        Model::new(cfg.robot),
        Controller::from_config(cfg),
        reference,
        disturbance,
        cfg.limits.tilt_rad,
    );
    run_to_end(sim, seconds)
}

/// Runs `sim` for `seconds` (or until the robot falls): its rows and its metrics.
pub fn run_to_end<C: TrackingLaw>(
    mut sim: OfflineSim<C>,
    seconds: f64,
) -> (Vec<TraceRow>, Metrics) {
    let n = (seconds / sim.controller.period()).round() as usize;
    let mut rows = Vec::with_capacity(n);
    sim.run(seconds, |row| rows.push(*row));
    let metrics = Metrics::from_rows(&rows, sim.fell_at());
    (rows, metrics)
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

impl Metrics {
    /// Metrics of a run from its rows; "last 10 s" is the last 10 s that were run.
    pub fn from_rows(rows: &[TraceRow], fell_at: Option<f64>) -> Self {
        let t_end = rows.last().map_or(0.0, |r| r.t);
        let last10 = || rows.iter().filter(move |r| r.t >= t_end - 10.0);
        let max_abs =
            |f: fn(&TraceRow) -> f64| rows.iter().map(f).map(f64::abs).fold(0.0, f64::max);
        let mut d_err = [0.0f64; 3];
        for r in last10() {
            d_err[0] = d_err[0].max((r.d1 - r.d1_hat).abs());
            d_err[1] = d_err[1].max((r.d2 - r.d2_hat).abs());
            d_err[2] = d_err[2].max((r.d3 - r.d3_hat).abs());
        }
        let chattering_index = if rows.len() > 1 {
            rows.windows(2)
                .map(|w| (w[1].c_theta - w[0].c_theta).abs())
                .sum::<f64>()
                / (rows.len() - 1) as f64
        } else {
            0.0
        };
        let last = rows.last().copied().unwrap_or_default();
        Self {
            fell: fell_at.is_some(),
            fell_at_s: fell_at,
            max_abs_theta: max_abs(|r| r.theta),
            x_e_rms_last10: rms(last10().map(|r| r.x_e)),
            y_e_rms_last10: rms(last10().map(|r| r.y_e)),
            delta_e_rms_last10: rms(last10().map(|r| r.delta_e)),
            x_e_final: last.x_e,
            y_e_final: last.y_e,
            delta_e_final: last.delta_e,
            d_err_max_last10: d_err,
            c_theta_max: max_abs(|r| r.c_theta),
            c_delta_max: max_abs(|r| r.c_delta),
            chattering_index,
            tau_wheel_max: max_abs(|r| r.tau_right).max(max_abs(|r| r.tau_left)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn speed(v: f64) -> Measurement {
        Measurement {
            v,
            ..Measurement::default()
        }
    }

    #[test]
    fn latency_delays_by_whole_periods_and_starts_from_the_first_measurement() {
        for latency in [0, 1, 2, MAX_LATENCY_PERIODS] {
            let mut sensors = Sensors::new(None, latency).unwrap();
            for k in 0..40usize {
                let seen = sensors.sense(speed(k as f64)).v;
                assert_eq!(seen, k.saturating_sub(latency) as f64, "latency {latency}");
            }
        }
        assert_eq!(
            Sensors::new(None, MAX_LATENCY_PERIODS + 1).unwrap_err(),
            SensorError::Latency {
                periods: MAX_LATENCY_PERIODS + 1
            }
        );
    }

    #[test]
    fn noise_has_its_sigma_and_its_seed_fixes_it() {
        let noise = SensorNoise::TYPICAL;
        let mut a = Sensors::new(Some(noise), 0).unwrap();
        let n = 50_000;
        let samples: Vec<Measurement> = (0..n).map(|_| a.sense(speed(0.3))).collect();
        let stats = |f: fn(&Measurement) -> f64| {
            let mean = samples.iter().map(f).sum::<f64>() / n as f64;
            let var = samples.iter().map(|m| (f(m) - mean).powi(2)).sum::<f64>() / n as f64;
            (mean, var.sqrt())
        };
        for (name, f, sigma, truth) in [
            (
                "theta",
                (|m: &Measurement| m.theta) as fn(&Measurement) -> f64,
                noise.theta,
                0.0,
            ),
            ("theta_dot", |m| m.theta_dot, noise.theta_dot, 0.0),
            ("v", |m| m.v, noise.v, 0.3),
            ("omega", |m| m.omega, noise.omega, 0.0),
        ] {
            let (mean, sd) = stats(f);
            assert!(
                (sd - sigma).abs() < 0.02 * sigma,
                "{name}: σ {sd} vs {sigma}"
            );
            assert!((mean - truth).abs() < 0.02 * sigma, "{name}: mean {mean}");
        }
        assert_eq!(samples[0].pose, Pose::default(), "the pose is left exact");

        let mut b = Sensors::new(Some(noise), 0).unwrap();
        assert!(samples.iter().take(100).all(|m| *m == b.sense(speed(0.3))));
        let mut c = Sensors::new(Some(SensorNoise { seed: 7, ..noise }), 0).unwrap();
        assert_ne!(samples[0], c.sense(speed(0.3)));

        let bad = SensorNoise {
            omega: -0.1,
            ..noise
        };
        assert_eq!(
            Sensors::new(Some(bad), 0).unwrap_err(),
            SensorError::Sigma {
                name: "omega",
                value: -0.1
            }
        );
    }
}
