//! What stands between the plant and the controller in an offline run: seeded Gaussian noise and
//! a latency of whole periods. The noise comes from ChaCha8, whose stream is fixed by its
//! specification, so a seed gives the same noise on every platform and version.

use control::Measurement;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use thiserror::Error;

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

#[cfg(test)]
mod tests {
    use super::*;
    use control::Pose;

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
