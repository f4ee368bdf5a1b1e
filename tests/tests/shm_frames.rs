//! The bus in the log: a short closed-loop run on the shm bus recorded by `balanced-log`, whose
//! frames channel holds the torque frames the daemon sent and the encoder and IMU frames it
//! received, in time order, and whose `export-candump` lines are those frames.

use std::process::Command;
use std::time::Duration;

use drivers::{CanFrame, CanId, Message, NodeMap};
use e2e::*;
use ipc_types::Mode;
use records::{CandumpLine, FrameRecord};

fn can_frame(f: &FrameRecord) -> CanFrame {
    let id = if f.extended {
        CanId::extended(f.id).unwrap()
    } else {
        CanId::standard(f.id as u16).unwrap()
    };
    if f.rtr {
        CanFrame::new_remote(id, f.dlc).unwrap()
    } else {
        CanFrame::new_data(id, &f.data).unwrap()
    }
}

#[test]
fn the_log_holds_every_frame_sent_and_received_and_exports_them_as_candump() {
    let System {
        name,
        dir,
        mut sim,
        mut daemon,
    } = System::start("frames", None, "circle", &[], &[]);
    let mcap = dir.join("run.mcap");
    let collector = Collector::start(&name, Duration::from_secs(20));
    let mut logger = Proc::spawn(
        "balanced-log",
        &binary("balanced-log"),
        &["--out", mcap.to_str().unwrap(), "--prefix", &name],
        dir.join("logger.log"),
    );
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(10)),
        "{}",
        daemon.log()
    );
    std::thread::sleep(Duration::from_secs(2));
    daemon.signal(libc::SIGTERM);
    let status = daemon.wait(Duration::from_secs(10)).expect("daemon exits");
    assert!(status.success(), "{}", daemon.log());
    assert!(
        logger.wait(Duration::from_secs(8)).is_some(),
        "the logger did not finish after the daemon left\n{}",
        logger.log()
    );
    drop(collector);
    sim.signal(libc::SIGTERM);
    let _ = sim.wait(Duration::from_secs(10));

    let log = monitor::readback::read(&mcap).expect("the MCAP file reads back");
    let channel = log
        .channels
        .iter()
        .find(|c| c.topic == format!("/{name}/frames"))
        .unwrap_or_else(|| panic!("no frames channel: {:#?}", log.channels));
    // Recorded in CDR, one message per period's frames (two when a drain falls inside it).
    assert_eq!(
        channel.schema_name.as_deref(),
        Some("balanced_msgs/msg/FrameSampleBatch")
    );
    let frames: Vec<FrameRecord> = log.frames.iter().map(FrameRecord::from).collect();
    let frames = &frames;
    assert!(frames.len() > 5000, "{} frames", frames.len());
    // A period without a frame (the drives not answering yet) has no message.
    let periods = frames
        .iter()
        .map(|f| f.period)
        .collect::<std::collections::HashSet<_>>()
        .len() as u64;
    assert!(
        (periods..=frames.len() as u64).contains(&channel.messages),
        "{} messages for {periods} periods with frames",
        channel.messages
    );
    assert!(
        frames.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "no frame lost between the loop and the file"
    );
    assert!(
        frames
            .windows(2)
            .all(|w| w[1].t_ns >= w[0].t_ns && w[1].period >= w[0].period),
        "frames in time order"
    );
    let first = frames.first().unwrap();
    let last = frames.last().unwrap();
    assert!(last.t_ns > first.t_ns + 1_000_000_000, "more than a second");
    // The state samples of the same periods bound the frames' times.
    for f in frames.iter().step_by(97) {
        if let Some(s) = log.states.iter().find(|s| s.seq == f.period) {
            assert!(f.t_ns >= s.t_ns, "frame {} before its period began", f.seq);
            assert!(f.t_ns < s.t_ns + 5_000_000, "frame {} long after", f.seq);
        }
    }

    let map = NodeMap::default();
    let (mut torques, mut encoders, mut imu) = (0, 0, 0);
    for f in frames {
        let message = Message::decode(&can_frame(f), &map);
        match (f.direction_name.as_str(), message) {
            ("Tx", Ok(Message::SetInputTorque { .. })) => torques += 1,
            ("Rx", Ok(Message::EncoderEstimates { .. })) => encoders += 1,
            ("Rx", Ok(Message::ImuPitch { .. } | Message::ImuYaw { .. })) => imu += 1,
            ("Rx" | "Tx", _) => {}
            (other, _) => panic!("direction {other:?}"),
        }
        assert_eq!(f.id_hex, format!("{:03X}", f.id));
        assert_eq!(f.data.len(), usize::from(f.dlc));
    }
    assert!(
        torques > 2000 && encoders > 2000 && imu > 2000,
        "torques {torques}, encoders {encoders}, imu {imu}"
    );
    let running = log.states.iter().filter(|s| s.mode_name == "Running");
    let running_periods: std::collections::HashSet<u64> = running.map(|s| s.seq).collect();
    let torque_periods = frames
        .iter()
        .filter(|f| f.direction_name == "Tx" && running_periods.contains(&f.period))
        .filter(|f| {
            matches!(
                Message::decode(&can_frame(f), &map),
                Ok(Message::SetInputTorque { .. })
            )
        })
        .count();
    assert!(
        torque_periods >= 2 * running_periods.len() - 4,
        "two torque frames in every running period: {torque_periods} for {}",
        running_periods.len()
    );

    // export-candump: one line per frame, in time order, each the recorded frame.
    let out = dir.join("run.log");
    let export = Command::new(binary("balanced-log"))
        .args([
            "export-candump",
            mcap.to_str().unwrap(),
            "--iface",
            "vcan0",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<CandumpLine> = text
        .lines()
        .map(|l| l.parse().unwrap_or_else(|e| panic!("{e}")))
        .collect();
    assert_eq!(lines.len(), frames.len());
    let mut sorted: Vec<&FrameRecord> = frames.iter().collect();
    sorted.sort_by_key(|f| (f.t_ns, f.seq));
    for (line, f) in lines.iter().zip(&sorted) {
        assert_eq!(line.iface, "vcan0");
        assert_eq!(line.t_us, f.t_ns / 1000);
        assert_eq!(
            (line.id, line.extended, line.rtr, &line.data),
            (f.id, f.extended, f.rtr, &f.data)
        );
    }
    assert!(lines.windows(2).all(|w| w[1].t_us >= w[0].t_us));
    // Standard output without --out, the default interface can0.
    let stdout = Command::new(binary("balanced-log"))
        .args(["export-candump", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(stdout.status.success());
    let first_line = String::from_utf8_lossy(&stdout.stdout)
        .lines()
        .next()
        .unwrap()
        .to_string();
    assert_eq!(first_line, sorted[0].candump_line("can0"));
    assert!(first_line.contains(" can0 "), "{first_line}");
}
