//! `balanced-monitor drive --gamepad` with a virtual gamepad made through /dev/uinput, against a
//! real daemon and simulator on the shm bus: the sticks move the robot only while the enable
//! button is held; letting it go commands zero in the next send period and the robot comes to
//! rest; a gamepad gone silent, or unplugged, stops it; the e-stop button e-stops. Prints the
//! figures.
//!
//! Needs /dev/uinput (and evdev's /dev/input nodes): this host's kernel has none, so the test
//! is ignored in the normal run and runs inside the VM of deploy/vcan/run-tests.sh, which loads
//! `uinput`. Where /dev/uinput is missing it fails, naming it.

mod teleop_support;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use e2e::*;
use evdev::uinput::VirtualDevice;
use evdev::{
    AbsInfo, AbsoluteAxisCode, AttributeSet, EventType, InputEvent, KeyCode, UinputAbsSetup,
};
use ipc_types::Mode;
use teleop_support::*;

const STICK_MIN: i32 = -32768;
const STICK_MAX: i32 = 32767;

/// A gamepad as the kernel's xpad driver presents one: face buttons, shoulders, select/start/
/// mode, two sticks of 16 bits with a small flat.
fn virtual_pad() -> (VirtualDevice, PathBuf) {
    assert!(
        Path::new("/dev/uinput").exists(),
        "/dev/uinput is missing: load the uinput module (`modprobe uinput`) or run \
         deploy/vcan/run-tests.sh, which runs this test in a VM that has it"
    );
    let mut keys = AttributeSet::<KeyCode>::new();
    for k in [
        KeyCode::BTN_SOUTH,
        KeyCode::BTN_EAST,
        KeyCode::BTN_NORTH,
        KeyCode::BTN_WEST,
        KeyCode::BTN_TL,
        KeyCode::BTN_TR,
        KeyCode::BTN_SELECT,
        KeyCode::BTN_START,
        KeyCode::BTN_MODE,
    ] {
        keys.insert(k);
    }
    let mut builder = VirtualDevice::builder()
        .expect("opening /dev/uinput")
        .name("balanced test gamepad")
        .with_keys(&keys)
        .unwrap();
    for axis in [
        AbsoluteAxisCode::ABS_X,
        AbsoluteAxisCode::ABS_Y,
        AbsoluteAxisCode::ABS_RX,
        AbsoluteAxisCode::ABS_RY,
    ] {
        let info = AbsInfo::new(0, STICK_MIN, STICK_MAX, 16, 128, 0);
        builder = builder
            .with_absolute_axis(&UinputAbsSetup::new(axis, info))
            .unwrap();
    }
    let mut pad = builder.build().expect("creating the virtual gamepad");
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let node = pad
            .enumerate_dev_nodes_blocking()
            .ok()
            .and_then(|mut nodes| nodes.find_map(|n| n.ok()))
            .filter(|p| p.exists());
        if let Some(path) = node {
            return (pad, path);
        }
        assert!(
            Instant::now() < deadline,
            "the virtual gamepad has no /dev/input/event node (is the evdev module loaded?)"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn button(pad: &mut VirtualDevice, key: KeyCode, down: bool) -> u64 {
    let t = monotonic_ns();
    pad.emit(&[InputEvent::new(EventType::KEY.0, key.0, down as i32)])
        .expect("emitting a button");
    t
}

fn stick(pad: &mut VirtualDevice, axis: AbsoluteAxisCode, value: i32) {
    pad.emit(&[InputEvent::new(EventType::ABSOLUTE.0, axis.0, value)])
        .expect("emitting an axis");
}

fn drive(system: &System, log: &str, device: Option<&Path>) -> Proc {
    let mut args = vec!["--prefix", &system.name, "drive", "--gamepad"];
    let device = device.map(|d| d.to_str().unwrap().to_string());
    if let Some(d) = &device {
        args.push(d);
    }
    // No terminal: gamepad driving needs none.
    Proc::spawn(
        "balanced-monitor",
        &binary("balanced-monitor"),
        &args,
        system.dir.join(log),
    )
}

fn wait_for_log(p: &Proc, needle: &str, timeout: Duration) -> bool {
    wait_for(timeout, || p.log().contains(needle))
}

/// Keeps the gamepad talking (a still stick says nothing, and silence stops the drive) with
/// a jitter inside the dead zone, until the robot moves at speed; the time of the last event.
fn keep_driving(pad: &mut VirtualDevice, collector: &Collector, log: &Proc) -> Instant {
    let start = Instant::now();
    let mut jitter = 0;
    loop {
        jitter = 100 - jitter;
        stick(pad, AbsoluteAxisCode::ABS_RY, jitter);
        let last = Instant::now();
        let rec = collector.snapshot();
        if rec.states.last().is_some_and(|s| s.v_ref >= 0.2) && true_speed(&rec) >= 0.1 {
            return last;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the robot did not speed up: {:?}, true v {:.3}, {} velocity commands\n{}",
            rec.states
                .last()
                .map(|s| (s.mode, s.v_ref, s.lease, s.lease_age_us)),
            true_speed(&rec),
            velocity_inputs(&rec, 0, u64::MAX).len(),
            log.log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// After `t0_ns`: the robot at rest, the figures printed; the zero's delay after `t0_ns`.
/// `next`: the zero must be the next command the loop takes after `t0_ns` (after at most one
/// renewal sent before the stop was seen).
fn stopped(
    what: &str,
    system: &System,
    collector: &Collector,
    t0_ns: u64,
    next: bool,
) -> (Stop, Option<f64>) {
    let rest = wait_for_rest(
        collector,
        Duration::from_secs(10),
        Duration::from_millis(500),
    );
    let rec = collector.snapshot();
    let stop = stop_after(&rec, t0_ns);
    let inputs = velocity_inputs(&rec, t0_ns, u64::MAX);
    let zero_at = inputs.iter().position(|i| i.1 == 0.0 && i.2 == 0.0);
    let zero = zero_at.map(|i| (inputs[i].0 - t0_ns) as f64 * 1e-9);
    println!(
        "{what}: at {:.3} m/s (v_ref {:.3}): zero reached the loop after {zero:.3?} s, \
         reference at zero after {:.3} s, robot at rest (|v| < {REST_SPEED} m/s) after {:.3} s, \
         {:.3} m on",
        stop.speed_at_start,
        stop.v_ref_at_start,
        stop.ref_to_zero_s,
        stop.time_to_rest_s,
        stop.distance_m
    );
    assert!(rest, "{what}: not at rest\n{}", system.logs());
    let Some(at) = zero_at else {
        panic!("{what}: no zero velocity: {inputs:?}");
    };
    assert!(
        inputs[at..].iter().all(|i| i.1 == 0.0 && i.2 == 0.0),
        "{what}: motion commanded after the zero: {inputs:?}"
    );
    if next {
        // The next command, but for one renewal that may have been on its way already.
        assert!(
            at <= 1,
            "{what}: the zero was not the next command: {inputs:?}"
        );
    }
    (stop, zero)
}

#[test]
#[ignore = "needs /dev/uinput: deploy/vcan/run-tests.sh runs it in a VM that has it"]
fn a_gamepad_drives_only_while_enable_is_held_and_a_silent_or_lost_one_stops_the_robot() {
    let (mut pad, node) = virtual_pad();
    // The emulated VM this runs in can starve the drive for longer than the shipped lease of
    // 500 ms (the lease then stops the robot, as it should); the lease at its bound, 2 s.
    let (system, collector) = start_with(
        "teleop_pad",
        &[(
            "velocity_lease_ms = 500.0",
            "velocity_lease_ms = 2000.0".into(),
        )],
    );

    // Without a device named: the first gamepad, named in the log.
    let mut d = drive(&system, "drive-find.log", None);
    assert!(
        wait_for_log(&d, "ready: ", Duration::from_secs(60)),
        "not ready\n{}",
        d.log()
    );
    assert!(
        d.log().contains(&format!("gamepad {}", node.display())),
        "{}",
        d.log()
    );

    // The stick forward without the enable button: nothing is sent.
    std::thread::sleep(Duration::from_millis(500));
    let t_stick = monotonic_ns();
    stick(&mut pad, AbsoluteAxisCode::ABS_Y, STICK_MIN);
    std::thread::sleep(Duration::from_millis(1000));
    assert!(
        velocity_inputs(&collector.snapshot(), t_stick, u64::MAX).is_empty(),
        "commands without the enable button"
    );

    // Enable held: the robot moves forward; a turn on the right stick turns it left.
    let start = *collector.snapshot().truth.last().unwrap();
    button(&mut pad, KeyCode::BTN_TL, true);
    stick(&mut pad, AbsoluteAxisCode::ABS_RX, STICK_MIN / 4);
    keep_driving(&mut pad, &collector, &d);
    // A second more at speed, the gamepad kept talking.
    for i in 0..20 {
        stick(&mut pad, AbsoluteAxisCode::ABS_RY, 100 * (i % 2));
        std::thread::sleep(Duration::from_millis(50));
    }
    let rec = collector.snapshot();
    let s = rec.states.last().unwrap();
    assert!(s.v_ref > 0.25 && s.v_ref <= 0.3 + 1e-9, "v_ref {}", s.v_ref);
    assert!(
        s.omega_ref > 0.1,
        "ω_ref {} (stick left = turn left)",
        s.omega_ref
    );
    let now = rec.truth.last().unwrap();
    let forward = (now.x_world - start.x_world) * start.delta.cos()
        + (now.y_world - start.y_world) * start.delta.sin();
    assert!(forward > 0.1, "moved {forward:.3} m forward");

    // Enable released: zero in the next send period, no ramp; at rest within the bound.
    let t_release = button(&mut pad, KeyCode::BTN_TL, false);
    let (stop, zero) = stopped("enable released", &system, &collector, t_release, true);
    assert!(zero.is_some(), "no zero after the release");
    let accel = config_number(&system, "accel_limit_m_s2").unwrap_or(0.5);
    let lease_s = config_number(&system, "velocity_lease_ms").unwrap_or(500.0) * 1e-3;
    let bound = 1.1 * (lease_s + stop.v_ref_at_start / accel);
    assert!(
        stop.ref_to_zero_s <= bound,
        "the reference at zero after {:.3} s (bound {bound:.3} s)",
        stop.ref_to_zero_s
    );

    // Silence with enable held: stopped after --gamepad-silence-ms (1 s), until pressed again.
    stick(&mut pad, AbsoluteAxisCode::ABS_RX, 0);
    button(&mut pad, KeyCode::BTN_TL, true);
    let last = keep_driving(&mut pad, &collector, &d);
    let t_last = monotonic_ns() - last.elapsed().as_nanos() as u64;
    let (_, zero) = stopped(
        "gamepad silent (from its last event)",
        &system,
        &collector,
        t_last,
        false,
    );
    assert!(
        zero.is_some_and(|z| z >= 1.0),
        "stopped before the silence timeout: {zero:?}"
    );
    assert!(d.log().contains("said nothing for 1000 ms"), "{}", d.log());
    let t_after = monotonic_ns();
    stick(&mut pad, AbsoluteAxisCode::ABS_Y, STICK_MIN + 1);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        velocity_inputs(&collector.snapshot(), t_after, u64::MAX).is_empty(),
        "moving again without a fresh press"
    );

    // Unplugged mid-drive: zero, the program ends saying so (exit 1).
    button(&mut pad, KeyCode::BTN_TL, false);
    button(&mut pad, KeyCode::BTN_TL, true);
    keep_driving(&mut pad, &collector, &d);
    let t_unplug = monotonic_ns();
    drop(pad);
    let (_, zero) = stopped("unplugged", &system, &collector, t_unplug, true);
    assert!(zero.is_some(), "no zero after the unplug");
    let status = d.wait(Duration::from_secs(5));
    assert_eq!(status.and_then(|s| s.code()), Some(1), "{}", d.log());
    assert!(d.log().contains("lost"), "{}", d.log());

    // A device named, the e-stop button: the daemon e-stops.
    let (mut pad, node) = virtual_pad();
    let mut d = drive(&system, "drive-path.log", Some(&node));
    assert!(
        wait_for_log(&d, "ready: ", Duration::from_secs(60)),
        "{}",
        d.log()
    );
    assert!(d.log().contains("hold BTN_TL to drive"), "{}", d.log());
    std::thread::sleep(Duration::from_millis(300));
    button(&mut pad, KeyCode::BTN_SELECT, true);
    assert!(
        collector.wait_for_mode(Mode::Disarmed, Duration::from_secs(5)),
        "the e-stop button did not e-stop\n{}",
        system.logs()
    );
    d.signal(libc::SIGTERM);
    let status = d.wait(Duration::from_secs(5));
    assert!(status.is_some_and(|s| s.success()), "{}", d.log());
    drop(system);
}

#[test]
fn a_named_gamepad_that_is_missing_is_refused_naming_it() {
    let out = std::process::Command::new(binary("balanced-monitor"))
        .args(["drive", "--gamepad", "/dev/input/event-none"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("gamepad /dev/input/event-none"), "{text}");
    let out = std::process::Command::new(binary("balanced-monitor"))
        .args(["drive", "--gamepad", "--enable-button", "BTN_NOPE"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(
        text.contains("BTN_NOPE") && text.contains("--enable-button"),
        "{text}"
    );
}
