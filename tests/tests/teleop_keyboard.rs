//! `balanced-monitor drive` from the keyboard, under a real pseudo-terminal, against a real
//! daemon and simulator on the shm bus: a held key (its bytes at auto-repeat rate) drives the
//! robot, the keys stopping bring it to rest and the commands to an end; every way the program
//! can end leaves the robot at rest and the terminal as it was; without a terminal it refuses
//! and sends nothing. Prints the figures: time to rest and distance, and the latency from a
//! key's byte to the reference moving.

mod teleop_support;

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use e2e::*;
use portable_pty::{native_pty_system, Child, CommandBuilder, MasterPty, PtySize};
use teleop_support::*;

/// The tests take turns: two real-time daemon/simulator pairs at once on a 2-core machine miss
/// deadlines.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The auto-repeat of a common desktop: 500 ms delay, 30 Hz.
const REPEAT_DELAY: Duration = Duration::from_millis(500);
const REPEAT_INTERVAL: Duration = Duration::from_millis(33);

/// `balanced-monitor drive` in a pseudo-terminal of its own (its controlling terminal).
struct Drive {
    child: Box<dyn Child + Send + Sync>,
    master: Option<Box<dyn MasterPty + Send>>,
    writer: Arc<Mutex<Option<Box<dyn Write + Send>>>>,
    output: Arc<Mutex<Vec<u8>>>,
    /// Tells the reader to let go of its copy of the master side.
    closing: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
}

impl Drive {
    /// Starts it; the terminal answers the keyboard-protocol query as a terminal without the
    /// kitty protocol does (device attributes only), so key releases never come.
    fn start(prefix: &str, extra: &[&str]) -> Self {
        Self::start_as(prefix, extra, false)
    }

    /// [`Drive::start`]; with `kitty` the terminal says it speaks the kitty keyboard protocol.
    fn start_as(prefix: &str, extra: &[&str], kitty: bool) -> Self {
        let pair = native_pty_system()
            .openpty(PtySize {
                rows: 40,
                cols: 160,
                pixel_width: 0,
                pixel_height: 0,
            })
            .expect("a pseudo-terminal");
        let mut cmd = CommandBuilder::new(binary("balanced-monitor"));
        cmd.args(["--prefix", prefix, "drive"]);
        cmd.args(extra);
        let child = pair.slave.spawn_command(cmd).expect("starting drive");
        drop(pair.slave);
        let writer = Arc::new(Mutex::new(Some(pair.master.take_writer().unwrap())));
        let output = Arc::new(Mutex::new(Vec::new()));
        let mut read = pair.master.try_clone_reader().unwrap();
        let fd = pair.master.as_raw_fd().expect("the master's descriptor");
        let closing = Arc::new(AtomicBool::new(false));
        let (w, o, c) = (
            Arc::clone(&writer),
            Arc::clone(&output),
            Arc::clone(&closing),
        );
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            let mut answered = false;
            while !c.load(Ordering::Relaxed) {
                // Reads only what is there, so that the loop sees `closing` within 20 ms.
                let mut pfd = libc::pollfd {
                    fd,
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: poll(2) on one valid pollfd.
                if unsafe { libc::poll(&mut pfd, 1, 20) } <= 0 {
                    continue;
                }
                let n = match read.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                let mut out = o.lock().unwrap();
                out.extend_from_slice(&buf[..n]);
                // crossterm asks `CSI ? u` then `CSI c`: answer the second only.
                if !answered && out.windows(3).any(|x| x == b"\x1b[c") {
                    answered = true;
                    if let Some(w) = w.lock().unwrap().as_mut() {
                        let answer: &[u8] = if kitty {
                            b"\x1b[?0u\x1b[?62;22c"
                        } else {
                            b"\x1b[?62;22c"
                        };
                        let _ = w.write_all(answer);
                        let _ = w.flush();
                    }
                }
            }
        });
        let d = Self {
            child,
            master: Some(pair.master),
            writer,
            output,
            closing,
            reader: Some(reader),
        };
        assert!(
            d.wait_for_screen("commanded", Duration::from_secs(10)),
            "the drive screen did not appear:\n{}",
            d.tail()
        );
        d
    }

    fn text(&self) -> String {
        String::from_utf8_lossy(&self.output.lock().unwrap()).to_string()
    }

    /// The end of the output, for failure messages.
    fn tail(&self) -> String {
        let text = self.text();
        let start = text
            .char_indices()
            .map(|(i, _)| i)
            .find(|i| text.len() - i <= 1500)
            .unwrap_or(0);
        format!("…{:?}", &text[start..])
    }

    fn wait_for_screen(&self, needle: &str, timeout: Duration) -> bool {
        wait_for(timeout, || self.text().contains(needle))
    }

    /// Writes `bytes` as typed; the CLOCK_MONOTONIC time just before.
    fn type_bytes(&self, bytes: &[u8]) -> u64 {
        let t = monotonic_ns();
        if let Some(w) = self.writer.lock().unwrap().as_mut() {
            let _ = w.write_all(bytes);
            let _ = w.flush();
        }
        t
    }

    fn pid(&self) -> i32 {
        self.child.process_id().expect("a pid") as i32
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.pid(), sig);
        }
    }

    /// Closes the terminal's master side, every copy of it: the line hangs up, as when an ssh
    /// link drops.
    fn hang_up(&mut self) {
        self.closing.store(true, Ordering::Relaxed);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        self.writer.lock().unwrap().take();
        self.master.take();
    }

    /// Waits for its exit; its exit code (None when killed by a signal or still running).
    fn wait(&mut self, timeout: Duration) -> Result<Option<u32>, String> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            match self.child.try_wait() {
                Ok(Some(status)) => {
                    return Ok(status.signal().is_none().then(|| status.exit_code()))
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => return Err(e.to_string()),
            }
        }
        let tail = self.tail();
        let _ = self.child.kill();
        Err(format!("still running after {timeout:?}\n{tail}"))
    }

    /// The terminal is back in cooked mode with echo, as before the program.
    fn terminal_restored(&self) -> bool {
        let Some(fd) = self.master.as_ref().and_then(|m| m.as_raw_fd()) else {
            return false;
        };
        // SAFETY: tcgetattr into a zeroed termios on an open descriptor.
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        (unsafe { libc::tcgetattr(fd, &mut t) } == 0)
            && t.c_lflag & libc::ICANON != 0
            && t.c_lflag & libc::ECHO != 0
    }
}

impl Drop for Drive {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.hang_up();
    }
}

/// Holds a key as a terminal sends it: one byte, the repeat delay, then repeats, until stopped.
struct Holding {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<u64>>,
}

impl Holding {
    fn start(drive: &Drive, byte: u8) -> Self {
        let writer = Arc::clone(&drive.writer);
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let send = || {
                let t = monotonic_ns();
                if let Some(w) = writer.lock().unwrap().as_mut() {
                    let _ = w.write_all(&[byte]);
                    let _ = w.flush();
                }
                t
            };
            let mut last = send();
            let mut next = Instant::now() + REPEAT_DELAY;
            while !s.load(Ordering::Relaxed) {
                if Instant::now() >= next {
                    last = send();
                    next += REPEAT_INTERVAL;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            last
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }

    /// Lets go; the time of the last byte.
    fn release(mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Holding {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn wait_for_speed(collector: &Collector, v_ref: f64, v_true: f64) -> bool {
    collector.wait_until(Duration::from_secs(5), |rec| {
        rec.states.last().is_some_and(|s| s.v_ref >= v_ref) && true_speed(rec) >= v_true
    })
}

fn print_stop(what: &str, stop: &Stop) {
    println!(
        "{what}: at {:.3} m/s (v_ref {:.3}): reference at zero after {:.3} s, robot at rest \
         (|v| < {REST_SPEED} m/s) after {:.3} s, {:.3} m on",
        stop.speed_at_start,
        stop.v_ref_at_start,
        stop.ref_to_zero_s,
        stop.time_to_rest_s,
        stop.distance_m
    );
}

#[test]
fn a_held_key_drives_letting_go_brings_it_to_rest_and_without_a_terminal_nothing_is_sent() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (system, collector) = start("teleop_keys");
    let prefix = system.name.clone();

    // Not a terminal: refused with exit 2, naming it, and nothing sent.
    let t0 = monotonic_ns();
    let out = Command::new(binary("balanced-monitor"))
        .args(["--prefix", &prefix, "drive"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(
        text.contains("standard input is not a terminal") && text.contains("nothing was sent"),
        "{text}"
    );
    std::thread::sleep(Duration::from_millis(200));
    let rec = collector.snapshot();
    assert!(
        velocity_inputs(&rec, t0, u64::MAX).is_empty(),
        "a velocity command reached the daemon"
    );

    // Hold W for 2.5 s.
    let mut drive = Drive::start(&prefix, &[]);
    let x0 = collector.snapshot().truth.last().unwrap().x_world;
    let held = Holding::start(&drive, b'w');
    assert!(
        wait_for_speed(&collector, 0.2, 0.1),
        "the robot did not speed up\n{}\n{}",
        drive.tail(),
        system.logs()
    );
    std::thread::sleep(Duration::from_millis(1000));
    let rec = collector.snapshot();
    let moving = rec.states.last().unwrap();
    assert!(
        moving.v_ref > 0.25 && moving.v_ref <= 0.3 + 1e-9,
        "v_ref {} (the default maximum is 0.3)",
        moving.v_ref
    );
    let x1 = rec.truth.last().unwrap().x_world;
    assert!(x1 - x0 > 0.2, "moved {:.3} m forward", x1 - x0);

    // Let go: the key times out (150 ms after the last repeat), the reference ramps down, one
    // zero, then no more commands.
    let t_release = held.release();
    assert!(
        wait_for_rest(
            &collector,
            Duration::from_secs(8),
            Duration::from_millis(500)
        ),
        "not at rest after letting go\n{}",
        drive.tail()
    );
    let rec = collector.snapshot();
    let stop = stop_after(&rec, t_release);
    print_stop("key let go", &stop);
    let inputs = velocity_inputs(&rec, t_release, u64::MAX);
    let last = *inputs.last().expect("commands after the last key");
    assert_eq!((last.1, last.2), (0.0, 0.0), "the stream ends with a zero");
    assert_eq!(
        inputs.iter().filter(|i| i.1 == 0.0).count(),
        1,
        "one zero: {inputs:?}"
    );
    let quiet_from = monotonic_ns();
    std::thread::sleep(Duration::from_millis(1000));
    assert!(
        velocity_inputs(&collector.snapshot(), quiet_from, u64::MAX).is_empty(),
        "commands at rest"
    );
    println!(
        "key let go: {} commands from the last repeat to the zero, the last {:.3} s after it",
        inputs.len(),
        (last.0 - t_release) as f64 * 1e-9
    );

    // Latency: a key's byte to the reference moving, from rest, each ended with space (stop).
    let mut latencies = Vec::new();
    for trial in 0..20 {
        let key = if trial % 2 == 0 { b'w' } else { b's' };
        let t_key = drive.type_bytes(&[key]);
        let moved = collector.wait_until(Duration::from_secs(3), |rec| {
            rec.states
                .iter()
                .rev()
                .take_while(|s| s.t_ns > t_key)
                .any(|s| s.v_ref != 0.0)
        });
        assert!(
            moved,
            "trial {trial}: the reference did not move\n{}",
            drive.tail()
        );
        let rec = collector.snapshot();
        let first = rec
            .states
            .iter()
            .find(|s| s.t_ns > t_key && s.v_ref != 0.0)
            .unwrap();
        latencies.push((first.t_ns - t_key) as f64 * 1e-6);
        drive.type_bytes(b" ");
        assert!(
            wait_for_rest(
                &collector,
                Duration::from_secs(5),
                Duration::from_millis(200)
            ),
            "trial {trial}: not at rest after space"
        );
    }
    let (p50, p99) = p50_p99(&mut latencies);
    println!(
        "key byte → reference moving: p50 {p50:.1} ms, p99 {p99:.1} ms over {} presses",
        latencies.len()
    );

    // q: zero, the terminal restored (cooked mode, alternate screen left, cursor shown), exit 0.
    drive.type_bytes(b"q");
    assert_eq!(
        drive.wait(Duration::from_secs(5)),
        Ok(Some(0)),
        "{}",
        drive.text()
    );
    let text = drive.text();
    assert!(drive.terminal_restored(), "raw mode left on");
    assert!(
        text.contains("\x1b[?1049l") && text.contains("\x1b[?25h"),
        "alternate screen or cursor not restored"
    );
    assert!(
        text.contains("quit: zero velocity sent and accepted"),
        "{}",
        drive.tail()
    );

    // A terminal with the kitty keyboard protocol: press, repeats and a release as escape
    // codes; the release starts the ramp down at once, with no hold timeout.
    let drive = Drive::start_as(&prefix, &[], true);
    assert!(
        drive.wait_for_screen("(key releases reported)", Duration::from_secs(5)),
        "the protocol was not taken up\n{}",
        drive.tail()
    );
    assert!(
        drive.text().contains("\x1b[>11u"),
        "flags 1 | 2 | 8 not pushed"
    );
    drive.type_bytes(b"\x1b[119u");
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(2000) {
        std::thread::sleep(REPEAT_INTERVAL);
        drive.type_bytes(b"\x1b[119;1:2u");
    }
    let rec = collector.snapshot();
    assert!(
        rec.states.last().unwrap().v_ref > 0.25,
        "kitty: did not drive"
    );
    let t_release = drive.type_bytes(b"\x1b[119;1:3u");
    assert!(
        wait_for_rest(
            &collector,
            Duration::from_secs(8),
            Duration::from_millis(500)
        ),
        "kitty: not at rest after the release\n{}",
        drive.tail()
    );
    let rec = collector.snapshot();
    print_stop("kitty release", &stop_after(&rec, t_release));
    let inputs = velocity_inputs(&rec, t_release, u64::MAX);
    let at_max = inputs.iter().filter(|i| i.1 >= 0.3 - 1e-9).count();
    // Without release events the key would stay held 150 ms more: three commands at 0.3.
    assert!(
        at_max <= 1,
        "kitty: {at_max} commands at the maximum after the release"
    );
    assert_eq!(inputs.last().map(|i| (i.1, i.2)), Some((0.0, 0.0)));
    drive.type_bytes(b"\x1b[113u");
    drop(system);
}

/// Drives forward until the robot moves, then ends the program with `end`; the stop's figures.
fn drive_then(
    collector: &Collector,
    prefix: &str,
    what: &str,
    extra: &[&str],
    end: impl FnOnce(&mut Drive) -> u64,
) -> (Drive, Stop, Option<f64>) {
    let mut drive = Drive::start(prefix, extra);
    let held = Holding::start(&drive, b'w');
    assert!(
        wait_for_speed(collector, 0.2, 0.1),
        "{what}: the robot did not speed up\n{}",
        drive.tail()
    );
    let t_end = end(&mut drive);
    // The key stays held (its bytes keep coming) until the robot is at rest or the test fails.
    let rest = wait_for_rest(
        collector,
        Duration::from_secs(8),
        Duration::from_millis(500),
    );
    drop(held);
    let rec = collector.snapshot();
    let stop = stop_after(&rec, t_end);
    print_stop(what, &stop);
    assert!(rest, "{what}: not at rest\n{}", drive.tail());
    let zero = velocity_inputs(&rec, t_end, u64::MAX)
        .into_iter()
        .find(|i| i.1 == 0.0 && i.2 == 0.0)
        .map(|i| (i.0 - t_end) as f64 * 1e-9);
    (drive, stop, zero)
}

/// The zero of the way out reached the loop at once, not at the end of a ramp: a key timing
/// out would put it 150 ms + 0.6 s after (the panic's moment is only known to within the
/// program's start-up, hence the margin).
fn zero_at_once(what: &str, zero: Option<f64>) {
    println!("{what}: the zero reached the loop {zero:.3?} s after");
    assert!(
        zero.is_some_and(|z| z < 0.5),
        "{what}: no zero velocity within 0.5 s: {zero:?}"
    );
}

#[test]
fn every_way_the_program_ends_leaves_the_robot_at_rest_and_the_terminal_restored() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (system, collector) = start("teleop_ends");
    let prefix = system.name.clone();

    // Ctrl-C (a key in raw mode), SIGTERM, SIGHUP: zero sent, terminal restored, exit 0.
    for (what, how) in [
        ("Ctrl-C", 0),
        ("SIGTERM", libc::SIGTERM),
        ("SIGHUP", libc::SIGHUP),
    ] {
        let (mut drive, _, zero) = drive_then(&collector, &prefix, what, &[], |d| {
            if how == 0 {
                d.type_bytes(b"\x03")
            } else {
                let t = monotonic_ns();
                d.signal(how);
                t
            }
        });
        zero_at_once(what, zero);
        assert_eq!(drive.wait(Duration::from_secs(5)), Ok(Some(0)), "{what}");
        assert!(drive.terminal_restored(), "{what}: raw mode left on");
        assert!(
            drive.text().contains("zero velocity sent and accepted"),
            "{what}: {}",
            drive.tail()
        );
    }

    // The line hung up (the ssh link dropped): zero sent, whatever the terminal says after.
    let (mut drive, _, zero) = drive_then(&collector, &prefix, "hang-up", &[], |d| {
        let t = monotonic_ns();
        d.hang_up();
        t
    });
    zero_at_once("hang-up", zero);
    let code = drive.wait(Duration::from_secs(5));
    assert!(
        matches!(code, Ok(Some(0 | 1))),
        "hang-up: {code:?} (SIGHUP or the terminal's error)"
    );

    // A panic: the hook sends the zero and restores the terminal; exit 101.
    let t_start = Instant::now();
    let (mut drive, _, zero) = drive_then(
        &collector,
        &prefix,
        "panic",
        &["--panic-after-ms", "5000"],
        |_| {
            let left = Duration::from_millis(5000).saturating_sub(t_start.elapsed());
            let t = monotonic_ns() + left.as_nanos() as u64;
            std::thread::sleep(left);
            t
        },
    );
    zero_at_once("panic", zero);
    assert_eq!(drive.wait(Duration::from_secs(5)), Ok(Some(101)), "panic");
    assert!(drive.terminal_restored(), "panic: raw mode left on");
    let text = drive.text();
    assert!(
        text.contains("panicked: zero velocity sent (accepted)")
            && text.contains("\x1b[?1049l")
            && text.contains("\x1b[?25h"),
        "panic: {}",
        drive.tail()
    );

    // SIGKILL: nothing runs in the program; the daemon's lease stops the robot.
    let (mut drive, stop, zero) = drive_then(&collector, &prefix, "SIGKILL", &[], |d| {
        let t = monotonic_ns();
        d.signal(libc::SIGKILL);
        t
    });
    assert_eq!(drive.wait(Duration::from_secs(5)), Ok(None), "SIGKILL");
    assert_eq!(zero, None, "SIGKILL: a zero came from somewhere");
    let bound = lease_stop_bound_s(&system, stop.v_ref_at_start);
    assert!(
        stop.ref_to_zero_s <= bound,
        "SIGKILL: the reference reached zero after {:.3} s (bound {bound:.3} s)",
        stop.ref_to_zero_s
    );
    drop(system);
}
