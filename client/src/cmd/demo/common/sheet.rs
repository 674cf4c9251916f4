//! Drawing a learned skill on the A4 sheet of the drawing scene and measuring what was drawn:
//! the drawn path is the actual TCP path while the pen tip touches the sheet.

use std::path::Path;

use anyhow::Context;
use mimic_promp::skill::SkillFile;
use mimic_promp::ProMp;
use mimic_shm_schema::RejectCode;
use mimic_sim::scene::{PEN_CONTACT_TOL, SHEET_TOP_Z};
use nalgebra::{UnitQuaternion, Vector3};

use super::daemon_guard::{DaemonGuard, DaemonReport};
use super::motion::{self, RecordRuns, RunRecorder, Sample};
use super::progress::Progress;
use super::report::DrawRow;
use super::skill::{self, mean_positions, LearnedSkill};
use crate::exit::{Exit, REJECTED, UNAVAILABLE};
use crate::ipc::{ClientError, DaemonClient, RunAck, RunRequest, TelemetryStream};
use crate::recorder::TargetPath;

/// Height the pen is lifted before and after a drawing (m).
pub const LIFT_M: f64 = 0.05;

/// Phases of the mean the drawn path is compared with.
const MEAN_PHASES: usize = 2000;

/// Step between the pen turns tried (rad): 15°.
pub const PEN_TURN_STEP_RAD: f64 = std::f64::consts::PI / 12.0;

/// A skill as the robot draws it: the pen turned about its own axis.
///
/// The tool's z axis is the pen and the TCP lies on it, so turning every orientation about it by
/// a constant angle draws exactly the same line: the demonstrator's wrist does not decide that
/// angle for the robot. It matters to the arm: the synthetic hands hold the pen tilted about 30°
/// forward and turned by almost half a turn from the arm's home orientation, where joint 7 or
/// joint 6 can run out of range. The robot holds the pen at the angle nearest the demonstrated
/// one that mimicd's feasibility check accepts for the whole motion ([`start_held`]).
pub struct PenHeld {
    /// The skill file pushed to the daemon (same name as the learned skill).
    pub skill: SkillFile,
    /// Its ProMP (positions identical to the learned one).
    pub promp: ProMp,
    /// The turn about the pen axis relative to the learned skill (rad).
    pub turn_rad: f64,
}

impl PenHeld {
    /// `s` with the pen turned by `turn_rad` about its axis: every orientation right-multiplied
    /// by Rz(turn) ([`ProMp::with_tool_rotation`]; a position-only skill turns its reference).
    pub fn new(s: &LearnedSkill, turn_rad: f64) -> anyhow::Result<PenHeld> {
        let (p, q_ref) = (&s.learned.promp, s.learned.skill.reference_orientation());
        let d = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn_rad);
        let promp = if p.dims == 6 {
            p.with_tool_rotation(&d)?
        } else {
            p.clone()
        };
        Ok(PenHeld {
            skill: skill::rebuilt(&s.learned.skill, &promp, &(q_ref * d))?,
            promp,
            turn_rad,
        })
    }

    /// The skill's name.
    pub fn name(&self) -> &str {
        &self.skill.name
    }
}

/// The pen turns tried, nearest the demonstrated first: 0, +15°, −15°, +30°, … half a turn.
pub fn pen_turns() -> impl Iterator<Item = f64> {
    let n = (std::f64::consts::PI / PEN_TURN_STEP_RAD).round() as i32;
    (0..=n).flat_map(move |k| {
        let a = f64::from(k) * PEN_TURN_STEP_RAD;
        // Zero and half a turn have no second sign.
        let signs: &[f64] = if k == 0 || k == n {
            &[1.0]
        } else {
            &[1.0, -1.0]
        };
        signs.iter().map(move |s| s * a)
    })
}

/// Pushes `s` with the first pen turn ([`pen_turns`]) whose run at `offset` mimicd accepts and
/// starts that run: the pushed skill and the accepted run. The feasibility check refuses before
/// any motion; when it refuses every turn, the error carries its reason for the demonstrated one.
pub fn start_held(
    client: &mut DaemonClient,
    s: &LearnedSkill,
    offset: [f64; 3],
) -> anyhow::Result<(PenHeld, RunAck)> {
    let mut first_refusal = None;
    for turn in pen_turns() {
        let pen = PenHeld::new(s, turn)?;
        client
            .push(&pen.skill)
            .with_context(|| format!("pushing {} (learned in {})", pen.name(), s.path.display()))?;
        let req = RunRequest {
            offset: Some(offset),
            ..RunRequest::new(pen.name())
        };
        match motion::send_when_ready(|| client.run(&req)) {
            Ok(ack) => return Ok((pen, ack)),
            Err(ClientError::Rejected {
                code: RejectCode::Infeasible,
                detail,
            }) => {
                first_refusal.get_or_insert(detail);
            }
            Err(e) => return Err(e).with_context(|| format!("running skill {}", pen.name())),
        }
    }
    Err(Exit::new(
        REJECTED,
        format!(
            "{}: infeasible however the pen is turned about its axis: {}",
            s.name(),
            first_refusal.unwrap_or_default()
        ),
    )
    .into())
}

/// z offset that puts the mean's tip on the sheet surface: the workspace fit leaves the lowest
/// demonstrated point 0.7 mm above the box floor, and the mean of several demonstrations drawn
/// with different pen tilts lies higher than that; the pen must touch the paper.
pub fn pen_down_offset(s: &LearnedSkill) -> f64 {
    let mut z: Vec<f64> = mean_positions(&s.learned.promp, 200, [0.0; 3])
        .iter()
        .map(|p| p[2])
        .collect();
    z.sort_by(f64::total_cmp);
    SHEET_TOP_Z - z[z.len() / 2]
}

/// Refuses a daemon whose scene has objects on the table (`scene_place`): the hand would sweep
/// them across the drawing area.
pub fn require_drawing_scene(stream: &TelemetryStream) -> anyhow::Result<()> {
    if stream.latest()?.object_pos != [0.0; 3] {
        return Err(Exit::new(
            UNAVAILABLE,
            "the mimicd serving this instance runs a scene with objects (scene_place); drawing needs \
             `mimicd --scene digits` (or pick another --instance and let the demo start its own)",
        )
        .into());
    }
    Ok(())
}

/// Lift → above the start → run → lift: draws skill `s` at `off` (the pen held as
/// [`start_held`] finds) and fills `row` with what the run measured; returns the
/// executing-phase samples. With `record`, the run goes into an MCAP file with the skill's
/// mean and band. The moves between drawings change only the position: the run's
/// joint-space approach turns the wrist, so no straight-line move has to.
pub fn draw_one(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    s: &LearnedSkill,
    off: [f64; 3],
    row: &mut DrawRow,
    record: Option<&mut RunRecorder>,
) -> anyhow::Result<Vec<Sample>> {
    let q_ref = s.learned.skill.reference_orientation();
    let start = motion::start_pose(&s.learned.promp, &q_ref, off);
    let here = stream.latest()?.tcp_actual;
    let lifted = [here[0], here[1], here[2].max(start[2] + LIFT_M)];
    motion::move_to(client, &lifted)?;
    transit(client, lifted, [start[0], start[1], start[2] + LIFT_M])?;
    let (pen, ack) = start_held(client, s, off)?;
    row.pen_turn_rad = Some(pen.turn_rad);
    let target = TargetPath {
        name: pen.name(),
        promp: &s.learned.promp,
        offset: off,
    };
    let ex = motion::collect(
        client,
        stream,
        &ack,
        pen.name(),
        record.map(|r| (r, Some(target))),
    )?;
    row.set_executed(&ex);
    let drawn = drawn_path(&ex.samples, SHEET_TOP_Z, PEN_CONTACT_TOL);
    row.drawn_samples = drawn.len();
    let mean: Vec<[f64; 2]> = mean_positions(&s.learned.promp, MEAN_PHASES, off)
        .iter()
        .map(|p| [p[0], p[1]])
        .collect();
    row.drawn_to_mean_rms_m = rms_to_polyline(&drawn, &mean);
    let end = ex.result.final_tcp;
    motion::move_to(client, &[end[0], end[1], end[2] + LIFT_M])?;
    Ok(ex.samples)
}

/// Draws the one skill of a single-skill demo (lasa, video) at `row`'s offset on the daemon
/// serving `instance`, or on a private one started for it (its log in `out`): the executing
/// samples, the MCAP files written (with `record`), and what the daemon was.
pub fn draw_alone(
    instance: &str,
    out: &Path,
    record: &RecordRuns,
    s: &LearnedSkill,
    row: &mut DrawRow,
    progress: &Progress,
) -> anyhow::Result<(Vec<Sample>, Vec<String>, DaemonReport)> {
    let mut guard = DaemonGuard::acquire(instance, "digits", out)?;
    progress.println(guard.announcement(instance));
    let res = (|| -> anyhow::Result<_> {
        let stream = guard
            .client
            .subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)?;
        require_drawing_scene(&stream)?;
        let off = row.offset_m;
        let mut recorder = record.recorder(out, "digits")?;
        let executed = draw_one(&mut guard.client, &stream, s, off, row, recorder.as_mut())?;
        Ok((executed, RecordRuns::files(recorder.as_ref())))
    })();
    let used = guard.finish();
    let (executed, recordings) = res?;
    Ok((executed, recordings, used?))
}

/// Time for turning the wrist back to tool-down in place: up to half a turn of a wrist joint
/// within the speed limit the daemon applies (2.35 rad/s) on a minimum-jerk profile, which peaks
/// at 1.875× its mean speed (2.5 s), with a margin.
const WRIST_TURN_S: f64 = 3.0;

/// The straight move from `lifted` to `above_start`, the pen lifted. It keeps the wrist as the
/// last drawing left it; when that wrist cannot make the move (a joint limit on the way, which
/// some orders of digits meet), the wrist first turns back to the tool-down home orientation
/// where it is, and the move is made from there.
fn transit(
    client: &mut DaemonClient,
    lifted: [f64; 3],
    above_start: [f64; 3],
) -> anyhow::Result<()> {
    let Err(e) = motion::move_to(client, &above_start) else {
        return Ok(());
    };
    let infeasible = e.chain().any(|c| {
        matches!(
            c.downcast_ref::<ClientError>(),
            Some(ClientError::Rejected {
                code: RejectCode::Infeasible,
                ..
            })
        )
    });
    if !infeasible {
        return Err(e);
    }
    let down = motion::tool_down();
    motion::move_to_in(
        client,
        &mimic_sim::pose::pose7_at(lifted, &down),
        WRIST_TURN_S,
    )
    .with_context(|| format!("after {e:#}: turning the wrist back to tool-down"))?;
    motion::move_to(client, &mimic_sim::pose::pose7_at(above_start, &down))
        .with_context(|| format!("after {e:#}: the move with the wrist tool-down"))?;
    Ok(())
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
    fn pen_turns_start_at_the_demonstrated_one_and_cover_the_circle_once() {
        let t: Vec<f64> = pen_turns().collect();
        assert_eq!(t[..3], [0.0, PEN_TURN_STEP_RAD, -PEN_TURN_STEP_RAD]);
        assert_eq!(t.len(), 24);
        assert!((t[23] - std::f64::consts::PI).abs() < 1e-12);
        // Nearest first.
        assert!(t.windows(2).all(|w| w[0].abs() <= w[1].abs() + 1e-12));
    }

    #[test]
    fn turning_the_pen_keeps_every_position_and_turns_every_orientation_about_the_pen() {
        use mimic_learn::pipeline::Input;
        let csv = std::path::PathBuf::from(concat!(env!("MIMIC_DATA_DIR"), "/lasa/Angle.csv"));
        let out = std::env::temp_dir().join(format!("mimic-pen-{}", std::process::id()));
        std::fs::create_dir_all(&out).unwrap();
        let s = skill::learn(
            "angle",
            &[Input::Lasa(csv)],
            &skill::learn_config(12),
            out.join("angle.json"),
        )
        .unwrap();
        let pen = PenHeld::new(&s, 0.7).unwrap();
        assert_eq!(pen.name(), "angle");
        let (q0, q1) = (
            s.learned.skill.reference_orientation(),
            pen.skill.reference_orientation(),
        );
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7);
        for z in [0.0, 0.4, 1.0] {
            let a = motion::pose_at(&s.learned.promp, &q0, [0.0; 3], z);
            let b = motion::pose_at(&pen.promp, &q1, [0.0; 3], z);
            assert_eq!(a[..3], b[..3], "phase {z}: the pen tip draws the same line");
            let (_, ra) = mimic_sim::pose::from_pose7(&a);
            let (_, rb) = mimic_sim::pose::from_pose7(&b);
            assert!((ra * turn).angle_to(&rb) < 1e-9, "phase {z}");
            // The pen (tool z) points the same way.
            assert!(((ra * Vector3::z()) - (rb * Vector3::z())).norm() < 1e-9);
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn drawn_path_keeps_only_touching_samples() {
        let s = |z: f64| Sample {
            tick: 0,
            sim_time: 0.0,
            q: [0.0; 7],
            phase: 0.0,
            tcp: [0.5, 0.0, z],
            target: [0.5, 0.0, z],
            object: [0.0; 3],
            gripper_width_m: 0.08,
        };
        let path = drawn_path(
            &[s(0.0002), s(0.0011), s(0.0013), s(-0.0007)],
            0.0002,
            0.001,
        );
        assert_eq!(path.len(), 3);
    }
}
