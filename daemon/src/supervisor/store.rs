//! The supervisor's skill store: validated skills by name; a re-push replaces.
//!
//! A received skill is checked once, here, at the daemon's trust boundary: the schema's
//! validation (which includes Σ_ω's PSD check, a Cholesky of the packed triangle, and the motion
//! duration limits), the skill file's own rules for the fields that travel with it (format
//! version, name, placement mode: `mimic_promp::skill`, the rules `mimic push` applies before
//! sending) and the executor's task-space rule; the ProMp is then built by its checked
//! constructor, which does not factorise Σ_ω again.

use std::collections::BTreeMap;
use std::sync::Arc;

use mimic_promp::skill::{check_format_version, check_name, PlacementMode};
use mimic_promp::{Basis, ProMp, PsdCheck, SymmetricMatrix};
use mimic_shm_schema::{packed_index, packed_len, RejectCode, SkillMessage, MAX_LISTED_SKILLS};
use nalgebra::{DMatrix, DVector, UnitQuaternion};

use crate::plan::{is_executable_dims, EXECUTABLE_DIMS};
use crate::supervisor::refusal::Refusal;
use mimic_sim::pose::quat_from_wxyz;

// A stored skill becomes a `mimic_promp::ProMp`, so the wire's capacities must be the library's.
// The schema depends on nothing of ours, so this is the first place both are visible.
const _: () = assert!(
    mimic_promp::MAX_DIMS == mimic_shm_schema::MAX_DIMS
        && mimic_promp::MAX_BASIS == mimic_shm_schema::MAX_BASIS
);

/// One stored skill: the ProMP and what the executor needs to run it.
#[derive(Debug, Clone)]
pub struct StoredSkill {
    /// The key.
    pub name: String,
    /// Task-space dimension names (e.g. x, y, z, rx, ry, rz).
    pub dim_names: Vec<String>,
    /// The learned distribution.
    pub promp: ProMp,
    /// Nominal execution time (s).
    pub duration_s: f64,
    /// Tool orientation the rotation dims are relative to.
    pub reference_orientation: UnitQuaternion<f64>,
    /// How the skill was placed in the workspace.
    pub placement_mode: PlacementMode,
    /// Start point subtracted during learning (pick-and-place).
    pub start_point: [f64; 3],
}

impl StoredSkill {
    /// Validates a received message and converts it; `scratch` is the reusable buffer of the
    /// PSD check (see [`SkillMessage::validate_with`]).
    pub fn from_message_with(
        msg: &SkillMessage,
        scratch: &mut Vec<f64>,
    ) -> Result<StoredSkill, Refusal> {
        msg.validate_with(scratch)?;
        check_format_version(msg.format_version)
            .map_err(|e| Refusal::new(RejectCode::VersionMismatch, e.to_string()))?;
        // validate_with checked that the name is UTF-8.
        let name = msg.name.to_string_lossy();
        check_name(&name).map_err(|e| Refusal::new(RejectCode::BadName, format!("name: {e}")))?;
        let placement_mode = PlacementMode::decode(msg.placement_mode)
            .map_err(|e| Refusal::new(RejectCode::OutOfRange, e.to_string()))?;
        let dims = msg.dims as usize;
        let n = msg.n_basis as usize;
        let k = dims * n;
        let dim_names: Vec<String> = msg.dim_names[..dims]
            .iter()
            .map(|d| d.to_string_lossy())
            .collect();
        if !is_executable_dims(dims) {
            return Err(Refusal::new(
                RejectCode::Unsupported,
                format!(
                    "skill has {dims} dims ({}); the executor drives {EXECUTABLE_DIMS}",
                    dim_names.join(",")
                ),
            ));
        }
        let inconsistent = |e: mimic_promp::PrompError| {
            Refusal::new(RejectCode::Inconsistent, format!("skill parameters: {e}"))
        };
        let promp = ProMp::from_symmetric(
            Basis::new(n, msg.width).map_err(inconsistent)?,
            dims,
            DVector::from_column_slice(&msg.mu_w[..k]),
            unpack_symmetric(k, &msg.sigma_w_packed[..packed_len(k)]),
            DMatrix::from_fn(dims, dims, |i, j| msg.sigma_y[i * dims + j]),
            // validate_with above factorised Σ_ω.
            PsdCheck::AtTrustBoundary,
        )
        .map_err(inconsistent)?;
        Ok(StoredSkill {
            name,
            dim_names,
            promp,
            duration_s: msg.duration_s,
            reference_orientation: quat_from_wxyz(&msg.reference_orientation_wxyz),
            placement_mode,
            start_point: msg.start_point,
        })
    }
}

/// The `k × k` symmetric matrix of a packed upper triangle (row `r` holds columns `r..k`, i.e.
/// column `r` from the diagonal down).
fn unpack_symmetric(k: usize, packed: &[f64]) -> SymmetricMatrix {
    SymmetricMatrix::from_lower_fn(k, |i, j| packed[packed_index(k, i, j)])
}

/// Skills by name, at most [`MAX_LISTED_SKILLS`] (so `mimic skills` can list them all). A
/// skill is immutable once stored and shared (`Arc`) with the planner working on a run of it;
/// a re-push replaces the store's entry, not the planner's copy.
#[derive(Debug, Default)]
pub struct SkillStore {
    skills: BTreeMap<String, Arc<StoredSkill>>,
}

impl SkillStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Inserts or replaces; returns whether an existing skill was replaced.
    pub fn insert(&mut self, skill: StoredSkill) -> Result<bool, Refusal> {
        if !self.skills.contains_key(&skill.name) && self.skills.len() >= MAX_LISTED_SKILLS {
            return Err(Refusal::new(
                RejectCode::StoreFull,
                format!("the daemon already stores {MAX_LISTED_SKILLS} skills; remove one with `mimic forget NAME` or re-push under an existing name"),
            ));
        }
        Ok(self
            .skills
            .insert(skill.name.clone(), Arc::new(skill))
            .is_some())
    }

    /// Looks up a skill.
    pub fn get(&self, name: &str) -> Option<&Arc<StoredSkill>> {
        self.skills.get(name)
    }

    /// Looks up a skill a request names; refuses with the names that are stored.
    pub fn lookup(&self, name: &str) -> Result<&Arc<StoredSkill>, Refusal> {
        self.get(name).ok_or_else(|| self.unknown(name))
    }

    /// Removes a skill, freeing its slot; refuses an unknown name with the names that are
    /// stored. A run planned from it keeps its own copy.
    pub fn remove(&mut self, name: &str) -> Result<Arc<StoredSkill>, Refusal> {
        match self.skills.remove(name) {
            Some(skill) => Ok(skill),
            None => Err(self.unknown(name)),
        }
    }

    /// The refusal of a request naming a skill that is not stored.
    fn unknown(&self, name: &str) -> Refusal {
        let known: Vec<&str> = self.names().collect();
        Refusal::new(
            RejectCode::UnknownSkill,
            format!(
                "no skill named {name:?} is stored (known: {}); push it first with `mimic push`",
                if known.is_empty() {
                    "none".to_string()
                } else {
                    known.join(", ")
                }
            ),
        )
    }

    /// Names in sorted order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.skills.keys().map(String::as_str)
    }

    /// Number of stored skills.
    pub fn len(&self) -> usize {
        self.skills.len()
    }

    /// Whether the store is empty.
    pub fn is_empty(&self) -> bool {
        self.skills.is_empty()
    }
}
