//! `balanced-ros` on rmw_zenoh against third-party peers: PyPI `eclipse-zenoh` as the router
//! (standing in for `rmw_zenohd`) and as a ROS 2 peer in rmw_zenoh's key space, with the type
//! hashes and CDR of PyPI `rosbags` (ros/peers/zenoh_peer.py); the real daemon and simulator on
//! the shm bus; the router, the bridge and the peer in a private network namespace.

mod ros_rig;

use std::time::Duration;

use e2e::*;
use ros_rig::*;
use serde_json::Value;

const TOPICS: [(&str, &str); 6] = [
    ("/odom", "nav_msgs::msg::dds_::Odometry_"),
    ("/tf", "tf2_msgs::msg::dds_::TFMessage_"),
    ("/imu", "sensor_msgs::msg::dds_::Imu_"),
    ("/battery_state", "sensor_msgs::msg::dds_::BatteryState_"),
    ("/joint_states", "sensor_msgs::msg::dds_::JointState_"),
    (
        "/diagnostics",
        "diagnostic_msgs::msg::dds_::DiagnosticArray_",
    ),
];

fn endpoints<'a>(graph: &'a Value, kind: &str) -> Vec<&'a Value> {
    graph[kind]
        .as_array()
        .unwrap_or_else(|| panic!("no {kind} in the graph: {graph}"))
        .iter()
        .filter(|e| e["node"] == "balanced")
        .collect()
}

#[test]
fn the_graph_sees_the_node_its_topics_and_hashes_and_every_topic_decodes() {
    let Rig {
        system,
        collector,
        ns,
        router: _router,
        bridge,
    } = rig("rosz-topics", &[], &cmd_vel_on(false), true);
    let graph = ns.report(&system.dir, "graph", |out| {
        let mut args = vec!["graph", "--seconds", "3"];
        args.extend_from_slice(out);
        ns.zenoh_peer(ROUTER, &args);
    });
    assert!(
        graph["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n == "/balanced"),
        "graph: {graph}\n{}",
        bridge.log()
    );
    let publishers = endpoints(&graph, "publishers");
    for (topic, ty) in TOPICS {
        let p = publishers
            .iter()
            .find(|p| p["topic"] == topic)
            .unwrap_or_else(|| panic!("no publisher of {topic}: {publishers:?}"));
        assert_eq!(p["type"], ty);
        assert_eq!(
            p["hash_matches"], true,
            "{topic}: hash {} is not rosbags' {}",
            p["hash"], p["rosbags_hash"]
        );
    }
    let subscribers = endpoints(&graph, "subscribers");
    let cmd_vel = subscribers
        .iter()
        .find(|s| s["topic"] == "/cmd_vel")
        .expect("the /cmd_vel subscriber");
    assert_eq!(cmd_vel["type"], "geometry_msgs::msg::dds_::Twist_");
    assert_eq!(cmd_vel["hash_matches"], true);

    let seconds = 4.0;
    let report = ns.report(&system.dir, "listen", |out| {
        let mut args = vec![
            "listen",
            "--seconds",
            "4",
            "--topics",
            "odom,tf,imu,battery_state,joint_states,diagnostics",
        ];
        args.extend_from_slice(out);
        ns.zenoh_peer(ROUTER, &args);
    });
    let offset = realtime_minus_monotonic();
    let rec = collector.snapshot();
    assert_topics_agree(&report, &rec, offset, seconds, &bridge.log());
    // rmw_zenoh's attachment: a sequence number that counts up per publisher.
    let seqs: Vec<i64> = messages(&report, "odom")
        .iter()
        .map(|m| {
            m["attachment"]["seq"]
                .as_i64()
                .expect("an attachment with a sequence number")
        })
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "sequence numbers {seqs:?}"
    );
}

#[test]
fn cmd_vel_over_rmw_zenoh_drives_bad_input_is_refused_and_the_stream_end_stops() {
    let Rig {
        system: _system,
        collector,
        ns,
        router: _router,
        bridge,
    } = rig(
        "rosz-drive",
        &commands_reference(),
        &cmd_vel_on(false),
        true,
    );
    let publish = |extra: &[&str]| {
        let mut args = vec![
            "publish",
            "--unstamped",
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
        ns.zenoh_peer(ROUTER, &args)
    };
    // Bad input first: none of it may reach the loop.
    publish(&["--v", "0.1", "--nan"]);
    publish(&["--v", "5.0"]);
    publish(&["--v", "0.1", "--malformed"]);
    let wrong = publish(&["--v", "0.1", "--wrong-hash"]);
    std::thread::sleep(Duration::from_millis(400));
    let rec = collector.snapshot();
    assert!(
        velocity_inputs(&rec.states).is_empty(),
        "bad input reached the loop\n{}",
        bridge.log()
    );
    let log = bridge.log();
    for cause in ["not finite", "out of bounds", "malformed"] {
        let n = log.matches(&format!("/cmd_vel refused ({cause})")).count();
        assert_eq!(n, 1, "'{cause}' logged {n} times (20 messages each)\n{log}");
    }
    // Another definition's hash is another key: Zenoh never routes it to the bridge.
    assert_eq!(wrong["zenoh_matching_ever"], false, "{wrong}");

    // A good stream drives, and its end stops the robot.
    let sent = ns.zenoh_peer(ROUTER, &DRIVE_STREAM);
    let offset = realtime_minus_monotonic();
    std::thread::sleep(Duration::from_secs(2));
    let rec = collector.snapshot();
    assert_stream_drove_then_rested("rmw_zenoh", &sent, &rec, offset, &bridge.log());
}
