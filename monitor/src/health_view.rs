//! The health block of `balanced-monitor`'s text view: the levels, the battery, and one line
//! per drive.

use std::fmt::Write as _;

use records::{DriveHealthRecord, HealthRecord};

/// A measured value, or a dash while the drive's telemetry has not all arrived (it reads 0
/// then, which would pass for a measurement).
fn measured(d: &DriveHealthRecord, v: f32, width: usize, decimals: usize) -> String {
    if d.telemetry_known() {
        format!("{v:>width$.decimals$}")
    } else {
        format!("{:>width$}", "—")
    }
}

fn drive_line(out: &mut String, label: &str, d: &DriveHealthRecord) {
    let age = if d.telemetry_known() {
        format!("{} ms", d.oldest_ms)
    } else {
        "never".to_string()
    };
    let _ = write!(
        out,
        "{label:<10} FET {} °C  motor {} °C  derate {:>3.0} %  τ cmd {:>7.3} est {} N·m  telemetry {age}",
        measured(d, d.fet_temp_c, 5, 1),
        measured(d, d.motor_temp_c, 5, 1),
        d.derate * 100.0,
        d.torque_command_nm,
        measured(d, d.torque_estimate_nm, 7, 3),
    );
    if let Some(fw) = d.firmware() {
        let _ = write!(out, "  fw {fw}");
    }
    let _ = writeln!(out);
}

/// Appends the health lines of `h` (received `age_ms` ago) to `out`.
pub fn render_health(out: &mut String, h: &HealthRecord, age_ms: Option<f64>) {
    let _ = writeln!(
        out,
        "health     {:<6} battery {:<6} thermal {:<6} seq {}  age {:.1} ms",
        h.level_name,
        h.battery_level_name,
        h.thermal_level_name,
        h.seq,
        age_ms.unwrap_or(0.0)
    );
    let _ = writeln!(
        out,
        "battery    {:>6.2} V  {:>7.2} A  SoC {:>5.1} %",
        h.battery_v,
        h.battery_current_a,
        h.soc * 100.0
    );
    drive_line(out, "drive R", &h.drives[0]);
    drive_line(out, "drive L", &h.drives[1]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{DriveHealth, HealthLevel, HealthSample};

    #[test]
    fn shows_levels_battery_and_each_drive_with_unknowns_as_dashes() {
        let right = DriveHealth {
            fet_temp_c: 61.25,
            motor_temp_c: 72.5,
            derate: 0.8,
            torque_command_nm: 0.125,
            torque_estimate_nm: 0.118,
            oldest_ms: 14,
            fw: [0, 6, 10, 0],
            ..Default::default()
        };
        let left = DriveHealth {
            torque_command_nm: -0.125,
            derate: 1.0,
            oldest_ms: u32::MAX,
            ..Default::default()
        };
        let h = HealthRecord::from(&HealthSample {
            seq: 42,
            drives: [right, left],
            battery_v: 23.9,
            battery_current_a: 2.5,
            soc: 0.55,
            battery_level: HealthLevel::Warn.code(),
            thermal_level: HealthLevel::Ok.code(),
            level: HealthLevel::Limp.code(),
            ..Default::default()
        });
        let mut text = String::new();
        render_health(&mut text, &h, Some(3.25));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        assert!(
            lines[0].starts_with("health     Limp   battery Warn   thermal Ok"),
            "{text}"
        );
        assert!(lines[0].ends_with("seq 42  age 3.2 ms"), "{text}");
        assert_eq!(lines[1], "battery     23.90 V     2.50 A  SoC  55.0 %");
        assert!(
            lines[2].contains("FET  61.2 °C  motor  72.5 °C  derate  80 %"),
            "{text}"
        );
        assert!(lines[2].contains("τ cmd   0.125 est   0.118 N·m"), "{text}");
        assert!(lines[2].ends_with("telemetry 14 ms  fw 0.6.10"), "{text}");
        assert!(
            lines[3].contains("FET     — °C  motor     — °C  derate 100 %"),
            "{text}"
        );
        assert!(
            lines[3].ends_with("est       — N·m  telemetry never"),
            "{text}"
        );
    }
}
