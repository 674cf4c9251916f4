//! Drawing a learned skill on the A4 sheet of the drawing scene and measuring what was drawn:
//! the drawn path is the actual TCP path while the pen tip touches the sheet.

use mimic_sim::scene::{PEN_CONTACT_TOL, SHEET_TOP_Z};

use super::motion::{self, Sample};
use super::report::DrawRow;
use super::skill::{mean_positions, LearnedSkill};
use crate::exit::{Exit, UNAVAILABLE};
use crate::ipc::{DaemonClient, RunRequest, TelemetryStream};

/// Height the pen is lifted before and after a drawing (m).
pub const LIFT_M: f64 = 0.05;

/// Phases of the mean the drawn path is compared with.
const MEAN_PHASES: usize = 2000;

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

/// Lift → above the start → run → lift: draws skill `s` at `off` and fills `row` with what the
/// run measured; returns the executing-phase samples.
pub fn draw_one(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    s: &LearnedSkill,
    off: [f64; 3],
    row: &mut DrawRow,
) -> anyhow::Result<Vec<Sample>> {
    let q_ref = s.learned.skill.reference_orientation();
    let mut above = motion::start_pose(&s.learned.promp, &q_ref, off);
    above[2] += LIFT_M;
    motion::move_to(client, &above)?;
    let req = RunRequest {
        offset: Some(off),
        ..RunRequest::new(s.name())
    };
    let ex = motion::run_skill(client, stream, &req)?;
    row.set_executed(&ex);
    let drawn = drawn_path(&ex.samples, SHEET_TOP_Z, PEN_CONTACT_TOL);
    row.drawn_samples = drawn.len();
    let mean: Vec<[f64; 2]> = mean_positions(&s.learned.promp, MEAN_PHASES, off)
        .iter()
        .map(|p| [p[0], p[1]])
        .collect();
    row.drawn_to_mean_rms_m = rms_to_polyline(&drawn, &mean);
    let mut lifted = ex.result.final_tcp;
    lifted[2] += LIFT_M;
    motion::move_to(client, &lifted)?;
    Ok(ex.samples)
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
    fn drawn_path_keeps_only_touching_samples() {
        let s = |z: f64| Sample {
            tick: 0,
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
