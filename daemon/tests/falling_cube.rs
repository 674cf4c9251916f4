//! A loose object keeps its weight while the loop compensates the robot's gravity: a 4 cm cube
//! released 0.3 m above the table falls freely, lands, and lies still on the table within 1 s
//! of simulated time. The real RT loop (fast clock) runs the scene; the cube's position comes
//! from its telemetry (`TelemetrySample::object_pos`).

mod common;

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{drain, QueueSink};
use crossbeam::queue::ArrayQueue;
use mimic_daemon::rt::telemetry::{TelemetrySample, TelemetrySink};
use mimic_daemon::rt::{spawn, Clock, RtConfig};
use mimic_sim::scene::{CUBE_SIZE, TABLE_TOP_Z};

/// Standard gravity, m/s².
const G: f64 = 9.81;
/// Height of the cube's centre at release, m (the scene's keyframe).
const RELEASE_Z: f64 = 0.3;

fn speed(a: &TelemetrySample, b: &TelemetrySample) -> f64 {
    let d: f64 = (0..3)
        .map(|k| (b.object_pos[k] - a.object_pos[k]).powi(2))
        .sum();
    d.sqrt() / (b.sim_time - a.sim_time)
}

#[test]
fn a_dropped_cube_lands_on_the_table_and_rests_within_a_second() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes/falling_cube.xml");
    let mut cfg = RtConfig::new(scene);
    cfg.clock = Clock::Fast;
    let q = Arc::new(ArrayQueue::new(1200));
    let sink = q.clone();
    let h = spawn(
        cfg,
        Box::new(move || Box::new(QueueSink(sink)) as Box<dyn TelemetrySink>),
    )
    .expect("spawn");
    let t0 = Instant::now();
    while h.stats.snapshot().ticks_executed < 1200 {
        assert!(t0.elapsed() < Duration::from_secs(60), "the loop stalled");
        std::thread::sleep(Duration::from_millis(1));
    }
    h.shutdown().expect("shutdown");
    // The first 1200 ticks (1.2 s), one sample each; the queue dropped the rest.
    let s = drain(&q);
    assert_eq!(s.len(), 1200);
    assert!(s.windows(2).all(|w| w[1].tick == w[0].tick + 1));
    let at = |t: f64| {
        s.iter()
            .find(|x| (x.sim_time - t).abs() < 1e-9)
            .unwrap_or_else(|| panic!("no sample at t = {t} s"))
    };

    // Free fall until it meets the table (after √(2·0.28/g) ≈ 0.24 s): z = z0 − g t²/2, the
    // integrator's one-step lag (g·t·dt/2 ≤ 1 mm by 0.2 s) within the tolerance; x, y unchanged.
    let start = s[0].object_pos;
    for x in s.iter().filter(|x| x.sim_time <= 0.2) {
        let free = RELEASE_Z - 0.5 * G * x.sim_time * x.sim_time;
        let z = x.object_pos[2];
        assert!(
            (z - free).abs() < 1.5e-3,
            "t = {:.3} s: cube at z = {z:.4} m, free fall gives {free:.4} m",
            x.sim_time
        );
        assert!(
            (x.object_pos[0] - start[0]).abs() < 1e-9 && (x.object_pos[1] - start[1]).abs() < 1e-9
        );
    }

    // It reaches the table when free fall says it does: its centre half an edge above the top.
    let rest_z = TABLE_TOP_Z + CUBE_SIZE / 2.0;
    let contact_t = (2.0 * (RELEASE_Z - rest_z) / G).sqrt();
    let landed = s
        .iter()
        .find(|x| x.object_pos[2] <= rest_z + 1e-3)
        .expect("the cube never reached the table");
    eprintln!(
        "reached the table at t = {:.3} s (free fall: {contact_t:.3} s)",
        landed.sim_time
    );
    assert!(
        (landed.sim_time - contact_t).abs() < 0.01,
        "landed at t = {} s, free fall lands at {contact_t} s",
        landed.sim_time
    );

    // By 1 s it lies on the table and is still.
    let (a, b) = (at(0.999), at(1.0));
    eprintln!(
        "t = 1 s: cube at z = {:.5} m (resting height {rest_z} m), speed {:.2e} m/s",
        b.object_pos[2],
        speed(a, b)
    );
    assert!(
        (b.object_pos[2] - rest_z).abs() < 1e-3,
        "cube at z = {} m at t = 1 s, the table holds it at {rest_z} m",
        b.object_pos[2]
    );
    assert!(
        speed(a, b) < 1e-3,
        "cube still moving at {} m/s at t = 1 s",
        speed(a, b)
    );
}
