//! The bus frames in their other shapes: the JSON record of a [`FrameSample`] (MCAP, Foxglove)
//! and the `candump -L` line that can-utils' `canplayer` and cantools read.

use ipc_types::{FrameDirection, FrameSample};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// `FrameSample` as JSON: one CAN frame the control loop received or sent.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.FrameSample.v1")]
pub struct FrameRecord {
    /// Frame counter since the daemon started, received and sent together (a gap is a loss)
    pub seq: u64,
    /// CLOCK_MONOTONIC when the frame was taken off the bus or written to it, ns
    pub t_ns: u64,
    /// Control period the frame belongs to (the state sample's seq)
    pub period: u64,
    /// Direction code (0 received, 1 sent)
    pub direction: u8,
    /// Direction name (Rx, Tx)
    pub direction_name: String,
    /// Identifier, without format flags
    pub id: u32,
    /// Identifier in hex as candump writes it: 3 digits, 8 for a 29-bit identifier
    pub id_hex: String,
    /// 29-bit identifier
    pub extended: bool,
    /// Remote (RTR) frame
    pub rtr: bool,
    /// Data length code (for RTR frames: the requested length)
    #[schemars(range(max = 8))]
    pub dlc: u8,
    /// Payload bytes (empty for RTR frames)
    #[schemars(length(max = 8))]
    pub data: Vec<u8>,
    /// Payload in hex, two upper-case digits a byte
    pub data_hex: String,
}

fn id_hex(id: u32, extended: bool) -> String {
    if extended {
        format!("{id:08X}")
    } else {
        format!("{id:03X}")
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

impl From<&FrameSample> for FrameRecord {
    fn from(f: &FrameSample) -> Self {
        let rtr = f.rtr != 0;
        let extended = f.extended != 0;
        let len = if rtr { 0 } else { usize::from(f.dlc.min(8)) };
        let data = f.data[..len].to_vec();
        Self {
            seq: f.seq,
            t_ns: f.t_ns,
            period: f.period,
            direction: f.direction,
            direction_name: FrameDirection::try_from(f.direction)
                .map_or_else(|e| format!("unknown({})", e.code), |d| d.name().to_string()),
            id: f.id,
            id_hex: id_hex(f.id, extended),
            extended,
            rtr,
            dlc: f.dlc,
            data_hex: hex(&data),
            data,
        }
    }
}

/// A recorded frame read back into its payload.
impl From<&FrameRecord> for FrameSample {
    fn from(r: &FrameRecord) -> Self {
        let mut data = [0u8; 8];
        let len = r.data.len().min(8);
        data[..len].copy_from_slice(&r.data[..len]);
        Self {
            seq: r.seq,
            t_ns: r.t_ns,
            period: r.period,
            id: r.id,
            direction: r.direction,
            extended: u8::from(r.extended),
            rtr: u8::from(r.rtr),
            dlc: r.dlc,
            data,
        }
    }
}

impl FrameRecord {
    /// The frame as a `candump -L` line (no newline): `(SECONDS.MICROS) IFACE ID#DATA`, the
    /// time being `t_ns` (CLOCK_MONOTONIC); an RTR frame is `ID#R`, followed by its DLC when
    /// it is not 0, as current can-utils write it.
    pub fn candump_line(&self, iface: &str) -> String {
        let secs = self.t_ns / 1_000_000_000;
        let micros = (self.t_ns % 1_000_000_000) / 1_000;
        let id = id_hex(self.id, self.extended);
        let body = match (self.rtr, self.dlc) {
            (true, 0) => "R".to_string(),
            (true, dlc) => format!("R{dlc}"),
            (false, _) => hex(&self.data),
        };
        format!("({secs:010}.{micros:06}) {iface} {id}#{body}")
    }
}

/// One line of a `candump -L` log, read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CandumpLine {
    /// The time, µs.
    pub t_us: u64,
    pub iface: String,
    pub id: u32,
    pub extended: bool,
    pub rtr: bool,
    /// For RTR frames, the DLC given (0 when none).
    pub dlc: u8,
    pub data: Vec<u8>,
}

/// Why a line is not a classic-CAN `candump -L` line.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("not a candump -L line ({why}): {line:?}")]
pub struct CandumpError {
    pub why: &'static str,
    pub line: String,
}

impl std::str::FromStr for CandumpLine {
    type Err = CandumpError;

    fn from_str(line: &str) -> Result<Self, CandumpError> {
        let err = |why| CandumpError {
            why,
            line: line.to_string(),
        };
        let mut parts = line.split(' ');
        let (Some(time), Some(iface), Some(frame), None) =
            (parts.next(), parts.next(), parts.next(), parts.next())
        else {
            return Err(err("three fields"));
        };
        let time = time
            .strip_prefix('(')
            .and_then(|t| t.strip_suffix(')'))
            .ok_or_else(|| err("time in parentheses"))?;
        let (secs, micros) = time.split_once('.').ok_or_else(|| err("SECONDS.MICROS"))?;
        if micros.len() != 6 {
            return Err(err("six digits of microseconds"));
        }
        let secs: u64 = secs.parse().map_err(|_| err("seconds"))?;
        let micros: u64 = micros.parse().map_err(|_| err("microseconds"))?;
        let (id, body) = frame.split_once('#').ok_or_else(|| err("ID#DATA"))?;
        let extended = match id.len() {
            3 => false,
            8 => true,
            _ => return Err(err("3 or 8 hex digits of identifier")),
        };
        let id = u32::from_str_radix(id, 16).map_err(|_| err("hex identifier"))?;
        let (rtr, dlc, data) = if let Some(dlc) = body.strip_prefix('R') {
            let dlc = match dlc {
                "" => 0,
                d => d.parse().map_err(|_| err("RTR length"))?,
            };
            (true, dlc, Vec::new())
        } else {
            if body.len() % 2 != 0 || body.len() > 16 {
                return Err(err("0 to 8 bytes of hex data"));
            }
            let data = (0..body.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&body[i..i + 2], 16))
                .collect::<Result<Vec<u8>, _>>()
                .map_err(|_| err("hex data"))?;
            (false, data.len() as u8, data)
        };
        Ok(Self {
            t_us: secs * 1_000_000 + micros,
            iface: iface.to_string(),
            id,
            extended,
            rtr,
            dlc,
            data,
        })
    }
}
