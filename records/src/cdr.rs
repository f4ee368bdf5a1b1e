//! The compact form of every payload in a recording: ROS 2 CDR (plain CDR, little endian, with
//! its 4-byte encapsulation header) with a `ros2msg` schema, the encoding Foxglove, PlotJuggler
//! and python `mcap-ros2-support` decode without ROS installed.
//!
//! One list per payload (`cdr_struct!`) gives its fields in order; from it come the encoder,
//! the decoder (a struct literal, so a field added to the payload and not here fails to
//! compile) and the message definition, each field's type taken from the payload's own field
//! type ([`CdrField::msg_type`]). Encoding a sample into a reused buffer allocates nothing.

use ipc_types::text::FixedText;
use ipc_types::{
    DriveHealth, EventSample, FrameSample, HealthSample, LatencySummary, LoopStatsSample,
    ObserverSample, StateSample, TruthSample,
};
use thiserror::Error;

/// The encapsulation header of plain CDR, little endian (`CDR_LE`).
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The ROS 2 package the message definitions belong to.
pub const PACKAGE: &str = "balanced_msgs";

/// Why a CDR message does not decode.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    #[error("{len} bytes: too short for the 4-byte CDR encapsulation header")]
    NoHeader { len: usize },
    #[error("encapsulation {found:02X?} is not little-endian plain CDR (00 01 00 00)")]
    Encapsulation { found: [u8; 4] },
    #[error(
        "truncated at field `{field}`: {need} bytes needed at offset {at}, {len} in the message"
    )]
    Truncated {
        field: &'static str,
        need: usize,
        at: usize,
        len: usize,
    },
    #[error("field `{field}`: a string of {len} bytes, more than the {max} the payload holds")]
    TextTooLong {
        field: &'static str,
        len: usize,
        max: usize,
    },
    #[error("field `{field}`: a string without its terminating NUL, or not UTF-8")]
    BadText { field: &'static str },
    #[error("{extra} bytes after the last field (a message of another definition?)")]
    Trailing { extra: usize },
}

/// Writes CDR into a reused buffer; offsets (and so alignment) count from after the header.
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// Clears `buf` and writes the encapsulation header.
    pub fn begin(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&CDR_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let pad = (n - (self.buf.len() - CDR_LE.len()) % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    fn put(&mut self, bytes: &[u8]) {
        self.align(bytes.len().clamp(1, 8));
        self.buf.extend_from_slice(bytes);
    }
}

/// Reads CDR written by [`CdrWriter`] or any plain little-endian CDR writer.
pub struct CdrReader<'a> {
    data: &'a [u8],
    at: usize,
    /// The field being read, named in errors.
    pub field: &'static str,
}

impl<'a> CdrReader<'a> {
    /// Checks the header; the fields follow.
    pub fn new(message: &'a [u8]) -> Result<Self, CdrError> {
        let Some(header) = message.first_chunk::<4>() else {
            return Err(CdrError::NoHeader { len: message.len() });
        };
        if *header != CDR_LE {
            return Err(CdrError::Encapsulation { found: *header });
        }
        Ok(Self {
            data: &message[4..],
            at: 0,
            field: "",
        })
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], CdrError> {
        let start = self.at.div_ceil(align) * align;
        let end = start.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(CdrError::Truncated {
                field: self.field,
                need: n,
                at: start + 4,
                len: self.data.len() + 4,
            });
        };
        self.at = end;
        Ok(&self.data[start..end])
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let bytes = self.take(N, N.clamp(1, 8))?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// Ends the message: at most 3 bytes of padding may follow the last field.
    pub fn finish(self) -> Result<(), CdrError> {
        match self.data.len() - self.at {
            extra @ 4.. => Err(CdrError::Trailing { extra }),
            _ => Ok(()),
        }
    }
}

/// A value with a CDR form and a type name in a message definition.
pub trait CdrField: Sized {
    /// The type as a field of a message definition is written (`float64`, `uint8[8]`, …).
    fn msg_type() -> String;
    /// Message definitions this type needs besides its own field list: `(name, definition)`.
    fn dependencies(_out: &mut Vec<(String, String)>) {}
    fn write(&self, w: &mut CdrWriter<'_>);
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;
}

macro_rules! cdr_primitive {
    ($($t:ty => $name:literal),*) => {$(
        impl CdrField for $t {
            fn msg_type() -> String {
                $name.to_string()
            }
            fn write(&self, w: &mut CdrWriter<'_>) {
                w.put(&self.to_le_bytes());
            }
            fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                r.fixed().map(<$t>::from_le_bytes)
            }
        }
    )*};
}

cdr_primitive!(u8 => "uint8", u16 => "uint16", u32 => "uint32", u64 => "uint64",
    f32 => "float32", f64 => "float64");

impl<T: CdrField + Copy + Default, const N: usize> CdrField for [T; N] {
    fn msg_type() -> String {
        format!("{}[{N}]", T::msg_type())
    }
    fn dependencies(out: &mut Vec<(String, String)>) {
        T::dependencies(out)
    }
    fn write(&self, w: &mut CdrWriter<'_>) {
        for x in self {
            x.write(w);
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let mut items = [T::default(); N];
        for x in &mut items {
            *x = T::read(r)?;
        }
        Ok(items)
    }
}

/// A fixed text is a `string` (its text up to the first NUL).
impl<const N: usize> CdrField for FixedText<N> {
    fn msg_type() -> String {
        "string".to_string()
    }
    fn write(&self, w: &mut CdrWriter<'_>) {
        let text = self.as_str().as_bytes();
        // With its NUL; a FixedText is far shorter than 4 GiB.
        w.put(&(text.len() as u32 + 1).to_le_bytes());
        w.buf.extend_from_slice(text);
        w.buf.push(0);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let field = r.field;
        let len = u32::read(r)? as usize;
        let bytes = r.take(len, 1)?;
        let text = match bytes.split_last() {
            Some((0, text)) => {
                std::str::from_utf8(text).map_err(|_| CdrError::BadText { field })?
            }
            _ => return Err(CdrError::BadText { field }),
        };
        if text.len() > N {
            return Err(CdrError::TextTooLong {
                field,
                len: text.len(),
                max: N,
            });
        }
        Ok(FixedText::new(text))
    }
}

/// A payload recorded as a CDR message of its own type `balanced_msgs/msg/NAME`.
pub trait CdrMessage: CdrField {
    /// The type's short name (`StateSample`).
    const NAME: &'static str;

    /// The MCAP schema name, `balanced_msgs/msg/NAME`.
    fn schema_name() -> String {
        format!("{PACKAGE}/msg/{}", Self::NAME)
    }

    /// The complete `ros2msg` schema: the type's fields, then each type it uses after a line
    /// of `=` and `MSG: balanced_msgs/NAME`, as `ros2 bag` writes them.
    fn schema() -> String {
        let mut deps = Vec::new();
        Self::dependencies(&mut deps);
        // The type's own definition is the last one its dependencies list.
        let (_, own) = deps.pop().unwrap_or_default();
        let mut text = own;
        for (name, definition) in deps {
            text.push_str(&"=".repeat(80));
            text.push_str(&format!("\nMSG: {PACKAGE}/{name}\n"));
            text.push_str(&definition);
        }
        text
    }

    /// The message of `self`, into `buf` (cleared first).
    fn to_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::begin(buf);
        self.write(&mut w);
    }

    /// Decodes one whole message.
    fn from_cdr(message: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(message)?;
        let value = Self::read(&mut r)?;
        r.finish()?;
        Ok(value)
    }
}

/// A batch of one payload's samples in one message, `balanced_msgs/msg/NAMEBatch` (`NAME[]
/// samples`): what a channel carries when one message per sample would cost more in MCAP
/// framing and index than the sample itself (the bus frames, a handful per period).
pub fn batch_schema_name<T: CdrMessage>() -> String {
    format!("{PACKAGE}/msg/{}Batch", T::NAME)
}

/// The `ros2msg` schema of [`batch_schema_name`]: the sequence, then the sample's definitions.
pub fn batch_schema<T: CdrMessage>() -> String {
    format!(
        "{}[] samples\n{}\nMSG: {PACKAGE}/{}\n{}",
        T::NAME,
        "=".repeat(80),
        T::NAME,
        T::schema()
    )
}

/// The batch message of `samples`, into `buf` (cleared first).
pub fn batch_to_cdr<T: CdrMessage>(samples: &[T], buf: &mut Vec<u8>) {
    let mut w = CdrWriter::begin(buf);
    // A batch is one period's frames, far fewer than 2^32.
    (samples.len() as u32).write(&mut w);
    for sample in samples {
        sample.write(&mut w);
    }
}

/// Decodes one whole batch message, appending its samples to `out`.
pub fn batch_from_cdr<T: CdrMessage>(message: &[u8], out: &mut Vec<T>) -> Result<(), CdrError> {
    let mut r = CdrReader::new(message)?;
    r.field = "samples";
    let count = u32::read(&mut r)? as usize;
    // Every sample takes at least a byte: a count beyond the message is a damaged one, refused
    // before anything is reserved for it.
    if count > r.data.len() - r.at {
        return Err(CdrError::Truncated {
            field: "samples",
            need: count,
            at: r.at + 4,
            len: r.data.len() + 4,
        });
    }
    out.reserve(count);
    for _ in 0..count {
        out.push(T::read(&mut r)?);
    }
    r.finish()
}

/// The type of a field, from a value of it.
fn msg_type_of<T: CdrField>(_: &T) -> String {
    T::msg_type()
}

/// Deps of a field's type, from a value of it.
fn dependencies_of<T: CdrField>(_: &T, out: &mut Vec<(String, String)>) {
    T::dependencies(out)
}

/// Gives a `#[repr(C)]` payload its CDR form: its fields in order (all of them, or the decoder's
/// struct literal does not compile), then after `zero` the reserved ones, neither written nor
/// read. Nested structs list their definitions among their users' dependencies.
macro_rules! cdr_struct {
    ($t:ty, $name:literal, { $($f:ident),* $(,)? } $(zero { $($z:ident),* })?) => {
        impl CdrField for $t {
            fn msg_type() -> String {
                $name.to_string()
            }
            fn dependencies(out: &mut Vec<(String, String)>) {
                let sample = <$t>::default();
                let mut own = String::new();
                $(
                    dependencies_of(&sample.$f, out);
                    own.push_str(&format!("{} {}\n", msg_type_of(&sample.$f), stringify!($f)));
                )*
                if !out.iter().any(|(n, _)| n == $name) {
                    out.push(($name.to_string(), own));
                }
            }
            fn write(&self, w: &mut CdrWriter<'_>) {
                $( self.$f.write(w); )*
            }
            fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                Ok(Self {
                    $( $f: { r.field = stringify!($f); CdrField::read(r)? }, )*
                    $($( $z: Default::default(), )*)?
                })
            }
        }
    };
}

macro_rules! cdr_message {
    ($t:ty, $name:literal, $($rest:tt)*) => {
        cdr_struct!($t, $name, $($rest)*);
        impl CdrMessage for $t {
            const NAME: &'static str = $name;
        }
    };
}

cdr_message!(StateSample, "StateSample", {
    seq, t_ns, mode, cause, saturated, input, bus_off, lease, bus_errors, t_ref,
    x_world, y_world, delta, v, theta, theta_dot, omega,
    x_ref, y_ref, delta_ref, v_ref, omega_ref, x_e, y_e, delta_e,
    v_c, omega_c, vc_dot, omega_c_dot, sigma, s, c_theta, c_delta, tau_right, tau_left,
    wake_latency_ns, compute_ns, sense_to_act_ns, missed_periods,
    input_v, input_omega, lease_age_us, lease_ms,
});
cdr_message!(ObserverSample, "ObserverSample", { seq, t_ns, d_hat, d_dot_hat });
cdr_struct!(LatencySummary, "LatencySummary", { count, min_ns, mean_ns, max_ns, histogram });
cdr_message!(LoopStatsSample, "LoopStatsSample", {
    seq, t_ns, period_ns, cycles, overruns, wakeup, compute, sense_to_act,
    frames_in, frames_out, bus_errors, drops, enobufs, decode_errors, stale_events,
});
cdr_message!(EventSample, "EventSample", { seq, t_ns, from, to, cause, detail } zero { reserved });
cdr_message!(TruthSample, "TruthSample", {
    seq, t_ns, t_sim, x, v, theta, theta_dot, delta, omega, x_world, y_world, d,
    tau_right, tau_left,
});
cdr_struct!(DriveHealth, "DriveHealth", {
    bus_voltage_v, bus_current_a, fet_temp_c, motor_temp_c, iq_setpoint_a, iq_measured_a,
    torque_target_nm, torque_estimate_nm, torque_command_nm, derate, oldest_ms, fw,
});
cdr_message!(HealthSample, "HealthSample", {
    seq, t_ns, drives, battery_v, battery_current_a, soc, battery_level, thermal_level, level,
} zero { reserved });
cdr_message!(FrameSample, "FrameSample", {
    seq, t_ns, period, id, direction, extended, rtr, dlc, data,
});
