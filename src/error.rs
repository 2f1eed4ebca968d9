//! How a command ended, mapped to the process exit code in `main`.

/// Result of a command that did not fail outright.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything was processed (exit code 0).
    Ok,
    /// The command finished but skipped data (dropped packets, corrupt messages, …):
    /// exit code 3. The command has already said what it skipped and why.
    DataLoss,
}

impl Outcome {
    /// `DataLoss` when `lost > 0`.
    pub fn from_lost(lost: u64) -> Self {
        if lost > 0 {
            Outcome::DataLoss
        } else {
            Outcome::Ok
        }
    }

    /// The worse of two outcomes.
    pub fn and(self, other: Outcome) -> Outcome {
        if self == Outcome::DataLoss || other == Outcome::DataLoss {
            Outcome::DataLoss
        } else {
            Outcome::Ok
        }
    }
}

/// Exit codes, documented in the README.
pub mod exit {
    pub const OK: i32 = 0;
    pub const ERROR: i32 = 1;
    pub const USAGE: i32 = 2;
    pub const DATA_LOSS: i32 = 3;
}

/// An error and its causes, outermost first, joined by ": " (each cause once: the messages
/// of this crate's errors do not repeat their source).
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}
