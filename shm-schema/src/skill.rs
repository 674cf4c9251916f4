//! The skills service: a whole ProMP (full Σ_ω as a packed upper triangle) → ack or rejection.

use crate::cholesky::{check_psd_packed, packed_index, packed_len};
use crate::{
    check_count, check_finite, is_motion_duration, Header, Name, RejectCode, SchemaError, Text,
    MAX_BASIS, MAX_DIMS, MAX_WEIGHTS, PACKED_COV_LEN,
};
use iceoryx2::prelude::ZeroCopySend;

/// Relative tolerance of the PSD check (see [`crate::cholesky`]): eigenvalues down to about
/// `-1e-9 · max(diag Σ_ω)` are accepted as rounding noise.
pub const PSD_REL_TOL: f64 = 1e-9;
/// Relative tolerance of the symmetry check when packing a full matrix.
pub const SYMMETRY_REL_TOL: f64 = 1e-9;

/// A skill, as pushed to the daemon: one ProMP in task space.
///
/// Weights are stacked per dimension (`mu_w[d * n_basis + i]`), like `mimic_promp::ProMp`.
/// `sigma_w_packed` holds the packed upper triangle of the `K × K` covariance (`K = dims ·
/// n_basis`) in its first `K(K+1)/2` entries ([`crate::packed_index`]). Entries past the used
/// parts of `mu_w` and `sigma_w_packed` are never read, and [`SkillMessage::fill_used`] leaves
/// the covariance's tail as it is (so a sender writes only what it uses).
/// About 800 KB: allocate with [`SkillMessage::new_boxed`] or write it in a loaned sample.
#[derive(Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::SkillMessage")]
pub struct SkillMessage {
    /// Protocol header.
    pub header: Header,
    /// Skill name (the key of the daemon's store; a re-push replaces).
    pub name: Name,
    /// Number of task-space dimensions (1..=7).
    pub dims: u32,
    /// Basis functions per dimension (1..=64).
    pub n_basis: u32,
    /// Placement mode code (0 none, 1 draw, 2 place; defined by `mimic_promp::skill::PlacementMode`).
    pub placement_mode: u32,
    /// Version of the skill-file format the weights follow (`format_version` of the file; the
    /// one version read is `mimic_promp::skill::SKILL_FORMAT_VERSION`, whose rule the daemon
    /// applies on receipt).
    pub format_version: u32,
    /// Width h of the Gaussian basis (`exp(-(z-c)²/(2h))`), > 0.
    pub width: f64,
    /// Nominal duration of one execution in seconds, a motion duration
    /// ([`crate::is_motion_duration`]).
    pub duration_s: f64,
    /// Reference orientation (w, x, y, z) of the tool; rotation dims are relative to it.
    pub reference_orientation_wxyz: [f64; 4],
    /// Start point subtracted during learning (pick-and-place), else zero.
    pub start_point: [f64; 3],
    /// Names of the dimensions (e.g. "x", "y", "z", "rx", "ry", "rz").
    pub dim_names: [Name; MAX_DIMS],
    /// Observation noise Σ_y, row-major `dims × dims` in the first `dims²` entries.
    pub sigma_y: [f64; MAX_DIMS * MAX_DIMS],
    /// Reserved for later fields; zero.
    pub reserved: [u8; 512],
    /// Mean weights μ_ω, first `dims · n_basis` entries used.
    pub mu_w: [f64; MAX_WEIGHTS],
    /// Packed upper triangle of Σ_ω, first `K(K+1)/2` entries used.
    pub sigma_w_packed: [f64; PACKED_COV_LEN],
}

impl core::fmt::Debug for SkillMessage {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SkillMessage")
            .field("header", &self.header)
            .field("name", &self.name)
            .field("dims", &self.dims)
            .field("n_basis", &self.n_basis)
            .field("width", &self.width)
            .field("duration_s", &self.duration_s)
            .finish_non_exhaustive()
    }
}

impl SkillMessage {
    /// A zeroed message on the heap (never on the stack: it is ~800 KB).
    pub fn new_boxed() -> Box<Self> {
        // SAFETY: all fields are integers, floats or arrays of them; zero is valid.
        unsafe { crate::boxed_zeroed::<Self>() }
    }

    /// Zeroes every field of a loaned sample but `sigma_w_packed` (the ~800 KB covariance,
    /// written by [`SkillMessage::fill_used`] as far as it is used) and returns the message.
    ///
    /// # Safety
    /// The bytes of `slot` must be initialised memory, e.g. an iceoryx2 shared-memory sample
    /// (mapped zero-filled by the kernel and only ever written with whole messages). Every bit
    /// pattern is a valid `SkillMessage` (integers, floats and byte arrays only).
    pub unsafe fn prepare_in_place(
        slot: &mut core::mem::MaybeUninit<SkillMessage>,
    ) -> &mut SkillMessage {
        let head = core::mem::offset_of!(SkillMessage, sigma_w_packed);
        // SAFETY: `head` bytes from the start of the slot lie inside it; the caller guarantees
        // the rest is initialised and any bit pattern is valid.
        unsafe {
            core::ptr::write_bytes(slot.as_mut_ptr().cast::<u8>(), 0, head);
            slot.assume_init_mut()
        }
    }

    /// Number of weights `K = dims · n_basis` (unchecked counts are clamped to capacity).
    pub fn n_weights(&self) -> usize {
        (self.dims as usize).min(MAX_DIMS) * (self.n_basis as usize).min(MAX_BASIS)
    }

    /// Element `(i, j)` of Σ_ω.
    pub fn sigma_w(&self, i: usize, j: usize) -> f64 {
        self.sigma_w_packed[packed_index(self.n_weights(), i, j)]
    }

    /// Fills everything from plain data (header with `seq`; placement none, start point zero,
    /// format version 0 for the caller to set, reserved bytes zero). `sigma_w(i, j)` gives the full matrix; its symmetry is checked here
    /// (the packed form cannot carry an asymmetry). `sigma_w_packed` past its first `K(K+1)/2`
    /// entries is left untouched: in a loaned shared-memory sample the ~800 KB need not be
    /// rewritten for a small skill, and a receiver never reads it.
    #[allow(clippy::too_many_arguments)]
    pub fn fill_used(
        &mut self,
        seq: u64,
        name: &str,
        dim_names: &[&str],
        n_basis: usize,
        width: f64,
        duration_s: f64,
        reference_orientation_wxyz: [f64; 4],
        mu_w: &[f64],
        sigma_w: impl Fn(usize, usize) -> f64,
        sigma_y: impl Fn(usize, usize) -> f64,
    ) -> Result<(), SchemaError> {
        self.header = Header::new(seq);
        self.name = Name::new(name).map_err(|err| SchemaError::BadName { field: "name", err })?;
        let dims = dim_names.len();
        if dims == 0 || dims > MAX_DIMS {
            return Err(SchemaError::Capacity {
                field: "dims",
                value: dims as u64,
                max: MAX_DIMS as u64,
            });
        }
        if n_basis == 0 || n_basis > MAX_BASIS {
            return Err(SchemaError::Capacity {
                field: "basis.n",
                value: n_basis as u64,
                max: MAX_BASIS as u64,
            });
        }
        let k = dims * n_basis;
        if mu_w.len() != k {
            return Err(SchemaError::Inconsistent(format!(
                "mu_w has {} entries, expected dims*n = {dims}*{n_basis} = {k}",
                mu_w.len()
            )));
        }
        self.dims = dims as u32;
        self.n_basis = n_basis as u32;
        self.placement_mode = 0;
        self.format_version = 0;
        self.start_point = [0.0; 3];
        self.reserved = [0; 512];
        self.width = width;
        self.duration_s = duration_s;
        self.reference_orientation_wxyz = reference_orientation_wxyz;
        self.dim_names = [Name::empty(); MAX_DIMS];
        for (slot, dn) in self.dim_names.iter_mut().zip(dim_names) {
            *slot = Name::new(dn).map_err(|err| SchemaError::BadName { field: "dims", err })?;
        }
        self.mu_w[..k].copy_from_slice(mu_w);
        self.mu_w[k..].fill(0.0);
        // Row i of the packed triangle (columns i..k) is contiguous.
        let mut row = 0;
        for i in 0..k {
            let packed = &mut self.sigma_w_packed[row..row + k - i];
            for (j, slot) in (i..k).zip(packed) {
                let (a, b) = (sigma_w(i, j), sigma_w(j, i));
                let scale = a.abs().max(b.abs()).max(1e-300);
                if (a - b).abs() > SYMMETRY_REL_TOL * scale && (a - b).abs() > 1e-300 {
                    return Err(SchemaError::Inconsistent(format!(
                        "sigma_w is not symmetric at ({i},{j}): {a:e} vs {b:e}"
                    )));
                }
                *slot = 0.5 * (a + b);
            }
            row += k - i;
        }
        self.sigma_y = [0.0; MAX_DIMS * MAX_DIMS];
        for i in 0..dims {
            for j in 0..dims {
                self.sigma_y[i * dims + j] = sigma_y(i, j);
            }
        }
        Ok(())
    }

    /// Checks everything a daemon relies on: header, counts within capacity, finite numbers,
    /// width > 0, a duration the daemon executes ([`crate::is_motion_duration`]), names UTF-8, a unit-norm reference orientation, Σ_y symmetric
    /// with a non-negative diagonal, Σ_ω positive semi-definite (Cholesky with tolerance
    /// [`PSD_REL_TOL`]). Allocates one scratch buffer for the factor; no I/O. A server checking
    /// many messages uses [`SkillMessage::validate_with`] instead.
    pub fn validate(&self) -> Result<(), SchemaError> {
        self.validate_with(&mut Vec::new())
    }

    /// [`SkillMessage::validate`] with a caller-owned scratch buffer for the Cholesky factor: it
    /// grows to `K(K+1)/2` values when shorter and is otherwise reused, so a server that keeps
    /// one (sized [`crate::PACKED_COV_LEN`] up front) validates without allocating. Same checks,
    /// same decisions.
    pub fn validate_with(&self, scratch: &mut Vec<f64>) -> Result<(), SchemaError> {
        self.header.validate()?;
        self.name
            .validate_name()
            .map_err(|err| SchemaError::BadName { field: "name", err })?;
        check_count("dims", self.dims, MAX_DIMS)?;
        check_count("basis.n", self.n_basis, MAX_BASIS)?;
        let dims = self.dims as usize;
        let k = self.n_weights();
        for dn in &self.dim_names[..dims] {
            dn.validate_name()
                .map_err(|err| SchemaError::BadName { field: "dims", err })?;
        }
        check_finite("basis.width", &[self.width])?;
        if self.width <= 0.0 {
            return Err(SchemaError::OutOfRange {
                field: "basis.width",
                value: self.width,
                expected: "> 0",
            });
        }
        check_finite("duration_s", &[self.duration_s])?;
        if !is_motion_duration(self.duration_s) {
            return Err(SchemaError::Duration {
                field: "duration_s",
                value: self.duration_s,
                default: "",
            });
        }
        check_finite(
            "reference_orientation_wxyz",
            &self.reference_orientation_wxyz,
        )?;
        let norm = self
            .reference_orientation_wxyz
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(SchemaError::OutOfRange {
                field: "reference_orientation_wxyz",
                value: norm,
                expected: "a unit quaternion (norm 1)",
            });
        }
        check_finite("start_point", &self.start_point)?;
        check_finite("mu_w", &self.mu_w[..k])?;
        let nk = packed_len(k);
        check_finite("sigma_w", &self.sigma_w_packed[..nk])?;
        check_finite("sigma_y", &self.sigma_y[..dims * dims])?;
        for i in 0..dims {
            let d = self.sigma_y[i * dims + i];
            if d < 0.0 {
                return Err(SchemaError::OutOfRange {
                    field: "sigma_y (diagonal)",
                    value: d,
                    expected: ">= 0",
                });
            }
            for j in 0..i {
                let (a, b) = (self.sigma_y[i * dims + j], self.sigma_y[j * dims + i]);
                if (a - b).abs() > SYMMETRY_REL_TOL * a.abs().max(b.abs()) {
                    return Err(SchemaError::Inconsistent(format!(
                        "sigma_y is not symmetric at ({i},{j})"
                    )));
                }
            }
        }
        for i in 0..k {
            let d = self.sigma_w_packed[packed_index(k, i, i)];
            if d < 0.0 {
                return Err(SchemaError::OutOfRange {
                    field: "sigma_w (diagonal)",
                    value: d,
                    expected: ">= 0",
                });
            }
        }
        if scratch.len() < nk {
            scratch.resize(nk, 0.0);
        }
        check_psd_packed(k, &self.sigma_w_packed[..nk], PSD_REL_TOL, scratch)
            .map_err(SchemaError::NotPsd)?;
        Ok(())
    }
}

/// Response of the skills service.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::SkillAck")]
pub struct SkillAck {
    /// Protocol header; `seq` echoes the request.
    pub header: Header,
    /// 1 accepted, 0 rejected.
    pub accepted: u32,
    /// [`RejectCode`] as `u32` (0 when accepted).
    pub code: u32,
    /// 1 when an existing skill of that name was replaced.
    pub replaced: u32,
    /// Number of skills stored after this request.
    pub n_skills: u32,
    /// The skill name as stored.
    pub name: Name,
    /// A human sentence: why it was rejected, or a summary.
    pub detail: Text,
    /// Reserved; zero.
    pub reserved: [u8; 64],
}

impl SkillAck {
    /// An acceptance.
    pub fn accept(seq: u64, name: Name, replaced: bool, n_skills: usize, detail: &str) -> Self {
        Self {
            header: Header::new(seq),
            accepted: 1,
            code: RejectCode::None as u32,
            replaced: u32::from(replaced),
            n_skills: n_skills as u32,
            name,
            detail: Text::truncated(detail),
            reserved: [0; 64],
        }
    }

    /// A rejection with its code and reason.
    pub fn reject(seq: u64, name: Name, code: RejectCode, detail: &str, n_skills: usize) -> Self {
        Self {
            header: Header::new(seq),
            accepted: 0,
            code: code as u32,
            replaced: 0,
            n_skills: n_skills as u32,
            name,
            detail: Text::truncated(detail),
            reserved: [0; 64],
        }
    }

    /// The rejection code.
    pub fn reject_code(&self) -> RejectCode {
        RejectCode::from_u32(self.code)
    }

    /// Checks the header.
    pub fn validate(&self) -> Result<(), SchemaError> {
        self.header.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn skill(k_dims: usize, n: usize) -> Box<SkillMessage> {
        let mut m = SkillMessage::new_boxed();
        let names = ["x", "y", "z", "rx", "ry", "rz", "g"];
        let k = k_dims * n;
        let mu: Vec<f64> = (0..k).map(|i| i as f64 * 1e-3).collect();
        m.fill_used(
            7,
            "angle",
            &names[..k_dims],
            n,
            0.01,
            3.0,
            [1.0, 0.0, 0.0, 0.0],
            &mu,
            |i, j| {
                if i == j {
                    1e-4
                } else {
                    1e-5 / (1.0 + (i as f64 - j as f64).abs())
                }
            },
            |i, j| if i == j { 1e-8 } else { 0.0 },
        )
        .unwrap();
        m
    }

    #[test]
    fn valid_skill_passes_and_bad_ones_fail_with_reason() {
        let m = skill(3, 18);
        m.validate().unwrap();
        assert_eq!(m.sigma_w(2, 5), m.sigma_w(5, 2));

        let mut bad = m.clone();
        bad.mu_w[3] = f64::NAN;
        let e = bad.validate().unwrap_err();
        assert_eq!(e.code(), RejectCode::NotFinite);
        assert!(e.to_string().contains("mu_w[3]"), "{e}");

        let mut bad = m.clone();
        bad.dims = 9;
        assert_eq!(bad.validate().unwrap_err().code(), RejectCode::Capacity);

        let mut bad = m.clone();
        bad.n_basis = 0;
        assert!(bad.validate().unwrap_err().to_string().contains("basis.n"));

        let mut bad = m.clone();
        bad.width = 0.0;
        assert_eq!(bad.validate().unwrap_err().code(), RejectCode::OutOfRange);

        for duration_s in [-1.0, 0.0, 1e9] {
            let mut bad = m.clone();
            bad.duration_s = duration_s;
            let e = bad.validate().unwrap_err();
            assert_eq!(e.code(), RejectCode::OutOfRange);
            assert!(e.to_string().starts_with("duration_s = "), "{e}");
        }

        let mut bad = m.clone();
        bad.header.version = 99;
        assert_eq!(
            bad.validate().unwrap_err().code(),
            RejectCode::VersionMismatch
        );

        let mut bad = m.clone();
        bad.name.bytes[0] = 0xfe;
        assert_eq!(bad.validate().unwrap_err().code(), RejectCode::BadName);

        // a strongly negative off-diagonal pair makes Σ_ω indefinite
        let mut bad = m.clone();
        let k = bad.n_weights();
        bad.sigma_w_packed[packed_index(k, 0, 1)] = 1.0;
        assert_eq!(bad.validate().unwrap_err().code(), RejectCode::NotPsd);
    }

    #[test]
    fn full_capacity_skill_is_valid() {
        let m = skill(7, 64);
        assert_eq!(m.n_weights(), MAX_WEIGHTS);
        m.validate().unwrap();
    }

    #[test]
    fn asymmetric_input_is_refused_when_packing() {
        let mut m = SkillMessage::new_boxed();
        let err = m
            .fill_used(
                1,
                "s",
                &["x"],
                2,
                0.01,
                1.0,
                [1.0, 0.0, 0.0, 0.0],
                &[0.0, 0.0],
                |i, j| {
                    if i < j {
                        1.0
                    } else if i > j {
                        0.0
                    } else {
                        2.0
                    }
                },
                |_, _| 0.0,
            )
            .unwrap_err();
        assert!(err.to_string().contains("not symmetric"), "{err}");
    }
}
