use crate::filter::{derivative, Butterworth};

fn sine(f: f64, fs: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| (2.0 * std::f64::consts::PI * f * k as f64 / fs).sin())
        .collect()
}

fn amplitude(x: &[f64]) -> f64 {
    let mid = &x[x.len() / 4..3 * x.len() / 4];
    (2.0 * mid.iter().map(|v| v * v).sum::<f64>() / mid.len() as f64).sqrt()
}

#[test]
fn the_zero_phase_butterworth_halves_the_power_at_its_cutoff_squared() {
    let fs = 1000.0;
    for order in [2, 4] {
        let f = Butterworth::new(order, 10.0, fs).unwrap();
        // Forward and backward: |H|² = 1/2 at the cutoff, so the amplitude halves.
        let at_cutoff = amplitude(&f.filtfilt(&sine(10.0, fs, 20_000)));
        assert!((at_cutoff - 0.5).abs() < 0.01, "order {order}: {at_cutoff}");
        let pass = amplitude(&f.filtfilt(&sine(1.0, fs, 20_000)));
        assert!((pass - 1.0).abs() < 1e-3, "order {order}: {pass}");
        let stop = amplitude(&f.filtfilt(&sine(100.0, fs, 20_000)));
        assert!(stop < 1e-3, "order {order}: {stop}");
        // No phase: the filtered sine crosses zero where the sine does.
        let y = f.filtfilt(&sine(2.0, fs, 20_000));
        assert!(y[10_000].abs() < 1e-3, "order {order}: {}", y[10_000]);
        // A constant stays itself, edges included.
        let c = f.filtfilt(&[3.0; 500]);
        assert!(c.iter().all(|v| (v - 3.0).abs() < 1e-9));
    }
    assert!(Butterworth::new(3, 10.0, fs).is_none());
    assert!(Butterworth::new(4, 600.0, fs).is_none());
    assert!(Butterworth::new(4, 0.0, fs).is_none());
}

#[test]
fn central_differences_are_second_order() {
    let h = 1e-3;
    let x: Vec<f64> = (0..1000).map(|k| (k as f64 * h).sin()).collect();
    let d = derivative(&x, h);
    for (k, dk) in d.iter().enumerate().take(999).skip(1) {
        assert!((dk - (k as f64 * h).cos()).abs() < 1e-6);
    }
    assert_eq!(derivative(&[], h), Vec::<f64>::new());
    assert_eq!(derivative(&[1.0], h), vec![0.0]);
}

#[test]
fn late_periods_are_bridged_on_a_uniform_grid_and_long_gaps_end_a_stretch() {
    use crate::estimation::{Anchor, AnchorKind, Options};
    use crate::stretches::{stretches, Sample};
    let h = 1e-3;
    // Periods 0..100 on time, 100..103 missed (the loop woke 4 periods late), then on again;
    // a gap of 50 periods at 500.
    let mut samples = Vec::new();
    let mut t = 0.0;
    for seq in 0..1000u64 {
        t += match seq {
            101 => 4.0 * h,
            500 => 50.0 * h,
            _ if seq == 0 => 0.0,
            _ => h,
        };
        samples.push(Sample {
            seq,
            t,
            running: true,
            v: t,
            tau_right: seq as f64,
            ..Sample::default()
        });
    }
    let opts = Options::new(Anchor {
        kind: AnchorKind::WheelInertia,
        value: 0.002,
        rel_sd: 0.1,
    });
    let (out, step) = stretches(&samples, &opts).unwrap();
    assert!((step - h).abs() < 1e-12);
    assert_eq!(
        out.len(),
        2,
        "the 50-period gap splits, the 4-period one does not"
    );
    let first = &out[0];
    assert_eq!(
        first.len(),
        503,
        "500 samples and the 3 missed periods between them"
    );
    for (k, s) in first.iter().enumerate() {
        assert!((s.t - k as f64 * h).abs() < 1e-9);
        assert!((s.v - s.t).abs() < 1e-9, "states interpolate: v = t");
    }
    // Over the late wake-up the drive held the torque of period 100.
    assert_eq!(
        first[100..=103]
            .iter()
            .map(|s| s.tau_right)
            .collect::<Vec<_>>(),
        [100.0; 4]
    );
    assert_eq!(first[104].tau_right, 101.0);
}
