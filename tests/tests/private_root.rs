//! The command channel belongs to the daemon's user: another local user can neither lock the
//! daemon out (creating iceoryx2's directories first, starting an impostor daemon first,
//! deleting its files, planting shared memory) nor command it; an operator in
//! `balanced-operators` monitors and commands it through the shipped sudoers drop-in; a second
//! daemon on the same prefix is refused before it opens the bus.
//!
//! Each sandboxed test runs in a private mount namespace (this test's thread and what it
//! spawns), so the host's /run, /tmp, /dev/shm, /etc and /usr/bin are not touched: fresh tmpfs
//! on the first three, /etc overlaid with what an installation adds (the shipped iceoryx2
//! config, the sudoers drop-in, the `balanced` user and the `balanced-operators` group), and
//! /usr/bin with the two clients the drop-in names. The root
//! directory is made by `systemd-tmpfiles` from the shipped tmpfiles.conf, as at boot.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use e2e::*;

/// The service user, an operator in `balanced-operators`, and `nobody`, the hostile one.
const BALANCED_UID: u32 = 981;
const OPERATORS_GID: u32 = 982;
const OPERATOR_UID: u32 = 983;
const NOBODY: u32 = 65534;
const ROOT_DIR: &str = "/run/balanced/iceoryx2";

fn must(rc: libc::c_int, what: &str) {
    assert_eq!(rc, 0, "{what}: {}", std::io::Error::last_os_error());
}

fn c(s: &str) -> std::ffi::CString {
    std::ffi::CString::new(s).unwrap()
}

fn mount_tmpfs(target: &str, mode: &str) {
    // SAFETY: valid NUL-terminated strings; mounting in this thread's own namespace.
    must(
        unsafe {
            libc::mount(
                c("tmpfs").as_ptr(),
                c(target).as_ptr(),
                c("tmpfs").as_ptr(),
                0,
                c(&format!("mode={mode}")).as_ptr().cast(),
            )
        },
        &format!("tmpfs on {target}"),
    );
}

fn bind(from: &Path, to: &Path) {
    let path = |p: &Path| c(p.to_str().expect("a UTF-8 path"));
    // SAFETY: valid NUL-terminated strings; mounting in this thread's own namespace.
    must(
        unsafe {
            libc::mount(
                path(from).as_ptr(),
                path(to).as_ptr(),
                std::ptr::null(),
                libc::MS_BIND | libc::MS_REC,
                std::ptr::null(),
            )
        },
        &format!("binding {} on {}", from.display(), to.display()),
    );
}

/// A writable layer over the host's `target` (its files stay visible), discarded with the
/// namespace.
fn overlay(target: &str) {
    let layer = format!("/run/sandbox/overlay{}", target.replace('/', "-"));
    std::fs::create_dir_all(format!("{layer}/upper")).unwrap();
    std::fs::create_dir_all(format!("{layer}/work")).unwrap();
    let options = format!("lowerdir={target},upperdir={layer}/upper,workdir={layer}/work");
    // SAFETY: valid NUL-terminated strings; mounting in this thread's own namespace.
    must(
        unsafe {
            libc::mount(
                c("overlay").as_ptr(),
                c(target).as_ptr(),
                c("overlay").as_ptr(),
                0,
                c(&options).as_ptr().cast(),
            )
        },
        &format!("overlay on {target}"),
    );
}

/// A fresh /tmp, in which the checkout and the test binaries stay where they are when they live
/// under /tmp themselves (a clone in /tmp is a common place for CI to build).
fn fresh_tmp_keeping_the_checkout() {
    let exe = std::env::current_exe().expect("test executable path");
    let mut keep: Vec<PathBuf> = [repo().canonicalize().expect("the checkout"), exe]
        .iter()
        .filter_map(|p| {
            let rest = p.strip_prefix("/tmp").ok()?;
            Some(Path::new("/tmp").join(rest.components().next()?))
        })
        .collect();
    keep.sort();
    keep.dedup();
    let host_tmp = Path::new("/run/sandbox/host-tmp");
    if !keep.is_empty() {
        std::fs::create_dir_all(host_tmp).unwrap();
        bind(Path::new("/tmp"), host_tmp);
    }
    mount_tmpfs("/tmp", "1777");
    for dir in keep {
        std::fs::create_dir_all(&dir).unwrap();
        bind(&host_tmp.join(dir.strip_prefix("/tmp").unwrap()), &dir);
    }
}

/// Enters a private mount namespace set up like an installed robot (see the module docs).
fn sandbox() {
    // SAFETY: getuid has no preconditions.
    assert_eq!(
        unsafe { libc::getuid() },
        0,
        "these tests set up mount namespaces and act as other users: run them as root (CI does)"
    );
    // A mount namespace of this thread alone (CLONE_NEWNS unshares CLONE_FS, not the process).
    // SAFETY: plain system calls on this thread.
    must(unsafe { libc::unshare(libc::CLONE_NEWNS) }, "unshare");
    // SAFETY: as above.
    must(
        unsafe {
            libc::mount(
                std::ptr::null(),
                c("/").as_ptr(),
                std::ptr::null(),
                libc::MS_REC | libc::MS_PRIVATE,
                std::ptr::null(),
            )
        },
        "making / private",
    );
    mount_tmpfs("/run", "0755");
    fresh_tmp_keeping_the_checkout();
    mount_tmpfs("/dev/shm", "1777");
    overlay("/etc");
    append(
        "/etc/passwd",
        &format!(
            "balanced:x:{BALANCED_UID}:{BALANCED_UID}:balanced:/nonexistent:/usr/sbin/nologin\n\
             operator1:x:{OPERATOR_UID}:{OPERATOR_UID}:operator:/nonexistent:/bin/sh\n"
        ),
    );
    append(
        "/etc/group",
        &format!(
            "balanced:x:{BALANCED_UID}:\nbalanced-operators:x:{OPERATORS_GID}:operator1\n\
             operator1:x:{OPERATOR_UID}:\n"
        ),
    );
    // PAM's account check (sudo) wants a shadow entry; '*' is no password at all.
    append(
        "/etc/shadow",
        "balanced:*:19000:0:99999:7:::\noperator1:*:19000:0:99999:7:::\n",
    );
    std::fs::create_dir_all("/etc/balanced").unwrap();
    std::fs::copy(
        repo().join("deploy/iceoryx2/iceoryx2.toml"),
        ipc_types::root::SYSTEM_CONFIG,
    )
    .unwrap();
    let dropin = "/etc/sudoers.d/balanced-operators";
    std::fs::copy(repo().join("deploy/sudoers/balanced-operators"), dropin).unwrap();
    set_mode(dropin, 0o440);
    // The clients where the drop-in names them, beside the host's sudo.
    overlay("/usr/bin");
    for exe in ["balanced-monitor", "balanced-log"] {
        let to = format!("/usr/bin/{exe}");
        std::fs::copy(binary(exe), &to).unwrap();
        set_mode(&to, 0o755);
    }
    // The root as the installation makes it at boot.
    let out = Command::new("systemd-tmpfiles")
        .arg("--create")
        .arg(repo().join("deploy/systemd/balanced.tmpfiles.conf"))
        .output()
        .expect("systemd-tmpfiles (package systemd) runs");
    assert!(out.status.success(), "{}", text(&out));
    let meta = std::fs::metadata(ROOT_DIR).unwrap();
    use std::os::unix::fs::MetadataExt;
    assert_eq!((meta.uid(), meta.mode() & 0o777), (BALANCED_UID, 0o700));
}

fn append(path: &str, lines: &str) {
    let mut text = std::fs::read_to_string(path).unwrap();
    text.push_str(lines);
    std::fs::write(path, text).unwrap();
}

fn set_mode(path: &str, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr)
}

/// `exe args` as `uid` (its primary group, no supplementary groups but `groups`).
fn as_user(uid: u32, groups: &[u32], exe: &Path) -> Command {
    let mut cmd = Command::new("setpriv");
    cmd.arg(format!("--reuid={uid}"))
        .arg(format!("--regid={uid}"));
    if groups.is_empty() {
        cmd.arg("--clear-groups");
    } else {
        let list: Vec<String> = groups.iter().map(u32::to_string).collect();
        cmd.arg(format!("--groups={}", list.join(",")));
    }
    cmd.arg(exe);
    cmd
}

fn run(mut cmd: Command) -> Output {
    cmd.output().expect("setpriv (util-linux) runs")
}

/// The simulator and the daemon as `uid`, on a shm bus named like the prefix, like
/// [`System::start`] but as another user; `iox2` names their iceoryx2 config (None: the
/// installed one).
struct UserSystem {
    name: String,
    sim: Proc,
    daemon: Proc,
}

impl UserSystem {
    fn start(name: &str, uid: u32, iox2: Option<&Path>) -> Self {
        let dir = scratch(&format!("{name}-{uid}"));
        set_mode(dir.to_str().unwrap(), 0o755);
        let prefix = ("prefix = \"balanced\"", format!("prefix = \"{name}\""));
        let daemon_cfg = config(&dir, "paper.toml", std::slice::from_ref(&prefix));
        let sim_cfg = config(&dir, "sim.toml", std::slice::from_ref(&prefix));
        let bus = format!("shm:{name}");
        let sim = spawn_as(
            uid,
            iox2,
            "balanced-sim",
            &[
                "run",
                "--bus",
                &bus,
                "--config",
                sim_cfg.to_str().unwrap(),
                "--scenario",
                "circle",
            ],
            dir.join("sim.log"),
        );
        let daemon = spawn_as(
            uid,
            iox2,
            "balanced",
            &[
                "run",
                "--config",
                daemon_cfg.to_str().unwrap(),
                "--bus",
                &bus,
            ],
            dir.join("daemon.log"),
        );
        Self {
            name: name.to_string(),
            sim,
            daemon,
        }
    }

    fn logs(&self) -> String {
        format!(
            "--- daemon ---\n{}\n--- simulator ---\n{}",
            self.daemon.log(),
            self.sim.log()
        )
    }
}

fn spawn_as(uid: u32, iox2: Option<&Path>, exe: &'static str, args: &[&str], log: PathBuf) -> Proc {
    let mut cmd = as_user(uid, &[], &binary(exe));
    cmd.args(args)
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap());
    if let Some(file) = iox2 {
        cmd.env(ipc_types::root::CONFIG_ENV, file);
    }
    let child = cmd.spawn().expect("setpriv (util-linux) runs");
    Proc {
        name: exe,
        child,
        log,
    }
}

/// The daemon's mode as `balanced-monitor --once --json` run by `cmd` reports it.
fn mode_via(cmd: Command) -> Result<String, String> {
    let out = run(cmd);
    if !out.status.success() {
        return Err(text(&out));
    }
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("{e}: {}", text(&out)))?;
    v["state"]["mode_name"]
        .as_str()
        .map(str::to_string)
        .ok_or_else(|| text(&out))
}

fn monitor_as_balanced(args: &[&str]) -> Command {
    let mut cmd = as_user(BALANCED_UID, &[], &binary("balanced-monitor"));
    cmd.args(args);
    cmd
}

fn mode_of(prefix: &str) -> Result<String, String> {
    mode_via(monitor_as_balanced(&[
        "--once", "--json", "--prefix", prefix,
    ]))
}

/// Waits up to `timeout` for the daemon of `prefix` to report `mode`.
fn wait_mode(prefix: &str, mode: &str, timeout: Duration) -> Result<(), String> {
    let deadline = Instant::now() + timeout;
    let mut last = String::new();
    while Instant::now() < deadline {
        match mode_of(prefix) {
            Ok(m) if m == mode => return Ok(()),
            Ok(m) => last = m,
            Err(e) => last = e,
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    Err(last)
}

/// Everything `nobody` tries against the registry, wherever an iceoryx2 registry has lived:
/// the private root and iceoryx2's world-writable default.
fn nobody_attacks_the_registry() -> String {
    let script = format!(
        "for r in {ROOT_DIR} /tmp/iceoryx2; do \
           mkdir -p -m 0777 $r/nodes $r/services; chmod 0777 $r $r/nodes $r/services; \
           rm -rf $r/services/* $r/nodes/* $r/*.lock; \
         done; rm -f /dev/shm/balanced_* /dev/shm/iox2_*; ls -l {ROOT_DIR}/services"
    );
    let out = run({
        let mut cmd = as_user(NOBODY, &[], Path::new("/bin/sh"));
        cmd.args(["-c", &script]);
        cmd
    });
    text(&out)
}

#[test]
fn another_user_creating_the_registry_first_cannot_lock_the_daemon_out() {
    sandbox();
    // nobody's monitor first, on the installed config: refused, naming the root and its owner,
    // and it leaves nothing behind.
    let out = run({
        let mut cmd = as_user(NOBODY, &[], &binary("balanced-monitor"));
        cmd.args(["--once"]);
        cmd
    });
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(
        said.contains(ROOT_DIR) && said.contains("balanced (uid 981)") && said.contains("nobody"),
        "the message names the directory and both users: {said}"
    );
    assert_eq!(std::fs::read_dir(ROOT_DIR).unwrap().count(), 0);
    // nobody pre-creates iceoryx2's directories, open to all, and empties them.
    let attack = nobody_attacks_the_registry();
    assert!(attack.contains("Permission denied"), "{attack}");

    let system = UserSystem::start(&unique("lockout"), BALANCED_UID, None);
    wait_mode(&system.name, "Running", Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}\n{}", system.logs()));
    // The daemon's user commands it.
    let out = run(monitor_as_balanced(&[
        "command",
        "disarm",
        "--prefix",
        &system.name,
    ]));
    assert!(out.status.success(), "{}", text(&out));
}

#[test]
fn an_impostor_started_first_gets_neither_the_prefix_nor_the_commands() {
    sandbox();
    let name = unique("impostor");
    // nobody's daemon on the installed config cannot start there, and says why.
    let refused = scratch("impostor-refused");
    set_mode(refused.to_str().unwrap(), 0o755);
    let cfg = config(&refused, "paper.toml", &[]);
    let out = run({
        let mut cmd = as_user(NOBODY, &[], &binary("balanced"));
        cmd.args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--bus",
            &format!("shm:{name}"),
        ]);
        cmd
    });
    let said = text(&out);
    assert!(!out.status.success(), "{said}");
    assert!(
        said.contains(ROOT_DIR) && said.contains("balanced (uid 981)"),
        "{said}"
    );
    // With a root of its own, nobody's daemon runs on the same prefix first.
    let own = own_config(NOBODY);
    let impostor = UserSystem::start(&name, NOBODY, Some(&own));
    let nobody_monitor = |args: &[&str]| {
        let mut cmd = as_user(NOBODY, &[], &binary("balanced-monitor"));
        cmd.env(ipc_types::root::CONFIG_ENV, &own).args(args);
        cmd
    };
    let impostor_mode = || mode_via(nobody_monitor(&["--once", "--json", "--prefix", &name]));
    let deadline = Instant::now() + Duration::from_secs(30);
    while impostor_mode().as_deref() != Ok("Running") {
        assert!(Instant::now() < deadline, "{}", impostor.logs());
        std::thread::sleep(Duration::from_millis(200));
    }
    // The real daemon, started second on the same prefix, runs.
    let real = UserSystem::start(&name, BALANCED_UID, None);
    wait_mode(&name, "Running", Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}\n{}", real.logs()));
    // The owner's command reaches the real daemon, not the impostor.
    let out = run(monitor_as_balanced(&[
        "command", "disarm", "--prefix", &name,
    ]));
    assert!(out.status.success(), "{}", text(&out));
    wait_mode(&name, "Disarmed", Duration::from_secs(5)).unwrap();
    assert_eq!(impostor_mode().unwrap(), "Running");
    // nobody's command reaches only its impostor.
    let out = run(nobody_monitor(&["command", "estop", "--prefix", &name]));
    assert!(out.status.success(), "{}", text(&out));
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(mode_of(&name).unwrap(), "Disarmed");
    assert_eq!(impostor_mode().unwrap(), "Disarmed");
}

#[test]
fn another_user_can_neither_delete_the_services_nor_command_the_daemon() {
    sandbox();
    let name = unique("deletes");
    let system = UserSystem::start(&name, BALANCED_UID, None);
    wait_mode(&name, "Running", Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}\n{}", system.logs()));
    let attack = nobody_attacks_the_registry();
    assert!(attack.contains("Permission denied"), "{attack}");
    // nobody's command, on the installed config: refused, naming the root and its owner.
    let out = run({
        let mut cmd = as_user(NOBODY, &[], &binary("balanced-monitor"));
        cmd.args(["command", "estop", "--prefix", &name]);
        cmd
    });
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(
        said.contains(ROOT_DIR) && said.contains("balanced (uid 981)"),
        "{said}"
    );
    assert_eq!(mode_of(&name).unwrap(), "Running", "{}", system.logs());
    // The owner's e-stop still finds the daemon and stops the robot.
    let out = run(monitor_as_balanced(&[
        "command", "estop", "--prefix", &name,
    ]));
    assert!(out.status.success(), "{}", text(&out));
    wait_mode(&name, "Disarmed", Duration::from_secs(5)).unwrap();
}

#[test]
fn shared_memory_planted_by_another_user_is_named_with_its_owner() {
    sandbox();
    let name = unique("planted");
    let out = run({
        let mut cmd = as_user(NOBODY, &[], Path::new("/bin/sh"));
        cmd.args(["-c", "touch /dev/shm/balanced_planted"]);
        cmd
    });
    assert!(out.status.success(), "{}", text(&out));
    let mut system = UserSystem::start(&name, BALANCED_UID, None);
    let status = system.daemon.wait(Duration::from_secs(10));
    let log = system.daemon.log();
    assert!(
        status.is_some_and(|s| !s.success()),
        "the daemon ran beside a planted segment: {log}"
    );
    assert!(
        log.contains("/dev/shm/balanced_planted") && log.contains("nobody (uid 65534)"),
        "{log}"
    );
}

#[test]
fn an_operator_monitors_and_commands_through_the_drop_in() {
    sandbox();
    let name = unique("operator");
    let system = UserSystem::start(&name, BALANCED_UID, None);
    wait_mode(&name, "Running", Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}\n{}", system.logs()));
    let sudo = |uid: u32, groups: &[u32], args: &[&str]| {
        let mut cmd = as_user(uid, groups, Path::new("/usr/bin/sudo"));
        cmd.args(["-n", "-u", "balanced"]).args(args);
        run(cmd)
    };
    let operator = |args: &[&str]| sudo(OPERATOR_UID, &[OPERATORS_GID], args);
    let monitor = "/usr/bin/balanced-monitor";
    // The operator's view, through sudo as it is documented.
    let out = operator(&[monitor, "--once", "--json", "--prefix", &name]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("\"Running\""),
        "{}",
        text(&out)
    );
    let out = operator(&[monitor, "command", "disarm", "--prefix", &name]);
    assert!(out.status.success(), "{}", text(&out));
    wait_mode(&name, "Disarmed", Duration::from_secs(5)).unwrap();
    // The logger too.
    let out = operator(&["/usr/bin/balanced-log", "--help"]);
    assert!(out.status.success(), "{}", text(&out));
    // Nothing else as balanced, and nothing at all for someone outside the group.
    let out = operator(&["/bin/sh", "-c", "id"]);
    assert!(!out.status.success(), "{}", text(&out));
    let out = sudo(NOBODY, &[], &[monitor, "command", "arm", "--prefix", &name]);
    assert!(!out.status.success(), "{}", text(&out));
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(mode_of(&name).unwrap(), "Disarmed");
}

#[test]
fn a_second_daemon_on_the_same_prefix_is_refused_before_the_bus() {
    let System {
        name,
        dir,
        mut daemon,
        sim: _sim,
    } = System::start("second", None, "circle", &[], &[]);
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(ipc_types::Mode::Running, Duration::from_secs(20)),
        "{}",
        daemon.log()
    );
    // The same configuration and bus: refused by the instance lock, the first thing `run` does
    // (today's iceoryx2 error came only after it had joined the bus).
    let started = Instant::now();
    let out = Command::new(binary("balanced"))
        .args(["run", "--config", dir.join("paper.toml").to_str().unwrap()])
        .args(["--bus", &format!("shm:{name}")])
        .output()
        .unwrap();
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(
        said.contains(&format!("prefix {name:?}"))
            && said.contains(&format!("PID {}", daemon.child.id())),
        "{said}"
    );
    assert!(!said.contains("ExceedsMaxSupportedServers"), "{said}");
    println!("second daemon refused after {:?}", started.elapsed());
    std::thread::sleep(Duration::from_millis(300));
    let rec = collector.finish();
    let modes: Vec<u8> = rec.states.iter().rev().take(200).map(|s| s.mode).collect();
    assert!(
        modes.len() == 200 && modes.iter().all(|m| *m == ipc_types::Mode::Running.code()),
        "the first daemon was disturbed: {modes:?}\n{}",
        daemon.log()
    );
    daemon.signal(libc::SIGTERM);
    assert!(daemon
        .wait(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}

/// A config naming a root of `uid`'s own under /tmp (in the sandbox's /tmp).
fn own_config(uid: u32) -> PathBuf {
    let path = PathBuf::from(format!("/tmp/iox2-{uid}.toml"));
    std::fs::write(
        &path,
        format!("[global]\nroot-path = \"/tmp/own-{uid}/iceoryx2/\"\nprefix = \"own_{uid}_\"\n"),
    )
    .unwrap();
    set_mode(path.to_str().unwrap(), 0o644);
    path
}
