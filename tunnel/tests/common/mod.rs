//! Certificates and the shipped configurations, for the tests of this crate.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use tunnel::policy;

/// The two viewers the tests add to the shipped script's CA beside its own `viewer`.
pub const ALICE: &str = "viewer-alice";
pub const BOB: &str = "viewer-bob";

/// Certificates made by the shipped script, once for all the tests of a file: the CA, the
/// robot, `viewer`, [`ALICE`] and [`BOB`] (`--add-viewer`), and the rogue CA's certificate.
pub fn certs() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir =
            std::env::temp_dir().join(format!("balanced-tunnel-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let script = deploy().join("make-certs.sh");
        let dir_arg = dir.to_str().unwrap();
        let runs: [&[&str]; 3] = [
            &[dir_arg, "localhost"],
            &["--add-viewer", dir_arg, ALICE],
            &["--add-viewer", dir_arg, BOB],
        ];
        for args in runs {
            let out = std::process::Command::new("bash")
                .arg(&script)
                .args(args)
                .output()
                .expect("running make-certs.sh");
            assert!(
                out.status.success(),
                "make-certs.sh {args:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        dir
    })
}

pub fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/tunnel")
}

/// A shipped file, its certificate paths pointed at [`certs`].
pub fn shipped(file: &str) -> (PathBuf, String) {
    let path = deploy().join(file);
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("/etc/balanced/tunnel/", &format!("{}/", certs().display()));
    (path, text)
}

/// The shipped viewer file with a password in place of the placeholder.
pub fn viewer() -> (PathBuf, String) {
    let (path, text) = shipped("viewer.json5");
    (
        path,
        text.replace(policy::PLACEHOLDER_PASSWORD, "0123456789abcdef"),
    )
}

/// `user`'s password in the robot's users.txt.
pub fn password(user: &str) -> String {
    let users = std::fs::read_to_string(certs().join("users.txt")).unwrap();
    users
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{user}:")))
        .unwrap_or_else(|| panic!("no user {user} in users.txt"))
        .to_string()
}

pub fn edited(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from:?} is not in the shipped file");
    text.replace(from, to)
}

/// The shipped robot configuration listening on `port` of loopback, through the tunnel's
/// checks with the access control of `access`.
pub fn robot_config(port: u16, access: &policy::Access) -> zenoh::Config {
    let (path, text) = shipped("robot.json5");
    let text = edited(&text, "quic/[::]:7447", &format!("quic/127.0.0.1:{port}"));
    policy::parse(&path, &text, policy::Role::Robot, access).unwrap()
}

/// The shipped viewer configuration connecting to `port` of loopback with `name`'s
/// certificate, key, user and password (`viewer` is the script's own viewer).
pub fn viewer_config(port: u16, name: &str) -> zenoh::Config {
    let (path, mut text) = viewer();
    text = edited(
        &text,
        "quic/robot.local:7447",
        &format!("quic/localhost:{port}"),
    );
    text = edited(&text, "viewer.pem", &format!("{name}.pem"));
    text = edited(&text, "viewer.key", &format!("{name}.key"));
    text = edited(
        &text,
        "user: \"viewer\", password: \"0123456789abcdef\"",
        &format!("user: \"{name}\", password: \"{}\"", password(name)),
    );
    policy::parse(
        &path,
        &text,
        policy::Role::Viewer,
        &policy::Access::nobody(),
    )
    .unwrap()
}
