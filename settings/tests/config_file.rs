//! The configuration file as the controller's part reads it: the shipped files hold the paper's
//! values, and every refused file names the key or file at fault.

use std::path::Path;

use control::config::THETA_STAR_MAX_RAD;
use control::{paper_defaults, ControlConfig, Surface, Switching};
use settings::{load_control, read, ConfigError, ConfigFile, MAX_FILE_BYTES};

/// Text of `deploy/config/paper.toml`.
const PAPER_TOML: &str = include_str!("../../deploy/config/paper.toml");
/// Text of `deploy/config/robot.toml`.
const ROBOT_TOML: &str = include_str!("../../deploy/config/robot.toml");

fn parse(config: &str, robot: &str) -> Result<ControlConfig, ConfigError> {
    let robot = robot.to_string();
    ConfigFile::parse(Path::new("test.toml"), config)?.control(move |_| Ok(robot))
}

fn message(r: Result<ControlConfig, ConfigError>) -> String {
    r.expect_err("must be rejected").to_string()
}

#[test]
fn shipped_files_are_valid_and_hold_the_paper_values() {
    let cfg = parse(PAPER_TOML, ROBOT_TOML).unwrap();
    assert_eq!(cfg.rate_hz, 1000.0);
    assert_eq!(cfg.gains.lambda3, 0.85);
    assert_eq!(cfg.gains.l2, [10.0, 5.0, 15.0]);
    assert_eq!(cfg.robot.mp, 4.0);
    assert_eq!(cfg.gains.switching, Switching::Sign);
    assert_eq!(cfg.gains.surface, Surface::Paper);
    assert_eq!(cfg.gains.theta_star_max_rad, THETA_STAR_MAX_RAD);
}

#[test]
fn surface_defaults_to_the_papers_and_a_bad_value_is_named() {
    let line = "surface = \"paper\"";
    assert!(PAPER_TOML.contains(line));
    let cfg = parse(&PAPER_TOML.replace(line, ""), ROBOT_TOML).unwrap();
    assert_eq!(cfg.gains.surface, Surface::Paper);
    let text = PAPER_TOML.replace(line, "surface = \"compensated\"");
    let cfg = parse(&text, ROBOT_TOML).unwrap();
    assert_eq!(cfg.gains.surface, Surface::Compensated);

    for bad in [
        "surface = \"compensating\"",
        "surface = 1",
        "surface = \"Paper\"",
    ] {
        let msg = message(parse(&PAPER_TOML.replace(line, bad), ROBOT_TOML));
        assert!(msg.contains("surface"), "{bad}: {msg}");
    }
    let msg = message(parse(
        &PAPER_TOML.replace(line, "surface = \"compensating\""),
        ROBOT_TOML,
    ));
    assert!(
        msg.contains("compensating") && msg.contains("expected `paper` or `compensated`"),
        "{msg}"
    );
}

#[test]
fn theta_star_bound_is_positive_and_inside_the_tilt_limit() {
    let with = |value: &str| {
        PAPER_TOML.replace(
            "surface = \"paper\"",
            &format!("surface = \"compensated\"\ntheta_star_max_rad = {value}"),
        )
    };
    let cfg = parse(&with("0.1"), ROBOT_TOML).unwrap();
    assert_eq!(cfg.gains.theta_star_max_rad, 0.1);
    let msg = message(parse(&with("-0.1"), ROBOT_TOML));
    assert!(
        msg.starts_with("controller.theta_star_max_rad must be > 0"),
        "{msg}"
    );
    let msg = message(parse(&with("1.2"), ROBOT_TOML));
    assert!(
        msg.starts_with("controller.theta_star_max_rad must be below limits.tilt_rad = 1.2"),
        "{msg}"
    );
}

#[test]
fn unknown_key_is_named() {
    let text = PAPER_TOML.replace("k4 = 1.0", "k4 = 1.0\nk5 = 2.0");
    let msg = message(parse(&text, ROBOT_TOML));
    assert!(msg.contains("unknown field `k5`"), "{msg}");
    let robot = ROBOT_TOML.replace("mp = 4.0", "mp = 4.0\nmass = 3.0");
    let msg = message(parse(PAPER_TOML, &robot));
    assert!(
        msg.contains("unknown field `mass`") && msg.contains("robot.toml"),
        "{msg}"
    );
}

#[test]
fn unknown_top_level_key_is_named_and_daemon_sections_are_skipped() {
    let msg = message(parse(&format!("rate_hx = 1.0\n{PAPER_TOML}"), ROBOT_TOML));
    assert!(msg.contains("unknown field `rate_hx`"), "{msg}");
    // paper.toml carries the daemon's sections; the controller's reader leaves them to the
    // daemon's, which refuses unknown keys inside them.
    assert!(PAPER_TOML.contains("\n[rt]\n") && PAPER_TOML.contains("\n[ipc]\n"));
    let cfg = parse(
        &PAPER_TOML.replace("[rt]\n", "[rt]\nnot_a_controller_key = 1\n"),
        ROBOT_TOML,
    );
    assert!(cfg.is_ok(), "{cfg:?}");
}

#[test]
fn missing_key_is_named() {
    let text = PAPER_TOML.replace("lambda2 = 5.0\n", "");
    let msg = message(parse(&text, ROBOT_TOML));
    assert!(msg.contains("missing field `lambda2`"), "{msg}");
    let robot = ROBOT_TOML.replace("j_delta = 0.08", "");
    let msg = message(parse(PAPER_TOML, &robot));
    assert!(msg.contains("missing field `j_delta`"), "{msg}");
}

#[test]
fn non_positive_parameters_are_named() {
    for (from, to, key) in [
        ("mp = 4.0", "mp = -4.0", "robot.mp"),
        ("l = 0.12", "l = 0.0", "robot.l"),
        ("jr = 0.002", "jr = -0.002", "robot.jr"),
        ("j_delta = 0.08", "j_delta = 0", "robot.j_delta"),
    ] {
        let robot = ROBOT_TOML.replace(from, to);
        let msg = message(parse(PAPER_TOML, &robot));
        assert!(
            msg.starts_with(key) && msg.contains("must be > 0"),
            "{to}: {msg}"
        );
    }
    let text = PAPER_TOML.replace("l2 = [10.0, 5.0, 15.0]", "l2 = [10.0, -5.0, 15.0]");
    let msg = message(parse(&text, ROBOT_TOML));
    assert!(msg.starts_with("controller.l2[1]"), "{msg}");
}

#[test]
fn non_finite_numbers_are_named() {
    for (from, to, key) in [
        ("k1 = 10.0", "k1 = nan", "controller.k1"),
        ("rate_hz = 1000.0", "rate_hz = inf", "rate_hz"),
        ("tilt_rad = 1.2", "tilt_rad = -inf", "limits.tilt_rad"),
    ] {
        let text = PAPER_TOML.replace(from, to);
        let msg = message(parse(&text, ROBOT_TOML));
        assert!(
            msg.starts_with(key) && msg.contains("finite"),
            "{to}: {msg}"
        );
    }
    let robot = ROBOT_TOML.replace("g = 9.81", "g = nan");
    assert!(message(parse(PAPER_TOML, &robot)).starts_with("robot.g must be a finite"));
}

#[test]
fn wrong_types_and_enum_values_are_named() {
    let text = PAPER_TOML.replace("switching = \"sign\"", "switching = \"bang\"");
    let msg = message(parse(&text, ROBOT_TOML));
    assert!(msg.contains("bang") && msg.contains("switching"), "{msg}");
    let text = PAPER_TOML.replace("k2 = 1.0", "k2 = \"one\"");
    let msg = message(parse(&text, ROBOT_TOML));
    assert!(msg.contains("k2"), "{msg}");
}

#[test]
fn devices_pipes_and_huge_files_are_refused_naming_the_path() {
    let err = read(Path::new("/dev/zero")).unwrap_err();
    assert!(matches!(err, ConfigError::NotAFile { .. }), "{err}");
    assert!(err.to_string().contains("/dev/zero"), "{err}");
    let dir = std::env::temp_dir().join(format!("settings-read-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.toml");
    std::fs::write(&big, vec![b'#'; MAX_FILE_BYTES as usize + 1]).unwrap();
    let err = read(&big).unwrap_err();
    assert!(
        matches!(err, ConfigError::TooLarge { limit, .. } if limit == MAX_FILE_BYTES),
        "{err}"
    );
    assert!(err.to_string().contains("big.toml"), "{err}");
    let fits = dir.join("fits.toml");
    std::fs::write(&fits, vec![b'#'; MAX_FILE_BYTES as usize]).unwrap();
    assert_eq!(read(&fits).unwrap().len() as u64, MAX_FILE_BYTES);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_robot_file_names_its_path() {
    let err = load_control(Path::new("/nonexistent/balanced.toml")).unwrap_err();
    assert!(matches!(err, ConfigError::Io { .. }));
    assert!(
        err.to_string().contains("/nonexistent/balanced.toml"),
        "{err}"
    );
}

#[test]
fn the_shipped_files_parse_to_exactly_the_paper_defaults() {
    // Every f64 of the shipped files is the one `control::paper` spells with the same literal.
    assert_eq!(parse(PAPER_TOML, ROBOT_TOML).unwrap(), paper_defaults());
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config/paper.toml");
    assert_eq!(load_control(&path).unwrap(), paper_defaults());
}

#[test]
fn the_daemon_sections_of_the_shipped_file_are_typed_from_the_same_parse() {
    let file = ConfigFile::parse(Path::new("paper.toml"), PAPER_TOML).unwrap();
    let daemon = file.daemon().unwrap();
    assert_eq!(daemon.rt.priority, 80);
    assert_eq!(daemon.ipc.prefix, "balanced");
    let control = file.control(|_| Ok(ROBOT_TOML.to_string())).unwrap();
    assert_eq!(control, paper_defaults());
}

#[test]
fn a_daemon_section_error_points_into_the_text_like_a_parse_of_it() {
    let text = PAPER_TOML.replace("[safety]\n", "[safety]\nwatchdog = 1\n");
    let err = ConfigFile::parse(Path::new("paper.toml"), &text)
        .unwrap()
        .daemon()
        .unwrap_err();
    let direct = toml::from_str::<toml::Table>(&text).map(|_| ());
    assert!(direct.is_ok(), "the text itself is valid TOML");
    let msg = err.to_string();
    assert!(
        msg.starts_with("paper.toml: TOML parse error at line ")
            && msg.contains("watchdog = 1")
            && msg.contains("unknown field `watchdog`"),
        "{msg}"
    );
}
