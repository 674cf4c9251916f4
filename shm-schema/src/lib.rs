//! Message types for the mimic services.
