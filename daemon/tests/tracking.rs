//! A LASA shape drawn on the sheet through the whole real-time pipeline (fast clock).

mod common;

use std::time::Duration;

use common::*;
use mimic_daemon::rt::{Clock, RtCommand, RtEvent};
use mimic_daemon::telemetry::ExecState;

#[test]
fn lasa_angle_tracks_within_a_millimetre() {
    let (plan, rep) = checked(lasa_plan(11, "Angle", 0.08, SHEET, 4.0));
    assert!(rep.peak_velocity_ratio < 1.0);
    let (h, tel) = start(Clock::Fast, 200_000);
    h.send(RtCommand::Run(plan)).expect("queue");
    let ev = wait_for(&h, Duration::from_secs(120), |e| matches!(e, RtEvent::Finished(_)));
    let RtEvent::Finished(r) = ev else { unreachable!() };
    eprintln!(
        "tracking rms {:.3} mm max {:.3} mm, orientation rms {:.2e} rad, approach {:.2} s, correction {:.2e} rad",
        r.tracking_rms_m * 1e3,
        r.tracking_max_m * 1e3,
        r.orientation_rms_rad,
        r.approach_s,
        r.start_correction_rad
    );
    assert_eq!(r.run_id, 11);
    assert_eq!(r.skill_name(), "Angle");
    assert_eq!(r.ticks, 4000);
    assert!(r.tracking_rms_m <= 1e-3, "rms {} m", r.tracking_rms_m);
    assert!(r.tracking_max_m <= 3e-3, "max {} m", r.tracking_max_m);
    assert!(r.start_correction_rad < 1e-3);
    h.shutdown().expect("shutdown");

    // Telemetry of the executing phase: one sample per tick, phase rising to 1, on the sheet.
    let samples = drain(&tel);
    let exec: Vec<_> = samples.iter().filter(|s| s.state == ExecState::Executing as u8).collect();
    assert_eq!(exec.len() as u64, r.ticks);
    assert!(exec.windows(2).all(|w| w[1].phase > w[0].phase && w[1].tick == w[0].tick + 1));
    assert!((exec.last().map(|s| s.phase).unwrap_or(0.0) - 1.0).abs() < 1e-12);
    for s in &exec {
        assert!((s.tcp_actual[2] - 0.0007).abs() < 3e-3, "z {}", s.tcp_actual[2]);
        assert!(within_limits(&s.q));
    }
}
