use super::*;

/// The shipped deploy/config/sim.toml's `[power]`.
pub(crate) fn healthy() -> PowerConfig {
    PowerConfig {
        cells: 6,
        capacity_ah: 5.0,
        soc_start: 0.9,
        internal_resistance_ohm: 0.1,
        idle_current_a: 0.3,
        torque_constant_nm_per_a: 0.5,
        phase_resistance_ohm: 0.2,
        ambient_c: 25.0,
        motor_temp_start_c: [25.0, 25.0],
        fet_temp_start_c: [25.0, 25.0],
        motor_thermal_capacity_j_per_k: 500.0,
        motor_thermal_resistance_k_per_w: 1.5,
        fet_thermal_rise_k_per_a2: 0.02,
        fet_thermal_time_constant_s: 20.0,
        undervoltage_trip_v: 18.0,
        motor_over_temp_c: 110.0,
        fet_over_temp_c: 120.0,
        dead_motor: DeadMotor::None,
        telemetry_interval_ms: 50.0,
        accessory_loads: Vec::new(),
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn the_battery_sags_by_i_r_under_current_and_recovers_when_it_stops() {
    let mut pack = Battery::new(6, 5.0, 0.1, 0.9);
    let rest_v = pack.open_circuit_v();
    let current = pack.current_for(440.0, 0.3);
    pack.discharge(current, 1e-3);
    let v = pack.terminal_v();
    assert!(current > 18.0 && current < 20.0, "{current} A");
    assert!(close(rest_v - v, current * 0.1, 1e-4), "sag {}", rest_v - v);
    assert!(
        close(v * (current - 0.3), 440.0, 0.01),
        "the load gets its power"
    );
    let idle = pack.current_for(0.0, 0.0);
    pack.discharge(idle, 1e-3);
    assert_eq!(idle, 0.0);
    assert!(close(pack.terminal_v(), rest_v, 1e-4), "recovered");
    // Regenerating raises the voltage above the open-circuit one.
    let back = pack.current_for(-200.0, 0.0);
    pack.discharge(back, 1e-3);
    assert!(back < 0.0 && pack.terminal_v() > pack.open_circuit_v());
    // More than the pack can give: the bus collapses to half its open-circuit voltage.
    let e = pack.open_circuit_v();
    let flat = pack.current_for(1e6, 0.0);
    pack.discharge(flat, 0.0);
    assert!(close(pack.terminal_v(), e / 2.0, 1e-9));
}

#[test]
fn the_battery_discharges_by_the_coulomb_count() {
    let mut pack = Battery::new(6, 5.0, 0.1, 0.9);
    // 10 A for 15 minutes: 2.5 Ah of 5.
    for _ in 0..900 {
        pack.discharge(10.0, 1.0);
    }
    assert!(close(pack.soc(), 0.4, 1e-9), "soc {}", pack.soc());
    // Charging back (regeneration) counts the other way; it never passes full.
    for _ in 0..3600 {
        pack.discharge(-10.0, 1.0);
    }
    assert_eq!(pack.soc(), 1.0);
}

#[test]
fn at_rest_the_electronics_still_discharge_the_pack() {
    let cfg = healthy();
    let mut model = PowerModel::new(&cfg);
    let start = model.battery().soc();
    assert!(
        close(model.battery().current_a(), 0.3, 1e-9),
        "idle current"
    );
    for _ in 0..3600 {
        model.step(1.0, [0.0; 2], [0.0; 2]);
    }
    // 0.3 A for an hour of a 5 Ah pack.
    assert!(close(start - model.battery().soc(), 0.06, 1e-6));
    let a = model.axis(0);
    assert_eq!((a.iq_setpoint_a, a.iq_measured_a), (0.0, 0.0));
    assert!(close(
        a.bus_current_a + model.axis(1).bus_current_a,
        0.3,
        1e-9
    ));
    assert_eq!(a.bus_voltage_v, model.axis(1).bus_voltage_v, "one battery");
}

#[test]
fn motor_current_and_bus_current_follow_torque_and_speed() {
    let cfg = healthy();
    let mut model = PowerModel::new(&cfg);
    // Right: 1.0 N·m at 2 turns/s; left: holding 0.5 N·m still.
    model.step(1e-3, [1.0, 0.5], [2.0, 0.0]);
    let (r, l) = (model.axis(0), model.axis(1));
    let iq_r = 1.0 / 0.5;
    let iq_l = 0.5 / 0.5;
    assert!(close(r.iq_measured_a, iq_r, 1e-9) && close(r.iq_setpoint_a, iq_r, 1e-9));
    assert!(close(r.torque_estimate_nm, 1.0, 1e-9));
    let v = r.bus_voltage_v;
    let p_r = 1.0 * TAU * 2.0 + iq_r * iq_r * 0.2;
    let p_l = iq_l * iq_l * 0.2;
    assert!(close(r.bus_current_a, p_r / v + 0.15, 1e-9), "{r:?}");
    assert!(close(l.bus_current_a, p_l / v + 0.15, 1e-9), "{l:?}");
    let battery_a = model.battery().current_a();
    assert!(close(battery_a, r.bus_current_a + l.bus_current_a, 1e-6));
    assert!(
        close(v, model.battery().open_circuit_v() - battery_a * 0.1, 1e-9),
        "the sag of the motors' current"
    );
    // Braking a wheel that turns the other way gives energy back.
    model.step(1e-3, [2.0, 0.0], [-10.0, 0.0]);
    assert!(model.battery().current_a() < 0.0);
    assert!(model.axis(0).bus_voltage_v > model.battery().open_circuit_v());
}

#[test]
fn the_motor_temperature_follows_the_first_order_model() {
    let cfg = healthy();
    let mut model = PowerModel::new(&cfg);
    // 15 A held: 33.75 W of copper loss, ΔT = 50.6 K after τ = 1.5 K/W × 500 J/K = 750 s.
    let iq = 15.0;
    let heat_w = iq * iq * 0.2;
    let rise = heat_w * 1.5;
    let tau = 750.0;
    let dt = 0.05;
    let mut t = 0.0;
    while model.axis(0).motor_c - 25.0 < (1.0 - (-1.0f64).exp()) * rise {
        model.step(dt, [iq * 0.5, 0.0], [0.0; 2]);
        t += dt;
    }
    assert!((t - tau).abs() < 0.01 * tau, "time constant {t} s");
    assert_eq!(
        model.axis(1).motor_c,
        25.0,
        "the idle motor stays at ambient"
    );
    for _ in 0..(10.0 * tau / dt) as usize {
        model.step(dt, [iq * 0.5, 0.0], [0.0; 2]);
    }
    let steady = model.axis(0).motor_c - 25.0;
    assert!(close(steady, rise, 0.001 * rise), "steady ΔT {steady} K");
    // The FETs settle k·Iq² above ambient.
    assert!(close(model.axis(0).fet_c - 25.0, 0.02 * iq * iq, 1e-6));
    // And cool back down with the same time constant.
    let hot = model.axis(0).motor_c;
    let mut t = 0.0;
    while model.axis(0).motor_c - 25.0 > (-1.0f64).exp() * (hot - 25.0) {
        model.step(dt, [0.0; 2], [0.0; 2]);
        t += dt;
    }
    assert!((t - tau).abs() < 0.01 * tau, "cooling {t} s");
}

#[test]
fn the_drive_trips_on_undervoltage_and_over_temperature() {
    let mut model = PowerModel::new(&healthy());
    assert_eq!(model.axis(0).trips | model.axis(1).trips, 0, "healthy");
    // A low, aged pack driving one wheel hard (2 N·m at 25 turns/s, 314 W, about 24 A from
    // the battery): the sag crosses the trip level, and rest lifts it back.
    let weak = PowerConfig {
        soc_start: 0.12,
        internal_resistance_ohm: 0.35,
        ..healthy()
    };
    let mut model_weak = PowerModel::new(&weak);
    assert_eq!(model_weak.axis(0).trips, 0, "above the trip at rest");
    model_weak.step(1e-3, [2.0, 0.0], [25.0, 0.0]);
    let current = model_weak.battery().current_a();
    assert!(current > 20.0 && current < 30.0, "{current} A");
    assert_eq!(model_weak.axis(0).trips, error::DC_BUS_UNDER_VOLTAGE);
    assert_eq!(
        model_weak.axis(1).trips,
        error::DC_BUS_UNDER_VOLTAGE,
        "one bus"
    );
    model_weak.step(1e-3, [0.0; 2], [0.0; 2]);
    assert_eq!(model_weak.axis(0).trips, 0);
    let hot = PowerConfig {
        motor_temp_start_c: [109.9, 25.0],
        fet_temp_start_c: [25.0, 119.9],
        fet_thermal_rise_k_per_a2: 0.2,
        ..healthy()
    };
    model = PowerModel::new(&hot);
    assert_eq!(model.axis(0).trips | model.axis(1).trips, 0, "just below");
    // 24 A in both motors warms the hot right motor and the hot left FETs past their limits.
    for _ in 0..500 {
        model.step(1e-2, [12.0, 12.0], [0.0; 2]);
    }
    assert_eq!(model.axis(0).trips, error::MOTOR_OVER_TEMP);
    assert_eq!(model.axis(1).trips, error::INVERTER_OVER_TEMP);
}

#[test]
fn a_dead_motor_produces_no_torque_and_carries_no_current() {
    let cfg = PowerConfig {
        dead_motor: DeadMotor::Right,
        ..healthy()
    };
    let mut model = PowerModel::new(&cfg);
    assert_eq!(model.produced_torque(0, 1.5), 0.0);
    assert_eq!(model.produced_torque(1, 1.5), 1.5);
    for _ in 0..1000 {
        model.step(1e-2, [1.5, 1.5], [1.0, 1.0]);
    }
    let (dead, alive) = (model.axis(0), model.axis(1));
    assert!(
        close(dead.iq_setpoint_a, 1.5 / 0.5, 1e-9),
        "set-point follows"
    );
    assert_eq!((dead.iq_measured_a, dead.torque_estimate_nm), (0.0, 0.0));
    assert_eq!(dead.motor_c, 25.0, "no current, no heat");
    assert!(
        close(dead.bus_current_a, 0.15, 1e-9),
        "only its electronics"
    );
    assert!(close(alive.iq_measured_a, alive.iq_setpoint_a, 1e-12));
    assert!(alive.motor_c > 25.0);
    let left = PowerModel::new(&PowerConfig {
        dead_motor: DeadMotor::Left,
        ..healthy()
    });
    assert_eq!(
        (left.produced_torque(0, 1.0), left.produced_torque(1, 1.0)),
        (1.0, 0.0)
    );
}

#[test]
fn the_pack_is_its_cells_in_series() {
    let pack = Battery::new(6, 5.0, 0.1, 0.9);
    assert!(
        close(pack.open_circuit_v(), 6.0 * ocv_per_cell(0.9), 1e-12),
        "cells in series"
    );
    assert_eq!(
        pack.terminal_v(),
        pack.open_circuit_v(),
        "no current, no sag"
    );
    assert_eq!(CELL_FULL_V, 4.2);
}

#[test]
fn an_accessory_load_sags_the_battery_over_its_window_only() {
    let mut cfg = healthy();
    cfg.accessory_loads = vec![crate::sim_config::AccessoryLoad {
        from_s: 1.0,
        to_s: 2.0,
        current_a: 5.0,
    }];
    let mut model = PowerModel::new(&cfg);
    let rest_v = model.axis(0).bus_voltage_v;
    let mut during = None;
    for k in 1..=3000 {
        model.step(1e-3, [0.0; 2], [0.0; 2]);
        if k == 1500 {
            during = Some((model.axis(0).bus_voltage_v, model.accessory_a()));
        }
    }
    let (v, a) = during.unwrap();
    assert_eq!(a, 5.0);
    // 5 A more through 0.1 Ω; the drives do not carry it.
    assert!(close(rest_v - v, 0.5, 0.01), "sag {}", rest_v - v);
    assert!(close(model.axis(0).bus_current_a, 0.15, 1e-9));
    assert_eq!(model.accessory_a(), 0.0, "after the window");
    assert!(close(model.axis(0).bus_voltage_v, rest_v, 0.01));
}
