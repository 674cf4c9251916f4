//! `mimic record`: every telemetry tick of a running daemon to a file, CSV or MCAP (chosen by
//! the extension: `.mcap` is MCAP in Foxglove's schemas, anything else CSV).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_promp::skill::SkillFile;
use mimic_shm_schema::ExecState;

use crate::cmd::control::{connect, print_json, to_exit, usage};
use crate::ipc::{Ports, TelemetryStream};
use crate::recorder::{TargetPath, TelemetryRecorder};
use crate::Global;

/// `mimic record`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:\n  mimic record -o run.csv --seconds 5\n  \
mimic record -o run.mcap --seconds 10 --skill angle.json   # open run.mcap in Foxglove (layout: docs/foxglove_layout.json)")]
pub struct RecordArgs {
    /// Output file: `.mcap` for MCAP (Foxglove's schemas: link frames, joint states, actual and
    /// commanded TCP, events, the skill's band), anything else for CSV.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Recording length in seconds of wall-clock time.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    pub seconds: f64,
    /// MCAP only: draw this skill file's ProMP mean path and ±2σ band (`/promp`).
    #[arg(long, value_name = "SKILL.json")]
    pub skill: Option<PathBuf>,
    /// MCAP only: the model whose forward kinematics gives the link frames: `panda`, `digits`,
    /// `place`, or a path to an MJCF file with the Panda.
    #[arg(long, default_value = "panda", value_name = "SCENE|PATH")]
    pub model: String,
}

/// Whether `path` names an MCAP file (by its extension).
pub fn is_mcap(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

/// Runs `mimic record`.
pub fn run(a: &RecordArgs, global: &Global) -> anyhow::Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return Err(usage("--seconds must be a positive number"));
    }
    if is_mcap(&a.output) {
        return record_mcap(a, global);
    }
    if a.skill.is_some() {
        return Err(usage(
            "--skill draws into MCAP recordings only (use -o FILE.mcap)",
        ));
    }
    record_csv(a, global)
}

/// CSV header of `mimic record`.
pub fn csv_header() -> String {
    let mut cols = vec![
        "tick".to_string(),
        "sim_time".into(),
        "run_id".into(),
        "phase".into(),
        "state".into(),
    ];
    for pre in ["q", "qd", "q_cmd"] {
        cols.extend((1..=7).map(|i| format!("{pre}{i}")));
    }
    for pre in ["target", "actual"] {
        cols.extend(
            ["x", "y", "z", "qw", "qx", "qy", "qz"]
                .iter()
                .map(|c| format!("{pre}_{c}")),
        );
    }
    cols.extend(
        [
            "ik_residual_pos_m",
            "ik_residual_rot_rad",
            "gripper_width_m",
            "wakeup_lateness_ns",
            "compute_ns",
        ]
        .map(String::from),
    );
    cols.join(",")
}

/// Records into MCAP: telemetry and events until `--seconds` have passed.
fn record_mcap(a: &RecordArgs, global: &Global) -> anyhow::Result<()> {
    let model = mimic_sim::scene_path(&a.model).map_err(|e| usage(format!("--model: {e}")))?;
    let skill = match &a.skill {
        Some(p) => {
            let s =
                SkillFile::load(p).with_context(|| format!("reading --skill {}", p.display()))?;
            let promp = s
                .to_promp()
                .with_context(|| format!("--skill {}: its ProMP", p.display()))?;
            Some((s.name.clone(), promp))
        }
        None => None,
    };
    let client = connect(global, Ports::TELEMETRY.with_events())?;
    let stream = client
        .subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)
        .map_err(to_exit)?;
    let mut rec = TelemetryRecorder::create(&a.output, &model)?;
    rec.set_tick_step(stream.tick_step());
    if let Some((name, promp)) = &skill {
        rec.set_target(&TargetPath {
            name,
            promp,
            offset: [0.0; 3],
        });
    }
    let end = Instant::now() + Duration::from_secs_f64(a.seconds);
    while Instant::now() < end {
        drain(&stream, &mut rec)?;
        while let Some(e) = client.try_event().map_err(to_exit)? {
            rec.event(&e)?;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let summary = rec.finish()?;
    if global.json {
        let mut v = serde_json::to_value(&summary)?;
        v["format"] = "mcap".into();
        print_json(&v);
    } else {
        println!(
            "wrote {} ticks ({} gaps) and {} events to {}",
            summary.ticks,
            summary.gaps,
            summary.events,
            a.output.display()
        );
    }
    Ok(())
}

/// Records every buffered sample.
fn drain(stream: &TelemetryStream, rec: &mut TelemetryRecorder) -> anyhow::Result<()> {
    while let Some(s) = stream.try_recv().map_err(to_exit)? {
        rec.tick(&s)?;
    }
    Ok(())
}

/// Records into CSV ([`csv_header`]).
fn record_csv(a: &RecordArgs, global: &Global) -> anyhow::Result<()> {
    let client = connect(global, Ports::TELEMETRY)?;
    let stream = client
        .subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)
        .map_err(to_exit)?;
    let file = std::fs::File::create(&a.output)
        .with_context(|| format!("creating {}", a.output.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "{}", csv_header())?;
    let end = Instant::now() + Duration::from_secs_f64(a.seconds);
    let (mut rows, mut gaps, mut last_tick) = (0u64, 0u64, None::<u64>);
    while Instant::now() < end {
        while let Some(s) = stream.try_recv().map_err(to_exit)? {
            if let Some(t) = last_tick {
                if s.tick != t + stream.tick_step() {
                    gaps += 1;
                }
            }
            last_tick = Some(s.tick);
            let mut line = format!(
                "{},{},{},{},{}",
                s.tick,
                s.sim_time,
                s.run_id,
                s.phase,
                ExecState::name_of(s.state)
            );
            for v in
                s.q.iter()
                    .chain(&s.qd)
                    .chain(&s.q_cmd)
                    .chain(&s.tcp_target)
                    .chain(&s.tcp_actual)
            {
                line.push(',');
                line.push_str(&v.to_string());
            }
            line.push_str(&format!(
                ",{},{},{},{},{}",
                s.ik_residual_pos_m,
                s.ik_residual_rot_rad,
                s.gripper_width_m,
                s.wakeup_lateness_ns,
                s.compute_ns
            ));
            writeln!(w, "{line}")?;
            rows += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    w.flush()?;
    if global.json {
        print_json(
            &serde_json::json!({"file": a.output.display().to_string(), "rows": rows, "gaps": gaps}),
        );
    } else {
        println!(
            "wrote {rows} samples to {} ({gaps} gaps)",
            a.output.display()
        );
    }
    Ok(())
}
