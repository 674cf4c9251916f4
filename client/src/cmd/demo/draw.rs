//! Executing skills on mimicd and capturing what happened: straight-line moves, runs with their
//! telemetry, and the drawn path (the TCP path while the pen tip touches the sheet).

use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_promp::task_space::pose_from_task;
use mimic_promp::ProMp;
use mimic_shm_schema::{ExecState, RejectCode};
use nalgebra::UnitQuaternion;

use crate::ipc::{daemon_alive, ClientError, DaemonClient, RunRequest, RunResult, TelemetryStream};

/// How long any single motion may take in wall time before the demo gives up.
pub const MOTION_TIMEOUT: Duration = Duration::from_secs(120);

/// One telemetry sample of an executing skill, reduced to what the demos use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Daemon tick.
    pub tick: u64,
    /// Phase in [0, 1].
    pub phase: f64,
    /// Actual TCP position (m).
    pub tcp: [f64; 3],
    /// Target TCP position (m).
    pub target: [f64; 3],
}

/// A run and its executing-phase telemetry.
#[derive(Debug, Clone)]
pub struct Executed {
    /// The daemon's result.
    pub result: RunResult,
    /// Executing-phase samples in tick order.
    pub samples: Vec<Sample>,
    /// Executing ticks whose sample the client did not receive (buffer overrun).
    pub missed: u64,
}

/// Start pose (x, y, z, qw, qx, qy, qz) of a ProMP's mean at phase 0, shifted by `offset`.
pub fn start_pose(p: &ProMp, q_ref: &UnitQuaternion<f64>, offset: [f64; 3]) -> [f64; 7] {
    pose_at(p, q_ref, offset, 0.0)
}

/// Pose of a ProMP's mean at phase `z`, shifted by `offset`.
pub fn pose_at(p: &ProMp, q_ref: &UnitQuaternion<f64>, offset: [f64; 3], z: f64) -> [f64; 7] {
    let y = p.mean_at(z);
    let (pos, q) = pose_from_task(y.as_slice(), q_ref);
    [
        pos.x + offset[0],
        pos.y + offset[1],
        pos.z + offset[2],
        q.w,
        q.i,
        q.j,
        q.k,
    ]
}

/// Drains the telemetry buffer into `out` (samples of `run_id` while executing).
fn drain(stream: &TelemetryStream, run_id: u64, out: &mut Vec<Sample>) -> Result<(), ClientError> {
    while let Some(t) = stream.try_recv()? {
        if t.run_id == run_id && t.state == ExecState::Executing.code() {
            out.push(Sample {
                tick: t.tick,
                phase: t.phase,
                tcp: [t.tcp_actual[0], t.tcp_actual[1], t.tcp_actual[2]],
                target: [t.tcp_target[0], t.tcp_target[1], t.tcp_target[2]],
            });
        }
    }
    Ok(())
}

/// Waits for run `run_id` to finish while draining telemetry (so the buffer never overflows).
pub fn wait_collect(
    client: &mut DaemonClient,
    stream: Option<&TelemetryStream>,
    run_id: u64,
    timeout: Duration,
) -> Result<(RunResult, Vec<Sample>), ClientError> {
    let deadline = Instant::now() + timeout;
    let mut samples = Vec::new();
    let mut last_alive = Instant::now();
    loop {
        if let Some(s) = stream {
            drain(s, run_id, &mut samples)?;
        }
        match client.wait_finished(run_id, Duration::from_millis(2)) {
            Ok(r) => {
                if let Some(s) = stream {
                    // Samples of the last ticks may arrive just after the event.
                    let t_end = Instant::now() + Duration::from_millis(20);
                    while Instant::now() < t_end {
                        drain(s, run_id, &mut samples)?;
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                return Ok((r, samples));
            }
            Err(ClientError::Timeout { .. }) => {}
            Err(e) => return Err(e),
        }
        if last_alive.elapsed() > Duration::from_millis(500) {
            last_alive = Instant::now();
            if !daemon_alive(client.instance()) {
                return Err(ClientError::NoDaemon {
                    instance: client.instance().to_string(),
                });
            }
        }
        if Instant::now() >= deadline {
            return Err(ClientError::Timeout {
                instance: client.instance().to_string(),
                what: "run completion",
                timeout,
            });
        }
    }
}

/// Sends a motion request, retrying for up to 1 s while the daemon still reports the previous
/// motion as running (its state snapshot can lag the finished event by a few ticks).
pub fn send_when_ready<T>(
    mut send: impl FnMut() -> Result<T, ClientError>,
) -> Result<T, ClientError> {
    let deadline = Instant::now() + Duration::from_secs(1);
    loop {
        match send() {
            Err(ClientError::Rejected {
                code: RejectCode::Busy,
                ..
            }) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(2));
            }
            r => return r,
        }
    }
}

/// A straight-line move to `pose` (x, y, z[, qw, qx, qy, qz]), waited for.
pub fn move_to(client: &mut DaemonClient, pose: &[f64]) -> anyhow::Result<RunResult> {
    let ack = send_when_ready(|| client.move_to(pose, 0.0))
        .with_context(|| format!("linear move to {pose:.3?}"))?;
    let (r, _) = wait_collect(client, None, ack.run_id, MOTION_TIMEOUT)
        .with_context(|| format!("linear move to {pose:.3?}"))?;
    Ok(r)
}

/// Runs a skill (after the daemon's feasibility check) and collects its executing telemetry.
pub fn run_skill(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    req: &RunRequest,
) -> anyhow::Result<Executed> {
    let ack = send_when_ready(|| client.run(req))
        .with_context(|| format!("running skill {}", req.skill))?;
    let (result, samples) = wait_collect(client, Some(stream), ack.run_id, MOTION_TIMEOUT)
        .with_context(|| format!("running skill {}", req.skill))?;
    let expected = result.ticks;
    let missed = expected.saturating_sub(samples.len() as u64);
    Ok(Executed {
        result,
        samples,
        missed,
    })
}

/// The drawn path: actual TCP positions (x, y) while the tip is within `tol` of the surface `z0`.
pub fn drawn_path(samples: &[Sample], z0: f64, tol: f64) -> Vec<[f64; 2]> {
    samples
        .iter()
        .filter(|s| (s.tcp[2] - z0).abs() <= tol)
        .map(|s| [s.tcp[0], s.tcp[1]])
        .collect()
}

/// Distance from `p` to the polyline `line` (segments between consecutive points).
pub fn point_to_polyline(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    if line.len() == 1 {
        return ((p[0] - line[0][0]).powi(2) + (p[1] - line[0][1]).powi(2)).sqrt();
    }
    let mut best = f64::INFINITY;
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let s = if len2 > 0.0 {
            (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (cx, cy) = (a[0] + s * dx - p[0], a[1] + s * dy - p[1]);
        best = best.min(cx * cx + cy * cy);
    }
    best.sqrt()
}

/// RMS over the points of `path` of their distance to the polyline `line`; `None` if either is empty.
pub fn rms_to_polyline(path: &[[f64; 2]], line: &[[f64; 2]]) -> Option<f64> {
    if path.is_empty() || line.is_empty() {
        return None;
    }
    let s: f64 = path
        .iter()
        .map(|p| point_to_polyline(*p, line).powi(2))
        .sum();
    Some((s / path.len() as f64).sqrt())
}

/// Evenly spaced phases on [0, 1].
pub fn phases(n: usize) -> Vec<f64> {
    (0..n).map(|i| i as f64 / (n.max(2) - 1) as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_distance_known_answers() {
        let line = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]];
        assert!((point_to_polyline([0.5, 0.2], &line) - 0.2).abs() < 1e-12);
        assert!((point_to_polyline([1.3, 0.5], &line) - 0.3).abs() < 1e-12);
        assert!((point_to_polyline([-3.0, 4.0], &line) - 5.0).abs() < 1e-12);
        let rms = rms_to_polyline(&[[0.5, 0.1], [0.5, -0.3]], &line).unwrap();
        assert!((rms - (0.05f64).sqrt()).abs() < 1e-12);
        assert!(rms_to_polyline(&[], &line).is_none());
    }

    #[test]
    fn drawn_path_keeps_only_touching_samples() {
        let s = |z: f64| Sample {
            tick: 0,
            phase: 0.0,
            tcp: [0.5, 0.0, z],
            target: [0.5, 0.0, z],
        };
        let path = drawn_path(
            &[s(0.0002), s(0.0011), s(0.0013), s(-0.0007)],
            0.0002,
            0.001,
        );
        assert_eq!(path.len(), 3);
    }
}
