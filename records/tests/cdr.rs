//! The CDR form of the payloads: exact round trips, the pinned bytes of a frame, the message
//! definitions, and truncated or foreign messages refused with the field named.

use ipc_types::{
    DriveHealth, EventSample, FrameSample, HealthSample, LatencySummary, LoopStatsSample,
    ObserverSample, StateSample, Text, TruthSample,
};
use records::cdr::{CdrError, CdrMessage, CDR_LE};

fn state(k: u64) -> StateSample {
    let f = |i: u64| (k as f64 + 1.0) * 0.1 + i as f64 * 1e-3;
    StateSample {
        seq: k,
        t_ns: 1_000_000 * k + 17,
        mode: 2,
        cause: 3,
        saturated: 1,
        input: 4,
        bus_off: 0,
        lease: 1,
        bus_errors: 513,
        t_ref: f(0),
        x_world: f(1),
        y_world: -f(2),
        delta: f64::NAN,
        v: f64::INFINITY,
        theta: -0.0,
        theta_dot: f64::MIN_POSITIVE,
        omega: f(7),
        x_ref: f(8),
        y_ref: f(9),
        delta_ref: f(10),
        v_ref: f(11),
        omega_ref: f(12),
        x_e: f(13),
        y_e: f(14),
        delta_e: f(15),
        v_c: f(16),
        omega_c: f(17),
        vc_dot: f(18),
        omega_c_dot: f(19),
        sigma: f(20),
        s: f(21),
        c_theta: f(22),
        c_delta: f(23),
        tau_right: f(24),
        tau_left: f(25),
        wake_latency_ns: 12_345,
        compute_ns: 678,
        sense_to_act_ns: 9_999,
        missed_periods: 2,
        input_v: 0.3,
        input_omega: -0.2,
        lease_age_us: u32::MAX,
        lease_ms: 500,
    }
}

fn frame() -> FrameSample {
    FrameSample {
        seq: 0x0102_0304_0506_0708,
        t_ns: 42,
        period: 7,
        id: 0x00C,
        direction: 1,
        extended: 0,
        rtr: 0,
        dlc: 4,
        data: [0x00, 0x00, 0x80, 0x3F, 0, 0, 0, 0],
    }
}

fn round_trip<T: CdrMessage + std::fmt::Debug>(value: &T) -> T {
    let mut buf = Vec::new();
    value.to_cdr(&mut buf);
    T::from_cdr(&buf).unwrap_or_else(|e| panic!("{}: {e}", T::NAME))
}

/// Bit for bit, NaN and -0 included.
fn same_bits(a: &StateSample, b: &StateSample) -> bool {
    let mut x = Vec::new();
    let mut y = Vec::new();
    a.to_cdr(&mut x);
    b.to_cdr(&mut y);
    x == y && a.seq == b.seq && a.delta.to_bits() == b.delta.to_bits()
}

#[test]
fn every_payload_round_trips_exactly() {
    let s = state(5);
    let back = round_trip(&s);
    assert!(same_bits(&s, &back));
    assert_eq!(back.theta.to_bits(), (-0.0f64).to_bits());
    assert!(back.delta.is_nan());
    assert_eq!(back.bus_errors, 513);
    assert_eq!(back.lease_age_us, u32::MAX);

    let o = ObserverSample {
        seq: 9,
        t_ns: 10,
        d_hat: [1.5, -2.25, 1e-300],
        d_dot_hat: [3.0, f64::NEG_INFINITY, 0.125],
    };
    assert_eq!(round_trip(&o), o);

    let mut lat = LatencySummary {
        count: 99,
        min_ns: 1,
        mean_ns: 2,
        max_ns: 3,
        ..Default::default()
    };
    lat.histogram[15] = 7;
    let ls = LoopStatsSample {
        seq: 1,
        t_ns: 2,
        period_ns: 1_000_000,
        cycles: 5,
        overruns: 1,
        wakeup: lat,
        compute: LatencySummary::default(),
        sense_to_act: lat,
        frames_in: 6,
        frames_out: 2,
        bus_errors: 0,
        drops: 3,
        enobufs: 4,
        decode_errors: 5,
        stale_events: 6,
    };
    assert_eq!(round_trip(&ls), ls);

    let e = EventSample {
        seq: 3,
        t_ns: 4,
        from: 2,
        to: 3,
        cause: 7,
        reserved: [0; 5],
        detail: Text::new("tilt 1.3 rad beyond the 0.8 rad limit: θ"),
    };
    assert_eq!(round_trip(&e), e);

    let t = TruthSample {
        seq: 1,
        t_ns: 2,
        t_sim: 0.001,
        x: 1.0,
        v: 2.0,
        theta: 3.0,
        theta_dot: 4.0,
        delta: 5.0,
        omega: 6.0,
        x_world: 7.0,
        y_world: 8.0,
        d: [9.0, 10.0, 11.0],
        tau_right: 12.0,
        tau_left: 13.0,
    };
    assert_eq!(round_trip(&t), t);

    let d = DriveHealth {
        bus_voltage_v: 24.6,
        fet_temp_c: 71.5,
        oldest_ms: u32::MAX,
        fw: [0, 6, 10, 0],
        ..Default::default()
    };
    let h = HealthSample {
        seq: 1,
        t_ns: 2,
        drives: [d, DriveHealth::default()],
        battery_v: 24.61,
        battery_current_a: 3.12,
        soc: 0.78,
        battery_level: 0,
        thermal_level: 1,
        level: 1,
        reserved: [0],
    };
    assert_eq!(round_trip(&h), h);
    assert_eq!(round_trip(&frame()), frame());
}

/// The bytes of a frame message, pinned: header, then each field at its CDR alignment.
#[test]
fn a_frame_message_is_pinned_byte_for_byte() {
    let mut buf = Vec::new();
    frame().to_cdr(&mut buf);
    #[rustfmt::skip]
    let expected: Vec<u8> = [
        &CDR_LE[..],
        &[0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01], // seq
        &[42, 0, 0, 0, 0, 0, 0, 0],                         // t_ns
        &[7, 0, 0, 0, 0, 0, 0, 0],                          // period
        &[0x0C, 0, 0, 0],                                   // id
        &[1, 0, 0, 4],                                      // direction, extended, rtr, dlc
        &[0x00, 0x00, 0x80, 0x3F, 0, 0, 0, 0],              // data
    ]
    .concat();
    assert_eq!(buf, expected);
    assert_eq!(FrameSample::schema_name(), "balanced_msgs/msg/FrameSample");
}

/// A string's length (with its NUL) is aligned to 4, its bytes are not; an `f64` after it
/// aligns to 8 from the end of the header.
#[test]
fn an_event_message_aligns_its_string() {
    let e = EventSample {
        seq: 1,
        t_ns: 2,
        from: 0,
        to: 1,
        cause: 2,
        reserved: [9; 5],
        detail: Text::new("ab"),
    };
    let mut buf = Vec::new();
    e.to_cdr(&mut buf);
    let body = &buf[4..];
    assert_eq!(&body[16..19], &[0, 1, 2], "from, to, cause");
    assert_eq!(
        &body[20..24],
        &3u32.to_le_bytes(),
        "length aligned to 4, NUL counted"
    );
    assert_eq!(&body[24..], b"ab\0", "the reserved bytes are not written");
    assert_eq!(round_trip(&e).reserved, [0; 5]);
}

#[test]
fn the_definitions_list_every_field_with_its_type() {
    let state = StateSample::schema();
    let lines: Vec<&str> = state.lines().collect();
    assert_eq!(lines.len(), 43, "{state}");
    assert_eq!(lines[0], "uint64 seq");
    assert_eq!(lines[8], "uint16 bus_errors");
    assert_eq!(lines[9], "float64 t_ref");
    assert_eq!(lines[42], "uint32 lease_ms");

    let stats = LoopStatsSample::schema();
    assert!(stats.contains("LatencySummary wakeup\n"), "{stats}");
    let sep = format!("{}\nMSG: balanced_msgs/LatencySummary\n", "=".repeat(80));
    assert_eq!(
        stats.matches(&sep).count(),
        1,
        "one definition of a type used 3 times"
    );
    let histogram = format!(
        "uint64 max_ns\nuint64[{}] histogram\n",
        ipc_types::HISTOGRAM_BUCKETS
    );
    assert!(stats.ends_with(&histogram), "{stats}");

    let health = HealthSample::schema();
    assert!(health.starts_with("uint64 seq\nuint64 t_ns\nDriveHealth[2] drives\n"));
    assert!(health.contains("uint8[4] fw\n"));
    assert!(!health.contains("reserved"));
    assert!(EventSample::schema().contains("string detail\n"));
    assert!(ObserverSample::schema().contains("float64[3] d_hat\n"));
}

#[test]
fn a_message_cut_anywhere_is_refused_naming_the_field() {
    let mut buf = Vec::new();
    state(3).to_cdr(&mut buf);
    for len in 0..buf.len() {
        let err = StateSample::from_cdr(&buf[..len]).expect_err("a cut message");
        match (len, &err) {
            (0..=3, CdrError::NoHeader { .. }) => {}
            (4.., CdrError::Truncated { field, .. }) => assert!(!field.is_empty()),
            _ => panic!("{len} bytes: {err}"),
        }
    }
    let err = StateSample::from_cdr(&buf[..buf.len() - 1]).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "truncated at field `lease_ms`: 4 bytes needed at offset {}, {} in the message",
            buf.len() - 4,
            buf.len() - 1
        )
    );

    let mut e = Vec::new();
    EventSample::default().to_cdr(&mut e);
    for len in 0..e.len() {
        assert!(EventSample::from_cdr(&e[..len]).is_err(), "{len}");
    }
}

#[test]
fn foreign_messages_are_refused() {
    let mut buf = Vec::new();
    frame().to_cdr(&mut buf);
    let mut big_endian = buf.clone();
    big_endian[1] = 0x00;
    assert_eq!(
        FrameSample::from_cdr(&big_endian).unwrap_err(),
        CdrError::Encapsulation {
            found: [0, 0, 0, 0]
        }
    );
    // A state message is not a frame message: far too long.
    let mut s = Vec::new();
    state(1).to_cdr(&mut s);
    assert!(matches!(
        FrameSample::from_cdr(&s),
        Err(CdrError::Trailing { .. })
    ));
    // A frame message is far too short for a state.
    assert!(matches!(
        StateSample::from_cdr(&buf),
        Err(CdrError::Truncated { .. })
    ));

    // A string longer than the payload's text, or without its NUL, or not UTF-8.
    let mut ev = Vec::new();
    EventSample::default().to_cdr(&mut ev);
    ev.truncate(4 + 20);
    let long = "x".repeat(1000);
    ev.extend_from_slice(&(long.len() as u32 + 1).to_le_bytes());
    ev.extend_from_slice(long.as_bytes());
    ev.push(0);
    assert!(matches!(
        EventSample::from_cdr(&ev),
        Err(CdrError::TextTooLong {
            field: "detail",
            len: 1000,
            ..
        })
    ));
    for bad in [&b"ab"[..], &[0xFF, 0xFE, 0][..]] {
        let mut ev2 = ev[..4 + 20].to_vec();
        ev2.extend_from_slice(&(bad.len() as u32).to_le_bytes());
        ev2.extend_from_slice(bad);
        assert_eq!(
            EventSample::from_cdr(&ev2).unwrap_err(),
            CdrError::BadText { field: "detail" }
        );
    }
    // A length far beyond the message.
    let mut ev3 = ev[..4 + 20].to_vec();
    ev3.extend_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        EventSample::from_cdr(&ev3),
        Err(CdrError::Truncated {
            field: "detail",
            ..
        })
    ));
}

#[test]
fn encoding_into_a_grown_buffer_allocates_nothing() {
    let mut buf = Vec::with_capacity(512);
    let s = state(1);
    s.to_cdr(&mut buf);
    let cap = buf.capacity();
    let ptr = buf.as_ptr();
    for k in 0..100 {
        state(k).to_cdr(&mut buf);
    }
    assert_eq!((buf.capacity(), buf.as_ptr()), (cap, ptr));
}

/// The frames go one batch per period: a `uint32` count, then each frame aligned as a
/// `FrameSample` (to 8 after the count), with its definition in the batch's schema.
#[test]
fn a_frame_batch_is_pinned_and_reads_back_whole() {
    use records::cdr::{batch_from_cdr, batch_schema, batch_schema_name, batch_to_cdr};
    let mut second = frame();
    second.seq += 1;
    second.direction = 0;
    let mut buf = Vec::new();
    batch_to_cdr(&[frame(), second], &mut buf);
    let mut one = Vec::new();
    frame().to_cdr(&mut one);
    assert_eq!(&buf[..4], &CDR_LE);
    assert_eq!(&buf[4..8], &[2, 0, 0, 0], "the count");
    assert_eq!(&buf[8..12], &[0; 4], "padding to the first frame's u64");
    assert_eq!(
        &buf[12..52],
        &one[4..],
        "each frame as its own message's body"
    );
    assert_eq!(buf.len(), 12 + 2 * 40);
    let mut back = Vec::new();
    batch_from_cdr::<FrameSample>(&buf, &mut back).expect("decodes");
    assert_eq!(back, vec![frame(), second]);

    assert_eq!(
        batch_schema_name::<FrameSample>(),
        "balanced_msgs/msg/FrameSampleBatch"
    );
    let schema = batch_schema::<FrameSample>();
    assert!(schema.starts_with(&format!(
        "FrameSample[] samples\n{}\nMSG: balanced_msgs/FrameSample\nuint64 seq\n",
        "=".repeat(80)
    )));
    assert_eq!(
        records::schema_of::<FrameSample>(records::Encoding::Cdr).2,
        schema.into_bytes()
    );

    // A count beyond the message, and a batch cut in a frame, are refused before reading on.
    let mut huge = buf.clone();
    huge[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    let err = batch_from_cdr::<FrameSample>(&huge, &mut back).unwrap_err();
    assert!(
        matches!(
            err,
            CdrError::Truncated {
                field: "samples",
                ..
            }
        ),
        "{err}"
    );
    for len in 0..buf.len() {
        let mut out = Vec::new();
        assert!(
            batch_from_cdr::<FrameSample>(&buf[..len], &mut out).is_err(),
            "{len} bytes"
        );
    }
}
