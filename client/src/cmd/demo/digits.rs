//! `mimic demo digits`: the paper's digits experiment (Figures 4, 5 and 7).
//!
//! synthetic RGB-D hand recordings (keypoints + depth) → the full pipeline (hand → pose → table
//! frame → workspace → time normalisation) → one ProMP per digit → skill files → mimicd draws
//! every digit on the sheet, side by side in a 2×5 grid, lifting the pen in between.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use mimic_learn::pipeline::{self, Input, LearnConfig, Learned, Prepared};
use mimic_promp::FitOptions;
use mimic_synth::{self as synth, SynthOptions, Task};
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::Serialize;

use super::daemon_guard::{DaemonGuard, DaemonKind};
use super::draw;
use super::progress::Progress;
use super::report::{self, DrawRow, SweepPoint};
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
}

/// Height the pen is lifted between digits (m).
pub const LIFT_M: f64 = 0.05;

/// Where digit `d` is drawn: a 2×5 grid on the sheet (row 0 = digits 0–4 at the far half, read
/// left to right from the writer's side; the writer's left is +y).
pub fn grid_offset(d: u8) -> [f64; 2] {
    let row = f64::from(d / 5);
    let col = f64::from(d % 5);
    [0.045 - 0.09 * row, 0.056 * (2.0 - col)]
}

/// A learned skill with what the report and figures need.
pub struct LearnedSkill {
    /// Skill name.
    pub name: String,
    /// Prepared demonstrations, ProMP, metrics and skill file.
    pub learned: Learned,
    /// Time-aligned mean of the ground-truth TCP path (T×3, robot frame), if known.
    pub truth: Option<DMatrix<f64>>,
    /// Skill file path.
    pub path: PathBuf,
}

impl LearnedSkill {
    /// Writes the skill file of `learned` to `path` and keeps everything together.
    pub fn save(
        name: String,
        learned: Learned,
        truth: Option<DMatrix<f64>>,
        path: PathBuf,
    ) -> anyhow::Result<LearnedSkill> {
        learned
            .skill
            .save(&path)
            .with_context(|| format!("saving {}", path.display()))?;
        Ok(LearnedSkill {
            name,
            learned,
            truth,
            path,
        })
    }

    /// RMS 3-D distance of the ProMP mean to the ground truth on the demonstrations' grid.
    pub fn mean_to_truth(&self) -> Option<f64> {
        let truth = self.truth.as_ref()?;
        let phases = self.learned.prepared.demos.first()?.phases();
        let mean = self.learned.promp.mean_trajectory(&phases);
        let n = truth.nrows().min(mean.nrows());
        if n == 0 {
            return None;
        }
        let s: f64 = (0..n)
            .map(|r| {
                (0..3)
                    .map(|k| (mean[(r, k)] - truth[(r, k)]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        Some((s / n as f64).sqrt())
    }
}

/// Learns recordings through the pipeline (the same call as `mimic learn`); with `truth`, also
/// maps each recording's `ground_truth.csv` through the same cleaning window, placement and time
/// normalisation and averages it.
pub fn learn_recordings(
    name: &str,
    dirs: &[PathBuf],
    config: &LearnConfig,
    truth: bool,
) -> anyhow::Result<(Learned, Option<DMatrix<f64>>)> {
    let inputs: Vec<Input> = dirs.iter().cloned().map(Input::Recording).collect();
    let learned = pipeline::learn_skill(name, &inputs, config)?;
    let truth = if truth {
        Some(truth_mean(dirs, &learned.prepared)?)
    } else {
        None
    };
    Ok((learned, truth))
}

/// The ground-truth TCP path of each recording, cut to the frames the pipeline kept, mapped by
/// the same placement, time-normalised onto the demonstrations' grid and averaged.
fn truth_mean(dirs: &[PathBuf], prepared: &Prepared) -> anyhow::Result<DMatrix<f64>> {
    let n = prepared.demos.first().map_or(0, |d| d.len());
    let mut acc = DMatrix::zeros(n, 3);
    for (i, (dir, report)) in dirs.iter().zip(&prepared.reports).enumerate() {
        let path = dir.join("ground_truth.csv");
        let gt = synth::read_ground_truth(&path)?;
        let [t0, t1] = report.window_s;
        let kept: Vec<_> = gt
            .iter()
            .filter(|g| g.t >= t0 - 1e-9 && g.t <= t1 + 1e-9)
            .collect();
        if kept.len() < 2 {
            anyhow::bail!(
                "{}: no ground-truth rows between {t0} and {t1} s (recording and ground truth disagree)",
                path.display()
            );
        }
        let t: Vec<f64> = kept.iter().map(|g| g.t).collect();
        let mut y = DMatrix::zeros(kept.len(), 3);
        for (r, g) in kept.iter().enumerate() {
            let p = prepared.applied.map(i, g.tcp.position);
            for c in 0..3 {
                y[(r, c)] = p[c];
            }
        }
        acc += mimic_learn::align::normalise_time(&t, &y, n);
    }
    Ok(acc / dirs.len().max(1) as f64)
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

/// Learning configuration of the synthetic recordings with `n_basis` basis functions: the
/// pipeline's defaults (the generator's longest gap, its 5-frame occlusion, is 0.2 s, within the
/// default `max_gap_s`), exactly what `mimic learn --format recording --basis N` uses.
pub fn recording_config(n_basis: usize) -> LearnConfig {
    LearnConfig {
        fit: FitOptions {
            n_basis,
            ..FitOptions::default()
        },
        ..LearnConfig::default()
    }
}

/// Everything `demo digits` reports (`report.json`, and `--json` on stdout).
#[derive(Debug, Serialize)]
pub struct DigitsReport {
    /// Per digit.
    pub digits: Vec<DrawRow>,
    /// `"private"` or `"existing"` (absent with `--no-run`).
    pub daemon: Option<DaemonKind>,
    /// Instance used.
    pub instance: Option<String>,
    /// Exit code of the private daemon after SIGTERM.
    pub daemon_exit_code: Option<i32>,
    /// Figure files written.
    pub figures: Vec<String>,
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

/// Generates the recordings of every requested digit (in parallel).
fn synthesize(a: &Args, rec_dir: &Path, progress: &Progress) -> anyhow::Result<Vec<Vec<PathBuf>>> {
    let jobs: Vec<(u8, usize)> = a
        .digits
        .iter()
        .flat_map(|&d| (0..a.demos).map(move |i| (d, i)))
        .collect();
    let dirs: Vec<PathBuf> = jobs
        .par_iter()
        .map(|&(d, i)| -> anyhow::Result<PathBuf> {
            // Each digit gets its own variations, like `mimic synth`.
            let opts = SynthOptions {
                seed: a.seed.wrapping_add(1000 * u64::from(d)),
                ..SynthOptions::default()
            };
            let dir = rec_dir
                .join(format!("digit_{d}"))
                .join(format!("demo_{i:02}"));
            if dir.exists() {
                std::fs::remove_dir_all(&dir)
                    .with_context(|| format!("clearing {}", dir.display()))?;
            }
            synth::write_recording(&synth::generate(Task::Digit(d), i, &opts), &dir)
                .with_context(|| format!("writing the synthetic recording {}", dir.display()))?;
            progress.inc(1);
            Ok(dir)
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(dirs.chunks(a.demos).map(<[PathBuf]>::to_vec).collect())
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
    let config = recording_config(a.basis);
    let fit = config.fit;
    let skills: Vec<LearnedSkill> = a
        .digits
        .par_iter()
        .zip(&sets)
        .map(|(&d, dirs)| -> anyhow::Result<LearnedSkill> {
            let name = format!("digit_{d}");
            let (learned, truth) = learn_recordings(&name, dirs, &config, true)
                .with_context(|| format!("learning digit {d}"))?;
            let path = skill_dir.join(format!("{name}.json"));
            let skill = LearnedSkill::save(name, learned, truth, path)?;
            progress.inc(1);
            Ok(skill)
        })
        .collect::<anyhow::Result<_>>()?;
    if !a.keep_recordings {
        std::fs::remove_dir_all(&rec_dir)
            .with_context(|| format!("removing {}", rec_dir.display()))?;
    }
    mark("learn", &mut lap);

    progress.stage("Figure 5 sweep over the number of basis functions");
    let demo_sets: Vec<&[mimic_promp::Demo]> = skills
        .iter()
        .map(|s| s.learned.prepared.demos.as_slice())
        .collect();
    let sweep = report::sweep(&demo_sets, &counts, &fit)?;
    progress.inc(counts.len() as u64);
    mark("sweep", &mut lap);

    let mut rows: Vec<DrawRow> = a
        .digits
        .iter()
        .zip(&skills)
        .map(|(&d, s)| {
            let g = grid_offset(d);
            DrawRow {
                digit: Some(d),
                skill: s.name.clone(),
                ok: false,
                failures: Vec::new(),
                tracking_rms_m: None,
                tracking_max_m: None,
                drawn_to_mean_rms_m: None,
                mean_to_truth_rms_m: s.mean_to_truth(),
                duration_s: None,
                overruns: None,
                drawn_samples: 0,
                telemetry_missed: 0,
                offset_m: [g[0], g[1], pen_down_offset(s)],
                reproduction_error_m: s.learned.metrics.reproduction_error_m,
                log_likelihood_per_sample: s.learned.metrics.log_likelihood_per_sample,
                telemetry_hash: None,
            }
        })
        .collect();

    let mut daemon = None;
    let mut instance = None;
    let mut daemon_exit_code = None;
    let mut execution = None;
    let mut executed: Vec<Vec<draw::Sample>> = vec![Vec::new(); skills.len()];
    if !a.no_run {
        progress.stage("connecting to mimicd");
        let mut guard = DaemonGuard::acquire(&global.instance, "digits", &a.out)?;
        daemon = Some(guard.kind);
        instance = Some(guard.instance.clone());
        progress.println(match guard.kind {
            DaemonKind::Existing => {
                format!("using the mimicd serving instance {:?}", guard.instance)
            }
            DaemonKind::Private => format!(
                "no mimicd served {:?}: started a private headless one ({:?}, fast clock)",
                global.instance, guard.instance
            ),
        });
        let wall = Instant::now();
        let sim0 = guard.client.status().map(|s| s.sim_time);
        let res = draw_all(&mut guard, &skills, &mut rows, &mut executed, &progress);
        let sim1 = guard.client.status().map(|s| s.sim_time);
        let stop = guard.shutdown();
        res?;
        daemon_exit_code = stop?;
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
    let figures = super::figures::digits(&a.out, &skills, &rows, &executed, &sweep)?;
    progress.inc(1);
    mark("figures", &mut lap);
    progress.finish();

    let ok = rows.iter().all(|r| r.ok);
    let rep = DigitsReport {
        digits: rows,
        daemon,
        instance,
        daemon_exit_code,
        figures: figures.iter().map(|p| p.display().to_string()).collect(),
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

/// z offset that puts the mean's tip on the sheet surface: the workspace fit leaves the lowest
/// demonstrated point 0.7 mm above the box floor, and the mean of several demonstrations drawn
/// with different pen tilts lies higher than that; the pen must touch the paper.
pub fn pen_down_offset(s: &LearnedSkill) -> f64 {
    let ph = draw::phases(200);
    let mean = s.learned.promp.mean_trajectory(&ph);
    let mut z: Vec<f64> = (0..mean.nrows()).map(|r| mean[(r, 2)]).collect();
    z.sort_by(f64::total_cmp);
    mimic_sim::scene::SHEET_TOP_Z - z[z.len() / 2]
}

/// Pushes every skill and draws them one after another, pen lifted in between.
fn draw_all(
    guard: &mut DaemonGuard,
    skills: &[LearnedSkill],
    rows: &mut [DrawRow],
    executed: &mut [Vec<draw::Sample>],
    progress: &Progress,
) -> anyhow::Result<()> {
    let client = &mut guard.client;
    for s in skills {
        client
            .push(&s.learned.skill)
            .with_context(|| format!("pushing {}", s.path.display()))?;
    }
    let stream = client.subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)?;
    require_drawing_scene(&stream)?;
    for (i, s) in skills.iter().enumerate() {
        progress.stage(format!("drawing {}", s.name));
        let off = rows[i].offset_m;
        executed[i] = draw_one(client, &stream, s, off, &mut rows[i])?;
        progress.inc(1);
    }
    Ok(())
}

/// Refuses a daemon whose scene has objects on the table (`scene_place`): the hand would sweep
/// them across the drawing area.
pub fn require_drawing_scene(stream: &crate::ipc::TelemetryStream) -> anyhow::Result<()> {
    let t = super::place::latest(stream)?;
    if t.object_pos != [0.0; 3] {
        return Err(Exit::new(
            UNAVAILABLE,
            "the mimicd serving this instance runs a scene with objects (scene_place); drawing needs              `mimicd --scene digits` (or pick another --instance and let the demo start its own)",
        )
        .into());
    }
    Ok(())
}

/// Lift → above the start → run → lift: draws one skill at `off`, filling its row.
pub fn draw_one(
    client: &mut crate::ipc::DaemonClient,
    stream: &crate::ipc::TelemetryStream,
    s: &LearnedSkill,
    off: [f64; 3],
    row: &mut DrawRow,
) -> anyhow::Result<Vec<draw::Sample>> {
    let q_ref = s.learned.skill.reference_orientation();
    let start = draw::start_pose(&s.learned.promp, &q_ref, off);
    let mut above = start;
    above[2] += LIFT_M;
    draw::move_to(client, &above)?;
    let req = crate::ipc::RunRequest {
        offset: Some(off),
        ..crate::ipc::RunRequest::new(&s.name)
    };
    let ex = draw::run_skill(client, stream, &req)?;
    row.set_executed(&ex);
    let z0 = mimic_sim::scene::SHEET_TOP_Z;
    let drawn = draw::drawn_path(&ex.samples, z0, mimic_sim::scene::PEN_CONTACT_TOL);
    row.drawn_samples = drawn.len();
    let mean: Vec<[f64; 2]> = {
        let m = s.learned.promp.mean_trajectory(&draw::phases(2000));
        (0..m.nrows())
            .map(|r| [m[(r, 0)] + off[0], m[(r, 1)] + off[1]])
            .collect()
    };
    row.drawn_to_mean_rms_m = draw::rms_to_polyline(&drawn, &mean);
    let f = ex.result.final_tcp;
    draw::move_to(client, &[f[0], f[1], f[2] + LIFT_M, f[3], f[4], f[5], f[6]])?;
    Ok(ex.samples)
}

fn print_human(rep: &DigitsReport, out: &Path) {
    println!(
        "mimic demo digits: {} digits × {} demonstrations, {} basis functions",
        rep.digits.len(),
        rep.demos,
        rep.basis
    );
    match rep.daemon {
        Some(DaemonKind::Private) => println!(
            "daemon: private headless mimicd {:?} (fast clock), stopped with exit code {}",
            rep.instance.as_deref().unwrap_or("?"),
            rep.daemon_exit_code
                .map_or_else(|| "?".into(), |c| c.to_string())
        ),
        Some(DaemonKind::Existing) => println!(
            "daemon: existing mimicd {:?}",
            rep.instance.as_deref().unwrap_or("?")
        ),
        None => println!("daemon: not used (--no-run)"),
    }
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
