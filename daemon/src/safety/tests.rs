use super::*;

const MS: u64 = 1_000_000;

fn thresholds() -> Thresholds {
    Thresholds {
        sensor_stale_ns: 50 * MS,
        heartbeat_timeout_ns: 300 * MS,
        arming_timeout_ns: 3000 * MS,
        tilt_rad: 1.2,
        repeat_ns: 100 * MS,
        foreign_quiet_ns: 500 * MS,
    }
}

/// Everything fresh and healthy at `now`.
fn healthy(now: u64) -> Observation {
    let drive = DriveStatus {
        last_heartbeat_ns: Some(now),
        closed_loop: true,
        axis_error: 0,
    };
    Observation {
        now_ns: now,
        sensor_last_ns: [Some(now); 4],
        drives: [drive; 2],
        theta: 0.01,
        measurement_finite: true,
        bus_off: false,
        bus_errors: 0,
        request: None,
        foreign: None,
        health: HealthGate::default(),
    }
}

/// Past the first listening window: an arm here is taken at once.
const T0: u64 = 1000 * MS;

/// Started at 0, asked to arm at T0: Arming, the arm sequence sent.
fn arming() -> Safety {
    let mut s = Safety::new(thresholds());
    assert_eq!(s.step(&healthy(0)).mode, Mode::Init);
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(T0)
    });
    assert_eq!(d.mode, Mode::Arming);
    assert!(d.drives.arm && d.zero_torque && !d.control);
    s
}

/// [`arming`], then Running from T0 + CLEAR_SETTLE_NS.
fn running() -> Safety {
    let mut s = arming();
    let d = s.step(&healthy(T0 + CLEAR_SETTLE_NS));
    assert_eq!(d.mode, Mode::Running);
    assert_eq!(d.transition.map(|t| t.cause), Some(Cause::Armed));
    assert!(d.control && !d.zero_torque);
    s
}

/// The fault must stop the robot in the very period it is observed.
fn assert_stops_now(d: &Decision, cause: Cause, words: &str) {
    assert_eq!(d.mode, Mode::Fault);
    assert!(!d.control && d.zero_torque && d.drives.idle, "{d:?}");
    let t = d.transition.expect("a transition");
    assert_eq!((t.from, t.to, t.cause), (Mode::Running, Mode::Fault, cause));
    assert!(t.detail.as_str().contains(words), "{:?}", t.detail);
}

#[test]
fn each_fault_stops_the_robot_in_the_same_period() {
    let now = T0 + 30 * MS;
    let cases: Vec<(Observation, Cause, &str)> = vec![
        (
            Observation {
                bus_off: true,
                ..healthy(now)
            },
            Cause::BusOff,
            "bus-off",
        ),
        (
            Observation {
                bus_errors: 3,
                ..healthy(now)
            },
            Cause::BusError,
            "3 bus errors",
        ),
        (
            {
                let mut o = healthy(now);
                o.drives[1].axis_error = 0x400;
                o
            },
            Cause::DriveError,
            "left drive reports axis error 0x00000400",
        ),
        (
            {
                let mut o = healthy(T0 + 400 * MS);
                o.drives[0].last_heartbeat_ns = Some(T0 + 50 * MS);
                o
            },
            Cause::DriveSilent,
            "right drive heartbeat silent for 350.0 ms",
        ),
        (
            {
                let mut o = healthy(now);
                o.drives[0].closed_loop = false;
                o
            },
            Cause::DriveNotClosedLoop,
            "right drive left closed-loop",
        ),
        (
            {
                let mut o = healthy(T0 + 100 * MS);
                o.sensor_last_ns[2] = Some(T0 + 40 * MS);
                o
            },
            Cause::SensorStale,
            "right encoder stale for 60.0 ms (limit 50.0 ms)",
        ),
        (
            Observation {
                measurement_finite: false,
                ..healthy(now)
            },
            Cause::NonFinite,
            "not finite",
        ),
        (
            Observation {
                theta: -1.3,
                ..healthy(now)
            },
            Cause::Tilt,
            "1.300 rad beyond",
        ),
        (
            Observation {
                foreign: Some(torque_frame()),
                ..healthy(now)
            },
            Cause::ForeignController,
            "another controller on the bus: Set_Input_Torque (0x00e) to node 0",
        ),
    ];
    for (o, cause, words) in cases {
        let mut s = running();
        let d = s.step(&o);
        assert_stops_now(&d, cause, words);
        if cause == Cause::ForeignController {
            // Then hands off: a_foreign_frame_while_running_faults_then_the_drives_are_left_alone.
            continue;
        }
        // And it stays stopped, with the idle command repeated, until told otherwise.
        let d = s.step(&healthy(o.now_ns + 150 * MS));
        assert_eq!(d.mode, Mode::Fault);
        assert!(d.zero_torque && !d.control && d.drives.idle);
        let d = s.step(&healthy(o.now_ns + 160 * MS));
        assert!(
            d.transition.is_none() && !d.drives.idle,
            "idle is repeated every 100 ms, not every period"
        );
    }
}

#[test]
fn staleness_within_the_limit_is_tolerated() {
    let mut s = running();
    let mut o = healthy(T0 + 100 * MS);
    o.sensor_last_ns = [Some(T0 + 51 * MS); 4];
    o.drives[0].last_heartbeat_ns = Some(T0);
    assert_eq!(s.step(&o).mode, Mode::Running);
}

#[test]
fn a_non_finite_controller_output_stops_in_the_same_period() {
    let mut s = running();
    let d = s.non_finite_output(T0 + 25 * MS);
    assert_eq!(d.mode, Mode::Fault);
    assert!(d.zero_torque && d.drives.idle && !d.control);
    assert_eq!(d.transition.unwrap().cause, Cause::NonFinite);
}

#[test]
fn faults_rearm_only_when_told_to() {
    let mut s = running();
    let t1 = T0 + 30 * MS;
    s.step(&Observation {
        theta: 1.5,
        ..healthy(t1)
    });
    for k in 1..50 {
        assert_eq!(s.step(&healthy(t1 + k * 10 * MS)).mode, Mode::Fault);
    }
    let t2 = t1 + 600 * MS;
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(t2)
    });
    assert_eq!(d.mode, Mode::Arming);
    assert!(d.drives.arm);
    assert_eq!(s.step(&healthy(t2 + CLEAR_SETTLE_NS)).mode, Mode::Running);
}

#[test]
fn arming_waits_for_closed_loop_and_fresh_sensors_then_times_out() {
    let mut s = Safety::new(thresholds());
    let d = s.step(&healthy(0));
    assert_eq!(d.mode, Mode::Init, "no arming without a request");
    assert!(!d.zero_torque && d.drives == DriveCommands::default());
    s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(T0)
    });
    let mut o = healthy(T0 + CLEAR_SETTLE_NS);
    o.drives[1].closed_loop = false;
    let d = s.step(&o);
    assert_eq!(d.mode, Mode::Arming);
    assert!(d.zero_torque, "zero torque feeds the watchdog while arming");
    // The arm sequence is repeated every 100 ms while waiting.
    let at = |o: &mut Observation, t: u64| {
        o.now_ns = t;
        o.drives[0].last_heartbeat_ns = Some(t);
        o.drives[1].last_heartbeat_ns = Some(t);
        o.sensor_last_ns = [Some(t); 4];
    };
    at(&mut o, T0 + 150 * MS);
    assert!(s.step(&o).drives.arm);
    at(&mut o, T0 + 3001 * MS);
    let d = s.step(&o);
    assert_eq!(d.mode, Mode::Fault);
    assert_eq!(d.transition.unwrap().cause, Cause::ArmingTimeout);
    assert!(d.drives.idle);
}

#[test]
fn arming_never_completes_with_a_drive_error_or_a_fallen_robot() {
    let mut s = arming();
    let d = s.step(&Observation {
        theta: 1.4,
        ..healthy(T0 + CLEAR_SETTLE_NS)
    });
    assert_eq!(
        d.mode,
        Mode::Arming,
        "lying on the floor: wait, do not balance"
    );
    let mut o = healthy(T0 + CLEAR_SETTLE_NS + MS);
    o.drives[0].axis_error = 1;
    let d = s.step(&o);
    assert_eq!(
        (d.mode, d.transition.unwrap().cause),
        (Mode::Fault, Cause::DriveError)
    );
}

#[test]
fn estop_disarm_and_stop() {
    let mut s = running();
    let d = s.step(&Observation {
        request: Some(Request::EStop),
        ..healthy(T0 + 30 * MS)
    });
    assert_eq!(d.mode, Mode::Disarmed);
    assert!(d.drives.estop && d.drives.idle && d.zero_torque);

    let mut s = running();
    let d = s.step(&Observation {
        request: Some(Request::Disarm),
        ..healthy(T0 + 30 * MS)
    });
    assert_eq!(
        (d.mode, d.transition.unwrap().cause),
        (Mode::Disarmed, Cause::Disarm)
    );
    assert!(d.drives.idle && !d.drives.estop);

    let mut s = running();
    let d = s.step(&Observation {
        request: Some(Request::Stop),
        ..healthy(T0 + 30 * MS)
    });
    assert_eq!(d.mode, Mode::Stopping);
    assert!(d.drives.idle && d.zero_torque && !d.exit);
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(T0 + 31 * MS)
    });
    assert_eq!(d.mode, Mode::Stopping, "nothing re-arms a stopping daemon");
    assert!(d.drives.idle && d.exit);
}

#[test]
fn disarm_is_refused_where_it_means_nothing_and_arm_while_running_is_ignored() {
    let mut s = Safety::new(thresholds());
    let d = s.step(&Observation {
        request: Some(Request::Disarm),
        ..healthy(0)
    });
    assert_eq!(d.mode, Mode::Init);
    let mut s = running();
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(T0 + 30 * MS)
    });
    assert_eq!(d.mode, Mode::Running);
    assert!(d.transition.is_none() && !d.drives.arm);
}

fn torque_frame() -> ForeignFrame {
    ForeignFrame {
        kind: CommandFrame::SetInputTorque,
        can_id: 0x00E,
        node: 0,
    }
}

/// Disarmed by an e-stop at T0: both drives report ESTOP_REQUESTED until cleared.
fn estopped() -> (Safety, Observation) {
    let mut s = running();
    s.step(&Observation {
        request: Some(Request::EStop),
        ..healthy(T0 + 30 * MS)
    });
    let mut o = healthy(T0 + 40 * MS);
    for d in &mut o.drives {
        d.axis_error = 0x0200_0000;
        d.closed_loop = false;
    }
    assert_eq!(s.step(&o).mode, Mode::Disarmed);
    (s, o)
}

#[test]
fn an_error_heartbeat_from_before_the_clear_does_not_fault_the_arming() {
    let (mut s, mut o) = estopped();
    let arm_at = T0 + 200 * MS;
    // The heartbeat cached when the arm comes in (sent before the clear).
    o.now_ns = arm_at;
    o.request = Some(Request::Arm);
    o.drives[0].last_heartbeat_ns = Some(arm_at - 5 * MS);
    o.drives[1].last_heartbeat_ns = Some(arm_at);
    assert!(s.step(&o).drives.arm);
    o.request = None;
    // The next period still holds it; one more arrives that was on its way.
    o.now_ns = arm_at + MS;
    assert_eq!(s.step(&o).mode, Mode::Arming, "cached heartbeat judged");
    o.now_ns = arm_at + 10 * MS;
    o.drives[0].last_heartbeat_ns = Some(arm_at + 10 * MS);
    let d = s.step(&o);
    assert_eq!(d.mode, Mode::Arming, "in-flight heartbeat judged");
    assert!(d.transition.is_none());
    // A clean closed-loop heartbeat in the same window is no answer either.
    let clean = DriveStatus {
        last_heartbeat_ns: Some(arm_at + 15 * MS),
        closed_loop: true,
        axis_error: 0,
    };
    let mut early = healthy(arm_at + 15 * MS);
    early.drives = [clean; 2];
    assert_eq!(s.step(&early).mode, Mode::Arming);
    // The drives' answer to the clear arms.
    let d = s.step(&healthy(arm_at + CLEAR_SETTLE_NS + MS));
    assert_eq!(d.mode, Mode::Running);
    assert_eq!(d.transition.unwrap().cause, Cause::Armed);
}

#[test]
fn an_error_reported_after_the_clear_still_faults_the_arming() {
    let (mut s, mut o) = estopped();
    let arm_at = T0 + 200 * MS;
    o.now_ns = arm_at;
    o.request = Some(Request::Arm);
    s.step(&o);
    o.request = None;
    let later = arm_at + CLEAR_SETTLE_NS + 5 * MS;
    o.now_ns = later;
    o.drives[1].last_heartbeat_ns = Some(later);
    o.drives[1].axis_error = 0x800;
    let d = s.step(&o);
    assert_eq!(d.mode, Mode::Fault);
    let t = d.transition.unwrap();
    assert_eq!(t.cause, Cause::DriveError);
    assert!(t
        .detail
        .as_str()
        .contains("left drive reports axis error 0x00000800"));
    assert!(d.drives.idle && d.zero_torque);
}

#[test]
fn errors_are_judged_against_the_latest_repeated_clear() {
    let mut s = arming();
    // The right drive has not reached closed loop: the sequence goes out again at 100 ms.
    let mut o = healthy(T0 + 100 * MS);
    o.drives[0].closed_loop = false;
    assert!(s.step(&o).drives.arm, "repeated");
    // Shortly after the repeat, an error still in flight from before it: not a fault.
    o.now_ns = T0 + 105 * MS;
    o.drives[0].last_heartbeat_ns = Some(T0 + 105 * MS);
    o.drives[0].axis_error = 0x0100_0000;
    assert_eq!(s.step(&o).mode, Mode::Arming);
    // Still there well after the repeated clear: the drive has a real error.
    o.now_ns = T0 + 130 * MS;
    o.drives[0].last_heartbeat_ns = Some(T0 + 130 * MS);
    let d = s.step(&o);
    assert_eq!(
        (d.mode, d.transition.unwrap().cause),
        (Mode::Fault, Cause::DriveError)
    );
}

#[test]
fn a_foreign_frame_while_running_faults_then_the_drives_are_left_alone() {
    let mut s = running();
    let t = T0 + 30 * MS;
    let d = s.step(&Observation {
        foreign: Some(torque_frame()),
        ..healthy(t)
    });
    assert_stops_now(
        &d,
        Cause::ForeignController,
        "Set_Input_Torque (0x00e) to node 0",
    );
    // The other controller goes on: not one more frame from us, not even idle repeats.
    for k in 1..=40 {
        let d = s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(t + k * 10 * MS)
        });
        assert_eq!(d.mode, Mode::Fault);
        assert!(d.transition.is_none(), "one event, not one per frame");
        assert!(
            !d.zero_torque && d.drives == DriveCommands::default(),
            "touched the drives at {k}: {d:?}"
        );
    }
    // Quiet for the window: the drives are ours to keep idle again.
    let last = t + 400 * MS;
    let d = s.step(&healthy(last + 499 * MS));
    assert!(!d.zero_torque && !d.drives.idle);
    let d = s.step(&healthy(last + 500 * MS));
    assert!(d.zero_torque && d.drives.idle);
}

#[test]
fn a_foreign_frame_while_arming_faults_too() {
    let mut s = arming();
    let d = s.step(&Observation {
        foreign: Some(ForeignFrame {
            kind: CommandFrame::SetAxisState,
            can_id: 0x027,
            node: 1,
        }),
        ..healthy(T0 + MS)
    });
    assert_eq!(d.mode, Mode::Fault);
    assert!(d.drives.idle && d.zero_torque);
    let t = d.transition.unwrap();
    assert_eq!((t.from, t.cause), (Mode::Arming, Cause::ForeignController));
    assert_eq!(
        t.detail.as_str(),
        "another controller on the bus: Set_Axis_State (0x027) to node 1"
    );
}

#[test]
fn a_daemon_that_never_armed_sends_nothing_even_when_stopped() {
    let mut s = Safety::new(thresholds());
    for k in 0..300 {
        let d = s.step(&healthy(k * 10 * MS));
        assert_eq!(d.mode, Mode::Init);
        assert!(!d.zero_torque && d.drives == DriveCommands::default() && !d.control);
    }
    let d = s.step(&Observation {
        request: Some(Request::Stop),
        ..healthy(3000 * MS)
    });
    assert_eq!(d.mode, Mode::Stopping);
    assert!(!d.zero_torque && !d.drives.idle, "{d:?}");
    let d = s.step(&healthy(3001 * MS));
    assert!(d.exit && !d.zero_torque && !d.drives.idle);
}

#[test]
fn arming_is_refused_while_another_controller_is_heard() {
    let mut s = Safety::new(thresholds());
    s.step(&healthy(0));
    // First heard: one event saying so, nothing sent.
    let d = s.step(&Observation {
        foreign: Some(torque_frame()),
        ..healthy(T0 - 100 * MS)
    });
    let t = d.transition.expect("an event");
    assert_eq!(
        (t.from, t.to, t.cause),
        (Mode::Init, Mode::Init, Cause::ForeignController)
    );
    assert_eq!(
        t.detail.as_str(),
        "another controller on the bus: Set_Input_Torque (0x00e) to node 0; drives left alone"
    );
    assert!(!d.zero_torque && d.drives == DriveCommands::default());
    let d = s.step(&Observation {
        foreign: Some(torque_frame()),
        ..healthy(T0 - 10 * MS)
    });
    assert!(d.transition.is_none());
    // The arm: refused, with the reason, and still nothing sent.
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(T0)
    });
    assert_eq!(d.mode, Mode::Init);
    assert!(!d.zero_torque && d.drives == DriveCommands::default());
    let t = d.transition.expect("the refusal as an event");
    assert_eq!(
        (t.from, t.to, t.cause),
        (Mode::Init, Mode::Init, Cause::ForeignController)
    );
    assert_eq!(
        t.detail.as_str(),
        "arm refused: another controller on the bus: Set_Input_Torque (0x00e) to node 0 10 ms ago"
    );
    assert_eq!(s.cause(), Cause::ForeignController);
    // Refused, not deferred: nothing arms by itself once the other controller is gone.
    let d = s.step(&healthy(T0 + 600 * MS));
    assert_eq!(d.mode, Mode::Init);
    // Asked again after the quiet window: arms.
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(T0 + 600 * MS)
    });
    assert_eq!(d.mode, Mode::Arming);
    assert!(d.drives.arm);
}

#[test]
fn the_first_arm_waits_for_the_listening_window_and_honours_what_it_heard() {
    // Quiet bus: an arm on start goes out once the window has passed.
    let mut s = Safety::new(thresholds());
    let d = s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(0)
    });
    assert_eq!(d.mode, Mode::Init);
    assert!(!d.drives.arm && !d.zero_torque);
    for k in 1..50 {
        let d = s.step(&healthy(k * 10 * MS));
        assert_eq!(d.mode, Mode::Init, "at {k}0 ms");
        assert!(d.drives == DriveCommands::default() && !d.zero_torque);
    }
    let d = s.step(&healthy(500 * MS));
    assert_eq!(d.mode, Mode::Arming);
    assert!(d.drives.arm);

    // Another controller heard inside the window: the arm is refused when it ends.
    let mut s = Safety::new(thresholds());
    s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(0)
    });
    s.step(&Observation {
        foreign: Some(torque_frame()),
        ..healthy(300 * MS)
    });
    let d = s.step(&healthy(500 * MS));
    assert_eq!(d.mode, Mode::Init);
    assert!(d.drives == DriveCommands::default() && !d.zero_torque);
    let t = d.transition.expect("the refusal");
    assert!(t.detail.as_str().starts_with("arm refused"), "{t:?}");
    // An e-stop cancels a waiting arm.
    let mut s = Safety::new(thresholds());
    s.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(0)
    });
    s.step(&Observation {
        request: Some(Request::EStop),
        ..healthy(100 * MS)
    });
    assert_eq!(s.step(&healthy(600 * MS)).mode, Mode::Disarmed);
}

#[test]
fn stopped_drives_another_controller_commands_are_not_touched() {
    let mut s = running();
    let t = T0 + 30 * MS;
    s.step(&Observation {
        foreign: Some(torque_frame()),
        ..healthy(t)
    });
    // Disarm and SIGTERM while it is heard: no idle, no zero torque.
    let d = s.step(&Observation {
        request: Some(Request::Disarm),
        foreign: Some(torque_frame()),
        ..healthy(t + 10 * MS)
    });
    assert_eq!(d.mode, Mode::Disarmed);
    assert!(!d.drives.idle && !d.zero_torque);
    let d = s.step(&Observation {
        request: Some(Request::Stop),
        ..healthy(t + 20 * MS)
    });
    assert_eq!(d.mode, Mode::Stopping);
    assert!(!d.drives.idle && !d.zero_torque);
    // An operator's e-stop always goes out.
    let mut s = running();
    s.step(&Observation {
        foreign: Some(torque_frame()),
        ..healthy(t)
    });
    let d = s.step(&Observation {
        request: Some(Request::EStop),
        ..healthy(t + 10 * MS)
    });
    assert!(d.drives.estop && d.drives.idle);
}

#[test]
fn foreign_frames_pack_into_one_word_and_refusals_expire() {
    for kind in CommandFrame::ALL {
        let f = ForeignFrame {
            kind,
            can_id: 0x7E7,
            node: 63,
        };
        assert_eq!(ForeignFrame::unpack(f.pack()), Some(f));
    }
    assert_eq!(ForeignFrame::unpack(0xFF00_0000), None);
    let heard = Some(ForeignHeard {
        frame: torque_frame(),
        at_ns: 100 * MS,
    });
    assert!(foreign_refusal(heard, 599 * MS, 500 * MS).is_some());
    assert!(foreign_refusal(heard, 600 * MS, 500 * MS).is_none());
    assert!(foreign_refusal(None, 0, 500 * MS).is_none());
}
