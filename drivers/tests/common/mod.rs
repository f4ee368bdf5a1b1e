//! Conformance suite every `CanBus` back-end must pass. Each check gets two fresh endpoints on
//! one bus that both receive everything.
#![allow(dead_code)]

use std::time::{Duration, Instant};

use drivers::{CanBus, CanFrame, CanId, Message, NodeId, NodeMap};

/// Generous: the VM runs these on an emulated CPU.
pub const WAIT: Duration = Duration::from_secs(5);

pub fn recv<B: CanBus>(b: &mut B) -> CanFrame {
    match b.recv_timeout(WAIT) {
        Ok(Some(f)) => f,
        Ok(None) => panic!("no frame within {WAIT:?}"),
        Err(e) => panic!("receive failed: {e}"),
    }
}

fn sample_frames() -> Vec<CanFrame> {
    vec![
        CanFrame::new_data(CanId::Standard(0x001), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        CanFrame::new_data(CanId::Standard(0x7FF), &[]).unwrap(),
        CanFrame::new_data(CanId::Standard(0x123), &[0xAA]).unwrap(),
        CanFrame::new_remote(CanId::Standard(0x009), 0).unwrap(),
        CanFrame::new_remote(CanId::Standard(0x029), 8).unwrap(),
        CanFrame::new_data(CanId::Extended(0x1ABC_DEF0), &[9, 8, 7]).unwrap(),
        CanFrame::new_remote(CanId::Extended(0x0000_0001), 4).unwrap(),
    ]
}

pub fn delivers_in_order_to_others_only<B: CanBus>(a: &mut B, b: &mut B) {
    let frames = sample_frames();
    for f in &frames {
        a.send(f).unwrap();
    }
    for f in &frames {
        assert_eq!(&recv(b), f);
    }
    assert_eq!(
        a.try_recv().unwrap(),
        None,
        "a sender must not receive its own frames"
    );
    assert_eq!(b.try_recv().unwrap(), None);
    assert_eq!(a.stats().frames_out, frames.len() as u64);
    assert_eq!(b.stats().frames_in, frames.len() as u64);
    assert_eq!(a.stats().frames_in, 0);
    assert_eq!(b.stats().drops, 0);
}

pub fn both_directions<B: CanBus>(a: &mut B, b: &mut B) {
    let fa = CanFrame::new_data(CanId::Standard(0x100), &[1]).unwrap();
    let fb = CanFrame::new_data(CanId::Standard(0x101), &[2]).unwrap();
    a.send(&fa).unwrap();
    b.send(&fb).unwrap();
    assert_eq!(recv(b), fa);
    assert_eq!(recv(a), fb);
}

pub fn empty_receive_and_timeout<B: CanBus>(a: &mut B, b: &mut B) {
    assert_eq!(b.try_recv().unwrap(), None);
    let t = Instant::now();
    assert_eq!(b.recv_timeout(Duration::from_millis(30)).unwrap(), None);
    // Lower bound only: a timeout must not return early. No upper bound (slow machines).
    assert!(t.elapsed() >= Duration::from_millis(30));
    let f = CanFrame::new_data(CanId::Standard(0x55), &[5]).unwrap();
    a.send(&f).unwrap();
    assert_eq!(recv(b), f);
}

pub fn codecs_end_to_end<B: CanBus>(a: &mut B, b: &mut B) {
    let map = NodeMap::default();
    let n0 = NodeId::new(0).unwrap();
    let n1 = NodeId::new(1).unwrap();
    let msgs = [
        Message::SetInputTorque {
            node: n1,
            torque_nm: -0.375,
        },
        Message::GetEncoderEstimates { node: n0 },
        Message::EncoderEstimates {
            node: n0,
            pos_turns: 12.5,
            vel_turns_s: -3.25,
        },
        Message::ImuPitch {
            pitch_rad: 0.05,
            pitch_rate_rad_s: -0.2,
        },
        Message::Heartbeat {
            node: n1,
            axis_error: 0,
            axis_state: drivers::AxisState::ClosedLoopControl,
            procedure_result: drivers::ProcedureResult::Success,
            trajectory_done: false,
        },
    ];
    for m in &msgs {
        a.send(&m.encode()).unwrap();
    }
    for m in &msgs {
        assert_eq!(Message::decode(&recv(b), &map).unwrap(), *m);
    }
}

/// A period's frames in one call each way: everything sent in one `send_batch` arrives in
/// order and is taken by `recv_batch` (all of it, or at most the room given), nothing is
/// taken twice, an empty queue gives zero at once, and the counters count each frame once.
pub fn batches_in_order<B: CanBus>(a: &mut B, b: &mut B) {
    let frames: Vec<CanFrame> = (0..40u16)
        .map(|k| CanFrame::new_data(CanId::Standard(0x100 + k), &k.to_le_bytes()).unwrap())
        .collect();
    let mut results = vec![Err(drivers::SendError::WouldBlock); frames.len()];
    a.send_batch(&frames, &mut results);
    assert!(results.iter().all(|r| r.is_ok()), "{results:?}");
    assert_eq!(a.stats().frames_out, frames.len() as u64);

    // Wait until the first has arrived, then take the rest in batches of at most 16.
    let first = recv(b);
    assert_eq!(first, frames[0]);
    let mut got = vec![first];
    let deadline = Instant::now() + WAIT;
    let mut buf = [CanFrame::EMPTY; 16];
    while got.len() < frames.len() && Instant::now() < deadline {
        let n = b.recv_batch(&mut buf).unwrap();
        assert!(n <= buf.len());
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, frames, "frames lost, repeated or reordered");
    assert_eq!(b.recv_batch(&mut buf).unwrap(), 0, "nothing is taken twice");
    assert_eq!(b.recv_batch(&mut []).unwrap(), 0);
    assert_eq!(b.stats().frames_in, frames.len() as u64);
    assert_eq!(
        a.recv_batch(&mut buf).unwrap(),
        0,
        "a sender never gets its own"
    );

    // Results beyond what the caller has room for are not sent.
    let mut two = [Err(drivers::SendError::WouldBlock); 2];
    a.send_batch(&frames[..5], &mut two);
    assert!(two.iter().all(|r| r.is_ok()));
    assert_eq!(recv(b), frames[0]);
    assert_eq!(recv(b), frames[1]);
    let quiet = Instant::now() + Duration::from_millis(50);
    while Instant::now() < quiet {
        assert_eq!(
            b.recv_batch(&mut buf).unwrap(),
            0,
            "a frame without room was sent"
        );
    }
}

/// Runs every check, each on a fresh pair from `pair`.
pub fn run_conformance<B: CanBus>(mut pair: impl FnMut(&str) -> (B, B)) {
    type Check<B> = fn(&mut B, &mut B);
    let checks: [(&str, Check<B>); 5] = [
        ("order", delivers_in_order_to_others_only::<B>),
        ("both", both_directions::<B>),
        ("timeout", empty_receive_and_timeout::<B>),
        ("codecs", codecs_end_to_end::<B>),
        ("batches", batches_in_order::<B>),
    ];
    for (name, check) in checks {
        let (mut a, mut b) = pair(name);
        check(&mut a, &mut b);
        eprintln!("conformance check {name}: ok");
    }
}
