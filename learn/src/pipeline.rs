//! The pipeline entry point: inputs → cleaned poses → workspace placement → task space →
//! alignment (progress along the path, time normalisation or DTW) → `mimic_promp::Demo`s
//! ([`prepare`]) → ProMP and skill file ([`learn_skill`]).

use std::collections::BTreeMap;
use std::ops::RangeInclusive;
use std::path::PathBuf;

use glam::{DQuat, DVec3};
use mimic_promp::metrics::Metrics;
use mimic_promp::skill::{Placement, Provenance, SkillFile};
use mimic_promp::{Demo, FitOptions, ProMp};
use nalgebra::{DMatrix, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::align::{self, DtwOptions};
use crate::camera::DepthOptions;
use crate::clean;
use crate::conv;
use crate::error::{InvalidOption, LearnError};
use crate::hand::Pose;
use crate::io::{self, depth_path, GapReason, RawDemo, TableSpec};
use crate::progress::{self, Track};
use crate::workspace::{self, Applied, PlaceOptions, PlacementMode};

/// Default idle-trimming threshold for recordings (m/s).
pub const DEFAULT_TRIM_SPEED: f64 = 0.025;
/// Default smoothing of recordings (σ in frames of the local quadratic fit, [`clean::smooth`]):
/// enough to calm the keypoint jitter for idle trimming and progress, little enough to keep the
/// corners of a 6–8 cm digit (the mean of ten demonstrations averages the rest).
pub const DEFAULT_SMOOTH_FRAMES: f64 = 1.0;

/// Samples per demonstration on the common phase grid: the range of
/// [`PrepareOptions::samples`], into which the default (the median demonstration length) is
/// clamped. At least 20, more than a digit's 18 basis functions, so the data and not the ridge
/// term pins every weight; at most 2000 (a LASA demonstration has 1000).
pub const SAMPLES_RANGE: RangeInclusive<usize> = 20..=2000;

/// Fewest samples (frames, or CSV rows) a demonstration may keep after cleaning: every
/// demonstration is stretched over the whole phase of the skill, so a fragment would be learned
/// as if it were the whole motion.
pub const MIN_DEMO_SAMPLES: usize = 10;

/// How far below the table plane (z = 0 of {R}) the hand may appear before it is refused (m): a
/// pinch point never goes through the table, a few millimetres are estimation noise.
pub const BELOW_TABLE_TOLERANCE_M: f64 = 0.01;

/// One input file or folder and its format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// A recording folder (keypoints.jsonl, depth/, camera.json, table.json): one demonstration.
    Recording(PathBuf),
    /// A pose CSV (`t,x,y,z,qw,qx,qy,qz`, optional `demo` column), robot frame.
    Poses(PathBuf),
    /// A LASA CSV (`demo,t,x_mm,y_mm`).
    Lasa(PathBuf),
    /// TCP poses of one topic of an MCAP file (`None`: its only pose topic, or a mimic
    /// recording's actual TCP), robot frame: one demonstration.
    Mcap {
        /// The file.
        path: PathBuf,
        /// The pose topic.
        topic: Option<String>,
    },
}

impl Input {
    /// The path.
    pub fn path(&self) -> &std::path::Path {
        match self {
            Input::Recording(p) | Input::Poses(p) | Input::Lasa(p) => p,
            Input::Mcap { path, .. } => path,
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
    /// Time normalisation only (every demo resampled onto the common phase grid); their mean
    /// cuts corners where demonstrations are out of phase.
    None,
    /// Time normalisation, then DTW against the demo of median duration (matches nearest points,
    /// which shrinks the mean further; kept for comparison).
    Dtw,
    /// By progress along the path, registered against the mean path, timed by its curvature
    /// ([`crate::progress`]): the mean keeps the demonstrated size and shape. The default for
    /// recordings.
    Progress,
}

impl Alignment {
    /// Every alignment (for listings and CLI choices).
    pub const ALL: [Alignment; 3] = [Alignment::None, Alignment::Dtw, Alignment::Progress];

    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Alignment::None => "none",
            Alignment::Dtw => "dtw",
            Alignment::Progress => "progress",
        }
    }

    /// The default of a set: [`Alignment::Progress`] when it holds a recording (video estimates
    /// out of phase with each other), [`Alignment::None`] for CSV inputs only (taken as clean and
    /// already timed as wanted).
    pub fn default_for(recordings: bool) -> Alignment {
        if recordings {
            Alignment::Progress
        } else {
            Alignment::None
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
            .ok_or_else(|| {
                let names: Vec<&str> = Alignment::ALL.iter().map(|a| a.as_str()).collect();
                format!("{s:?}, expected one of {}", names.join(", "))
            })
    }
}

/// Options of [`prepare`]. `None` fields take a per-format default (recordings are noisy video
/// estimates; CSV inputs are taken as already clean and segmented).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrepareOptions {
    /// Workspace placement.
    pub place: PlaceOptions,
    /// Temporal alignment (default: [`Alignment::default_for`], progress for recordings, none for
    /// CSV inputs).
    pub align: Option<Alignment>,
    /// DTW band half-width as a fraction of the length.
    pub dtw_band: f64,
    /// Samples per demo on the common grid, in [`SAMPLES_RANGE`] (default: the median sample
    /// count of the cleaned demonstrations, clamped into that range).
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
    /// Smoothing σ in frames (local quadratic fit with Gaussian weights); 0 = off. Default:
    /// [`DEFAULT_SMOOTH_FRAMES`] for recordings, off otherwise.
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
            align: None,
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

impl PrepareOptions {
    /// Checks every option, naming the first bad one (the rule the CLI applies to its flags).
    pub fn validate(&self) -> Result<(), InvalidOption> {
        self.place.validate().map_err(|e| e.within("place"))?;
        self.depth.validate().map_err(|e| e.within("depth"))?;
        if let Some(s) = self.samples {
            if !SAMPLES_RANGE.contains(&s) {
                return Err(InvalidOption::new(
                    "samples",
                    format!(
                        "{s} outside {}..={}",
                        SAMPLES_RANGE.start(),
                        SAMPLES_RANGE.end()
                    ),
                ));
            }
        }
        non_negative("max_gap_s", Some(self.max_gap_s))?;
        non_negative("trim_speed", self.trim_speed)?;
        non_negative("smooth_frames", self.smooth_frames)?;
        if !(self.trim_window_s.is_finite() && self.trim_window_s > 0.0) {
            return Err(InvalidOption::new(
                "trim_window_s",
                format!("{} s must be > 0", self.trim_window_s),
            ));
        }
        if !(self.dtw_band > 0.0 && self.dtw_band <= 1.0) {
            return Err(InvalidOption::new(
                "dtw_band",
                format!(
                    "{} outside (0, 1] (a fraction of the length)",
                    self.dtw_band
                ),
            ));
        }
        if let Some(q) = self.reference_orientation {
            if !(q.is_finite() && q.length() > 0.5) {
                return Err(InvalidOption::new(
                    "reference_orientation",
                    format!("{q:?} is not a unit quaternion"),
                ));
            }
        }
        Ok(())
    }
}

fn non_negative(field: &str, v: Option<f64>) -> Result<(), InvalidOption> {
    match v {
        Some(v) if !(v.is_finite() && v >= 0.0) => Err(InvalidOption::new(
            field,
            format!("{v} must be a finite number ≥ 0"),
        )),
        _ => Ok(()),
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
    /// The alignment used.
    pub alignment: Alignment,
    /// Per demo (input order), the time stamp (s, on the demonstration's own clock) each sample
    /// of its grid was taken at: where the demonstration was at each phase. Anything else known
    /// per frame (e.g. a recording's ground truth) sampled at these times lines up with `demos`.
    /// A sample imputed over a bridged gap stands for the hand at its time.
    pub sample_times: Vec<Vec<f64>>,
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
    /// Per frame: bridged over a gap (interpolated) rather than observed.
    pub bridged: Vec<bool>,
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
        Input::Mcap { path, topic } => io::read_pose_mcap(path, topic.as_deref()),
    }
}

/// Refuses a demonstration whose hand goes through the table: a sign that the table points (or
/// the frame of a CSV) are wrong, not a motion to learn.
fn check_above_table(raw: &RawDemo) -> Result<(), LearnError> {
    let Some((k, z)) = raw.poses.iter().enumerate().find_map(|(k, p)| {
        p.filter(|p| p.position.z < -BELOW_TABLE_TOLERANCE_M)
            .map(|p| (k, p.position.z))
    }) else {
        return Ok(());
    };
    let lowest = raw
        .poses
        .iter()
        .flatten()
        .map(|p| p.position.z)
        .fold(f64::INFINITY, f64::min);
    if raw.recording {
        Err(LearnError::at_frame(
            &raw.path,
            k,
            format!(
                "the hand is {:.3} m below the table plane (down to {:.3} m in this recording): \
                 check the table points in table.json (or --table): o, c and p on the table top, \
                 p on the +y side, to the left of the line from o to c seen from above",
                -z, -lowest
            ),
        ))
    } else {
        Err(LearnError::in_file(
            &raw.source,
            format!(
                "sample {} (t = {} s) is {:.3} m below the table plane z = 0 of the robot frame \
                 (down to {:.3} m): poses must be in the robot frame, z up from the table top",
                k, raw.t[k], -z, -lowest
            ),
        ))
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
            Some((f, g @ (GapReason::NoDepth | GapReason::SaturatedDepth))) => {
                format!("{}: {}", depth_path(&raw.path, *f).display(), g.describe())
            }
            Some((_, g)) => g.describe().to_string(),
            None => "no pose".into(),
        }
    };
    check_above_table(&raw)?;
    let mut poses = raw.poses.clone();
    let filled = match clean::fill_gaps(&raw.t, &mut poses, opts.max_gap_s) {
        Ok(Some(f)) => f,
        Ok(None) => {
            let first = raw.gaps.first().map_or(0, |g| g.0);
            return Err(LearnError::at_frame(
                &raw.path,
                first,
                format!(
                    "no frame of the {frames} gives a usable hand pose; this one: {}",
                    reason_at(first)
                ),
            ));
        }
        Err(g) => {
            return Err(LearnError::at_frame(
                &raw.path,
                g.first,
                format!(
                "frames {}–{} ({} frames) have no usable hand pose (this one: {}); the observed \
                     frames {} and {} around them are {:.3} s apart, more than --max-gap {} s \
                     (a gap is bridged when the frames on either side are at most that far apart): \
                     re-record this part, or raise --max-gap",
                g.first,
                g.last,
                g.frames(),
                reason_at(g.first),
                g.first - 1,
                g.last + 1,
                g.duration_s,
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
    clean::smooth(&mut p, smooth_frames);
    let pos: Vec<DVec3> = p.iter().map(|x| x.position).collect();
    let moving = clean::active_range(&t, &pos, trim_speed, opts.trim_window_s);
    let (a, b) = clean::keep_rest_poses(&mut p, moving);
    let bridged: Vec<bool> = raw.poses[filled.first..filled.end][a..b]
        .iter()
        .map(Option::is_none)
        .collect();
    let t: Vec<f64> = t[a..b].to_vec();
    let p: Vec<Pose> = p[a..b].to_vec();
    if t.len() < MIN_DEMO_SAMPLES {
        let what = if raw.recording { "frames" } else { "rows" };
        return Err(LearnError::in_file(
            &raw.source,
            format!(
                "{} {what} left after cutting missing and idle ends; a demonstration needs at least \
                 {MIN_DEMO_SAMPLES} (a third of a second of video at 30 fps), or it is stretched \
                 over the whole skill: record it again, or leave it out",
                t.len()
            ),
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
        bridged,
        report,
    })
}

/// The median sample count of `cleaned` (the mean of the middle two, rounded up, for an even
/// count).
fn median_length(cleaned: &[CleanDemo]) -> usize {
    let mut l: Vec<usize> = cleaned.iter().map(|c| c.t.len()).collect();
    l.sort_unstable();
    match l.len() {
        0 => 0,
        m if m % 2 == 1 => l[m / 2],
        m => (l[m / 2 - 1] + l[m / 2]).div_ceil(2),
    }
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
    opts.validate()?;
    let mut cleaned = Vec::new();
    let align = opts
        .align
        .unwrap_or_else(|| Alignment::default_for(inputs.iter().any(Input::is_recording)));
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
    prepare_clean(cleaned, opts, align)
}

/// The set-level stages on cleaned demos: placement, task space, alignment (`align`; the one of
/// `opts` is resolved by [`prepare`]).
pub fn prepare_clean(
    cleaned: Vec<CleanDemo>,
    opts: &PrepareOptions,
    align: Alignment,
) -> Result<Prepared, LearnError> {
    opts.validate()?;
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
    let applied = workspace::fit(&mut positions, &opts.place).map_err(LearnError::Demos)?;
    let q_ref = opts.reference_orientation.unwrap_or_else(|| {
        mean_orientation(
            cleaned
                .iter()
                .flat_map(|c| c.poses.iter().map(|p| &p.rotation)),
        )
    });
    let q_ref_na = conv::quat_to_na(q_ref);
    let n = opts.samples.unwrap_or_else(|| {
        median_length(&cleaned).clamp(*SAMPLES_RANGE.start(), *SAMPLES_RANGE.end())
    });
    let rows: Vec<DMatrix<f64>> = cleaned
        .iter()
        .zip(&positions)
        .map(|(c, pos)| {
            let poses: Vec<_> = c
                .poses
                .iter()
                .zip(pos)
                .map(|(p, x)| (conv::vec_to_na(*x), conv::quat_to_na(p.rotation)))
                .collect();
            let rows = mimic_promp::task_space::task_trajectory(&poses, &q_ref_na);
            DMatrix::from_fn(rows.len(), 6, |i, k| rows[i][k])
        })
        .collect();
    // Per demo, the fractional frame each grid sample is taken at (frame index for progress,
    // grid row of the time normalisation for DTW, turned into times below).
    let uniform = |c: &CleanDemo, row: f64| {
        let (t0, t1) = (c.t[0], c.t[c.t.len() - 1]);
        t0 + (t1 - t0) * row / (n - 1).max(1) as f64
    };
    let (grids, sample_times): (Vec<DMatrix<f64>>, Vec<Vec<f64>>) = match align {
        Alignment::Progress => {
            let tracks: Vec<Track> = cleaned
                .iter()
                .zip(&rows)
                .map(|(c, rows)| Track {
                    t: &c.t,
                    rows,
                    bridged: &c.bridged,
                })
                .collect();
            let aligned = progress::align_by_progress(&tracks, n);
            let times = cleaned
                .iter()
                .zip(&aligned.at)
                .map(|(c, at)| {
                    let index: Vec<f64> = (0..c.t.len()).map(|k| k as f64).collect();
                    at.iter()
                        .map(|&x| progress::interp(&index, &c.t, x))
                        .collect()
                })
                .collect();
            (aligned.rows, times)
        }
        Alignment::None | Alignment::Dtw => {
            let mut grids: Vec<DMatrix<f64>> = cleaned
                .iter()
                .zip(&rows)
                .map(|(c, y)| align::normalise_time(&c.t, y, n))
                .collect();
            let mut times: Vec<Vec<f64>> = cleaned
                .iter()
                .map(|c| (0..n).map(|j| uniform(c, j as f64)).collect())
                .collect();
            if align == Alignment::Dtw {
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
                for (i, (g, times)) in grids.iter_mut().zip(&mut times).enumerate() {
                    if i != r {
                        let taus =
                            align::dtw_warp(&reference, g, &dtw).map_err(LearnError::Demos)?;
                        let mut row = vec![0.0; g.ncols()];
                        let mut warped = DMatrix::zeros(n, g.ncols());
                        for (j, &tau) in taus.iter().enumerate() {
                            align::catmull_rom(g, tau, &mut row);
                            warped.row_mut(j).copy_from_slice(&row);
                            times[j] = uniform(&cleaned[i], tau);
                        }
                        *g = warped;
                    }
                }
            }
            (grids, times)
        }
    };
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
        alignment: align,
        sample_times,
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

impl LearnConfig {
    /// Checks every option, naming the first bad one by its path (`prepare.samples`,
    /// `fit.n_basis`, `duration_s`, ...): the one statement of the rules, which the CLI maps onto
    /// its flags.
    pub fn validate(&self) -> Result<(), InvalidOption> {
        self.prepare.validate().map_err(|e| e.within("prepare"))?;
        self.fit.validate().map_err(|e| match e {
            mimic_promp::PrompError::BasisCount { n, max } => InvalidOption::new(
                "fit.n_basis",
                format!("{n} outside 1..={max} basis functions per dimension"),
            ),
            mimic_promp::PrompError::BasisWidth { width } => InvalidOption::new(
                "fit.width",
                format!("{width} is not a positive finite number (the paper uses 0.01)"),
            ),
            mimic_promp::PrompError::InvalidOption { field, reason } => {
                InvalidOption::new(format!("fit.{field}"), reason)
            }
            other => InvalidOption::new("fit", other.to_string()),
        })?;
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(InvalidOption::new(
                    "duration_s",
                    format!("{d} s must be > 0"),
                ));
            }
        }
        Ok(())
    }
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
    config.validate()?;
    let prepared = prepare(inputs, &config.prepare)?;
    let fit = &config.fit;
    let promp = ProMp::fit(&prepared.demos, fit)?;
    let metrics = mimic_promp::metrics::evaluate(&promp, &prepared.demos, fit)?;
    let duration_s = config.duration_s.unwrap_or(prepared.duration_s);
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(LearnError::Demos(format!(
            "the demonstrations last {duration_s} s; give the skill a duration (--duration)"
        )));
    }
    let provenance = Provenance {
        created_by: producer(),
        inputs: prepared.sources.clone(),
        options: serde_json::to_value(config)
            .map_err(|e| InvalidOption::new("configuration", format!("cannot be recorded: {e}")))?,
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
