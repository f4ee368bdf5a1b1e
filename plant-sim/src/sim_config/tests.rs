use super::*;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config")
}

fn load_with(from: &str, to: &str) -> Result<SimConfig, ConfigError> {
    static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let root = root();
    let dir = std::env::temp_dir().join(format!(
        "balanced-sim-config-{}-{}",
        std::process::id(),
        RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(root.join("sim.toml")).unwrap();
    assert!(text.contains(from));
    std::fs::write(dir.join("sim.toml"), text.replace(from, to)).unwrap();
    std::fs::copy(root.join("robot.toml"), dir.join("robot.toml")).unwrap();
    SimConfig::load(&dir.join("sim.toml"))
}

#[test]
fn the_shipped_file_loads_and_mismatch_scales_the_plant() {
    let cfg = load_with("mp_scale = 1.0", "mp_scale = 1.2").unwrap();
    assert!((cfg.robot.mp - 4.8).abs() < 1e-12);
    assert_eq!(cfg.drives.watchdog_timeout_ms, 100.0);
    assert_eq!(cfg.power, crate::power::tests::healthy());
}

#[test]
fn bad_values_are_named() {
    for (from, to, key) in [
        ("loss = 0.0", "loss = 1.5", "bus.loss"),
        (
            "left_direction = -1",
            "left_direction = 0",
            "drives.left_direction",
        ),
        (
            "watchdog_timeout_ms = 100.0",
            "watchdog_timeout_ms = 0.0",
            "drives.watchdog_timeout_ms",
        ),
        (
            "imu_noise_std = [0.0, 0.0, 0.0]",
            "imu_noise_std = [0.0, -1.0, 0.0]",
            "sensors.imu_noise_std",
        ),
        ("profile = \"paper\"", "profile = \"gusty\"", "gusty"),
        ("seed = 1", "seed = 1\nsalt = 2", "salt"),
        ("soc_start = 0.9", "soc_start = 1.5", "power.soc_start"),
        ("cells = 6", "cells = 0", "power.cells"),
        (
            "capacity_ah = 5.0",
            "capacity_ah = 0.0",
            "power.capacity_ah",
        ),
        (
            "internal_resistance_ohm = 0.1",
            "internal_resistance_ohm = -0.1",
            "power.internal_resistance_ohm",
        ),
        (
            "motor_temp_start_c = [25.0, 25.0]",
            "motor_temp_start_c = [25.0, nan]",
            "power.motor_temp_start_c",
        ),
        (
            "undervoltage_trip_v = 18.0",
            "undervoltage_trip_v = 25.5",
            "power.undervoltage_trip_v",
        ),
        (
            "motor_over_temp_c = 110.0",
            "motor_over_temp_c = 20.0",
            "power.motor_over_temp_c",
        ),
        (
            "telemetry_interval_ms = 50.0",
            "telemetry_interval_ms = -5.0",
            "power.telemetry_interval_ms",
        ),
        ("dead_motor = \"none\"", "dead_motor = \"both\"", "both"),
        ("jp_scale = 1.0", "jp_scale = 0.0", "plant.jp_scale"),
        (
            "j_delta_scale = 1.0",
            "j_delta_scale = inf",
            "plant.j_delta_scale",
        ),
        (
            "torque_scale = [1.0, 1.0]",
            "torque_scale = [1.0, 2.5]",
            "plant.torque_scale",
        ),
        (
            "torque_scale = [1.0, 1.0]",
            "torque_scale = [0.0, 1.0]",
            "plant.torque_scale",
        ),
        (
            "viscous_friction_nm_s_per_rad = 0.0",
            "viscous_friction_nm_s_per_rad = -0.01",
            "plant.viscous_friction_nm_s_per_rad",
        ),
        (
            "stand_pitch_rad = 0.1",
            "stand_pitch_rad = 1.6",
            "plant.stand_pitch_rad",
        ),
        (
            "stand_pitch_rad = 0.1",
            "stand_pitch_rad = nan",
            "plant.stand_pitch_rad",
        ),
        (
            "imu_pitch_sign = 1",
            "imu_pitch_sign = 0",
            "sensors.imu_pitch_sign",
        ),
        (
            "imu_yaw_sign = 1",
            "imu_yaw_sign = 2",
            "sensors.imu_yaw_sign",
        ),
        // A missing key is named, and so is one the section does not have.
        ("idle_current_a = 0.3", "", "idle_current_a"),
        ("cells = 6", "cells = 6\nvoltage_v = 24.0", "voltage_v"),
    ] {
        let msg = load_with(from, to).unwrap_err().to_string();
        assert!(msg.contains(key), "{to}: {msg}");
    }
}

#[test]
fn the_power_variants_load_and_differ_only_in_their_power_side() {
    let shipped = SimConfig::load(&root().join("sim.toml")).unwrap();
    let variant = |name: &str| {
        let cfg = SimConfig::load(&root().join(name)).unwrap();
        let same = SimConfig {
            power: shipped.power.clone(),
            ..cfg.clone()
        };
        assert_eq!(same, shipped, "{name}: only [power] differs");
        cfg.power
    };
    let weak = crate::power::PowerModel::new(&variant("sim-weak-battery.toml"));
    let rest_v = weak.axis(0).bus_voltage_v;
    assert!(rest_v > 21.0 && rest_v < 22.0, "at rest {rest_v} V");
    let hot = variant("sim-hot-motor.toml");
    assert!(hot.motor_temp_start_c[0] > 80.0 && hot.motor_temp_start_c[0] < 100.0);
    assert_eq!(hot.motor_temp_start_c[1], hot.ambient_c);
    assert_eq!(variant("sim-dead-motor.toml").dead_motor, DeadMotor::Right);
}

#[test]
fn the_optional_keys_default_to_an_exact_plant_and_a_straight_imu() {
    let shipped = SimConfig::load(&root().join("sim.toml")).unwrap();
    let mut cfg = shipped.clone();
    for (key, line) in [
        ("jp_scale", "jp_scale = 1.0\n"),
        ("j_delta_scale", "j_delta_scale = 1.0\n"),
        ("torque_scale", "torque_scale = [1.0, 1.0]"),
        ("viscous", "viscous_friction_nm_s_per_rad = 0.0"),
        ("stand_pitch_rad", "stand_pitch_rad = 0.1"),
        ("imu_pitch_sign", "imu_pitch_sign = 1"),
        ("imu_yaw_sign", "imu_yaw_sign = 1"),
    ] {
        let without = load_with(line, "# removed").unwrap();
        assert_eq!(without, shipped, "{key} absent: its default");
        cfg = without;
    }
    assert!(cfg.drivetrain.is_ideal());
    assert_eq!(cfg.plant.stand_pitch_rad, 0.1);
    assert_eq!(
        (cfg.sensors.imu_pitch_sign, cfg.sensors.imu_yaw_sign),
        (1, 1)
    );
}

#[test]
fn the_mismatch_variant_scales_the_plant_and_differs_in_plant_sensors_and_disturbance() {
    let shipped = SimConfig::load(&root().join("sim.toml")).unwrap();
    let cfg = SimConfig::load(&root().join("sim-mismatch.toml")).unwrap();
    let file = shipped.robot;
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(cfg.robot.l, file.l * 1.15));
    assert!(close(cfg.robot.jp, file.jp * 1.3));
    assert!(close(cfg.robot.j_delta, file.j_delta * 0.8));
    assert_eq!(cfg.robot.mp, file.mp);
    assert_eq!(
        cfg.drivetrain,
        Drivetrain {
            torque_scale: [0.9, 1.05],
            viscous_nm_s_per_rad: 0.01,
        }
    );
    assert_eq!(cfg.sensors.imu_noise_std, [1.7e-3, 0.02, 0.02]);
    assert_eq!(cfg.sensors.encoder_counts_per_turn, 8192);
    assert_eq!(cfg.disturbance.profile, DisturbanceProfile::None);
    let same = SimConfig {
        robot: shipped.robot,
        drivetrain: shipped.drivetrain,
        plant: shipped.plant,
        sensors: shipped.sensors,
        disturbance: shipped.disturbance,
        ..cfg.clone()
    };
    assert_eq!(
        same, shipped,
        "only the plant, sensors and disturbance differ"
    );
}
