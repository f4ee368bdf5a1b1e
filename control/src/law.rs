//! The interface the offline simulator drives, so that the paper's controller and the baselines
//! it is compared with run in the same loop.

use crate::controller::{ControlOutput, Controller, Measurement};
use crate::kinematics::RefSample;

/// A tracking controller: one control period from a measurement and the reference sample, giving
/// the wheel torques to apply until the next period.
pub trait TrackingLaw {
    /// One control period.
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput;
    /// The control period h, s.
    fn period(&self) -> f64;
    /// Forgets the past (integrators, observer, previous commands).
    fn reset(&mut self);
}

impl TrackingLaw for Controller {
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput {
        Controller::step(self, m, r)
    }

    fn period(&self) -> f64 {
        Controller::period(self)
    }

    fn reset(&mut self) {
        Controller::reset(self)
    }
}

impl<T: TrackingLaw + ?Sized> TrackingLaw for Box<T> {
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput {
        (**self).step(m, r)
    }

    fn period(&self) -> f64 {
        (**self).period()
    }

    fn reset(&mut self) {
        (**self).reset()
    }
}
