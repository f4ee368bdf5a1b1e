//! Identification validated in simulation (docs/identification.md, "Validation"): a plant that
//! differs from robot.toml (deploy/config/sim-mismatch.toml: CoG height, pitch and yaw inertia,
//! torque scales, friction), an excitation run (paper.toml's `[reference.excitation]`) with
//! sensor noise, `identify` on what the controller measured; then the paper's two cases with the
//! controller built on the true, the identified and the stand-in parameters.
//!
//! `cargo test --release -p e2e --test identification -- --nocapture` prints the tables the
//! docs quote.

use std::path::PathBuf;

use control::kinematics::Pose;
use control::{ControlConfig, Controller, Excitation, Model, Profile, Reference, RobotParams};
use e2e::repo;
use identify::{identify, Anchor, AnchorKind, Identification, Known, Options, Param, Sample};
use plant_sim::offline::Case;
use plant_sim::sim_config::SimConfig;
use sim::{Disturbance, Metrics, OfflineSim, SensorNoise, Sensors};

fn config_path(file: &str) -> PathBuf {
    repo().join("deploy/config").join(file)
}

/// The controller's configuration (with robot.toml's stand-in parameters) and the excitation
/// of paper.toml.
fn controller_and_excitation() -> (ControlConfig, Excitation) {
    let path = config_path("paper.toml");
    let cfg = settings::load_control(&path).expect("paper.toml loads");
    let text = std::fs::read_to_string(&path).unwrap();
    let sections = settings::ConfigFile::parse(&path, &text)
        .and_then(|f| f.daemon())
        .expect("paper.toml's daemon sections");
    let spec = sections
        .reference
        .excitation
        .expect("paper.toml has [reference.excitation]")
        .spec();
    (cfg, Excitation::new(spec).expect("a valid excitation"))
}

/// The plant of sim-mismatch.toml: its parameters and its drivetrain.
fn mismatched_plant() -> SimConfig {
    SimConfig::load(&config_path("sim-mismatch.toml")).expect("sim-mismatch.toml loads")
}

/// `seconds` of the excitation on the mismatched plant, with typical sensor noise and one
/// period of latency: the samples as the daemon's recording holds them (what the controller
/// measured, the torques it commanded).
fn excitation_run(seconds: f64) -> Vec<Sample> {
    let (cfg, excitation) = controller_and_excitation();
    let plant = mismatched_plant();
    let sensors = Sensors::new(Some(SensorNoise::TYPICAL), 1).unwrap();
    let mut run = OfflineSim::new(
        Model::new(plant.robot).with_drivetrain(plant.drivetrain),
        Controller::from_config(&cfg),
        Reference::new(Profile::Excitation(excitation), Pose::default()),
        Disturbance::None,
        cfg.limits.tilt_rad,
    )
    .with_sensors(sensors);
    let periods = (seconds * cfg.rate_hz).round() as u64;
    (0..periods)
        .map(|seq| {
            let row = run
                .step()
                .expect("the robot balances through the excitation");
            Sample::measured(seq, row.t, run.measured(), [row.tau_right, row.tau_left])
        })
        .collect()
}

/// The stand-in file's measured parameters, its wheel inertia as the anchor (the one figure
/// that fixes the scale, docs/identification.md), known to 20 % as an estimate from the wheel's
/// mass and radius is: the scale moves by a sixth of the anchor's error.
fn identify_run(samples: &[Sample]) -> Identification {
    let file = settings::parse_robot(
        &config_path("robot.toml"),
        &std::fs::read_to_string(config_path("robot.toml")).unwrap(),
    )
    .unwrap();
    let anchor = Anchor {
        kind: AnchorKind::WheelInertia,
        value: file.jr,
        rel_sd: 0.2,
    };
    identify(samples, &Known::from(&file), &Options::new(anchor)).expect("identification")
}

fn relative_error(identified: f64, truth: f64) -> f64 {
    (identified - truth).abs() / truth.abs()
}

#[test]
fn sixty_seconds_of_excitation_recover_the_mismatched_plant() {
    let samples = excitation_run(60.0);
    let id = identify_run(&samples);
    let plant = mismatched_plant();
    let (p, dt) = (plant.robot, plant.drivetrain);
    println!("parameter   truth       identified  ±95 %      error");
    let rows: [(&str, f64, identify::Estimate, f64); 7] = [
        ("Mp·L", p.mp * p.l, id.get(Param::MpL).estimate, 0.03),
        ("Jp", p.jp, id.jp, 0.03),
        ("Jδ", p.j_delta, id.get(Param::JDelta).estimate, 0.03),
        (
            "k_R",
            dt.torque_scale[0],
            id.get(Param::KRight).estimate,
            0.10,
        ),
        (
            "k_L",
            dt.torque_scale[1],
            id.get(Param::KLeft).estimate,
            0.10,
        ),
        (
            "b",
            dt.viscous_nm_s_per_rad,
            id.get(Param::B).estimate,
            0.10,
        ),
        ("L", p.l, id.l, 0.03),
    ];
    let mut failures = Vec::new();
    for (name, truth, e, goal) in rows {
        let err = relative_error(e.value, truth);
        println!(
            "{name:<10}  {truth:<10.5}  {:<10.5}  {:<9.5}  {:.2} %",
            e.value,
            e.ci95,
            err * 100.0
        );
        if err > goal {
            failures.push(format!(
                "{name}: {:.2} % off (goal {} %)",
                err * 100.0,
                goal * 100.0
            ));
        }
        if !e.contains(truth) {
            failures.push(format!(
                "{name}: truth {truth} outside {} ± {}",
                e.value, e.ci95
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(id.problems.is_empty(), "{:?}", id.problems);
}

/// The paper's case on the mismatched plant with the controller built on `params`.
fn track(case: Case, cfg: &ControlConfig, params: RobotParams) -> Metrics {
    let plant = mismatched_plant();
    let cfg = ControlConfig {
        robot: params,
        ..cfg.clone()
    };
    let run = OfflineSim::new(
        Model::new(plant.robot).with_drivetrain(plant.drivetrain),
        Controller::from_config(&cfg),
        case.reference(None),
        Disturbance::Paper { scale: 1.0 },
        cfg.limits.tilt_rad,
    );
    sim::run_to_end(run, 40.0).1
}

#[test]
fn the_identified_parameters_track_as_well_as_the_true_ones() {
    let id = identify_run(&excitation_run(60.0));
    let (cfg, _) = controller_and_excitation();
    let truth = mismatched_plant().robot;
    println!("case    parameters  x_e RMS    y_e RMS    δ_e RMS    (last 10 s)");
    let mut failures = Vec::new();
    for case in [Case::Line, Case::Circle] {
        let runs = [
            ("true", track(case, &cfg, truth)),
            ("identified", track(case, &cfg, id.robot_params())),
            ("stand-in", track(case, &cfg, cfg.robot)),
        ];
        for (name, m) in &runs {
            assert!(!m.fell, "{} {name}: fell", case.name());
            println!(
                "{:<7} {name:<11} {:.6}  {:.6}  {:.6}",
                case.name(),
                m.x_e_rms_last10,
                m.y_e_rms_last10,
                m.delta_e_rms_last10
            );
        }
        let (t, i, s) = (&runs[0].1, &runs[1].1, &runs[2].1);
        // The line shows what the stand-in file costs (the observer hides most of it).
        if case == Case::Line && s.y_e_rms_last10 <= i.y_e_rms_last10 * 1.1 {
            failures.push(format!(
                "line y_e: the stand-in parameters ({}) track no worse than the identified ({})",
                s.y_e_rms_last10, i.y_e_rms_last10
            ));
        }
        for (what, truth, identified) in [
            ("x_e", t.x_e_rms_last10, i.x_e_rms_last10),
            ("y_e", t.y_e_rms_last10, i.y_e_rms_last10),
            ("δ_e", t.delta_e_rms_last10, i.delta_e_rms_last10),
        ] {
            if identified > truth * 1.05 {
                failures.push(format!(
                    "{} {what}: {identified} with the identified parameters, {truth} with the true",
                    case.name()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The JSON figure of `param` in a `balanced-identify --json` report: (value, ci95).
fn reported(json: &serde_json::Value, param: &str) -> (f64, f64) {
    let entry = json["base"]
        .as_array()
        .and_then(|b| b.iter().find(|e| e["param"] == param))
        .unwrap_or_else(|| panic!("{param} in the report: {json}"));
    (
        entry["value"].as_f64().unwrap(),
        entry["ci95"].as_f64().unwrap(),
    )
}

/// The whole procedure with the real programs: `balanced-sim run` on the mismatched plant
/// (its IMU noise and encoder counts on), `balanced run` with `kind = "excitation"`,
/// `balanced-log` recording 60 s of it, `balanced identify` on the recording, and
/// `balanced check-config` on the identified robot file.
#[test]
fn the_real_programs_record_an_excitation_run_that_identifies_the_plant() {
    use e2e::{binary, config, scratch, shm_bus_of, spawn_daemon, spawn_sim, unique, Proc};
    use std::process::Command;
    use std::time::Duration;

    let name = unique("identification");
    let dir = scratch("identification");
    let prefix = ("prefix = \"balanced\"", format!("prefix = \"{name}\""));
    let daemon_cfg = config(
        &dir,
        "paper.toml",
        &[
            prefix.clone(),
            ("kind = \"circle\"", "kind = \"excitation\"".into()),
            // The recording holds the run from its first period.
            ("[ipc]", "[ipc]\nrecorder_wait_ms = 5000.0".into()),
        ],
    );
    // The mismatched plant, where the harness starts the simulator's configuration from.
    let mismatch = config(&dir, "sim-mismatch.toml", std::slice::from_ref(&prefix));
    std::fs::rename(&mismatch, dir.join("sim.toml")).unwrap();
    let bus = shm_bus_of(&name);
    let mcap = dir.join("excitation.mcap");
    let mut logger = Proc::spawn(
        "balanced-log",
        &binary("balanced-log"),
        &["--out", mcap.to_str().unwrap(), "--prefix", &name],
        dir.join("logger.log"),
    );
    let sim = spawn_sim(&dir, &bus, "config", &[], "sim.log");
    let mut daemon = spawn_daemon(&dir, &bus, "daemon.log");
    std::thread::sleep(Duration::from_secs(66));
    daemon.signal(libc::SIGTERM);
    let stopped = daemon.wait(Duration::from_secs(10));
    logger.signal(libc::SIGINT);
    let logged = logger.wait(Duration::from_secs(20));
    let logs = format!(
        "--- daemon ---\n{}\n--- simulator ---\n{}\n--- logger ---\n{}",
        daemon.log(),
        sim.log(),
        logger.log()
    );
    assert!(stopped.is_some_and(|s| s.success()), "{logs}");
    assert!(logged.is_some_and(|s| s.success()), "{logs}");

    let identified = dir.join("identified/robot.toml");
    std::fs::create_dir_all(identified.parent().unwrap()).unwrap();
    let report = dir.join("identification.json");
    let out = Command::new(binary("balanced"))
        .arg("identify")
        .arg(&mcap)
        .arg("--robot")
        .arg(dir.join("robot.toml"))
        .args(["--anchor", "jr", "--anchor-sd", "0.2", "--out"])
        .arg(&identified)
        .arg("--json")
        .arg(&report)
        .output()
        .expect("balanced identify runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "{stdout}{}{logs}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let plant = mismatched_plant();
    let (p, dt) = (plant.robot, plant.drivetrain);
    let file = settings::parse_robot(&identified, &std::fs::read_to_string(&identified).unwrap())
        .expect("the identified file reads as a robot file");
    // Real time on a shared machine (late wake-ups, frames a period late) costs accuracy the
    // lock-step run above does not lose: the goals of docs/identification.md are held there;
    // here the identified file must land within 6 % (the stand-in one is 15–30 % off).
    let mut failures = Vec::new();
    for (what, truth, value, goal) in [
        ("Mp·L", p.mp * p.l, file.mp * file.l, 0.06),
        ("Jp", p.jp, file.jp, 0.06),
        ("Jδ", p.j_delta, file.j_delta, 0.06),
        ("k_R", dt.torque_scale[0], reported(&json, "k_right").0, 0.1),
        ("k_L", dt.torque_scale[1], reported(&json, "k_left").0, 0.1),
        ("b", dt.viscous_nm_s_per_rad, reported(&json, "b").0, 0.1),
    ] {
        let err = relative_error(value, truth);
        println!(
            "{what:<5} truth {truth:.5} identified {value:.5} ({:.2} %)",
            err * 100.0
        );
        if err > goal {
            failures.push(format!("{what}: {value} against {truth}"));
        }
    }
    assert!(failures.is_empty(), "{}\n{stdout}", failures.join("\n"));

    // The daemon accepts the identified file as it accepts the stand-in one.
    let check_dir = dir.join("identified");
    std::fs::copy(&daemon_cfg, check_dir.join("paper.toml")).unwrap();
    let check = Command::new(binary("balanced"))
        .arg("check-config")
        .arg(check_dir.join("paper.toml"))
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
}
