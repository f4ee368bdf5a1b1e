//! The judgements of [`super::Health`]: the battery's filtered voltage and level, each drive's
//! temperatures and derating, stale telemetry, stalled motors, and the events that tell of a
//! change.

use core::fmt::Write;

use control::battery::soc_of_ocv;
use drivers::{Message, NodeId};
use ipc_types::{Cause, HealthLevel, Text};

use super::{DriveTelemetry, Health, NAMES};

/// The four telemetry messages, in the order [`DriveTelemetry::readings`] keeps them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Telemetry {
    Bus = 0,
    Temperature = 1,
    Iq = 2,
    Torques = 3,
}

impl Telemetry {
    pub const ALL: [Telemetry; 4] = [
        Telemetry::Bus,
        Telemetry::Temperature,
        Telemetry::Iq,
        Telemetry::Torques,
    ];

    /// The RTR request that asks a drive for it.
    pub fn request(self, node: NodeId) -> Message {
        match self {
            Telemetry::Bus => Message::GetBusVoltageCurrent { node },
            Telemetry::Temperature => Message::GetTemperature { node },
            Telemetry::Iq => Message::GetIq { node },
            Telemetry::Torques => Message::GetTorques { node },
        }
    }

    /// The CANSimple name.
    pub fn name(self) -> &'static str {
        match self {
            Telemetry::Bus => "Get_Bus_Voltage_Current",
            Telemetry::Temperature => "Get_Temperature",
            Telemetry::Iq => "Get_Iq",
            Telemetry::Torques => "Get_Torques",
        }
    }
}

/// Two values of one message and when the loop took it off the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped {
    pub at_ns: u64,
    pub values: [f32; 2],
}

/// The level `value` is at, given thresholds from mild to severe (`thresholds[k]` is where
/// level k + 1 begins) and whether the severe side is below (`falling`, a voltage) or above (a
/// temperature). A level is entered at its threshold and left only `hysteresis` beyond it, so
/// that a value hovering at a threshold does not flicker.
pub fn level_with_hysteresis(
    value: f64,
    current: HealthLevel,
    thresholds: &[f64],
    falling: bool,
    hysteresis: f64,
) -> HealthLevel {
    let raw = |v: f64| {
        let past = thresholds
            .iter()
            .take_while(|&&t| if falling { v < t } else { v > t })
            .count();
        HealthLevel::ALL[past.min(HealthLevel::ALL.len() - 1)]
    };
    let backed_off = if falling {
        value - hysteresis
    } else {
        value + hysteresis
    };
    raw(value).max(current.min(raw(backed_off)))
}

impl Health {
    /// Folds every new bus reading into the filtered voltage (both drives see the one battery)
    /// and judges the battery's level on it.
    pub(super) fn judge_battery(&mut self, drives: &[DriveTelemetry; 2]) {
        let l = self.limits;
        let mut current = 0.0;
        // The lower of the drives' new readings, folded in once per period: both drives see
        // the one battery, and two readings of one instant are one sample of it.
        let mut newest: Option<(u64, f64)> = None;
        for (i, d) in drives.iter().enumerate() {
            let Some(r) = d.get(Telemetry::Bus) else {
                continue;
            };
            current += f64::from(r.values[1]);
            if self.bus_at_ns[i] == Some(r.at_ns) {
                continue;
            }
            self.bus_at_ns[i] = Some(r.at_ns);
            let cell = f64::from(r.values[0]) / l.cells;
            newest = Some(match newest {
                Some((at, v)) => (at.max(r.at_ns), v.min(cell)),
                None => (r.at_ns, cell),
            });
        }
        if let Some((at, cell)) = newest {
            self.raw_cell_v = Some(cell);
            // A long gap weighs at most one time constant.
            let dt = (at.saturating_sub(self.filtered_at_ns) as f64 * 1e-9).min(l.filter_s);
            self.filtered_at_ns = at;
            self.cell_v = Some(match self.cell_v {
                Some(v) => v + dt / (l.filter_s + dt) * (cell - v),
                None => cell,
            });
        }
        self.battery_current_a = current;
        let Some(cell_v) = self.cell_v else {
            return;
        };
        let rest_v = cell_v + current * l.internal_resistance_ohm / l.cells;
        self.soc = soc_of_ocv(rest_v);
        let filtered =
            level_with_hysteresis(cell_v, self.battery, &l.cell_v, true, l.cell_hysteresis_v);
        // A reading below the stop level stops tracking at once, filter or not: a weak battery
        // under a step load nears the drives' undervoltage trip faster than the filter follows,
        // and accelerating would sag it further.
        let sagged = self.raw_cell_v.is_some_and(|v| v < l.cell_v[2]);
        self.battery = if sagged {
            filtered.max(HealthLevel::Limp)
        } else {
            filtered
        };
    }

    /// The hotter of FET and motor (relative to its limits) sets the wheel's derating and level.
    pub(super) fn judge_temperature(&mut self, i: usize, d: &DriveTelemetry) {
        let l = self.limits;
        let Some(r) = d.get(Telemetry::Temperature) else {
            return;
        };
        let mut derate: f64 = 1.0;
        let mut level = HealthLevel::Ok;
        for (t, (warn, max)) in [(r.values[0], l.fet_c), (r.values[1], l.motor_c)] {
            let t = f64::from(t);
            let share = ((t - warn) / (max - warn)).clamp(0.0, 1.0);
            derate = derate.min(1.0 - (1.0 - l.derate_floor) * share);
            // Warn from the warning temperature (derating begins), Limp above the maximum.
            level = level.max(level_with_hysteresis(
                t,
                self.thermal[i],
                &[warn, max],
                false,
                l.temperature_hysteresis_c,
            ));
        }
        self.derate[i] = derate;
        self.thermal[i] = level;
    }

    /// The first message of either drive older than the stale limit (never received counts).
    pub(super) fn find_stale(
        &self,
        now_ns: u64,
        drives: &[DriveTelemetry; 2],
    ) -> Option<(usize, Telemetry, u64)> {
        for (i, d) in drives.iter().enumerate() {
            for kind in Telemetry::ALL {
                let age = d
                    .get(kind)
                    .map_or(u64::MAX, |r| now_ns.saturating_sub(r.at_ns));
                if age > self.limits.stale_ns {
                    return Some((i, kind, age));
                }
            }
        }
        None
    }

    /// Each new torque and Iq reading whose set-point is large enough to judge: agreeing resets
    /// the drive's clock, disagreeing starts it; a clock past the limit is a stalled motor.
    pub(super) fn judge_stall(
        &mut self,
        now_ns: u64,
        drives: &[DriveTelemetry; 2],
    ) -> Option<(Cause, Text)> {
        let l = self.limits;
        for (i, d) in drives.iter().enumerate() {
            for (j, kind, tolerance, unit) in [
                (0, Telemetry::Torques, l.stall_torque_nm, "N·m"),
                (1, Telemetry::Iq, l.stall_iq_a, "A"),
            ] {
                let Some(r) = d.get(kind) else { continue };
                if self.stall_judged_ns[i][j] != Some(r.at_ns) {
                    self.stall_judged_ns[i][j] = Some(r.at_ns);
                    let (target, actual) = (f64::from(r.values[0]), f64::from(r.values[1]));
                    let allowed = tolerance + l.stall_relative * target.abs();
                    if (actual - target).abs() > allowed {
                        self.stall_since[i][j].get_or_insert(r.at_ns);
                    } else if target.abs() > tolerance {
                        self.stall_since[i][j] = None;
                    }
                    // A set-point within the tolerance says nothing either way.
                }
                if let Some(since) = self.stall_since[i][j] {
                    let lasted = now_ns.saturating_sub(since);
                    if lasted >= l.stall_ns {
                        let mut t = Text::empty();
                        let _ = write!(
                            t,
                            "{} motor: {} {:.2} {unit} against {:.2} for {:.0} ms",
                            NAMES[i],
                            if j == 0 { "torque estimate" } else { "Iq" },
                            r.values[1],
                            r.values[0],
                            lasted as f64 * 1e-6
                        );
                        return Some((Cause::MotorStall, t));
                    }
                }
            }
        }
        None
    }

    /// One event per period, for the first level that changed since it was last told.
    pub(super) fn event(&mut self) -> Option<(Cause, Text)> {
        let stale_level = if self.stale.is_some() {
            HealthLevel::Limp
        } else {
            HealthLevel::Ok
        };
        let now = [self.battery, self.thermal[0], self.thermal[1], stale_level];
        let k = (0..4).find(|&k| now[k] != self.told[k])?;
        self.told[k] = now[k];
        let mut t = Text::empty();
        let l = self.limits;
        let cause = match k {
            0 => {
                let (v, i, soc) = self.battery();
                let raw = self.raw_cell_v.unwrap_or(0.0) * l.cells;
                let _ = write!(
                    t,
                    "battery {}: {v:.2} V ({:.3} V/cell; {raw:.2} V now), {i:.1} A, {:.0} %",
                    what(now[k]),
                    self.cell_v.unwrap_or(0.0),
                    soc * 100.0
                );
                Cause::LowBattery
            }
            1 | 2 => {
                let i = k - 1;
                let _ = write!(
                    t,
                    "{} drive {}: torque limit at {:.0} % (FET {:.0}-{:.0} C, motor {:.0}-{:.0} C)",
                    NAMES[i],
                    what(now[k]),
                    self.derate[i] * 100.0,
                    l.fet_c.0,
                    l.fet_c.1,
                    l.motor_c.0,
                    l.motor_c.1
                );
                Cause::OverTemperature
            }
            _ => {
                match self.stale {
                    Some((i, kind, u64::MAX)) => {
                        let _ = write!(t, "{} drive never sent {}", NAMES[i], kind.name());
                    }
                    Some((i, kind, age)) => {
                        let _ = write!(
                            t,
                            "{} drive's {} silent for {:.0} ms (limit {:.0} ms)",
                            NAMES[i],
                            kind.name(),
                            age as f64 * 1e-6,
                            l.stale_ns as f64 * 1e-6
                        );
                    }
                    None => {
                        let _ = write!(t, "drive telemetry arriving again");
                    }
                }
                Cause::TelemetryStale
            }
        };
        let cause = if now[k] == HealthLevel::Ok {
            Cause::HealthRecovered
        } else {
            cause
        };
        Some((cause, t))
    }
}

/// What a level means, for the events' sentences.
fn what(level: HealthLevel) -> &'static str {
    match level {
        HealthLevel::Ok => "within limits",
        HealthLevel::Warn => "warning",
        HealthLevel::Limp => "limp (no tracking, no arming; balancing goes on)",
        HealthLevel::Stop => "at its stop level (controlled stop)",
    }
}
