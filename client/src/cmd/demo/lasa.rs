//! `mimic demo lasa`: learn a LASA handwriting shape (real human demonstrations recorded on a
//! tablet) and draw it on the sheet, with the same report and figures as `demo digits`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use mimic_learn::pipeline::Input;
use serde::Serialize;

use super::common::daemon_guard::DaemonReport;
use super::common::motion::RecordRuns;
use super::common::paper_figures;
use super::common::progress::Progress;
use super::common::report::{self, DrawRow, SweepPoint};
use super::common::sheet;
use super::common::skill;
use super::common::video::{self, VideoArgs};
use crate::exit::{Exit, FAILURE, UNAVAILABLE};
use crate::Global;

/// The LASA subset shipped next to the repository.
pub const DEFAULT_DATA: &str = concat!(env!("MIMIC_DATA_DIR"), "/lasa");

/// Arguments of `mimic demo lasa`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Shape to learn: the name of a CSV in the data folder, e.g. Angle, CShape, Sine.
    #[arg(long)]
    pub shape: String,
    /// Folder of LASA CSVs (`demo,t,x_mm,y_mm`); default: the bundled data/lasa.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Basis functions per dimension.
    #[arg(long, default_value_t = 18)]
    pub basis: usize,
    /// Output folder (default: out/lasa/SHAPE).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Basis counts of the Figure 5 sweep, FROM:TO[:STEP].
    #[arg(long, default_value = "4:30:2")]
    pub sweep: String,
    /// Learn, evaluate and plot only; do not execute on mimicd.
    #[arg(long)]
    pub no_run: bool,
    #[command(flatten)]
    pub record: RecordRuns,
    /// execution.mp4.
    #[command(flatten)]
    pub video: VideoArgs,
}

/// Everything `demo lasa` reports.
#[derive(Debug, Serialize)]
pub struct LasaReport {
    /// The shape (one row; LASA has no ground truth beyond the demonstrations).
    pub shapes: Vec<DrawRow>,
    /// The daemon that drew it (none with `--no-run`).
    #[serde(flatten)]
    pub daemon: DaemonReport,
    /// Figure files.
    pub figures: Vec<String>,
    /// MCAP recordings of the runs (`--record`).
    pub recordings: Vec<String>,
    /// The video of the drawing (`execution.mp4`), unless `--no-video` or `--no-run`.
    pub video: Option<String>,
    /// Skill file.
    pub skill: String,
    /// The Figure 5 sweep.
    pub sweep: Vec<SweepPoint>,
    /// Demonstrations read.
    pub demos: usize,
    /// Workspace scale applied to fit the sheet.
    pub scale: f64,
    /// Total wall time (s).
    pub wall_time_s: f64,
    /// The shape passed.
    pub ok: bool,
}

/// Runs `mimic demo lasa`.
pub fn run(a: &Args, global: &Global) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let usage = |m: String| anyhow::Error::new(Exit::new(UNAVAILABLE, m));
    let counts = report::parse_sweep(&a.sweep).map_err(usage)?;
    report::check_counts(None, a.basis)?;
    if a.shape.is_empty()
        || !a
            .shape
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(usage(format!(
            "--shape {:?}: give a shape name such as Angle or CShape",
            a.shape
        )));
    }
    let data = a
        .data
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_DATA));
    let csv = data.join(format!("{}.csv", a.shape));
    if !csv.is_file() {
        let mut known: Vec<String> = std::fs::read_dir(&data)
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .filter_map(|e| {
                        e.file_name()
                            .to_str()
                            .and_then(|n| n.strip_suffix(".csv"))
                            .map(str::to_string)
                    })
                    .collect()
            })
            .unwrap_or_default();
        known.sort();
        return Err(usage(format!(
            "{} not found; shapes in {}: {} (or pass --data DIR)",
            csv.display(),
            data.display(),
            if known.is_empty() {
                "none".into()
            } else {
                known.join(", ")
            }
        )));
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/lasa").join(&a.shape));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating the output folder {}", out.display()))?;
    let progress = Progress::new(4, global.json);

    progress.stage(format!("learning {}", a.shape));
    let config = skill::learn_config(a.basis);
    let name = format!("lasa_{}", a.shape);
    let s = skill::learn(
        &name,
        &[Input::Lasa(csv.clone())],
        &config,
        skill::skill_path(&out, &name),
    )
    .with_context(|| format!("learning {}", csv.display()))?;
    progress.inc(1);
    let sweep = report::sweep(&[s.learned.prepared.demos.as_slice()], &counts, &config.fit)?;
    progress.inc(1);

    let mut row = DrawRow::new(&s, None, [0.0, 0.0, sheet::pen_down_offset(&s)]);
    let (mut daemon, mut executed) = (DaemonReport::default(), Vec::new());
    let mut recordings = Vec::new();
    if !a.no_run {
        progress.stage("drawing on the sheet");
        (executed, recordings, daemon) =
            sheet::draw_alone(&global.instance, &out, &a.record, &s, &mut row, &progress)?;
    }
    progress.inc(1);
    row.judge(!a.no_run);
    let rows = vec![row];
    progress.stage("figures");
    let figures = paper_figures::drawing_figures(
        &out,
        std::slice::from_ref(&s),
        &rows,
        std::slice::from_ref(&executed),
        &sweep,
    )?;
    progress.inc(1);
    let run = video::Run {
        label: s.name().to_string(),
        samples: &executed,
        promp: Some(&s.learned.promp),
    };
    let video = video::write(&out, "digits", &[run], &a.video, &progress)?;
    progress.finish();

    let ok = rows.iter().all(|r| r.ok);
    let rep = LasaReport {
        shapes: rows,
        daemon,
        figures: figures.iter().map(|p| p.display().to_string()).collect(),
        recordings,
        video: video.map(|p| p.display().to_string()),
        skill: s.path.display().to_string(),
        sweep,
        demos: s.learned.prepared.demos.len(),
        scale: s.learned.prepared.placement.scale,
        wall_time_s: t0.elapsed().as_secs_f64(),
        ok,
    };
    report::write_json(&out.join("report.json"), &rep)?;
    let failure = (!ok).then(|| (FAILURE, format!("{} failed its acceptance check", a.shape)));
    report::emit(
        global,
        &rep,
        || {
            println!(
                "mimic demo lasa: {} ({} demonstrations, scale {:.3}, {} basis functions)",
                a.shape, rep.demos, rep.scale, a.basis
            );
            println!("{}", rep.daemon.describe());
            print!("{}", report::draw_table(&rep.shapes));
            println!("figures: {}", rep.figures.join(", "));
            if let Some(v) = &rep.video {
                println!("video: {v}");
            }
            println!("report: {}", out.join("report.json").display());
            println!(
                "{} in {:.1} s",
                if ok { "OK" } else { "FAILED" },
                rep.wall_time_s
            );
        },
        failure,
    )
}
