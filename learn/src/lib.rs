//! Demonstrations → task-space TCP trajectories in the robot frame.
