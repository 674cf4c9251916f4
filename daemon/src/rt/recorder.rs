//! The record of a tracked motion (a ProMP's executing phase or a linear move): tracking
//! statistics and the telemetry hash, assembled into the [`RunResult`] when the motion ends.
//! Everything here is fixed-size; nothing allocates.

use mimic_shm_schema::Name;

use crate::protocol::RunResult;
use crate::rt::telemetry::TelemetrySample;

/// Running sums and maxima of the tracking errors.
#[derive(Clone, Copy, Debug, Default)]
struct Tracking {
    n: u64,
    sum_sq_pos: f64,
    max_pos: f64,
    sum_sq_rot: f64,
    max_rot: f64,
    max_ik_pos: f64,
}

impl Tracking {
    fn add(&mut self, e_pos: f64, e_rot: f64, ik_pos: f64) {
        self.n += 1;
        self.sum_sq_pos += e_pos * e_pos;
        self.max_pos = self.max_pos.max(e_pos);
        self.sum_sq_rot += e_rot * e_rot;
        self.max_rot = self.max_rot.max(e_rot);
        self.max_ik_pos = self.max_ik_pos.max(ik_pos);
    }
}

/// Records one tracked motion at a time; [`Recorder::begin`] starts the next.
#[derive(Debug, Default)]
pub struct Recorder {
    skill: Name,
    linear: bool,
    approach_s: f64,
    start_correction_rad: f64,
    overruns_at_start: u64,
    tracking: Tracking,
    hasher: blake3::Hasher,
}

impl Recorder {
    /// Starts recording a motion of `skill` (`linear` for a line); `approach_s` and
    /// `start_correction_rad` describe how it began (0 for a line), `overruns` is the loop's
    /// count so far.
    pub fn begin(
        &mut self,
        skill: Name,
        linear: bool,
        approach_s: f64,
        start_correction_rad: f64,
        overruns: u64,
    ) {
        self.skill = skill;
        self.linear = linear;
        self.approach_s = approach_s;
        self.start_correction_rad = start_correction_rad;
        self.overruns_at_start = overruns;
        self.tracking = Tracking::default();
        self.hasher.reset();
    }

    /// Records one tracked tick: its sample (hashed) and its errors — TCP position and
    /// orientation against the target, and the IK's position residual.
    pub fn record(
        &mut self,
        sample: &TelemetrySample,
        tracking_pos_m: f64,
        tracking_rot_rad: f64,
        ik_residual_pos_m: f64,
    ) {
        self.tracking
            .add(tracking_pos_m, tracking_rot_rad, ik_residual_pos_m);
        hash_sample(&mut self.hasher, sample);
    }

    /// Records a change of the run applied at run tick `run_tick`: the tick and the request's
    /// `digest` go into the hash, so the same changes at the same ticks give the same hash.
    pub fn note_change(&mut self, run_tick: u64, digest: &[u8; 32]) {
        self.hasher.update(&run_tick.to_le_bytes());
        self.hasher.update(digest);
    }

    /// The result of the motion recorded so far, as run `run_id` ticking every `dt` s, with the
    /// loop's `overruns` count now and the final measured TCP pose.
    pub fn result(&self, run_id: u64, dt: f64, overruns: u64, final_tcp: [f64; 7]) -> RunResult {
        let tr = &self.tracking;
        let n = tr.n.max(1) as f64;
        let mut hash = [0u8; 32];
        hash.copy_from_slice(self.hasher.finalize().as_bytes());
        RunResult {
            run_id,
            skill: self.skill,
            linear: self.linear,
            ticks: tr.n,
            duration_s: tr.n as f64 * dt,
            approach_s: self.approach_s,
            tracking_rms_m: (tr.sum_sq_pos / n).sqrt(),
            tracking_max_m: tr.max_pos,
            orientation_rms_rad: (tr.sum_sq_rot / n).sqrt(),
            orientation_max_rad: tr.max_rot,
            ik_residual_max_m: tr.max_ik_pos,
            overruns: overruns - self.overruns_at_start,
            start_correction_rad: self.start_correction_rad,
            final_tcp,
            telemetry_hash: hash,
        }
    }
}

/// Feeds the deterministic fields of a sample into the run's hash: run-relative tick, phase,
/// q, q̇, q_cmd, target and actual TCP, IK residuals, the manipulated object's position — never
/// wall-clock timings or absolute time.
fn hash_sample(h: &mut blake3::Hasher, s: &TelemetrySample) {
    let mut buf = [0u8; 8 * (2 + 7 * 3 + 7 * 2 + 2 + 3)];
    let mut o = 0;
    let mut put = |v: u64| {
        buf[o..o + 8].copy_from_slice(&v.to_le_bytes());
        o += 8;
    };
    put(s.run_tick);
    put(s.phase.to_bits());
    for v in
        s.q.iter()
            .chain(&s.qd)
            .chain(&s.q_cmd)
            .chain(&s.tcp_target)
            .chain(&s.tcp_actual)
    {
        put(v.to_bits());
    }
    put(s.ik_residual_pos.to_bits());
    put(s.ik_residual_rot.to_bits());
    // The manipulated object too: a run is only repeated if the scene is.
    for v in &s.object_pos {
        put(v.to_bits());
    }
    h.update(&buf);
}
