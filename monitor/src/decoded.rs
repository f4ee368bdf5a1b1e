//! The bus frames decoded for reading, on a channel of their own beside the raw frames: each
//! frame as `deploy/can/balanced.dbc` names it, with its signals in physical units, so that
//! Foxglove plots `/P/frames/decoded.signals.Input_Torque` (filtered by `message` and `node`)
//! without a DBC of its own.

use std::collections::BTreeMap;

use drivers::{frame_of, Message};
use ipc_types::FrameSample;
use records::FrameRecord;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The channel's topic below the prefix (`/P/frames/decoded`).
pub const DECODED_SERVICE: &str = "frames/decoded";
/// Its schema name.
pub const DECODED_SCHEMA: &str = "balanced.DecodedFrame.v1";

/// One bus frame, decoded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.DecodedFrame.v1")]
pub struct DecodedFrameRecord {
    /// Frame counter (the raw frame's seq)
    pub seq: u64,
    /// CLOCK_MONOTONIC when the frame was taken off the bus or written, ns
    pub t_ns: u64,
    /// Control period the frame belongs to
    pub period: u64,
    /// Rx (taken off the bus) or Tx (written)
    pub direction: String,
    /// Identifier in hex
    pub id_hex: String,
    /// Drive node id (none for the IMU's frames)
    pub node: Option<u8>,
    /// Message name as in the DBC, without its Right_/Left_ prefix (e.g. Set_Input_Torque,
    /// Heartbeat, IMU_Pitch); "unknown" when the frame does not decode
    pub message: String,
    /// Remote (RTR) request
    pub request: bool,
    /// Signals by DBC name, in the drive's and the IMU's units (motor turns, Nm, rad)
    pub signals: BTreeMap<String, f64>,
    /// Why the frame did not decode, when it did not
    pub error: Option<String>,
}

impl From<&FrameSample> for DecodedFrameRecord {
    fn from(f: &FrameSample) -> Self {
        // The raw frame's record names the direction and writes the id as candump does.
        let raw = FrameRecord::from(f);
        let decoded = frame_of(f)
            .map_err(|e| e.to_string())
            .and_then(|frame| Message::decode_any_node(&frame).map_err(|e| e.to_string()));
        let (node, message, signals, error) = match decoded {
            Ok(m) => (
                m.node().map(|n| n.get()),
                m.dbc_name().to_string(),
                m.signals()
                    .as_slice()
                    .iter()
                    .map(|&(name, value)| (name.to_string(), value))
                    .collect(),
                None,
            ),
            Err(e) => (None, "unknown".to_string(), BTreeMap::new(), Some(e)),
        };
        Self {
            seq: f.seq,
            t_ns: f.t_ns,
            period: f.period,
            direction: raw.direction_name,
            id_hex: raw.id_hex,
            node,
            message,
            request: f.rtr != 0,
            signals,
            error,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use drivers::{frame_sample, CanFrame, CanId, NodeId};
    use ipc_types::FrameDirection;

    fn sample(frame: &CanFrame, direction: FrameDirection) -> FrameSample {
        frame_sample(3, 1_000, 2, direction, frame)
    }

    #[test]
    fn a_torque_command_is_named_with_its_signal() {
        let m = Message::SetInputTorque {
            node: NodeId::new(1).unwrap(),
            torque_nm: -0.25,
        };
        let r = DecodedFrameRecord::from(&sample(&m.encode(), FrameDirection::Tx));
        assert_eq!(
            (r.message.as_str(), r.node, r.id_hex.as_str()),
            ("Set_Input_Torque", Some(1), "02E")
        );
        assert_eq!(r.signals.get("Input_Torque"), Some(&-0.25));
        assert_eq!((r.direction.as_str(), r.error), ("Tx", None));
    }

    #[test]
    fn a_drive_on_another_node_and_the_imu_decode_too() {
        let m = Message::EncoderEstimates {
            node: NodeId::new(5).unwrap(),
            pos_turns: 1.5,
            vel_turns_s: -2.0,
        };
        let r = DecodedFrameRecord::from(&sample(&m.encode(), FrameDirection::Rx));
        assert_eq!(
            (r.message.as_str(), r.node),
            ("Get_Encoder_Estimates", Some(5))
        );
        assert_eq!(r.signals.get("Vel_Estimate"), Some(&-2.0));
        let imu = Message::ImuPitch {
            pitch_rad: 0.125,
            pitch_rate_rad_s: 0.5,
        };
        let r = DecodedFrameRecord::from(&sample(&imu.encode(), FrameDirection::Rx));
        assert_eq!((r.message.as_str(), r.node), ("IMU_Pitch", None));
        assert_eq!(r.signals.get("Pitch"), Some(&0.125));
    }

    #[test]
    fn a_frame_that_does_not_decode_says_why() {
        let frame = CanFrame::new_data(CanId::Extended(0x1234_5678), &[1, 2]).unwrap();
        let r = DecodedFrameRecord::from(&sample(&frame, FrameDirection::Rx));
        assert_eq!(
            (r.message.as_str(), r.id_hex.as_str()),
            ("unknown", "12345678")
        );
        assert!(
            r.error
                .as_deref()
                .is_some_and(|e| e.contains("unknown CAN id")),
            "{r:?}"
        );
        assert!(r.signals.is_empty());
    }
}
