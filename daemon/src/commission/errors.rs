//! The bits of `ODrive.Error` (firmware 0.6), the axis error a heartbeat carries, by their
//! names in ODrive's enumeration, so that a failed row says what the drive reports.

const NAMES: [(u32, &str); 22] = [
    (0x0000_0001, "INITIALIZING"),
    (0x0000_0002, "SYSTEM_LEVEL"),
    (0x0000_0004, "TIMING_ERROR"),
    (0x0000_0008, "MISSING_ESTIMATE"),
    (0x0000_0010, "BAD_CONFIG"),
    (0x0000_0020, "DRV_FAULT"),
    (0x0000_0040, "MISSING_INPUT"),
    (0x0000_0100, "DC_BUS_OVER_VOLTAGE"),
    (0x0000_0200, "DC_BUS_UNDER_VOLTAGE"),
    (0x0000_0400, "DC_BUS_OVER_CURRENT"),
    (0x0000_0800, "DC_BUS_OVER_REGEN_CURRENT"),
    (0x0000_1000, "CURRENT_LIMIT_VIOLATION"),
    (0x0000_2000, "MOTOR_OVER_TEMP"),
    (0x0000_4000, "INVERTER_OVER_TEMP"),
    (0x0000_8000, "VELOCITY_LIMIT_VIOLATION"),
    (0x0001_0000, "POSITION_LIMIT_VIOLATION"),
    (0x0100_0000, "WATCHDOG_TIMER_EXPIRED"),
    (0x0200_0000, "ESTOP_REQUESTED"),
    (0x0400_0000, "SPINOUT_DETECTED"),
    (0x0800_0000, "BRAKE_RESISTOR_DISARMED"),
    (0x1000_0000, "THERMISTOR_DISCONNECTED"),
    (0x4000_0000, "CALIBRATION_ERROR"),
];

/// The names of the bits set in `bits`, `|`-separated; a bit without a name as its hex value.
/// "none" for 0.
pub fn names(bits: u32) -> String {
    if bits == 0 {
        return "none".into();
    }
    let mut out: Vec<String> = Vec::new();
    for bit in (0..32).map(|i| 1u32 << i).filter(|b| bits & b != 0) {
        match NAMES.iter().find(|(b, _)| *b == bit) {
            Some((_, name)) => out.push((*name).into()),
            None => out.push(format!("{bit:#010x}")),
        }
    }
    out.join("|")
}

#[cfg(test)]
mod tests {
    use super::names;

    #[test]
    fn bits_are_named_in_order_and_unknown_ones_in_hex() {
        assert_eq!(names(0), "none");
        assert_eq!(names(0x0200_0000), "ESTOP_REQUESTED");
        assert_eq!(
            names(0x0100_0200 | 0x0080_0000),
            "DC_BUS_UNDER_VOLTAGE|0x00800000|WATCHDOG_TIMER_EXPIRED"
        );
    }
}
