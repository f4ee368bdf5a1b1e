//! What passes and what line to change: pure functions from what was measured
//! ([`Findings`]) and what the configuration says ([`Expected`]) to the table's rows. Nothing
//! here touches the bus or the clock.

use super::errors;
use super::table::{Row, Table};

/// What the configuration expects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expected {
    /// `drives.heartbeat_timeout_ms`.
    pub heartbeat_timeout_ms: f64,
    /// `drives.right_direction`, `drives.left_direction` (±1).
    pub directions: [i8; 2],
    /// `drives.gear_ratio`.
    pub gear_ratio: f64,
    /// `imu.pitch_sign`.
    pub pitch_sign: i8,
    /// `robot.jr`, kg·m².
    pub jr: f64,
    pub commission: settings::daemon::CommissionConfig,
}

/// One drive's heartbeats over the listening window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeartbeatFigures {
    pub count: usize,
    pub window_s: f64,
    /// The longest time without a heartbeat, the window's edges included, s.
    pub max_gap_s: f64,
    /// Every axis error bit reported in the window.
    pub errors: u32,
}

/// Get_Version's answer: firmware major, minor, revision, unreleased flag.
pub type Firmware = [u8; 4];

/// Mean, standard deviation and count of a series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    pub n: usize,
    pub mean: f64,
    pub std: f64,
}

impl Stats {
    /// `None` for an empty series.
    pub fn of(xs: &[f64]) -> Option<Self> {
        if xs.is_empty() {
            return None;
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        Some(Self {
            n: xs.len(),
            mean,
            std: var.sqrt(),
        })
    }
}

/// The IMU over the listening window, in the model's axes (the configured mounting applied).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuFigures {
    pub window_s: f64,
    pub pitch_frames: usize,
    pub yaw_frames: usize,
    pub pitch: Option<Stats>,
    pub pitch_rate: Option<Stats>,
    pub yaw_rate: Option<Stats>,
}

/// A wheel turned by hand.
#[derive(Debug, Clone, PartialEq)]
pub enum Hand {
    /// The encoder moved past the threshold: the whole turn, rad at the wheel, forward positive
    /// as the configuration converts it.
    Moved { rad: f64 },
    /// Within the timeout it moved only this much.
    NotConfirmed { rad: f64 },
    /// Not asked, and why.
    Skipped(String),
}

/// A wheel driven by a torque pulse.
#[derive(Debug, Clone, PartialEq)]
pub enum Pulse {
    /// The pulse ran: the initial acceleration fitted to the encoder's velocity, rad/s² at the
    /// wheel as the configuration converts it (forward positive), for a forward torque.
    Ran { accel_rad_s2: f64, samples: usize },
    /// The axis could not be armed, faulted during the pulse, or sent no encoder estimate.
    Failed(String),
    /// Not driven, and why.
    Skipped(String),
}

/// Everything measured; `None` where the check did not run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Findings {
    pub heartbeats: [Option<HeartbeatFigures>; 2],
    /// `Some(None)`: asked, no answer.
    pub firmware: [Option<Option<Firmware>>; 2],
    pub imu: Option<ImuFigures>,
    /// Encoder estimates in the listening window (no row of their own: a drive without them
    /// is not given a torque pulse).
    pub encoders: [Option<usize>; 2],
    pub hand: [Option<Hand>; 2],
    pub pulse: [Option<Pulse>; 2],
}

/// "right" for wheel 0, "left" for wheel 1.
pub fn side(i: usize) -> &'static str {
    ["right", "left"][i]
}

const NOT_RUN: &str = "did not finish: interrupted or stopped";

/// The whole table, a row for every check whether it ran or not.
pub fn table(f: &Findings, e: &Expected) -> Table {
    let mut rows = Vec::new();
    for i in 0..2 {
        rows.push(heartbeat(i, f.heartbeats[i].as_ref(), e));
        rows.push(firmware(i, f.firmware[i]));
        rows.push(axis_errors(i, f.heartbeats[i].as_ref()));
    }
    rows.extend(imu(f.imu.as_ref(), e));
    for i in 0..2 {
        rows.push(hand(i, f.hand[i].as_ref(), e));
    }
    for i in 0..2 {
        rows.extend(pulse(i, f.pulse[i].as_ref(), e));
    }
    Table { rows }
}

/// A heartbeat at least every half `drives.heartbeat_timeout_ms`: one lost heartbeat never
/// faults the daemon (ODrive sends one every 100 ms by default, the shipped timeout is 300 ms).
pub fn heartbeat(i: usize, f: Option<&HeartbeatFigures>, e: &Expected) -> Row {
    let check = format!("{} drive: heartbeat", side(i));
    let limit_ms = e.heartbeat_timeout_ms / 2.0;
    let expected = format!(
        "≥ {:.1} Hz, gaps ≤ {limit_ms:.0} ms (drives.heartbeat_timeout_ms / 2)",
        2e3 / e.heartbeat_timeout_ms
    );
    let Some(f) = f else {
        return Row::not_checked(check, expected, NOT_RUN);
    };
    let measured = format!(
        "{:.1} Hz, gaps ≤ {:.0} ms",
        f.count as f64 / f.window_s,
        f.max_gap_s * 1e3
    );
    if f.count == 0 {
        return Row::fail(
            check,
            "no heartbeat".into(),
            expected,
            format!(
                "drives.{}_node (is the drive powered, on the bus, at this node id?)",
                side(i)
            ),
        );
    }
    Row::judged(
        check,
        f.max_gap_s * 1e3 <= limit_ms,
        measured,
        expected,
        "the drive's axis0.config.can.heartbeat_msg_rate_ms, or drives.heartbeat_timeout_ms",
    )
}

/// Get_Version answered with firmware 0.6.x.
pub fn firmware(i: usize, answer: Option<Option<Firmware>>) -> Row {
    let check = format!("{} drive: firmware (Get_Version)", side(i));
    let expected = "0.6.x".to_string();
    match answer {
        None => Row::not_checked(check, expected, NOT_RUN),
        Some(None) => Row::fail(
            check,
            "no answer".into(),
            expected,
            "drives.firmware = \"0.6\" needs a drive on firmware 0.6.x (0.5.x does not answer)",
        ),
        Some(Some(fw)) => {
            let measured = format!(
                "{}.{}.{}{}",
                fw[0],
                fw[1],
                fw[2],
                if fw[3] != 0 { " (unreleased)" } else { "" }
            );
            Row::judged(
                check,
                fw[0] == 0 && fw[1] == 6,
                measured,
                expected,
                "update the drive to firmware 0.6.x (drives.firmware = \"0.6\")",
            )
        }
    }
}

/// No axis error bit in any heartbeat of the window.
pub fn axis_errors(i: usize, f: Option<&HeartbeatFigures>) -> Row {
    let check = format!("{} drive: axis errors", side(i));
    let expected = "none".to_string();
    match f {
        None => Row::not_checked(check, expected, NOT_RUN),
        Some(f) if f.count == 0 => Row::not_checked(check, expected, "no heartbeat to read"),
        Some(f) => Row::judged(
            check,
            f.errors == 0,
            errors::names(f.errors),
            expected,
            "clear the cause on the drive (odrivetool: dump_errors), then commission again",
        ),
    }
}

/// Frame rates, the pitch on the stand and the rates at rest.
pub fn imu(f: Option<&ImuFigures>, e: &Expected) -> Vec<Row> {
    let c = &e.commission;
    let rate_expected = format!(
        "{} Hz ± {:.0} % (commission.imu_rate_hz)",
        c.imu_rate_hz,
        c.imu_rate_tolerance * 100.0
    );
    let pitch_expected = format!(
        "{:.3} ± {:.3} rad (commission.stand_pitch_rad)",
        c.stand_pitch_rad, c.stand_pitch_tolerance_rad
    );
    let rate_rest_expected = format!("|bias| ≤ {} rad/s", c.rest_rate_tolerance_rad_s);
    let checks = [
        "IMU frames 0x100 (pitch)",
        "IMU frames 0x101 (yaw)",
        "IMU pitch at rest",
        "IMU pitch rate at rest",
        "IMU yaw rate at rest",
    ];
    let Some(f) = f else {
        return checks
            .iter()
            .zip([
                &rate_expected,
                &rate_expected,
                &pitch_expected,
                &rate_rest_expected,
                &rate_rest_expected,
            ])
            .map(|(check, expected)| Row::not_checked(*check, expected.clone(), NOT_RUN))
            .collect();
    };
    let rate = |check: &str, frames: usize| {
        let hz = frames as f64 / f.window_s;
        let ok = (hz - c.imu_rate_hz).abs() <= c.imu_rate_tolerance * c.imu_rate_hz;
        let change = if frames == 0 {
            "none received: the IMU's power and wiring, and its CAN ids".to_string()
        } else {
            format!("commission.imu_rate_hz = {hz:.0} (or the IMU's output rate)")
        };
        Row::judged(
            check,
            ok,
            format!("{hz:.1} Hz"),
            rate_expected.clone(),
            change,
        )
    };
    let no_frames = |check: &str, expected: &str| {
        Row::fail(
            check,
            "no frames".into(),
            expected.to_string(),
            "none received: the IMU's power and wiring, and its CAN ids",
        )
    };
    let pitch = match f.pitch {
        None => no_frames(checks[2], &pitch_expected),
        Some(s) => {
            let measured = format!("{:.4} rad (mean; std {:.4})", s.mean, s.std);
            let ok = (s.mean - c.stand_pitch_rad).abs() <= c.stand_pitch_tolerance_rad;
            let flipped = s.mean * c.stand_pitch_rad < 0.0;
            let change = if flipped {
                format!("imu.pitch_sign = {} (the IMU is flipped)", -e.pitch_sign)
            } else {
                format!(
                    "commission.stand_pitch_rad = {:.3}, if the stand holds the body there",
                    s.mean
                )
            };
            Row::judged(checks[2], ok && !flipped, measured, pitch_expected, change)
        }
    };
    let rest = |check: &str, s: Option<Stats>| match s {
        None => no_frames(check, &rate_rest_expected),
        Some(s) => Row::judged(
            check,
            s.mean.abs() <= c.rest_rate_tolerance_rad_s,
            format!("bias {:.4} rad/s, std {:.4}", s.mean, s.std),
            rate_rest_expected.clone(),
            "the IMU's gyro calibration (the body must not move on its stand)",
        ),
    };
    vec![
        rate(checks[0], f.pitch_frames),
        rate(checks[1], f.yaw_frames),
        pitch,
        rest(checks[3], f.pitch_rate),
        rest(checks[4], f.yaw_rate),
    ]
}

/// A turn forward by hand reads forward.
pub fn hand(i: usize, h: Option<&Hand>, e: &Expected) -> Row {
    let check = format!("{} wheel direction (turned by hand)", side(i));
    let c = &e.commission;
    let expected = format!("forward, > +{} rad", c.hand_min_rad);
    let key = format!("drives.{}_direction", side(i));
    match h {
        None => Row::not_checked(check, expected, NOT_RUN),
        Some(Hand::Skipped(why)) => Row::not_checked(check, expected, why.clone()),
        Some(Hand::NotConfirmed { rad }) => Row::fail(
            check,
            format!("{rad:+.3} rad in {} s", c.hand_timeout_s),
            expected,
            "not confirmed: turn the wheel forward when asked (or is its encoder connected?)",
        ),
        Some(Hand::Moved { rad }) => Row::judged(
            check,
            *rad > 0.0,
            format!("{rad:+.3} rad"),
            expected,
            format!("{key} = {}", -e.directions[i]),
        ),
    }
}

/// The pulse's sign and its scale against τ/Jr.
pub fn pulse(i: usize, p: Option<&Pulse>, e: &Expected) -> [Row; 2] {
    let c = &e.commission;
    let sign_check = format!("{} wheel torque pulse: sign", side(i));
    let scale_check = format!("{} wheel torque pulse: τ/Jr", side(i));
    let sign_expected = format!("forward, as the +{} N·m commanded", c.pulse_torque_nm);
    let ideal = c.pulse_torque_nm / e.jr;
    let scale_expected = format!(
        "{ideal:.1} rad/s² ×÷ {} (commission.pulse_torque_nm / robot.jr)",
        c.jr_tolerance
    );
    let (accel, samples) = match p {
        None => {
            return [
                Row::not_checked(sign_check, sign_expected, NOT_RUN),
                Row::not_checked(scale_check, scale_expected, NOT_RUN),
            ]
        }
        Some(Pulse::Skipped(why)) => {
            return [
                Row::not_checked(sign_check, sign_expected, why.clone()),
                Row::not_checked(scale_check, scale_expected, why.clone()),
            ]
        }
        Some(Pulse::Failed(why)) => {
            return [
                Row::fail(sign_check, why.clone(), sign_expected, why.clone()),
                Row::not_checked(scale_check, scale_expected, "the pulse failed"),
            ]
        }
        Some(Pulse::Ran {
            accel_rad_s2,
            samples,
        }) => (*accel_rad_s2, *samples),
    };
    let ratio = accel.abs() / ideal;
    let moved = ratio >= 1.0 / (10.0 * c.jr_tolerance);
    let sign = Row::judged(
        sign_check,
        moved && accel > 0.0,
        format!(
            "{} ({accel:+.1} rad/s²)",
            if !moved {
                "did not turn"
            } else if accel > 0.0 {
                "forward"
            } else {
                "backward"
            }
        ),
        sign_expected,
        if moved {
            "the drive's motor or encoder direction (odrivetool: recalibrate the axis); \
             drives.*_direction flips both the torque and the encoder, so it cannot fix this"
        } else {
            "the motor does not turn: its phases, the drive's current limit"
        },
    );
    let implied_jr = c.pulse_torque_nm / accel.abs();
    let ok = ratio >= 1.0 / c.jr_tolerance && ratio <= c.jr_tolerance;
    let scale = Row::judged(
        scale_check,
        ok && samples >= 3,
        format!(
            "{:.1} rad/s² ({samples} samples): implied Jr {implied_jr:.5} kg·m²",
            accel.abs()
        ),
        scale_expected,
        format!(
            "drives.gear_ratio = {:.2} (if robot.jr is right), or robot.jr = {implied_jr:.5}",
            e.gear_ratio * ratio.sqrt()
        ),
    );
    [sign, scale]
}

/// Least-squares slope of `ys` over `ts`; `None` below three points or with no spread in t.
pub fn slope(ts: &[f64], ys: &[f64]) -> Option<f64> {
    let n = ts.len().min(ys.len());
    if n < 3 {
        return None;
    }
    let (ts, ys) = (&ts[..n], &ys[..n]);
    let tm = ts.iter().sum::<f64>() / n as f64;
    let ym = ys.iter().sum::<f64>() / n as f64;
    let sxx: f64 = ts.iter().map(|t| (t - tm) * (t - tm)).sum();
    let sxy: f64 = ts.iter().zip(ys).map(|(t, y)| (t - tm) * (y - ym)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The longest gap between `times` (s, ascending) in the window [0, `window_s`], its edges
/// included.
pub fn max_gap(times: &[f64], window_s: f64) -> f64 {
    let mut last = 0.0;
    let mut gap: f64 = 0.0;
    for &t in times {
        gap = gap.max(t - last);
        last = t;
    }
    gap.max(window_s - last)
}
