use super::*;
use crate::config::ReferenceKind;

fn bounds() -> ReferenceConfig {
    ReferenceConfig {
        kind: ReferenceKind::Commands,
        v: 0.0,
        omega: 0.0,
        start: [0.0; 3],
        profile: None,
        excitation: None,
        max_speed_m_s: 0.5,
        max_yaw_rate_rad_s: 1.0,
    }
}

fn req(kind: u8, v: f64, omega: f64) -> CommandRequest {
    CommandRequest {
        kind,
        v,
        omega,
        ..Default::default()
    }
}

#[test]
fn velocity_commands_are_bounded_and_only_taken_while_running() {
    let b = bounds();
    let (r, input) = decide(
        &req(CommandKind::SetVelocity.code(), 0.3, -0.5),
        Mode::Running,
        None,
        None,
        &b,
    );
    assert_eq!(r.accepted, 1);
    assert_eq!(
        input,
        Some(Input::SetVelocity {
            v: 0.3,
            omega: -0.5
        })
    );
    for (v, omega, words) in [
        (0.6, 0.0, "exceeds reference.max_speed_m_s = 0.5"),
        (0.1, -1.5, "exceeds reference.max_yaw_rate_rad_s = 1"),
        (f64::NAN, 0.0, "not finite"),
    ] {
        let (r, input) = decide(
            &req(CommandKind::SetVelocity.code(), v, omega),
            Mode::Running,
            None,
            None,
            &b,
        );
        assert_eq!((r.accepted, input), (0, None));
        assert!(r.reason.as_str().contains(words), "{}", r.reason);
    }
    let (r, input) = decide(
        &req(CommandKind::SetVelocity.code(), 0.1, 0.0),
        Mode::Fault,
        None,
        None,
        &b,
    );
    assert_eq!((r.accepted, input), (0, None));
    assert_eq!(r.reason.as_str(), "not running (Fault): arm first");
}

#[test]
fn arm_and_disarm_follow_the_mode() {
    let b = bounds();
    let arm = req(CommandKind::Arm.code(), 0.0, 0.0);
    let disarm = req(CommandKind::Disarm.code(), 0.0, 0.0);
    assert_eq!(
        decide(&arm, Mode::Fault, None, None, &b).1,
        Some(Input::Request(Request::Arm))
    );
    assert_eq!(
        decide(&arm, Mode::Running, None, None, &b)
            .0
            .reason
            .as_str(),
        "cannot arm while Running"
    );
    assert_eq!(
        decide(&disarm, Mode::Running, None, None, &b).1,
        Some(Input::Request(Request::Disarm))
    );
    assert_eq!(
        decide(&disarm, Mode::Init, None, None, &b)
            .0
            .reason
            .as_str(),
        "nothing to disarm while Init"
    );
    let estop = req(CommandKind::EStop.code(), 0.0, 0.0);
    assert_eq!(
        decide(&estop, Mode::Init, None, None, &b).1,
        Some(Input::Request(Request::EStop))
    );
    let (r, input) = decide(&arm, Mode::Stopping, None, None, &b);
    assert_eq!(
        (r.accepted, input, r.reason.as_str()),
        (0, None, "the daemon is stopping")
    );
}

#[test]
fn arm_is_refused_with_the_reason_while_another_controller_is_heard() {
    use crate::safety::CommandFrame;
    let status = LoopStatus::new(500_000_000);
    let arm = req(CommandKind::Arm.code(), 0.0, 0.0);
    assert_eq!(status.arm_refusal(1_000_000_000), None, "nobody heard");
    status.publish(&CycleOutcome {
        mode: Mode::Init,
        exit: false,
        foreign: Some(ForeignHeard {
            frame: ForeignFrame {
                kind: CommandFrame::SetControllerMode,
                can_id: 0x02B,
                node: 1,
            },
            at_ns: 1_000_000_000,
        }),
        arm_blocked: None,
        tracking_blocked: None,
        lease_blocks: false,
    });
    assert_eq!(status.mode(), Mode::Init);
    let (r, input) = decide(
        &arm,
        status.mode(),
        status.arm_refusal(1_200_000_000),
        None,
        &bounds(),
    );
    assert_eq!((r.accepted, input), (0, None));
    assert_eq!(
        r.reason.as_str(),
        "arm refused: another controller on the bus: Set_Controller_Mode (0x02b) to node 1 200 ms ago"
    );
    let (r, input) = decide(
        &arm,
        status.mode(),
        status.arm_refusal(1_500_000_000),
        None,
        &bounds(),
    );
    assert_eq!(
        (r.accepted, input),
        (1, Some(Input::Request(Request::Arm))),
        "quiet for the window"
    );
    // E-stop is never refused.
    let estop = req(CommandKind::EStop.code(), 0.0, 0.0);
    let (r, _) = decide(
        &estop,
        Mode::Init,
        status.arm_refusal(1_100_000_000),
        None,
        &bounds(),
    );
    assert_eq!(r.accepted, 1);
}

#[test]
fn unknown_command_codes_are_rejected_by_number() {
    let (r, input) = decide(&req(99, 0.0, 0.0), Mode::Running, None, None, &bounds());
    assert_eq!((r.accepted, input), (0, None));
    assert_eq!(r.reason.as_str(), "unknown command code 99");
}

#[test]
fn health_blocks_arming_and_velocity_commands_with_the_cause() {
    let status = LoopStatus::new(500_000_000);
    let outcome = |mode, arm, tracking| CycleOutcome {
        mode,
        exit: false,
        foreign: None,
        arm_blocked: arm,
        tracking_blocked: tracking,
        lease_blocks: false,
    };
    status.publish(&outcome(Mode::Disarmed, Some(Cause::LowBattery), None));
    let arm = req(CommandKind::Arm.code(), 0.0, 0.0);
    let (r, input) = decide(
        &arm,
        status.mode(),
        status.arm_refusal(0),
        status.velocity_refusal(0.2, 0.0),
        &bounds(),
    );
    assert_eq!((r.accepted, input), (0, None));
    assert_eq!(
        r.reason.as_str(),
        "arm refused: the battery is low (LowBattery)"
    );
    status.publish(&outcome(Mode::Running, None, Some(Cause::OverTemperature)));
    let go = req(CommandKind::SetVelocity.code(), 0.2, 0.0);
    let (r, input) = decide(
        &go,
        status.mode(),
        status.arm_refusal(0),
        status.velocity_refusal(0.2, 0.0),
        &bounds(),
    );
    assert_eq!((r.accepted, input), (0, None));
    assert_eq!(
        r.reason.as_str(),
        "velocity command refused: a drive is over its maximum temperature (OverTemperature)"
    );
    // Stopping is never refused, and the block lifts with the level.
    let disarm = req(CommandKind::Disarm.code(), 0.0, 0.0);
    let (r, _) = decide(
        &disarm,
        status.mode(),
        None,
        status.velocity_refusal(0.2, 0.0),
        &bounds(),
    );
    assert_eq!(r.accepted, 1);
    status.publish(&outcome(Mode::Running, None, None));
    let (r, input) = decide(
        &go,
        status.mode(),
        None,
        status.velocity_refusal(0.2, 0.0),
        &bounds(),
    );
    assert_eq!(
        (r.accepted, input),
        (1, Some(Input::SetVelocity { v: 0.2, omega: 0.0 }))
    );
}

#[test]
fn after_an_expired_lease_only_a_stop_passes_until_the_reference_is_at_rest() {
    let status = LoopStatus::new(500_000_000);
    let mut outcome = CycleOutcome {
        mode: Mode::Running,
        exit: false,
        foreign: None,
        arm_blocked: None,
        tracking_blocked: None,
        lease_blocks: true,
    };
    status.publish(&outcome);
    let ask = |v: f64, omega: f64| {
        decide(
            &req(CommandKind::SetVelocity.code(), v, omega),
            status.mode(),
            None,
            status.velocity_refusal(v, omega),
            &bounds(),
        )
    };
    let (r, input) = ask(0.3, 0.0);
    assert_eq!((r.accepted, input), (0, None));
    assert_eq!(
        r.reason.as_str(),
        "velocity lease expired: coming to rest; commands resume once at rest"
    );
    let (r, _) = ask(0.0, 0.2);
    assert_eq!(r.accepted, 0, "a turn on the spot is motion too");
    let (r, input) = ask(0.0, 0.0);
    assert_eq!(
        (r.accepted, input),
        (1, Some(Input::SetVelocity { v: 0.0, omega: 0.0 }))
    );
    outcome.lease_blocks = false;
    status.publish(&outcome);
    let (r, _) = ask(0.3, 0.0);
    assert_eq!(r.accepted, 1, "{}", r.reason);
}
