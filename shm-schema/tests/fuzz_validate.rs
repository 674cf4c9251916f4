//! Property tests of the wire decoders: whatever bytes a client puts into shared memory,
//! `validate` answers with `Ok` or a typed error and never panics, and what it accepts keeps the
//! invariants the daemon relies on.
//!
//! Messages start from valid ones (so the mutations reach past the header checks) and get random
//! bytes written over random ranges. `./x test` runs the default number of cases; `./x fuzz` sets
//! `PROPTEST_CASES` much higher.

use mimic_shm_schema::{
    CommandKind, CommandRequest, Header, SkillMessage, ViaPointMsg, MAX_BASIS, MAX_DIMS,
    MAX_VIA_POINTS,
};
use proptest::prelude::*;

/// The bytes of a plain-data message (every bit pattern is a valid value of these types).
fn bytes_of<T>(v: &mut T) -> &mut [u8] {
    // SAFETY: the message types are `#[repr(C)]` integers, floats and arrays of them.
    unsafe { std::slice::from_raw_parts_mut((v as *mut T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// Random overwrites: (offset fraction, bytes).
fn patches(max_len: usize) -> impl Strategy<Value = Vec<(f64, Vec<u8>)>> {
    prop::collection::vec(
        (0.0..1.0f64, prop::collection::vec(any::<u8>(), 1..max_len)),
        0..8,
    )
}

fn apply(buf: &mut [u8], limit: usize, patches: &[(f64, Vec<u8>)]) {
    let limit = limit.min(buf.len());
    for (at, bytes) in patches {
        let start = ((*at * limit as f64) as usize).min(limit.saturating_sub(1));
        let end = (start + bytes.len()).min(limit);
        buf[start..end].copy_from_slice(&bytes[..end - start]);
    }
}

fn command(kind: u32, seq: u64) -> CommandRequest {
    let kind = CommandKind::from_u32(kind % 16).unwrap_or(CommandKind::Ping);
    let mut r = CommandRequest::new(seq, kind);
    r.run.skill = mimic_shm_schema::Name::truncated("angle");
    r.run.n_via = 1;
    r.run.via[0] = ViaPointMsg::position(0.5, [0.5, 0.0, 0.1], 1e-4);
    r.motion.pose = [0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0];
    r.ik.pose = [0.5, 0.0, 0.2, 0.0, 1.0, 0.0, 0.0];
    r
}

proptest! {
    #[test]
    fn command_requests_never_panic(kind in any::<u32>(), seq in any::<u64>(), p in patches(64), keep_header in any::<bool>()) {
        let mut r = command(kind, seq);
        let size = std::mem::size_of::<CommandRequest>();
        apply(bytes_of(&mut r), size, &p);
        if keep_header {
            r.header = Header::new(seq);
        }
        if let Ok(kind) = r.validate() {
            prop_assert_eq!(Some(kind), r.command_kind());
            if kind == CommandKind::Run {
                prop_assert!(r.run.n_via as usize <= MAX_VIA_POINTS);
                prop_assert!(r.run.duration_s.is_finite() && r.run.duration_s >= 0.0);
                prop_assert!(r.run.skill.as_str().is_ok());
                for v in &r.run.via[..r.run.n_via as usize] {
                    prop_assert!((0.0..=1.0).contains(&v.phase));
                }
            }
        }
    }

    #[test]
    fn skill_messages_never_panic(p in patches(32), keep_header in any::<bool>(), dims in 1usize..=3, n in 1usize..=6) {
        let mut m = SkillMessage::new_boxed();
        let k = dims * n;
        let names = ["x", "y", "z"];
        let mu: Vec<f64> = (0..k).map(|i| i as f64 * 0.01).collect();
        m.fill_used(
            7,
            "wave",
            &names[..dims],
            n,
            0.01,
            2.0,
            [1.0, 0.0, 0.0, 0.0],
            &mu,
            |i, j| if i == j { 1e-4 } else { 0.0 },
            |i, j| if i == j { 1e-8 } else { 0.0 },
        )
        .expect("a valid message");
        prop_assert!(m.validate().is_ok());
        // Mutate the header, counts, names and the used part of the covariance.
        let used = std::mem::offset_of!(SkillMessage, sigma_w_packed) + 8 * k * (k + 1) / 2;
        apply(bytes_of(&mut *m), used, &p);
        if keep_header {
            m.header = Header::new(7);
        }
        let mut scratch = Vec::new();
        if m.validate_with(&mut scratch).is_ok() {
            prop_assert!((1..=MAX_DIMS).contains(&(m.dims as usize)));
            prop_assert!((1..=MAX_BASIS).contains(&(m.n_basis as usize)));
            prop_assert!(m.width.is_finite() && m.width > 0.0);
            prop_assert!(m.duration_s.is_finite() && m.duration_s > 0.0);
            prop_assert!(m.name.as_str().is_ok());
            let kk = m.n_weights();
            prop_assert!(m.mu_w[..kk].iter().all(|v| v.is_finite()));
        }
    }
}
