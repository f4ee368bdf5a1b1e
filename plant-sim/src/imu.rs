//! The emulated IMU: the body's pitch and yaw as the mounted sensor reports them, with its
//! noise, bias and mounting orientation.

use drivers::Message;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::sim_config::SensorConfig;

/// The IMU of `[sensors]`.
#[derive(Debug, Clone)]
pub struct Imu {
    /// White noise on pitch, pitch rate, yaw rate (None: exact).
    noise: [Option<Normal<f64>>; 3],
    bias: [f64; 3],
    pitch_sign: f64,
    yaw_sign: f64,
}

impl Imu {
    pub fn new(s: &SensorConfig) -> Self {
        Self {
            noise: s
                .imu_noise_std
                .map(|std| (std > 0.0).then(|| Normal::new(0.0, std).ok()).flatten()),
            bias: s.imu_bias,
            pitch_sign: f64::from(s.imu_pitch_sign),
            yaw_sign: f64::from(s.imu_yaw_sign),
        }
    }

    /// The sensor's reading of channel `i`: the mounting sign acts on the body's motion, the
    /// bias and noise are the sensor's own, so they are added after it.
    fn read(&self, i: usize, sign: f64, value: f64, rng: &mut StdRng) -> f32 {
        let n = self.noise[i].map_or(0.0, |n| n.sample(rng));
        (sign * value + self.bias[i] + n) as f32
    }

    /// The ImuPitch and ImuYaw frames for the body's pitch θ, θ̇ and yaw δ, ω. The noise is
    /// drawn in the order pitch, pitch rate, yaw rate (a seeded run repeats).
    pub fn frames(
        &self,
        [theta, theta_dot]: [f64; 2],
        [delta, omega]: [f64; 2],
        rng: &mut StdRng,
    ) -> [Message; 2] {
        let pitch_rad = self.read(0, self.pitch_sign, theta, rng);
        let pitch_rate_rad_s = self.read(1, self.pitch_sign, theta_dot, rng);
        let yaw_rate_rad_s = self.read(2, self.yaw_sign, omega, rng);
        [
            Message::ImuPitch {
                pitch_rad,
                pitch_rate_rad_s,
            },
            Message::ImuYaw {
                yaw_rad: (self.yaw_sign * delta) as f32,
                yaw_rate_rad_s,
            },
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn sensors(pitch_sign: i8, yaw_sign: i8) -> SensorConfig {
        SensorConfig {
            imu_noise_std: [0.0; 3],
            imu_bias: [0.01, 0.0, 0.0],
            encoder_counts_per_turn: 0,
            seed: 1,
            imu_pitch_sign: pitch_sign,
            imu_yaw_sign: yaw_sign,
        }
    }

    fn read(imu: &Imu) -> [f32; 4] {
        let mut rng = StdRng::seed_from_u64(1);
        match imu.frames([0.1, 0.5], [0.3, -0.2], &mut rng) {
            [Message::ImuPitch {
                pitch_rad,
                pitch_rate_rad_s,
            }, Message::ImuYaw {
                yaw_rad,
                yaw_rate_rad_s,
            }] => [pitch_rad, pitch_rate_rad_s, yaw_rad, yaw_rate_rad_s],
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_imu_mounted_the_other_way_round_negates_its_axis_and_keeps_its_bias() {
        let close = |got: [f32; 4], want: [f64; 4]| {
            let ok = got
                .iter()
                .zip(want)
                .all(|(g, w)| (f64::from(*g) - w).abs() < 1e-6);
            assert!(ok, "{got:?} against {want:?}");
        };
        close(read(&Imu::new(&sensors(1, 1))), [0.11, 0.5, 0.3, -0.2]);
        // Pitch and pitch rate negated; the bias is the sensor's own.
        close(read(&Imu::new(&sensors(-1, 1))), [-0.09, -0.5, 0.3, -0.2]);
        close(read(&Imu::new(&sensors(1, -1))), [0.11, 0.5, -0.3, 0.2]);
    }
}
