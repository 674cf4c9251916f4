//! The mimicd control daemon as a library: real-time loop, executor, IK, supervisor.
