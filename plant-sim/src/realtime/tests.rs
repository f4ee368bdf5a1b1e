use super::*;
use drivers::CanId;

fn frame(i: u8) -> CanFrame {
    CanFrame::new_data(CanId::Standard(0x100), &[i]).unwrap()
}

fn impairment(
    latency_periods: u32,
    loss: f64,
    duplicate: f64,
    reorder: f64,
) -> crate::sim_config::SimBusConfig {
    crate::sim_config::SimBusConfig {
        latency_periods,
        loss,
        duplicate,
        reorder,
    }
}

#[test]
fn the_link_duplicates_and_reorders_what_it_is_told_to() {
    let mut rng = StdRng::seed_from_u64(3);
    let mut link = Link::new(impairment(0, 0.0, 0.2, 0.0));
    for step in 0..10_000u64 {
        link.push(step, frame(0), &mut rng);
    }
    let n = std::iter::from_fn(|| link.due(u64::MAX)).count();
    assert!((n as f64 / 10_000.0 - 1.2).abs() < 0.02, "{n} delivered");
    let mut link = Link::new(impairment(0, 0.0, 0.0, 0.3));
    for i in 0..200u64 {
        link.push(i, frame(i as u8), &mut rng);
    }
    let order: Vec<u8> = std::iter::from_fn(|| link.due(u64::MAX))
        .map(|f| f.data()[0])
        .collect();
    assert_eq!(order.len(), 200, "nothing lost");
    let swapped = order.windows(2).filter(|w| w[1] < w[0]).count();
    assert!(swapped > 20 && swapped < 100, "{swapped} inversions");
}

#[test]
fn the_link_delays_by_whole_periods_in_order() {
    let mut rng = StdRng::seed_from_u64(1);
    let mut link = Link::new(impairment(3, 0.0, 0.0, 0.0));
    for step in 0..5u64 {
        link.push(step, frame(step as u8), &mut rng);
    }
    assert!(link.due(2).is_none(), "nothing before 3 periods");
    assert_eq!(link.due(3).map(|f| f.data()[0]), Some(0));
    assert!(link.due(3).is_none());
    let late: Vec<u8> = std::iter::from_fn(|| link.due(10))
        .map(|f| f.data()[0])
        .collect();
    assert_eq!(late, [1, 2, 3, 4]);
}

#[test]
fn the_link_loses_the_configured_fraction() {
    let mut rng = StdRng::seed_from_u64(7);
    let mut link = Link::new(impairment(0, 0.1, 0.0, 0.0));
    for step in 0..20_000u64 {
        link.push(step, frame(0), &mut rng);
    }
    let delivered = std::iter::from_fn(|| link.due(u64::MAX)).count();
    let lost = 1.0 - delivered as f64 / 20_000.0;
    assert!((lost - 0.1).abs() < 0.01, "lost {lost}");
}

#[test]
fn silence_names_its_frames() {
    assert!(Silence::Imu.imu() && !Silence::Imu.encoder(0) && !Silence::Imu.encoder(1));
    assert!(Silence::EncoderRight.encoder(0) && !Silence::EncoderRight.encoder(1));
    assert!(!Silence::EncoderLeft.encoder(0) && Silence::EncoderLeft.encoder(1));
    assert!(Silence::Encoders.encoder(0) && Silence::Encoders.encoder(1));
    assert!(!Silence::Encoders.imu());
}

#[test]
fn a_held_robot_stays_put_and_a_fallen_one_lies_still() {
    let cfg = control::paper_defaults();
    let mut robot = Robot {
        model: Model::new(cfg.robot),
        state: PlantState::default(),
        released: false,
        fallen: false,
        t: 0.0,
        disturbance: Disturbance::Paper { scale: 1.0 },
        fallen_rad: 1.5,
    };
    robot.step(1e-3, [1.0, 1.0]);
    assert_eq!(
        (robot.state, robot.t),
        (PlantState::default(), 0.0),
        "on its stand"
    );
    robot.released = true;
    for _ in 0..5000 {
        robot.step(1e-3, [0.0; 2]);
    }
    assert!(robot.fallen, "no torque: it falls");
    assert_eq!(robot.state.theta.abs(), 1.5);
    assert_eq!((robot.state.theta_dot, robot.state.v), (0.0, 0.0));
}

#[test]
fn the_stand_counts_fault_time_from_the_start_and_takes_hand_turns_from_its_channel() {
    let (tx, hands) = std::sync::mpsc::channel();
    let mut plant = Plant::Stand {
        stand: Stand::new(0.1, 0.002, control::Drivetrain::IDEAL),
        hands,
    };
    assert_eq!(plant.fault_clock(), Some(0.0), "no release to wait for");
    tx.send(HandTurn {
        wheel: stand::Side::Right,
        sense: stand::Sense::Forward,
    })
    .unwrap();
    drop(tx);
    for _ in 0..100 {
        plant.step(1e-3, [0.0; 2]);
    }
    let [(angle, rate), left] = plant.wheels();
    assert!((angle - 0.3).abs() < 1e-9 && rate == 3.0, "{angle} {rate}");
    assert_eq!(left, (0.0, 0.0));
    assert_eq!(plant.body().theta, 0.1);
    assert_eq!(plant.disturbance(), [0.0; 3]);
    assert!(plant.fault_clock().is_some_and(|t| (t - 0.1).abs() < 1e-9));

    let robot = Robot {
        model: Model::new(control::paper_defaults().robot),
        state: PlantState::default(),
        released: false,
        fallen: false,
        t: 0.0,
        disturbance: Disturbance::None,
        fallen_rad: 1.5,
    };
    assert_eq!(
        Plant::Free(robot).fault_clock(),
        None,
        "on its stand until armed"
    );
}

#[test]
fn a_mismatched_drivetrain_reports_the_torque_it_puts_on_the_wheels() {
    let drivetrain = control::Drivetrain {
        torque_scale: [0.9, 1.05],
        viscous_nm_s_per_rad: 0.01,
    };
    let params = control::paper_defaults().robot;
    let mut robot = Robot {
        model: Model::new(params).with_drivetrain(drivetrain),
        state: PlantState {
            v: 10.0 * params.r,
            ..PlantState::default()
        },
        released: true,
        fallen: false,
        t: 0.0,
        disturbance: Disturbance::None,
        fallen_rad: 1.5,
    };
    // Both wheels turn at v/R = 10 rad/s relative to the body.
    let applied = robot.step(1e-3, [1.0, 1.0]);
    assert!((applied[0] - (0.9 - 0.1)).abs() < 1e-12, "{applied:?}");
    assert!((applied[1] - (1.05 - 0.1)).abs() < 1e-12, "{applied:?}");
    let mut ideal = Robot {
        model: Model::new(params),
        ..robot
    };
    assert_eq!(ideal.step(1e-3, [1.0, 1.0]), [1.0, 1.0]);
}

/// The plant follows the wall clock: a late or missed period is integrated as the time it was,
/// a repeated stamp as none, a stall of the simulator itself at most MAX_WORLD_STEP_S.
#[test]
fn the_world_steps_by_the_time_that_passed() {
    let h = 1e-3;
    assert_eq!(
        world_step(None, 123_456, h),
        h,
        "the first step is a period"
    );
    assert_eq!(world_step(Some(1_000_000), 2_000_000, h), 1e-3);
    assert!((world_step(Some(1_000_000), 3_500_000, h) - 2.5e-3).abs() < 1e-15);
    assert_eq!(world_step(Some(5_000), 5_000, h), 0.0);
    assert_eq!(world_step(Some(5_000), 4_000, h), 0.0, "a clock going back");
    assert_eq!(world_step(Some(0), 10_000_000_000, h), MAX_WORLD_STEP_S);
}
