//! The Lyapunov argument of the velocity law (17), checked numerically along (8).

use control::kinematics::{error_rates, lyapunov_v0, phi, velocity_law, PoseError, RefSample};
use control::paper_defaults;
use rand::{rngs::StdRng, Rng, SeedableRng};

/// V0 of (10) at an error state, with x̄_e from the law at that state.
fn v0(e: PoseError, r: &RefSample, gains: &control::Gains) -> f64 {
    lyapunov_v0(e, velocity_law(e, r, gains).x_bar_e)
}

#[test]
fn v0_decreases_along_the_error_dynamics_at_random_states() {
    let gains = paper_defaults().gains;
    let mut rng = StdRng::seed_from_u64(3);
    let dt = 1e-6;
    for _ in 0..2000 {
        let e = PoseError {
            x_e: rng.random_range(-2.0..2.0),
            y_e: rng.random_range(-2.0..2.0),
            delta_e: rng.random_range(-3.0..3.0),
        };
        let r = RefSample {
            v: rng.random_range(0.05..1.0),
            omega: rng.random_range(-1.0..1.0),
            v_dot: rng.random_range(-0.5..0.5),
            omega_dot: rng.random_range(-0.5..0.5),
            ..Default::default()
        };
        // Move the error along (8) with the robot at (v_c, ω_c) and the reference accelerating.
        let step = |sign: f64| {
            let z = velocity_law(e, &r, &gains);
            let rate = error_rates(e, r.v, r.omega, z.v_c, z.omega_c);
            let e2 = PoseError {
                x_e: e.x_e + sign * dt * rate.x_e,
                y_e: e.y_e + sign * dt * rate.y_e,
                delta_e: e.delta_e + sign * dt * rate.delta_e,
            };
            let r2 = RefSample {
                v: r.v + sign * dt * r.v_dot,
                omega: r.omega + sign * dt * r.omega_dot,
                ..r
            };
            v0(e2, &r2, &gains)
        };
        let v0_dot = (step(1.0) - step(-1.0)) / (2.0 * dt);

        let z = velocity_law(e, &r, &gains);
        // (18): V̇0 = −β1 sin²(δe/2) − β2 x̄e² − λ1 φ(ωc) ye² ωc, each term ≤ 0.
        let predicted = -gains.beta1 * (0.5 * e.delta_e).sin().powi(2)
            - gains.beta2 * z.x_bar_e * z.x_bar_e
            - gains.lambda1 * phi(z.omega_c) * e.y_e * e.y_e * z.omega_c;
        assert!(v0_dot <= 1e-6, "V̇0 = {v0_dot} > 0 at {e:?}, {r:?}");
        assert!(
            (v0_dot - predicted).abs() <= 1e-5 * (1.0 + predicted.abs()),
            "V̇0 = {v0_dot}, (18) predicts {predicted} at {e:?}, {r:?}"
        );
    }
}
