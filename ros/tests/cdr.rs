//! The bridge's message structs (ros/src/msg.rs, written from the `.msg` files) against hiroz's
//! (generated from ROS 2 Jazzy's `.msg` files at build time): the same values give the same CDR
//! bytes, so both middlewares carry what ROS 2 expects; and payloads that do not decode are
//! errors, never panics.

use hiroz::msg::ZMessage;
use ros_bridge::msg::*;
use ros_bridge::zenoh_side::{cdr, from_cdr, CDR_LE};
use serde::de::DeserializeOwned;
use serde::Serialize;

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_797_000_000,
            nanosec: 123_456_789,
        },
        frame_id: frame.into(),
    }
}

/// Ours → CDR → hiroz's type → hiroz's own CDR: byte for byte the same.
fn same_bytes<Ours: Serialize, Theirs: ZMessage + DeserializeOwned>(m: &Ours) {
    let ours = cdr(m).unwrap();
    assert_eq!(ours[..4], CDR_LE);
    let theirs: Theirs = from_cdr(&ours).unwrap();
    let native = ZMessage::serialize(&theirs);
    assert_eq!(ours, native.to_vec(), "{}", std::any::type_name::<Theirs>());
}

fn odometry() -> Odometry {
    let mut cov = [0.0; 36];
    for (i, c) in cov.iter_mut().enumerate() {
        *c = i as f64 * 0.5;
    }
    Odometry {
        header: header("odom"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: 1.5,
                    y: -2.25,
                    z: 0.0,
                },
                orientation: Quaternion::from_yaw(0.7),
            },
            covariance: cov,
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: 0.3,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: -0.4,
                },
            },
            covariance: cov,
        },
    }
}

#[test]
fn every_message_serializes_as_hiroz_generated_type_does() {
    same_bytes::<_, hiroz_msgs::nav_msgs::Odometry>(&odometry());
    same_bytes::<_, hiroz_msgs::tf2_msgs::TFMessage>(&TfMessage {
        transforms: vec![TransformStamped {
            header: header("odom"),
            child_frame_id: "base_link".into(),
            transform: Transform {
                translation: Vector3 {
                    x: 1.0,
                    y: 2.0,
                    z: 0.0,
                },
                rotation: Quaternion::from_yaw(-1.0),
            },
        }],
    });
    let mut c9 = [0.0; 9];
    c9[0] = -1.0;
    c9[4] = 0.01;
    same_bytes::<_, hiroz_msgs::sensor_msgs::Imu>(&Imu {
        header: header("base_link"),
        orientation: Quaternion::from_yaw(0.0),
        orientation_covariance: c9,
        angular_velocity: Vector3 {
            x: 0.0,
            y: 0.2,
            z: 0.3,
        },
        angular_velocity_covariance: c9,
        linear_acceleration: Vector3::default(),
        linear_acceleration_covariance: c9,
    });
    same_bytes::<_, hiroz_msgs::sensor_msgs::BatteryState>(&BatteryState {
        header: header(""),
        voltage: 24.4,
        temperature: f32::NAN,
        current: -1.5,
        charge: f32::NAN,
        capacity: f32::NAN,
        design_capacity: f32::NAN,
        percentage: 0.9,
        power_supply_status: power_supply_status::DISCHARGING,
        power_supply_health: power_supply_health::GOOD,
        power_supply_technology: 0,
        present: true,
        cell_voltage: vec![4.1, 4.0],
        cell_temperature: vec![],
        location: "base".into(),
        serial_number: String::new(),
    });
    same_bytes::<_, hiroz_msgs::sensor_msgs::JointState>(&JointState {
        header: header(""),
        name: vec!["left_wheel_joint".into(), "right_wheel_joint".into()],
        position: vec![0.5, -0.5],
        velocity: vec![4.0, 5.0],
        effort: vec![],
    });
    same_bytes::<_, hiroz_msgs::diagnostic_msgs::DiagnosticArray>(&DiagnosticArray {
        header: header(""),
        status: vec![DiagnosticStatus {
            level: level::WARN,
            name: "balanced: control loop".into(),
            message: "3 overruns".into(),
            hardware_id: "balanced".into(),
            values: vec![KeyValue {
                key: "overruns".into(),
                value: "3".into(),
            }],
        }],
    });
    same_bytes::<_, hiroz_msgs::geometry_msgs::Twist>(&odometry().twist.twist);
    same_bytes::<_, hiroz_msgs::geometry_msgs::TwistStamped>(&TwistStamped {
        header: header("base_link"),
        twist: odometry().twist.twist,
    });
}

#[test]
fn payloads_that_do_not_decode_are_errors() {
    let good = cdr(&TwistStamped::default()).unwrap();
    for (bad, why) in [
        (vec![], "shorter than the CDR header"),
        (vec![0, 1, 0], "shorter than the CDR header"),
        (vec![0, 0, 0, 0, 1, 2, 3], "not CDR_LE"),
        (vec![0, 1, 0, 0, 7], ""),
        (good[..good.len() - 1].to_vec(), ""),
        // A frame_id of 4 GB: refused, not allocated.
        (
            [&CDR_LE[..], &[0; 8], &[0xff, 0xff, 0xff, 0xff]].concat(),
            "",
        ),
    ] {
        let err = from_cdr::<TwistStamped>(&bad).unwrap_err();
        assert!(err.contains(why), "{bad:?}: {err}");
    }
    assert_eq!(
        from_cdr::<TwistStamped>(&good).unwrap(),
        TwistStamped::default()
    );
}
