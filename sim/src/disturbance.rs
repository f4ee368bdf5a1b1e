//! The disturbance D(t) of the model (1): what the offline runs push the robot with.

/// The disturbance D(t) added to the accelerations of (1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Disturbance {
    None,
    /// The paper's §IV: d1 = −0.2 sin 0.6t, d2 = −0.5 cos 0.8t, d3 = −0.3 sin 0.5t, times `scale`.
    Paper {
        scale: f64,
    },
    Constant([f64; 3]),
    /// Zero until `at_s`, then `d`.
    Step {
        at_s: f64,
        d: [f64; 3],
    },
}

impl Disturbance {
    pub fn at(&self, t: f64) -> [f64; 3] {
        match *self {
            Disturbance::None => [0.0; 3],
            Disturbance::Paper { scale } => [
                -0.2 * scale * (0.6 * t).sin(),
                -0.5 * scale * (0.8 * t).cos(),
                -0.3 * scale * (0.5 * t).sin(),
            ],
            Disturbance::Constant(d) => d,
            Disturbance::Step { at_s, d } => {
                if t >= at_s {
                    d
                } else {
                    [0.0; 3]
                }
            }
        }
    }
}
