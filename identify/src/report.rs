//! The identification as text: the table printed, and the robot parameter file written in the
//! shape of `deploy/config/robot.toml`.

use std::fmt::Write as _;

use control::RobotParams;

use crate::estimation::{AnchorKind, BaseEstimate, Estimate, Identification};
use crate::regression::Param;

/// `x` to `digits` significant digits, in plain decimal, always with a decimal point (so that
/// TOML reads it as a float).
pub fn sig(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0.0".into();
    }
    let magnitude = x.abs().log10().floor() as i64;
    let decimals = (digits as i64 - 1 - magnitude).max(1) as usize;
    format!("{x:.decimals$}")
}

fn note(b: &BaseEstimate, id: &Identification) -> String {
    if b.anchored {
        format!(
            "anchored (± {:.0} %: fixes the scale)",
            100.0 * id.options.anchor.rel_sd
        )
    } else if b.excited {
        "identified".into()
    } else {
        format!("not excited ({})", b.param.excitation())
    }
}

fn interval(e: &Estimate) -> String {
    format!("± {}", sig(e.ci95, 2))
}

/// The table: parameter, identified value, ±95 % interval, the robot file's value, a note.
pub fn table(id: &Identification, file: &RobotParams) -> String {
    let mut rows: Vec<[String; 5]> = Vec::new();
    let measured = |name: &str, v: f64| {
        [
            name.to_string(),
            String::new(),
            String::new(),
            format!("{v:?}"),
            "measured".into(),
        ]
    };
    let k = id.known;
    rows.push(measured("mp (kg)", k.mp));
    rows.push(measured("mr (kg)", k.mr));
    rows.push(measured("r (m)", k.r));
    rows.push(measured("d_bar (m)", k.d_bar));
    rows.push(measured("g (m/s²)", k.g));
    let mpl = id.get(Param::MpL);
    let derived = |name: &str, e: &Estimate, file: f64, from: &BaseEstimate| {
        [
            name.to_string(),
            sig(e.value, 4),
            interval(e),
            format!("{file:?}"),
            if from.excited {
                "identified (derived)".into()
            } else {
                note(from, id)
            },
        ]
    };
    rows.push(derived("l (m)", &id.l, file.l, mpl));
    let i_pitch = id.get(Param::I);
    let weaker = if i_pitch.excited { mpl } else { i_pitch };
    rows.push(derived("jp (kg·m²)", &id.jp, file.jp, weaker));
    let file_value = |p: Param| -> String {
        match p {
            Param::Jr => format!("{:?}", file.jr),
            Param::MpL => sig(file.mp * file.l, 4),
            Param::I => sig(file.jp + file.mp * file.l * file.l, 4),
            Param::JDelta => format!("{:?}", file.j_delta),
            Param::KRight | Param::KLeft => "(1)".into(),
            Param::B => "(0)".into(),
        }
    };
    for b in &id.base {
        let unit = b.param.unit();
        let name = if unit.is_empty() {
            b.param.name().to_string()
        } else {
            format!("{} ({unit})", b.param.name())
        };
        rows.push([
            name,
            sig(b.estimate.value, 4),
            interval(&b.estimate),
            file_value(b.param),
            note(b, id),
        ]);
    }
    let header = ["parameter", "identified", "95 %", "robot file", "note"];
    let widths: Vec<usize> = (0..5)
        .map(|c| {
            rows.iter()
                .map(|r| r[c].chars().count())
                .chain([header[c].len()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    let line = |out: &mut String, cells: [&str; 5]| {
        for (c, cell) in cells.iter().enumerate() {
            let pad = widths[c] - cell.chars().count();
            if c == 4 {
                out.push_str(cell);
            } else {
                let _ = write!(out, "{cell}{}  ", " ".repeat(pad));
            }
        }
        out.push('\n');
    };
    line(&mut out, header);
    for r in &rows {
        line(&mut out, [&r[0], &r[1], &r[2], &r[3], &r[4]]);
    }
    out.push('\n');
    for f in &id.fits {
        let _ = writeln!(
            out,
            "{}: RMS residual {}, R² {:.4}, {} rows",
            f.equation,
            sig(f.rms_residual, 3),
            f.r_squared,
            f.rows
        );
    }
    let _ = writeln!(
        out,
        "{} samples in {} Running stretch(es) at {} Hz, a row every {} samples; weighted residual σ² = {:.3}",
        id.samples,
        id.segments,
        sig(1.0 / id.sample_period_s, 4),
        id.stride,
        id.sigma2
    );
    let _ = writeln!(
        out,
        "scale: anchored on {} = {} ± {:.0} % (the data alone leave it free: σmin/σmax = {:.1e})",
        id.options.anchor.kind.name(),
        sig(id.options.anchor.value, 4),
        100.0 * id.options.anchor.rel_sd,
        id.data_condition
    );
    for w in &id.weak {
        let names: Vec<String> = w
            .params
            .iter()
            .map(|(p, c)| format!("{} ({c:+.2})", p.name()))
            .collect();
        let _ = writeln!(
            out,
            "weak direction (σ/σmax = {:.1e}): {}; {}",
            w.ratio,
            names.join(", "),
            w.params.first().map_or("", |(p, _)| p.excitation())
        );
    }
    for p in &id.problems {
        let _ = writeln!(out, "PROBLEM {}: {}", p.what, p.detail);
    }
    out
}

/// The `[robot]` file of `deploy/config/robot.toml`'s shape: the measured values as given, L,
/// Jp, Jr, Jδ identified; the drivetrain (not in the controller's model) in comments.
pub fn robot_toml(id: &Identification, source: &str) -> String {
    let p = id.robot_params();
    let b = |q: Param| id.get(q).estimate;
    let anchor = id.options.anchor;
    let anchor_text = match anchor.kind {
        AnchorKind::WheelInertia => format!("jr = {} kg·m²", sig(anchor.value, 4)),
        AnchorKind::ComHeight => format!("l = {} m", sig(anchor.value, 4)),
        AnchorKind::TorqueScale => format!("mean torque scale = {}", sig(anchor.value, 4)),
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Physical parameters of the robot, identified by balanced-identify from {source}"
    );
    let _ = writeln!(out, "# (docs/identification.md). mp, mr, r, d_bar and g are measured; l, jp, jr and j_delta identified,");
    let _ = writeln!(
        out,
        "# 95 % intervals beside them; the scale anchored on {anchor_text} ± {:.0} %.",
        100.0 * anchor.rel_sd
    );
    let _ = writeln!(out, "# The drivetrain, not part of the controller's model:");
    for (q, what) in [
        (Param::KRight, "right drive's produced/commanded torque"),
        (Param::KLeft, "left drive's produced/commanded torque"),
        (Param::B, "N·m·s/rad, viscous friction per wheel"),
    ] {
        let e = b(q);
        let _ = writeln!(
            out,
            "#   {} = {} ± {}  ({what})",
            q.name(),
            sig(e.value, 4),
            sig(e.ci95, 2)
        );
    }
    for pr in &id.problems {
        let _ = writeln!(out, "# PROBLEM {}: {}", pr.what, pr.detail);
    }
    let _ = writeln!(out, "[robot]");
    let entry = |out: &mut String, key: &str, value: String, comment: String| {
        let _ = writeln!(out, "{:<15} # {comment}", format!("{key} = {value}"));
    };
    let ci = |e: Estimate| format!("± {}", sig(e.ci95, 2));
    entry(
        &mut out,
        "mp",
        format!("{:?}", p.mp),
        "kg, body mass (measured)".into(),
    );
    entry(
        &mut out,
        "l",
        sig(p.l, 5),
        format!("m, axle to the body's centre of gravity {}", ci(id.l)),
    );
    entry(
        &mut out,
        "jp",
        sig(p.jp, 5),
        format!(
            "kg·m², body pitch inertia about its centre of gravity {}",
            ci(id.jp)
        ),
    );
    entry(
        &mut out,
        "jr",
        sig(p.jr, 5),
        format!("kg·m², one wheel with gear and rotor {}", ci(b(Param::Jr))),
    );
    entry(
        &mut out,
        "r",
        format!("{:?}", p.r),
        "m, wheel radius (measured)".into(),
    );
    entry(
        &mut out,
        "mr",
        format!("{:?}", p.mr),
        "kg, one wheel (measured)".into(),
    );
    entry(&mut out, "g", format!("{:?}", p.g), "m/s²".into());
    entry(
        &mut out,
        "d_bar",
        format!("{:?}", p.d_bar),
        "m, distance between the wheels (measured)".into(),
    );
    entry(
        &mut out,
        "j_delta",
        sig(p.j_delta, 5),
        format!("kg·m², body yaw inertia {}", ci(b(Param::JDelta))),
    );
    out
}
