//! Which drive node serves which wheel and which firmware generation it speaks: the part of the
//! codec the configuration checks before anything touches the bus.

use thiserror::Error;

use super::{cmd, IMU_PITCH_ID, IMU_YAW_ID, NODE_ID_MAX};

/// A CANSimple node id, 0..=63.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(pub(super) u8);

impl NodeId {
    /// A node id, `None` above 63.
    pub const fn new(id: u8) -> Option<Self> {
        if id <= NODE_ID_MAX {
            Some(NodeId(id))
        } else {
            None
        }
    }

    /// The raw value.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// The 11-bit CAN identifier of `cmd` on this node.
    pub const fn can_id(self, cmd: u8) -> u16 {
        ((self.0 as u16) << 5) | (cmd as u16 & 0x1F)
    }
}

/// Which wheel a drive node moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wheel {
    /// Wheel 1 of the model.
    Right,
    /// Wheel 2 of the model.
    Left,
}

/// ODrive firmware generation. CANSimple changed meaning and layout between them
/// (0.5.x: Get_Motor_Error at 0x03, heartbeat with error flags; 0.6.x: Get_Error at 0x03,
/// heartbeat with procedure result, Get_Torques at 0x1C where 0.5.x had Get_ADC_Voltage).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OdriveFirmware {
    /// Firmware 0.5.x (ODrive v3.x). Not supported.
    V0_5,
    /// Firmware 0.6.x (ODrive Pro, S1, Micro).
    V0_6,
}

/// Why a [`NodeMap`] was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CodecConfigError {
    /// Only 0.6.x is implemented; 0.5.x reuses command ids with other meanings.
    #[error("ODrive firmware {0:?} is not supported: only 0.6.x (V0_6) is implemented")]
    UnsupportedFirmware(OdriveFirmware),
    /// Node ids are 6 bits.
    #[error("ODrive node id {0} out of range (0..=63)")]
    NodeIdOutOfRange(u8),
    /// Both wheels on one node.
    #[error("right and left wheel share node id {0}")]
    DuplicateNode(u8),
    /// The node's 32 identifiers include an IMU frame identifier.
    #[error("node id {node} collides with IMU frame id {imu_id:#05x}")]
    CollidesWithImu {
        /// The offending node id.
        node: u8,
        /// The IMU identifier inside its range.
        imu_id: u16,
    },
}

/// Which drive node serves which wheel, and the firmware generation they speak.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeMap {
    right: NodeId,
    left: NodeId,
    firmware: OdriveFirmware,
}

impl Default for NodeMap {
    /// Right wheel on node 0, left wheel on node 1, firmware 0.6.x.
    fn default() -> Self {
        NodeMap {
            right: NodeId(0),
            left: NodeId(1),
            firmware: OdriveFirmware::V0_6,
        }
    }
}

impl NodeMap {
    /// Checks and builds a node map.
    pub fn new(right: u8, left: u8, firmware: OdriveFirmware) -> Result<Self, CodecConfigError> {
        if firmware != OdriveFirmware::V0_6 {
            return Err(CodecConfigError::UnsupportedFirmware(firmware));
        }
        let r = NodeId::new(right).ok_or(CodecConfigError::NodeIdOutOfRange(right))?;
        let l = NodeId::new(left).ok_or(CodecConfigError::NodeIdOutOfRange(left))?;
        if right == left {
            return Err(CodecConfigError::DuplicateNode(right));
        }
        for node in [r, l] {
            for imu_id in [IMU_PITCH_ID, IMU_YAW_ID] {
                if imu_id >> 5 == node.0 as u16 {
                    return Err(CodecConfigError::CollidesWithImu {
                        node: node.0,
                        imu_id,
                    });
                }
            }
        }
        Ok(NodeMap {
            right: r,
            left: l,
            firmware,
        })
    }

    /// The node of a wheel.
    pub const fn node(&self, wheel: Wheel) -> NodeId {
        match wheel {
            Wheel::Right => self.right,
            Wheel::Left => self.left,
        }
    }

    /// The wheel a node serves, if any.
    pub fn wheel(&self, node: NodeId) -> Option<Wheel> {
        if node == self.right {
            Some(Wheel::Right)
        } else if node == self.left {
            Some(Wheel::Left)
        } else {
            None
        }
    }

    /// The firmware generation.
    pub const fn firmware(&self) -> OdriveFirmware {
        self.firmware
    }

    /// The identifiers a node consumes when it is the controller, for kernel receive filters:
    /// drive status and IMU, and the commands to its drives, so that another controller's
    /// frames are heard (a SocketCAN socket never receives its own, an shm endpoint neither).
    pub fn controller_rx_ids(&self) -> [u16; 28] {
        let mut ids = [0u16; 28];
        let mut i = 0;
        for node in [self.right, self.left] {
            for c in [
                cmd::HEARTBEAT,
                cmd::GET_ERROR,
                cmd::GET_ENCODER_ESTIMATES,
                cmd::GET_TORQUES,
                cmd::GET_VERSION,
                cmd::GET_IQ,
                cmd::GET_TEMPERATURE,
                cmd::GET_BUS_VOLTAGE_CURRENT,
                cmd::ESTOP,
                cmd::SET_AXIS_STATE,
                cmd::SET_CONTROLLER_MODE,
                cmd::SET_INPUT_TORQUE,
                cmd::CLEAR_ERRORS,
            ] {
                ids[i] = node.can_id(c);
                i += 1;
            }
        }
        ids[26] = IMU_PITCH_ID;
        ids[27] = IMU_YAW_ID;
        ids
    }

    /// The identifiers a simulated drive pair consumes (commands and requests to both nodes).
    pub fn drives_rx_ids(&self) -> [u16; 24] {
        let mut ids = [0u16; 24];
        let mut i = 0;
        for node in [self.right, self.left] {
            for c in [
                cmd::ESTOP,
                cmd::GET_ERROR,
                cmd::SET_AXIS_STATE,
                cmd::GET_ENCODER_ESTIMATES,
                cmd::SET_CONTROLLER_MODE,
                cmd::SET_INPUT_TORQUE,
                cmd::CLEAR_ERRORS,
                cmd::GET_TORQUES,
                cmd::GET_VERSION,
                cmd::GET_IQ,
                cmd::GET_TEMPERATURE,
                cmd::GET_BUS_VOLTAGE_CURRENT,
            ] {
                ids[i] = node.can_id(c);
                i += 1;
            }
        }
        ids
    }
}
