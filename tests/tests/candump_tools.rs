//! The `candump -L` export of `balanced-log export-candump`, read by the tools that read candump
//! logs: can-utils' `log2long` (the log parser `canplayer` shares) and cantools with
//! deploy/can/balanced.dbc. deploy/test.sh installs both; without them this test fails, it
//! does not skip.

use std::fs::File;
use std::process::{Command, Stdio};

use e2e::{binary, repo, scratch};

#[test]
fn can_utils_and_cantools_read_the_exported_candump_log() {
    let golden = repo().join("tests/golden/replay-line.mcap");
    let dir = scratch("candump-tools");
    let log = dir.join("golden.log");
    let status = Command::new(binary("balanced-log"))
        .arg("export-candump")
        .arg(&golden)
        .arg("--out")
        .arg(&log)
        .status()
        .expect("starting balanced-log");
    assert!(status.success());
    let rec = monitor::readback::read(&golden).expect("the golden recording reads back");
    let lines = std::fs::read_to_string(&log).unwrap().lines().count();
    assert_eq!(lines, rec.frames.len());

    let out = Command::new("log2long")
        .stdin(File::open(&log).unwrap())
        .stderr(Stdio::inherit())
        .output()
        .expect("log2long (Debian's can-utils, installed by deploy/test.sh)");
    assert!(out.status.success());
    let long = String::from_utf8_lossy(&out.stdout);
    assert_eq!(long.lines().count(), lines, "{long}");

    let out = Command::new("python3")
        .args(["-m", "cantools", "decode", "--single-line"])
        .arg(repo().join("deploy/can/balanced.dbc"))
        .stdin(File::open(&log).unwrap())
        .output()
        .expect("python3");
    let decoded = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "cantools (PyPI, installed by deploy/test.sh): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tx = ipc_types::FrameDirection::Tx.code();
    let torques = rec
        .frames
        .iter()
        .filter(|f| f.direction == tx && (f.id == 0x00E || f.id == 0x02E))
        .count();
    assert!(torques > 1000, "{torques} torque frames");
    let named = decoded.matches("Right_Set_Input_Torque(").count()
        + decoded.matches("Left_Set_Input_Torque(").count();
    assert_eq!(named, torques, "{}", &decoded[..decoded.len().min(2000)]);
    assert!(
        decoded.contains("IMU_Pitch("),
        "{}",
        &decoded[..decoded.len().min(2000)]
    );
}
