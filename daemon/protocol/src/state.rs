//! The wire enums: what `Status::state` and `Status::iic_state` hold, and
//! the axis a `Command` addresses.

use core::fmt;

/// A number on the wire that names no variant of the enum it should be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownValue {
    /// The enum the value was meant for.
    pub of: &'static str,
    pub value: u32,
}

impl fmt::Display for UnknownValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} is no {}", self.value, self.of)
    }
}

impl std::error::Error for UnknownValue {}

/// Declares a `#[repr(u32)]` wire enum with its names and `TryFrom<u32>`.
macro_rules! wire_enum {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $value:literal => $text:literal),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$vdoc])* $variant = $value),*
        }

        impl $name {
            /// Every variant, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$variant),*];

            /// The lower-case name tools print.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text),*
                }
            }
        }

        impl TryFrom<u32> for $name {
            type Error = $crate::UnknownValue;

            fn try_from(value: u32) -> Result<Self, $crate::UnknownValue> {
                match value {
                    $($value => Ok($name::$variant),)*
                    _ => Err($crate::UnknownValue { of: stringify!($name), value }),
                }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

wire_enum! {
    /// The daemon's lifecycle (as ros2_control's managed nodes, with a fault state).
    State {
        /// Profile not yet loaded or refused.
        Unconfigured = 0 => "unconfigured",
        /// Designed and checked, hardware open, outputs safe, loop not yet running.
        Inactive = 1 => "inactive",
        /// The loop controls the stage.
        Active = 2 => "active",
        /// A fault drove the outputs safe; the reason is kept. Left by the
        /// `clear-fault` request (or a restart).
        Fault = 3 => "fault",
        /// Ramping the outputs to their safe values before exit.
        Stopping = 4 => "stopping",
    }
}

wire_enum! {
    /// What a nanopositioner's IIC learner is doing.
    LearnerState {
        Identifying = 0 => "identifying",
        Learning = 1 => "learning",
        /// Learning switched off by request: the feed-forward stays as it is.
        Off = 2 => "off",
        /// A diverging iteration was rolled back, or identification failed:
        /// new gains (or a reset) resume.
        Halted = 3 => "halted",
        /// Learning goes on, but made no progress: over `iic.stall_iterations`
        /// iterations the best error fell by less than 1 %, and it is still
        /// above half the first trial's (a learner that converged has at
        /// least halved it). New gains, a reset or more excitation may help.
        Stalled = 4 => "stalled",
        /// A three-axis stage identifies one axis at a time with the others
        /// held still: this axis waits for its turn (or for the others to
        /// finish before all start learning together).
        Waiting = 5 => "waiting",
    }
}

wire_enum! {
    /// The axis a request addresses (`Command::axis`); a stage with one axis has x only.
    Axis {
        X = 0 => "x",
        Y = 1 => "y",
        Z = 2 => "z",
    }
}

impl Axis {
    /// The axis's index: its DAC channel and its place among the station's axes.
    pub fn index(self) -> usize {
        self as usize
    }
}

pub(crate) use wire_enum;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_state_round_trips_and_unknown_numbers_are_refused() {
        for &s in State::ALL {
            assert_eq!(State::try_from(s as u32), Ok(s));
        }
        for &s in LearnerState::ALL {
            assert_eq!(LearnerState::try_from(s as u32), Ok(s));
        }
        assert_eq!(State::try_from(5), Err(UnknownValue { of: "State", value: 5 }));
        assert!(LearnerState::try_from(6).is_err());
        assert_eq!(Axis::try_from(2), Ok(Axis::Z));
        assert!(Axis::try_from(3).is_err());
    }
}
