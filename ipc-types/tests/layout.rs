//! Golden layouts: sizes, alignments, field offsets and type names of every payload are pinned,
//! so that a change that would make separately built processes disagree fails here first.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use ipc_types::*;

fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: only reads the constant name the derive attached to the type.
    unsafe { <T as ZeroCopySend>::type_name() }
}

#[test]
fn state_sample_layout() {
    assert_eq!(size_of::<StateSample>(), 272);
    assert_eq!(align_of::<StateSample>(), 8);
    assert_eq!(offset_of!(StateSample, seq), 0);
    assert_eq!(offset_of!(StateSample, t_ns), 8);
    assert_eq!(offset_of!(StateSample, mode), 16);
    assert_eq!(offset_of!(StateSample, cause), 17);
    assert_eq!(offset_of!(StateSample, saturated), 18);
    assert_eq!(offset_of!(StateSample, input), 19);
    assert_eq!(offset_of!(StateSample, bus_off), 20);
    assert_eq!(offset_of!(StateSample, lease), 21);
    assert_eq!(offset_of!(StateSample, bus_errors), 22);
    assert_eq!(offset_of!(StateSample, t_ref), 24);
    assert_eq!(offset_of!(StateSample, x_world), 32);
    assert_eq!(offset_of!(StateSample, theta), 64);
    assert_eq!(offset_of!(StateSample, x_ref), 88);
    assert_eq!(offset_of!(StateSample, x_e), 128);
    assert_eq!(offset_of!(StateSample, v_c), 152);
    assert_eq!(offset_of!(StateSample, sigma), 184);
    assert_eq!(offset_of!(StateSample, c_theta), 200);
    assert_eq!(offset_of!(StateSample, tau_right), 216);
    assert_eq!(offset_of!(StateSample, tau_left), 224);
    assert_eq!(offset_of!(StateSample, wake_latency_ns), 232);
    assert_eq!(offset_of!(StateSample, compute_ns), 236);
    assert_eq!(offset_of!(StateSample, sense_to_act_ns), 240);
    assert_eq!(offset_of!(StateSample, missed_periods), 244);
    assert_eq!(offset_of!(StateSample, input_v), 248);
    assert_eq!(offset_of!(StateSample, input_omega), 256);
    assert_eq!(offset_of!(StateSample, lease_age_us), 264);
    assert_eq!(offset_of!(StateSample, lease_ms), 268);
    assert_eq!(type_name::<StateSample>(), "balanced::StateSample.v4");
}

#[test]
fn observer_sample_layout() {
    assert_eq!(size_of::<ObserverSample>(), 64);
    assert_eq!(offset_of!(ObserverSample, d_hat), 16);
    assert_eq!(offset_of!(ObserverSample, d_dot_hat), 40);
    assert_eq!(type_name::<ObserverSample>(), "balanced::ObserverSample.v1");
}

#[test]
fn loop_stats_layout() {
    assert_eq!(HISTOGRAM_BUCKETS, 138);
    assert_eq!(size_of::<LatencySummary>(), 32 + 8 * 138);
    assert_eq!(offset_of!(LatencySummary, histogram), 32);
    let summary = 1136;
    assert_eq!(size_of::<LoopStatsSample>(), 40 + 3 * summary + 7 * 8);
    assert_eq!(offset_of!(LoopStatsSample, wakeup), 40);
    assert_eq!(offset_of!(LoopStatsSample, compute), 40 + summary);
    assert_eq!(offset_of!(LoopStatsSample, sense_to_act), 40 + 2 * summary);
    assert_eq!(offset_of!(LoopStatsSample, frames_in), 40 + 3 * summary);
    assert_eq!(
        offset_of!(LoopStatsSample, stale_events),
        40 + 3 * summary + 48
    );
    assert_eq!(
        type_name::<LoopStatsSample>(),
        "balanced::LoopStatsSample.v2"
    );
    // The edges are part of the wire format: readers bucket with the same table.
    assert_eq!(HISTOGRAM_UPPER_NS[0], 1_024);
    assert_eq!(HISTOGRAM_UPPER_NS[1], 1_152);
    assert_eq!(HISTOGRAM_UPPER_NS[8], 2_048);
    assert_eq!(HISTOGRAM_UPPER_NS[48], 65_536);
    assert_eq!(HISTOGRAM_UPPER_NS[HISTOGRAM_BUCKETS - 2], 1 << 27);
    assert_eq!(HISTOGRAM_UPPER_NS[HISTOGRAM_BUCKETS - 1], u64::MAX);
    assert!(HISTOGRAM_UPPER_NS.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn event_and_command_layouts() {
    assert_eq!(size_of::<EventSample>(), 24 + TEXT_LEN);
    assert_eq!(offset_of!(EventSample, from), 16);
    assert_eq!(offset_of!(EventSample, to), 17);
    assert_eq!(offset_of!(EventSample, cause), 18);
    assert_eq!(offset_of!(EventSample, detail), 24);
    assert_eq!(size_of::<CommandRequest>(), 24);
    assert_eq!(offset_of!(CommandRequest, v), 8);
    assert_eq!(offset_of!(CommandRequest, omega), 16);
    assert_eq!(size_of::<CommandResponse>(), 8 + TEXT_LEN);
    assert_eq!(offset_of!(CommandResponse, reason), 8);
    assert_eq!(type_name::<EventSample>(), "balanced::EventSample.v1");
    assert_eq!(type_name::<CommandRequest>(), "balanced::CommandRequest.v1");
    assert_eq!(
        type_name::<CommandResponse>(),
        "balanced::CommandResponse.v1"
    );
}

#[test]
fn truth_sample_layout() {
    assert_eq!(size_of::<TruthSample>(), 128);
    assert_eq!(offset_of!(TruthSample, t_sim), 16);
    assert_eq!(offset_of!(TruthSample, d), 88);
    assert_eq!(offset_of!(TruthSample, tau_left), 120);
    assert_eq!(type_name::<TruthSample>(), "balanced::TruthSample.v1");
}

#[test]
fn health_sample_layout() {
    assert_eq!(size_of::<DriveHealth>(), 48);
    assert_eq!(offset_of!(DriveHealth, derate), 36);
    assert_eq!(offset_of!(DriveHealth, oldest_ms), 40);
    assert_eq!(offset_of!(DriveHealth, fw), 44);
    assert_eq!(size_of::<HealthSample>(), 128);
    assert_eq!(align_of::<HealthSample>(), 8);
    assert_eq!(offset_of!(HealthSample, drives), 16);
    assert_eq!(offset_of!(HealthSample, battery_v), 112);
    assert_eq!(offset_of!(HealthSample, soc), 120);
    assert_eq!(offset_of!(HealthSample, battery_level), 124);
    assert_eq!(offset_of!(HealthSample, level), 126);
    assert_eq!(type_name::<HealthSample>(), "balanced::HealthSample.v1");
    let names = ServiceNames::new("balanced").unwrap();
    assert_eq!(HealthSample::service_name(&names), "balanced/health");
    let levels: Vec<(u8, &str)> = HealthLevel::ALL
        .iter()
        .map(|l| (l.code(), l.name()))
        .collect();
    assert_eq!(levels, [(0, "Ok"), (1, "Warn"), (2, "Limp"), (3, "Stop")]);
    assert_eq!(
        HealthLevel::try_from(4).unwrap_err().to_string(),
        "unknown health level code 4"
    );
}

#[test]
fn frame_sample_layout() {
    assert_eq!(size_of::<FrameSample>(), 40);
    assert_eq!(align_of::<FrameSample>(), 8);
    assert_eq!(offset_of!(FrameSample, seq), 0);
    assert_eq!(offset_of!(FrameSample, t_ns), 8);
    assert_eq!(offset_of!(FrameSample, period), 16);
    assert_eq!(offset_of!(FrameSample, id), 24);
    assert_eq!(offset_of!(FrameSample, direction), 28);
    assert_eq!(offset_of!(FrameSample, extended), 29);
    assert_eq!(offset_of!(FrameSample, rtr), 30);
    assert_eq!(offset_of!(FrameSample, dlc), 31);
    assert_eq!(offset_of!(FrameSample, data), 32);
    assert_eq!(type_name::<FrameSample>(), "balanced::FrameSample.v1");
    let directions: Vec<(u8, &str)> = FrameDirection::ALL
        .iter()
        .map(|d| (d.code(), d.name()))
        .collect();
    assert_eq!(directions, [(0, "Rx"), (1, "Tx")]);
    assert_eq!(
        FrameDirection::try_from(2).unwrap_err().to_string(),
        "unknown frame direction code 2"
    );
}

#[test]
fn frames_service_is_sized_for_a_logger_between_drains() {
    use ipc_types::services::{FRAME_SUBSCRIBER_BUFFER, SUBSCRIBER_BUFFER};
    let names = ServiceNames::new("balanced").unwrap();
    assert_eq!(FrameSample::service_name(&names), "balanced/frames");
    assert_eq!(<FrameSample as Topic>::HISTORY, 1);
    assert_eq!(<FrameSample as Topic>::BUFFER, FRAME_SUBSCRIBER_BUFFER);
    assert_eq!(<StateSample as Topic>::BUFFER, SUBSCRIBER_BUFFER);
    // 1 kHz, 6 frames a period: more than 100 ms between two drains.
    const { assert!(FRAME_SUBSCRIBER_BUFFER / 6 > 100) };
}

#[test]
fn wire_codes_are_pinned_and_unknown_codes_rejected() {
    let modes: Vec<(u8, &str)> = Mode::ALL.iter().map(|m| (m.code(), m.name())).collect();
    assert_eq!(
        modes,
        [
            (0, "Init"),
            (1, "Arming"),
            (2, "Running"),
            (3, "Fault"),
            (4, "Disarmed"),
            (5, "Stopping")
        ]
    );
    for code in 0..=u8::MAX {
        match Mode::try_from(code) {
            Ok(m) => assert_eq!(m.code(), code),
            Err(e) => assert!(code > 5 && e.to_string() == format!("unknown mode code {code}")),
        }
    }
    let causes: Vec<(u8, &str)> = Cause::ALL.iter().map(|c| (c.code(), c.name())).collect();
    assert_eq!(
        causes,
        [
            (0, "None"),
            (1, "SensorStale"),
            (2, "Tilt"),
            (3, "DriveError"),
            (4, "DriveSilent"),
            (5, "DriveNotClosedLoop"),
            (6, "NonFinite"),
            (7, "BusOff"),
            (8, "BusError"),
            (9, "ArmingTimeout"),
            (10, "EStop"),
            (11, "Disarm"),
            (12, "Signal"),
            (13, "Arm"),
            (14, "Armed"),
            (15, "ForeignController"),
            (16, "LowBattery"),
            (17, "OverTemperature"),
            (18, "MotorStall"),
            (19, "TelemetryStale"),
            (20, "HealthRecovered"),
            (21, "LeaseExpired"),
        ]
    );
    for code in 0..=u8::MAX {
        match Cause::try_from(code) {
            Ok(c) => assert_eq!(c.code(), code),
            Err(e) => assert!(code > 21 && e.to_string() == format!("unknown cause code {code}")),
        }
    }
    let leases: Vec<(u8, &str)> = LeaseState::ALL
        .iter()
        .map(|l| (l.code(), l.name()))
        .collect();
    assert_eq!(leases, [(0, "None"), (1, "Held"), (2, "Expired")]);
    assert!(LeaseState::try_from(3).is_err());
    assert_eq!(CommandKind::try_from(4), Ok(CommandKind::SetVelocity));
    assert!(CommandKind::try_from(0).is_err());
}
