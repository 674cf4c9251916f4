//! The generator's ground truth of synthetic recordings as the reference of a learned skill.
//!
//! Each recording's `ground_truth.csv` holds the true TCP path (the pinch point the pipeline
//! estimates) of the whole recording. It enters the robot frame only through the workspace
//! placement the pipeline applied to that demonstration ([`Applied::map`]: a uniform scale and
//! a translation) — no cleaning window, no time normalisation — so comparing the learned mean
//! with it checks the pipeline instead of repeating it.
//!
//! [`Applied::map`]: mimic_learn::workspace::Applied::map

use std::path::PathBuf;

use mimic_learn::pipeline::Prepared;
use mimic_learn::shape::{compare_shapes, ShapeMetrics};
use mimic_promp::ProMp;
use mimic_synth as synth;
use nalgebra::DMatrix;

use super::skill::mean_positions;

/// Phases at which the learned mean is evaluated for its shape (dense: the comparison resamples
/// by arc length, so only the resolution matters).
pub const SHAPE_MEAN_PHASES: usize = 2000;

/// The true TCP path of one recording, in the robot frame.
#[derive(Debug, Clone)]
pub struct TruthPath {
    /// Recording time of each row (s).
    pub t: Vec<f64>,
    /// TCP positions (m), mapped by the demonstration's placement.
    pub tcp: Vec<[f64; 3]>,
}

/// Reads the ground truth of every recording in `dirs` (the inputs of `prepared`, in the same
/// order, one demonstration each) and maps it by the placement the pipeline applied.
pub fn read_mapped(dirs: &[PathBuf], prepared: &Prepared) -> anyhow::Result<Vec<TruthPath>> {
    if dirs.len() != prepared.reports.len() {
        anyhow::bail!(
            "{} recordings but {} prepared demonstrations: the ground truth cannot be matched",
            dirs.len(),
            prepared.reports.len()
        );
    }
    dirs.iter()
        .enumerate()
        .map(|(i, dir)| {
            let rows = synth::read_ground_truth(&dir.join("ground_truth.csv"))?;
            Ok(TruthPath {
                t: rows.iter().map(|g| g.t).collect(),
                tcp: rows
                    .iter()
                    .map(|g| prepared.applied.map(i, g.tcp.position).to_array())
                    .collect(),
            })
        })
        .collect()
}

/// How well the mean of `promp` keeps the size and shape of the true paths in the x–y plane
/// (timing-free: `mimic_learn::shape::compare_shapes`, template = their average shape).
pub fn shape_of_mean(truth: &[TruthPath], promp: &ProMp) -> Option<ShapeMetrics> {
    let xy = |p: &[f64; 3]| [p[0], p[1]];
    let demos: Vec<Vec<[f64; 2]>> = truth
        .iter()
        .map(|g| g.tcp.iter().map(xy).collect())
        .collect();
    let mean: Vec<[f64; 2]> = mean_positions(promp, SHAPE_MEAN_PHASES, [0.0; 3])
        .iter()
        .map(xy)
        .collect();
    compare_shapes(&demos, &mean)
}

/// The true paths pushed through the pipeline's own timing and alignment: each sampled at the
/// recording times the pipeline took its grid samples at ([`Prepared::sample_times`]), then
/// averaged (T×3). The ProMP mean agrees with this when the pose estimation is right — whatever
/// the alignment did to the shape, since the same sample times shape this too.
pub fn timed_mean(truth: &[TruthPath], prepared: &Prepared) -> anyhow::Result<DMatrix<f64>> {
    let n = prepared.demos.first().map_or(0, |d| d.len());
    let mut acc = DMatrix::zeros(n, 3);
    for ((g, times), report) in truth
        .iter()
        .zip(&prepared.sample_times)
        .zip(&prepared.reports)
    {
        if g.t.len() < 2 || times.len() != n {
            anyhow::bail!(
                "{}: {} ground-truth rows for {} grid samples (recording and ground truth disagree)",
                report.source,
                g.t.len(),
                times.len()
            );
        }
        for (r, &t) in times.iter().enumerate() {
            let p = sample_at(g, t).ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: no ground truth at t = {t} s (it covers {} … {} s)",
                    report.source,
                    g.t[0],
                    g.t[g.t.len() - 1]
                )
            })?;
            for c in 0..3 {
                acc[(r, c)] += p[c];
            }
        }
    }
    Ok(acc / truth.len().max(1) as f64)
}

/// The true TCP at recording time `t` (linear between rows); `None` outside the recording.
fn sample_at(g: &TruthPath, t: f64) -> Option<[f64; 3]> {
    let (first, last) = (g.t[0], g.t[g.t.len() - 1]);
    if !(first - 1e-9..=last + 1e-9).contains(&t) {
        return None;
    }
    let k = g.t.partition_point(|&x| x < t).clamp(1, g.t.len() - 1);
    let (ta, tb) = (g.t[k - 1], g.t[k]);
    let u = if tb > ta {
        ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (a, b) = (g.tcp[k - 1], g.tcp[k]);
    Some(std::array::from_fn(|c| a[c] + u * (b[c] - a[c])))
}

/// RMS 3-D distance between the ProMP mean and [`timed_mean`] on the demonstrations' grid.
pub fn mean_to_timed_truth(
    promp: &ProMp,
    prepared: &Prepared,
    timed: &DMatrix<f64>,
) -> Option<f64> {
    let phases = prepared.demos.first()?.phases();
    let mean = promp.mean_trajectory(&phases);
    let n = timed.nrows().min(mean.nrows());
    if n == 0 {
        return None;
    }
    let s: f64 = (0..n)
        .map(|r| {
            (0..3)
                .map(|k| (mean[(r, k)] - timed[(r, k)]).powi(2))
                .sum::<f64>()
        })
        .sum();
    Some((s / n as f64).sqrt())
}
