//! The systemd unit and the networkd files: `systemd-analyze verify` accepts the unit without a
//! warning, and the settings that real time, iceoryx2 and the CAN link depend on are there.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_file(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

fn read(rel: &str) -> String {
    let path = repo_file(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `(section, key, value)` of every assignment, comments and blank lines dropped.
fn entries(text: &str) -> Vec<(String, String, String)> {
    let mut section = String::new();
    let mut out = Vec::new();
    for line in text.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = name.to_owned();
        } else if let Some((k, v)) = line.split_once('=') {
            out.push((section.clone(), k.trim().to_owned(), v.trim().to_owned()));
        }
    }
    out
}

fn values<'a>(entries: &'a [(String, String, String)], section: &str, key: &str) -> Vec<&'a str> {
    entries
        .iter()
        .filter(|(s, k, _)| s == section && k == key)
        .map(|(_, _, v)| v.as_str())
        .collect()
}

fn one<'a>(entries: &'a [(String, String, String)], section: &str, key: &str) -> &'a str {
    match values(entries, section, key).as_slice() {
        [v] => v,
        other => panic!("expected one {key}= in [{section}], found {other:?}"),
    }
}

fn unit_text() -> String {
    read("deploy/systemd/balanced.service")
}

fn systemd_analyze(args: &[&str]) -> Output {
    match Command::new("systemd-analyze").args(args).output() {
        Ok(out) => out,
        Err(e) => panic!(
            "cannot run systemd-analyze ({e}): install the `systemd` package \
             (apt-get install systemd) to check the unit"
        ),
    }
}

/// Verify a copy of the unit in its own directory, its ExecStart pointed at the `balanced` this
/// test was built with (verify insists that the binary exists). Returns the success flag and the
/// output lines that concern the unit.
fn verify(unit_text: &str, tag: &str) -> (bool, Vec<String>) {
    verify_unit("balanced.service", unit_text, tag)
}

/// [`verify`] for the unit `name`; every `/usr/bin/balanced…` program is pointed at
/// `balanced` (verify checks only that it exists).
fn verify_unit(name: &str, unit_text: &str, tag: &str) -> (bool, Vec<String>) {
    let dir = std::env::temp_dir().join(format!("balanced-unit-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let unit = dir.join(name);
    let text = unit_text
        .replace("/usr/bin/balanced-tunnel", env!("CARGO_BIN_EXE_balanced"))
        .replace("/usr/bin/balanced-ros", env!("CARGO_BIN_EXE_balanced"))
        .replace("/usr/bin/balanced", env!("CARGO_BIN_EXE_balanced"));
    assert_ne!(
        text, unit_text,
        "ExecStart no longer names /usr/bin/balanced"
    );
    std::fs::write(&unit, text).unwrap();
    let out = systemd_analyze(&["verify", unit.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let about_unit = all
        .lines()
        .filter(|l| l.contains(name) || l.contains(dir.to_str().unwrap()))
        .map(str::to_owned)
        .collect();
    (out.status.success(), about_unit)
}

#[test]
fn systemd_analyze_verify_accepts_the_unit_without_warnings() {
    let unit = read("deploy/systemd/balanced.service");
    let (ok, warnings) = verify(&unit, "good");
    assert!(
        ok && warnings.is_empty(),
        "systemd-analyze verify: {warnings:#?}"
    );
}

#[test]
fn the_verify_check_itself_catches_a_bad_unit() {
    // An unknown key is only a warning (exit 0): the check above must see warnings too.
    let unit = read("deploy/systemd/balanced.service").replace(
        "[Service]\n",
        "[Service]\nRestrictRealtim=yes\nWatchdogSec=soon\n",
    );
    let (_, warnings) = verify(&unit, "bad");
    assert!(
        warnings.iter().any(|w| w.contains("RestrictRealtim")),
        "{warnings:#?}"
    );
    assert!(warnings.iter().any(|w| w.contains("soon")), "{warnings:#?}");
}

#[test]
fn the_unit_has_what_real_time_and_iceoryx2_need() {
    let e = entries(&read("deploy/systemd/balanced.service"));
    let s = "Service";
    assert_eq!(one(&e, s, "Type"), "notify");
    assert_eq!(one(&e, s, "NotifyAccess"), "main");
    let watchdog = one(&e, s, "WatchdogSec");
    assert!(
        !["0", "infinity", ""].contains(&watchdog),
        "WatchdogSec={watchdog} disables the watchdog"
    );
    let exec = one(&e, s, "ExecStart");
    assert!(exec.starts_with("/usr/bin/balanced run "), "{exec}");
    assert!(
        exec.contains("--config /etc/balanced/balanced.toml"),
        "{exec}"
    );
    assert!(exec.contains("--bus can:can0"), "{exec}");
    assert_eq!(one(&e, s, "Restart"), "on-failure");
    assert_eq!(one(&e, s, "KillSignal"), "SIGTERM");
    assert!(!one(&e, s, "TimeoutStopSec").is_empty());
    assert_eq!(one(&e, s, "User"), "balanced");
    assert_eq!(one(&e, s, "Group"), "balanced");

    // Real time: the two limits (no capability: they are what lets an unprivileged process take
    // SCHED_FIFO and mlockall), and nothing that refuses SCHED_FIFO.
    let rtprio: u32 = one(&e, s, "LimitRTPRIO").parse().unwrap();
    assert!(
        (80..=99).contains(&rtprio),
        "rt.priority = 80 needs LimitRTPRIO >= 80"
    );
    assert_eq!(one(&e, s, "LimitMEMLOCK"), "infinity");
    assert_eq!(one(&e, s, "AmbientCapabilities"), "");
    assert_eq!(one(&e, s, "CapabilityBoundingSet"), "");
    assert!(!one(&e, s, "CPUAffinity").is_empty());
    assert!(
        e.iter().all(|(_, k, _)| k != "RestrictRealtime"),
        "RestrictRealtime= refuses SCHED_FIFO"
    );

    // iceoryx2: the shared memory is shared with clients outside the unit; the registry lives
    // in the private root (checked in detail below), nothing in /tmp.
    assert_eq!(one(&e, s, "RemoveIPC"), "no");
    assert_eq!(one(&e, s, "PrivateTmp"), "yes");
    assert!(
        values(&e, s, "DynamicUser").iter().all(|v| *v == "no"),
        "DynamicUser= implies RemoveIPC=yes"
    );
    let rw = values(&e, s, "ReadWritePaths").join(" ");
    assert!(rw.split_whitespace().any(|p| p == "/dev/shm"), "{rw}");
    assert!(
        !rw.contains("/tmp") && !unit_text().contains("1777"),
        "no world-writable iceoryx2 directory any more: {rw}"
    );

    // Hardening.
    assert_eq!(one(&e, s, "NoNewPrivileges"), "yes");
    assert_eq!(one(&e, s, "ProtectSystem"), "strict");
    assert_eq!(one(&e, s, "ProtectHome"), "yes");
    let families: Vec<_> = one(&e, s, "RestrictAddressFamilies")
        .split_whitespace()
        .collect();
    assert_eq!(families, ["AF_CAN", "AF_UNIX"]);
}

/// The system calls of the filter groups and calls in `items`, groups expanded recursively
/// (`@resources` inside `@system-service`) with `systemd-analyze syscall-filter`.
fn expand_syscalls<'a>(items: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut calls = Vec::new();
    let mut pending: Vec<String> = items.map(str::to_owned).collect();
    let mut expanded = Vec::new();
    while let Some(item) = pending.pop() {
        if !item.starts_with('@') {
            calls.push(item);
            continue;
        }
        if expanded.contains(&item) {
            continue;
        }
        let out = systemd_analyze(&["syscall-filter", &item]);
        assert!(out.status.success(), "unknown filter group {item}");
        let text = String::from_utf8_lossy(&out.stdout);
        // The first line names the group, `#` lines describe it; the rest are members.
        pending.extend(
            text.lines()
                .skip(1)
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .map(str::to_owned),
        );
        expanded.push(item);
    }
    calls
}

#[test]
fn the_system_call_filter_allows_the_real_time_calls() {
    let e = entries(&read("deploy/systemd/balanced.service"));
    let filters = values(&e, "Service", "SystemCallFilter");
    let words = || filters.iter().flat_map(|f| f.split_whitespace());
    let (deny, allow): (Vec<&str>, Vec<&str>) = (
        words().filter_map(|w| w.strip_prefix('~')).collect(),
        words().filter(|w| !w.starts_with('~')).collect(),
    );
    // The deny lines are whole lines starting with `~`.
    assert!(
        filters
            .iter()
            .all(|f| f.starts_with('~') || !f.contains('~')),
        "{filters:?}"
    );
    let allowed = expand_syscalls(allow.into_iter());
    let denied = expand_syscalls(deny.into_iter());
    assert!(allowed.len() > 100, "{filters:?} allows almost nothing");
    for call in [
        "sched_setscheduler",
        "sched_setaffinity",
        "sched_getaffinity",
        "mlockall",
        "clock_nanosleep",
        "clock_gettime",
    ] {
        assert!(
            allowed.iter().any(|a| a == call) && !denied.iter().any(|d| d == call),
            "SystemCallFilter= blocks {call}"
        );
    }
}

#[test]
fn can0_runs_at_1_mbit_with_bus_off_restart_and_a_long_queue() {
    let net = entries(&read("deploy/network/80-can0.network"));
    assert_eq!(one(&net, "Match", "Name"), "can0");
    assert_eq!(one(&net, "CAN", "BitRate"), "1M");
    let restart = one(&net, "CAN", "RestartSec");
    assert!(
        !["0", "infinity", ""].contains(&restart),
        "RestartSec={restart} disables the bus-off restart"
    );

    let link = entries(&read("deploy/network/80-can0.link"));
    // .link files match on the kernel's name; they have no Name= match.
    assert_eq!(one(&link, "Match", "OriginalName"), "can0");
    let qlen: u32 = one(&link, "Link", "TransmitQueueLength").parse().unwrap();
    assert!(qlen > 10, "the kernel's default of 10 frames gives ENOBUFS");
}

#[test]
fn the_udev_rule_gives_the_service_group_the_pm_qos_device() {
    let rule = read("deploy/udev/60-balanced-cpu-dma-latency.rules");
    let line = rule
        .lines()
        .find(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .expect("a rule");
    assert!(line.contains(r#"KERNEL=="cpu_dma_latency""#), "{line}");
    assert!(line.contains(r#"MODE="0660""#), "{line}");
    let e = entries(&read("deploy/systemd/balanced.service"));
    let group = one(&e, "Service", "Group");
    assert!(
        line.contains(&format!("GROUP=\"{group}\"")),
        "{line} vs Group={group}"
    );
    let sysusers = read("deploy/systemd/balanced.sysusers.conf");
    assert!(
        sysusers
            .lines()
            .any(|l| l.split_whitespace().nth(1) == Some(group)),
        "sysusers creates no {group}"
    );
    // The robot configuration asks for the request the rule makes possible.
    let cfg =
        daemon::config::DaemonConfig::load(&repo_file("deploy/config/balanced.toml")).unwrap();
    assert_eq!(cfg.sections.rt.cpu_dma_latency_us, Some(0));
    assert!(cfg.sections.rt.exclusive_cpu);
}

#[test]
fn the_gamepad_rule_gives_the_service_group_gamepads_and_nothing_else() {
    let rule = read("deploy/udev/61-balanced-gamepad.rules");
    let lines: Vec<&str> = rule
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .collect();
    assert_eq!(lines.len(), 1, "one rule: {lines:?}");
    let line = lines[0];
    for part in [
        r#"SUBSYSTEM=="input""#,
        r#"KERNEL=="event*""#,
        r#"ENV{ID_INPUT_JOYSTICK}=="1""#,
        r#"MODE="0660""#,
    ] {
        assert!(line.contains(part), "{line} lacks {part}");
    }
    for never in ["ID_INPUT_KEY", "ID_INPUT_MOUSE", "0666", "0664"] {
        assert!(!line.contains(never), "{line} names {never}");
    }
    let e = entries(&read("deploy/systemd/balanced.service"));
    let group = one(&e, "Service", "Group");
    assert!(line.contains(&format!("GROUP=\"{group}\"")), "{line}");
}

/// The root-path of the shipped iceoryx2 config, as every balanced process parses it.
fn shipped_root() -> PathBuf {
    let root = ipc_types::root::IpcRoot::from_file(
        &repo_file("deploy/iceoryx2/iceoryx2.toml"),
        ipc_types::root::ConfigSource::UserDefault,
    )
    .expect("the shipped iceoryx2 config parses");
    root.dir().to_path_buf()
}

#[test]
fn the_iceoryx2_root_is_created_for_the_service_user_alone() {
    let e = entries(&unit_text());
    let s = "Service";
    let user = one(&e, s, "User");
    // Every process of the unit reads the installed config, named explicitly.
    assert_eq!(
        one(&e, s, "Environment"),
        format!(
            "{}={}",
            ipc_types::root::CONFIG_ENV,
            ipc_types::root::SYSTEM_CONFIG
        )
    );
    let root = shipped_root();
    let rel = root
        .strip_prefix("/run")
        .expect("the root is under /run, where RuntimeDirectory= creates it");
    let rel = rel.to_str().unwrap().trim_end_matches('/');
    let runtime: Vec<_> = one(&e, s, "RuntimeDirectory").split_whitespace().collect();
    assert!(runtime.contains(&rel), "{runtime:?} lacks {rel}");
    assert_eq!(one(&e, s, "RuntimeDirectoryMode"), "0700");
    // Kept across restarts: monitors attached as the user keep their registry entries.
    assert_eq!(one(&e, s, "RuntimeDirectoryPreserve"), "yes");

    // tmpfiles makes the same directory, and each above it up to /run, at boot: the user's,
    // writable by nobody else.
    let tmpfiles = read("deploy/systemd/balanced.tmpfiles.conf");
    let lines: Vec<Vec<&str>> = tmpfiles
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.split_whitespace().collect())
        .collect();
    let mut dir = root.as_path();
    while dir != std::path::Path::new("/run") {
        let line = lines
            .iter()
            .find(|l| std::path::Path::new(l[1]) == dir)
            .unwrap_or_else(|| panic!("tmpfiles does not create {}", dir.display()));
        assert_eq!(line[0], "d", "{line:?}");
        let mode = u32::from_str_radix(line[2], 8).unwrap();
        assert_eq!(mode & 0o022, 0, "{line:?} is writable by others");
        assert_eq!(line[3], user, "{line:?}");
        dir = dir.parent().unwrap();
    }
    assert!(lines.iter().all(|l| !l[1].starts_with("/tmp")), "{lines:?}");
}

#[test]
fn the_sandbox_keeps_only_the_device_and_sockets_the_daemon_uses() {
    let e = entries(&unit_text());
    let s = "Service";
    assert_eq!(one(&e, s, "PrivateDevices"), "yes");
    // The PM QoS device is the one device node the daemon opens; the private /dev needs it
    // bound in and allowed.
    let dev = daemon::rt::CPU_DMA_LATENCY;
    assert_eq!(one(&e, s, "BindPaths"), dev);
    assert_eq!(one(&e, s, "DeviceAllow"), format!("{dev} rw"));
    assert_eq!(one(&e, s, "PrivateMounts"), "yes");
    assert_eq!(one(&e, s, "IPAddressDeny"), "any");
    assert_eq!(one(&e, s, "ProcSubset"), "pid");
    assert_eq!(one(&e, s, "UMask"), "0077");
    // CAN sockets exist only in the host's network namespace.
    assert!(values(&e, s, "PrivateNetwork").iter().all(|v| *v == "no"));
    assert!(values(&e, s, "PrivateUsers").iter().all(|v| *v == "no"));
}

/// The figure recorded in docs/daemon.md ("Exposure").
const RECORDED_EXPOSURE: f64 = 1.2;

#[test]
fn the_exposure_score_is_the_one_recorded() {
    let dir = std::env::temp_dir().join(format!("balanced-unit-score-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let unit = dir.join("balanced.service");
    std::fs::write(&unit, unit_text()).unwrap();
    let out = systemd_analyze(&["security", "--offline=yes", unit.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    let score: f64 = text
        .lines()
        .find_map(|l| {
            l.split("Overall exposure level for balanced.service:")
                .nth(1)
        })
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no exposure level in: {text}"));
    assert!(
        score <= RECORDED_EXPOSURE,
        "exposure {score} is worse than the {RECORDED_EXPOSURE} recorded in docs/daemon.md"
    );
    let doc = read("docs/daemon.md");
    assert!(
        doc.contains(&format!("exposure {RECORDED_EXPOSURE}")),
        "docs/daemon.md does not record the exposure {RECORDED_EXPOSURE}"
    );
}

#[test]
fn operators_get_exactly_the_monitor_and_the_logger_as_the_service_user() {
    let path = repo_file("deploy/sudoers/balanced-operators");
    let out = match Command::new("visudo")
        .args(["-c", "-f", path.to_str().unwrap()])
        .output()
    {
        Ok(out) => out,
        Err(e) => panic!("cannot run visudo ({e}): install the `sudo` package"),
    };
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = read("deploy/sudoers/balanced-operators");
    let rules: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect();
    let user = one(&entries(&unit_text()), "Service", "User").to_string();
    assert_eq!(
        rules,
        [
            "Cmnd_Alias BALANCED_CLIENTS = /usr/bin/balanced-monitor, /usr/bin/balanced-log",
            &format!("%balanced-operators ALL = ({user}) NOPASSWD: BALANCED_CLIENTS"),
        ],
        "the drop-in grants more (or less) than the two clients as {user}"
    );
    // The environment is not kept: a sudo'd client reads the installed iceoryx2 config.
    assert!(!text.contains("env_keep") && !text.contains("SETENV"));
    let sysusers = read("deploy/systemd/balanced.sysusers.conf");
    assert!(
        sysusers
            .lines()
            .any(|l| l.split_whitespace().take(2).eq(["g", "balanced-operators"])),
        "sysusers creates no balanced-operators group"
    );
}

#[test]
fn the_ros_unit_verifies_runs_as_the_daemons_user_and_is_not_restarted_on_a_refused_config() {
    let text = read("deploy/systemd/balanced-ros.service");
    let (ok, warnings) = verify_unit("balanced-ros.service", &text, "ros");
    assert!(
        ok && warnings.is_empty(),
        "systemd-analyze verify: {warnings:#?}"
    );
    let e = entries(&text);
    let s = "Service";
    assert_eq!(
        one(&e, s, "ExecStart"),
        "/usr/bin/balanced-ros run --config /etc/balanced/ros.toml"
    );
    assert!(
        one(&e, s, "ExecStartPre").contains("balanced-ros check --config /etc/balanced/ros.toml")
    );
    let daemon = entries(&unit_text());
    assert_eq!(one(&e, s, "User"), one(&daemon, s, "User"));
    assert_eq!(one(&e, s, "CPUAffinity"), one(&daemon, s, "CPUAffinity"));
    assert_eq!(one(&e, s, "CapabilityBoundingSet"), "");
    assert_eq!(one(&e, s, "RestrictRealtime"), "yes");
    assert_eq!(one(&e, s, "RestartPreventExitStatus"), "2");
    assert_eq!(one(&e, s, "RemoveIPC"), "no");
}

#[test]
fn the_tunnel_unit_verifies_and_stays_off_the_control_loop() {
    let text = read("deploy/systemd/balanced-tunnel.service");
    let (ok, warnings) = verify_unit("balanced-tunnel.service", &text, "tunnel");
    assert!(
        ok && warnings.is_empty(),
        "systemd-analyze verify: {warnings:#?}"
    );
    let e = entries(&text);
    let s = "Service";
    let exec = one(&e, s, "ExecStart");
    assert!(
        exec.starts_with("/usr/bin/balanced-tunnel robot --zenoh /etc/balanced/tunnel/robot.json5"),
        "{exec}"
    );
    assert!(
        !exec.contains("--prefix") || exec.contains("--prefix balanced"),
        "{exec}"
    );
    assert!(one(&e, s, "ExecStartPre").contains("balanced-tunnel check --role robot"));
    // The daemon's user and iceoryx2 root, and not a single capability or real-time right.
    let daemon = entries(&unit_text());
    assert_eq!(one(&e, s, "User"), one(&daemon, s, "User"));
    assert_eq!(one(&e, s, "Environment"), one(&daemon, s, "Environment"));
    assert_eq!(one(&e, s, "CapabilityBoundingSet"), "");
    assert_eq!(one(&e, s, "RestrictRealtime"), "yes");
    assert_eq!(one(&e, s, "RemoveIPC"), "no");
    // Off the RT thread's CPU of the shipped configuration.
    let cfg =
        daemon::config::DaemonConfig::load(&repo_file("deploy/config/balanced.toml")).unwrap();
    let rt_cpu = cfg
        .sections
        .rt
        .cpu
        .expect("balanced.toml pins the RT thread");
    let affinity = one(&e, s, "CPUAffinity");
    assert_eq!(affinity, one(&daemon, s, "CPUAffinity"));
    let cpus: Vec<usize> = affinity
        .split([' ', ','])
        .filter(|r| !r.is_empty())
        .flat_map(|r| match r.split_once('-') {
            Some((a, b)) => a.parse().unwrap()..=b.parse().unwrap(),
            None => r.parse().unwrap()..=r.parse().unwrap(),
        })
        .collect();
    assert!(
        !cpus.contains(&rt_cpu),
        "CPUAffinity={affinity} includes rt.cpu {rt_cpu}"
    );
    // Nothing reaches it from outside the private networks; no Requires= on the daemon.
    assert_eq!(one(&e, s, "IPAddressDeny"), "any");
    assert!(!one(&e, s, "IPAddressAllow").contains("any"));
    assert!(values(&e, "Unit", "Requires").is_empty() && values(&e, "Unit", "BindsTo").is_empty());
}
