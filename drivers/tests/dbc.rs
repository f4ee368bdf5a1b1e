//! Keeps the codecs and `deploy/can/balanced.dbc` in agreement: every frame the codecs produce
//! is in the DBC with the same id and DLC, every signal's start bit, length, byte order, type,
//! scale and offset reproduce the codec's field values, and frames built from the DBC layout
//! decode to the same messages.

use std::collections::BTreeMap;

use can_dbc::{ByteOrder, Dbc, MessageId, SignalExtendedValueType, ValueType};
use drivers::{
    AxisState, CanFrame, CanId, ControlMode, InputMode, Message, NodeId, NodeMap, ProcedureResult,
};

const DBC_TEXT: &str = include_str!("../../deploy/can/balanced.dbc");

fn dbc() -> Dbc {
    Dbc::try_from(DBC_TEXT).unwrap_or_else(|e| panic!("balanced.dbc does not parse: {e:?}"))
}

/// One data message of every kind the system sends, for both drive nodes, with distinct
/// non-trivial field values.
fn samples() -> Vec<Message> {
    let mut v = Vec::new();
    for raw in [0u8, 1] {
        let node = NodeId::new(raw).unwrap();
        let k = raw as f32;
        v.extend([
            Message::Version {
                node,
                protocol: 2,
                hw: [4, 4, 58],
                fw: [0, 6, 10 + raw, 1],
            },
            Message::Iq {
                node,
                setpoint_a: 7.25 + k,
                measured_a: -6.875 + k,
            },
            Message::Temperature {
                node,
                fet_c: 41.5 + k,
                motor_c: 63.25 + k,
            },
            Message::BusVoltageCurrent {
                node,
                voltage_v: 23.875 + k,
                current_a: -1.625 + k,
            },
            Message::Heartbeat {
                node,
                axis_error: 0x0100_0801,
                axis_state: AxisState::ClosedLoopControl,
                procedure_result: ProcedureResult::Disarmed,
                trajectory_done: true,
            },
            Message::Estop { node },
            Message::Error {
                node,
                active_errors: 0x0000_0240,
                disarm_reason: 0x0100_0000,
            },
            Message::SetAxisState {
                node,
                state: AxisState::Idle,
            },
            Message::EncoderEstimates {
                node,
                pos_turns: -12.375 + k,
                vel_turns_s: 3.5 + k,
            },
            Message::SetControllerMode {
                node,
                control_mode: ControlMode::TorqueControl,
                input_mode: InputMode::TorqueRamp,
            },
            Message::SetInputTorque {
                node,
                torque_nm: -0.8125 + k,
            },
            Message::ClearErrors {
                node,
                identify: true,
            },
            Message::Torques {
                node,
                target_nm: 0.25 + k,
                estimate_nm: -0.125 + k,
            },
        ]);
    }
    v.push(Message::ImuPitch {
        pitch_rad: 0.0625,
        pitch_rate_rad_s: -1.5,
    });
    v.push(Message::ImuYaw {
        yaw_rad: 2.75,
        yaw_rate_rad_s: 0.3125,
    });
    v
}

/// Which DBC signal carries which field, with physical values: the codec's own statement
/// (`Message::signals`, what `balanced-log` shows), checked here against the DBC's layouts.
fn fields(m: &Message) -> Vec<(&'static str, f64)> {
    m.signals().as_slice().to_vec()
}

fn std_id(f: &CanFrame) -> u16 {
    match f.id() {
        CanId::Standard(i) => i,
        CanId::Extended(_) => panic!("codecs use 11-bit ids only"),
    }
}

fn bits_le(data: &[u8; 8], start: u64, len: u64) -> u64 {
    let word = u64::from_le_bytes(*data);
    let mask = if len == 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    };
    (word >> start) & mask
}

fn put_bits_le(data: &mut [u8; 8], start: u64, len: u64, raw: u64) {
    let mut word = u64::from_le_bytes(*data);
    let mask = if len == 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    };
    word &= !(mask << start);
    word |= (raw & mask) << start;
    *data = word.to_le_bytes();
}

struct Layout {
    start: u64,
    len: u64,
    float: bool,
    signed: bool,
    factor: f64,
    offset: f64,
}

fn layout(db: &Dbc, id: MessageId, s: &can_dbc::Signal) -> Layout {
    assert_eq!(
        s.byte_order,
        ByteOrder::LittleEndian,
        "{}: CANSimple is little-endian",
        s.name
    );
    let float = matches!(
        db.extended_value_type_for_signal(id, &s.name),
        Some(SignalExtendedValueType::IEEEfloat32Bit)
    );
    if float {
        assert_eq!(s.size, 32, "{}: float32 signals are 32 bits", s.name);
    }
    Layout {
        start: s.start_bit,
        len: s.size,
        float,
        signed: s.value_type == ValueType::Signed,
        factor: s.factor,
        offset: s.offset,
    }
}

fn physical(l: &Layout, raw: u64) -> f64 {
    let v = if l.float {
        f32::from_bits(raw as u32) as f64
    } else if l.signed && l.len < 64 && raw >> (l.len - 1) & 1 == 1 {
        (raw | !((1u64 << l.len) - 1)) as i64 as f64
    } else {
        raw as f64
    };
    v * l.factor + l.offset
}

fn raw_of(l: &Layout, value: f64) -> u64 {
    let v = (value - l.offset) / l.factor;
    if l.float {
        (v as f32).to_bits() as u64
    } else {
        v.round() as i64 as u64
    }
}

#[test]
fn every_codec_frame_is_in_the_dbc_and_vice_versa() {
    let db = dbc();
    let from_codec: BTreeMap<u16, Message> = samples()
        .into_iter()
        .map(|m| (std_id(&m.encode()), m))
        .collect();
    let in_dbc: Vec<u16> = db
        .messages
        .iter()
        .map(|m| match m.id {
            MessageId::Standard(i) => i,
            MessageId::Extended(i) => panic!("unexpected extended id {i:#x} in the DBC"),
        })
        .collect();
    let mut sorted = in_dbc.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, from_codec.keys().copied().collect::<Vec<_>>());
    assert_eq!(in_dbc.len(), 28, "13 drive frames x 2 nodes + 2 IMU frames");
}

#[test]
fn codec_encoding_matches_dbc_layout() {
    let db = dbc();
    for m in samples() {
        let f = m.encode();
        let id = MessageId::Standard(std_id(&f));
        let dm = db
            .messages
            .iter()
            .find(|x| x.id == id)
            .unwrap_or_else(|| panic!("{m:?} not in DBC"));
        assert!(!f.is_remote());
        assert_eq!(f.dlc() as u64, dm.size, "{}: DLC", dm.name);
        let named = ["Right_", "Left_", ""]
            .iter()
            .any(|prefix| dm.name == format!("{prefix}{}", m.dbc_name()));
        assert!(named, "{} is named {} by the codec", dm.name, m.dbc_name());
        let mut data = [0u8; 8];
        data[..f.data().len()].copy_from_slice(f.data());
        let expected = fields(&m);
        assert_eq!(
            dm.signals.len(),
            expected.len(),
            "{}: signal count",
            dm.name
        );
        for (name, value) in expected {
            let s = dm
                .signals
                .iter()
                .find(|s| s.name == name)
                .unwrap_or_else(|| panic!("{}: no signal {name}", dm.name));
            let l = layout(&db, id, s);
            assert!(
                l.start + l.len <= dm.size * 8,
                "{}.{name} outside DLC",
                dm.name
            );
            let got = physical(&l, bits_le(&data, l.start, l.len));
            assert_eq!(got, value, "{}.{name}", dm.name);
        }
    }
}

#[test]
fn frames_built_from_the_dbc_decode_to_the_same_messages() {
    let db = dbc();
    let map = NodeMap::default();
    for m in samples() {
        let id = std_id(&m.encode());
        let mid = MessageId::Standard(id);
        let dm = db.messages.iter().find(|x| x.id == mid).unwrap();
        let mut data = [0u8; 8];
        for (name, value) in fields(&m) {
            let s = dm.signals.iter().find(|s| s.name == name).unwrap();
            let l = layout(&db, mid, s);
            put_bits_le(&mut data, l.start, l.len, raw_of(&l, value));
        }
        let f = CanFrame::new_data(CanId::Standard(id), &data[..dm.size as usize]).unwrap();
        assert_eq!(Message::decode(&f, &map), Ok(m), "{}", dm.name);
    }
}

#[test]
fn dbc_value_tables_match_the_codec_enums() {
    let db = dbc();
    let check = |id: u16, sig: &str, ok: &dyn Fn(u32) -> bool| {
        let vals = db
            .value_descriptions_for_signal(MessageId::Standard(id), sig)
            .unwrap_or_else(|| panic!("no VAL_ for {id:#x} {sig}"));
        for v in 0..=255u32 {
            let in_dbc = vals.iter().any(|d| d.id == v as i64);
            assert_eq!(in_dbc, ok(v), "{sig} value {v}");
        }
    };
    for node in [0u16, 1] {
        let b = node << 5;
        check(b | 0x01, "Axis_State", &|v| AxisState::from_raw(v).is_ok());
        check(b | 0x01, "Procedure_Result", &|v| {
            ProcedureResult::from_raw(v).is_ok()
        });
        check(b | 0x07, "Axis_Requested_State", &|v| {
            AxisState::from_raw(v).is_ok()
        });
        check(b | 0x0B, "Control_Mode", &|v| {
            ControlMode::from_raw(v).is_ok()
        });
        check(b | 0x0B, "Input_Mode", &|v| InputMode::from_raw(v).is_ok());
    }
    // The documented values the daemon relies on.
    assert_eq!(AxisState::Idle.raw(), 1);
    assert_eq!(AxisState::ClosedLoopControl.raw(), 8);
    assert_eq!(ControlMode::TorqueControl.raw(), 1);
    assert_eq!(InputMode::Passthrough.raw(), 1);
}
