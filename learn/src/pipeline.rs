//! The pipeline entry point: inputs → cleaned poses → workspace placement → task space →
//! time normalisation / DTW → `mimic_promp::Demo`s ([`prepare`]) → ProMP and skill file ([`learn`]).

use std::collections::BTreeMap;
use std::path::PathBuf;

use glam::{DQuat, DVec3};
use mimic_promp::metrics::Metrics;
use mimic_promp::skill::{Placement, Provenance, SkillFile};
use mimic_promp::{Demo, FitOptions, ProMp};
use nalgebra::{DMatrix, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::align::{self, DtwOptions};
use crate::camera::DepthOptions;
use crate::conv;
use crate::error::LearnError;
use crate::hand::Pose;
use crate::io::{self, depth_path, GapReason, RawDemo, TableSpec};
use crate::workspace::{self, Applied, PlaceOptions, PlacementMode};

/// Default idle-trimming threshold for recordings (m/s).
pub const DEFAULT_TRIM_SPEED: f64 = 0.025;
/// Default smoothing of recordings (Gaussian σ in frames).
pub const DEFAULT_SMOOTH_FRAMES: f64 = 1.5;

/// One input file or folder and its format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// A recording folder (keypoints.jsonl, depth/, camera.json, table.json): one demonstration.
    Recording(PathBuf),
    /// A pose CSV (`t,x,y,z,qw,qx,qy,qz`, optional `demo` column), robot frame.
    Poses(PathBuf),
    /// A LASA CSV (`demo,t,x_mm,y_mm`).
    Lasa(PathBuf),
}

impl Input {
    /// The path.
    pub fn path(&self) -> &std::path::Path {
        match self {
            Input::Recording(p) | Input::Poses(p) | Input::Lasa(p) => p,
        }
    }
    fn is_recording(&self) -> bool {
        matches!(self, Input::Recording(_))
    }
}

/// Temporal alignment between demonstrations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Alignment {
    /// Time normalisation only (every demo resampled onto the common phase grid).
    None,
    /// Time normalisation, then DTW against the demo of median duration.
    Dtw,
}

impl Alignment {
    /// Every alignment (for listings and CLI choices).
    pub const ALL: [Alignment; 2] = [Alignment::None, Alignment::Dtw];

    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Alignment::None => "none",
            Alignment::Dtw => "dtw",
        }
    }
}

impl std::fmt::Display for Alignment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Alignment {
    type Err = String;
    fn from_str(s: &str) -> Result<Alignment, String> {
        Alignment::ALL
            .into_iter()
            .find(|a| a.as_str() == s)
            .ok_or_else(|| format!("{s:?}, expected one of none, dtw"))
    }
}

/// Options of [`prepare`]. `None` fields take a per-format default (recordings are noisy video
/// estimates; CSV inputs are taken as already clean and segmented).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrepareOptions {
    /// Workspace placement.
    pub place: PlaceOptions,
    /// Temporal alignment.
    pub align: Alignment,
    /// DTW band half-width as a fraction of the length.
    pub dtw_band: f64,
    /// Samples per demo on the common grid (default: the median frame count, within 20..=2000).
    pub samples: Option<usize>,
    /// Longest interior gap (seconds) bridged by interpolation; longer gaps are an error.
    /// Default 0.25 s: up to 6 missing frames at 30 fps, during which a hand drawing at ~100 mm/s
    /// moves ~25 mm, about the longest chord a linear bridge can stand in for on a 6–8 cm digit;
    /// longer losses (hand out of view, estimator failure) are better re-recorded than invented.
    /// The synthetic recordings' longest gap (their 5-frame occlusion) is 0.2 s.
    pub max_gap_s: f64,
    /// Idle trimming speed threshold (m/s); 0 = off. Default: 0.025 for recordings (a still hand's
    /// keypoint jitter reads up to ~15 mm/s; drawing moves at ~100 mm/s), off otherwise.
    pub trim_speed: Option<f64>,
    /// Half window (s) of the speed estimate used for trimming.
    pub trim_window_s: f64,
    /// Gaussian smoothing σ in frames; 0 = off. Default: 1.5 for recordings, off otherwise.
    pub smooth_frames: Option<f64>,
    /// Depth lookup options (recordings).
    pub depth: DepthOptions,
    /// Table points overriding each recording's `table.json`.
    pub table: Option<TableSpec>,
    /// Reference orientation of the task space (default: the mean orientation of all samples).
    pub reference_orientation: Option<DQuat>,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            place: PlaceOptions::default(),
            align: Alignment::None,
            dtw_band: 0.1,
            samples: None,
            max_gap_s: 0.25,
            trim_speed: None,
            trim_window_s: 0.15,
            smooth_frames: None,
            depth: DepthOptions::default(),
            table: None,
            reference_orientation: None,
        }
    }
}

/// What happened to one demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoReport {
    /// Source (path or `path#demo`).
    pub source: String,
    /// Frames (rows) read.
    pub frames: usize,
    /// Frames with a pose.
    pub valid_frames: usize,
    /// Frames without a pose, by reason.
    pub gaps: BTreeMap<String, usize>,
    /// Interior frames filled by interpolation.
    pub interpolated: usize,
    /// Frames cut at the start and end (no pose there, or idle).
    pub dropped: usize,
    /// Duration after trimming (s).
    pub duration_s: f64,
    /// Time stamps of the first and the last kept frame (s).
    pub window_s: [f64; 2],
}

/// The demonstrations ready for `ProMp::fit`, and everything needed to interpret them.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Task-space demos (6-D: x, y, z and rotation vector relative to `q_ref`), on a common grid.
    pub demos: Vec<Demo>,
    /// Reference orientation of the task space.
    pub q_ref: UnitQuaternion<f64>,
    /// Workspace placement as stored in the skill file.
    pub placement: Placement,
    /// Placement with per-demo starts (to map other points, e.g. ground truth, the same way).
    pub applied: Applied,
    /// Per-demo reports, in input order.
    pub reports: Vec<DemoReport>,
    /// Mean demo duration after trimming (s): the skill's default duration.
    pub duration_s: f64,
    /// Sources, in input order.
    pub sources: Vec<String>,
}

/// A cleaned demonstration: gaps filled, smoothed, idle ends trimmed.
#[derive(Debug, Clone, PartialEq)]
pub struct CleanDemo {
    /// Time stamps (s).
    pub t: Vec<f64>,
    /// Poses in the robot frame.
    pub poses: Vec<Pose>,
    /// Report.
    pub report: DemoReport,
}

/// Reads one input into raw demonstrations (a recording gives one, a CSV one per `demo` value).
pub fn read_input(input: &Input, opts: &PrepareOptions) -> Result<Vec<RawDemo>, LearnError> {
    match input {
        Input::Recording(dir) => {
            let rec = io::read_recording(dir)?;
            Ok(vec![rec.to_raw_demo(opts.table.as_ref(), &opts.depth)?])
        }
        Input::Poses(p) => io::read_pose_csv(p),
        Input::Lasa(p) => io::read_lasa_csv(p),
    }
}

/// Fills gaps, smooths and trims one raw demonstration.
pub fn clean(
    raw: RawDemo,
    smooth_frames: f64,
    trim_speed: f64,
    opts: &PrepareOptions,
) -> Result<CleanDemo, LearnError> {
    let frames = raw.t.len();
    let mut gaps = BTreeMap::new();
    for (_, g) in &raw.gaps {
        *gaps.entry(g.describe().to_string()).or_insert(0) += 1;
    }
    let reason_at = |frame: usize| -> String {
        match raw.gaps.iter().find(|(f, _)| *f == frame) {
            Some((f, GapReason::NoDepth)) => {
                format!(
                    "{} in {}",
                    GapReason::NoDepth.describe(),
                    depth_path(&raw.path, *f).display()
                )
            }
            Some((_, g)) => g.describe().to_string(),
            None => "no pose".into(),
        }
    };
    let mut poses = raw.poses.clone();
    let filled = match align::fill_gaps(&raw.t, &mut poses, opts.max_gap_s) {
        Ok(Some(f)) => f,
        Ok(None) => {
            let first = raw.gaps.first().map_or(0, |g| g.0);
            return Err(LearnError::at_frame(
                &raw.path,
                first,
                format!("no frame gives a usable hand pose (frame {first}: {})", reason_at(first)),
            ));
        }
        Err(g) => {
            return Err(LearnError::at_frame(
                &raw.path,
                g.first,
                format!(
                    "frames {}–{} ({:.2} s) have no usable hand pose (frame {}: {}); gaps up to --max-gap {} s are \
                     interpolated: re-record this part, or raise --max-gap",
                    g.first,
                    g.last,
                    g.duration_s,
                    g.first,
                    reason_at(g.first),
                    opts.max_gap_s
                ),
            ))
        }
    };
    let t: Vec<f64> = raw.t[filled.first..filled.end].to_vec();
    let mut p: Vec<Pose> = poses[filled.first..filled.end]
        .iter()
        .flatten()
        .copied()
        .collect();
    align::smooth(&mut p, smooth_frames);
    let pos: Vec<DVec3> = p.iter().map(|x| x.position).collect();
    let (a, b) = align::active_range(&t, &pos, trim_speed, opts.trim_window_s);
    let t: Vec<f64> = t[a..b].to_vec();
    let p: Vec<Pose> = p[a..b].to_vec();
    if t.len() < 2 {
        return Err(LearnError::in_file(
            &raw.path,
            "fewer than 2 frames left after cutting gaps and idle segments",
        ));
    }
    let report = DemoReport {
        source: raw.source.clone(),
        frames,
        valid_frames: frames - raw.gaps.len(),
        gaps,
        interpolated: filled.interpolated,
        dropped: frames - t.len(),
        duration_s: t[t.len() - 1] - t[0],
        window_s: [t[0], t[t.len() - 1]],
    };
    Ok(CleanDemo {
        t,
        poses: p,
        report,
    })
}

/// The mean orientation (sign-aligned quaternion average, renormalised).
pub fn mean_orientation<'a>(qs: impl Iterator<Item = &'a DQuat>) -> DQuat {
    let mut acc = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    let mut first: Option<DQuat> = None;
    for q in qs {
        let f = *first.get_or_insert(*q);
        acc += if q.dot(f) < 0.0 { -*q } else { *q };
    }
    if acc.length() < 1e-12 {
        DQuat::IDENTITY
    } else {
        acc.normalize()
    }
}

/// Reads, cleans, places, converts and aligns all inputs.
pub fn prepare(inputs: &[Input], opts: &PrepareOptions) -> Result<Prepared, LearnError> {
    let mut cleaned = Vec::new();
    for input in inputs {
        let rec = input.is_recording();
        let smooth = opts
            .smooth_frames
            .unwrap_or(if rec { DEFAULT_SMOOTH_FRAMES } else { 0.0 });
        let trim = opts
            .trim_speed
            .unwrap_or(if rec { DEFAULT_TRIM_SPEED } else { 0.0 });
        for raw in read_input(input, opts)? {
            cleaned.push(clean(raw, smooth, trim, opts)?);
        }
    }
    prepare_clean(cleaned, opts)
}

/// The set-level stages on cleaned demos: placement, task space, time normalisation, DTW.
pub fn prepare_clean(
    mut cleaned: Vec<CleanDemo>,
    opts: &PrepareOptions,
) -> Result<Prepared, LearnError> {
    if cleaned.len() < 2 {
        return Err(LearnError::Demos(format!(
            "{} demonstration(s) given; a ProMP needs at least 2 (the paper uses 10): pass more files",
            cleaned.len()
        )));
    }
    let mut positions: Vec<Vec<DVec3>> = cleaned
        .iter()
        .map(|c| c.poses.iter().map(|p| p.position).collect())
        .collect();
    let applied = workspace::fit(&mut positions, &opts.place).map_err(|m| LearnError::Option {
        name: "workspace",
        message: m,
    })?;
    let q_ref = opts.reference_orientation.unwrap_or_else(|| {
        mean_orientation(
            cleaned
                .iter()
                .flat_map(|c| c.poses.iter().map(|p| &p.rotation)),
        )
    });
    let q_ref_na = conv::quat_to_na(q_ref);
    let lens: Vec<usize> = {
        let mut l: Vec<usize> = cleaned.iter().map(|c| c.t.len()).collect();
        l.sort_unstable();
        l
    };
    let n = opts.samples.unwrap_or(lens[lens.len() / 2]).clamp(20, 2000);
    if let Some(s) = opts.samples {
        if !(2..=100_000).contains(&s) {
            return Err(LearnError::Option {
                name: "samples",
                message: format!("{s} outside 2..=100000"),
            });
        }
    }
    let mut grids = Vec::with_capacity(cleaned.len());
    for (c, pos) in cleaned.iter_mut().zip(&positions) {
        let poses: Vec<_> = c
            .poses
            .iter()
            .zip(pos)
            .map(|(p, x)| (conv::vec_to_na(*x), conv::quat_to_na(p.rotation)))
            .collect();
        let rows = mimic_promp::task_space::task_trajectory(&poses, &q_ref_na);
        let y = DMatrix::from_fn(rows.len(), 6, |i, k| rows[i][k]);
        grids.push(align::normalise_time(&c.t, &y, n));
    }
    if opts.align == Alignment::Dtw {
        let mut order: Vec<usize> = (0..cleaned.len()).collect();
        order.sort_by(|&a, &b| {
            cleaned[a]
                .report
                .duration_s
                .total_cmp(&cleaned[b].report.duration_s)
        });
        let r = order[order.len() / 2];
        let mut dtw = DtwOptions::new(6);
        dtw.band_fraction = opts.dtw_band;
        // Rotation vectors in rad weigh like 2 cm per rad against positions in m.
        dtw.weights = vec![1.0, 1.0, 1.0, 4e-4, 4e-4, 4e-4];
        let reference = grids[r].clone();
        for (i, g) in grids.iter_mut().enumerate() {
            if i != r {
                *g = align::dtw_align(&reference, g, &dtw).map_err(LearnError::Demos)?;
            }
        }
    }
    let duration_s =
        cleaned.iter().map(|c| c.report.duration_s).sum::<f64>() / cleaned.len() as f64;
    let t: Vec<f64> = (0..n)
        .map(|i| duration_s * i as f64 / (n - 1) as f64)
        .collect();
    let demos = grids
        .into_iter()
        .map(|y| Demo::new(t.clone(), y))
        .collect::<Result<Vec<_>, _>>()?;
    let placement = Placement {
        mode: applied.mode,
        workspace: applied.workspace.map(|w| w.to_array()),
        scale: applied.scale * applied.spread_scale,
        translation: applied.translation.to_array(),
        start_subtracted: applied.start_subtracted,
        start_point: (applied.mode == PlacementMode::Place)
            .then(|| applied.mean_start().to_array()),
    };
    Ok(Prepared {
        demos,
        q_ref: q_ref_na,
        placement,
        applied,
        sources: cleaned.iter().map(|c| c.report.source.clone()).collect(),
        reports: cleaned.into_iter().map(|c| c.report).collect(),
        duration_s,
    })
}

/// Everything that decides how demonstrations become a skill: the pipeline's options, the
/// ProMP fit's and the execution duration. One value, one skill: every producer (`mimic learn`,
/// the demos) learns through [`learn_skill`] with such a value, and the skill file records it in
/// its provenance, so the same inputs and configuration give the same file, byte for byte.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnConfig {
    /// Reading, cleaning, placement and alignment.
    pub prepare: PrepareOptions,
    /// The ProMP fit.
    pub fit: FitOptions,
    /// Execution duration, s (default: the demonstrations' mean duration).
    pub duration_s: Option<f64>,
}

/// The producer recorded in every skill file's provenance.
pub fn producer() -> String {
    format!("mimic-learn {}", env!("CARGO_PKG_VERSION"))
}

/// A learned skill and what it was learned from.
#[derive(Debug, Clone)]
pub struct Learned {
    /// The prepared demonstrations (robot frame, common phase grid).
    pub prepared: Prepared,
    /// The ProMP.
    pub promp: ProMp,
    /// Its quality on the demonstrations.
    pub metrics: Metrics,
    /// The skill file (not yet saved).
    pub skill: SkillFile,
}

/// The one way demonstrations become a skill: reads and prepares `inputs` ([`prepare`]), fits
/// the ProMP, evaluates it and builds the skill file named `name`, with the configuration as
/// provenance.
pub fn learn_skill(
    name: &str,
    inputs: &[Input],
    config: &LearnConfig,
) -> Result<Learned, LearnError> {
    let prepared = prepare(inputs, &config.prepare)?;
    let fit = &config.fit;
    let promp = ProMp::fit(&prepared.demos, fit)?;
    let metrics = mimic_promp::metrics::evaluate(&promp, &prepared.demos, fit)?;
    let duration_s = config.duration_s.unwrap_or(prepared.duration_s);
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(LearnError::Option {
            name: "duration",
            message: format!("{duration_s} s must be > 0"),
        });
    }
    let provenance = Provenance {
        created_by: producer(),
        inputs: prepared.sources.clone(),
        options: serde_json::to_value(config).map_err(|e| LearnError::Option {
            name: "configuration",
            message: format!("cannot be recorded: {e}"),
        })?,
        n_demos: prepared.demos.len(),
        fit_error_m: metrics.fit_error_m,
        reproduction_error_m: metrics.reproduction_error_m,
        log_likelihood: metrics.log_likelihood,
    };
    let skill = SkillFile::from_promp(
        name,
        &promp,
        duration_s,
        &prepared.q_ref,
        prepared.placement.clone(),
        provenance,
    );
    Ok(Learned {
        prepared,
        promp,
        metrics,
        skill,
    })
}
