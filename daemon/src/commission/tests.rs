//! The judging on measured figures (the bus side: `scripted_tests`).

use settings::daemon::CommissionConfig;

use super::judge::*;
use super::not_drivable;
use super::table::Verdict;

fn commission() -> CommissionConfig {
    CommissionConfig {
        observe_ms: 1000.0,
        imu_rate_hz: 1000.0,
        imu_rate_tolerance: 0.2,
        stand_pitch_rad: 0.1,
        stand_pitch_tolerance_rad: 0.05,
        rest_rate_tolerance_rad_s: 0.05,
        hand_timeout_s: 10.0,
        hand_min_rad: 0.3,
        pulse_torque_nm: 0.1,
        pulse_ms: 200.0,
        pulse_speed_limit_rad_s: 5.0,
        jr_tolerance: 2.0,
    }
}

pub(super) fn expected() -> Expected {
    Expected {
        heartbeat_timeout_ms: 300.0,
        directions: [1, -1],
        gear_ratio: 1.0,
        pitch_sign: 1,
        jr: 0.002,
        commission: commission(),
    }
}

fn stats(mean: f64) -> Option<Stats> {
    Some(Stats {
        n: 1000,
        mean,
        std: 0.001,
    })
}

/// What a correctly configured robot on its stand measures.
fn healthy() -> Findings {
    let hb = HeartbeatFigures {
        count: 100,
        window_s: 1.0,
        max_gap_s: 0.011,
        errors: 0,
    };
    Findings {
        heartbeats: [Some(hb), Some(hb)],
        firmware: [Some(Some([0, 6, 10, 0])); 2],
        imu: Some(ImuFigures {
            window_s: 1.0,
            pitch_frames: 1000,
            yaw_frames: 1000,
            pitch: stats(0.1),
            pitch_rate: stats(0.0),
            yaw_rate: stats(0.0),
        }),
        encoders: [Some(100); 2],
        hand: [
            Some(Hand::Moved { rad: 1.5 }),
            Some(Hand::Moved { rad: 1.4 }),
        ],
        pulse: [
            Some(Pulse::Ran {
                accel_rad_s2: 49.0,
                samples: 90,
            }),
            Some(Pulse::Ran {
                accel_rad_s2: 51.0,
                samples: 90,
            }),
        ],
    }
}

fn failures(f: &Findings, e: &Expected) -> Vec<(String, String)> {
    table(f, e)
        .failures()
        .map(|r| (r.check.clone(), r.change.clone()))
        .collect()
}

#[test]
fn a_healthy_robot_passes_every_row() {
    let t = table(&healthy(), &expected());
    assert_eq!(t.rows.len(), 17);
    assert!(t.all_pass(), "{t}");
}

#[test]
fn a_backward_hand_turn_names_the_direction_to_set() {
    let mut f = healthy();
    f.hand[0] = Some(Hand::Moved { rad: -1.5 });
    assert_eq!(
        failures(&f, &expected()),
        [(
            "right wheel direction (turned by hand)".into(),
            "drives.right_direction = -1".into()
        )]
    );
    let mut e = expected();
    e.directions[1] = 1;
    f.hand = [
        Some(Hand::Moved { rad: 1.5 }),
        Some(Hand::Moved { rad: -1.5 }),
    ];
    assert_eq!(failures(&f, &e)[0].1, "drives.left_direction = -1");
    // No movement: not confirmed, whatever the direction.
    f.hand[1] = Some(Hand::NotConfirmed { rad: 0.01 });
    let t = table(&f, &e);
    let row = t.failures().next().unwrap();
    assert_eq!(row.verdict, Verdict::Fail);
    assert!(row.change.starts_with("not confirmed"), "{}", row.change);
}

#[test]
fn a_wrong_gear_ratio_shows_as_its_square_in_the_acceleration() {
    // gear_ratio 2 configured, the true one 1: the reported acceleration is (1/2)² τ/Jr.
    let mut e = expected();
    e.gear_ratio = 2.0;
    let mut f = healthy();
    f.pulse[0] = Some(Pulse::Ran {
        accel_rad_s2: 12.5,
        samples: 90,
    });
    let fails = failures(&f, &e);
    assert_eq!(fails.len(), 1, "{fails:?}");
    assert_eq!(fails[0].0, "right wheel torque pulse: τ/Jr");
    assert!(
        fails[0]
            .1
            .starts_with("drives.gear_ratio = 1.00 (if robot.jr is right), or robot.jr = 0.00800"),
        "{}",
        fails[0].1
    );
    // Within the tolerance either way: a pass; just outside: a failure.
    for (accel, pass) in [(26.0, true), (99.0, true), (24.0, false), (101.0, false)] {
        f.pulse[0] = Some(Pulse::Ran {
            accel_rad_s2: accel,
            samples: 90,
        });
        assert_eq!(table(&f, &expected()).all_pass(), pass, "{accel}");
    }
}

#[test]
fn a_pulse_that_turns_the_wrong_way_or_not_at_all_fails_its_sign() {
    let mut f = healthy();
    f.pulse[1] = Some(Pulse::Ran {
        accel_rad_s2: -50.0,
        samples: 90,
    });
    let fails = failures(&f, &expected());
    assert_eq!(fails.len(), 1, "{fails:?}");
    assert!(fails[0].1.contains("cannot fix this"), "{}", fails[0].1);
    f.pulse[1] = Some(Pulse::Ran {
        accel_rad_s2: 0.1,
        samples: 90,
    });
    assert_eq!(failures(&f, &expected()).len(), 2);
    f.pulse[1] = Some(Pulse::Failed("not in CLOSED_LOOP_CONTROL".into()));
    let t = table(&f, &expected());
    assert!(!t.all_pass());
}

#[test]
fn a_flipped_imu_names_its_sign() {
    let mut f = healthy();
    f.imu.as_mut().unwrap().pitch = stats(-0.1);
    assert_eq!(
        failures(&f, &expected()),
        [(
            "IMU pitch at rest".into(),
            "imu.pitch_sign = -1 (the IMU is flipped)".into()
        )]
    );
    let mut e = expected();
    e.pitch_sign = -1;
    assert_eq!(
        failures(&f, &e)[0].1,
        "imu.pitch_sign = 1 (the IMU is flipped)"
    );
    // The right sign, the wrong lean: the stand's pitch.
    f.imu.as_mut().unwrap().pitch = stats(0.3);
    assert!(failures(&f, &e)[0]
        .1
        .starts_with("commission.stand_pitch_rad = 0.300"));
}

#[test]
fn a_silent_imu_fails_its_rates_and_its_figures() {
    let mut f = healthy();
    f.imu = Some(ImuFigures {
        window_s: 1.0,
        pitch_frames: 0,
        yaw_frames: 0,
        pitch: None,
        pitch_rate: None,
        yaw_rate: None,
    });
    let fails = failures(&f, &expected());
    assert_eq!(fails.len(), 5, "{fails:?}");
    assert!(fails.iter().all(|(_, c)| c.starts_with("none received")));
    // A slow IMU: the rate to configure.
    f.imu = healthy().imu;
    f.imu.as_mut().unwrap().yaw_frames = 500;
    assert_eq!(
        failures(&f, &expected())[0].1,
        "commission.imu_rate_hz = 500 (or the IMU's output rate)"
    );
}

#[test]
fn drives_are_judged_on_heartbeat_gaps_firmware_and_errors() {
    let mut f = healthy();
    f.heartbeats[0].as_mut().unwrap().max_gap_s = 0.16;
    f.heartbeats[1].as_mut().unwrap().errors = 0x0100_0000;
    f.firmware[1] = Some(Some([0, 5, 13, 0]));
    let fails = failures(&f, &expected());
    let checks: Vec<&str> = fails.iter().map(|(c, _)| c.as_str()).collect();
    assert_eq!(
        checks,
        [
            "right drive: heartbeat",
            "left drive: firmware (Get_Version)",
            "left drive: axis errors"
        ]
    );
    let t = table(&f, &expected());
    let errors = t.rows.iter().find(|r| r.check == "left drive: axis errors");
    assert_eq!(errors.unwrap().measured, "WATCHDOG_TIMER_EXPIRED");
    // A silent drive.
    f.heartbeats[0] = Some(HeartbeatFigures {
        count: 0,
        window_s: 1.0,
        max_gap_s: 1.0,
        errors: 0,
    });
    f.firmware[0] = Some(None);
    let fails = failures(&f, &expected());
    assert!(fails[0].1.starts_with("drives.right_node"), "{fails:?}");
}

#[test]
fn what_did_not_run_is_never_a_pass() {
    let t = table(&Findings::default(), &expected());
    assert_eq!(t.rows.len(), 17);
    assert!(t.rows.iter().all(|r| r.verdict == Verdict::NotChecked));
    assert!(!t.all_pass());
    let mut f = healthy();
    f.pulse[1] = None;
    assert!(!table(&f, &expected()).all_pass());
}

#[test]
fn slope_and_gaps() {
    let ts: Vec<f64> = (0..50).map(|i| i as f64 * 1e-3).collect();
    let vs: Vec<f64> = ts.iter().map(|t| 0.3 + 50.0 * t).collect();
    assert!((slope(&ts, &vs).unwrap() - 50.0).abs() < 1e-9);
    assert_eq!(slope(&ts[..2], &vs[..2]), None);
    assert!((max_gap(&[0.1, 0.2, 0.45, 0.9], 1.0) - 0.45).abs() < 1e-12);
    assert_eq!(max_gap(&[], 1.0), 1.0);
}

#[test]
fn a_drive_without_encoder_estimates_gets_no_torque_pulse() {
    let f = healthy();
    assert_eq!(not_drivable(&f, 0, true), None);
    // Silent in the observation window, or during its hand check: skipped, with the cause.
    let mut silent = healthy();
    silent.encoders[1] = Some(0);
    let why = not_drivable(&silent, 1, true).unwrap();
    assert!(
        why.contains("no encoder estimate during the observation"),
        "{why}"
    );
    assert_eq!(not_drivable(&silent, 0, true), None);
    let why = not_drivable(&f, 0, false).unwrap();
    assert!(
        why.contains("no encoder estimate during the hand check"),
        "{why}"
    );
    // Three encoder periods when they are longer than 50 ms.
    let limit = super::wheel::encoder_stale_limit;
    use std::time::Duration;
    assert_eq!(limit(Duration::from_millis(10)), Duration::from_millis(50));
    assert_eq!(limit(Duration::from_millis(40)), Duration::from_millis(120));
}
