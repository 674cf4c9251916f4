//! `mimic run --reset-objects` on a real mimicd in the place scene: after the cube has been
//! carried away with a real grasp, a run that asks for the objects back starts with the cube
//! where the scene put it and gives the same telemetry hash as before; a run that does not ask
//! starts with the cube wherever it was left. Undefined run flags are refused.

mod daemon_common;
mod demo_common;

use std::time::Duration;

use daemon_common::{collect_executing, lasa_skill};
use mimic_client::cmd::demo::place::carry_cube;
use mimic_client::ipc::{DaemonClient, RunRequest, TelemetryStream};
use mimic_shm_schema::{qos, CommandKind, CommandRequest, Name, RejectCode};

const RUN_TIMEOUT: Duration = Duration::from_secs(60);

/// Runs the drawing skill 20 cm above the sheet (clear of the cubes): the run's telemetry hash
/// and the cube's position in the first sample of its executing phase.
fn run(c: &mut DaemonClient, stream: &TelemetryStream, reset_objects: bool) -> (String, [f64; 3]) {
    let req = RunRequest {
        offset: Some([0.0, 0.0, 0.2]),
        reset_objects,
        ..RunRequest::new("angle")
    };
    let ack = c.run(&req).expect("run accepted");
    assert_eq!(
        ack.detail.contains("objects reset"),
        reset_objects,
        "{}",
        ack.detail
    );
    let samples = collect_executing(stream, ack.run_id, RUN_TIMEOUT);
    let r = c
        .wait_finished(ack.run_id, RUN_TIMEOUT)
        .expect("run finished");
    assert_eq!(r.ticks, 2000, "2 s at 1 kHz");
    let first = samples.first().expect("executing samples");
    assert!(first.phase < 0.01, "first sample at phase {}", first.phase);
    (r.telemetry_hash, first.object_pos)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn reset_objects_restores_a_carried_cube_and_repeats_the_run_bit_for_bit() {
    let d = demo_common::Daemon::spawn("place", "reset-objects");
    let mut c = DaemonClient::connect(&d.instance, Duration::from_secs(10)).expect("client");
    let stream = c
        .subscribe_telemetry(qos::TELEMETRY_BUFFER)
        .expect("telemetry");
    let (skill, _) = lasa_skill("Angle", "angle", 0.08, 2.0);
    c.push(&skill).expect("push");
    let home = stream.latest().expect("telemetry").object_pos;

    let (hash_a, cube_a) = run(&mut c, &stream, true);
    assert!(
        distance(cube_a, home) < 1e-3,
        "cube at {cube_a:?}, scene start {home:?}"
    );

    // Carry the cube 10 cm away with a real grasp; it must really have moved.
    let away = [home[0] + 0.1, home[1] + 0.05, home[2]];
    carry_cube(&mut c, &stream, away).expect("carrying the cube away");
    let moved = stream.latest().expect("telemetry").object_pos;
    assert!(
        distance(moved, home) > 0.05,
        "the cube did not move: {moved:?} vs {home:?}"
    );

    // Asked for: the cube is back, and the run repeats bit for bit.
    let (hash_b, cube_b) = run(&mut c, &stream, true);
    assert_eq!(cube_b.map(f64::to_bits), cube_a.map(f64::to_bits));
    assert_eq!(hash_b, hash_a, "a run with its objects reset must repeat");

    // Control: carried away again, a run that does not ask starts with the cube where it is.
    carry_cube(&mut c, &stream, away).expect("carrying the cube away again");
    let (hash_c, cube_c) = run(&mut c, &stream, false);
    assert!(
        distance(cube_c, away) < 0.02 && distance(cube_c, home) > 0.05,
        "cube at {cube_c:?}, carried to {away:?}"
    );
    assert_ne!(hash_c, hash_a);

    // Undefined flag bits are refused before anything moves.
    let mut raw = CommandRequest::new(0, CommandKind::Run);
    raw.run.skill = Name::new("angle").expect("name");
    raw.run.flags = 0x8;
    let r = c.command_raw(raw).expect("a response");
    assert_eq!(r.accepted, 0);
    assert_eq!(r.code, RejectCode::Inconsistent as u32);
    assert!(
        r.detail.to_string_lossy().contains("run.flags"),
        "{}",
        r.detail.to_string_lossy()
    );
}
