//! Fuzzing the real daemon through real iceoryx2: valid commands and skill messages with random
//! bytes overwritten (and special floats planted), sent raw so no client-side check filters
//! them. Every message must be answered (accepted or refused with a reason), the daemon must
//! stay up with the same pid, log no panic, and afterwards still store and run a valid skill
//! exactly as before.
//!
//! Cases: `PROPTEST_CASES` (as for the decoders' property tests; `./x fuzz` raises it), default
//! 600 per message kind. Seeded, so a failure repeats.

mod daemon_common;

use std::time::Duration;

use daemon_common::*;
use mimic_client::ipc::{skill_to_message, RunRequest};
use mimic_shm_schema::{CommandKind, CommandRequest};

/// xorshift64*: a small deterministic generator (the failing case is reproducible by its index).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Floats that break naive arithmetic.
const NASTY: [f64; 9] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e308,
    -1e308,
    5e-324,
    -0.0,
    1e9,
    -1.0,
];

/// Overwrites random bytes of `bytes` (mostly within its first `hot` bytes, where the header,
/// names, sizes and first numbers live), or plants a nasty float at an 8-byte-aligned offset.
fn mutate(bytes: &mut [u8], hot: usize, rng: &mut Rng) {
    let hot = hot.min(bytes.len());
    for _ in 0..1 + rng.below(8) {
        let span = if rng.below(4) == 0 { bytes.len() } else { hot };
        if rng.below(3) == 0 {
            let at = rng.below(span / 8) * 8;
            let v = NASTY[rng.below(NASTY.len())];
            bytes[at..at + 8].copy_from_slice(&v.to_ne_bytes());
        } else {
            bytes[rng.below(span)] = rng.next() as u8;
        }
    }
}

/// The bytes of a plain-data wire message.
fn bytes_of<T>(v: &mut T) -> &mut [u8] {
    // SAFETY: the schema's messages are #[repr(C)] plain data (integers, floats, byte arrays):
    // every bit pattern is a valid value, and the slice covers exactly `v`.
    unsafe { std::slice::from_raw_parts_mut((v as *mut T).cast::<u8>(), std::mem::size_of::<T>()) }
}

fn cases() -> usize {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600)
}

/// Valid requests of every kind to start each mutation from.
fn templates() -> Vec<CommandRequest> {
    let mut run = RunRequest::new("angle");
    run.duration_s = Some(1.0);
    run.goal = Some(mimic_client::ipc::Via {
        phase: 1.0,
        xyz: [0.5, 0.02, 0.01],
        sigma_m: 1e-3,
    });
    let mut out = vec![run.to_wire(0).expect("run request")];
    let mut mv = CommandRequest::new(0, CommandKind::Move);
    mv.motion.pose = [0.45, 0.0, 0.2, 0.0, 1.0, 0.0, 0.0];
    mv.motion.has_orientation = 1;
    mv.motion.duration_s = 1.0;
    out.push(mv);
    let mut grip = CommandRequest::new(0, CommandKind::Gripper);
    grip.gripper_width_m = 0.04;
    out.push(grip);
    let mut ik = CommandRequest::new(0, CommandKind::Ik);
    ik.ik.pose = [0.5, 0.0, 0.2, 0.0, 1.0, 0.0, 0.0];
    ik.ik.max_iters = 200;
    out.push(ik);
    for kind in [
        CommandKind::Status,
        CommandKind::Skills,
        CommandKind::Stop,
        CommandKind::Ping,
        CommandKind::Window,
    ] {
        out.push(CommandRequest::new(0, kind));
    }
    out
}

#[test]
fn mutated_commands_and_skills_are_each_answered_and_the_daemon_keeps_serving() {
    let d = Daemon::spawn("fast", "fuzz");
    let pid = d.pid();
    let mut c = d.client();
    let (skill, _) = lasa_skill("Angle", "angle", 0.08, 2.0);
    c.push(&skill).expect("push");
    // A known gripper command, restored before the final run (the hash covers the fingers).
    const GRIPPER_WIDTH_M: f64 = 0.04;
    c.gripper(GRIPPER_WIDTH_M).expect("gripper");
    c.wait_idle(Duration::from_secs(30)).expect("idle");
    let reference = {
        let a = c.run(&RunRequest::new("angle")).expect("run");
        c.wait_finished(a.run_id, Duration::from_secs(60))
            .expect("reference run")
    };

    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let n = cases();
    let templates = templates();
    let (mut accepted, mut refused) = (0usize, 0usize);
    for i in 0..n {
        let mut req = templates[i % templates.len()];
        mutate(bytes_of(&mut req), 512, &mut rng);
        let resp = c
            .command_raw(req)
            .unwrap_or_else(|e| panic!("command case {i} got no answer: {e}"));
        if resp.accepted == 1 {
            accepted += 1;
            if [CommandKind::Run, CommandKind::Move, CommandKind::Gripper]
                .iter()
                .any(|k| *k as u32 == req.kind)
            {
                // A motion may have started: end it so later runs are not all refused as busy.
                c.stop().ok();
                c.wait_idle(Duration::from_secs(30))
                    .unwrap_or_else(|e| panic!("after command case {i}: {e}"));
            }
        } else {
            refused += 1;
            assert!(
                !resp.detail.to_string_lossy().is_empty(),
                "command case {i}: refused without a reason"
            );
        }
    }
    let (mut skills_accepted, mut skills_refused, mut skills_run) = (0usize, 0usize, 0usize);
    for i in 0..n {
        let mut name = None;
        let ack = c
            .push_raw(|m| {
                skill_to_message(&skill, m.header.seq, m).expect("a valid skill message");
                mutate(bytes_of(m), 4096, &mut rng);
                name = m.name.as_str().ok().map(str::to_string);
            })
            .unwrap_or_else(|e| panic!("skill case {i} got no answer: {e}"));
        if ack.accepted == 1 {
            skills_accepted += 1;
            // Every fourth accepted one is also run (conditioning, the dry run and the loop
            // on what was stored): finished, refused or faulted, but answered and ended.
            if let Some(name) = name.filter(|_| skills_accepted % 4 == 0) {
                let mut run = RunRequest::new(&name);
                run.duration_s = Some(1.0);
                if let Ok(a) = c.run(&run) {
                    skills_run += 1;
                    let _ = c.wait_finished(a.run_id, Duration::from_secs(60));
                    c.wait_idle(Duration::from_secs(30))
                        .unwrap_or_else(|e| panic!("after skill case {i}: {e}"));
                }
            }
        } else {
            skills_refused += 1;
            assert!(
                !ack.detail.to_string_lossy().is_empty(),
                "skill case {i}: refused without a reason"
            );
        }
    }
    eprintln!(
        "{n} commands: {accepted} accepted, {refused} refused; {n} skills: {skills_accepted} \
         accepted ({skills_run} of them run), {skills_refused} refused"
    );
    // The mutations reach both sides of the daemon's checks.
    assert!(accepted > 0 && refused > 0 && skills_accepted > 0 && skills_refused > 0);

    // Still the same process, no panic logged, and a valid skill runs exactly as before.
    assert_eq!(d.pid(), pid);
    assert!(
        unsafe { libc::kill(pid, 0) } == 0,
        "mimicd died:\n{}",
        d.log_text()
    );
    let log = d.log_text();
    assert!(!log.contains("panicked"), "mimicd panicked:\n{log}");
    c.push(&skill).expect("push after fuzzing");
    // The gripper as it was; the arm may be anywhere: each run starts from the same canonical
    // state.
    c.gripper(GRIPPER_WIDTH_M).expect("gripper back");
    c.wait_idle(Duration::from_secs(30)).expect("idle");
    let a = c.run(&RunRequest::new("angle")).expect("run after fuzzing");
    let after = c
        .wait_finished(a.run_id, Duration::from_secs(60))
        .expect("run after fuzzing");
    assert_eq!(after.telemetry_hash, reference.telemetry_hash);
}
