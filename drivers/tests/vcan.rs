//! SocketCAN back-end on a real kernel CAN stack (`vcan0`).
//!
//! Ignored by a plain `cargo test`: they need a `vcan0` interface. Run them with
//! `deploy/vcan/run-tests.sh`, which runs them natively where the kernel has vcan and inside a
//! throwaway VM otherwise. Run with `--ignored --test-threads=1`: all tests share `vcan0`.
//! When they are run and `vcan0` is missing, they fail; they never skip.

mod common;

use std::mem::size_of;
use std::os::fd::AsRawFd;

use common::{recv, run_conformance};
use drivers::socketcan_bus::RxFilter;
use drivers::{
    AxisState, BusState, CanBus, CanFrame, CanId, Message, NodeMap, ProcedureResult, SocketCanBus,
};
use socketcan::Socket;

const IFACE: &str = "vcan0";

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

fn open(filter: RxFilter<'_>) -> SocketCanBus {
    SocketCanBus::open(IFACE, filter)
        .unwrap_or_else(|e| panic!("vcan tests were asked to run but {IFACE} is not usable: {e}"))
}

fn std_frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new_data(CanId::Standard(id), data).unwrap()
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_conformance() {
    run_conformance(|_| (open(RxFilter::All), open(RxFilter::All)));
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_kernel_filters_pass_exactly_the_consumed_ids() {
    let ids = [
        CanId::Standard(0x001),
        CanId::Standard(0x009),
        CanId::Extended(0x0123_4567),
    ];
    let mut rx = open(RxFilter::Ids(&ids));
    let mut tx = open(RxFilter::Ids(&[]));
    let wanted = [
        std_frame(0x001, &[1]),
        std_frame(0x009, &[9; 8]),
        CanFrame::new_data(CanId::Extended(0x0123_4567), &[7]).unwrap(),
        CanFrame::new_remote(CanId::Standard(0x009), 0).unwrap(),
    ];
    let unwanted = [
        std_frame(0x002, &[2]),
        std_frame(0x00A, &[]),
        std_frame(0x021, &[0x21]),
        // Same low bits as 0x001, but extended: must not pass the standard filter.
        CanFrame::new_data(CanId::Extended(0x001), &[0xEE]).unwrap(),
    ];
    for (w, u) in wanted.iter().zip(unwanted.iter()) {
        tx.send(u).unwrap();
        tx.send(w).unwrap();
    }
    // A marker that passes, so we know everything before it was either delivered or filtered.
    let marker = std_frame(0x001, &[0xFF]);
    tx.send(&marker).unwrap();
    for w in &wanted {
        assert_eq!(&recv(&mut rx), w);
    }
    assert_eq!(recv(&mut rx), marker);
    assert_eq!(rx.try_recv().unwrap(), None);
    assert_eq!(rx.stats().frames_in, wanted.len() as u64 + 1);
    // The sender's drop-all filter kept everything out, its own frames included.
    assert_eq!(tx.try_recv().unwrap(), None);
}

/// Puts a raw error frame on vcan0, as a controller driver would report one.
fn inject_error_frame(class: u32, ctrl_status: u8) {
    let s = socketcan::CanSocket::open(IFACE).expect("raw socket");
    // SAFETY: plain data.
    let mut cf: libc::can_frame = unsafe { std::mem::zeroed() };
    cf.can_id = libc::CAN_ERR_FLAG | class;
    cf.can_dlc = 8;
    cf.data[1] = ctrl_status;
    // SAFETY: one can_frame from the stack.
    let n = unsafe {
        libc::write(
            s.as_raw_fd(),
            (&cf as *const libc::can_frame).cast(),
            size_of::<libc::can_frame>(),
        )
    };
    assert_eq!(
        n,
        size_of::<libc::can_frame>() as isize,
        "error frame write"
    );
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_error_frames_are_counted_and_set_the_state() {
    let mut rx = open(RxFilter::Ids(&[CanId::Standard(0x001)]));
    let mut tx = open(RxFilter::Ids(&[]));
    assert_eq!(rx.state(), BusState::ErrorActive);
    // CAN_ERR_CRTL with CAN_ERR_CRTL_TX_PASSIVE.
    inject_error_frame(0x04, 0x20);
    // Error frames are consumed by the endpoint, not handed out; a data frame behind them
    // proves they were processed.
    tx.send(&std_frame(0x001, &[1])).unwrap();
    assert_eq!(recv(&mut rx), std_frame(0x001, &[1]));
    assert_eq!(rx.state(), BusState::ErrorPassive);
    assert_eq!(rx.stats().error_frames, 1);
    // CAN_ERR_BUSOFF.
    inject_error_frame(0x40, 0);
    tx.send(&std_frame(0x001, &[2])).unwrap();
    assert_eq!(recv(&mut rx), std_frame(0x001, &[2]));
    assert_eq!(rx.state(), BusState::BusOff);
    // CAN_ERR_RESTARTED.
    inject_error_frame(0x100, 0);
    tx.send(&std_frame(0x001, &[3])).unwrap();
    assert_eq!(recv(&mut rx), std_frame(0x001, &[3]));
    assert_eq!(rx.state(), BusState::ErrorActive);
    assert_eq!(rx.stats().error_frames, 3);
    assert_eq!(rx.stats().frames_in, 3);
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_receive_queue_overflow_is_counted() {
    let mut rx = open(RxFilter::Ids(&[CanId::Standard(0x0AA)]));
    rx.set_recv_buffer(4096).unwrap();
    let mut tx = open(RxFilter::Ids(&[]));
    let mut sent = 0u64;
    for i in 0..3000u32 {
        if tx.send(&std_frame(0x0AA, &i.to_le_bytes())).is_ok() {
            sent += 1;
        }
    }
    let mut got = 0u64;
    while rx.try_recv().unwrap().is_some() {
        got += 1;
    }
    // The kernel reports its drop counter with the next frame it queues, so the losses
    // become visible when traffic resumes (as it always does on the robot bus).
    let marker = std_frame(0x0AA, &[0xFF; 8]);
    tx.send(&marker).unwrap();
    assert_eq!(recv(&mut rx), marker);
    let st = rx.stats();
    eprintln!(
        "sent {sent}, received {got}, counted as dropped {}",
        st.drops
    );
    assert!(
        st.drops > 0,
        "a 4 KiB receive buffer cannot hold {sent} frames (received {got})"
    );
    assert_eq!(
        got + st.drops,
        sent,
        "every frame is either received or counted as dropped"
    );
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_controller_and_drives_talk_through_the_codecs() {
    let map = NodeMap::default();
    let ctrl_ids = map.controller_rx_ids().map(CanId::Standard);
    let drive_ids = map.drives_rx_ids().map(CanId::Standard);
    let mut ctrl = open(RxFilter::Ids(&ctrl_ids));
    let mut drives = open(RxFilter::Ids(&drive_ids));
    let right = map.node(drivers::Wheel::Right);
    let left = map.node(drivers::Wheel::Left);

    let commands = [
        Message::SetAxisState {
            node: right,
            state: AxisState::ClosedLoopControl,
        },
        Message::SetInputTorque {
            node: left,
            torque_nm: 0.125,
        },
        Message::GetEncoderEstimates { node: right },
    ];
    for m in &commands {
        ctrl.send(&m.encode()).unwrap();
    }
    for m in &commands {
        assert_eq!(Message::decode(&recv(&mut drives), &map).unwrap(), *m);
    }

    let status = [
        Message::Heartbeat {
            node: right,
            axis_error: 0,
            axis_state: AxisState::ClosedLoopControl,
            procedure_result: ProcedureResult::Success,
            trajectory_done: true,
        },
        Message::EncoderEstimates {
            node: right,
            pos_turns: 1.5,
            vel_turns_s: -0.5,
        },
        Message::ImuPitch {
            pitch_rad: 0.01,
            pitch_rate_rad_s: 0.02,
        },
    ];
    for m in &status {
        drives.send(&m.encode()).unwrap();
    }
    // Not consumed by the controller: filtered by the kernel (a torque to another node).
    drives
        .send(
            &Message::SetInputTorque {
                node: drivers::NodeId::new(5).unwrap(),
                torque_nm: 9.0,
            }
            .encode(),
        )
        .unwrap();
    // A command to our drives from another socket is heard: another controller. The
    // controller's own commands above never came back to it.
    let foreign = Message::SetInputTorque {
        node: right,
        torque_nm: 9.0,
    };
    drives.send(&foreign.encode()).unwrap();
    let marker = Message::ImuYaw {
        yaw_rad: 0.0,
        yaw_rate_rad_s: 0.0,
    };
    drives.send(&marker.encode()).unwrap();
    for m in status.iter().chain([&foreign, &marker]) {
        assert_eq!(Message::decode(&recv(&mut ctrl), &map).unwrap(), *m);
    }
    assert_eq!(ctrl.try_recv().unwrap(), None);
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_send_and_receive_allocate_nothing() {
    let ids = NodeMap::default().controller_rx_ids().map(CanId::Standard);
    let mut controller = open(RxFilter::Ids(&ids));
    let mut drives = open(RxFilter::All);
    let frame = Message::ImuPitch {
        pitch_rad: 0.1,
        pitch_rate_rad_s: -0.2,
    }
    .encode();
    alloc_count::assert_counting();
    let (received, allocations) = alloc_count::allocations_during(|| {
        let mut received = 0;
        for _ in 0..500 {
            let _ = drives.send(&frame);
            let _ = controller.send(&frame);
            while let Ok(Some(_)) = controller.try_recv() {
                received += 1;
            }
            let _ = controller.stats();
            let _ = controller.state();
        }
        received
    });
    assert!(received > 0, "frames went through");
    assert_eq!(
        allocations, 0,
        "send/try_recv/stats/state allocated {allocations} times"
    );
}

#[test]
#[ignore = "needs vcan0: run deploy/vcan/run-tests.sh"]
fn vcan_batches_allocate_nothing() {
    let ids = NodeMap::default().controller_rx_ids().map(CanId::Standard);
    let mut controller = open(RxFilter::Ids(&ids));
    let mut drives = open(RxFilter::All);
    let pitch = Message::ImuPitch {
        pitch_rad: 0.1,
        pitch_rate_rad_s: -0.2,
    }
    .encode();
    let torque = Message::SetInputTorque {
        node: drivers::NodeId::new(0).unwrap(),
        torque_nm: 0.5,
    }
    .encode();
    let sensors = [pitch; 4];
    let commands = [torque; 2];
    alloc_count::assert_counting();
    let ((received, sent), allocations) = alloc_count::allocations_during(|| {
        let (mut received, mut sent) = (0, 0);
        let mut rx = [CanFrame::EMPTY; 64];
        let mut results = [Ok(()); 2];
        for _ in 0..500 {
            let mut period = [Ok(()); 4];
            drives.send_batch(&sensors, &mut period);
            received += controller.recv_batch(&mut rx).unwrap_or(0);
            controller.send_batch(&commands, &mut results);
            sent += results.iter().filter(|r| r.is_ok()).count();
            while drives.recv_batch(&mut rx).unwrap_or(0) > 0 {}
        }
        (received, sent)
    });
    assert!(received > 0, "frames went through");
    assert_eq!(sent, 1000, "every command was written");
    assert_eq!(
        allocations, 0,
        "recv_batch/send_batch allocated {allocations} times"
    );
}
