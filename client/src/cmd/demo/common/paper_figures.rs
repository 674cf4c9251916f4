//! The paper's figures of the drawing experiments (Figures 4, 5 and 7, and each executed path
//! over its mean), assembled from an experiment's data and drawn with the plotting library
//! `crate::figures`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mimic_promp::task_space::pose_from_task;
use nalgebra::{UnitQuaternion, Vector3};

use super::motion::Sample;
use super::report::{DrawRow, SweepPoint};
use super::skill::{mean_positions, phases, LearnedSkill};
use crate::figures::{self as fig, Panel, SweepRow};

/// Phases at which means and bands are drawn.
const PLOT_SAMPLES: usize = 300;

/// One Figure 4 panel: demonstrations, mean and ±2σ band over the sheet (mm, robot frame),
/// drawn as the demonstrator sees the sheet: −y to the right, x (away from them) up, so the
/// digits read upright.
pub fn panel(title: &str, s: &LearnedSkill) -> Panel {
    // Robot frame (x, y) → page (right, up) = (−y, x), in mm.
    let page = |x: f64, y: f64| [-y * 1e3, x * 1e3];
    let demos = s
        .learned
        .prepared
        .demos
        .iter()
        .map(|d| {
            (0..d.len())
                .map(|r| page(d.y[(r, 0)], d.y[(r, 1)]))
                .collect()
        })
        .collect();
    let ph = phases(PLOT_SAMPLES);
    let mean = s.learned.promp.mean_trajectory(&ph);
    let std = s.learned.promp.std_trajectory(&ph);
    Panel {
        title: title.to_string(),
        demos,
        mean: (0..mean.nrows())
            .map(|r| page(mean[(r, 0)], mean[(r, 1)]))
            .collect(),
        band: (0..mean.nrows())
            .map(|r| {
                let (x, y, sx, sy) = (
                    mean[(r, 0)],
                    mean[(r, 1)],
                    2.0 * std[(r, 0)],
                    2.0 * std[(r, 1)],
                );
                // Lower and upper corners on the page: −(y + sy) < −(y − sy).
                (page(x - sx, y + sy), page(x + sx, y - sy))
            })
            .collect(),
        axis_labels: [
            "−y [mm] (robot frame)".into(),
            "x [mm] (robot frame)".into(),
        ],
    }
}

/// Figure 5 from the sweep.
pub fn sweep(path: &Path, sweep: &[SweepPoint]) -> anyhow::Result<()> {
    let rows: Vec<SweepRow> = sweep
        .iter()
        .map(|p| SweepRow {
            n_basis: p.n_basis,
            fit_error_m: p.fit_error_m,
            reproduction_error_m: p.reproduction_error_m,
            log_likelihood: p.log_likelihood,
        })
        .collect();
    fig::sweep_plot(path, &rows).with_context(|| format!("drawing {}", path.display()))
}

/// Figure 7: the mean pose trajectory of `s` with its tool axes.
pub fn pose_axes(path: &Path, s: &LearnedSkill) -> anyhow::Result<()> {
    let q_ref = s.learned.skill.reference_orientation();
    let ph = phases(PLOT_SAMPLES);
    let mean = s.learned.promp.mean_trajectory(&ph);
    let (mut pos, mut rot): (Vec<Vector3<f64>>, Vec<UnitQuaternion<f64>>) =
        (Vec::new(), Vec::new());
    for r in 0..mean.nrows() {
        let y: Vec<f64> = (0..mean.ncols()).map(|c| mean[(r, c)]).collect();
        let (p, q) = pose_from_task(&y, &q_ref);
        pos.push(p);
        rot.push(q);
    }
    fig::pose_axes_plot(path, &pos, &rot, 14).with_context(|| format!("drawing {}", path.display()))
}

/// The executed TCP path over the (shifted) ProMP mean.
pub fn overlay(
    path: &Path,
    s: &LearnedSkill,
    samples: &[Sample],
    offset: [f64; 3],
) -> anyhow::Result<()> {
    let mean = mean_positions(&s.learned.promp, PLOT_SAMPLES, offset);
    let executed: Vec<[f64; 3]> = samples.iter().map(|s| s.tcp).collect();
    fig::paths_overlay(path, &executed, &mean)
        .with_context(|| format!("drawing {}", path.display()))
}

/// Writes the figures of drawn skills (digits, LASA shapes) into `out`; returns the files written.
pub fn drawing_figures(
    out: &Path,
    skills: &[LearnedSkill],
    rows: &[DrawRow],
    executed: &[Vec<Sample>],
    sweep_points: &[SweepPoint],
) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let panels: Vec<Panel> = skills
        .iter()
        .zip(rows)
        .map(|(s, r)| panel(&r.skill.replace('_', " "), s))
        .collect();
    for ext in ["png", "svg"] {
        let p = out.join(format!("fig4_demos_and_mean.{ext}"));
        fig::demos_and_mean_panels(&p, &panels)
            .with_context(|| format!("drawing {}", p.display()))?;
        files.push(p);
        let p = out.join(format!("fig5_basis_sweep.{ext}"));
        sweep(&p, sweep_points)?;
        files.push(p);
    }
    if let (Some(s), Some(r)) = (skills.first(), rows.first()) {
        let p = out.join(format!("fig7_pose_axes_{}.png", r.skill));
        pose_axes(&p, s)?;
        files.push(p);
    }
    for ((s, r), ex) in skills.iter().zip(rows).zip(executed) {
        if ex.is_empty() {
            continue;
        }
        let p = out.join(format!("executed_{}.png", r.skill));
        overlay(&p, s, ex, r.offset_m)?;
        files.push(p);
    }
    Ok(files)
}
