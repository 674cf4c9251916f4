//! What the feasibility dry run costs before a run starts: the loop's IK over every tick of the
//! motion (`mimic_daemon::feasibility::check`), for a 3 s drawing on the sheet (the LASA Angle
//! shape, 8 cm, like a digit), a 20 s one, and the 20 s abrupt square wave (refused, but only
//! after the whole motion is dry-run). Prints the fastest and the median of `REPS` checks and the
//! cost per tick of motion.
//!
//! Run: `cargo bench -p mimic-daemon --bench feasibility` (`MIMIC_BENCH_REPS`, default 15).

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use mimic_daemon::feasibility::check;
use mimic_daemon::plan::Plan;

fn main() {
    let reps: usize = std::env::var("MIMIC_BENCH_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(15);
    let (m, mut d, arm) = common::digits_model();
    let opts = common::digits_options();
    let cases: [(&str, Plan); 3] = [
        (
            "drawing, 3 s",
            common::lasa_plan(1, "Angle", 0.08, common::SHEET, 3.0),
        ),
        (
            "drawing, 20 s",
            common::lasa_plan(2, "Angle", 0.08, common::SHEET, 20.0),
        ),
        ("abrupt wave, 20 s (refused)", common::abrupt_plan(20.0)),
    ];
    println!("feasibility dry run, {reps} checks each:");
    for (what, plan) in cases {
        let mut ms = Vec::with_capacity(reps);
        let mut verdict = String::new();
        for _ in 0..reps {
            let p = plan.clone();
            let t = Instant::now();
            let r = check(&m, &mut d, &arm, p, &opts);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            verdict = match r {
                Ok(f) => format!("feasible, {} ticks", f.report.ticks),
                Err(e) => format!("refused: {e}"),
            };
        }
        ms.sort_by(f64::total_cmp);
        let ticks = (plan.duration_s * 1000.0).round();
        println!(
            "  {what:30} min {:7.2} ms  median {:7.2} ms  ({:.1} µs per tick)  {verdict}",
            ms[0],
            ms[ms.len() / 2],
            ms[0] * 1e3 / ticks
        );
    }
}
