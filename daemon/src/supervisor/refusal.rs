//! Why the daemon refuses a request: one type for every refusal, from the schema's checks to
//! the feasibility dry run.

use mimic_shm_schema::{RejectCode, SchemaError};

use crate::feasibility::Infeasible;

/// A refused request: the wire code, a sentence for the client, and for an infeasible motion the
/// first phase that fails.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// Machine-readable reason.
    pub code: RejectCode,
    /// What is wrong and what to do, for a person.
    pub why: String,
    /// The first infeasible phase of a motion, in [0, 1].
    pub phase: Option<f64>,
}

impl Refusal {
    /// A refusal without a phase.
    pub fn new(code: RejectCode, why: impl Into<String>) -> Refusal {
        Refusal {
            code,
            why: why.into(),
            phase: None,
        }
    }

    /// The real-time loop's command queue had no room.
    pub fn queue_full() -> Refusal {
        Refusal::new(
            RejectCode::Busy,
            "the real-time command queue is full; retry",
        )
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.why)
    }
}

impl std::error::Error for Refusal {}

impl From<SchemaError> for Refusal {
    fn from(e: SchemaError) -> Refusal {
        Refusal::new(e.code(), e.to_string())
    }
}

impl From<Infeasible> for Refusal {
    fn from(e: Infeasible) -> Refusal {
        Refusal {
            code: RejectCode::Infeasible,
            why: e.to_string(),
            phase: Some(e.phase),
        }
    }
}
