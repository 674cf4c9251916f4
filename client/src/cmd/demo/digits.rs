//! `mimic demo digits`: the paper's digits experiment (Figures 4, 5 and 7).
//!
//! synthetic RGB-D hand recordings (keypoints + depth) → the full pipeline (hand → pose → table
//! frame → workspace → time normalisation) → one ProMP per digit → skill files → mimicd draws
//! every digit on the sheet, side by side in a 2×5 grid, lifting the pen in between.
//!
//! Each digit is judged against the generator's ground truth without the pipeline's windows
//! and timing (path-length ratio and shape RMS of the mean, [`common::truth`]) and on what the
//! robot drew (tracking, drawn path against the mean).
//!
//! [`common::truth`]: super::common::truth

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use mimic_learn::pipeline::LearnConfig;
use mimic_synth::SetKind;
use rayon::prelude::*;
use serde::Serialize;

use super::common::daemon_guard::{DaemonGuard, DaemonReport};
use super::common::motion::{RecordRuns, RunRecorder, Sample};
use super::common::paper_figures;
use super::common::progress::Progress;
use super::common::recordings;
use super::common::report::{self, DrawRow, SweepPoint};
use super::common::sheet;
use super::common::skill::{self, LearnedSkill};
use super::common::truth;
use super::common::video::{self, VideoArgs};
use crate::exit::{Exit, FAILURE, UNAVAILABLE};
use crate::Global;

/// Arguments of `mimic demo digits`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Synthetic hand recordings per digit (the paper uses 10; at least 2).
    #[arg(long, default_value_t = 10)]
    pub demos: usize,
    /// Basis functions per dimension of each ProMP (the paper uses 18).
    #[arg(long, default_value_t = 18)]
    pub basis: usize,
    /// Digits to learn and draw, comma separated (each 0–9).
    #[arg(long, value_delimiter = ',', default_value = "0,1,2,3,4,5,6,7,8,9")]
    pub digits: Vec<u8>,
    /// Seed of the synthetic demonstrations (same seed, same recordings, same report).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder: recordings/, skills/, figures and report.json.
    #[arg(long, default_value = "out/digits")]
    pub out: PathBuf,
    /// Basis counts of the Figure 5 sweep, FROM:TO[:STEP].
    #[arg(long, default_value = "4:30:2")]
    pub sweep: String,
    /// Learn, evaluate and plot only; do not execute on mimicd.
    #[arg(long)]
    pub no_run: bool,
    /// Keep the synthetic recordings (depth images: about 5 MB per demonstration) in OUT/recordings.
    #[arg(long)]
    pub keep_recordings: bool,
    #[command(flatten)]
    pub record: RecordRuns,
    /// execution.mp4.
    #[command(flatten)]
    pub video: VideoArgs,
}

/// Where digit `d` is drawn: a 2×5 grid on the sheet (row 0 = digits 0–4 at the far half, read
/// left to right from the writer's side; the writer's left is +y).
pub fn grid_offset(d: u8) -> [f64; 2] {
    let row = f64::from(d / 5);
    let col = f64::from(d % 5);
    [0.045 - 0.09 * row, 0.056 * (2.0 - col)]
}

/// How fast the daemon executed: simulated time against wall time, measured in the same run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Execution {
    /// Simulated seconds of the execution stage (moves, approaches and drawing).
    pub sim_s: f64,
    /// Wall-clock seconds of the execution stage.
    pub wall_s: f64,
    /// `sim_s / wall_s`: 1 = real time; the fast clock runs faster.
    pub sim_per_wall: f64,
}

/// Everything `demo digits` reports (`report.json`, and `--json` on stdout).
#[derive(Debug, Serialize)]
pub struct DigitsReport {
    /// Per digit.
    pub digits: Vec<DrawRow>,
    /// The daemon that drew them (none with `--no-run`).
    #[serde(flatten)]
    pub daemon: DaemonReport,
    /// Figure files written.
    pub figures: Vec<String>,
    /// MCAP recordings of the runs (`--record`).
    pub recordings: Vec<String>,
    /// The video of every digit drawn (`execution.mp4`), unless `--no-video` or `--no-run`.
    pub video: Option<String>,
    /// Skill files written.
    pub skills: Vec<String>,
    /// The Figure 5 sweep.
    pub sweep: Vec<SweepPoint>,
    /// Demonstrations per digit.
    pub demos: usize,
    /// Basis functions per dimension.
    pub basis: usize,
    /// Seed.
    pub seed: u64,
    /// Wall time per stage (s).
    pub timings_s: serde_json::Value,
    /// Simulated against wall time of the execution stage.
    pub execution: Option<Execution>,
    /// Total wall time (s).
    pub wall_time_s: f64,
    /// Every digit passed.
    pub ok: bool,
}

fn check_args(a: &Args) -> anyhow::Result<Vec<usize>> {
    let usage = |m: String| anyhow::Error::new(Exit::new(UNAVAILABLE, m));
    report::check_counts(Some(a.demos), a.basis)?;
    if a.digits.is_empty() {
        return Err(usage(
            "--digits: give at least one digit, e.g. --digits 0,3,7".into(),
        ));
    }
    if let Some(d) = a.digits.iter().find(|&&d| d > 9) {
        return Err(usage(format!("--digits: {d} is not a digit (0–9)")));
    }
    let mut seen = [false; 10];
    for &d in &a.digits {
        if std::mem::replace(&mut seen[d as usize], true) {
            return Err(usage(format!("--digits: {d} is given twice")));
        }
    }
    report::parse_sweep(&a.sweep).map_err(usage)
}

/// The skill name (and recordings folder) of digit `d`.
fn digit_name(d: u8) -> String {
    format!("digit_{d}")
}

/// Generates the recordings of every requested digit (digits in parallel), in `a.digits` order.
fn synthesize(a: &Args, rec_dir: &Path, progress: &Progress) -> anyhow::Result<Vec<Vec<PathBuf>>> {
    a.digits
        .par_iter()
        .map(|&d| {
            let dir = rec_dir.join(digit_name(d));
            recordings::write_set(SetKind::Digit(d), a.demos, a.seed, &dir, progress)
        })
        .collect()
}

/// Learns digit `d` from its recordings `dirs` and measures the mean against the ground truth:
/// the skill (saved in `skill_dir`) and its row, not yet drawn or judged.
fn learn_digit(
    d: u8,
    dirs: &[PathBuf],
    config: &LearnConfig,
    skill_dir: &Path,
) -> anyhow::Result<(LearnedSkill, DrawRow)> {
    let name = digit_name(d);
    let s = skill::learn(
        &name,
        &skill::recording_inputs(dirs),
        config,
        skill::skill_path(skill_dir, &name),
    )?;
    let (prepared, promp) = (&s.learned.prepared, &s.learned.promp);
    let truth = truth::read_mapped(dirs, prepared)
        .with_context(|| format!("reading the ground truth of {name}"))?;
    let timed = truth::timed_mean(&truth, prepared)?;
    let g = grid_offset(d);
    let mut row = DrawRow::new(&s, Some(d), [g[0], g[1], sheet::pen_down_offset(&s)]);
    let shape = truth::shape_of_mean(&truth, promp);
    row.path_length_ratio = shape.map(|m| m.path_length_ratio);
    row.shape_rms_m = shape.map(|m| m.shape_rms_m);
    row.mean_to_truth_rms_m = truth::mean_to_timed_truth(promp, prepared, &timed);
    Ok((s, row))
}

/// Runs `mimic demo digits`.
pub fn run(a: &Args, global: &Global) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let counts = check_args(a)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating the output folder {}", a.out.display()))?;
    let (rec_dir, skill_dir) = (a.out.join("recordings"), a.out.join("skills"));
    std::fs::create_dir_all(&skill_dir)
        .with_context(|| format!("creating {}", skill_dir.display()))?;
    let nd = a.digits.len() as u64;
    let runs = if a.no_run { 0 } else { nd };
    let progress = Progress::new(
        nd * a.demos as u64 + nd + counts.len() as u64 + runs + 1,
        global.json,
    );
    let mut timings = serde_json::Map::new();
    let mut lap = Instant::now();
    let mut mark = |name: &str, lap: &mut Instant| {
        timings.insert(name.into(), serde_json::json!(lap.elapsed().as_secs_f64()));
        *lap = Instant::now();
    };

    progress.stage(format!("synthesising {} recordings", nd as usize * a.demos));
    let sets = synthesize(a, &rec_dir, &progress)?;
    mark("synthesise", &mut lap);

    progress.stage("learning: keypoints + depth → poses → robot frame → ProMP");
    let config = skill::learn_config(a.basis);
    let (skills, mut rows): (Vec<LearnedSkill>, Vec<DrawRow>) = a
        .digits
        .par_iter()
        .zip(&sets)
        .map(|(&d, dirs)| {
            let learned = learn_digit(d, dirs, &config, &skill_dir);
            progress.inc(1);
            learned
        })
        .collect::<anyhow::Result<Vec<_>>>()?
        .into_iter()
        .unzip();
    if !a.keep_recordings {
        recordings::remove(&rec_dir)?;
    }
    mark("learn", &mut lap);

    progress.stage("Figure 5 sweep over the number of basis functions");
    let demo_sets: Vec<&[mimic_promp::Demo]> = skills
        .iter()
        .map(|s| s.learned.prepared.demos.as_slice())
        .collect();
    let sweep = report::sweep(&demo_sets, &counts, &config.fit)?;
    progress.inc(counts.len() as u64);
    mark("sweep", &mut lap);

    let mut daemon = DaemonReport::default();
    let mut execution = None;
    let mut recordings = Vec::new();
    let mut executed: Vec<Vec<Sample>> = vec![Vec::new(); skills.len()];
    if !a.no_run {
        progress.stage("connecting to mimicd");
        let mut guard = DaemonGuard::acquire(&global.instance, "digits", &a.out)?;
        progress.println(guard.announcement(&global.instance));
        let wall = Instant::now();
        let sim0 = guard.client.status().map(|s| s.sim_time);
        let res = (|| {
            let mut recorder = a.record.recorder(&a.out, "digits")?;
            draw_all(
                &mut guard,
                &skills,
                &mut rows,
                &mut executed,
                &progress,
                recorder.as_mut(),
            )?;
            Ok::<_, anyhow::Error>(RecordRuns::files(recorder.as_ref()))
        })();
        let sim1 = guard.client.status().map(|s| s.sim_time);
        let used = guard.finish();
        recordings = res?;
        daemon = used?;
        if let (Ok(a0), Ok(a1)) = (sim0, sim1) {
            // Simulated seconds per wall-clock second of the execution stage (1.0 = real time).
            let wall_s = wall.elapsed().as_secs_f64();
            execution = Some(Execution {
                sim_s: a1 - a0,
                wall_s,
                sim_per_wall: (a1 - a0) / wall_s.max(1e-9),
            });
        }
        mark("execute", &mut lap);
    }
    for r in &mut rows {
        r.judge(!a.no_run);
    }

    progress.stage("figures");
    let figures = paper_figures::drawing_figures(&a.out, &skills, &rows, &executed, &sweep)?;
    progress.inc(1);
    mark("figures", &mut lap);
    let runs: Vec<video::Run> = skills
        .iter()
        .zip(&executed)
        .map(|(s, samples)| video::Run {
            label: s.name().to_string(),
            samples,
            promp: Some(&s.learned.promp),
        })
        .collect();
    let video = video::write(&a.out, "digits", &runs, &a.video, &progress)?;
    mark("video", &mut lap);
    progress.finish();

    let ok = rows.iter().all(|r| r.ok);
    let rep = DigitsReport {
        digits: rows,
        daemon,
        figures: figures.iter().map(|p| p.display().to_string()).collect(),
        recordings,
        video: video.map(|p| p.display().to_string()),
        skills: skills
            .iter()
            .map(|s| s.path.display().to_string())
            .collect(),
        sweep,
        demos: a.demos,
        basis: a.basis,
        seed: a.seed,
        timings_s: serde_json::Value::Object(timings),
        execution,
        wall_time_s: t0.elapsed().as_secs_f64(),
        ok,
    };
    report::write_json(&a.out.join("report.json"), &rep)?;
    let failure = (!ok).then(|| {
        let bad: Vec<String> = rep
            .digits
            .iter()
            .filter(|r| !r.ok)
            .map(|r| r.skill.clone())
            .collect();
        (
            FAILURE,
            format!(
                "{} failed its acceptance check: {}",
                bad.len(),
                bad.join(", ")
            ),
        )
    });
    report::emit(global, &rep, || print_human(&rep, &a.out), failure)
}

/// Draws every skill one after another, pen lifted in between.
fn draw_all(
    guard: &mut DaemonGuard,
    skills: &[LearnedSkill],
    rows: &mut [DrawRow],
    executed: &mut [Vec<Sample>],
    progress: &Progress,
    mut recorder: Option<&mut RunRecorder>,
) -> anyhow::Result<()> {
    let client = &mut guard.client;
    let stream = client.subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)?;
    sheet::require_drawing_scene(&stream)?;
    for (i, s) in skills.iter().enumerate() {
        progress.stage(format!("drawing {}", s.name()));
        let off = rows[i].offset_m;
        executed[i] = sheet::draw_one(
            client,
            &stream,
            s,
            off,
            &mut rows[i],
            recorder.as_deref_mut(),
        )?;
        progress.inc(1);
    }
    Ok(())
}

fn print_human(rep: &DigitsReport, out: &Path) {
    println!(
        "mimic demo digits: {} digits × {} demonstrations, {} basis functions",
        rep.digits.len(),
        rep.demos,
        rep.basis
    );
    println!("{}", rep.daemon.describe());
    print!("{}", report::draw_table(&rep.digits));
    println!("Figure 5 sweep (mean over digits):");
    for p in &rep.sweep {
        println!(
            "  n = {:>2}: reproduction error {:.3} mm, log-likelihood {:.3} per sample",
            p.n_basis,
            p.reproduction_error_m * 1e3,
            p.log_likelihood_per_sample
        );
    }
    if let Some(e) = rep.execution {
        println!(
            "execution: {:.1} s simulated in {:.1} s wall time ({:.1}× real time)",
            e.sim_s, e.wall_s, e.sim_per_wall
        );
    }
    println!("figures: {}", rep.figures.join(", "));
    if let Some(v) = &rep.video {
        println!("video: {v}");
    }
    println!("report: {}", out.join("report.json").display());
    println!(
        "{}: {} of {} digits passed in {:.1} s",
        if rep.ok { "OK" } else { "FAILED" },
        rep.digits.iter().filter(|r| r.ok).count(),
        rep.digits.len(),
        rep.wall_time_s
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_fits_on_the_sheet_without_overlap() {
        use mimic_sim::scene::on_sheet;
        let cells: Vec<[f64; 2]> = (0..10).map(grid_offset).collect();
        for (i, a) in cells.iter().enumerate() {
            // A digit (≤ 8 cm tall along x, ≤ 5 cm wide along y) centred at the sheet centre + offset.
            for corner in [
                [-0.04, -0.025],
                [0.04, 0.025],
                [-0.04, 0.025],
                [0.04, -0.025],
            ] {
                assert!(
                    on_sheet(0.5 + a[0] + corner[0], a[1] + corner[1]),
                    "digit {i} leaves the sheet"
                );
            }
            for b in &cells[i + 1..] {
                assert!(
                    (a[0] - b[0]).abs() >= 0.08 || (a[1] - b[1]).abs() >= 0.05,
                    "cells overlap"
                );
            }
        }
    }

    #[test]
    fn bad_arguments_are_usage_errors() {
        let base = Args {
            demos: 3,
            basis: 18,
            digits: vec![1, 2],
            seed: 0,
            out: PathBuf::from("x"),
            sweep: "4:8".into(),
            no_run: true,
            keep_recordings: false,
            record: RecordRuns::default(),
            video: VideoArgs::default(),
        };
        assert!(check_args(&base).is_ok());
        for bad in [
            Args {
                demos: 1,
                ..clone_args(&base)
            },
            Args {
                digits: vec![12],
                ..clone_args(&base)
            },
            Args {
                digits: vec![3, 3],
                ..clone_args(&base)
            },
            Args {
                basis: 0,
                ..clone_args(&base)
            },
            Args {
                sweep: "a".into(),
                ..clone_args(&base)
            },
        ] {
            let e = check_args(&bad).unwrap_err();
            assert_eq!(crate::exit::code_of(&e), UNAVAILABLE, "{e}");
        }
    }

    fn clone_args(a: &Args) -> Args {
        Args {
            digits: a.digits.clone(),
            out: a.out.clone(),
            sweep: a.sweep.clone(),
            ..*a
        }
    }
}
