//! `mimic learn`: demonstrations → ProMP skill file (METHOD.md §2–§4).

use std::path::PathBuf;

use anyhow::Context;
use mimic_learn::camera::DepthOptions;
use mimic_learn::error::InvalidOption;
use mimic_learn::pipeline::{self, Alignment, Input, LearnConfig, PrepareOptions};
use mimic_learn::workspace::{PlaceOptions, PlacementMode, Workspace};
use mimic_promp::{FitOptions, ProMp, MAX_BASIS};
use serde::Serialize;

use crate::exit::{Exit, UNAVAILABLE};
use crate::figures::{self, SweepRow};
use crate::Global;

/// Input format of `mimic learn`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// TCP pose CSV: t,x,y,z,qw,qx,qy,qz (robot frame; optional `demo` column for several demos).
    Poses,
    /// LASA handwriting CSV: demo,t,x_mm,y_mm (several demos per file; tool pointing down).
    Lasa,
    /// Recording folders (keypoints.jsonl, depth/, camera.json, table.json): one demo each.
    Recording,
    /// MCAP files (`mimic record -o run.mcap`, or a ROS 2 bag with a
    /// geometry_msgs/msg/PoseStamped topic in CDR): the TCP poses of one topic (--topic), one
    /// demo per file.
    Mcap,
}

/// A clap parser for one of a library type's named values, so the command line offers exactly the
/// names the library defines (`all` and `name`, e.g. `PlacementMode::ALL` and `as_str`).
fn choice<T>(
    all: &'static [T],
    name: fn(T) -> &'static str,
) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: Copy + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    let names: Vec<&'static str> = all.iter().map(|v| name(*v)).collect();
    clap::builder::PossibleValuesParser::new(names).map(move |given: String| {
        // PossibleValuesParser has already refused anything but a listed name.
        *all.iter().find(|v| name(**v) == given).unwrap_or(&all[0])
    })
}

/// Arguments of `mimic learn`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Learn a Probabilistic Movement Primitive (ProMP) over the 6-D tool pose (x, y, z \
and a rotation vector relative to a reference orientation) from two or more demonstrations, and \
write it as a skill file for `mimic push`.\n\n\
Recordings go through the whole pipeline of the paper: hand keypoints + depth → TCP pose → table \
(robot) frame → gap bridging, smoothing and trimming of idle ends → workspace fitting → alignment \
by progress along the path (the mean keeps the demonstrated shape; the phase slows in turns) → \
ProMP. CSV inputs are taken as clean robot-frame poses, timed as wanted (time normalisation).\n\n\
In draw mode the demonstrations are scaled (only if too large) and moved into the workspace box, \
centred in x–y with their lowest point --z-clearance above the box floor, so the pen touches the \
sheet. In place mode each demonstration's start is subtracted.\n\n\
The recording format is described in learn/README.md.",
    after_help = "Examples:\n  mimic learn --format lasa data/lasa/Angle.csv --basis 18 -o angle.json\n  \
mimic learn --format recording synth/digit_3/demo_* --basis 18 -o digit3.json\n  \
mimic learn --format recording place/demo_* --mode place --basis 12 -o place.json\n  \
mimic learn --format lasa Angle.csv -o angle.json --sweep 4:30 --plot fig5.png\n  \
mimic learn --format mcap run.mcap -o drawn.json\n  \
mimic learn --format mcap teleop_*.mcap --topic /arm/tcp_pose -o teleop.json"
)]
pub struct Args {
    /// Input format.
    #[arg(long, value_enum)]
    pub format: Format,
    /// Input files (CSV, MCAP) or recording folders.
    #[arg(required = true, value_name = "FILE_OR_DIR")]
    pub inputs: Vec<PathBuf>,
    /// MCAP only: the pose topic (default: the file's only pose topic, or a mimic recording's
    /// actual TCP, /tcp/actual).
    #[arg(long, value_name = "TOPIC")]
    pub topic: Option<String>,
    /// Basis functions per dimension, 1..=64 (paper: 18 for digits, 12 for placing).
    #[arg(long, default_value_t = FitOptions::default().n_basis, value_name = "N")]
    pub basis: usize,
    /// Basis width h of exp(−(z−c)²/(2h)) over the phase z ∈ [0, 1].
    #[arg(long, default_value_t = FitOptions::default().width)]
    pub width: f64,
    /// Ridge factor λ of the per-demonstration weight fit (eq. 8).
    #[arg(long, default_value_t = FitOptions::default().ridge_lambda, value_name = "L")]
    pub lambda: f64,
    /// Temporal alignment of the demonstrations before learning: `progress` (by progress along
    /// the path, registered against the mean path; the default for recordings), `none` (time
    /// normalisation only; the default for CSV inputs) or `dtw` (dynamic time warping against the
    /// demonstration of median duration).
    #[arg(long, value_parser = choice(&Alignment::ALL, Alignment::as_str))]
    pub align: Option<Alignment>,
    /// DTW band half-width as a fraction of the trajectory length.
    #[arg(long, default_value_t = PrepareOptions::default().dtw_band, value_name = "FRACTION")]
    pub dtw_band: f64,
    /// Execution duration of the skill in seconds (default: the demos' mean duration).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Skill name (letters, digits, `_.-`; default: the output file's stem).
    #[arg(long)]
    pub name: Option<String>,
    /// table.json overriding every recording's own table points.
    #[arg(long, value_name = "FILE")]
    pub table: Option<PathBuf>,
    /// Workspace box in the robot frame, metres (default: the drawing area over the sheet,
    /// x 0.40–0.60, y −0.12–0.12, z 0–0.10; with --mode place: x 0.25–0.75, y −0.5–0.2, z 0–0.35).
    #[arg(long, value_name = "x0,x1,y0,y1,z0,z1", allow_hyphen_values = true)]
    pub workspace: Option<String>,
    /// Placement mode: `draw` (fit into the workspace box, lowest point on the sheet: drawing
    /// skills), `place` (subtract each demonstration's start: pick-and-place, shifted to the object
    /// at run time) or `none` (keep the demonstrations' coordinates).
    #[arg(long, default_value_t = PlaceOptions::default().mode, value_parser = choice(&PlacementMode::ALL, PlacementMode::as_str))]
    pub mode: PlacementMode,
    /// Draw mode: height of the lowest point above the workspace floor, m (the sheet's top plus
    /// half a millimetre, so the pen touches the paper).
    #[arg(long, default_value_t = PlaceOptions::default().z_clearance, value_name = "M")]
    pub z_clearance: f64,
    /// Longest gap (s) without a hand that is bridged by interpolation; longer gaps are an error.
    #[arg(long, default_value_t = PrepareOptions::default().max_gap_s, value_name = "S")]
    pub max_gap: f64,
    /// Trim idle start/end below this speed (m/s); 0 = off.
    #[arg(long, value_name = "M_PER_S", help = format!(
        "Trim idle start/end below this speed (m/s); 0 = off [default: {:?} for recordings, off for CSV]",
        pipeline::DEFAULT_TRIM_SPEED
    ))]
    pub trim_speed: Option<f64>,
    /// Smoothing of recordings (local quadratic fit), σ in frames; 0 = off.
    #[arg(long, value_name = "FRAMES", help = format!(
        "Smoothing of recordings (local quadratic fit), σ in frames; 0 = off [default: {:?} for recordings, off for CSV]",
        pipeline::DEFAULT_SMOOTH_FRAMES
    ))]
    pub smooth: Option<f64>,
    /// Recordings: radius (pixels) of the depth median window at each reference keypoint (1 → 3×3).
    #[arg(long, default_value_t = DepthOptions::default().window_radius, value_name = "R")]
    pub depth_window: usize,
    /// Recordings: distance from the visible skin to the joint centre along the viewing ray (m).
    #[arg(long, default_value_t = DepthOptions::default().surface_to_joint_m, value_name = "M")]
    pub surface_offset: f64,
    /// Samples per demo on the common phase grid (default: the median demo length).
    #[arg(long, value_name = "N", help = format!(
        "Samples per demo on the common phase grid, {}..={} [default: the median demo length, within that range]",
        pipeline::SAMPLES_RANGE.start(),
        pipeline::SAMPLES_RANGE.end()
    ))]
    pub samples: Option<usize>,
    /// Output skill file (its folder is created if missing).
    #[arg(short, long, value_name = "skill.json")]
    pub output: PathBuf,
    /// Also fit every basis count in A..=B and report fit error, reproduction error and
    /// log-likelihood per count (the paper's Figure 5).
    #[arg(long, value_name = "A:B")]
    pub sweep: Option<String>,
    /// With --sweep: write the Figure-5 plot here (default: <output>.sweep.png).
    #[arg(long, value_name = "FILE.png", requires = "sweep")]
    pub plot: Option<PathBuf>,
}

fn usage(msg: impl Into<String>) -> anyhow::Error {
    Exit::new(UNAVAILABLE, msg).into()
}

/// Creates the folder `path` is to be written in, if it does not exist yet.
fn create_parent(path: &std::path::Path) -> anyhow::Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the output folder {}", dir.display())),
        _ => Ok(()),
    }
}

fn parse_workspace(text: &str) -> anyhow::Result<Workspace> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| {
            usage(format!(
                "--workspace {text:?}: {e}; expected six numbers x0,x1,y0,y1,z0,z1 in metres"
            ))
        })?;
    let a: [f64; 6] = v.try_into().map_err(|v: Vec<f64>| {
        usage(format!(
            "--workspace needs 6 numbers x0,x1,y0,y1,z0,z1, got {}",
            v.len()
        ))
    })?;
    Workspace::from_array(a).map_err(|m| usage(format!("--workspace: {m}")))
}

fn parse_sweep(text: &str) -> anyhow::Result<(usize, usize)> {
    let bad = || {
        usage(format!(
            "--sweep {text:?}: expected A:B with 1 ≤ A ≤ B ≤ {MAX_BASIS}, e.g. 4:30"
        ))
    };
    let (a, b) = text.split_once(':').ok_or_else(bad)?;
    let (a, b): (usize, usize) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if a == 0 || a > b || b > MAX_BASIS {
        return Err(bad());
    }
    Ok((a, b))
}

fn skill_name(args: &Args) -> anyhow::Result<String> {
    let name = match &args.name {
        Some(n) => n.clone(),
        None => args
            .output
            .file_stem()
            .map(|s| {
                s.to_string_lossy()
                    .chars()
                    .map(|c| {
                        if mimic_shm_schema::is_name_char(c) {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect()
            })
            .unwrap_or_else(|| "skill".into()),
    };
    mimic_promp::skill::check_name(&name).map_err(|m| usage(format!("--name {m}")))?;
    Ok(name)
}

/// Builds the pipeline options from the flags (usage errors exit with code 2). The values are
/// checked by [`learn_config`], with the library's rules.
pub fn prepare_options(args: &Args) -> anyhow::Result<PrepareOptions> {
    let workspace = match &args.workspace {
        Some(w) => parse_workspace(w)?,
        None => Workspace::default_for(args.mode),
    };
    let table = match &args.table {
        Some(p) => Some(
            mimic_learn::io::read_table(p)
                .with_context(|| format!("reading --table {}", p.display()))?,
        ),
        None => None,
    };
    Ok(PrepareOptions {
        place: PlaceOptions {
            mode: args.mode,
            workspace,
            z_clearance: args.z_clearance,
        },
        align: args.align,
        dtw_band: args.dtw_band,
        samples: args.samples,
        max_gap_s: args.max_gap,
        trim_speed: args.trim_speed,
        smooth_frames: args.smooth,
        table,
        depth: DepthOptions {
            window_radius: args.depth_window,
            surface_to_joint_m: args.surface_offset,
            ..DepthOptions::default()
        },
        ..PrepareOptions::default()
    })
}

/// The flag that sets a [`LearnConfig`] field (the names of [`InvalidOption::field`]).
fn flag_of(field: &str) -> Option<&'static str> {
    Some(match field {
        "prepare.place.workspace" => "--workspace",
        "prepare.place.z_clearance" => "--z-clearance",
        "prepare.samples" => "--samples",
        "prepare.max_gap_s" => "--max-gap",
        "prepare.trim_speed" => "--trim-speed",
        "prepare.smooth_frames" => "--smooth",
        "prepare.dtw_band" => "--dtw-band",
        "prepare.depth.window_radius" => "--depth-window",
        "prepare.depth.surface_to_joint_m" => "--surface-offset",
        "fit.n_basis" => "--basis",
        "fit.width" => "--width",
        "fit.ridge_lambda" => "--lambda",
        "duration_s" => "--duration",
        _ => return None,
    })
}

/// The learning configuration of the flags, checked by the library's rule
/// ([`LearnConfig::validate`]); a bad value is a usage error naming its flag (exit code 2).
pub fn learn_config(args: &Args) -> anyhow::Result<LearnConfig> {
    let config = LearnConfig {
        prepare: prepare_options(args)?,
        fit: FitOptions {
            n_basis: args.basis,
            width: args.width,
            ridge_lambda: args.lambda,
            ..FitOptions::default()
        },
        duration_s: args.duration,
    };
    config
        .validate()
        .map_err(|InvalidOption { field, reason }| {
            usage(match flag_of(&field) {
                Some(flag) => format!("{flag}: {reason}"),
                None => format!("option {field}: {reason}"),
            })
        })?;
    Ok(config)
}

/// Runs `mimic learn`.
pub fn run(args: &Args, global: &Global) -> anyhow::Result<()> {
    let config = learn_config(args)?;
    let sweep = args.sweep.as_deref().map(parse_sweep).transpose()?;
    let name = skill_name(args)?;
    let inputs: Vec<Input> = args
        .inputs
        .iter()
        .map(|p| match args.format {
            Format::Poses => Input::Poses(p.clone()),
            Format::Lasa => Input::Lasa(p.clone()),
            Format::Recording => Input::Recording(p.clone()),
            Format::Mcap => Input::Mcap {
                path: p.clone(),
                topic: args.topic.clone(),
            },
        })
        .collect();
    if args.topic.is_some() && args.format != Format::Mcap {
        return Err(usage(
            "--topic selects a topic of an MCAP file: use it with --format mcap",
        ));
    }
    let fit = config.fit;
    let learned =
        pipeline::learn_skill(&name, &inputs, &config).context("learning the demonstrations")?;
    let prepared = &learned.prepared;
    create_parent(&args.output)?;
    learned
        .skill
        .save(&args.output)
        .context("writing the skill file")?;

    let mut rows = Vec::new();
    let mut plot_path = None;
    if let Some((a, b)) = sweep {
        for n in a..=b {
            let f = FitOptions { n_basis: n, ..fit };
            let p = ProMp::fit(&prepared.demos, &f)
                .with_context(|| format!("sweep: fitting {n} basis functions"))?;
            let m = mimic_promp::metrics::evaluate(&p, &prepared.demos, &f)
                .with_context(|| format!("sweep: evaluating {n} basis functions"))?;
            rows.push(SweepRow {
                n_basis: n,
                fit_error_m: m.fit_error_m,
                reproduction_error_m: m.reproduction_error_m,
                log_likelihood: m.log_likelihood,
            });
        }
        let path = args
            .plot
            .clone()
            .unwrap_or_else(|| args.output.with_extension("sweep.png"));
        create_parent(&path)?;
        figures::sweep_plot(&path, &rows)
            .with_context(|| format!("writing the sweep plot {}", path.display()))?;
        plot_path = Some(path);
    }

    let m = &learned.metrics;
    let interpolated: usize = prepared.reports.iter().map(|r| r.interpolated).sum();
    let dropped: usize = prepared.reports.iter().map(|r| r.dropped).sum();
    if global.json {
        let out = serde_json::json!({
            "n_demos": prepared.demos.len(),
            "n_basis": args.basis,
            "fit_error_m": m.fit_error_m,
            "reproduction_error_m": m.reproduction_error_m,
            "log_likelihood": m.log_likelihood,
            "log_likelihood_per_sample": m.log_likelihood_per_sample,
            "output": args.output.display().to_string(),
            "name": name,
            "duration_s": learned.skill.duration_s,
            "samples_per_demo": prepared.demos[0].y.nrows(),
            "alignment": prepared.alignment,
            "placement": learned.skill.placement,
            "reference_orientation_wxyz": learned.skill.reference_orientation_wxyz,
            "demos": prepared.reports,
            "sweep": rows,
            "plot": plot_path.as_ref().map(|p| p.display().to_string()),
        });
        println!("{out}");
    } else {
        let pl = &learned.skill.placement;
        println!(
            "learned skill {name:?} from {} demonstrations ({} samples each, aligned: {}), {} basis functions per dimension",
            prepared.demos.len(),
            prepared.demos[0].y.nrows(),
            prepared.alignment,
            args.basis
        );
        println!(
            "  fit error {:.2} mm, reproduction error {:.2} mm, log-likelihood {:.1}",
            m.fit_error_m * 1e3,
            m.reproduction_error_m * 1e3,
            m.log_likelihood
        );
        println!(
            "  placement {}: scale {:.3}, translation ({:.4}, {:.4}, {:.4}) m; duration {:.2} s",
            pl.mode,
            pl.scale,
            pl.translation[0],
            pl.translation[1],
            pl.translation[2],
            learned.skill.duration_s
        );
        if args.format == Format::Recording {
            println!("  frames: {interpolated} interpolated over gaps, {dropped} cut (no hand at the ends, idle)");
        }
        if !rows.is_empty() {
            println!(
                "  {:>5}  {:>14}  {:>20}  {:>16}",
                "n", "fit error (mm)", "reproduction (mm)", "log-likelihood"
            );
            for r in &rows {
                println!(
                    "  {:>5}  {:>14.3}  {:>20.3}  {:>16.1}",
                    r.n_basis,
                    r.fit_error_m * 1e3,
                    r.reproduction_error_m * 1e3,
                    r.log_likelihood
                );
            }
        }
        if let Some(p) = &plot_path {
            println!("  wrote {}", p.display());
        }
        println!("  wrote {}", args.output.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_sim::scene;

    #[test]
    fn default_drawing_placement_puts_the_pen_on_the_sheet() {
        // The learning library's drawing defaults must agree with the scene the robot draws in.
        let d = PlaceOptions::default();
        assert_eq!(d.mode, PlacementMode::Draw);
        let pen_on_paper = scene::SHEET_TOP_Z - scene::TABLE_TOP_Z + 0.0005;
        assert!(
            (d.z_clearance - pen_on_paper).abs() < 1e-12,
            "{}",
            d.z_clearance
        );
        let w = Workspace::default_for(PlacementMode::Draw);
        assert!((w.min.z - scene::TABLE_TOP_Z).abs() < 1e-12);
        for (x, y) in [
            (w.min.x, w.min.y),
            (w.max.x, w.max.y),
            (w.min.x, w.max.y),
            (w.max.x, w.min.y),
        ] {
            assert!(
                scene::on_sheet(x, y),
                "drawing box corner ({x}, {y}) is off the sheet"
            );
        }
    }

    #[test]
    fn command_line_defaults_are_the_library_defaults() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let cli = Cli::parse_from(["mimic", "--format", "lasa", "a.csv", "-o", "a.json"]);
        let opts = prepare_options(&cli.args).unwrap();
        assert_eq!(opts, PrepareOptions::default());
        assert_eq!(learn_config(&cli.args).unwrap(), LearnConfig::default());
        let fit = FitOptions::default();
        assert_eq!(
            (cli.args.basis, cli.args.width, cli.args.lambda),
            (fit.n_basis, fit.width, fit.ridge_lambda)
        );
        let cli = Cli::parse_from([
            "mimic", "--format", "lasa", "a.csv", "-o", "a.json", "--mode", "place", "--align",
            "dtw",
        ]);
        assert_eq!(
            (cli.args.mode, cli.args.align),
            (PlacementMode::Place, Some(Alignment::Dtw))
        );
        assert_eq!(
            prepare_options(&cli.args).unwrap().place.workspace,
            Workspace::PLACE
        );
        assert!(Cli::try_parse_from([
            "mimic", "--format", "lasa", "a.csv", "-o", "a.json", "--mode", "fly"
        ])
        .is_err());
    }

    #[test]
    fn bad_values_are_refused_by_the_library_rule_and_named_by_flag() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        for (flag, value) in [
            ("--samples", "10"),
            ("--samples", "2001"),
            ("--smooth", "-1"),
            ("--max-gap", "nan"),
            ("--trim-speed", "-0.1"),
            ("--dtw-band", "0"),
            ("--depth-window", "9"),
            ("--surface-offset", "0.06"),
            ("--z-clearance", "1"),
            ("--basis", "0"),
            ("--width", "0"),
            ("--lambda", "-1"),
            ("--duration", "0"),
        ] {
            let given = format!("{flag}={value}");
            let cli =
                Cli::parse_from(["mimic", "--format", "lasa", "a.csv", "-o", "a.json", &given]);
            // The library's rule for the same configuration, as the CLI must report it.
            let mut config = LearnConfig::default();
            let built = prepare_options(&cli.args).unwrap();
            config.prepare = built;
            config.fit = FitOptions {
                n_basis: cli.args.basis,
                width: cli.args.width,
                ridge_lambda: cli.args.lambda,
                ..FitOptions::default()
            };
            config.duration_s = cli.args.duration;
            let rule = config.validate().expect_err(flag);
            assert_eq!(flag_of(&rule.field), Some(flag), "{rule}");
            let err = learn_config(&cli.args).expect_err(flag);
            assert_eq!(
                crate::exit::code_of(&err),
                UNAVAILABLE,
                "{flag}: a usage error"
            );
            assert_eq!(err.to_string(), format!("{flag}: {}", rule.reason));
        }
    }
}
