//! Changing a running skill through a real mimicd: a retarget at a chosen run tick switches with
//! continuous position and velocity and reaches the new goal, or passes a new via point; the
//! same changes at the same ticks give the same telemetry hash; an infeasible retarget is refused
//! (exit code 3, a sentence) and leaves the run exactly as without it; a speed change ramps the
//! phase rate and shortens the run.

mod daemon_common;

use std::time::Duration;

use daemon_common::*;
use mimic_client::ipc::{ChangeRequest, ClientError, DaemonClient, RunRequest, Via};
use mimic_shm_schema::{qos::TELEMETRY_BUFFER, RejectCode, TelemetryMsg};

const RUN_TIMEOUT: Duration = Duration::from_secs(60);
/// The daemons run paced at 1 kHz: a change is checked by replaying the run, and a free-running
/// loop on a loaded machine can pass the named tick before that check is done ("late").
const CLOCK: &str = "realtime";
/// The run tick the tests switch at (the run takes 3000 ticks).
const SWITCH_TICK: u64 = 1500;
/// How far apart the demonstrations of the test skill end, m (room for a new goal).
const SPREAD_M: f64 = 0.03;
/// Control period, s.
const DT: f64 = 1e-3;

fn goal(xyz: [f64; 3]) -> Via {
    Via {
        phase: 1.0,
        xyz,
        sigma_m: 1e-4,
    }
}

/// Runs `angle` with `changes` sent right after it is accepted (while it approaches); the
/// executing phase's telemetry, the result and the acknowledgements (or refusals).
fn run_with(
    c: &mut DaemonClient,
    changes: &[ChangeRequest],
) -> (
    Vec<TelemetryMsg>,
    mimic_client::ipc::RunResult,
    Vec<Result<mimic_client::ipc::ChangeAck, ClientError>>,
) {
    let stream = c.subscribe_telemetry(TELEMETRY_BUFFER).expect("telemetry");
    let ack = c.run(&RunRequest::new("angle")).expect("run accepted");
    let answers = changes
        .iter()
        .map(|ch| {
            c.change(&ChangeRequest {
                run_id: ack.run_id,
                ..ch.clone()
            })
        })
        .collect();
    let samples = collect_executing(&stream, ack.run_id, RUN_TIMEOUT);
    let result = c
        .wait_finished(ack.run_id, RUN_TIMEOUT)
        .expect("run finished");
    (samples, result, answers)
}

fn retarget_at(tick: u64, xyz: [f64; 3]) -> ChangeRequest {
    ChangeRequest {
        at_tick: Some(tick),
        goal: Some(goal(xyz)),
        ..ChangeRequest::default()
    }
}

fn pos(s: &TelemetryMsg) -> [f64; 3] {
    [s.tcp_target[0], s.tcp_target[1], s.tcp_target[2]]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The sample of run tick `k`.
fn at(samples: &[TelemetryMsg], k: u64) -> &TelemetryMsg {
    samples
        .iter()
        .find(|s| s.run_tick == k)
        .unwrap_or_else(|| panic!("no sample of run tick {k} received"))
}

/// Largest jump of the target position at run tick `k`: its distance from where the two ticks
/// before it lead (a straight continuation), m.
fn position_jump(samples: &[TelemetryMsg], k: u64) -> f64 {
    let (a, b, c) = (
        pos(at(samples, k - 2)),
        pos(at(samples, k - 1)),
        pos(at(samples, k)),
    );
    dist(c, [2.0 * b[0] - a[0], 2.0 * b[1] - a[1], 2.0 * b[2] - a[2]])
}

/// Per joint, the change of the commanded joint velocity at run tick `k` over the largest a
/// tick may make inside Franka's acceleration limits (`QDD_MAX · dt`): ≤ 1 is within them.
fn velocity_jump_ratio(samples: &[TelemetryMsg], k: u64) -> f64 {
    let q = |k| at(samples, k).q_cmd;
    let (a, b, c) = (q(k - 2), q(k - 1), q(k));
    (0..7)
        .map(|j| {
            let dv = ((c[j] - b[j]) - (b[j] - a[j])) / DT;
            dv.abs() / (mimic_sim::panda::QDD_MAX[j] * DT)
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_retarget_switches_continuously_at_its_tick_and_reaches_the_new_goal() {
    let d = Daemon::spawn(CLOCK, "adapt_switch");
    let mut c = d.client();
    let (skill, promp) = lasa_skill_spread("Angle", "angle", 0.08, 3.0, SPREAD_M);
    c.push(&skill).expect("push");
    let end = promp.mean_at(1.0);
    let new_goal = [end[0] + 0.02, end[1] - 0.03, end[2]];

    let (plain, _, _) = run_with(&mut c, &[]);
    let (samples, result, answers) = run_with(&mut c, &[retarget_at(SWITCH_TICK, new_goal)]);
    let ack = answers[0].as_ref().expect("retarget accepted");
    assert_eq!(ack.at_tick, SWITCH_TICK);
    assert!(ack.detail.contains("retargeted to goal"), "{}", ack.detail);

    // The plan revision changes on the switch tick, and only there.
    let first_new = samples
        .iter()
        .find(|s| s.plan_revision == 1)
        .expect("the retarget was applied");
    assert_eq!(first_new.run_tick, SWITCH_TICK);
    assert!(samples
        .iter()
        .all(|s| s.plan_revision == u32::from(s.run_tick >= SWITCH_TICK)));
    // Before the switch the run is the plain one, tick by tick.
    for k in [1, 700, SWITCH_TICK - 1] {
        assert_eq!(pos(at(&samples, k)), pos(at(&plain, k)), "tick {k}");
    }
    assert_ne!(
        pos(at(&samples, SWITCH_TICK + 50)),
        pos(at(&plain, SWITCH_TICK + 50))
    );

    // Continuity at the switch and through the blend: no jump of the target beyond 0.1 mm from
    // its straight continuation, no change of joint velocity beyond the acceleration limits.
    let jump = position_jump(&samples, SWITCH_TICK);
    assert!(
        jump <= 1e-4,
        "position jump {:.4} mm at the switch",
        jump * 1e3
    );
    for k in SWITCH_TICK..SWITCH_TICK + 150 {
        let r = velocity_jump_ratio(&samples, k);
        assert!(
            r <= 1.0,
            "tick {k}: velocity jump {r:.2}× the acceleration limit's"
        );
    }
    // The plain run's own tick-to-tick change there, for scale.
    let plain_ratio = velocity_jump_ratio(&plain, SWITCH_TICK);
    eprintln!(
        "switch: position jump {:.5} mm, velocity jump {:.3} (plain run {:.3}) of the limit",
        jump * 1e3,
        velocity_jump_ratio(&samples, SWITCH_TICK),
        plain_ratio
    );

    // The new goal is where the run ends (the goal's σ is 0.1 mm).
    let last = samples.last().expect("samples");
    let miss = dist(pos(last), new_goal);
    assert!(
        miss <= 5e-4,
        "target ends {:.3} mm from the new goal",
        miss * 1e3
    );
    assert!(dist(pos(at(&plain, 3000)), new_goal) > 0.02);
    assert_eq!(result.ticks, 3000, "a retarget keeps the run's duration");
    assert!(
        result.tracking_max_m <= 3e-3,
        "tracking max {} m",
        result.tracking_max_m
    );
}

#[test]
fn a_via_point_retarget_bends_the_rest_of_the_run_through_it() {
    let d = Daemon::spawn(CLOCK, "adapt_via");
    let mut c = d.client();
    let (skill, promp) = lasa_skill_spread("Angle", "angle", 0.08, 3.0, SPREAD_M);
    c.push(&skill).expect("push");
    const VIA_PHASE: f64 = 0.7;
    let m = promp.mean_at(VIA_PHASE);
    let via = [m[0] + 0.012, m[1] - 0.008, m[2]];
    let change = ChangeRequest {
        at_tick: Some(1000),
        via: vec![Via {
            phase: VIA_PHASE,
            xyz: via,
            sigma_m: 1e-4,
        }],
        ..ChangeRequest::default()
    };
    let (plain, _, _) = run_with(&mut c, &[]);
    let (samples, result, answers) = run_with(&mut c, &[change]);
    let ack = answers[0].as_ref().expect("via retarget accepted");
    assert_eq!(ack.at_tick, 1000);
    assert_eq!(result.ticks, 3000);
    let jump = position_jump(&samples, 1000);
    assert!(jump <= 1e-4, "position jump {:.4} mm", jump * 1e3);
    // The target passes through the new via point where the run is at its phase, which the
    // plain run misses by more than a centimetre.
    let nearest = |s: &[TelemetryMsg]| {
        *s.iter()
            .min_by(|a, b| {
                (a.phase - VIA_PHASE)
                    .abs()
                    .total_cmp(&(b.phase - VIA_PHASE).abs())
            })
            .expect("samples")
    };
    let through = dist(pos(&nearest(&samples)), via);
    assert!(
        through <= 1e-3,
        "passes {:.3} mm from the via point",
        through * 1e3
    );
    assert!(dist(pos(&nearest(&plain)), via) > 0.01);
}

#[test]
fn the_same_changes_at_the_same_ticks_give_the_same_hash() {
    let d = Daemon::spawn(CLOCK, "adapt_hash");
    let mut c = d.client();
    let (skill, promp) = lasa_skill_spread("Angle", "angle", 0.08, 3.0, SPREAD_M);
    c.push(&skill).expect("push");
    let end = promp.mean_at(1.0);
    let g = [end[0] + 0.01, end[1] + 0.02, end[2]];
    let changes = [
        retarget_at(1200, g),
        ChangeRequest {
            at_tick: Some(1700),
            speed: Some(1.25),
            ..ChangeRequest::default()
        },
    ];
    let (_, plain, _) = run_with(&mut c, &[]);
    let (s1, r1, a1) = run_with(&mut c, &changes);
    let (_, r2, a2) = run_with(&mut c, &changes);
    for a in a1.iter().chain(&a2) {
        a.as_ref().expect("change accepted");
    }
    assert_eq!(s1.last().map(|s| s.plan_revision), Some(2));
    assert_eq!(
        r1.telemetry_hash, r2.telemetry_hash,
        "same changes, same ticks"
    );
    assert_ne!(r1.telemetry_hash, plain.telemetry_hash);
    // The same retarget one tick later is another run.
    let (_, r3, a3) = run_with(&mut c, &[retarget_at(1201, g), changes[1].clone()]);
    a3[0].as_ref().expect("accepted");
    assert_ne!(r3.telemetry_hash, r1.telemetry_hash);
}

#[test]
fn an_infeasible_retarget_is_refused_and_leaves_the_run_untouched() {
    let d = Daemon::spawn(CLOCK, "adapt_refuse");
    let mut c = d.client();
    let (skill, promp) = lasa_skill_spread("Angle", "angle", 0.08, 3.0, SPREAD_M);
    c.push(&skill).expect("push");
    let end = promp.mean_at(1.0);
    let (_, plain, _) = run_with(&mut c, &[]);

    // Half a metre to the side, off the table's workspace: refused by the check, with the phase.
    let aside = retarget_at(SWITCH_TICK, [end[0], end[1] + 0.5, end[2]]);
    let (samples, r, answers) = run_with(&mut c, &[aside]);
    match &answers[0] {
        Err(ClientError::Rejected { code, detail }) => {
            assert_eq!(*code, RejectCode::Infeasible, "{detail}");
            // The first phase that fails, the limit, and what to ask for instead.
            assert!(
                detail.starts_with("retarget from tick 1500: phase 0."),
                "{detail}"
            );
            assert!(
                detail.contains("choose a goal nearer the run's"),
                "{detail}"
            );
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert!(samples.iter().all(|s| s.plan_revision == 0));
    assert_eq!(
        r.telemetry_hash, plain.telemetry_hash,
        "the refused retarget changed the run"
    );

    // Out of reach, through the CLI: exit code 3 and a sentence; the run again as without it.
    let stream = c.subscribe_telemetry(TELEMETRY_BUFFER).expect("telemetry");
    let ack = c.run(&RunRequest::new("angle")).expect("run accepted");
    let out = mimic(c.instance())
        .args([
            "retarget",
            &ack.run_id.to_string(),
            "--goal",
            "1.5,0,0.3",
            "--at-tick",
        ])
        .arg(SWITCH_TICK.to_string())
        .output()
        .expect("mimic retarget");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("rejected (infeasible)"), "{stderr}");
    let samples = collect_executing(&stream, ack.run_id, RUN_TIMEOUT);
    let r = c.wait_finished(ack.run_id, RUN_TIMEOUT).expect("finished");
    assert!(samples.iter().all(|s| s.plan_revision == 0));
    assert_eq!(r.telemetry_hash, plain.telemetry_hash);

    // Nothing runs: refused at once.
    let out = mimic(c.instance())
        .args(["retarget", "0", "--goal", "0.5,0,0.1"])
        .output()
        .expect("mimic retarget");
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no skill is running"));
}

#[test]
fn a_speed_change_ramps_the_phase_rate_within_the_limits() {
    let d = Daemon::spawn(CLOCK, "adapt_speed");
    let mut c = d.client();
    let (skill, _) = lasa_skill_spread("Angle", "angle", 0.08, 3.0, SPREAD_M);
    c.push(&skill).expect("push");
    let faster = ChangeRequest {
        at_tick: Some(1000),
        speed: Some(1.5),
        ..ChangeRequest::default()
    };
    let (samples, r, answers) = run_with(&mut c, &[faster]);
    answers[0].as_ref().expect("speed change accepted");
    // 1000 ticks at rate 1, the 500-tick ramp averages 1.25, then 1.5: 1000 + 500 + 875/1.5.
    let expected = 1000.0 + 500.0 + (3000.0 - 1000.0 - 625.0) / 1.5;
    assert!(
        (r.ticks as f64 - expected).abs() <= 2.0,
        "{} ticks, expected about {expected:.0}",
        r.ticks
    );
    for k in 1000..1600 {
        let ratio = velocity_jump_ratio(&samples, k);
        assert!(
            ratio <= 1.0,
            "tick {k}: velocity jump {ratio:.2}× the limit's"
        );
    }
    // Far too fast: refused with the factor that would do.
    let (_, r2, answers) = run_with(
        &mut c,
        &[ChangeRequest {
            at_tick: Some(1000),
            speed: Some(10.0),
            ..ChangeRequest::default()
        }],
    );
    match &answers[0] {
        Err(ClientError::Rejected { code, detail }) => {
            assert_eq!(*code, RejectCode::Infeasible, "{detail}");
            assert!(detail.contains("at most about"), "{detail}");
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert_eq!(r2.ticks, 3000);
}
