//! The drives' power side: the battery both drives hang on, each motor's current, copper loss
//! and temperature, each drive's FET temperature, and the conditions at which an ODrive 0.6
//! disarms itself. Pure: no I/O, stepped with an explicit time step.

use std::f64::consts::TAU;

use control::battery::{ocv_per_cell, NMC_OCV};

use crate::drives::error;
use crate::sim_config::{DeadMotor, PowerConfig};

/// A full cell's open-circuit voltage, V.
pub const CELL_FULL_V: f64 = NMC_OCV[NMC_OCV.len() - 1].1;

/// A pack of Li-ion cells in series with one internal resistance, discharged by coulomb
/// counting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    cells: u32,
    capacity_ah: f64,
    internal_resistance_ohm: f64,
    soc: f64,
    current_a: f64,
}

impl Battery {
    /// A pack at rest at state of charge `soc` (clamped to 0–1).
    pub fn new(cells: u32, capacity_ah: f64, internal_resistance_ohm: f64, soc: f64) -> Self {
        Self {
            cells,
            capacity_ah,
            internal_resistance_ohm,
            soc: soc.clamp(0.0, 1.0),
            current_a: 0.0,
        }
    }

    /// State of charge, 0–1.
    pub fn soc(&self) -> f64 {
        self.soc
    }

    /// The current of the last step, A (positive discharging, negative regenerating).
    pub fn current_a(&self) -> f64 {
        self.current_a
    }

    /// The voltage the pack shows without current, V.
    pub fn open_circuit_v(&self) -> f64 {
        f64::from(self.cells) * ocv_per_cell(self.soc)
    }

    /// The voltage at the terminals, V: it sags by I·R under load and rises when regenerating.
    pub fn terminal_v(&self) -> f64 {
        self.open_circuit_v() - self.current_a * self.internal_resistance_ohm
    }

    /// The current a load draws that takes `power_w` at the terminals besides a constant
    /// `idle_a`. From V = E − I·R and I = P/V + I_idle: V² − (E − I_idle·R)·V + P·R = 0, whose
    /// larger root is the stable operating point. A load above what the pack can deliver
    /// ((E − I_idle·R)²/4R) gets the voltage of that maximum: the bus collapses.
    pub fn current_for(&self, power_w: f64, idle_a: f64) -> f64 {
        let e = self.open_circuit_v();
        let r = self.internal_resistance_ohm;
        if r <= 0.0 {
            return power_w / e + idle_a;
        }
        let a = e - idle_a * r;
        let v = 0.5 * (a + (a * a - 4.0 * power_w * r).max(0.0).sqrt());
        (e - v.max(0.0)) / r
    }

    /// Carries `current_a` for `dt_s`: the charge leaves (or, negative, enters) the pack.
    pub fn discharge(&mut self, current_a: f64, dt_s: f64) {
        self.current_a = current_a;
        self.soc = (self.soc - current_a * dt_s / (3600.0 * self.capacity_ah)).clamp(0.0, 1.0);
    }
}

/// One step of a first-order lag towards `target`, exact for a target held over the step (so
/// the time constant holds whatever the step).
fn first_order(value: f64, target: f64, time_constant_s: f64, dt_s: f64) -> f64 {
    target + (value - target) * (-dt_s / time_constant_s).exp()
}

/// A motor's winding temperature: C·dT/dt = P − (T − T_ambient)/R_th, P the copper loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorThermal {
    /// Temperature, °C.
    pub temp_c: f64,
    capacity_j_per_k: f64,
    resistance_k_per_w: f64,
}

impl MotorThermal {
    /// A motor at `temp_c` with thermal capacity C (J/K) and resistance to ambient R_th (K/W).
    pub fn new(temp_c: f64, capacity_j_per_k: f64, resistance_k_per_w: f64) -> Self {
        Self {
            temp_c,
            capacity_j_per_k,
            resistance_k_per_w,
        }
    }

    /// Heats by `heat_w` for `dt_s` while cooling towards `ambient_c`: towards
    /// T_ambient + P·R_th with the time constant R_th·C.
    pub fn step(&mut self, heat_w: f64, ambient_c: f64, dt_s: f64) {
        let target = ambient_c + heat_w * self.resistance_k_per_w;
        let tau = self.resistance_k_per_w * self.capacity_j_per_k;
        self.temp_c = first_order(self.temp_c, target, tau, dt_s);
    }
}

/// A drive's power stage temperature, simpler than the motor's: τ·dT/dt = k·Iq² − (T − T_ambient).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FetThermal {
    /// Temperature, °C.
    pub temp_c: f64,
    rise_k_per_a2: f64,
    time_constant_s: f64,
}

impl FetThermal {
    /// FETs at `temp_c` that settle k·Iq² above ambient with time constant τ.
    pub fn new(temp_c: f64, rise_k_per_a2: f64, time_constant_s: f64) -> Self {
        Self {
            temp_c,
            rise_k_per_a2,
            time_constant_s,
        }
    }

    /// Carries `iq_a` for `dt_s`.
    pub fn step(&mut self, iq_a: f64, ambient_c: f64, dt_s: f64) {
        let target = ambient_c + self.rise_k_per_a2 * iq_a * iq_a;
        self.temp_c = first_order(self.temp_c, target, self.time_constant_s, dt_s);
    }
}

/// What one drive measures on its power side, as of the last step: what it reports over CAN.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AxisPower {
    /// DC bus voltage, V: the battery's terminal voltage, the same for both drives.
    pub bus_voltage_v: f64,
    /// This drive's share of the battery current, A: its motor's electrical power over the bus
    /// voltage plus half the idle current.
    pub bus_current_a: f64,
    /// Iq set-point, A: the commanded torque over the torque constant.
    pub iq_setpoint_a: f64,
    /// Iq measured, A: what flows in the motor (none in a dead one).
    pub iq_measured_a: f64,
    /// Torque estimate, N·m: measured Iq times the torque constant.
    pub torque_estimate_nm: f64,
    /// Motor temperature, °C.
    pub motor_c: f64,
    /// FET temperature, °C.
    pub fet_c: f64,
    /// `ODrive.Error` bits of the conditions present now at which the drive disarms itself.
    pub trips: u32,
}

/// The battery, both motors and both drives' power stages.
#[derive(Debug, Clone, PartialEq)]
pub struct PowerModel {
    cfg: PowerConfig,
    battery: Battery,
    motors: [MotorThermal; 2],
    fets: [FetThermal; 2],
    axes: [AxisPower; 2],
    lowest_bus_v: f64,
    peak_current_a: f64,
    /// Time since the model started, s (the accessory loads' clock).
    t_s: f64,
}

impl PowerModel {
    /// The power side at rest as `cfg` starts it (the electronics already draw their idle
    /// current).
    pub fn new(cfg: &PowerConfig) -> Self {
        let c = cfg;
        let motor = |t| {
            MotorThermal::new(
                t,
                c.motor_thermal_capacity_j_per_k,
                c.motor_thermal_resistance_k_per_w,
            )
        };
        let fet = |t| {
            FetThermal::new(
                t,
                c.fet_thermal_rise_k_per_a2,
                c.fet_thermal_time_constant_s,
            )
        };
        let mut model = Self {
            cfg: cfg.clone(),
            battery: Battery::new(
                c.cells,
                c.capacity_ah,
                c.internal_resistance_ohm,
                c.soc_start,
            ),
            motors: c.motor_temp_start_c.map(motor),
            fets: c.fet_temp_start_c.map(fet),
            axes: [AxisPower::default(); 2],
            lowest_bus_v: f64::INFINITY,
            peak_current_a: 0.0,
            t_s: 0.0,
        };
        model.step(0.0, [0.0; 2], [0.0; 2]);
        model
    }

    /// The torque axis `i`'s motor produces when its drive commands `commanded_nm`: none from
    /// a dead motor.
    pub fn produced_torque(&self, i: usize, commanded_nm: f64) -> f64 {
        if self.cfg.dead_motor.is(i) {
            0.0
        } else {
            commanded_nm
        }
    }

    /// Advances by `dt_s` with each drive commanding `commanded_nm` (motor side, after the
    /// drive's own limit, 0 when idle) while its motor turns at `motor_turns_s`.
    pub fn step(&mut self, dt_s: f64, commanded_nm: [f64; 2], motor_turns_s: [f64; 2]) {
        let kt = self.cfg.torque_constant_nm_per_a;
        let iq_setpoint = commanded_nm.map(|t| t / kt);
        let iq = [0, 1].map(|i| self.produced_torque(i, commanded_nm[i]) / kt);
        let copper_w = iq.map(|i| i * i * self.cfg.phase_resistance_ohm);
        // Electrical power into each motor: what it turns into motion plus what heats it.
        let load_w = [0, 1].map(|i| iq[i] * kt * TAU * motor_turns_s[i] + copper_w[i]);
        let idle_a = self.cfg.idle_current_a;
        let accessory_a = self.accessory_a();
        let current = self
            .battery
            .current_for(load_w[0] + load_w[1], idle_a + accessory_a);
        self.t_s += dt_s;
        self.battery.discharge(current, dt_s);
        let bus_v = self.battery.terminal_v();
        let per_volt = if bus_v > 0.0 { 1.0 / bus_v } else { 0.0 };
        self.lowest_bus_v = self.lowest_bus_v.min(bus_v);
        self.peak_current_a = self.peak_current_a.max(current);
        for i in 0..2 {
            self.motors[i].step(copper_w[i], self.cfg.ambient_c, dt_s);
            self.fets[i].step(iq[i], self.cfg.ambient_c, dt_s);
            let (motor_c, fet_c) = (self.motors[i].temp_c, self.fets[i].temp_c);
            self.axes[i] = AxisPower {
                bus_voltage_v: bus_v,
                bus_current_a: load_w[i] * per_volt + 0.5 * idle_a,
                iq_setpoint_a: iq_setpoint[i],
                iq_measured_a: iq[i],
                torque_estimate_nm: iq[i] * kt,
                motor_c,
                fet_c,
                trips: self.trips(bus_v, motor_c, fet_c),
            };
        }
    }

    /// What the accessory loads draw now, A: the battery carries it, the drives do not see it.
    pub fn accessory_a(&self) -> f64 {
        self.cfg
            .accessory_loads
            .iter()
            .filter(|l| (l.from_s..l.to_s).contains(&self.t_s))
            .map(|l| l.current_a)
            .sum()
    }

    /// The bits of the conditions at which a drive disarms itself.
    fn trips(&self, bus_v: f64, motor_c: f64, fet_c: f64) -> u32 {
        let mut bits = 0;
        if bus_v < self.cfg.undervoltage_trip_v {
            bits |= error::DC_BUS_UNDER_VOLTAGE;
        }
        if motor_c > self.cfg.motor_over_temp_c {
            bits |= error::MOTOR_OVER_TEMP;
        }
        if fet_c > self.cfg.fet_over_temp_c {
            bits |= error::INVERTER_OVER_TEMP;
        }
        bits
    }

    /// What drive `i` (0 right, 1 left) measures now.
    pub fn axis(&self, i: usize) -> AxisPower {
        self.axes[i]
    }

    /// The battery.
    pub fn battery(&self) -> &Battery {
        &self.battery
    }

    /// Which motor is disconnected.
    pub fn dead_motor(&self) -> DeadMotor {
        self.cfg.dead_motor
    }

    /// The lowest bus voltage and the highest battery current so far.
    pub fn extremes(&self) -> (f64, f64) {
        (self.lowest_bus_v, self.peak_current_a)
    }
}

#[cfg(test)]
pub(crate) mod tests;
