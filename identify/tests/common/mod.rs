//! Recordings made by the offline simulator on a plant that differs from the robot file: other
//! L, Jp, Jδ and Jr, drives off their torque constant, friction in the wheels.
#![allow(dead_code)]

use control::kinematics::Pose;
use control::{
    paper_defaults, Controller, Drivetrain, Model, Profile, Reference, RobotParams, VelocityTable,
};
use identify::{Anchor, AnchorKind, Param, Sample};
use sim::{Disturbance, OfflineSim, SensorNoise, Sensors};

/// The robot file's parameters (deploy/config/robot.toml).
pub fn file() -> RobotParams {
    control::paper::ROBOT
}

/// The plant: Mp, Mr, R, D̄ and g as weighed and measured, the rest away from the file.
pub fn truth() -> RobotParams {
    let f = file();
    RobotParams {
        l: f.l * 1.15,
        jp: f.jp * 1.3,
        j_delta: f.j_delta * 0.8,
        jr: f.jr * 1.2,
        ..f
    }
}

pub const DRIVETRAIN: Drivetrain = Drivetrain {
    torque_scale: [0.9, 1.05],
    viscous_nm_s_per_rad: 0.01,
};

/// A multi-sine of `freqs` with Schroeder phases (a low crest factor), scaled to peak `amp`,
/// faded in and out over 2 s so that the reference starts and ends at rest.
pub fn multisine(freqs: &[f64], amp: f64, t: &[f64], seconds: f64) -> Vec<f64> {
    let n = freqs.len() as f64;
    let raw: Vec<f64> = t
        .iter()
        .map(|&t| {
            let fade = (t / 2.0).min((seconds - t) / 2.0).clamp(0.0, 1.0);
            fade * freqs
                .iter()
                .enumerate()
                .map(|(k, f)| {
                    let phase = -std::f64::consts::PI * (k * (k + 1)) as f64 / n;
                    (2.0 * std::f64::consts::PI * f * t + phase).sin()
                })
                .sum::<f64>()
        })
        .collect();
    let peak = raw.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    raw.iter().map(|x| amp * x / peak).collect()
}

/// An excitation reference sampled every 10 ms: v and ω multi-sines over 0.1–3 Hz.
pub fn excitation(v_amp: f64, omega_amp: f64, seconds: f64) -> Reference {
    let t: Vec<f64> = (0..=(seconds * 100.0).round() as usize)
        .map(|k| k as f64 * 0.01)
        .collect();
    let v = multisine(
        &[0.1, 0.23, 0.41, 0.67, 1.1, 1.7, 2.3, 2.9],
        v_amp,
        &t,
        seconds,
    );
    let w = multisine(
        &[0.13, 0.29, 0.53, 0.83, 1.3, 1.9, 2.6],
        omega_amp,
        &t,
        seconds,
    );
    let table = VelocityTable::from_points((0..t.len()).map(|k| (t[k], v[k], w[k]))).unwrap();
    Reference::new(Profile::Table(table), Pose::default())
}

/// A recording of the paper's controller (on the file's parameters) balancing the true plant:
/// the states as the controller measured them (the same seeded noise), the torques it sent.
pub fn record(reference: Reference, seconds: f64) -> Vec<Sample> {
    record_with(reference, seconds, Some(SensorNoise::TYPICAL))
}

pub fn record_with(reference: Reference, seconds: f64, noise: Option<SensorNoise>) -> Vec<Sample> {
    let cfg = paper_defaults();
    let plant = Model::new(truth()).with_drivetrain(DRIVETRAIN);
    let mut sim = OfflineSim::new(
        plant,
        Controller::from_config(&cfg),
        reference,
        Disturbance::None,
        cfg.limits.tilt_rad,
    )
    .with_sensors(Sensors::new(noise, 0).unwrap());
    let mut out = Vec::new();
    while let Some(row) = sim.step() {
        if row.t >= seconds - 1e-9 {
            break;
        }
        let tau = [row.tau_right, row.tau_left];
        out.push(Sample::measured(
            out.len() as u64,
            row.t,
            sim.measured(),
            tau,
        ));
    }
    assert_eq!(sim.fell_at(), None, "the robot fell during the recording");
    out
}

pub fn true_value(p: Param) -> f64 {
    let t = truth();
    match p {
        Param::Jr => t.jr,
        Param::MpL => t.mp * t.l,
        Param::I => t.jp + t.mp * t.l * t.l,
        Param::JDelta => t.j_delta,
        Param::KRight => DRIVETRAIN.torque_scale[0],
        Param::KLeft => DRIVETRAIN.torque_scale[1],
        Param::B => DRIVETRAIN.viscous_nm_s_per_rad,
    }
}

/// The wheel's inertia measured to 2 %: the anchor that fixes the scale.
pub fn measured_jr() -> Anchor {
    Anchor {
        kind: AnchorKind::WheelInertia,
        value: truth().jr,
        rel_sd: 0.02,
    }
}
