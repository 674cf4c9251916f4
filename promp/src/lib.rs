//! Probabilistic Movement Primitives in task space.
