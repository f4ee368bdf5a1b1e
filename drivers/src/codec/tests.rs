use super::*;
use crate::frame::{CanFrame, CanId};

fn n(i: u8) -> NodeId {
    NodeId::new(i).unwrap()
}

#[test]
fn node_map_validation() {
    assert_eq!(
        NodeMap::new(0, 1, OdriveFirmware::V0_6),
        Ok(NodeMap::default())
    );
    assert_eq!(
        NodeMap::new(0, 1, OdriveFirmware::V0_5),
        Err(CodecConfigError::UnsupportedFirmware(OdriveFirmware::V0_5))
    );
    assert_eq!(
        NodeMap::new(64, 1, OdriveFirmware::V0_6),
        Err(CodecConfigError::NodeIdOutOfRange(64))
    );
    assert_eq!(
        NodeMap::new(3, 3, OdriveFirmware::V0_6),
        Err(CodecConfigError::DuplicateNode(3))
    );
    assert!(matches!(
        NodeMap::new(8, 1, OdriveFirmware::V0_6),
        Err(CodecConfigError::CollidesWithImu { node: 8, .. })
    ));
}

#[test]
fn id_is_node_shifted_or_cmd() {
    // Example from the ODrive documentation: node 1, command 0x0C -> 0x2C.
    assert_eq!(n(1).can_id(0x0C), 0x2C);
    let f = Message::SetInputTorque {
        node: n(1),
        torque_nm: 1.5,
    }
    .encode();
    assert_eq!(f.id(), CanId::Standard(0x2E));
    assert_eq!(f.data(), &[0x00, 0x00, 0xC0, 0x3F, 0, 0, 0, 0]);
}

#[test]
fn heartbeat_layout() {
    let m = Message::Heartbeat {
        node: n(0),
        axis_error: 0x0100_0000,
        axis_state: AxisState::ClosedLoopControl,
        procedure_result: ProcedureResult::Busy,
        trajectory_done: true,
    };
    let f = m.encode();
    assert_eq!(f.id(), CanId::Standard(0x001));
    assert_eq!(f.data(), &[0, 0, 0, 1, 8, 1, 1, 0]);
    assert_eq!(Message::decode(&f, &NodeMap::default()), Ok(m));
}

#[test]
fn requests_are_rtr_and_empty_frames_decode_as_requests() {
    let map = NodeMap::default();
    let r = Message::GetEncoderEstimates { node: n(1) }.encode();
    assert!(r.is_remote());
    assert_eq!(r.id(), CanId::Standard(0x29));
    assert_eq!(
        Message::decode(&r, &map),
        Ok(Message::GetEncoderEstimates { node: n(1) })
    );
    let empty = CanFrame::new_data(CanId::Standard(0x3C), &[]).unwrap();
    assert_eq!(
        Message::decode(&empty, &map),
        Ok(Message::GetTorques { node: n(1) })
    );
    // An 8-byte data frame on a Get id is the answer, not a request.
    let ans = CanFrame::new_data(CanId::Standard(0x3C), &[0; 8]).unwrap();
    assert!(matches!(
        Message::decode(&ans, &map),
        Ok(Message::Torques { .. })
    ));
}

#[test]
fn decode_errors_are_distinct() {
    let map = NodeMap::default();
    let f = |id: u16, d: &[u8]| CanFrame::new_data(CanId::Standard(id), d).unwrap();
    assert_eq!(
        Message::decode(&f(0x009, &[0; 5]), &map),
        Err(DecodeError::WrongDlc {
            id: 0x009,
            expected: 8,
            got: 5
        })
    );
    assert_eq!(
        Message::decode(&f(0x00C, &[0; 8]), &map),
        Err(DecodeError::UnknownCommand { node: 0, cmd: 0x0C })
    );
    assert_eq!(
        Message::decode(&f(0x041, &[0; 8]), &map),
        Err(DecodeError::UnknownId(CanId::Standard(0x041)))
    );
    let ext = CanFrame::new_data(CanId::Extended(0x001), &[0; 8]).unwrap();
    assert_eq!(
        Message::decode(&ext, &map),
        Err(DecodeError::UnknownId(CanId::Extended(0x001)))
    );
    assert_eq!(
        Message::decode(&f(0x007, &[99, 0, 0, 0]), &map),
        Err(DecodeError::OutOfRange {
            field: "Axis_State",
            value: 99
        })
    );
    assert_eq!(
        Message::decode(&f(0x00B, &[1, 0, 0, 0, 9, 0, 0, 0]), &map),
        Err(DecodeError::OutOfRange {
            field: "Input_Mode",
            value: 9
        })
    );
    let nan = f32::NAN.to_le_bytes();
    assert_eq!(
        Message::decode(&f(0x00E, &nan), &map),
        Err(DecodeError::NonFinite {
            field: "Input_Torque"
        })
    );
    let inf = f32::INFINITY.to_le_bytes();
    let mut d = [0u8; 8];
    d[4..].copy_from_slice(&inf);
    assert_eq!(
        Message::decode(&f(IMU_YAW_ID, &d), &map),
        Err(DecodeError::NonFinite { field: "Yaw_Rate" })
    );
    let rtr = CanFrame::new_remote(CanId::Standard(0x001), 8).unwrap();
    assert_eq!(
        Message::decode(&rtr, &map),
        Err(DecodeError::UnexpectedRemote(0x001))
    );
}

#[test]
fn short_torque_command_from_other_tools_is_accepted() {
    // ODrive's own examples send Set_Input_Torque as a bare 4-byte float.
    let f = CanFrame::new_data(CanId::Standard(0x00E), &(-0.25f32).to_le_bytes()).unwrap();
    assert_eq!(
        Message::decode(&f, &NodeMap::default()),
        Ok(Message::SetInputTorque {
            node: n(0),
            torque_nm: -0.25
        })
    );
}

#[test]
fn rx_id_sets() {
    let map = NodeMap::default();
    assert_eq!(
        map.controller_rx_ids(),
        [
            0x001, 0x003, 0x009, 0x01C, 0x000, 0x014, 0x015, 0x017, 0x002, 0x007, 0x00B, 0x00E,
            0x018, 0x021, 0x023, 0x029, 0x03C, 0x020, 0x034, 0x035, 0x037, 0x022, 0x027, 0x02B,
            0x02E, 0x038, 0x100, 0x101
        ]
    );
    assert!(map.drives_rx_ids().contains(&0x02E));
    assert!(!map.drives_rx_ids().contains(&0x001));
    for request in [0x000, 0x014, 0x015, 0x017, 0x020, 0x034, 0x035, 0x037] {
        assert!(map.drives_rx_ids().contains(&request), "{request:#05x}");
    }
}

#[test]
fn telemetry_requests_and_answers() {
    let map = NodeMap::default();
    for (request, id) in [
        (Message::GetVersion { node: n(1) }, 0x020),
        (Message::GetIq { node: n(1) }, 0x034),
        (Message::GetTemperature { node: n(0) }, 0x015),
        (Message::GetBusVoltageCurrent { node: n(0) }, 0x017),
    ] {
        let f = request.encode();
        assert!(f.is_remote(), "{request:?}");
        assert_eq!(f.id(), CanId::Standard(id));
        assert_eq!(Message::decode(&f, &map), Ok(request));
    }
    let v = CanFrame::new_data(CanId::Standard(0x020), &[2, 4, 4, 58, 0, 6, 11, 0]).unwrap();
    assert_eq!(
        Message::decode(&v, &map),
        Ok(Message::Version {
            node: n(1),
            protocol: 2,
            hw: [4, 4, 58],
            fw: [0, 6, 11, 0]
        })
    );
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&24.5f32.to_le_bytes());
    d[4..].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_eq!(
        Message::decode(
            &CanFrame::new_data(CanId::Standard(0x017), &d).unwrap(),
            &map
        ),
        Err(DecodeError::NonFinite {
            field: "Bus_Current"
        })
    );
    assert_eq!(
        Message::decode(
            &CanFrame::new_data(CanId::Standard(0x015), &d[..6]).unwrap(),
            &map
        ),
        Err(DecodeError::WrongDlc {
            id: 0x015,
            expected: 8,
            got: 6
        })
    );
}
