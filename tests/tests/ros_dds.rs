//! `balanced-ros` over DDS against a third-party peer (Cyclone DDS through PyPI `cyclonedds`,
//! its types generated from the ROS message definitions of PyPI `rosbags`: ros/peers/), with
//! the real daemon and simulator on the shm bus; the bridge and the peer in a private network
//! namespace, so no discovery traffic leaves the test.

mod ros_rig;

use std::time::Duration;

use e2e::*;
use ros_rig::*;
use serde_json::Value;

#[test]
fn every_topic_decodes_and_the_odometry_is_the_daemons_state() {
    let Rig {
        system,
        collector,
        ns,
        bridge,
        ..
    } = rig("ros-topics", &[], &[], false);
    let seconds = 4.0;
    let report = ns.listen(
        &system.dir,
        seconds,
        "odom,tf,imu,battery_state,joint_states,diagnostics",
    );
    let offset = realtime_minus_monotonic();
    let rec = collector.snapshot();

    // The bridge's participant and its topics, with ROS 2's DDS names.
    let me = report["self_participant"].as_str().unwrap();
    let theirs: Vec<(String, String)> = report["publications"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["participant_key"].as_str() != Some(me))
        .map(|p| {
            (
                p["topic_name"].as_str().unwrap().into(),
                p["type_name"].as_str().unwrap().into(),
            )
        })
        .collect();
    for (topic, ty) in [
        ("rt/odom", "nav_msgs::msg::dds_::Odometry_"),
        ("rt/tf", "tf2_msgs::msg::dds_::TFMessage_"),
        ("rt/imu", "sensor_msgs::msg::dds_::Imu_"),
        ("rt/battery_state", "sensor_msgs::msg::dds_::BatteryState_"),
        ("rt/joint_states", "sensor_msgs::msg::dds_::JointState_"),
        (
            "rt/diagnostics",
            "diagnostic_msgs::msg::dds_::DiagnosticArray_",
        ),
        (
            "ros_discovery_info",
            "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_",
        ),
    ] {
        assert!(
            theirs.contains(&(topic.into(), ty.into())),
            "{topic} {ty} not offered: {theirs:?}"
        );
    }
    assert_topics_agree(&report, &rec, offset, seconds, &bridge.log());

    // `ros2 node list` would show the node.
    let out = system.dir.join("graph.json");
    ns.peer(&["graph", "--seconds", "3", "--out", out.to_str().unwrap()]);
    let graph: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(
        graph["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n == "/balanced"),
        "graph: {graph}"
    );
    drop(bridge);
}

#[test]
fn cmd_vel_drives_the_robot_and_it_comes_to_rest_when_the_stream_stops() {
    let Rig {
        system: _system,
        collector,
        ns,
        bridge,
        ..
    } = rig(
        "ros-drive",
        &commands_reference(),
        &cmd_vel_on(false),
        false,
    );
    let sent = ns.peer(&DRIVE_STREAM);
    let offset = realtime_minus_monotonic();
    std::thread::sleep(Duration::from_secs(2));
    let rec = collector.snapshot();
    assert_stream_drove_then_rested("DDS", &sent, &rec, offset, &bridge.log());
}

#[test]
fn with_cmd_vel_disabled_nothing_in_ros_moves_the_robot() {
    let Rig {
        system,
        collector,
        ns,
        bridge,
        ..
    } = rig("ros-disabled", &commands_reference(), &[], false);
    let sent = ns.peer(&[
        "publish",
        "--unstamped",
        "--v",
        "0.3",
        "--w",
        "0.0",
        "--rate",
        "20",
        "--seconds",
        "2",
    ]);
    assert_eq!(sent["sent"], 40);
    let report = ns.listen(&system.dir, 2.0, "odom");
    let rec = collector.snapshot();
    assert!(
        velocity_inputs(&rec.states).is_empty(),
        "a velocity reached the loop"
    );
    assert!(
        rec.states.iter().all(|s| s.v_ref == 0.0),
        "the reference moved"
    );
    let me = report["self_participant"].as_str().unwrap();
    let cmd_vel_readers: Vec<&Value> = report["subscriptions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["participant_key"].as_str() != Some(me) && s["topic_name"] == "rt/cmd_vel")
        .collect();
    assert!(
        cmd_vel_readers.is_empty(),
        "the bridge subscribes rt/cmd_vel: {cmd_vel_readers:?}"
    );
    assert!(bridge.log().contains("not subscribed"), "{}", bridge.log());
}

#[test]
fn bad_cmd_vel_is_refused_counted_logged_once_and_never_drives() {
    let Rig {
        system,
        collector,
        ns,
        bridge,
        ..
    } = rig("ros-bad", &commands_reference(), &cmd_vel_on(true), false);
    let publish = |extra: &[&str]| {
        let mut args = vec![
            "publish",
            "--rate",
            "20",
            "--seconds",
            "1",
            "--wait-match",
            "5",
            "--w",
            "0",
        ];
        args.extend_from_slice(extra);
        ns.peer(&args)
    };
    publish(&["--stamped", "--v", "0.1", "--nan"]);
    publish(&["--stamped", "--v", "5.0"]);
    publish(&["--stamped", "--v", "0.1", "--stamp-offset-s", "-1.0"]);
    publish(&["--stamped", "--v", "0.1", "--stamp-offset-s", "1.0"]);
    publish(&["--stamped", "--v", "0.1", "--malformed"]);
    // The wrong type on the topic: DDS does not match it with the bridge's TwistStamped reader.
    let wrong = ns.peer(&[
        "publish",
        "--unstamped",
        "--v",
        "0.1",
        "--w",
        "0",
        "--rate",
        "20",
        "--seconds",
        "1",
        "--wait-match",
        "1",
    ]);
    assert_eq!(
        wrong["matched_subscribers_max"], 0,
        "a Twist writer matched a TwistStamped reader"
    );
    std::thread::sleep(Duration::from_millis(500));
    let rec = collector.snapshot();
    assert!(
        velocity_inputs(&rec.states).is_empty(),
        "bad input reached the loop\n{}",
        bridge.log()
    );
    assert!(
        rec.states.iter().all(|s| s.v_ref == 0.0),
        "the reference moved"
    );
    let log = bridge.log();
    for cause in [
        "not finite",
        "out of bounds",
        "stale stamp",
        "stamp in the future",
        "malformed",
    ] {
        let n = log.matches(&format!("/cmd_vel refused ({cause})")).count();
        assert_eq!(n, 1, "'{cause}' logged {n} times (20 messages each)\n{log}");
    }
    // The same bridge still drives with good input.
    publish(&["--stamped", "--v", "0.1"]);
    std::thread::sleep(Duration::from_millis(300));
    let rec = collector.snapshot();
    assert!(
        velocity_inputs(&rec.states)
            .iter()
            .any(|s| s.input_v == 0.1),
        "a good TwistStamped did not drive\n{log}"
    );
    drop(system);
}

#[test]
fn a_cmd_vel_flood_reaches_the_daemon_at_the_forward_rate() {
    let Rig {
        system,
        collector,
        ns,
        bridge,
        ..
    } = rig(
        "ros-flood",
        &commands_reference(),
        &cmd_vel_on(false),
        false,
    );
    let sent = ns.peer(&[
        "publish",
        "--unstamped",
        "--v",
        "0.1",
        "--w",
        "0",
        "--rate",
        "5000",
        "--seconds",
        "2",
        "--wait-match",
        "5",
    ]);
    let offset = realtime_minus_monotonic();
    std::thread::sleep(Duration::from_millis(500));
    let rec = collector.snapshot();
    let (first, last) = (
        sent["first_send_realtime_ns"].as_i64().unwrap() as i128,
        sent["last_send_realtime_ns"].as_i64().unwrap() as i128,
    );
    let window_s = (last - first) as f64 * 1e-9;
    let during = velocity_inputs(&rec.states)
        .iter()
        .filter(|s| {
            let t = s.t_ns as i128 + offset;
            t >= first && t <= last + 20_000_000
        })
        .count();
    let rate = sent["sent"].as_f64().unwrap() / window_s;
    eprintln!("flood: {} messages in {window_s:.2} s ({rate:.0} Hz); {during} velocity commands reached the loop", sent["sent"]);
    assert!(
        rate > 200.0,
        "the peer only managed {rate:.0} Hz: not a flood"
    );
    // forward_hz = 50: at most one a period (and one more at each end of the window).
    assert!(
        during as f64 <= 50.0 * window_s + 3.0,
        "{during} commands in {window_s:.2} s"
    );
    assert!(
        during as f64 >= 25.0 * window_s,
        "only {during} commands in {window_s:.2} s\n{}",
        bridge.log()
    );
    drop(system);
}
