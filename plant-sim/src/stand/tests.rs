use super::*;
use crate::realtime::encoder_estimates;
use drivers::{Direction, Message, NodeId, WheelDrive};

const H: f64 = 1e-3;
const JR: f64 = 0.002;

fn stand(torque_scale: [f64; 2], b: f64) -> Stand {
    Stand::new(
        0.1,
        JR,
        Drivetrain {
            torque_scale,
            viscous_nm_s_per_rad: b,
        },
    )
}

fn run(stand: &mut Stand, seconds: f64, commanded: [f64; 2]) {
    for _ in 0..(seconds / H).round() as usize {
        stand.step(H, commanded);
    }
}

#[test]
fn a_constant_torque_spins_a_free_wheel_up_at_k_tau_over_jr() {
    let mut s = stand([0.9, 1.05], 0.0);
    run(&mut s, 0.2, [0.01, -0.02]);
    let [right, left] = s.wheels();
    // ψ̇ = k·τ·t/Jr, ψ = k·τ·t²/(2·Jr).
    assert!(
        (right.rate - 0.9 * 0.01 * 0.2 / JR).abs() < 1e-9,
        "{right:?}"
    );
    assert!(
        (left.rate + 1.05 * 0.02 * 0.2 / JR).abs() < 1e-9,
        "{left:?}"
    );
    assert!((right.angle - 0.9 * 0.01 * 0.04 / (2.0 * JR)).abs() < 1e-9);
    assert_eq!(s.body().theta, 0.1, "the body stays on the stand");
    assert_eq!(
        (s.body().theta_dot, s.body().v, s.body().omega),
        (0.0, 0.0, 0.0)
    );
    assert!((s.t() - 0.2).abs() < 1e-12);
}

#[test]
fn friction_bends_the_spin_up_until_b_times_the_rate_meets_k_tau() {
    let (k, tau, b) = (0.9, 0.05, 0.01);
    let ideal = k * tau * 0.1 / JR;
    let steady = k * tau / b;
    let time_constant = JR / b;
    let mut s = stand([k, 1.0], b);
    run(&mut s, 0.1, [tau, 0.0]);
    let rate = s.wheels()[0].rate;
    let first_order = steady * (1.0 - (-0.1 / time_constant).exp());
    assert!(rate < ideal, "friction slows it: {rate} against {ideal}");
    assert!(
        (rate - first_order).abs() < 1e-9,
        "{rate} against {first_order}"
    );
    run(&mut s, 20.0 * time_constant, [tau, 0.0]);
    let before = s.wheels()[0].rate;
    assert!(
        (before - steady).abs() < 1e-6 * steady,
        "{before} against {steady}"
    );
    let applied = s.step(H, [tau, 0.0]);
    assert!(
        applied[0].abs() < 1e-8,
        "no torque left to accelerate: {applied:?}"
    );
    assert!((s.wheels()[0].rate - before).abs() < 1e-9);
    assert_eq!(s.wheels()[1], StandWheel::default(), "no torque: still");
}

#[test]
fn a_hand_holds_the_wheel_for_half_a_second_then_lets_it_go() {
    let mut s = stand([1.0, 1.0], 0.01);
    s.hand_turn(HandTurn {
        wheel: Side::Left,
        sense: Sense::Backward,
    });
    // Its torque is overridden while the hand holds the wheel.
    let mut held = 0;
    while s.wheels()[1].held() || held == 0 {
        s.step(H, [0.0, 1.0]);
        assert_eq!(s.wheels()[1].rate, -HAND_RATE_RAD_S);
        held += 1;
    }
    assert_eq!(held, 500);
    assert!((s.wheels()[1].angle + HAND_RATE_RAD_S * HAND_HOLD_S).abs() < 1e-9);
    // Let go: the torque of 1 N·m drives it towards its steady 100 rad/s.
    s.step(H, [0.0, 1.0]);
    assert!(s.wheels()[1].rate > -HAND_RATE_RAD_S);
    assert_eq!(s.wheels()[0], StandWheel::default());
}

/// The encoder's position and velocity of `wheel` after a forward hand turn, as the sim's
/// drive of `direction` reports it, and as a daemon with `daemon_direction` reads it.
fn turned_forward(wheel: Side, direction: Direction, daemon_direction: Direction) -> [f32; 4] {
    let mut s = stand([1.0, 1.0], 0.0);
    s.hand_turn(HandTurn {
        wheel,
        sense: Sense::Forward,
    });
    run(&mut s, 0.25, [0.0; 2]);
    let w = s.wheels()[wheel.index()];
    let sim = WheelDrive::new(direction, 1.0).unwrap();
    let daemon = WheelDrive::new(daemon_direction, 1.0).unwrap();
    match encoder_estimates(&sim, NodeId::new(0).unwrap(), (w.angle, w.rate), 8192) {
        Message::EncoderEstimates {
            pos_turns,
            vel_turns_s,
            ..
        } => [
            pos_turns,
            vel_turns_s,
            daemon.motor_turns_to_wheel_rad(pos_turns),
            daemon.motor_vel_to_wheel_rad_s(vel_turns_s),
        ],
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_hand_turn_forward_reads_forward_through_the_drives_direction() {
    let count = 1.0 / 8192.0;
    let quarter_turn = (0.75 / std::f64::consts::TAU) as f32;
    let [pos, vel, angle, rate] =
        turned_forward(Side::Right, Direction::Forward, Direction::Forward);
    assert!(
        (pos - quarter_turn).abs() <= 1.5 * count && vel > 0.0,
        "{pos} {vel}"
    );
    assert!((angle - 0.75).abs() < 1e-3 && (rate - 3.0).abs() < 1e-5);
    // The left drive is mounted mirrored: its motor turns backwards, and a daemon that knows
    // reads forward.
    let [pos, vel, angle, rate] =
        turned_forward(Side::Left, Direction::Reversed, Direction::Reversed);
    assert!(
        (pos + quarter_turn).abs() <= 1.5 * count && vel < 0.0,
        "{pos} {vel}"
    );
    assert!((angle - 0.75).abs() < 1e-3 && (rate - 3.0).abs() < 1e-5);
    // A daemon with the wrong direction reads the hand's turn backwards: what commissioning sees.
    let [_, _, angle, rate] = turned_forward(Side::Left, Direction::Reversed, Direction::Forward);
    assert!(angle < 0.0 && rate < 0.0);
}

#[test]
fn stdin_lines_parse_into_hand_turns() {
    for (line, wheel, sense) in [
        ("turn right forward", Side::Right, Sense::Forward),
        ("turn left forward", Side::Left, Sense::Forward),
        ("turn right backward", Side::Right, Sense::Backward),
        ("  turn\tleft   backward \r", Side::Left, Sense::Backward),
        ("TURN Right Forward", Side::Right, Sense::Forward),
    ] {
        assert_eq!(
            parse_line(line),
            Ok(Some(HandTurn { wheel, sense })),
            "{line:?}"
        );
    }
    assert_eq!(parse_line(""), Ok(None));
    assert_eq!(parse_line("   "), Ok(None));
    for line in [
        "turn",
        "turn right",
        "turn up forward",
        "turn right sideways",
        "turn right forward now",
        "spin right forward",
    ] {
        let e = parse_line(line).unwrap_err();
        assert_eq!(e, UnknownLine(line.to_string()));
        assert!(e.to_string().contains("turn right|left forward|backward"));
    }
    let turn = |sense| HandTurn {
        wheel: Side::Right,
        sense,
    };
    assert_eq!(turn(Sense::Forward).rate_rad_s(), 3.0);
    assert_eq!(turn(Sense::Backward).rate_rad_s(), -3.0);
}
