//! Turns a stored skill and a run request into the weights the executor follows:
//! shift (offset) → condition on via points and goal (eqs. 10–12) → mean or seeded sample.

use mimic_promp::{Observation, ProMp};
use mimic_shm_schema::{RejectCode, RunParams, ViaPointMsg, MAX_DIMS};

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
    let shifted = skill.promp.shifted(&run.offset[..dims]).map_err(|e| {
        Refusal::new(
            RejectCode::Conditioning,
            format!("shifting the skill failed: {e}"),
        )
    })?;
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
    let promp = shifted.condition(&obs).map_err(|e| {
        Refusal::new(
            RejectCode::Conditioning,
            format!("conditioning on {} observation(s) failed: {e}", obs.len()),
        )
    })?;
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
