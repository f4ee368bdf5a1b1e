//! A Li-ion cell's open-circuit voltage against its state of charge: what the daemon inverts to
//! estimate the state of charge from the voltage it reads, and what the simulator's battery
//! follows. A typical NMC curve (steep below 10 %, flat between 30 and 60 %); a pack of another
//! chemistry needs its own table.

/// (state of charge 0–1, open-circuit voltage per cell V), state of charge increasing.
pub const NMC_OCV: [(f64, f64); 8] = [
    (0.0, 3.00),
    (0.05, 3.45),
    (0.10, 3.60),
    (0.30, 3.70),
    (0.60, 3.80),
    (0.80, 3.95),
    (0.90, 4.07),
    (1.0, 4.20),
];

/// Open-circuit voltage of one cell at state of charge `soc` (clamped to 0–1), V.
pub fn ocv_per_cell(soc: f64) -> f64 {
    interpolate(&NMC_OCV, soc)
}

/// State of charge (0–1) of a cell whose open-circuit voltage is `volts` (clamped to the
/// table's range).
pub fn soc_of_ocv(volts: f64) -> f64 {
    interpolate(&NMC_OCV.map(|(s, v)| (v, s)), volts)
}

/// Piecewise-linear `y(x)` through `points` (x increasing), held at both ends; NaN reads as
/// the low end.
fn interpolate(points: &[(f64, f64)], x: f64) -> f64 {
    let (first, last) = (points[0], points[points.len() - 1]);
    if x.is_nan() || x <= first.0 {
        return first.1;
    }
    if x >= last.0 {
        return last.1;
    }
    for w in points.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if x <= x1 {
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0);
        }
    }
    last.1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curve_goes_through_its_points_and_inverts() {
        for (soc, v) in NMC_OCV {
            assert!((ocv_per_cell(soc) - v).abs() < 1e-12);
            assert!((soc_of_ocv(v) - soc).abs() < 1e-12);
        }
        assert!(
            (ocv_per_cell(0.45) - 3.75).abs() < 1e-12,
            "halfway from 30 to 60 %"
        );
        for k in 0..=100 {
            let soc = k as f64 / 100.0;
            assert!((soc_of_ocv(ocv_per_cell(soc)) - soc).abs() < 1e-9);
        }
        assert_eq!(
            (soc_of_ocv(2.0), soc_of_ocv(5.0)),
            (0.0, 1.0),
            "held at the ends"
        );
        assert_eq!(
            soc_of_ocv(f64::NAN),
            0.0,
            "an unreadable voltage is an empty battery"
        );
    }
}
