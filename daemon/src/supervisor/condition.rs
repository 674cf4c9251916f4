//! Turns a stored skill and a run request into the weights the executor follows:
//! shift (offset) → condition on via points and goal (eqs. 10–12) → mean or seeded sample.

use mimic_promp::{Observation, ProMp};
use mimic_shm_schema::{RejectCode, RunParams, ViaPointMsg, MAX_DIMS, MAX_VIA_POINTS};

use crate::feasibility::CourseState;

use crate::plan::check_duration;
use crate::supervisor::refusal::Refusal;
use crate::supervisor::store::StoredSkill;

/// The executable distribution of one run.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The conditioned (and shifted) ProMP.
    pub promp: ProMp,
    /// The weights to execute: the conditioned mean or one sample.
    pub weights: Vec<f64>,
    /// Execution time (s).
    pub duration_s: f64,
}

fn observation(
    v: &ViaPointMsg,
    phase: f64,
    dims: usize,
    what: &str,
) -> Result<Observation, Refusal> {
    let mut obs_dims = Vec::new();
    let mut value = Vec::new();
    for d in 0..MAX_DIMS {
        if v.mask & (1 << d) != 0 {
            if d >= dims {
                return Err(Refusal::new(
                    RejectCode::Inconsistent,
                    format!("{what} observes dimension {d} but the skill has {dims} dims"),
                ));
            }
            obs_dims.push(d);
            value.push(v.value[d]);
        }
    }
    // Σ* = σ² I: the request carries a standard deviation.
    Ok(Observation::position(
        phase,
        &obs_dims,
        &value,
        v.sigma * v.sigma,
    ))
}

/// The skill shifted by `offset` and conditioned on `obs`.
fn conditioned(skill: &StoredSkill, offset: &[f64], obs: &[Observation]) -> Result<ProMp, Refusal> {
    let shifted = skill.promp.shifted(offset).map_err(|e| {
        Refusal::new(
            RejectCode::Conditioning,
            format!("shifting the skill failed: {e}"),
        )
    })?;
    shifted.condition(obs).map_err(|e| {
        Refusal::new(
            RejectCode::Conditioning,
            format!("conditioning on {} observation(s) failed: {e}", obs.len()),
        )
    })
}

/// Standard deviation of the observation of where the run is at the switch of a retarget, m
/// (the rotation vector's: rad): tight, so the new plan passes where the old one is.
pub const SWITCH_STATE_SIGMA: f64 = 1e-5;

/// The observations a running skill is conditioned on after a retarget at `state`: `book` (the
/// run's via points and goal so far) with its via points behind the switch dropped — where the
/// run is stands for them — then the `request`'s via points added and its goal, if it has one,
/// in place of the old. Refused when a requested via point is not ahead of the switch or the
/// via points overflow.
pub fn merge_observations(
    book: &RunParams,
    request: &RunParams,
    state: &CourseState,
) -> Result<RunParams, Refusal> {
    let mut merged = *book;
    merged.n_via = 0;
    let ahead = book.via[..(book.n_via as usize).min(MAX_VIA_POINTS)]
        .iter()
        .filter(|v| v.phase > state.phase);
    let requested = &request.via[..(request.n_via as usize).min(MAX_VIA_POINTS)];
    if let Some(v) = requested.iter().find(|v| v.phase <= state.phase) {
        return Err(Refusal::new(
            RejectCode::OutOfRange,
            format!(
                "via point at phase {:.3} is not ahead of the switch (phase {:.3}); give a later phase",
                v.phase, state.phase
            ),
        ));
    }
    for v in ahead.chain(requested) {
        if merged.n_via as usize == MAX_VIA_POINTS {
            return Err(Refusal::new(
                RejectCode::Capacity,
                format!("the run would have more than {MAX_VIA_POINTS} via points ahead"),
            ));
        }
        merged.via[merged.n_via as usize] = *v;
        merged.n_via += 1;
    }
    if request.has_goal == 1 {
        merged.has_goal = 1;
        merged.goal = request.goal;
    }
    Ok(merged)
}

/// The mean of the skill conditioned on where the run is at `state` (every dimension, σ
/// [`SWITCH_STATE_SIGMA`]) and on the via points and goal of `book` ahead of it: the
/// remainder of a retargeted run, shifted by the run's offset.
pub fn prepare_remainder(
    skill: &StoredSkill,
    book: &RunParams,
    state: &CourseState,
) -> Result<Vec<f64>, Refusal> {
    let dims = skill.promp.dims;
    let all: Vec<usize> = (0..dims).collect();
    let mut obs = vec![Observation::position(
        state.phase,
        &all,
        &state.values[..dims],
        SWITCH_STATE_SIGMA * SWITCH_STATE_SIGMA,
    )];
    for (i, v) in book.via[..(book.n_via as usize).min(MAX_VIA_POINTS)]
        .iter()
        .enumerate()
        .filter(|(_, v)| v.phase > state.phase)
    {
        obs.push(observation(v, v.phase, dims, &format!("via point {i}"))?);
    }
    if book.has_goal == 1 {
        obs.push(observation(&book.goal, 1.0, dims, "goal")?);
    }
    let promp = conditioned(skill, &book.offset[..dims], &obs)?;
    let weights = promp.mu_w.as_slice().to_vec();
    if let Some(i) = weights.iter().position(|w| !w.is_finite()) {
        return Err(Refusal::new(
            RejectCode::Conditioning,
            format!("weight {i} became non-finite after conditioning"),
        ));
    }
    Ok(weights)
}

/// Applies a run request to a skill. The request has been validated by the schema already.
pub fn prepare(skill: &StoredSkill, run: &RunParams) -> Result<Prepared, Refusal> {
    let dims = skill.promp.dims;
    let duration_s = if run.duration_s > 0.0 {
        run.duration_s
    } else {
        let speed = if run.speed > 0.0 { run.speed } else { 1.0 };
        skill.duration_s / speed
    };
    check_duration(duration_s).map_err(|e| Refusal::new(RejectCode::OutOfRange, e.to_string()))?;
    if let Some(d) = (dims..MAX_DIMS).find(|&d| run.offset[d] != 0.0) {
        return Err(Refusal::new(
            RejectCode::Inconsistent,
            format!("offset on dimension {d} but the skill has {dims} dims"),
        ));
    }
    let mut obs = Vec::new();
    for (i, v) in run.via[..(run.n_via as usize).min(run.via.len())]
        .iter()
        .enumerate()
    {
        obs.push(observation(v, v.phase, dims, &format!("via point {i}"))?);
    }
    if run.has_goal == 1 {
        obs.push(observation(&run.goal, 1.0, dims, "goal")?);
    }
    let promp = conditioned(skill, &run.offset[..dims], &obs)?;
    let weights = if run.sample == 1 {
        promp.sample_weights(run.seed)
    } else {
        promp.mu_w.clone()
    };
    if let Some(i) = weights.iter().position(|w| !w.is_finite()) {
        return Err(Refusal::new(
            RejectCode::Conditioning,
            format!("weight {i} became non-finite after conditioning"),
        ));
    }
    Ok(Prepared {
        weights: weights.as_slice().to_vec(),
        promp,
        duration_s,
    })
}
