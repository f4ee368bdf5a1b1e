//! The daemon's samples as ROS 2 messages: pure functions of a sample, the configuration and a
//! stamp. Frames and signs follow REP 103/105: x forward, y left, z up; `odom` → `base_link`;
//! positive pitch about +y is the body leaning forward (the daemon's θ > 0).

use ipc_types::payloads::{
    histogram_quantile_ns, Cause, EventSample, HealthLevel, HealthSample, LoopStatsSample, Mode,
    StateSample,
};

use crate::config::BridgeConfig;
use crate::msg::*;

/// The ROS stamp of a CLOCK_MONOTONIC instant: ROS time is the system's real time, so the
/// sample's age on the monotonic clock is taken off the real time now.
#[derive(Debug, Clone, Copy)]
pub struct Stamper {
    pub mono_now_ns: u64,
    pub real_now_ns: i128,
}

impl Stamper {
    pub fn stamp(&self, t_mono_ns: u64) -> Time {
        let age = self.mono_now_ns as i128 - t_mono_ns as i128;
        Time::from_ns(self.real_now_ns - age)
    }
}

/// The robot's wheels, from the daemon's own robot parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Wheel radius r, m.
    pub wheel_radius: f64,
    /// Distance between the wheels d̄, m.
    pub track: f64,
}

impl Geometry {
    /// Wheel angular velocities (left, right), rad/s, of a body velocity (v, ω).
    pub fn wheel_rates(&self, v: f64, omega: f64) -> [f64; 2] {
        let half = self.track / 2.0;
        [
            (v - omega * half) / self.wheel_radius,
            (v + omega * half) / self.wheel_radius,
        ]
    }
}

fn diagonal6(d: [f64; 6]) -> [f64; 36] {
    let mut m = [0.0; 36];
    for (i, v) in d.into_iter().enumerate() {
        m[i * 6 + i] = v;
    }
    m
}

fn diagonal3(d: [f64; 3]) -> [f64; 9] {
    let mut m = [0.0; 9];
    for (i, v) in d.into_iter().enumerate() {
        m[i * 3 + i] = v;
    }
    m
}

/// nav_msgs/Odometry: the daemon's odometry pose (x, y, δ) in `odom` and its measured (v, ω)
/// in `base_link`.
pub fn odometry(st: &StateSample, config: &BridgeConfig, stamp: Time) -> Odometry {
    let c = &config.covariance;
    Odometry {
        header: Header {
            stamp,
            frame_id: config.frames.odom.clone(),
        },
        child_frame_id: config.frames.base.clone(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: st.x_world,
                    y: st.y_world,
                    z: 0.0,
                },
                orientation: Quaternion::from_yaw(st.delta),
            },
            covariance: diagonal6([
                c.position_m2,
                c.position_m2,
                c.unobserved,
                c.unobserved,
                c.unobserved,
                c.yaw_rad2,
            ]),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: st.v,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: st.omega,
                },
            },
            covariance: diagonal6([
                c.linear_velocity_m2_s2,
                c.linear_velocity_m2_s2,
                c.unobserved,
                c.unobserved,
                c.unobserved,
                c.yaw_rate_rad2_s2,
            ]),
        },
    }
}

/// tf2_msgs/TFMessage with the one transform odom → base_link of the same pose.
pub fn transform(st: &StateSample, config: &BridgeConfig, stamp: Time) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp,
                frame_id: config.frames.odom.clone(),
            },
            child_frame_id: config.frames.base.clone(),
            transform: Transform {
                translation: Vector3 {
                    x: st.x_world,
                    y: st.y_world,
                    z: 0.0,
                },
                rotation: Quaternion::from_yaw(st.delta),
            },
        }],
    }
}

/// sensor_msgs/Imu: the pitch rate θ̇ about y and the yaw rate ω about z. No orientation
/// (`orientation_covariance[0] = -1`: the pitch alone is not one, and the yaw is odometry's, not
/// the IMU's) and no acceleration (`linear_acceleration_covariance[0] = -1`); the roll rate is
/// not measured (its variance is `covariance.unobserved`).
pub fn imu(st: &StateSample, config: &BridgeConfig, stamp: Time) -> Imu {
    let c = &config.covariance;
    let mut none = [0.0; 9];
    none[0] = -1.0;
    Imu {
        header: Header {
            stamp,
            frame_id: config.frames.imu.clone(),
        },
        orientation: Quaternion::from_yaw(0.0),
        orientation_covariance: none,
        angular_velocity: Vector3 {
            x: 0.0,
            y: st.theta_dot,
            z: st.omega,
        },
        angular_velocity_covariance: diagonal3([c.unobserved, c.gyro_rad2_s2, c.gyro_rad2_s2]),
        linear_acceleration: Vector3::default(),
        linear_acceleration_covariance: none,
    }
}

/// sensor_msgs/BatteryState: voltage, current (negative while discharging, as the message
/// defines it), the charge estimate 0–1; NaN for what is not measured.
pub fn battery(h: &HealthSample, stamp: Time) -> BatteryState {
    let level = HealthLevel::try_from(h.battery_level).ok();
    let nan = f32::NAN;
    BatteryState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        voltage: h.battery_v,
        temperature: nan,
        current: -h.battery_current_a,
        charge: nan,
        capacity: nan,
        design_capacity: nan,
        percentage: if h.soc.is_finite() {
            h.soc.clamp(0.0, 1.0)
        } else {
            nan
        },
        power_supply_status: if h.battery_current_a > 0.05 {
            power_supply_status::DISCHARGING
        } else {
            power_supply_status::UNKNOWN
        },
        power_supply_health: match level {
            Some(HealthLevel::Ok | HealthLevel::Warn) => power_supply_health::GOOD,
            Some(HealthLevel::Stop) => power_supply_health::DEAD,
            _ => power_supply_health::UNKNOWN,
        },
        power_supply_technology: 0,
        present: true,
        cell_voltage: Vec::new(),
        cell_temperature: Vec::new(),
        location: String::new(),
        serial_number: String::new(),
    }
}

/// The wheel angles, integrated from every state sample's (v, ω) (the daemon publishes rates,
/// not encoder angles): continuous, starting at 0 when the bridge starts.
#[derive(Debug, Clone, Default)]
pub struct WheelAngles {
    angles: [f64; 2],
    last: Option<(u64, [f64; 2])>,
}

impl WheelAngles {
    /// Takes one state sample (in order of `t_ns`); returns the rates it gave.
    pub fn update(&mut self, st: &StateSample, geometry: &Geometry) -> [f64; 2] {
        let rates = geometry.wheel_rates(st.v, st.omega);
        if let Some((t, previous)) = self.last {
            // A gap (a restart, a stall) is not integrated across: at most 50 ms.
            let dt = (st.t_ns.saturating_sub(t) as f64 * 1e-9).min(0.05);
            for i in 0..2 {
                let step = 0.5 * (rates[i] + previous[i]) * dt;
                if step.is_finite() {
                    self.angles[i] += step;
                }
            }
        }
        self.last = Some((st.t_ns, rates));
        rates
    }

    pub fn joint_state(&self, config: &BridgeConfig, stamp: Time) -> JointState {
        let rates = self.last.map_or([0.0; 2], |(_, r)| r);
        JointState {
            header: Header {
                stamp,
                frame_id: String::new(),
            },
            name: vec![config.joints.left.clone(), config.joints.right.clone()],
            position: self.angles.to_vec(),
            velocity: rates.to_vec(),
            effort: Vec::new(),
        }
    }
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.to_string(),
        value: value.to_string(),
    }
}

fn mode_name(code: u8) -> String {
    Mode::try_from(code).map_or_else(|e| e.to_string(), |m| m.name().to_string())
}

fn cause_name(code: u8) -> String {
    Cause::try_from(code).map_or_else(|e| e.to_string(), |c| c.name().to_string())
}

/// What the diagnostics are made of: the newest sample of each service, `None` when it has
/// not arrived or is older than the bridge's staleness limit.
#[derive(Debug, Default, Clone, Copy)]
pub struct Latest<'a> {
    pub state: Option<&'a StateSample>,
    pub loop_stats: Option<&'a LoopStatsSample>,
    pub health: Option<&'a HealthSample>,
    pub last_fault: Option<&'a EventSample>,
}

fn quantile_us(h: &ipc_types::payloads::LatencySummary, q: f64) -> String {
    histogram_quantile_ns(&h.histogram, h.max_ns, q)
        .map_or_else(|| "n/a".into(), |ns| format!("{:.1}", ns as f64 * 1e-3))
}

/// diagnostic_msgs/DiagnosticArray: the daemon's mode and last fault, the health levels, the
/// loop's statistics; STALE where the daemon's samples do not arrive.
pub fn diagnostics(latest: &Latest, node: &str, stamp: Time) -> DiagnosticArray {
    let name = |part: &str| format!("{node}: {part}");
    let stale = |part: &str, what: &str| DiagnosticStatus {
        level: level::STALE,
        name: name(part),
        message: format!("no {what} from the daemon"),
        hardware_id: node.to_string(),
        values: Vec::new(),
    };
    let mut status = Vec::with_capacity(3);
    status.push(match latest.state {
        Some(st) => {
            let mode = Mode::try_from(st.mode).ok();
            let mut values = vec![
                kv("mode", mode_name(st.mode)),
                kv("cause", cause_name(st.cause)),
                kv("v_m_s", format!("{:.3}", st.v)),
                kv("omega_rad_s", format!("{:.3}", st.omega)),
                kv("pitch_rad", format!("{:.4}", st.theta)),
                kv(
                    "lease_age_ms",
                    if st.lease_age_us == ipc_types::NO_VELOCITY_COMMAND {
                        "none".to_string()
                    } else {
                        format!("{:.0}", st.lease_age_us as f64 * 1e-3)
                    },
                ),
            ];
            if let Some(f) = latest.last_fault {
                values.push(kv(
                    "last_fault",
                    format!("{}: {}", cause_name(f.cause), f.detail.as_str()),
                ));
            }
            DiagnosticStatus {
                level: match mode {
                    Some(Mode::Running | Mode::Arming | Mode::Init | Mode::Disarmed) => level::OK,
                    Some(Mode::Stopping) => level::WARN,
                    _ => level::ERROR,
                },
                name: name("controller"),
                message: match mode {
                    Some(Mode::Fault) => format!("Fault: {}", cause_name(st.cause)),
                    _ => mode_name(st.mode),
                },
                hardware_id: node.to_string(),
                values,
            }
        }
        None => stale("controller", "state"),
    });
    status.push(match latest.health {
        Some(h) => {
            let overall = HealthLevel::try_from(h.level).ok();
            let level_name = |c: u8| {
                HealthLevel::try_from(c).map_or_else(|e| e.to_string(), |l| l.name().to_string())
            };
            DiagnosticStatus {
                level: match overall {
                    Some(HealthLevel::Ok) => level::OK,
                    Some(HealthLevel::Warn) => level::WARN,
                    _ => level::ERROR,
                },
                name: name("health"),
                message: level_name(h.level),
                hardware_id: node.to_string(),
                values: vec![
                    kv("battery", level_name(h.battery_level)),
                    kv("thermal", level_name(h.thermal_level)),
                    kv("battery_v", format!("{:.2}", h.battery_v)),
                    kv("battery_current_a", format!("{:.2}", h.battery_current_a)),
                    kv("soc", format!("{:.2}", h.soc)),
                    kv("right_motor_c", format!("{:.1}", h.drives[0].motor_temp_c)),
                    kv("left_motor_c", format!("{:.1}", h.drives[1].motor_temp_c)),
                ],
            }
        }
        None => stale("health", "health"),
    });
    status.push(match latest.loop_stats {
        Some(ls) => DiagnosticStatus {
            level: if ls.overruns > 0 || ls.decode_errors > 0 {
                level::WARN
            } else {
                level::OK
            },
            name: name("control loop"),
            message: format!("{} cycles, {} overruns", ls.cycles, ls.overruns),
            hardware_id: node.to_string(),
            values: vec![
                kv("cycles", ls.cycles),
                kv("overruns", ls.overruns),
                kv("wakeup_p50_us", quantile_us(&ls.wakeup, 0.5)),
                kv("wakeup_p99_us", quantile_us(&ls.wakeup, 0.99)),
                kv("compute_p50_us", quantile_us(&ls.compute, 0.5)),
                kv("compute_p99_us", quantile_us(&ls.compute, 0.99)),
                kv("sense_to_act_p99_us", quantile_us(&ls.sense_to_act, 0.99)),
                kv("frames_in", ls.frames_in),
                kv("frames_out", ls.frames_out),
                kv("bus_errors", ls.bus_errors),
                kv("decode_errors", ls.decode_errors),
                kv("stale_events", ls.stale_events),
            ],
        },
        None => stale("control loop", "loop statistics"),
    });
    DiagnosticArray {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        status,
    }
}
