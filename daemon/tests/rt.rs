//! The daemon's real-time thread set-up: SCHED_FIFO / affinity / mlockall with and without
//! privileges, and no allocation in the per-cycle calls (timer, statistics, their hand-off).
//! The timer's arithmetic and the calls themselves are tested in the `os` crate.

use std::os::unix::process::CommandExt;
use std::process::Command;

use daemon::loop_stats::{stats_handoff, LoopStats};
use daemon::rt::{
    make_current_thread_realtime, spawn_realtime, Outcome, RtError, RtPart, RtSettings,
};
use os::clock::{FakeClock, MonotonicClock};
use os::thread::{current_affinity, current_fifo_priority};
use os::timer::PeriodicTimer;

// ---- counting allocator ---------------------------------------------------------------------

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    alloc_count::allocations_during(f).1
}

const MS: u64 = 1_000_000;

// ---- no allocation in the cycle -------------------------------------------------------------

#[test]
fn the_counter_sees_an_allocation() {
    let n = allocations_during(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(n, 1);
}

#[test]
fn wait_next_recording_and_publishing_allocate_nothing() {
    let mut timer = PeriodicTimer::new(100_000, MonotonicClock).unwrap();
    let fake = FakeClock::new(0);
    let mut fake_timer = PeriodicTimer::new(MS, &fake).unwrap();
    let mut stats = LoopStats::new(100_000);
    let (mut writer, reader) = stats_handoff(&stats);
    let n = allocations_during(|| {
        for k in 0..200u64 {
            let tick = timer.wait_next();
            stats.record_tick(&tick);
            stats.record_compute(k * 1000);
            stats.record_sensor_to_actuation(k * 2000);
            stats.counters.frames_in += 4;
            writer.publish(&stats);
            let fake_tick = fake_timer.wait_next();
            fake.advance(fake_tick.seq % 3 * MS);
            std::hint::black_box(reader.try_read());
        }
    });
    assert_eq!(n, 0, "the cycle allocated {n} times");
    assert_eq!(reader.read().cycles, 200);
}

// ---- real-time setup ------------------------------------------------------------------------

/// Whether this process holds capability number `cap` (CapEff in /proc/self/status).
fn has_cap(cap: u32) -> bool {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let hex = status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .unwrap()
        .trim();
    u64::from_str_radix(hex, 16).unwrap() & (1 << cap) != 0
}

const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

fn has_cap_sys_nice() -> bool {
    has_cap(CAP_SYS_NICE)
}

/// The first CPU this process may use (a container's cpuset need not include CPU 0).
fn first_cpu() -> usize {
    current_affinity().unwrap()[0]
}

fn settings(priority: u8) -> RtSettings {
    RtSettings {
        priority,
        cpu: Some(first_cpu()),
        require_rt: false,
        lock_memory: false,
        prefault_stack_bytes: 256 * 1024,
    }
}

#[test]
fn realtime_setup_applies_what_it_reports() {
    let handle = spawn_realtime("rt-test", 2 << 20, settings(10), |result| {
        (result, current_fifo_priority(), current_affinity().unwrap())
    })
    .unwrap();
    let (result, fifo, affinity) = handle.join().unwrap();
    let report = result.unwrap();
    assert_eq!(report.affinity, Outcome::Applied);
    assert_eq!(affinity, vec![first_cpu()]);
    assert_eq!(report.memory_lock, Outcome::NotRequested);
    assert_eq!(report.prefaulted_stack_bytes, 256 * 1024);
    match &report.scheduling {
        Outcome::Applied => assert_eq!(fifo, Some(10)),
        Outcome::Degraded { reason } => {
            assert_eq!(fifo, None);
            assert!(reason.contains("EPERM"), "{reason}");
        }
        Outcome::NotRequested => panic!("scheduling is always requested"),
    }
    if has_cap_sys_nice() {
        assert_eq!(
            report.scheduling,
            Outcome::Applied,
            "CAP_SYS_NICE allows SCHED_FIFO"
        );
    }
}

#[test]
fn invalid_settings_are_errors_whatever_the_privileges() {
    for priority in [0, 100] {
        assert_eq!(
            make_current_thread_realtime(&settings(priority)),
            Err(RtError::InvalidPriority(priority))
        );
    }
    let mut s = settings(10);
    s.cpu = Some(100_000);
    assert!(matches!(
        make_current_thread_realtime(&s),
        Err(RtError::InvalidCpu { cpu: 100_000, .. })
    ));
}

#[test]
fn a_prefault_larger_than_the_stack_is_refused_instead_of_crashing() {
    let handle = spawn_realtime(
        "rt-small",
        256 * 1024,
        RtSettings {
            prefault_stack_bytes: 1 << 20,
            ..settings(10)
        },
        |result| result,
    )
    .unwrap();
    match handle.join().unwrap() {
        Err(RtError::StackTooSmall {
            requested,
            available,
        }) => {
            assert_eq!(requested, 1 << 20);
            assert!(available < 256 * 1024);
        }
        other => panic!("expected StackTooSmall, got {other:?}"),
    }
}

/// Marker a child prints once all of its checks have passed.
const CHILD_PASSED: &str = "child-checks-passed";
const CHILD_ENV: &str = "BALANCED_RT_TEST_CHILD";

/// Runs one of this binary's `child_*` tests in a fresh process (memory locking is process-wide,
/// and privileges cannot be regained once dropped). With `drop_privileges`, RLIMIT_RTPRIO and
/// RLIMIT_MEMLOCK are 0 and the child has neither CAP_SYS_NICE nor CAP_IPC_LOCK: RT is then
/// never permitted.
fn run_child(test: &str, drop_privileges: bool) {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, test);
    if drop_privileges {
        // SAFETY: only async-signal-safe syscalls (setrlimit, prctl) run between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                let zero = libc::rlimit {
                    rlim_cur: 0,
                    rlim_max: 0,
                };
                for resource in [libc::RLIMIT_RTPRIO, libc::RLIMIT_MEMLOCK] {
                    if libc::setrlimit(resource, &zero) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                // Root regains every capability in the bounding set at exec: take the two out.
                // (Staying root keeps the test binary executable wherever it was built.)
                if libc::geteuid() == 0 {
                    for cap in [CAP_SYS_NICE, CAP_IPC_LOCK] {
                        if libc::prctl(libc::PR_CAPBSET_DROP, cap as libc::c_ulong, 0, 0, 0) != 0 {
                            return Err(std::io::Error::last_os_error());
                        }
                    }
                }
                Ok(())
            });
        }
    }
    let out = cmd.output().expect("the test binary runs as a child");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.contains(CHILD_PASSED),
        "child {test} failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
}

/// True when this process was started by `run_child` for `test`.
fn is_child(test: &str) -> bool {
    std::env::var(CHILD_ENV).is_ok_and(|t| t == test)
}

fn vm_locked_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmLck:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn memory_locking_applies_what_it_reports() {
    run_child("child_locks_memory", false);
}

/// The half of the test above that runs in its own process; does nothing when run directly.
#[test]
fn child_locks_memory() {
    if !is_child("child_locks_memory") {
        return;
    }
    let report = make_current_thread_realtime(&RtSettings {
        lock_memory: true,
        ..settings(10)
    })
    .unwrap();
    match &report.memory_lock {
        Outcome::Applied => assert!(vm_locked_kib() > 0, "mlockall reported but nothing locked"),
        Outcome::Degraded { reason } => {
            assert_eq!(vm_locked_kib(), 0);
            assert!(reason.contains("RLIMIT_MEMLOCK"), "{reason}");
        }
        Outcome::NotRequested => panic!("memory locking was requested"),
    }
    if has_cap(CAP_IPC_LOCK) {
        assert_eq!(
            report.memory_lock,
            Outcome::Applied,
            "CAP_IPC_LOCK allows mlockall"
        );
    }
    println!("{CHILD_PASSED}");
}

#[test]
fn without_privileges_rt_degrades_or_fails_as_configured() {
    run_child("child_unprivileged", true);
}

/// The half of the test above that runs unprivileged; does nothing when run directly.
#[test]
fn child_unprivileged() {
    if !is_child("child_unprivileged") {
        return;
    }
    assert!(
        !has_cap_sys_nice(),
        "the child must run without CAP_SYS_NICE"
    );
    // Degraded: runs on, and says why.
    let s = RtSettings {
        lock_memory: true,
        ..settings(50)
    };
    let report = make_current_thread_realtime(&s).expect("degrades instead of failing");
    assert!(!report.is_fully_realtime());
    assert_eq!(report.affinity, Outcome::Applied);
    let degraded: Vec<_> = report.degraded().map(|(part, _)| part).collect();
    assert_eq!(degraded, [RtPart::Scheduling, RtPart::MemoryLock]);
    let Outcome::Degraded { reason } = &report.scheduling else {
        unreachable!()
    };
    assert!(
        reason.contains("CAP_SYS_NICE") && reason.contains("RLIMIT_RTPRIO is 0"),
        "{reason}"
    );
    let Outcome::Degraded { reason } = &report.memory_lock else {
        unreachable!()
    };
    assert!(
        reason.contains("CAP_IPC_LOCK") && reason.contains("RLIMIT_MEMLOCK is 0"),
        "{reason}"
    );
    assert_eq!(current_fifo_priority(), None);

    // Required: an error naming the first part that failed.
    let required = |lock_memory| {
        make_current_thread_realtime(&RtSettings {
            require_rt: true,
            lock_memory,
            ..settings(50)
        })
    };
    assert!(matches!(
        required(true),
        Err(RtError::Required {
            part: RtPart::MemoryLock,
            ..
        })
    ));
    let err = required(false).unwrap_err();
    assert!(
        matches!(
            err,
            RtError::Required {
                part: RtPart::Scheduling,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("SCHED_FIFO"), "{err}");
    assert_eq!(current_fifo_priority(), None);
    println!("{CHILD_PASSED}");
}
