//! Telemetry to MCAP in Foxglove's schemas ([`mimic_mcap`]): every tick becomes the link frames
//! (the project's forward kinematics of the measured joint angles), the joint states, the actual
//! and commanded TCP poses and the per-tick values; events become `foxglove.Log` lines; a skill's
//! ProMP becomes its mean path and ±2σ band (`foxglove.SceneUpdate`). Log times are the
//! simulated time the telemetry carries, so a recording replays on the daemon's own clock.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mimic_mcap::channel::{TCP_FRAME, TCP_TARGET_FRAME, WORLD_FRAME};
use mimic_mcap::message::{
    Color, FrameTransform, FrameTransforms, JointState, JointStates, LinePrimitive, Log, LogLevel,
    Pose, PoseInFrame, SceneEntity, SceneUpdate, SpherePrimitive, Telemetry, Timestamp, Vector3,
    LINE_STRIP,
};
use mimic_mcap::writer::MessageCounts;
use mimic_mcap::{log_time_ns, Channel, Recording};
use mimic_promp::ProMp;
use mimic_shm_schema::{EventKind, EventMsg, ExecState, TelemetryMsg};
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{kinematics, BodyId, Data, Model};
use nalgebra::{UnitQuaternion, Vector3 as NVector3};

/// Phases at which the ProMP's mean path and band are drawn.
pub const TARGET_SAMPLES: usize = 200;
/// Half-width of the drawn band in standard deviations (the figures' ±2σ).
pub const BAND_SIGMAS: f64 = 2.0;
/// How often the target path is written again (ticks), so a player that seeks into the
/// middle of a recording still shows it.
pub const TARGET_REPEAT_TICKS: u64 = 1000;

/// Name of the daemon in the `foxglove.Log` lines.
const LOG_NAME: &str = "mimicd";

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecordSummary {
    /// The file.
    pub file: PathBuf,
    /// Telemetry ticks recorded.
    pub ticks: u64,
    /// First and last tick recorded.
    pub first_tick: Option<u64>,
    /// Last tick recorded.
    pub last_tick: Option<u64>,
    /// Places where the tick did not follow the previous one by the stream's step (samples lost).
    pub gaps: u64,
    /// Events recorded.
    pub events: u64,
    /// Messages per topic.
    pub messages: MessageCounts,
}

/// The bodies drawn as frames, with their names.
fn frame_bodies(model: &Model) -> anyhow::Result<Vec<(&'static str, BodyId)>> {
    panda::LINK_NAMES
        .iter()
        .chain(&[
            panda::HAND_BODY,
            panda::LEFT_FINGER_BODY,
            panda::RIGHT_FINGER_BODY,
        ])
        .map(|&name| {
            model
                .body(name)
                .map(|b| (name, b))
                .with_context(|| format!("the model has no body {name:?}"))
        })
        .collect()
}

/// A skill's target drawn into a recording: its ProMP and the name it runs under.
pub struct TargetPath<'a> {
    /// The skill's name (the scene entity's id).
    pub name: &'a str,
    /// Its ProMP (positions are its first three dimensions, in the robot frame).
    pub promp: &'a ProMp,
    /// Shift of the whole path (a run's `--offset`), metres.
    pub offset: [f64; 3],
}

/// Writes telemetry, events and targets into one MCAP file.
pub struct TelemetryRecorder {
    rec: Recording,
    path: PathBuf,
    model: Model,
    data: Data,
    arm: Arm,
    bodies: Vec<(&'static str, BodyId)>,
    /// The target path, written at the first tick and every [`TARGET_REPEAT_TICKS`].
    target: Option<SceneUpdate>,
    last: Option<(u64, u64)>,
    first_tick: Option<u64>,
    ticks: u64,
    gaps: u64,
    events: u64,
    /// Ticks between consecutive samples of the stream (1 locally; a bridge's downsampling).
    tick_step: u64,
}

impl TelemetryRecorder {
    /// A recording into `path` (replaced if it exists), with the forward kinematics of `model`
    /// (a scene with the project's Panda: the daemon's, or `panda.xml`).
    pub fn create(path: &Path, model: &Path) -> anyhow::Result<TelemetryRecorder> {
        let m = Model::from_xml(model).with_context(|| format!("loading {}", model.display()))?;
        let arm = Arm::new(&m).context("the model does not contain the project's Panda")?;
        let bodies = frame_bodies(&m)?;
        let data = Data::new(&m)?;
        let rec = Recording::create(path)?;
        Ok(TelemetryRecorder {
            rec,
            path: path.to_path_buf(),
            model: m,
            data,
            arm,
            bodies,
            target: None,
            last: None,
            first_tick: None,
            ticks: 0,
            gaps: 0,
            events: 0,
            tick_step: 1,
        })
    }

    /// Draws `target`'s mean path and ±[`BAND_SIGMAS`]σ band from the next tick on.
    pub fn set_target(&mut self, target: &TargetPath<'_>) {
        self.target = Some(target_scene(target));
    }

    /// The stream delivers every `step`-th tick (`TelemetryStream::tick_step`), so only a
    /// larger step counts as a gap.
    pub fn set_tick_step(&mut self, step: u64) {
        self.tick_step = step.max(1);
    }

    /// Records one telemetry sample.
    pub fn tick(&mut self, s: &TelemetryMsg) -> anyhow::Result<()> {
        let t_ns = log_time_ns(s.sim_time);
        let stamp = Timestamp::from_nanos(t_ns);
        if let Some((tick, _)) = self.last {
            if s.tick != tick + self.tick_step {
                self.gaps += 1;
            }
        }
        self.first_tick.get_or_insert(s.tick);
        self.last = Some((s.tick, t_ns));
        self.ticks += 1;

        // Link frames: the project's forward kinematics of the measured joint angles and the
        // measured gripper opening (each finger opens half of it).
        self.arm.set_q(&mut self.data, &Vector7::from(s.q));
        let finger =
            (s.gripper_width_m / 2.0).clamp(self.arm.finger_range.0, self.arm.finger_range.1);
        for adr in self.arm.finger_qpos_adr {
            self.data.qpos_mut()[adr] = finger;
        }
        kinematics(&self.model, &mut self.data);
        let world = |child: &str, p: &NVector3<f64>, q: &UnitQuaternion<f64>| {
            let pose = Pose::new(p, q);
            FrameTransform {
                timestamp: stamp,
                parent_frame_id: WORLD_FRAME.to_string(),
                child_frame_id: child.to_string(),
                translation: pose.position,
                rotation: pose.orientation,
            }
        };
        let mut transforms: Vec<FrameTransform> = self
            .bodies
            .iter()
            .map(|&(name, b)| world(name, &self.data.body_pos(b), &self.data.body_quat(b)))
            .collect();
        let (tcp_p, tcp_q) = self.arm.tcp_pose(&self.data);
        transforms.push(world(TCP_FRAME, &tcp_p, &tcp_q));
        let (target_p, target_q) = mimic_sim::pose::from_pose7(&s.tcp_target);
        transforms.push(world(TCP_TARGET_FRAME, &target_p, &target_q));
        self.rec
            .write(Channel::Transforms, t_ns, &FrameTransforms { transforms })?;

        let joints =
            |position: &[f64; panda::NJ], velocity: Option<&[f64; panda::NJ]>| JointStates {
                timestamp: stamp,
                joints: (0..panda::NJ)
                    .map(|j| JointState {
                        name: panda::JOINT_NAMES[j].to_string(),
                        position: position[j],
                        velocity: velocity.map_or(0.0, |v| v[j]),
                    })
                    .collect(),
            };
        self.rec
            .write(Channel::JointStates, t_ns, &joints(&s.q, Some(&s.qd)))?;
        self.rec
            .write(Channel::JointCommands, t_ns, &joints(&s.q_cmd, None))?;

        let (actual_p, actual_q) = mimic_sim::pose::from_pose7(&s.tcp_actual);
        for (channel, p, q) in [
            (Channel::TcpActual, &actual_p, &actual_q),
            (Channel::TcpCommanded, &target_p, &target_q),
        ] {
            let msg = PoseInFrame {
                timestamp: stamp,
                frame_id: WORLD_FRAME.to_string(),
                pose: Pose::new(p, q),
            };
            self.rec.write(channel, t_ns, &msg)?;
        }

        let telemetry = Telemetry {
            timestamp: stamp,
            tick: s.tick,
            run_id: s.run_id,
            state: ExecState::name_of(s.state).to_string(),
            phase: s.phase,
            tracking_error_m: (target_p - actual_p).norm(),
            ik_residual_pos_m: s.ik_residual_pos_m,
            ik_residual_rot_rad: s.ik_residual_rot_rad,
            gripper_width_m: s.gripper_width_m,
            wakeup_lateness_ns: s.wakeup_lateness_ns,
            compute_ns: s.compute_ns,
            dropped: s.dropped,
            object_position: Vector3::from(s.object_pos),
        };
        self.rec.write(Channel::Telemetry, t_ns, &telemetry)?;

        if let Some(scene) = &mut self.target {
            if (self.ticks - 1).is_multiple_of(TARGET_REPEAT_TICKS) {
                for e in &mut scene.entities {
                    e.timestamp = stamp;
                }
                self.rec.write(Channel::Target, t_ns, scene)?;
            }
        }
        Ok(())
    }

    /// Records one event, at the simulated time of its tick (from the last recorded sample
    /// and the model's timestep; events before the first sample are logged at its time).
    pub fn event(&mut self, e: &EventMsg) -> anyhow::Result<()> {
        let t_ns = match self.last {
            Some((tick, t)) => {
                let dt =
                    (self.model.timestep() * mimic_mcap::NANOS_PER_SECOND as f64).round() as i128;
                (t as i128 + (e.tick as i128 - tick as i128) * dt).max(0) as u64
            }
            None => 0,
        };
        let kind = e.event_kind();
        let level = match kind {
            Some(EventKind::Fault | EventKind::Rejected) => LogLevel::Error,
            Some(EventKind::Stopped) | None => LogLevel::Warning,
            Some(_) => LogLevel::Info,
        };
        let mut message = format!(
            "{} run {}",
            kind.map_or("unknown event", EventKind::as_str),
            e.run_id
        );
        let skill = e.skill.to_string_lossy();
        if !skill.is_empty() {
            message.push_str(&format!(" skill {skill}"));
        }
        let detail = e.detail.to_string_lossy();
        if !detail.is_empty() {
            message.push_str(&format!(": {detail}"));
        }
        let log = Log::new(Timestamp::from_nanos(t_ns), level, LOG_NAME, message);
        self.rec.write(Channel::Events, t_ns, &log)?;
        self.events += 1;
        Ok(())
    }

    /// Logs a run's result (from its finished event) at the last recorded sample.
    pub fn log_result(&mut self, r: &crate::ipc::RunResult) -> anyhow::Result<()> {
        let t_ns = self.last.map_or(0, |(_, t)| t);
        let message = format!(
            "finished run {} skill {}: {} ticks, {:.3} s, tracking RMS {:.3} mm (max {:.3} mm), {} overruns, telemetry hash {}",
            r.run_id,
            r.skill,
            r.ticks,
            r.duration_s,
            r.tracking_rms_m * 1e3,
            r.tracking_max_m * 1e3,
            r.overruns,
            r.telemetry_hash
        );
        let log = Log::new(
            Timestamp::from_nanos(t_ns),
            LogLevel::Info,
            LOG_NAME,
            message,
        );
        self.rec.write(Channel::Events, t_ns, &log)?;
        self.events += 1;
        Ok(())
    }

    /// Ticks recorded so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Finishes the file (summary, footer) and says what it holds.
    pub fn finish(self) -> anyhow::Result<RecordSummary> {
        let messages = self.rec.finish()?;
        Ok(RecordSummary {
            file: self.path,
            ticks: self.ticks,
            first_tick: self.first_tick,
            last_tick: self.last.map(|(t, _)| t),
            gaps: self.gaps,
            events: self.events,
            messages,
        })
    }
}

/// The mean path (a line strip) and the ±[`BAND_SIGMAS`]σ band (an axis-aligned ellipsoid of
/// diameters 2·BAND_SIGMAS·σ per axis at every sample, as the figures draw the band) of a
/// target, in the world frame.
pub fn target_scene(target: &TargetPath<'_>) -> SceneUpdate {
    let phases: Vec<f64> = (0..TARGET_SAMPLES)
        .map(|i| i as f64 / (TARGET_SAMPLES - 1) as f64)
        .collect();
    let mean = target.promp.mean_trajectory(&phases);
    let std = target.promp.std_trajectory(&phases);
    let at = |r: usize| Vector3 {
        x: mean[(r, 0)] + target.offset[0],
        y: mean[(r, 1)] + target.offset[1],
        z: mean[(r, 2)] + target.offset[2],
    };
    let mut entity = SceneEntity::new(Timestamp::default(), WORLD_FRAME, target.name);
    entity.lines.push(LinePrimitive {
        kind: LINE_STRIP,
        pose: Pose::IDENTITY,
        thickness: 2.0,
        scale_invariant: true,
        points: (0..mean.nrows()).map(at).collect(),
        color: Color {
            r: 0.1,
            g: 0.3,
            b: 0.9,
            a: 1.0,
        },
        colors: Vec::new(),
        indices: Vec::new(),
    });
    entity.spheres = (0..mean.nrows())
        .map(|r| SpherePrimitive {
            pose: Pose {
                position: at(r),
                ..Pose::IDENTITY
            },
            size: Vector3 {
                x: 2.0 * BAND_SIGMAS * std[(r, 0)],
                y: 2.0 * BAND_SIGMAS * std[(r, 1)],
                z: 2.0 * BAND_SIGMAS * std[(r, 2)],
            },
            color: Color {
                r: 0.55,
                g: 0.75,
                b: 1.0,
                a: 0.25,
            },
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![entity],
    }
}
