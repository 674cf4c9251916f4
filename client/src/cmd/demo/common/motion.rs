//! Executing on mimicd and capturing what happened: straight-line moves, gripper commands and
//! skill runs with their executing-phase telemetry.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_promp::task_space::pose_from_task;
use mimic_promp::ProMp;
use mimic_shm_schema::{ExecState, RejectCode, TelemetryMsg};
use nalgebra::UnitQuaternion;

use crate::ipc::{
    daemon_alive, ClientError, DaemonClient, RunAck, RunRequest, RunResult, TelemetryStream,
};
use crate::recorder::{TargetPath, TelemetryRecorder};

/// How long any single motion may take in wall time before the demo gives up.
pub const MOTION_TIMEOUT: Duration = Duration::from_secs(120);

/// One telemetry sample of an executing skill, reduced to what the demos use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Daemon tick.
    pub tick: u64,
    /// Simulated time (s).
    pub sim_time: f64,
    /// Joint positions q1..q7 (rad): what a video of the run shows.
    pub q: [f64; 7],
    /// Phase in [0, 1].
    pub phase: f64,
    /// Actual TCP position (m).
    pub tcp: [f64; 3],
    /// Target TCP position (m).
    pub target: [f64; 3],
    /// Position of the scene's object (m; zeros when the scene has none).
    pub object: [f64; 3],
    /// Gripper opening (m).
    pub gripper_width_m: f64,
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

/// The tool pointing straight down, fingers closing along the world y axis: the arm's home
/// orientation in both scenes ([`mimic_learn::io::TOOL_DOWN`] as a nalgebra quaternion).
pub fn tool_down() -> UnitQuaternion<f64> {
    let q = mimic_learn::io::TOOL_DOWN;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z))
}

/// Start pose (wire layout, [`mimic_sim::pose`]) of a ProMP's mean at phase 0, shifted by `offset`.
pub fn start_pose(p: &ProMp, q_ref: &UnitQuaternion<f64>, offset: [f64; 3]) -> [f64; 7] {
    pose_at(p, q_ref, offset, 0.0)
}

/// Pose (wire layout) of a ProMP's mean at phase `z`, shifted by `offset`.
pub fn pose_at(p: &ProMp, q_ref: &UnitQuaternion<f64>, offset: [f64; 3], z: f64) -> [f64; 7] {
    let (pos, q) = pose_from_task(p.mean_at(z).as_slice(), q_ref);
    mimic_sim::pose::pose7_at(
        [pos.x + offset[0], pos.y + offset[1], pos.z + offset[2]],
        &q,
    )
}

/// Drains the telemetry buffer into `out` (samples of `run_id` while executing) and, when
/// recording, every sample of `run_id` into `raw`.
fn drain(
    stream: &TelemetryStream,
    run_id: u64,
    out: &mut Vec<Sample>,
    mut raw: Option<&mut Vec<TelemetryMsg>>,
) -> Result<(), ClientError> {
    while let Some(t) = stream.try_recv()? {
        if let Some(raw) = raw.as_deref_mut() {
            if t.run_id == run_id {
                raw.push(t);
            }
        }
        if t.run_id == run_id && t.state == ExecState::Executing.code() {
            out.push(Sample {
                tick: t.tick,
                sim_time: t.sim_time,
                q: t.q,
                phase: t.phase,
                tcp: [t.tcp_actual[0], t.tcp_actual[1], t.tcp_actual[2]],
                target: [t.tcp_target[0], t.tcp_target[1], t.tcp_target[2]],
                object: t.object_pos,
                gripper_width_m: t.gripper_width_m,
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
    raw: Option<&mut Vec<TelemetryMsg>>,
) -> Result<(RunResult, Vec<Sample>), ClientError> {
    wait_collect_with(client, stream, run_id, timeout, raw, |_, _| Ok(()))
}

/// [`wait_collect`] (the raw messages into `raw` for a recording), calling `during` with the samples so far after each drain (to change the
/// run while it moves).
pub fn wait_collect_with(
    client: &mut DaemonClient,
    stream: Option<&TelemetryStream>,
    run_id: u64,
    timeout: Duration,
    mut raw: Option<&mut Vec<TelemetryMsg>>,
    mut during: impl FnMut(&mut DaemonClient, &[Sample]) -> Result<(), ClientError>,
) -> Result<(RunResult, Vec<Sample>), ClientError> {
    let deadline = Instant::now() + timeout;
    let mut samples = Vec::new();
    let mut last_alive = Instant::now();
    loop {
        if let Some(s) = stream {
            drain(s, run_id, &mut samples, raw.as_deref_mut())?;
            during(client, &samples)?;
        }
        match client.wait_finished(run_id, Duration::from_millis(2)) {
            Ok(r) => {
                if let Some(s) = stream {
                    // Samples of the last ticks may arrive just after the event.
                    let t_end = Instant::now() + Duration::from_millis(20);
                    while Instant::now() < t_end {
                        drain(s, run_id, &mut samples, raw.as_deref_mut())?;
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

/// A straight-line move to `pose` (x, y, z[, qw, qx, qy, qz]) in the daemon's default time,
/// waited for.
pub fn move_to(client: &mut DaemonClient, pose: &[f64]) -> anyhow::Result<RunResult> {
    move_to_in(client, pose, 0.0)
}

/// [`move_to`] taking `duration_s` seconds (0: the daemon's default).
pub fn move_to_in(
    client: &mut DaemonClient,
    pose: &[f64],
    duration_s: f64,
) -> anyhow::Result<RunResult> {
    let ack = send_when_ready(|| client.move_to(pose, duration_s))
        .with_context(|| format!("linear move to {pose:.3?}"))?;
    let (r, _) = wait_collect(client, None, ack.run_id, MOTION_TIMEOUT, None)
        .with_context(|| format!("linear move to {pose:.3?}"))?;
    Ok(r)
}

/// Runs a skill (after the daemon's feasibility check) and collects its executing telemetry.
pub fn run_skill(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    req: &RunRequest,
    record: Option<(&mut RunRecorder, Option<TargetPath<'_>>)>,
) -> anyhow::Result<Executed> {
    let ack = send_when_ready(|| client.run(req))
        .with_context(|| format!("running skill {}", req.skill))?;
    collect(client, stream, &ack, &req.skill, record)
}

/// Waits for the accepted run `ack` of skill `skill` and collects its executing telemetry.
/// With `record`, the run's telemetry (approach, execution, hold) is written to one MCAP file
/// once it has finished, with the target drawn when one is given.
pub fn collect(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    ack: &RunAck,
    skill: &str,
    record: Option<(&mut RunRecorder, Option<TargetPath<'_>>)>,
) -> anyhow::Result<Executed> {
    let mut raw = Vec::new();
    let (result, samples) = wait_collect(
        client,
        Some(stream),
        ack.run_id,
        MOTION_TIMEOUT,
        record.is_some().then_some(&mut raw),
    )
    .with_context(|| format!("running skill {skill}"))?;
    if let Some((recorder, target)) = record {
        recorder.write(&result, &raw, target.as_ref())?;
    }
    let expected = result.ticks;
    let missed = expected.saturating_sub(samples.len() as u64);
    Ok(Executed {
        result,
        samples,
        missed,
    })
}

/// The `--record` flag of every demo.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct RecordRuns {
    /// Write one MCAP recording per skill run (Foxglove's schemas) into OUT/runs/.
    #[arg(long)]
    pub record: bool,
}

impl RecordRuns {
    /// The recorder of a demo writing into `out`, on `scene`, when `--record` is given.
    pub fn recorder(&self, out: &Path, scene: &str) -> anyhow::Result<Option<RunRecorder>> {
        self.record
            .then(|| RunRecorder::new(&out.join("runs"), scene))
            .transpose()
    }

    /// The files a recorder wrote (none without one).
    pub fn files(recorder: Option<&RunRecorder>) -> Vec<String> {
        recorder.map_or_else(Vec::new, |r| {
            r.files.iter().map(|p| p.display().to_string()).collect()
        })
    }
}

/// `mimic demo … --record`: one MCAP recording per skill run (`run_NNN_SKILL.mcap`) in a
/// folder, written from the run's telemetry once the run has finished, so recording does not
/// hold up the telemetry the demo reads.
pub struct RunRecorder {
    dir: PathBuf,
    model: PathBuf,
    /// The files written, in run order.
    pub files: Vec<PathBuf>,
}

impl RunRecorder {
    /// Recordings into `dir` (created), link frames from the forward kinematics of `scene`.
    pub fn new(dir: &Path, scene: &str) -> anyhow::Result<RunRecorder> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the recordings folder {}", dir.display()))?;
        Ok(RunRecorder {
            dir: dir.to_path_buf(),
            model: mimic_sim::scene_path(scene)?,
            files: Vec::new(),
        })
    }

    /// Writes one run: its samples, the target and the run's result as a log line at its last
    /// sample.
    pub fn write(
        &mut self,
        result: &RunResult,
        samples: &[TelemetryMsg],
        target: Option<&TargetPath<'_>>,
    ) -> anyhow::Result<PathBuf> {
        let path = self
            .dir
            .join(format!("run_{:03}_{}.mcap", result.run_id, result.skill));
        let mut rec = TelemetryRecorder::create(&path, &self.model)?;
        if let Some(t) = target {
            rec.set_target(t);
        }
        for s in samples {
            rec.tick(s)?;
        }
        rec.log_result(result)?;
        rec.finish()?;
        self.files.push(path.clone());
        Ok(path)
    }
}

/// Sets the gripper opening to `width` (m) and waits until the fingers stop moving (at the
/// width, or stalled on an object); returns the opening they stopped at.
pub fn gripper(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    width: f64,
) -> anyhow::Result<f64> {
    send_when_ready(|| client.gripper(width)).with_context(|| format!("gripper to {width} m"))?;
    wait_gripper(stream)
}

/// Waits until the fingers stop moving: opening unchanged by 0.05 mm over 0.1 s of simulated time.
fn wait_gripper(stream: &TelemetryStream) -> anyhow::Result<f64> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut anchor = stream.latest()?;
    loop {
        let t = stream.latest()?;
        if (t.gripper_width_m - anchor.gripper_width_m).abs() > 5e-5 {
            anchor = t;
        } else if t.sim_time - anchor.sim_time >= 0.1 {
            return Ok(t.gripper_width_m);
        }
        if Instant::now() >= deadline {
            anyhow::bail!("the gripper did not come to rest within 20 s");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tool_down_points_the_tool_at_the_table() {
        let z = tool_down() * nalgebra::Vector3::z();
        assert!((z - nalgebra::Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }
}
