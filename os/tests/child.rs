//! Child processes: terminate() stops a child that ignores SIGTERM, a cooperative one by
//! SIGTERM alone; a wait with a timeout; a child confined to one CPU from its start. The
//! durations are bounds a slow machine stays inside, not measurements.

use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use os::child::{confine_to, logged_command, signal, terminate, wait_timeout};
use os::thread::current_affinity;

fn sh(script: &str) -> std::process::Child {
    Command::new("sh")
        .args(["-c", script])
        .stdin(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn terminate_kills_a_child_that_ignores_sigterm() {
    // The shell ignores TERM; `exec` makes it the sleep itself, which inherits the ignored
    // disposition, so that no grandchild is left behind.
    let mut child = sh("trap '' TERM; exec sleep 60");
    // Let the trap be set before the signal arrives.
    std::thread::sleep(Duration::from_millis(200));
    let started = Instant::now();
    let status = terminate(&mut child, Duration::from_millis(300)).unwrap();
    assert_eq!(status.signal(), Some(9), "{status:?}");
    assert!(started.elapsed() >= Duration::from_millis(300));
    assert!(started.elapsed() < Duration::from_secs(30));
    // Reaped: asking again gives the same status instead of an error.
    assert_eq!(child.try_wait().unwrap(), Some(status));
}

#[test]
fn terminate_stops_a_cooperative_child_with_sigterm_alone() {
    let mut child = sh("exec sleep 60");
    let status = terminate(&mut child, Duration::from_secs(30)).unwrap();
    assert_eq!(status.signal(), Some(15), "{status:?}");
    // A child that has already exited is not signalled again: its status is returned.
    let again = terminate(&mut child, Duration::from_secs(30)).unwrap();
    assert_eq!(again, status);
}

#[test]
fn a_wait_with_a_timeout_returns_none_while_the_child_runs() {
    let mut child = sh("exec sleep 60");
    assert_eq!(
        wait_timeout(&mut child, Duration::from_millis(50)).unwrap(),
        None
    );
    signal(&child, 9).unwrap();
    let status = wait_timeout(&mut child, Duration::from_secs(30)).unwrap();
    assert_eq!(status.and_then(|s| s.signal()), Some(9));
}

#[test]
fn a_logged_child_writes_its_stderr_to_the_log() {
    let log = std::env::temp_dir().join(format!("os-child-{}.log", std::process::id()));
    let mut child = logged_command(
        std::path::Path::new("sh"),
        &["-c", "echo to-stdout; echo to-stderr >&2"],
        &log,
    )
    .unwrap()
    .spawn()
    .unwrap();
    assert!(child.wait().unwrap().success());
    assert_eq!(std::fs::read_to_string(&log).unwrap(), "to-stderr\n");
    std::fs::remove_file(&log).unwrap();
}

#[test]
fn a_confined_child_runs_on_the_cpus_it_was_given() {
    let cpu = *current_affinity().unwrap().last().unwrap();
    let mut command = Command::new("sh");
    command.args(["-c", "grep Cpus_allowed_list /proc/self/status"]);
    confine_to(&mut command, &[cpu]).unwrap();
    let out = command.output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        text.split_whitespace().nth(1),
        Some(cpu.to_string().as_str()),
        "{text}"
    );
}
