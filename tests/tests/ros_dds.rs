//! `balanced-ros` over DDS against a third-party peer (Cyclone DDS through PyPI `cyclonedds`,
//! its types generated from the ROS message definitions of PyPI `rosbags`: ros/peers/), with
//! the real daemon and simulator on the shm bus; the bridge and the peer in a private network
//! namespace, so no discovery traffic leaves the test.

mod ros_rig;

use std::time::Duration;

use e2e::*;
use ipc_types::{LoopInput, Mode, StateSample};
use ros_rig::*;
use serde_json::Value;

/// commands.accel_limit_m_s2 of deploy/config/paper.toml: a zero is reached at this rate.
const ACCEL: f64 = 0.5;
/// cmd_vel.timeout_ms of deploy/config/ros.toml.
const TIMEOUT_S: f64 = 0.25;
/// robot.toml's wheel radius and track.
const R: f64 = 0.065;
const TRACK: f64 = 0.36;

/// A balancing robot (daemon and simulator on `reference`), a collector, the namespace and the
/// bridge with `subs` applied to deploy/config/ros.toml.
fn rig(
    test: &str,
    reference: &[(&str, String)],
    subs: &[(&str, String)],
) -> (System, Collector, NetNs, Proc) {
    let system = System::start(test, None, "calm", reference, &[]);
    // deploy/config/paper.toml arms on start (control.arm_on_start).
    let collector = Collector::start(&system.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        system.logs()
    );
    let ns = NetNs::new();
    let config = bridge_config(&system.dir, &system.name, subs);
    let bridge = start_bridge(&ns, &system.dir, &config);
    (system, collector, ns, bridge)
}

fn cmd_vel_on(stamped: bool) -> Vec<(&'static str, String)> {
    vec![
        ("enabled = false", "enabled = true".into()),
        ("stamped = false", format!("stamped = {stamped}")),
    ]
}

fn velocity_inputs(states: &[StateSample]) -> Vec<&StateSample> {
    states
        .iter()
        .filter(|s| s.input == LoopInput::SetVelocity.code())
        .collect()
}

/// The state sample nearest to a ROS stamp, and how far from it (ns).
fn state_at<'a>(states: &'a [StateSample], stamp: &Value, offset: i128) -> (&'a StateSample, i128) {
    let mono = stamp_ns(stamp) - offset;
    let s = states
        .iter()
        .min_by_key(|s| (s.t_ns as i128 - mono).abs())
        .expect("state samples");
    (s, (s.t_ns as i128 - mono).abs())
}

fn yaw(q: &Value) -> f64 {
    let (z, w) = (num(&q["z"]), num(&q["w"]));
    assert_eq!(
        (num(&q["x"]), num(&q["y"])),
        (0.0, 0.0),
        "a planar rotation: {q}"
    );
    2.0 * z.atan2(w)
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

fn assert_close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: {a} vs {b}"
    );
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn every_topic_decodes_and_the_odometry_is_the_daemons_state() {
    let (system, collector, ns, bridge) = rig("ros-topics", &[], &[]);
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
    for topic in [
        "odom",
        "tf",
        "imu",
        "battery_state",
        "joint_states",
        "diagnostics",
    ] {
        let m = messages(&report, topic);
        assert!(!m.is_empty(), "no {topic}\n{}", bridge.log());
        assert!(
            m.iter().all(|m| m["encapsulation"] == "0001"),
            "{topic}: not plain CDR_LE"
        );
        eprintln!(
            "{topic}: {} messages in {seconds} s ({:.1} Hz)",
            m.len(),
            m.len() as f64 / seconds
        );
    }
    // 50 Hz from a 500 Hz loop: decimated, not every sample.
    let odom = messages(&report, "odom");
    let hz = odom.len() as f64 / seconds;
    assert!(
        (25.0..=60.0).contains(&hz),
        "/odom at {hz:.1} Hz, configured 50"
    );

    for m in odom {
        let d = &m["data"];
        assert_eq!(
            (
                d["header"]["frame_id"].as_str(),
                d["child_frame_id"].as_str()
            ),
            (Some("odom"), Some("base_link"))
        );
        let (st, dt) = state_at(&rec.states, &d["header"]["stamp"], offset);
        assert!(
            dt < 1_000_000,
            "no state within 1 ms of the stamp ({dt} ns)"
        );
        let p = &d["pose"]["pose"];
        assert_close(num(&p["position"]["x"]), st.x_world, "x");
        assert_close(num(&p["position"]["y"]), st.y_world, "y");
        assert!(wrap(yaw(&p["orientation"]) - st.delta).abs() < 1e-9, "yaw");
        assert_close(num(&d["twist"]["twist"]["linear"]["x"]), st.v, "v");
        assert_close(num(&d["twist"]["twist"]["angular"]["z"]), st.omega, "omega");
        for cov in [&d["pose"]["covariance"], &d["twist"]["covariance"]] {
            let c: Vec<f64> = cov.as_array().unwrap().iter().map(num).collect();
            assert_eq!(c.len(), 36);
            for (i, v) in c.iter().enumerate() {
                if i % 7 == 0 {
                    assert!(*v > 0.0, "a zero variance on the diagonal: {c:?}");
                } else {
                    assert_eq!(*v, 0.0);
                }
            }
        }
    }
    for m in messages(&report, "tf") {
        let t = &m["data"]["transforms"][0];
        let (st, _) = state_at(&rec.states, &t["header"]["stamp"], offset);
        assert_eq!(t["child_frame_id"], "base_link");
        assert_close(num(&t["transform"]["translation"]["x"]), st.x_world, "tf x");
    }
    for m in messages(&report, "imu") {
        let d = &m["data"];
        assert_eq!(
            num(&d["orientation_covariance"][0]),
            -1.0,
            "no orientation estimate"
        );
        let (st, _) = state_at(&rec.states, &d["header"]["stamp"], offset);
        assert_close(num(&d["angular_velocity"]["y"]), st.theta_dot, "pitch rate");
        assert_close(num(&d["angular_velocity"]["z"]), st.omega, "yaw rate");
    }
    for m in messages(&report, "joint_states") {
        let d = &m["data"];
        assert_eq!(
            d["name"],
            serde_json::json!(["left_wheel_joint", "right_wheel_joint"])
        );
        let (st, _) = state_at(&rec.states, &d["header"]["stamp"], offset);
        let v: Vec<f64> = d["velocity"].as_array().unwrap().iter().map(num).collect();
        assert!(
            (v[0] - (st.v - st.omega * TRACK / 2.0) / R).abs() < 1e-9,
            "left wheel rate"
        );
        assert!(
            (v[1] - (st.v + st.omega * TRACK / 2.0) / R).abs() < 1e-9,
            "right wheel rate"
        );
    }
    let volts: Vec<f32> = rec.health.iter().map(|h| h.battery_v).collect();
    for m in messages(&report, "battery_state") {
        let d = &m["data"];
        let v = num(&d["voltage"]) as f32;
        assert!(volts.contains(&v), "voltage {v} is no health sample's");
        let pct = num(&d["percentage"]);
        assert!((0.0..=1.0).contains(&pct), "percentage {pct}");
        assert!(
            num(&d["charge"]).is_nan() && num(&d["temperature"]).is_nan(),
            "unmeasured as NaN"
        );
    }
    let diag = &messages(&report, "diagnostics").last().unwrap()["data"]["status"];
    let controller = diag
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "balanced: controller")
        .expect("the controller's status");
    assert_eq!(controller["message"], "Running");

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
    let (_system, collector, ns, bridge) =
        rig("ros-drive", &commands_reference(), &cmd_vel_on(false));
    // 20 Hz for 3 s, each message's linear.x its own (0.2 + k·1e-4), so each is found in the loop.
    let sent = ns.peer(&[
        "publish",
        "--unstamped",
        "--v",
        "0.2",
        "--w",
        "0.1",
        "--v-step",
        "0.0001",
        "--rate",
        "20",
        "--seconds",
        "3",
        "--wait-match",
        "5",
    ]);
    let offset = realtime_minus_monotonic();
    std::thread::sleep(Duration::from_secs(2));
    let rec = collector.snapshot();
    let inputs = velocity_inputs(&rec.states);
    assert!(
        !inputs.is_empty(),
        "no velocity reached the loop\n{}",
        bridge.log()
    );

    let sends = sent["sends"].as_array().unwrap();
    let mut latencies_ms = Vec::new();
    for s in sends {
        let (real, v) = (s[0].as_i64().unwrap() as i128, num(&s[1]));
        if let Some(st) = inputs.iter().find(|st| st.input_v == v) {
            latencies_ms.push((st.t_ns as i128 + offset - real) as f64 * 1e-6);
        }
    }
    latencies_ms.sort_by(f64::total_cmp);
    assert!(
        latencies_ms.len() * 2 >= sends.len(),
        "only {} of {} messages reached the loop",
        latencies_ms.len(),
        sends.len()
    );
    eprintln!(
        "/cmd_vel -> loop input: {} of {} messages, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        latencies_ms.len(),
        sends.len(),
        percentile(&latencies_ms, 0.5),
        percentile(&latencies_ms, 0.99),
        latencies_ms.last().unwrap()
    );
    let v_ref_max = rec.states.iter().map(|s| s.v_ref).fold(0.0, f64::max);
    assert!(
        v_ref_max > 0.19,
        "the reference reached only {v_ref_max} m/s"
    );

    // The stream stops: one zero after the bridge's timeout, then the acceleration ramp.
    let last_send = sends.last().unwrap()[0].as_i64().unwrap() as i128;
    let last_v = num(&sends.last().unwrap()[1]);
    let at_rest = rec
        .states
        .iter()
        .find(|s| s.t_ns as i128 + offset > last_send && s.v_ref == 0.0 && s.omega_ref == 0.0)
        .expect("the reference never came to rest");
    let rest_s = (at_rest.t_ns as i128 + offset - last_send) as f64 * 1e-9;
    let bound = TIMEOUT_S + last_v / ACCEL + 0.25;
    eprintln!("stream stopped -> reference at rest: {rest_s:.3} s (bound {bound:.3} s)");
    assert!(
        rest_s <= bound,
        "at rest {rest_s:.3} s after the last message, bound {bound:.3} s"
    );
    assert!(bridge.log().contains("went quiet"), "{}", bridge.log());
}

#[test]
fn with_cmd_vel_disabled_nothing_in_ros_moves_the_robot() {
    let (system, collector, ns, bridge) = rig("ros-disabled", &commands_reference(), &[]);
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
    let (system, collector, ns, bridge) = rig("ros-bad", &commands_reference(), &cmd_vel_on(true));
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
    let (system, collector, ns, bridge) =
        rig("ros-flood", &commands_reference(), &cmd_vel_on(false));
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
