//! Identification of simulated recordings (tests/common): accuracy, intervals, excitation,
//! the scale, the errors.

mod common;

use common::*;
use identify::{identify, Anchor, AnchorKind, IdentifyError, Known, Options, Param};

#[test]
fn identifies_the_plant_within_its_intervals() {
    let samples = record(excitation(0.3, 0.8, 60.0), 60.0);
    let opts = Options::new(measured_jr());
    let id = identify(&samples, &Known::from(&file()), &opts).unwrap();
    println!("{}", identify::table(&id, &file()));
    for p in Param::ALL {
        let b = id.get(p);
        let truth = true_value(p);
        let err = (b.estimate.value - truth) / truth;
        println!(
            "{:8} true {truth:.5} identified {:.5} ± {:.5} ({:+.2} %)",
            p.name(),
            b.estimate.value,
            b.estimate.ci95,
            100.0 * err
        );
        let tolerance = match p {
            Param::MpL | Param::I | Param::JDelta | Param::Jr => 0.03,
            Param::KRight | Param::KLeft | Param::B => 0.10,
        };
        assert!(err.abs() < tolerance, "{}: {:+.2} %", p.name(), 100.0 * err);
        assert!(
            b.estimate.contains(truth),
            "{}: truth outside the 95 % interval",
            p.name()
        );
        assert!(b.excited, "{} reported not excited", p.name());
    }
    let t = truth();
    for (name, e, truth) in [("l", id.l, t.l), ("jp", id.jp, t.jp)] {
        let err = (e.value - truth) / truth;
        println!(
            "{name:8} true {truth:.5} identified {:.5} ± {:.5} ({:+.2} %)",
            e.value,
            e.ci95,
            100.0 * err
        );
        assert!(err.abs() < 0.03, "{name}: {:+.2} %", 100.0 * err);
        assert!(e.contains(truth), "{name}: truth outside the 95 % interval");
    }
    assert!(id.problems.is_empty(), "{:?}", id.problems);
    for f in &id.fits {
        assert!(f.r_squared > 0.9, "{}: R² {}", f.equation, f.r_squared);
    }

    let text = identify::robot_toml(&id, "simulated.mcap");
    let back = settings::parse_robot(std::path::Path::new("robot.toml"), &text).unwrap();
    assert_eq!(back.mp, t.mp);
    assert!((back.j_delta - t.j_delta).abs() < 0.03 * t.j_delta);
    assert!(text.contains("k_right = "), "{text}");
}

#[test]
fn a_wrong_anchor_scales_everything_by_one_factor_and_its_interval_says_so() {
    let samples = record(excitation(0.3, 0.8, 60.0), 60.0);
    // The robot file's Jr, 20 % below the plant's, with an honest 20 % sd.
    let anchor = Anchor {
        kind: AnchorKind::WheelInertia,
        value: file().jr,
        rel_sd: 0.2,
    };
    let id = identify(&samples, &Known::from(&file()), &Options::new(anchor)).unwrap();
    // M' = α·M: the translational mass the anchor implies over the true one.
    let (f, t) = (file(), truth());
    let m = |jr: f64| t.mp + 2.0 * t.mr + 2.0 * jr / (t.r * t.r);
    let alpha = m(f.jr) / m(t.jr);
    for p in [Param::MpL, Param::I, Param::KRight, Param::KLeft] {
        let ratio = id.get(p).estimate.value / true_value(p);
        assert!(
            (ratio - alpha).abs() < 0.01,
            "{}: ×{ratio:.4}, α = {alpha:.4}",
            p.name()
        );
        assert!(id.get(p).estimate.contains(true_value(p)), "{}", p.name());
    }
}

#[test]
fn the_torque_scale_anchor_gives_the_same_plant() {
    let samples = record(excitation(0.3, 0.8, 60.0), 60.0);
    let anchor = Anchor {
        kind: AnchorKind::TorqueScale,
        value: 0.5 * (DRIVETRAIN.torque_scale[0] + DRIVETRAIN.torque_scale[1]),
        rel_sd: 0.01,
    };
    let id = identify(&samples, &Known::from(&file()), &Options::new(anchor)).unwrap();
    for p in [Param::MpL, Param::I, Param::JDelta, Param::Jr] {
        let err = id.get(p).estimate.value / true_value(p) - 1.0;
        assert!(err.abs() < 0.05, "{}: {:+.2} %", p.name(), 100.0 * err);
    }
}

#[test]
fn without_yaw_excitation_the_yaw_inertia_is_reported_not_excited() {
    let samples = record(excitation(0.3, 0.0, 60.0), 60.0);
    let id = identify(
        &samples,
        &Known::from(&file()),
        &Options::new(measured_jr()),
    )
    .unwrap();
    println!("{}", identify::table(&id, &file()));
    let jd = id.get(Param::JDelta);
    assert!(!jd.excited, "Jδ = {:?} reported excited", jd.estimate);
    assert!(Param::JDelta.excitation().contains("omega"));
    assert!(identify::table(&id, &file()).contains("yaw: excite omega"));
    // Forward motion still identifies the pitch.
    let err = id.get(Param::MpL).estimate.value / true_value(Param::MpL) - 1.0;
    assert!(err.abs() < 0.05, "MpL {:+.2} %", 100.0 * err);
}

#[test]
fn too_few_samples_are_a_typed_error() {
    let samples = record(excitation(0.3, 0.8, 2.0), 0.5);
    let err = identify(
        &samples,
        &Known::from(&file()),
        &Options::new(measured_jr()),
    )
    .unwrap_err();
    assert!(matches!(err, IdentifyError::TooFewSamples { .. }), "{err}");

    let mut idle = samples.clone();
    idle.iter_mut().for_each(|s| s.running = false);
    let err = identify(&idle, &Known::from(&file()), &Options::new(measured_jr())).unwrap_err();
    assert!(
        matches!(err, IdentifyError::NoRunningSamples { .. }),
        "{err}"
    );
}

#[test]
fn a_flipped_yaw_rate_is_reported_as_a_problem() {
    let mut samples = record(excitation(0.3, 0.8, 30.0), 30.0);
    samples.iter_mut().for_each(|s| s.omega = -s.omega);
    let id = identify(
        &samples,
        &Known::from(&file()),
        &Options::new(measured_jr()),
    )
    .unwrap();
    assert!(
        id.problems.iter().any(|p| p.what == "j_delta"),
        "{:?}",
        id.problems
    );
}

#[test]
fn the_data_alone_leave_the_scale_free() {
    // Without noise the model holds exactly, and so it does for every α of the family.
    let samples = record_with(excitation(0.3, 0.8, 30.0), 30.0, None);
    let id = identify(
        &samples,
        &Known::from(&file()),
        &Options::new(measured_jr()),
    )
    .unwrap();
    assert!(
        id.data_condition < 1e-5,
        "data condition {:e}",
        id.data_condition
    );
    let err = id.get(Param::MpL).estimate.value / true_value(Param::MpL) - 1.0;
    assert!(err.abs() < 1e-3, "MpL {:+.3} %", 100.0 * err);
}

#[test]
fn plain_least_squares_is_biased_by_the_noise_fed_back() {
    // Why the instruments: the same recording without them shrinks Mp·L by more than 3 %.
    let samples = record(excitation(0.3, 0.8, 60.0), 60.0);
    let opts = Options {
        instrument_lag_s: Some(0.0),
        ..Options::new(measured_jr())
    };
    let id = identify(&samples, &Known::from(&file()), &opts).unwrap();
    let err = id.get(Param::MpL).estimate.value / true_value(Param::MpL) - 1.0;
    assert!(err < -0.03, "MpL {:+.2} %", 100.0 * err);
}
