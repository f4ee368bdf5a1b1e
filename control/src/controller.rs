//! One control period of the paper's scheme: pose errors (7) → velocity law (17) → observer (23)
//! → sliding-mode torques (33), (39) → torque split and limits. Allocation-free. The pitch
//! channel slides on the paper's surface (31) or on the compensated surface of
//! docs/compensated-surface.md; the observer is (23) or the GPI observer of that page.

use crate::compensated::{equilibrium_pitch, ThetaStarFilter};
use crate::config::{ControlConfig, Gains, Limits, Surface};
use crate::kinematics::{pose_error, velocity_law, Pose, PoseError, RefSample, VelocityCommand};
use crate::model::{Dynamics, Model, Torques};
use crate::observer::{DisturbanceObserver, Estimate};
use crate::smc::{
    c_delta, c_theta, c_theta_compensated, chi, chi_compensated, s_yaw, shaped_speed_error, sigma,
    sigma_compensated, switch, WheelTorques,
};

/// What the controller measures each period.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measurement {
    /// Odometry pose (X, Y, δ).
    pub pose: Pose,
    /// Forward speed v, m/s.
    pub v: f64,
    /// Pitch θ, rad.
    pub theta: f64,
    /// Pitch rate θ̇, rad/s.
    pub theta_dot: f64,
    /// Yaw rate ω, rad/s.
    pub omega: f64,
}

impl Measurement {
    /// x̄2 = [ẋ, θ̇, δ̇] of (1).
    pub fn x2(&self) -> [f64; 3] {
        [self.v, self.theta_dot, self.omega]
    }
}

/// Everything one step computed, for actuation, publishing and logging.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlOutput {
    pub error: PoseError,
    pub command: VelocityCommand,
    /// v̇_c, backward difference (filtered when configured).
    pub vc_dot: f64,
    /// σ of (31), or of the compensated surface.
    pub sigma: f64,
    /// The lean the compensated surface slides to, θ* through its filter (0 with the paper's).
    pub theta_star: f64,
    /// Its rate, in σ and χ (0 with the paper's surface).
    pub theta_star_dot: f64,
    /// s of (37).
    pub s: f64,
    /// Cθ and Cδ as (33) and (39) ask, before the limits.
    pub demanded: Torques,
    /// Per-wheel torques to send.
    pub wheels: WheelTorques,
    /// Cθ and Cδ the wheels apply (what the observer was fed).
    pub applied: Torques,
    /// D̂ and Ḋ̂ used in this step.
    pub estimate: Estimate,
}

impl ControlOutput {
    /// False when any commanded or estimated value is NaN or infinite.
    pub fn is_finite(&self) -> bool {
        [
            self.wheels.right,
            self.wheels.left,
            self.sigma,
            self.s,
            self.command.v_c,
            self.command.omega_c,
            self.estimate.d_hat[0],
            self.estimate.d_hat[1],
            self.estimate.d_hat[2],
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// What a step leaves for the time after it: the observer's and the θ* filter's integration
/// over the period that follows, done once the next step knows how long that period really was.
#[derive(Debug, Clone, Copy)]
struct Pending {
    /// F + G·u with the torques the wheels apply until the next step.
    f_plus_gu: [f64; 3],
    /// x̄2 and the estimate at the step's start.
    x2: [f64; 3],
    estimate: Estimate,
    /// θ̈_r of the θ* filter at the step (0 with the paper's surface, whose filter is unused).
    theta_r_ddot: f64,
}

/// The controller with its memory (observer state, previous v_c).
#[derive(Debug, Clone)]
pub struct Controller {
    model: Model,
    gains: Gains,
    limits: Limits,
    h: f64,
    /// Smoothing factor of the v̇_c low-pass at the nominal step (1 = unfiltered).
    vc_dot_alpha: f64,
    /// Its time constant, s, for steps of another length (None = unfiltered).
    vc_dot_tau: Option<f64>,
    /// The integration the previous step left for the period after it.
    pending: Option<Pending>,
    observer: DisturbanceObserver,
    /// θ* as the compensated surface slides to it.
    theta_star_filter: ThetaStarFilter,
    /// False runs (33), (39) with D̂ = 0: the sliding-mode law alone, for comparison.
    observer_enabled: bool,
    vc_prev: Option<f64>,
    vc_dot: f64,
    /// Right and left wheel's share of `limits.torque_per_wheel_nm`, 0–1 (derating).
    torque_scale: [f64; 2],
}

impl Controller {
    pub fn new(model: Model, gains: Gains, limits: Limits, period_s: f64) -> Self {
        let vc_dot_tau = gains
            .vc_dot_cutoff_hz
            .map(|fc| 1.0 / (2.0 * std::f64::consts::PI * fc));
        let vc_dot_alpha = low_pass_alpha(vc_dot_tau, period_s);
        Self {
            model,
            gains,
            limits,
            h: period_s,
            vc_dot_alpha,
            vc_dot_tau,
            pending: None,
            observer: DisturbanceObserver::new(
                gains.observer_kind(),
                gains.l1,
                gains.l2,
                gains.gpi_bandwidth_rad_s,
            ),
            theta_star_filter: ThetaStarFilter::new(gains.theta_star_filter_rad_s),
            observer_enabled: true,
            vc_prev: None,
            vc_dot: 0.0,
            torque_scale: [1.0, 1.0],
        }
    }

    pub fn from_config(cfg: &ControlConfig) -> Self {
        Self::new(Model::new(cfg.robot), cfg.gains, cfg.limits, cfg.period())
    }

    /// With `false`, D̂ = Ḋ̂ = 0 in every step: the sliding-mode law without the observer (23).
    pub fn with_observer(mut self, enabled: bool) -> Self {
        self.observer_enabled = enabled;
        self
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    pub fn period(&self) -> f64 {
        self.h
    }

    /// From the next step on, each wheel (right, left) may use this fraction of
    /// `limits.torque_per_wheel_nm`, clamped to 0–1: a hot motor's derated torque. The observer
    /// sees the limited torques, as it does at the full limit.
    pub fn set_torque_scale(&mut self, scale: [f64; 2]) {
        self.torque_scale = scale.map(|k| {
            if k.is_finite() {
                k.clamp(0.0, 1.0)
            } else {
                0.0
            }
        });
    }

    /// Forgets the past: the next step starts the observer at D̂ = 0 and v̇_c at 0.
    pub fn reset(&mut self) {
        self.vc_prev = None;
        self.vc_dot = 0.0;
        self.pending = None;
    }

    /// One control period of the nominal length h (lock-step simulation): [`Controller::step_timed`]
    /// with dt = h.
    pub fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput {
        self.step_timed(m, r, self.h)
    }

    /// One control period, `dt` seconds after the previous step (`control::period_timing`: the
    /// measured time, bounded; 0 when no time passed). First the observer and the θ* filter are
    /// integrated over those `dt` seconds with the torques the wheels applied during them, so a
    /// late or missed period is integrated as the time it was, not taken for disturbance; then
    /// the torques for the coming period are computed. With dt = h on every step this computes
    /// what integrating over h at the end of each step did, bit for bit.
    pub fn step_timed(&mut self, m: &Measurement, r: &RefSample, dt: f64) -> ControlOutput {
        let dt = if dt.is_finite() { dt.max(0.0) } else { self.h };
        if let Some(p) = self.pending.take() {
            if self.observer_enabled {
                self.observer.advance(p.f_plus_gu, p.x2, &p.estimate, dt);
            }
            self.theta_star_filter.advance(p.theta_r_ddot, dt);
        }
        let g = &self.gains;
        let error = pose_error(m.pose, r.pose);
        let command = velocity_law(error, r, g);

        let x2 = m.x2();
        let vc_dot = match self.vc_prev {
            // No time passed: no new difference to take, the previous rate holds.
            Some(_) if dt == 0.0 => self.vc_dot,
            // The quotient spans at least a nominal period: the sensors sample once a period, so
            // a step shorter than that (a wake-up right after a late one) can carry a whole
            // period's change of the measurement, and v_c's with it.
            Some(prev) => {
                let raw = (command.v_c - prev) / dt.max(self.h);
                let alpha = if dt == self.h {
                    self.vc_dot_alpha
                } else {
                    low_pass_alpha(self.vc_dot_tau, dt)
                };
                self.vc_dot += alpha * (raw - self.vc_dot);
                self.vc_dot
            }
            None => {
                self.observer.reset(x2);
                self.theta_star_filter.reset();
                self.vc_dot = 0.0;
                0.0
            }
        };
        self.vc_prev = Some(command.v_c);

        let dyn_ = self.model.dynamics(m.theta, m.theta_dot);
        let estimate = if self.observer_enabled {
            self.observer.estimate(x2)
        } else {
            Estimate::default()
        };

        let (sigma, c_th, [theta_star, theta_star_dot, theta_r_ddot]) = match g.surface {
            Surface::Paper => {
                let sigma = sigma(m.v, command.v_c, m.theta, m.theta_dot, g.lambda2, g.lambda3);
                let chi = chi(&dyn_, vc_dot, m.theta_dot, g.lambda2, g.lambda3);
                let sw = switch(g.switching, sigma, g.boundary_layer);
                let c_th = c_theta(&dyn_, sigma, sw, chi, estimate.d_hat, g);
                (sigma, c_th, [0.0; 3])
            }
            Surface::Compensated => compensated_torque(
                &self.model,
                g,
                &self.theta_star_filter,
                m,
                (command.v_c, vc_dot),
                &dyn_,
                &estimate,
            ),
        };

        let s = s_yaw(m.omega, command.omega_c);
        let sw_s = switch(g.switching, s, g.boundary_layer);
        let c_de = c_delta(
            dyn_.g32,
            s,
            sw_s,
            estimate.d_hat[2],
            command.omega_c_dot,
            g.k3,
            g.k4,
        );

        let limit = self.limits.torque_per_wheel_nm;
        let wheels = WheelTorques::split_within(c_th, c_de, self.torque_scale.map(|k| k * limit));
        let applied = wheels.applied();
        self.pending = Some(Pending {
            f_plus_gu: dyn_.accelerations(applied, [0.0; 3]),
            x2,
            estimate,
            theta_r_ddot,
        });

        ControlOutput {
            error,
            command,
            vc_dot,
            sigma,
            theta_star,
            theta_star_dot,
            s,
            demanded: Torques {
                c_theta: c_th,
                c_delta: c_de,
            },
            wheels,
            applied,
            estimate,
        }
    }
}

/// The smoothing factor of a first-order low-pass of time constant `tau` sampled every `dt`
/// (1, no smoothing, without a time constant).
fn low_pass_alpha(tau: Option<f64>, dt: f64) -> f64 {
    match tau {
        Some(tau) => dt / (tau + dt),
        None => 1.0,
    }
}

/// σ, Cθ and [θ_r, θ̇_r, θ̈_r] of the compensated surface (docs/compensated-surface.md
/// (E5)–(E13)); the filter advances later, over the time the period really lasts. Kept out of
/// line so that the paper's path through `step` compiles as it did without it.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn compensated_torque(
    model: &Model,
    g: &Gains,
    filter: &ThetaStarFilter,
    m: &Measurement,
    (v_c, vc_dot): (f64, f64),
    dyn_: &Dynamics,
    estimate: &Estimate,
) -> (f64, f64, [f64; 3]) {
    // θ* from D̂ alone (a = 0, not v̇_c): the observer's error does not depend on the control, so
    // θ* is exogenous to the loop, and a jump of the reference does not move it (docs §4).
    let [d1, d2, _] = estimate.d_hat;
    let eq = equilibrium_pitch(model, d1, d2, 0.0, g.theta_star_max_rad);
    // Its rates from the observer's estimates of Ḋ and D̈, no differentiation; they cancel the
    // filter's lag (docs §5).
    let [d1_dot, d2_dot, _] = estimate.d_dot_hat;
    let [d1_ddot, d2_ddot, _] = estimate.d_ddot_hat;
    let [theta_r, theta_r_dot, theta_r_ddot] = filter.output(
        [
            eq.theta_star,
            eq.rate(d1_dot, d2_dot, 0.0),
            eq.rate(d1_ddot, d2_ddot, 0.0),
        ],
        g.theta_star_max_rad,
    );
    let (speed_term, w) =
        shaped_speed_error(m.v, v_c, g.catch_up_lean_max_rad, g.lambda2, g.lambda3);
    let sigma = sigma_compensated(
        speed_term,
        m.theta,
        m.theta_dot,
        theta_r,
        theta_r_dot,
        g.lambda2,
        g.lambda3,
    );
    let chi = chi_compensated(
        dyn_,
        w,
        vc_dot,
        m.theta_dot,
        [theta_r_dot, theta_r_ddot],
        g.lambda2,
        g.lambda3,
    );
    let sw = switch(g.switching, sigma, g.boundary_layer);
    let c_th = c_theta_compensated(dyn_, w, sigma, sw, chi, estimate.d_hat, g);
    (sigma, c_th, [theta_r, theta_r_dot, theta_r_ddot])
}
