//! `balanced check-config` on the shipped configuration and on broken copies of it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn check(file: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balanced"))
        .arg("check-config")
        .arg(file)
        .output()
        .expect("balanced runs")
}

/// A copy of deploy/config/paper.toml with one substitution, next to a copy of robot.toml.
fn variant(name: &str, from: &str, to: &str) -> PathBuf {
    variant_all(name, &[(from, to)])
}

/// A copy of deploy/config/paper.toml with these substitutions, next to a copy of robot.toml.
fn variant_all(name: &str, substitutions: &[(&str, &str)]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "balanced-check-config-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let mut config = std::fs::read_to_string(repo().join("deploy/config/paper.toml")).unwrap();
    for (from, to) in substitutions {
        assert!(config.contains(from), "{from} not in paper.toml");
        config = config.replace(from, to);
    }
    std::fs::write(dir.join("paper.toml"), config).unwrap();
    std::fs::copy(
        repo().join("deploy/config/robot.toml"),
        dir.join("robot.toml"),
    )
    .unwrap();
    dir.join("paper.toml")
}

fn text(out: &[u8]) -> String {
    String::from_utf8_lossy(out).into_owned()
}

#[test]
fn the_shipped_configuration_is_stable() {
    let out = check(&repo().join("deploy/config/paper.toml"));
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
    assert!(stdout.contains("lambda3_crit = 0.17"), "{stdout}");
    assert!(stdout.contains("zero dynamics"), "{stdout}");
    assert_eq!(stdout.matches("observer channel").count(), 3, "{stdout}");
}

#[test]
fn the_compensated_surface_is_accepted_and_a_bad_surface_is_named() {
    let out = check(&repo().join("deploy/config/paper.toml"));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("sliding surface: paper"), "{stdout}");
    assert!(
        stdout.contains("observer: ndo (23), l1 = [5.0, 5.0, 5.0], l2 = [10.0, 5.0, 15.0]"),
        "{stdout}"
    );
    let out = check(&variant(
        "surface",
        "surface = \"paper\"",
        "surface = \"compensated\"\ntheta_star_max_rad = 0.2",
    ));
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
    assert!(
        stdout.contains(
            "sliding surface: compensated, |theta*| <= 0.2 rad, theta* filter 10 rad/s, catch-up lean <= 0.08 rad"
        ) && stdout.contains("observer: gpi, poles at -10 rad/s")
            && stdout.contains("lambda3_crit at the largest lean 0.280 rad = 0.1741")
            && stdout.contains("gain check: stable"),
        "{stdout}"
    );
    // A filter too fast for the rate is refused where it runs, and only there: the paper's
    // surface does not use it.
    let out = check(&variant(
        "filter-paper",
        "surface = \"paper\"",
        "surface = \"paper\"\ntheta_star_filter_rad_s = 900.0",
    ));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    // Upright λ3 = 0.173 passes (λ3_crit = 0.1717), but not at the compensated surface's
    // largest lean, θ*_max + θ_c = 0.33 rad, where λ3_crit is 0.175.
    let lambda3 = ("lambda3 = 0.85", "lambda3 = 0.173");
    let out = check(&variant_all("lambda3-paper", &[lambda3]));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let out = check(&variant_all(
        "lambda3-lean",
        &[
            lambda3,
            ("surface = \"paper\"", "surface = \"compensated\""),
        ],
    ));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("controller.lambda3 = 0.173")
            && stderr.contains("at the largest lean the compensated surface asks for"),
        "{stderr}"
    );
    // The gain check's verdict is the same on either surface.
    let out = check(&variant_all(
        "surface-lambda3",
        &[
            ("lambda3 = 0.85", "lambda3 = 0.1"),
            ("surface = \"paper\"", "surface = \"compensated\""),
        ],
    ));
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("controller.lambda3 = 0.1"));
    for (name, to, needle) in [
        (
            "surface-bad",
            "surface = \"compensating\"",
            "controller.surface",
        ),
        ("surface-type", "surface = true", "controller.surface"),
        (
            "surface-bound",
            "surface = \"compensated\"\ntheta_star_max_rad = 1.5",
            "controller.theta_star_max_rad",
        ),
        (
            "observer-bad",
            "surface = \"compensated\"\nobserver = \"kalman\"",
            "controller.observer",
        ),
        // Forward Euler of the GPI observer at 1 kHz: at most 50 rad/s.
        (
            "gpi-fast",
            "surface = \"compensated\"\ngpi_bandwidth_rad_s = 60.0",
            "controller.gpi_bandwidth_rad_s must be at most 0.05 × rate_hz = 50 rad/s",
        ),
        (
            "filter-fast",
            "surface = \"compensated\"\ntheta_star_filter_rad_s = 51.0",
            "controller.theta_star_filter_rad_s must be at most 0.05 × rate_hz = 50 rad/s",
        ),
        (
            "gpi-negative",
            "surface = \"compensated\"\ngpi_bandwidth_rad_s = -10.0",
            "controller.gpi_bandwidth_rad_s must be > 0",
        ),
        (
            "catch-up-nan",
            "surface = \"compensated\"\ncatch_up_lean_max_rad = nan",
            "controller.catch_up_lean_max_rad must be a finite number",
        ),
        (
            "catch-up-tilt",
            "surface = \"compensated\"\ncatch_up_lean_max_rad = 1.2",
            "controller.catch_up_lean_max_rad plus theta_star_max_rad = 0.25 must be below limits.tilt_rad = 1.2",
        ),
        // Each below the tilt limit, together past it.
        (
            "catch-up-sum",
            "surface = \"compensated\"\ncatch_up_lean_max_rad = 1.0",
            "controller.catch_up_lean_max_rad plus theta_star_max_rad",
        ),
        (
            "catch-up-tiny",
            "surface = \"compensated\"\ncatch_up_lean_max_rad = 1e-300",
            "controller.catch_up_lean_max_rad must be at least 0.01",
        ),
        (
            "gpi-tiny",
            "surface = \"compensated\"\ngpi_bandwidth_rad_s = 1e-200",
            "controller.gpi_bandwidth_rad_s must be at least 0.1",
        ),
        (
            "filter-tiny",
            "surface = \"paper\"\ntheta_star_filter_rad_s = 0.01",
            "controller.theta_star_filter_rad_s must be at least 0.1",
        ),
    ] {
        let out = check(&variant(name, "surface = \"paper\"", to));
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(needle), "{name}: {stderr}");
    }
}

#[test]
fn lambda3_below_critical_exits_2_naming_it() {
    let out = check(&variant("lambda3", "lambda3 = 0.85", "lambda3 = 0.1"));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr.contains("controller.lambda3 = 0.1") && stderr.contains("lambda3_crit"),
        "{stderr}"
    );
}

#[test]
fn an_observer_too_fast_for_the_rate_exits_2_naming_it() {
    let out = check(&variant(
        "l1",
        "l1 = [5.0, 5.0, 5.0]",
        "l1 = [5.0, 5000.0, 5.0]",
    ));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr.contains("controller.l1[1] = 5000"), "{stderr}");
}

#[test]
fn config_errors_exit_2_naming_the_key() {
    for (name, from, to, key) in [
        ("unknown", "k4 = 1.0", "k4 = 1.0\nk9 = 1.0", "k9"),
        ("missing", "beta2 = 1.0\n", "", "beta2"),
        ("negative", "k1 = 10.0", "k1 = -10.0", "controller.k1"),
        ("nan", "rate_hz = 1000.0", "rate_hz = nan", "rate_hz"),
    ] {
        let out = check(&variant(name, from, to));
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(key), "{name}: {stderr}");
    }
    let out = check(Path::new("/nonexistent/balanced.toml"));
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("/nonexistent/balanced.toml"));
}

#[test]
fn the_robot_configuration_is_stable_and_reports_its_bus_load() {
    let out = check(&repo().join("deploy/config/balanced.toml"));
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
    // 6 frames x 135 bits at 1 Mbit/s = 810 us, 40.5 % of the bus at 500 Hz; heartbeats (2 x
    // 10/s) and telemetry with its requests (2 x 2 x 4 x 20/s) add 340 frames/s, 4.6 %.
    assert!(
        stdout.contains("810 us per cycle")
            && stdout.contains("340 heartbeat and telemetry frames/s")
            && stdout.contains("45 % of the bus at 500 Hz"),
        "{stdout}"
    );
}

#[test]
fn a_rate_the_bus_cannot_carry_exits_2() {
    let out = check(&variant("rate", "rate_hz = 1000.0", "rate_hz = 2000.0"));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("rate_hz = 2000") && stderr.contains("167 %"),
        "{stderr}"
    );
}

#[test]
fn daemon_section_errors_exit_2_naming_the_key() {
    for (name, from, to, key) in [
        ("prio", "priority = 80", "priority = 0", "rt.priority"),
        ("node", "left_node = 1", "left_node = 0", "drives.left_node"),
        (
            "dir",
            "left_direction = -1",
            "left_direction = 2",
            "drives.left_direction",
        ),
        (
            "bus",
            "default = \"shm:balanced\"",
            "default = \"balanced\"",
            "bus.default",
        ),
        ("speed", "v = 0.2", "v = 2.0", "reference.v"),
        (
            "prefix",
            "prefix = \"balanced\"",
            "prefix = \"a/b\"",
            "ipc.prefix",
        ),
        (
            "stale",
            "sensor_stale_min_ms = 50.0",
            "sensor_stale_min_ms = -1.0",
            "safety.sensor_stale_min_ms",
        ),
        ("imu", "pitch_sign = 1", "pitch_sign = 0", "imu.pitch_sign"),
        ("unknown", "[safety]", "[safety]\nwatchdog = 1", "watchdog"),
        ("section", "[ipc]", "[ipcs]", "ipcs"),
    ] {
        let out = check(&variant(name, from, to));
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(key), "{name}: {stderr}");
    }
}

#[test]
fn an_excitation_reference_is_accepted_within_its_bounds_and_refused_past_them() {
    let kind = ("kind = \"circle\"", "kind = \"excitation\"");
    let out = check(&variant("excitation", kind.0, kind.1));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    for (name, from, to, key) in [
        (
            "exc-speed",
            "v_amplitude_m_s = 0.3",
            "v_amplitude_m_s = 0.6",
            "reference.excitation.v_amplitude_m_s",
        ),
        (
            "exc-yaw",
            "omega_amplitude_rad_s = 0.8",
            "omega_amplitude_rad_s = -0.8",
            "reference.excitation.omega_amplitude_rad_s",
        ),
        (
            "exc-accel",
            "accel_limit_m_s2 = 1.0",
            "accel_limit_m_s2 = 9.81",
            "reference.excitation.accel_limit_m_s2",
        ),
        (
            "exc-band",
            "f_max_hz = 3.0",
            "f_max_hz = 0.05",
            "reference.excitation",
        ),
        (
            "exc-fast",
            "f_max_hz = 3.0",
            "f_max_hz = 100.0",
            "reference.excitation.f_max_hz",
        ),
        (
            "exc-missing",
            "[reference.excitation]",
            "[reference.sweeps]",
            "sweeps",
        ),
    ] {
        let out = check(&variant_all(name, &[kind, (from, to)]));
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(key), "{name}: {stderr}");
    }
}

/// `balanced run` on `config`, on a bus of its own: its exit code and stderr, or a failure if
/// it has not exited within 20 s.
fn run_briefly(config: &Path) -> (Option<i32>, String) {
    let bus = format!("shm:cfg-run-{}", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_balanced"))
        .args(["run", "--config"])
        .arg(config)
        .args(["--bus", &bus])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("balanced runs");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "balanced run {} did not exit: {}",
                config.display(),
                text(&out.stderr)
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (out.status.code(), text(&out.stderr))
}

#[test]
fn check_config_and_run_refuse_the_same_configurations_naming_the_key() {
    // Each was once accepted by one of the two, or by both.
    for (name, from, to, key) in [
        (
            "heartbeat",
            "heartbeat_timeout_ms = 300.0",
            "heartbeat_timeout_ms = 1e300",
            "drives.heartbeat_timeout_ms must be at most 500 ms",
        ),
        (
            "stale-ms",
            "sensor_stale_min_ms = 50.0",
            "sensor_stale_min_ms = 1e9",
            "safety.sensor_stale_min_ms must be at most 100 ms",
        ),
        (
            "stale-periods",
            "sensor_stale_periods = 20",
            "sensor_stale_periods = 1000",
            "safety.sensor_stale_periods = 1000 periods",
        ),
        (
            "torque",
            "torque_per_wheel_nm = 10.0",
            "torque_per_wheel_nm = 1e30",
            "limits.torque_per_wheel_nm",
        ),
        (
            "motor-torque",
            "motor_torque_max_nm = 10.0",
            "motor_torque_max_nm = 1e30",
            "drives.motor_torque_max_nm must be at most 100",
        ),
        ("rate-bus", "rate_hz = 1000.0", "rate_hz = 5000.0", "410 %"),
        (
            "rate-tiny",
            "rate_hz = 1000.0",
            "rate_hz = 1e-9",
            "rate_hz must be between 50 and 10000",
        ),
        (
            "rate-huge",
            "rate_hz = 1000.0",
            "rate_hz = 1e12",
            "rate_hz must be between 50 and 10000",
        ),
        (
            "firmware",
            "firmware = \"0.6\"",
            "firmware = \"0.5\"",
            "drives.firmware",
        ),
        (
            "bitrate",
            "bitrate = 1000000",
            "bitrate = 4000000000",
            "bus.bitrate must be between",
        ),
        (
            "stats",
            "stats_interval_ms = 200.0",
            "stats_interval_ms = 1e-6",
            "ipc.stats_interval_ms must be between",
        ),
        (
            "speed",
            "max_speed_m_s = 0.5",
            "max_speed_m_s = 1e6",
            "reference.max_speed_m_s must be at most 3",
        ),
        (
            "lease-zero",
            "velocity_lease_ms = 500.0",
            "velocity_lease_ms = 0.0",
            "commands.velocity_lease_ms must be between 100 and 2000 ms (got 0",
        ),
        (
            "lease-forever",
            "velocity_lease_ms = 500.0",
            "velocity_lease_ms = 1e9",
            "commands.velocity_lease_ms must be between 100 and 2000 ms",
        ),
        (
            "lease-nan",
            "velocity_lease_ms = 500.0",
            "velocity_lease_ms = nan",
            "commands.velocity_lease_ms must be between 100 and 2000 ms",
        ),
        (
            "command-accel",
            "accel_limit_m_s2 = 0.5\nyaw",
            "accel_limit_m_s2 = 50.0\nyaw",
            "commands.accel_limit_m_s2 must be between 0.05 and 2",
        ),
    ] {
        let config = variant(name, from, to);
        let out = check(&config);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "check-config {name}: {stderr}");
        assert!(stderr.contains(key), "check-config {name}: {stderr}");
        let (code, stderr) = run_briefly(&config);
        assert_eq!(code, Some(2), "run {name}: {stderr}");
        assert!(stderr.contains(key), "run {name}: {stderr}");
    }
}

#[test]
fn a_device_a_pipe_or_a_huge_file_is_refused_at_once() {
    let out = check(Path::new("/dev/zero"));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("/dev/zero is not a regular file"),
        "{}",
        text(&out.stderr)
    );
    let dir = std::env::temp_dir().join(format!("balanced-check-config-{}-io", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("fifo.toml");
    let _ = std::fs::remove_file(&fifo);
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(made.success());
    // Opening a FIFO with no writer would block forever: it must be refused before.
    let (code, stderr) = run_briefly(&fifo);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("is not a regular file"), "{stderr}");
    let big = dir.join("big.toml");
    let mut config = std::fs::read_to_string(repo().join("deploy/config/paper.toml")).unwrap();
    config.push_str(&"# padding\n".repeat(120_000));
    std::fs::write(&big, config).unwrap();
    let out = check(&big);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("larger than the 1048576 bytes"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn check_config_reports_the_worst_case_time_to_zero_torque() {
    let out = check(&repo().join("deploy/config/paper.toml"));
    let stdout = text(&out.stdout);
    // max(20 periods, 50 ms) + 2 periods at 1 kHz; 300 ms + 2 periods.
    assert!(
        stdout.contains("silence to zero torque at worst: sensor 52.0 ms, drive 302.0 ms"),
        "{stdout}"
    );
}

#[test]
fn a_control_thread_that_cannot_start_ends_run_non_zero_with_its_cause() {
    // Once, the thread ended without a word and `run` exited 0, so systemd would not restart it.
    let config = variant_all(
        "no-such-cpu",
        &[
            ("require_rt = false", "require_rt = true"),
            ("cpu = 1 ", "cpu = 1000 "),
        ],
    );
    let (code, stderr) = run_briefly(&config);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("the control thread cannot start") && stderr.contains("CPU"),
        "{stderr}"
    );
}

#[test]
fn a_configuration_without_commands_gets_the_shipped_lease_and_says_so() {
    let section = "[commands]\nvelocity_lease_ms = 500.0\naccel_limit_m_s2 = 0.5\nyaw_accel_limit_rad_s2 = 1.0\n";
    let shipped = check(&repo().join("deploy/config/paper.toml"));
    let without = check(&variant("no-commands", section, ""));
    for out in [shipped, without] {
        let stdout = text(&out.stdout);
        assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
        assert!(
            stdout.contains(
                "velocity commands: held 500 ms unless renewed, then at rest within 1.50 s from \
                 the top speed (stop at 0.5 m/s²); reached at 0.5 m/s², 1 rad/s²"
            ),
            "{stdout}"
        );
    }
    let unknown = check(&variant(
        "commands-typo",
        "velocity_lease_ms = 500.0",
        "velocity_lease = 500.0",
    ));
    assert_eq!(unknown.status.code(), Some(2));
    assert!(
        text(&unknown.stderr).contains("velocity_lease"),
        "{}",
        text(&unknown.stderr)
    );
}
