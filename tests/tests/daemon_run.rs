//! A real mimicd (headless, fast and realtime clocks) runs a LASA skill learned in the test:
//! tracking accuracy, determinism across runs and clocks, seeded samples inside the 3σ band,
//! and a tight via point that the TCP passes through.

mod daemon_common;

use std::time::Duration;

use daemon_common::*;
use mimic_client::ipc::{RunRequest, Via};

const RUN_TIMEOUT: Duration = Duration::from_secs(60);

#[test]
fn lasa_skill_tracks_and_is_deterministic_and_samples_stay_in_band() {
    let d = Daemon::spawn("fast", "run");
    let mut c = d.client();
    let (skill, promp) = lasa_skill("Angle", "angle", 0.08, 3.0);
    c.push(&skill).expect("push");

    // Mean: tracking accuracy.
    let a = c.run(&RunRequest::new("angle")).expect("run accepted");
    let r1 = c
        .wait_finished(a.run_id, RUN_TIMEOUT)
        .expect("run finished");
    assert_eq!(r1.skill, "angle");
    assert_eq!(r1.ticks, 3000, "3 s at 1 kHz");
    assert!(
        r1.tracking_rms_m <= 1e-3,
        "tracking rms {} m > 1 mm",
        r1.tracking_rms_m
    );
    assert!(
        r1.tracking_max_m <= 3e-3,
        "tracking max {} m > 3 mm",
        r1.tracking_max_m
    );
    assert_eq!(r1.telemetry_hash.len(), 64);

    // Same request again (the arm starts from wherever the last run ended): identical hash.
    let a2 = c
        .run(&RunRequest::new("angle"))
        .expect("second run accepted");
    let r2 = c
        .wait_finished(a2.run_id, RUN_TIMEOUT)
        .expect("second run finished");
    assert_ne!(a.run_id, a2.run_id);
    assert_eq!(
        r1.telemetry_hash, r2.telemetry_hash,
        "same request must give a bit-identical run"
    );

    // Two seeded samples: different paths, each inside the ProMP's 3σ band; same seed repeats.
    let stream = c
        .subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)
        .expect("telemetry");
    let mut hashes = Vec::new();
    let mut paths = Vec::new();
    for seed in [11u64, 12, 11] {
        let mut req = RunRequest::new("angle");
        req.sample_seed = Some(seed);
        let ack = c.run(&req).expect("sample run accepted");
        let samples = collect_executing(&stream, ack.run_id, RUN_TIMEOUT);
        let r = c
            .wait_finished(ack.run_id, RUN_TIMEOUT)
            .expect("sample run finished");
        assert!(
            samples.len() >= 2900,
            "only {} executing samples of run {} received",
            samples.len(),
            ack.run_id
        );
        let mut worst: f64 = 0.0;
        for s in &samples {
            let mean = promp.mean_at(s.phase);
            let cov = promp.cov_at(s.phase);
            for k in 0..2 {
                let z = (s.tcp_target[k] - mean[k]).abs() / cov[(k, k)].sqrt();
                worst = worst.max(z);
            }
        }
        assert!(
            worst <= 3.0,
            "seed {seed}: target left the 3σ band (|z| = {worst:.2})"
        );
        hashes.push(r.telemetry_hash);
        paths.push(samples);
    }
    assert_ne!(
        hashes[0], hashes[1],
        "different seeds must give different runs"
    );
    assert_eq!(hashes[0], hashes[2], "the same seed must give the same run");
    assert_ne!(
        hashes[0], r1.telemetry_hash,
        "a sample differs from the mean"
    );
    let diff = paths[0]
        .iter()
        .zip(&paths[1])
        .map(|(a, b)| {
            ((a.tcp_target[0] - b.tcp_target[0]).powi(2)
                + (a.tcp_target[1] - b.tcp_target[1]).powi(2))
            .sqrt()
        })
        .fold(0.0, f64::max);
    assert!(
        diff > 1e-4,
        "the two sampled paths are (nearly) identical: max distance {diff} m"
    );
}

#[test]
fn fast_and_realtime_clocks_give_the_same_hash() {
    let (skill, _) = lasa_skill("Sine", "sine", 0.08, 1.5);
    let mut hashes = Vec::new();
    for clock in ["fast", "realtime"] {
        let d = Daemon::spawn(clock, clock);
        let mut c = d.client();
        c.push(&skill).expect("push");
        let a = c.run(&RunRequest::new("sine")).expect("run accepted");
        let r = c
            .wait_finished(a.run_id, RUN_TIMEOUT)
            .expect("run finished");
        assert!(
            r.tracking_rms_m <= 1e-3,
            "{clock}: rms {} m",
            r.tracking_rms_m
        );
        hashes.push(r.telemetry_hash);
    }
    assert_eq!(
        hashes[0], hashes[1],
        "fast and realtime clocks must simulate identically"
    );
}

#[test]
fn tight_via_point_is_passed_within_1mm() {
    let d = Daemon::spawn("fast", "via");
    let mut c = d.client();
    let (skill, promp) = lasa_skill("CShape", "cshape", 0.08, 3.0);
    c.push(&skill).expect("push");
    let phase = 0.5;
    let m = promp.mean_at(phase);
    // 4 mm off the mean, within the sheet.
    let via = [m[0] + 0.003, m[1] - 0.0025, m[2]];
    let stream = c
        .subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)
        .expect("telemetry");
    let mut req = RunRequest::new("cshape");
    req.via.push(Via {
        phase,
        xyz: via,
        sigma_m: 1e-4,
    });
    let ack = c.run(&req).expect("run with via point accepted");
    let samples = collect_executing(&stream, ack.run_id, RUN_TIMEOUT);
    let r = c
        .wait_finished(ack.run_id, RUN_TIMEOUT)
        .expect("run finished");
    assert!(r.tracking_rms_m <= 1e-3, "rms {} m", r.tracking_rms_m);
    let at = samples
        .iter()
        .min_by(|a, b| (a.phase - phase).abs().total_cmp(&(b.phase - phase).abs()))
        .expect("executing samples");
    assert!(
        (at.phase - phase).abs() < 1e-3,
        "no sample near phase {phase} (closest {})",
        at.phase
    );
    let dist = ((at.tcp_actual[0] - via[0]).powi(2)
        + (at.tcp_actual[1] - via[1]).powi(2)
        + (at.tcp_actual[2] - via[2]).powi(2))
    .sqrt();
    assert!(
        dist <= 1e-3,
        "TCP passed {dist} m from the via point at phase {phase}"
    );
    // And the unconditioned mean would have missed it by ~4 mm: the conditioning did the work.
    let miss = ((m[0] - via[0]).powi(2) + (m[1] - via[1]).powi(2)).sqrt();
    assert!(miss > 3e-3);
}
