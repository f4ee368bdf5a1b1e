//! The interface the offline simulator drives, so that the paper's controller and the baselines
//! it is compared with run in the same loop.

use crate::controller::{ControlOutput, Controller, Measurement};
use crate::kinematics::RefSample;

/// A tracking controller: one control period from a measurement and the reference sample, giving
/// the wheel torques to apply until the next period.
pub trait TrackingLaw {
    /// One control period of the nominal length.
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput;
    /// One control period `dt` seconds after the previous one (the measured step of
    /// `control::period_timing`). A law that integrates over the nominal step alone keeps the
    /// default, which ignores `dt`.
    fn step_timed(&mut self, m: &Measurement, r: &RefSample, dt: f64) -> ControlOutput {
        let _ = dt;
        self.step(m, r)
    }
    /// The control period h, s.
    fn period(&self) -> f64;
    /// Forgets the past (integrators, observer, previous commands).
    fn reset(&mut self);
}

impl TrackingLaw for Controller {
    fn step(&mut self, m: &Measurement, r: &RefSample) -> ControlOutput {
        Controller::step(self, m, r)
    }

    fn step_timed(&mut self, m: &Measurement, r: &RefSample, dt: f64) -> ControlOutput {
        Controller::step_timed(self, m, r, dt)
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

    fn step_timed(&mut self, m: &Measurement, r: &RefSample, dt: f64) -> ControlOutput {
        (**self).step_timed(m, r, dt)
    }

    fn period(&self) -> f64 {
        (**self).period()
    }

    fn reset(&mut self) {
        (**self).reset()
    }
}
