//! Why an identification could not be made.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum IdentifyError {
    #[error("no samples in Running mode{window}: the robot never balanced in the recording")]
    NoRunningSamples { window: String },
    #[error(
        "too few usable samples: {usable} in contiguous Running stretches of at least {per_segment} \
         samples (the filter's settling at both ends plus rows); {needed} needed in all: \
         record longer, or lower --cutoff-hz"
    )]
    TooFewSamples {
        usable: usize,
        per_segment: usize,
        needed: usize,
    },
    #[error("the samples' time stamps do not increase (median step {step_s} s)")]
    BadTimeStamps { step_s: f64 },
    #[error(
        "cutoff {cutoff_hz} Hz with a {order}th-order filter is not usable at {sample_hz} Hz \
         sampling (an even order >= 2, a cutoff between 0 and {nyquist_hz} Hz)",
        nyquist_hz = sample_hz / 2.0
    )]
    BadFilter {
        cutoff_hz: f64,
        order: usize,
        sample_hz: f64,
    },
    #[error("the measured parameter {name} must be finite and > 0 (got {value})")]
    BadKnown { name: &'static str, value: f64 },
    #[error("the scale anchor {name} must be finite and > 0, its relative sd finite and > 0 (got {value} ± {rel_sd})")]
    BadAnchor {
        name: &'static str,
        value: f64,
        rel_sd: f64,
    },
    #[error(
        "the regression is singular (smallest singular value {ratio:e} of the largest): the \
         recording does not excite the robot; record it under an excitation reference"
    )]
    Singular { ratio: f64 },
}
