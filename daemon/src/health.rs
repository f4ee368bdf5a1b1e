//! Drive and battery health (docs/reliability.md, "Drive and battery health"): what the drives
//! report besides encoders and heartbeats, judged once per period by a pure machine on injected
//! time, like [`crate::safety`]. A balancer that goes idle falls, so the protections escalate:
//! warn; derate a hot wheel's torque; stop tracking and keep balancing ([`HealthLevel::Limp`]);
//! and, for a battery about to trip the drives, a controlled stop before idling
//! ([`HealthLevel::Stop`]). A motor that does not produce the torque it is told to is a fault.
//!
//! The loop copies each telemetry frame into [`DriveTelemetry`] as it takes it off the bus; the
//! judgement is a handful of comparisons, made in the period the frame arrives, so a threshold
//! crossed at the drive is acted on within one telemetry period and one control period.

mod judge;

use core::fmt::Write;

use drivers::Message;
use ipc_types::{Cause, HealthLevel, Text};
use settings::daemon::HealthConfig;

pub use judge::{level_with_hysteresis, Stamped, Telemetry};

/// The thresholds of `[health]`, in the units the machine uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthLimits {
    /// The rate the drives are set to send telemetry at, ns.
    pub telemetry_period_ns: u64,
    /// A message older than this is stale: three telemetry periods.
    pub stale_ns: u64,
    pub publish_every_ns: u64,
    pub cells: f64,
    pub internal_resistance_ohm: f64,
    pub filter_s: f64,
    /// Per cell, V: warn, limp, stop, hysteresis.
    pub cell_v: [f64; 3],
    pub cell_hysteresis_v: f64,
    /// (warn, max) °C for the FET and the motor.
    pub fet_c: (f64, f64),
    pub motor_c: (f64, f64),
    pub derate_floor: f64,
    pub temperature_hysteresis_c: f64,
    pub stall_torque_nm: f64,
    pub stall_iq_a: f64,
    pub stall_relative: f64,
    pub stall_ns: u64,
    pub stop_timeout_ns: u64,
}

fn ns(ms: f64) -> u64 {
    (ms * 1e6) as u64
}

impl HealthLimits {
    pub fn from_config(h: &HealthConfig) -> Self {
        let (b, t, s) = (&h.battery, &h.temperature, &h.stall);
        Self {
            telemetry_period_ns: ns(h.telemetry_period_ms),
            stale_ns: 3 * ns(h.telemetry_period_ms),
            publish_every_ns: ns(h.publish_interval_ms),
            cells: b.cells as f64,
            internal_resistance_ohm: b.internal_resistance_ohm,
            filter_s: b.filter_ms * 1e-3,
            cell_v: [b.cell_warn_v, b.cell_limp_v, b.cell_stop_v],
            cell_hysteresis_v: b.cell_hysteresis_v,
            fet_c: (t.fet_warn_c, t.fet_max_c),
            motor_c: (t.motor_warn_c, t.motor_max_c),
            derate_floor: t.derate_floor,
            temperature_hysteresis_c: t.hysteresis_c,
            stall_torque_nm: s.torque_tolerance_nm,
            stall_iq_a: s.iq_tolerance_a,
            stall_relative: s.relative_tolerance,
            stall_ns: ns(s.duration_ms),
            stop_timeout_ns: ns(h.stop_timeout_ms),
        }
    }
}

/// What one drive last reported, copied from its frames by the loop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DriveTelemetry {
    /// In [`Telemetry::ALL`] order: (bus voltage, current), (FET, motor °C), (Iq set-point,
    /// measured), (torque target, estimate).
    pub readings: [Option<Stamped>; 4],
    /// Firmware major, minor, revision, unreleased (Get_Version).
    pub fw: Option<[u8; 4]>,
    /// The torque set-point this daemon sent last, motor N·m.
    pub torque_command_nm: f32,
}

impl DriveTelemetry {
    /// Keeps `m` if it is one of the drive's telemetry answers; returns whether it was.
    pub fn take(&mut self, m: &Message, now_ns: u64) -> bool {
        let (kind, values) = match *m {
            Message::BusVoltageCurrent {
                voltage_v,
                current_a,
                ..
            } => (Telemetry::Bus, [voltage_v, current_a]),
            Message::Temperature { fet_c, motor_c, .. } => {
                (Telemetry::Temperature, [fet_c, motor_c])
            }
            Message::Iq {
                setpoint_a,
                measured_a,
                ..
            } => (Telemetry::Iq, [setpoint_a, measured_a]),
            Message::Torques {
                target_nm,
                estimate_nm,
                ..
            } => (Telemetry::Torques, [target_nm, estimate_nm]),
            Message::Version { fw, .. } => {
                self.fw = Some(fw);
                return true;
            }
            _ => return false,
        };
        self.readings[kind as usize] = Some(Stamped {
            at_ns: now_ns,
            values,
        });
        true
    }

    /// The reading of `kind`, if one arrived.
    pub fn get(&self, kind: Telemetry) -> Option<Stamped> {
        self.readings[kind as usize]
    }
}

/// Why an arm must be refused now, as figures: the sentence is written only when an arm is
/// actually refused, not in every period the refusal stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmRefusal {
    /// The filtered cell voltage is at or below the limp level.
    LowBattery {
        cell_v: f64,
        limp_v: f64,
        hysteresis_v: f64,
    },
    /// This drive (0 right, 1 left) is over its maximum temperature.
    OverTemperature { drive: usize },
}

impl ArmRefusal {
    pub fn cause(&self) -> Cause {
        match self {
            ArmRefusal::LowBattery { .. } => Cause::LowBattery,
            ArmRefusal::OverTemperature { .. } => Cause::OverTemperature,
        }
    }

    /// The refusal as the operator reads it.
    pub fn describe(&self) -> Text {
        let mut t = Text::empty();
        let _ = match *self {
            ArmRefusal::LowBattery {
                cell_v,
                limp_v,
                hysteresis_v,
            } => write!(
                t,
                "arm refused: battery {cell_v:.3} V/cell, below {limp_v:.2} V/cell until it recovers by {hysteresis_v:.2}"
            ),
            ArmRefusal::OverTemperature { drive } => write!(
                t,
                "arm refused: {} drive over its maximum temperature",
                NAMES[drive]
            ),
        };
        t
    }
}

/// What the health machine lets the safety machine know in a period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthGate {
    /// Why an arm must be refused now (a measured battery or temperature past its limit).
    pub arm_refusal: Option<ArmRefusal>,
    /// Arming may complete: every telemetry message fresh and nothing past its limit.
    pub ready: bool,
    /// Stop now: a stalled motor, or the end of a controlled stop.
    pub fault: Option<(Cause, Text)>,
}

impl Default for HealthGate {
    /// Nothing to object to: what a loop without health judgement would see.
    fn default() -> Self {
        Self {
            arm_refusal: None,
            ready: true,
            fault: None,
        }
    }
}

/// What the loop must do about health this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthDecision {
    pub level: HealthLevel,
    /// Bring the reference to rest and refuse velocity commands.
    pub stop_tracking: bool,
    /// Why tracking stopped, while it is.
    pub tracking_blocked: Option<Cause>,
    /// Each wheel's share of the torque limit (right, left).
    pub torque_scale: [f64; 2],
    pub gate: HealthGate,
    /// A change worth an event, with its figure.
    pub event: Option<(Cause, Text)>,
}

/// The machine.
#[derive(Debug, Clone)]
pub struct Health {
    limits: HealthLimits,
    /// Filtered bus voltage per cell, V, when it was last updated, and each drive's bus
    /// reading last folded in.
    cell_v: Option<f64>,
    /// The newest reading per cell, unfiltered, V.
    raw_cell_v: Option<f64>,
    filtered_at_ns: u64,
    bus_at_ns: [Option<u64>; 2],
    battery_current_a: f64,
    soc: f64,
    battery: HealthLevel,
    thermal: [HealthLevel; 2],
    derate: [f64; 2],
    /// Since when each drive's (torque, Iq) pair has disagreed, and the reading last judged.
    stall_since: [[Option<u64>; 2]; 2],
    stall_judged_ns: [[Option<u64>; 2]; 2],
    /// A message stale in the period, as (drive, kind, age).
    stale: Option<(usize, Telemetry, u64)>,
    /// The levels last told in an event: battery, right and left thermal, telemetry.
    told: [HealthLevel; 4],
    stop_started_ns: Option<u64>,
}

const NAMES: [&str; 2] = ["right", "left"];

impl Health {
    pub fn new(limits: HealthLimits) -> Self {
        Self {
            limits,
            cell_v: None,
            raw_cell_v: None,
            filtered_at_ns: 0,
            bus_at_ns: [None; 2],
            battery_current_a: 0.0,
            soc: 0.0,
            battery: HealthLevel::Ok,
            thermal: [HealthLevel::Ok; 2],
            derate: [1.0; 2],
            stall_since: [[None; 2]; 2],
            stall_judged_ns: [[None; 2]; 2],
            stale: None,
            told: [HealthLevel::Ok; 4],
            stop_started_ns: None,
        }
    }

    pub fn limits(&self) -> &HealthLimits {
        &self.limits
    }

    /// The filtered battery voltage (pack, V), the current drawn (A) and the state of charge.
    pub fn battery(&self) -> (f64, f64, f64) {
        let v = self.cell_v.unwrap_or(0.0) * self.limits.cells;
        (v, self.battery_current_a, self.soc)
    }

    /// The battery's level, each wheel's thermal level and its torque derating.
    pub fn levels(&self) -> (HealthLevel, [HealthLevel; 2], [f64; 2]) {
        (self.battery, self.thermal, self.derate)
    }

    /// The overall level: the worst of battery, temperatures and (while it lasts) stale
    /// telemetry, which counts as [`HealthLevel::Limp`].
    pub fn level(&self) -> HealthLevel {
        let stale = if self.stale.is_some() {
            HealthLevel::Limp
        } else {
            HealthLevel::Ok
        };
        self.battery
            .max(self.thermal[0])
            .max(self.thermal[1])
            .max(stale)
    }

    /// One period: `running` while balancing, `at_rest` when the reference has come to rest and
    /// the robot is nearly still.
    pub fn step(
        &mut self,
        now_ns: u64,
        drives: &[DriveTelemetry; 2],
        running: bool,
        at_rest: bool,
    ) -> HealthDecision {
        self.judge_battery(drives);
        for (i, d) in drives.iter().enumerate() {
            self.judge_temperature(i, d);
        }
        // Missing telemetry holds arming back; it limits a running robot.
        let stale = self.find_stale(now_ns, drives);
        self.stale = stale.filter(|_| running);
        if !running {
            self.told[3] = HealthLevel::Ok;
        }
        let stall = if running {
            self.judge_stall(now_ns, drives)
        } else {
            self.stall_since = [[None; 2]; 2];
            None
        };

        let level = self.level();
        if !running {
            self.stop_started_ns = None;
        } else if level == HealthLevel::Stop && self.stop_started_ns.is_none() {
            self.stop_started_ns = Some(now_ns);
        }
        let stopped = self.stop_started_ns.and_then(|since| {
            let waited = now_ns.saturating_sub(since);
            (at_rest || waited >= self.limits.stop_timeout_ns).then(|| {
                let mut t = Text::empty();
                let (v, _, _) = self.battery();
                let _ = write!(
                    t,
                    "controlled stop after {:.0} ms: battery {v:.2} V ({:.3} V/cell, stop {:.2}); drives idle",
                    waited as f64 * 1e-6,
                    self.cell_v.unwrap_or(0.0),
                    self.limits.cell_v[2]
                );
                (Cause::LowBattery, t)
            })
        });
        let stop_tracking =
            running && (level >= HealthLevel::Limp || self.stop_started_ns.is_some());
        HealthDecision {
            level,
            stop_tracking,
            tracking_blocked: stop_tracking.then(|| self.limit_cause()),
            torque_scale: self.derate,
            gate: HealthGate {
                arm_refusal: self.arm_refusal(),
                ready: stale.is_none() && level < HealthLevel::Limp,
                fault: stall.or(stopped),
            },
            event: self.event(),
        }
    }

    /// What holds the level at Limp or worse: the battery first, then heat, then silence.
    fn limit_cause(&self) -> Cause {
        if self.battery >= HealthLevel::Limp || self.stop_started_ns.is_some() {
            Cause::LowBattery
        } else if self.thermal.iter().any(|&l| l >= HealthLevel::Limp) {
            Cause::OverTemperature
        } else {
            Cause::TelemetryStale
        }
    }

    /// A measured level that forbids arming: the battery or a temperature past its limit.
    /// Telemetry that is merely missing does not refuse an arm: arming asks for it, and does
    /// not complete without it.
    fn arm_refusal(&self) -> Option<ArmRefusal> {
        if self.battery >= HealthLevel::Limp {
            return Some(ArmRefusal::LowBattery {
                cell_v: self.cell_v.unwrap_or(0.0),
                limp_v: self.limits.cell_v[1],
                hysteresis_v: self.limits.cell_hysteresis_v,
            });
        }
        let drive = (0..2).find(|&i| self.thermal[i] >= HealthLevel::Limp)?;
        Some(ArmRefusal::OverTemperature { drive })
    }
}

#[cfg(test)]
mod tests;
