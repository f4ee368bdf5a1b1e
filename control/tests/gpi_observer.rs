//! The GPI observer (docs/compensated-surface.md §3) converges on what it models (a parabola),
//! tracks a sinusoid with the error its poles predict, D̃(s)/D(s) = s³(s + 4p)/(s + p)⁴, and lets
//! less of the measurement noise into D̂ than the observer (23).

use control::observer::{GpiObserver, Observer};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// What one channel's run leaves: the largest |d − d̂|, |ḋ − Ḋ̂| and |d̈ − D̈̂| over the last
/// `tail` seconds, and the RMS of d̂ − d there.
struct Residual {
    d: f64,
    d_dot: f64,
    d_ddot: f64,
    rms: f64,
}

/// Runs one channel on x' = a(t) + d(t), a(t) known to the observer (it stands for F + G·u),
/// with white noise of standard deviation `noise` on the measured x. `ndo` runs the observer (23) instead, with
/// the paper's θ-channel gains.
fn run(
    p: f64,
    d: impl Fn(f64) -> [f64; 3],
    duration: f64,
    tail: f64,
    noise: f64,
    ndo: bool,
) -> Residual {
    let h = 1e-3;
    let sub = 20;
    let a = |t: f64| 0.3 * (2.0 * t).sin();
    let mut gpi = GpiObserver::new(p);
    let mut paper = Observer::new([5.0; 3], [5.0; 3]);
    let mut x = 0.0;
    gpi.reset([x; 3]);
    paper.reset([x; 3]);
    let mut rng = StdRng::seed_from_u64(11);
    // Uniform white noise of standard deviation `noise`.
    let half_width = noise * 3f64.sqrt();
    let mut r = Residual {
        d: 0.0,
        d_dot: 0.0,
        d_ddot: 0.0,
        rms: 0.0,
    };
    let (mut sum, mut count) = (0.0, 0usize);
    let n = (duration / h) as usize;
    for k in 0..n {
        let t = k as f64 * h;
        let measured = x + if noise > 0.0 {
            rng.random_range(-half_width..half_width)
        } else {
            0.0
        };
        let est = if ndo {
            paper.estimate([measured; 3])
        } else {
            gpi.estimate()
        };
        if t >= duration - tail {
            let [d0, d1, d2] = d(t);
            r.d = r.d.max((d0 - est.d_hat[0]).abs());
            r.d_dot = r.d_dot.max((d1 - est.d_dot_hat[0]).abs());
            r.d_ddot = r.d_ddot.max((d2 - est.d_ddot_hat[0]).abs());
            sum += (est.d_hat[0] - d0).powi(2);
            count += 1;
        }
        if ndo {
            paper.advance([a(t); 3], &est, h);
        } else {
            gpi.advance([a(t); 3], [measured; 3], h);
        }
        let hs = h / sub as f64;
        for j in 0..sub {
            let tj = t + j as f64 * hs;
            x += hs * (a(t) + d(tj + 0.5 * hs)[0]);
        }
    }
    r.rms = (sum / count as f64).sqrt();
    r
}

#[test]
fn the_gains_place_all_four_poles_at_minus_p() {
    // (s + p)⁴ = s⁴ + 4p s³ + 6p² s² + 4p³ s + p⁴.
    assert_eq!(GpiObserver::new(8.0).gains(), [32.0, 384.0, 2048.0, 4096.0]);
}

#[test]
fn it_converges_on_a_constant_a_ramp_and_a_parabola() {
    // The observer (23) models D as a ramp: on a parabola it keeps an error of D̈/L2.
    for (what, d) in [
        ("constant", (|_| [0.7, 0.0, 0.0]) as fn(f64) -> [f64; 3]),
        ("ramp", |t| [0.2 + 0.3 * t, 0.3, 0.0]),
        ("parabola", |t| [0.1 * t * t - 0.2 * t, 0.2 * t - 0.2, 0.2]),
    ] {
        let r = run(8.0, d, 10.0, 1.0, 0.0, false);
        assert!(
            r.d < 2e-3 && r.d_dot < 2e-2 && r.d_ddot < 0.1,
            "{what}: residuals {} / {} / {}",
            r.d,
            r.d_dot,
            r.d_ddot
        );
    }
    let r = run(8.0, |t| [0.1 * t * t, 0.2 * t, 0.2], 10.0, 1.0, 0.0, true);
    assert!(
        (r.d - 0.2 / 5.0).abs() < 2e-3,
        "(23) on a parabola: {}",
        r.d
    );
}

#[test]
fn it_tracks_a_sinusoid_with_the_predicted_error() {
    for (p, amp, w) in [(8.0, 0.5, 0.8), (5.0, 0.2, 0.6), (12.0, 0.5, 3.0)] {
        let r = run(
            p,
            |t| {
                [
                    amp * (w * t).sin(),
                    amp * w * (w * t).cos(),
                    -amp * w * w * (w * t).sin(),
                ]
            },
            40.0,
            20.0,
            0.0,
            false,
        );
        // |s³(s + 4p)/(s + p)⁴| at s = jω, give or take what one period of delay (the estimate
        // of a period is the state the previous measurement left) adds: amp·ω·h.
        let predicted = amp * w.powi(3) * (16.0 * p * p + w * w).sqrt() / (p * p + w * w).powi(2);
        assert!(
            (r.d - predicted).abs() < 0.05 * predicted + amp * w * 1e-3,
            "p = {p}, d = {amp} sin {w}t: error {}, predicted {predicted}",
            r.d
        );
    }
}

#[test]
fn it_passes_less_measurement_noise_into_d_hat_than_the_paper_observer() {
    // The study's speed noise (0.01 m/s per sample at 1 kHz), a constant disturbance.
    let gpi = run(8.0, |_| [0.3, 0.0, 0.0], 10.0, 5.0, 0.01, false).rms;
    let paper = run(8.0, |_| [0.3, 0.0, 0.0], 10.0, 5.0, 0.01, true).rms;
    // (23) passes L1 = 5 times the noise straight through: about 0.05.
    assert!(paper > 0.04, "(23): RMS of d̂ − d = {paper}");
    assert!(gpi < paper / 2.5, "GPI {gpi} against (23) {paper}");
}
