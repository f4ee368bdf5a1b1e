//! The comparison of a recorded period with its replay: byte-exact JSON, the first differing
//! field named.

use ipc_types::{FrameDirection, FrameSample, ObserverSample, StateSample};
use records::{ObserverRecord, StateRecord};
use replay::compare;
use replay::{Period, PeriodOutput};

fn state() -> StateSample {
    StateSample {
        seq: 42,
        t_ns: 1_000_000,
        theta: 0.1 + 0.2,
        tau_right: -0.0,
        sigma: f64::NAN,
        ..Default::default()
    }
}

fn frame(seq: u64, byte: u8) -> FrameSample {
    FrameSample {
        seq,
        t_ns: 1_000_100 + seq,
        period: 42,
        id: 0x00E,
        direction: FrameDirection::Tx.code(),
        dlc: 4,
        data: [byte, 0, 0x80, 0x3F, 0, 0, 0, 0],
        ..Default::default()
    }
}

fn recorded(s: &StateSample, frames: &[FrameSample]) -> Period {
    Period {
        state: StateRecord::from(s),
        observer: Some(ObserverRecord::from(&ObserverSample {
            seq: s.seq,
            t_ns: s.t_ns,
            ..Default::default()
        })),
        frames: frames.to_vec(),
        events: Vec::new(),
    }
}

fn replayed(s: StateSample, frames: Vec<FrameSample>) -> PeriodOutput {
    PeriodOutput {
        states: vec![s],
        observers: vec![ObserverSample {
            seq: s.seq,
            t_ns: s.t_ns,
            ..Default::default()
        }],
        events: Vec::new(),
        frames,
        health: Vec::new(),
    }
}

#[test]
fn the_same_period_has_no_difference_nan_included() {
    let s = state();
    let frames = vec![frame(7, 1), frame(8, 2)];
    assert_eq!(
        compare::period(&recorded(&s, &frames), &replayed(s, frames.clone())),
        None
    );
}

#[test]
fn a_float_one_ulp_away_is_named_by_its_field() {
    let s = state();
    let mut other = s;
    other.theta = f64::from_bits(s.theta.to_bits() + 1);
    let d = compare::period(&recorded(&s, &[]), &replayed(other, vec![])).expect("differs");
    assert_eq!(
        (d.period, d.record.as_str(), d.field.as_str()),
        (42, "state", "theta")
    );
    assert_eq!(d.recorded, "0.30000000000000004");
    assert_eq!(d.replayed, "0.3000000000000001");
}

#[test]
fn the_sign_of_zero_counts() {
    let s = state();
    let mut other = s;
    other.tau_right = 0.0;
    let d = compare::period(&recorded(&s, &[]), &replayed(other, vec![])).expect("differs");
    assert_eq!(d.field, "tau_right");
}

#[test]
fn frames_are_compared_first_and_a_missing_one_is_counted() {
    let s = state();
    let frames = vec![frame(7, 1), frame(8, 2)];
    let d = compare::period(
        &recorded(&s, &frames),
        &replayed(s, vec![frame(7, 1), frame(8, 3)]),
    )
    .expect("differs");
    assert_eq!((d.record.as_str(), d.field.as_str()), ("frame 1", "data"));
    let d =
        compare::period(&recorded(&s, &frames), &replayed(s, vec![frame(7, 1)])).expect("differs");
    assert_eq!((d.record.as_str(), d.field.as_str()), ("frames", "count"));
    assert_eq!((d.recorded.as_str(), d.replayed.as_str()), ("2", "1"));
}
