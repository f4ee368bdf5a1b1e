//! Every program that takes a bus refuses an empty or malformed name at once, naming it: the
//! daemon (`--bus`, `bus.default`), `balanced-demo --bus`, the simulator and `balanced-bus`.
//! None of them may hang on it (`balanced-bus dump shm:` once joined a bus with no name and
//! waited forever).

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::*;

/// Far more than refusing an argument takes; only reached by a program that hangs.
const QUICK: Duration = Duration::from_secs(10);

/// Names every program must refuse, with what the error must contain besides the name.
const BAD: &[(&str, &str)] = &[
    ("shm:", "empty name"),
    ("can:", "empty name"),
    ("shm:a/b", "'/'"),
    ("shm:bus name", "' '"),
    ("can:vcan0:1", "':'"),
    ("can:averyveryverylongname", "at most 15"),
    ("vcan0", "can:IFACE or shm:NAME"),
    ("udp:x", "can:IFACE or shm:NAME"),
];

/// Runs `exe args…`, killing it after [`QUICK`]; its exit code (`None`: it had to be killed)
/// and its stderr.
fn run_quick(exe: &Path, args: &[&str]) -> (Option<i32>, String) {
    let mut child = Command::new(exe)
        .args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()));
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if started.elapsed() > QUICK {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    (status.map(|s| s.code().unwrap_or(-1)), stderr)
}

fn assert_refused(what: &str, code: Option<i32>, stderr: &str, bus: &str, words: &str) {
    let code = code.unwrap_or_else(|| {
        panic!("{what}: still running after {QUICK:?} with bus {bus:?}\n{stderr}")
    });
    assert_ne!(code, 0, "{what} accepted bus {bus:?}\n{stderr}");
    assert!(
        stderr.contains(&format!("{bus:?}")) && stderr.contains(words),
        "{what}: the error must name {bus:?} and say {words:?}:\n{stderr}"
    );
}

/// `exe run --config deploy/config/CONFIG --bus BUS` exits 2 at once, naming the bus.
fn bus_option_is_a_usage_error(exe: &Path, config: &str, bus: &str, words: &str) {
    let config = format!("deploy/config/{config}");
    let (code, err) = run_quick(exe, &["run", "--config", &config, "--bus", bus]);
    let what = format!("{} run --bus", exe.display());
    assert_refused(&what, code, &err, bus, words);
    assert_eq!(code, Some(2), "{what}: a usage error: {err}");
}

#[test]
fn the_daemon_refuses_bad_bus_names_on_the_command_line_in_its_config_and_in_the_demo() {
    let balanced = binary("balanced");
    let demo = binary("balanced-demo");
    let scratch = scratch("bad_bus_daemon");
    for &(bus, words) in BAD {
        bus_option_is_a_usage_error(&balanced, "paper.toml", bus, words);

        let cfg = config(
            &scratch,
            "paper.toml",
            &[("default = \"shm:balanced\"", format!("default = {:?}", bus))],
        );
        let cfg = cfg.to_str().unwrap();
        for verb in ["check-config", "run"] {
            let args: &[&str] = if verb == "run" {
                &["run", "--config", cfg]
            } else {
                &["check-config", cfg]
            };
            let (code, err) = run_quick(&balanced, args);
            assert_refused(
                &format!("balanced {verb} (bus.default)"),
                code,
                &err,
                bus,
                words,
            );
            assert!(err.contains("bus.default"), "names the key: {err}");
        }

        let out = scratch.join("demo");
        let (code, err) = run_quick(
            &demo,
            &[
                "--seconds",
                "1",
                "--bus",
                bus,
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert_refused("balanced-demo --bus", code, &err, bus, words);
    }
}

#[test]
fn the_simulator_and_the_bus_tool_refuse_bad_bus_names() {
    let sim = binary("balanced-sim");
    let tool = binary("balanced-bus");
    for &(bus, words) in BAD {
        bus_option_is_a_usage_error(&sim, "sim.toml", bus, words);

        for args in [
            vec!["dump", bus],
            vec!["echo", bus],
            vec!["join", bus],
            vec!["send", bus, "123#01"],
            vec!["stamp", bus, "10"],
        ] {
            let (code, err) = run_quick(&tool, &args);
            assert_refused(&format!("balanced-bus {}", args[0]), code, &err, bus, words);
        }
    }
}

#[test]
fn the_bus_tool_checks_its_other_arguments_before_joining_the_bus() {
    let tool = binary("balanced-bus");
    let bus = shm_bus_of(&unique("bad_args"));
    for (args, words) in [
        (vec!["send", bus.as_str(), "zz"], "\"zz\" is not a frame"),
        (vec!["send", bus.as_str()], "send needs a frame"),
        (
            vec!["stamp", bus.as_str(), "many"],
            "\"many\" is not a frame count",
        ),
        (vec!["frob", bus.as_str()], "usage"),
        (vec!["dump"], "usage"),
        (vec!["dump", bus.as_str(), "extra"], "usage"),
    ] {
        let (code, err) = run_quick(&tool, &args);
        let code = code.unwrap_or_else(|| panic!("{args:?} hangs"));
        assert_ne!(code, 0, "{args:?} accepted");
        assert!(err.contains(words), "{args:?}: {err}");
    }
}
