//! The excitation reference of an identification run (docs/identification.md): logarithmic
//! sweeps on v_r and ω_r, up and down in frequency and repeated, so that a log of the robot
//! balancing holds every frequency of the band in both the pitch–forward and the yaw dynamics.
//! The yaw sweep runs half a period behind the forward one (it falls while the other rises), so
//! that the two inputs are not correlated and their effects can be told apart.

use std::f64::consts::PI;

use thiserror::Error;

/// Why an excitation was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExcitationError {
    #[error("{name} must be finite and > 0 (got {value})")]
    NotPositive { name: &'static str, value: f64 },
    #[error("{name} must be finite and >= 0 (got {value})")]
    Negative { name: &'static str, value: f64 },
    #[error("f_max_hz ({f_max}) must be above f_min_hz ({f_min})")]
    EmptyBand { f_min: f64, f_max: f64 },
}

/// Amplitudes, band and timing of the sweeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationSpec {
    /// Peak v_r, m/s, where the acceleration limit allows it.
    pub v_amplitude: f64,
    /// Peak ω_r, rad/s, where the yaw acceleration limit allows it.
    pub omega_amplitude: f64,
    /// The band swept, Hz.
    pub f_min_hz: f64,
    pub f_max_hz: f64,
    /// One sweep from f_min to f_max, s; the reference repeats up and down, a period of twice this.
    pub sweep_s: f64,
    /// Peak v̇_r, m/s²: above a_max/(2πf) the amplitude of v_r falls as 1/f, so that the robot
    /// need not lean further than a_max asks.
    pub accel_limit: f64,
    /// Peak ω̇_r, rad/s².
    pub yaw_accel_limit: f64,
    /// The amplitudes rise from zero over this long after arming (smoothly, so that v̇_r has
    /// no step), s.
    pub fade_in_s: f64,
}

/// A validated excitation: z_r(t) of the sweeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excitation {
    spec: ExcitationSpec,
    /// ln(f_max/f_min).
    ln_k: f64,
    /// Phase accumulated over one sweep up, rad.
    sweep_phase: f64,
}

impl Excitation {
    pub fn new(spec: ExcitationSpec) -> Result<Self, ExcitationError> {
        let s = &spec;
        for (name, value) in [
            ("v_amplitude_m_s", s.v_amplitude),
            ("omega_amplitude_rad_s", s.omega_amplitude),
            ("f_min_hz", s.f_min_hz),
            ("f_max_hz", s.f_max_hz),
            ("sweep_s", s.sweep_s),
            ("accel_limit_m_s2", s.accel_limit),
            ("yaw_accel_limit_rad_s2", s.yaw_accel_limit),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ExcitationError::NotPositive { name, value });
            }
        }
        if !(s.fade_in_s.is_finite() && s.fade_in_s >= 0.0) {
            return Err(ExcitationError::Negative {
                name: "fade_in_s",
                value: s.fade_in_s,
            });
        }
        if s.f_max_hz <= s.f_min_hz {
            return Err(ExcitationError::EmptyBand {
                f_min: s.f_min_hz,
                f_max: s.f_max_hz,
            });
        }
        let ln_k = (s.f_max_hz / s.f_min_hz).ln();
        let sweep_phase =
            2.0 * PI * s.f_min_hz * s.sweep_s * (s.f_max_hz / s.f_min_hz - 1.0) / ln_k;
        Ok(Self {
            spec,
            ln_k,
            sweep_phase,
        })
    }

    pub fn spec(&self) -> &ExcitationSpec {
        &self.spec
    }

    /// Phase (rad), instantaneous frequency (Hz) and its rate of change (Hz/s) of the up-and-down
    /// sweep at time t ≥ 0: f = f_min·k^(τ/T) rising over the first sweep of each period, the
    /// mirror image falling over the second, the phase continuous throughout.
    fn sweep(&self, t: f64) -> (f64, f64, f64) {
        let s = &self.spec;
        let period = 2.0 * s.sweep_s;
        let n = (t / period).floor();
        let tau = t - n * period;
        let up = |tau: f64| {
            let f = s.f_min_hz * (self.ln_k * tau / s.sweep_s).exp();
            let phase =
                2.0 * PI * s.f_min_hz * s.sweep_s * ((self.ln_k * tau / s.sweep_s).exp() - 1.0)
                    / self.ln_k;
            (phase, f)
        };
        let base = n * 2.0 * self.sweep_phase;
        if tau < s.sweep_s {
            let (phase, f) = up(tau);
            (base + phase, f, f * self.ln_k / s.sweep_s)
        } else {
            let (phase, f) = up(period - tau);
            (
                base + 2.0 * self.sweep_phase - phase,
                f,
                -f * self.ln_k / s.sweep_s,
            )
        }
    }

    /// One channel: A(f)·e(t)·sin φ and its exact derivative, with A(f) = min(amplitude,
    /// limit/(2πf)) and e the fade-in.
    fn channel(&self, t: f64, amplitude: f64, limit: f64, lag: f64) -> (f64, f64) {
        let (phase, f, f_dot) = self.sweep(t + lag);
        let (a, a_dot) = if amplitude * 2.0 * PI * f <= limit {
            (amplitude, 0.0)
        } else {
            let a = limit / (2.0 * PI * f);
            (a, -a * f_dot / f)
        };
        let (e, e_dot) = self.fade(t);
        let (sin, cos) = phase.sin_cos();
        let value = a * e * sin;
        let rate = (a_dot * e + a * e_dot) * sin + a * e * cos * 2.0 * PI * f;
        (value, rate)
    }

    /// Smoothstep fade-in 3x² − 2x³ and its derivative.
    fn fade(&self, t: f64) -> (f64, f64) {
        let span = self.spec.fade_in_s;
        if span <= 0.0 || t >= span {
            return (1.0, 0.0);
        }
        let x = (t / span).max(0.0);
        (x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) / span)
    }

    /// (v_r, ω_r, v̇_r, ω̇_r) at time t since arming.
    pub fn at(&self, t: f64) -> (f64, f64, f64, f64) {
        let s = &self.spec;
        let (v, v_dot) = self.channel(t, s.v_amplitude, s.accel_limit, 0.0);
        let (omega, omega_dot) = self.channel(t, s.omega_amplitude, s.yaw_accel_limit, s.sweep_s);
        (v, omega, v_dot, omega_dot)
    }

    /// How long one period (up and down) lasts, s.
    pub fn period_s(&self) -> f64 {
        2.0 * self.spec.sweep_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> ExcitationSpec {
        ExcitationSpec {
            v_amplitude: 0.3,
            omega_amplitude: 0.8,
            f_min_hz: 0.1,
            f_max_hz: 3.0,
            sweep_s: 15.0,
            accel_limit: 1.0,
            yaw_accel_limit: 4.0,
            fade_in_s: 2.0,
        }
    }

    #[test]
    fn the_derivatives_are_those_of_the_values() {
        let e = Excitation::new(spec()).unwrap();
        let h = 1e-6;
        for i in 0..6000 {
            let t = i as f64 * 0.01 + 0.003;
            let (v0, w0, _, _) = e.at(t - h);
            let (v1, w1, _, _) = e.at(t + h);
            let (_, _, v_dot, w_dot) = e.at(t);
            assert!((v_dot - (v1 - v0) / (2.0 * h)).abs() < 1e-4, "v̇ at {t}");
            assert!((w_dot - (w1 - w0) / (2.0 * h)).abs() < 1e-4, "ω̇ at {t}");
        }
    }

    #[test]
    fn it_is_continuous_across_sweeps_and_periods() {
        let e = Excitation::new(spec()).unwrap();
        for t in [15.0, 30.0, 45.0, 60.0] {
            let (a, b) = (e.at(t - 1e-9), e.at(t + 1e-9));
            assert!(
                (a.0 - b.0).abs() < 1e-6 && (a.1 - b.1).abs() < 1e-6,
                "at {t}"
            );
            // Where the acceleration limit shapes the amplitude, its rate A·ḟ/f turns with the
            // sweep: v̇_r steps by 2·A·ln(f_max/f_min)/sweep_s·|sin φ|, a few mm/s² here.
            let step = |a: f64| 2.0 * a * (30.0f64).ln() / 15.0;
            assert!(
                (a.2 - b.2).abs() <= step(1.0 / (2.0 * PI * 3.0)) + 1e-6,
                "at {t}"
            );
            assert!(
                (a.3 - b.3).abs() <= step(4.0 / (2.0 * PI * 3.0)) + 1e-6,
                "at {t}"
            );
        }
        assert_eq!(e.at(0.0), (0.0, 0.0, 0.0, 0.0), "starts at rest");
    }

    #[test]
    fn amplitudes_and_accelerations_stay_within_their_limits() {
        let s = spec();
        let e = Excitation::new(s).unwrap();
        let (mut v_peak, mut a_peak, mut w_peak, mut wd_peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..600_000 {
            let (v, w, v_dot, w_dot) = e.at(i as f64 * 1e-4);
            v_peak = v_peak.max(v.abs());
            w_peak = w_peak.max(w.abs());
            // The amplitude's own fall adds a little to 2πf·A; the fade-in adds its slope.
            a_peak = a_peak.max(v_dot.abs());
            wd_peak = wd_peak.max(w_dot.abs());
        }
        assert!(v_peak <= s.v_amplitude + 1e-12 && v_peak > 0.95 * s.v_amplitude);
        assert!(w_peak <= s.omega_amplitude + 1e-12 && w_peak > 0.95 * s.omega_amplitude);
        assert!(a_peak < 1.1 * s.accel_limit, "v̇ peak {a_peak}");
        assert!(wd_peak < 1.1 * s.yaw_accel_limit, "ω̇ peak {wd_peak}");
    }

    #[test]
    fn the_sweep_covers_the_band_and_the_yaw_sweep_runs_the_other_way() {
        let e = Excitation::new(spec()).unwrap();
        let (_, f0, _) = e.sweep(0.0);
        let (_, f1, _) = e.sweep(15.0 - 1e-9);
        let (_, f2, _) = e.sweep(30.0 - 1e-9);
        assert!((f0 - 0.1).abs() < 1e-12 && (f1 - 3.0).abs() < 1e-6 && (f2 - 0.1).abs() < 1e-6);
        // The yaw channel at t reads the sweep at t + sweep_s: high when the forward one is low.
        let (_, fy, _) = e.sweep(0.0 + 15.0);
        assert!((fy - 3.0).abs() < 1e-6);
    }

    #[test]
    fn bad_specs_are_named() {
        let err = Excitation::new(ExcitationSpec {
            f_max_hz: 0.05,
            ..spec()
        })
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "f_max_hz (0.05) must be above f_min_hz (0.1)"
        );
        let err = Excitation::new(ExcitationSpec {
            v_amplitude: f64::NAN,
            ..spec()
        })
        .unwrap_err();
        assert!(err.to_string().starts_with("v_amplitude_m_s"), "{err}");
        let err = Excitation::new(ExcitationSpec {
            fade_in_s: -1.0,
            ..spec()
        })
        .unwrap_err();
        assert!(err.to_string().starts_with("fade_in_s"), "{err}");
    }
}
