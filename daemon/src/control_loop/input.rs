//! What the loop is handed besides the bus, and its recorded form (the state sample's
//! `input`, `input_v`, `input_omega`), both ways: the loop records what it was handed, and a
//! replay hands it again.

use ipc_types::LoopInput;

use crate::safety::Request;

/// An input from the command thread, already validated against the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    Request(Request),
    /// Track (v, ω) from the current reference pose.
    SetVelocity {
        v: f64,
        omega: f64,
    },
}

impl Input {
    /// The recorded form of a period's input: its kind and, for a velocity, (v, ω).
    pub fn recorded(input: Option<Input>) -> (LoopInput, f64, f64) {
        match input {
            None => (LoopInput::None, 0.0, 0.0),
            Some(Input::Request(r)) => (
                match r {
                    Request::Arm => LoopInput::Arm,
                    Request::Disarm => LoopInput::Disarm,
                    Request::EStop => LoopInput::EStop,
                    Request::Stop => LoopInput::Stop,
                },
                0.0,
                0.0,
            ),
            Some(Input::SetVelocity { v, omega }) => (LoopInput::SetVelocity, v, omega),
        }
    }

    /// The input a period was handed, from its recorded form.
    pub fn from_recorded(kind: LoopInput, v: f64, omega: f64) -> Option<Input> {
        match kind {
            LoopInput::None => None,
            LoopInput::Arm => Some(Input::Request(Request::Arm)),
            LoopInput::Disarm => Some(Input::Request(Request::Disarm)),
            LoopInput::EStop => Some(Input::Request(Request::EStop)),
            LoopInput::Stop => Some(Input::Request(Request::Stop)),
            LoopInput::SetVelocity => Some(Input::SetVelocity { v, omega }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_input_survives_its_recorded_form() {
        let inputs = [
            None,
            Some(Input::Request(Request::Arm)),
            Some(Input::Request(Request::Disarm)),
            Some(Input::Request(Request::EStop)),
            Some(Input::Request(Request::Stop)),
            Some(Input::SetVelocity {
                v: 0.25,
                omega: -0.5,
            }),
        ];
        for input in inputs {
            let (kind, v, omega) = Input::recorded(input);
            assert_eq!(Input::from_recorded(kind, v, omega), input);
        }
        assert_eq!(
            inputs.len(),
            LoopInput::ALL.len(),
            "every recorded kind is an input"
        );
    }
}
