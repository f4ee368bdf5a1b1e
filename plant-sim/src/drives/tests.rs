use super::*;
use drivers::InputMode;

const MS: u64 = 1_000_000;

fn armed(node: NodeId) -> Axis {
    let mut a = Axis::new(node);
    a.on_message(
        &Message::SetControllerMode {
            node,
            control_mode: ControlMode::TorqueControl,
            input_mode: InputMode::Passthrough,
        },
        0,
    );
    a.on_message(
        &Message::SetAxisState {
            node,
            state: AxisState::ClosedLoopControl,
        },
        0,
    );
    a
}

#[test]
fn torque_is_applied_only_in_closed_loop_torque_control() {
    let node = NodeId::new(0).unwrap();
    let mut a = Axis::new(node);
    a.on_message(
        &Message::SetInputTorque {
            node,
            torque_nm: 1.0,
        },
        0,
    );
    assert_eq!(a.applied_motor_torque(10.0), 0.0, "idle");
    let mut a = armed(node);
    a.on_message(
        &Message::SetInputTorque {
            node,
            torque_nm: 1.5,
        },
        MS,
    );
    assert_eq!(a.applied_motor_torque(10.0), 1.5);
    assert_eq!(a.applied_motor_torque(1.0), 1.0, "the drive's own limit");
    a.on_message(
        &Message::SetInputTorque {
            node: NodeId::new(1).unwrap(),
            torque_nm: 3.0,
        },
        MS,
    );
    assert_eq!(
        a.torque_setpoint, 1.5,
        "frames for another node are not ours"
    );
}

#[test]
fn the_watchdog_disarms_a_silent_axis_and_says_so() {
    let node = NodeId::new(1).unwrap();
    let mut a = armed(node);
    for k in 1..50 {
        a.on_message(
            &Message::SetInputTorque {
                node,
                torque_nm: 0.5,
            },
            k * MS,
        );
        a.tick(k * MS, 100 * MS);
    }
    assert_eq!(a.state, AxisState::ClosedLoopControl);
    a.tick(149 * MS, 100 * MS);
    assert_eq!(a.state, AxisState::ClosedLoopControl, "within the timeout");
    a.tick(150 * MS, 100 * MS);
    assert_eq!(a.state, AxisState::Idle);
    assert_eq!(a.error, error::WATCHDOG_TIMER_EXPIRED);
    assert_eq!(a.applied_motor_torque(10.0), 0.0);
    assert!(matches!(
        a.heartbeat(),
        Message::Heartbeat {
            axis_error: error::WATCHDOG_TIMER_EXPIRED,
            axis_state: AxisState::Idle,
            ..
        }
    ));
    // It does not re-arm until the errors are cleared.
    a.on_message(
        &Message::SetAxisState {
            node,
            state: AxisState::ClosedLoopControl,
        },
        200 * MS,
    );
    assert_eq!(a.state, AxisState::Idle);
    a.on_message(
        &Message::ClearErrors {
            node,
            identify: false,
        },
        201 * MS,
    );
    a.on_message(
        &Message::SetAxisState {
            node,
            state: AxisState::ClosedLoopControl,
        },
        202 * MS,
    );
    assert_eq!(a.state, AxisState::ClosedLoopControl);
}

#[test]
fn estop_disarms_with_its_error_and_requests_are_answered() {
    let node = NodeId::new(0).unwrap();
    let mut a = armed(node);
    a.on_message(&Message::Estop { node }, MS);
    assert_eq!(
        (a.state, a.error),
        (AxisState::Idle, error::ESTOP_REQUESTED)
    );
    let answer = a.on_message(&Message::GetError { node }, 2 * MS);
    assert_eq!(
        answer,
        Some(Message::Error {
            node,
            active_errors: error::ESTOP_REQUESTED,
            disarm_reason: error::ESTOP_REQUESTED
        })
    );
}

fn powered() -> AxisPower {
    AxisPower {
        bus_voltage_v: 23.5,
        bus_current_a: 1.25,
        iq_setpoint_a: 12.0,
        iq_measured_a: 11.5,
        torque_estimate_nm: 0.95,
        motor_c: 41.0,
        fet_c: 33.0,
        trips: 0,
    }
}

#[test]
fn every_request_is_answered_with_the_power_sides_values() {
    let map = drivers::NodeMap::new(0, 1, drivers::OdriveFirmware::V0_6).unwrap();
    let node = map.node(drivers::Wheel::Left);
    let mut a = armed(node);
    a.on_message(
        &Message::SetInputTorque {
            node,
            torque_nm: 1.0,
        },
        MS,
    );
    assert_eq!(a.update_power(powered()), 0);
    let expected = [
        (
            Message::GetVersion { node },
            Message::Version {
                node,
                protocol: 2,
                hw: [3, 6, 56],
                fw: [0, 6, 10, 0],
            },
        ),
        (
            Message::GetBusVoltageCurrent { node },
            Message::BusVoltageCurrent {
                node,
                voltage_v: 23.5,
                current_a: 1.25,
            },
        ),
        (
            Message::GetTemperature { node },
            Message::Temperature {
                node,
                fet_c: 33.0,
                motor_c: 41.0,
            },
        ),
        (
            Message::GetIq { node },
            Message::Iq {
                node,
                setpoint_a: 12.0,
                measured_a: 11.5,
            },
        ),
        (
            Message::GetTorques { node },
            Message::Torques {
                node,
                target_nm: 1.0,
                estimate_nm: 0.95,
            },
        ),
    ];
    for (request, answer) in expected {
        // Over the wire: the request is an RTR frame, the answer a data frame.
        let frame = request.encode();
        assert!(frame.is_remote(), "{request:?}");
        let heard = Message::decode(&frame, &map).unwrap();
        let reply = a.on_message(&heard, 2 * MS).expect("answered");
        assert_eq!(Message::decode(&reply.encode(), &map), Ok(answer));
        assert_eq!(a.on_message(&request, 2 * MS), Some(answer));
    }
    // The cyclic telemetry carries the same values.
    assert_eq!(
        a.telemetry().to_vec(),
        expected[1..].iter().map(|e| e.1).collect::<Vec<_>>()
    );
    let other = NodeId::new(0).unwrap();
    assert_eq!(a.on_message(&Message::GetIq { node: other }, 3 * MS), None);
}

#[test]
fn a_tripped_protection_disarms_the_axis_with_its_bit() {
    let node = NodeId::new(0).unwrap();
    let mut a = armed(node);
    a.on_message(
        &Message::SetInputTorque {
            node,
            torque_nm: 1.0,
        },
        MS,
    );
    let low = AxisPower {
        trips: error::DC_BUS_UNDER_VOLTAGE,
        ..powered()
    };
    assert_eq!(a.update_power(low), error::DC_BUS_UNDER_VOLTAGE);
    assert_eq!(a.state, AxisState::Idle);
    assert_eq!(a.applied_motor_torque(10.0), 0.0);
    assert!(matches!(
        a.heartbeat(),
        Message::Heartbeat {
            axis_error: error::DC_BUS_UNDER_VOLTAGE,
            axis_state: AxisState::Idle,
            ..
        }
    ));
    assert_eq!(a.update_power(low), 0, "raised once while it lasts");
    let arm = Message::SetAxisState {
        node,
        state: AxisState::ClosedLoopControl,
    };
    a.on_message(&arm, 2 * MS);
    assert_eq!(a.state, AxisState::Idle, "no arming with the error active");
    let clear = Message::ClearErrors {
        node,
        identify: false,
    };
    a.on_message(&clear, 3 * MS);
    assert_eq!(
        a.update_power(low),
        error::DC_BUS_UNDER_VOLTAGE,
        "still low"
    );
    a.on_message(&clear, 4 * MS);
    assert_eq!(a.update_power(powered()), 0);
    a.on_message(&arm, 5 * MS);
    assert_eq!(a.state, AxisState::ClosedLoopControl, "recovered");
    let both = error::MOTOR_OVER_TEMP | error::INVERTER_OVER_TEMP;
    assert_eq!(
        a.update_power(AxisPower {
            trips: both,
            ..powered()
        }),
        both
    );
    assert_eq!((a.state, a.error), (AxisState::Idle, both));
    assert_eq!(error::names(both), "MOTOR_OVER_TEMP|INVERTER_OVER_TEMP");
}

/// Both axes armed on `power`, commanded `torque_nm`, stepped `steps` periods of 1 ms as the
/// real-time loop does.
fn run_on(power: &mut PowerModel, torque_nm: f32, steps: usize) -> [Axis; 2] {
    let mut axes = [0, 1].map(|n| armed(NodeId::new(n).unwrap()));
    for (k, axis) in axes.iter_mut().enumerate() {
        axis.on_message(
            &Message::SetInputTorque {
                node: NodeId::new(k as u8).unwrap(),
                torque_nm,
            },
            MS,
        );
    }
    for _ in 0..steps {
        let commanded = axes.map(|a| f64::from(a.applied_motor_torque(10.0)));
        power.step(1e-3, commanded, [3.0, 3.0]);
        update_from_power(&mut axes, power, 0.0);
    }
    axes
}

#[test]
fn the_power_model_trips_the_axes_it_feeds() {
    use crate::power::tests::healthy;
    use crate::sim_config::PowerConfig;
    // An aged, nearly empty pack: 2 N·m at 3 turns/s on both wheels sags it below 18 V.
    let mut weak = PowerModel::new(&PowerConfig {
        soc_start: 0.02,
        internal_resistance_ohm: 0.5,
        ..healthy()
    });
    let axes = run_on(&mut weak, 2.0, 5);
    for a in axes {
        assert_eq!(
            (a.state, a.error),
            (AxisState::Idle, error::DC_BUS_UNDER_VOLTAGE)
        );
    }
    assert!(weak.extremes().0 < 18.0);
    let mut hot = PowerModel::new(&PowerConfig {
        motor_temp_start_c: [115.0, 25.0],
        fet_temp_start_c: [25.0, 125.0],
        ..healthy()
    });
    let [right, left] = run_on(&mut hot, 0.5, 1);
    assert_eq!(
        (right.state, right.error),
        (AxisState::Idle, error::MOTOR_OVER_TEMP)
    );
    assert_eq!(
        (left.state, left.error),
        (AxisState::Idle, error::INVERTER_OVER_TEMP)
    );
    let [right, left] = run_on(&mut PowerModel::new(&healthy()), 0.5, 100);
    assert_eq!(
        (right.state, left.state),
        (AxisState::ClosedLoopControl, AxisState::ClosedLoopControl)
    );
}

#[test]
fn a_dead_motor_reads_zero_while_its_targets_follow_the_command() {
    use crate::power::tests::healthy;
    use crate::sim_config::{DeadMotor, PowerConfig};
    let mut power = PowerModel::new(&PowerConfig {
        dead_motor: DeadMotor::Right,
        ..healthy()
    });
    let [mut right, left] = run_on(&mut power, 1.2, 10);
    assert_eq!(
        right.state,
        AxisState::ClosedLoopControl,
        "the drive itself is fine"
    );
    assert_eq!(
        power.produced_torque(0, f64::from(right.applied_motor_torque(10.0))),
        0.0
    );
    let node = right.node;
    assert_eq!(
        right.on_message(&Message::GetTorques { node }, 2 * MS),
        Some(Message::Torques {
            node,
            target_nm: 1.2,
            estimate_nm: 0.0
        })
    );
    let Some(Message::Iq {
        setpoint_a,
        measured_a,
        ..
    }) = right.on_message(&Message::GetIq { node }, 2 * MS)
    else {
        panic!("no Iq answer");
    };
    assert!((setpoint_a - 1.2 / 0.5).abs() < 1e-4 && measured_a == 0.0);
    let p = left.power();
    assert!((p.torque_estimate_nm - 1.2).abs() < 1e-6 && (p.iq_measured_a - 2.4).abs() < 1e-6);
}

#[test]
fn cyclic_telemetry_goes_out_at_its_interval_and_never_at_zero() {
    let at_1khz = |ms: f64| {
        let c = Cadence::new(ms, 1e-3);
        (0..1000u64).filter(|s| c.due(*s)).collect::<Vec<_>>()
    };
    let fifty = at_1khz(50.0);
    assert_eq!(fifty.len(), 20);
    assert!(fifty.iter().enumerate().all(|(k, s)| *s == 50 * k as u64));
    assert_eq!(at_1khz(10.0).len(), 100);
    assert!(at_1khz(0.0).is_empty(), "0: only on request");
    assert_eq!(at_1khz(0.2).len(), 1000, "at most once a step");
    // Four messages per axis per occasion, each from that axis.
    let node = NodeId::new(1).unwrap();
    let a = Axis::new(node);
    assert!(a.telemetry().iter().all(|m| m.node() == Some(node)));
}
