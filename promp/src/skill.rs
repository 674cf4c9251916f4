//! The versioned JSON skill file: one format for every producer (CLI, demos, tests) and every
//! consumer (`mimic push`, `mimicd`). Loading validates every field and reports the first problem
//! by its field name, e.g. `sigma_w[3][5]: not finite`.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector, UnitQuaternion};
use serde::{Deserialize, Serialize};

use mimic_shm_schema::{
    is_motion_duration, is_name_char, MAX_DURATION_S, MAX_NAME_LEN, MIN_DURATION_S,
};

use crate::model::min_eigenvalue;
use crate::{Basis, ProMp, SymmetricMatrix, MAX_BASIS, MAX_DIMS};

/// Version written by this library; files with another version are rejected, because the weights
/// of a skill only mean something for the basis layout they were fitted with. Version 3: basis
/// centres from end to end, `i/(n−1)` (version 2 had them at the interval midpoints `(i + ½)/n`;
/// version 1 had end-to-end centres but older placement fields).
pub const SKILL_FORMAT_VERSION: u32 = 3;

/// Errors reading, writing or validating a skill file.
#[derive(Debug, thiserror::Error)]
pub enum SkillError {
    /// The file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error (part of the message, not repeated as `source()`).
        error: std::io::Error,
    },
    /// The text is not valid JSON for a skill file.
    #[error("{origin}: line {line}, column {column}: {message}")]
    Json {
        /// File name or `<string>`.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What serde_json reported.
        message: String,
    },
    /// The file was written by an incompatible format version.
    #[error("format_version: {found}, this program reads version {expected}; re-create the skill with `mimic learn`")]
    Version {
        /// Version in the file.
        found: u32,
        /// Version supported.
        expected: u32,
    },
    /// A field holds an invalid value.
    #[error("{field}: {reason}")]
    Invalid {
        /// Field path, e.g. `sigma_w[3][5]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A skill file's content failed validation ([`SkillError::Version`] or
    /// [`SkillError::Invalid`]); names the file.
    #[error("{origin}: {error}")]
    InFile {
        /// File name or `<string>`.
        origin: String,
        /// What is wrong.
        error: Box<SkillError>,
    },
}

/// The rule for skill names: 1..=63 bytes of [`is_name_char`] (so a name fits the IPC schema and
/// any file system). `Err` says what is wrong.
pub fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        return Err(format!(
            "{name:?}: length {} outside 1..={MAX_NAME_LEN} bytes",
            name.len()
        ));
    }
    if let Some(ch) = name.chars().find(|&c| !is_name_char(c)) {
        return Err(format!(
            "{name:?}: character {ch:?} not allowed; use letters, digits, '_', '-', '.'"
        ));
    }
    Ok(())
}

/// The rule for the format version: only [`SKILL_FORMAT_VERSION`] is read (the weights of a
/// skill only mean something for the basis layout of their version). A skill's version travels
/// with it to the daemon, which applies this rule on receipt.
pub fn check_format_version(found: u32) -> Result<(), SkillError> {
    if found == SKILL_FORMAT_VERSION {
        Ok(())
    } else {
        Err(SkillError::Version {
            found,
            expected: SKILL_FORMAT_VERSION,
        })
    }
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> SkillError {
    SkillError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Basis parameters as stored in the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BasisSpec {
    /// Basis functions per dimension, 1..=64.
    pub n: usize,
    /// Width h.
    pub width: f64,
}

/// How demonstrations were placed in the robot workspace (METHOD.md §3), and so how the skill is
/// placed at run time. The one definition of the mode: skill files spell it `"draw"`, `"place"`
/// or `"none"`; the wire carries [`PlacementMode::code`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlacementMode {
    /// Scaled about each start, centred in x–y, lowest point just above the box floor (drawing).
    Draw,
    /// Each demonstration's start subtracted (pick-and-place; shifted to the object at run time).
    Place,
    /// Coordinates kept as demonstrated.
    #[default]
    None,
}

impl PlacementMode {
    /// Every mode, in the order of their codes' meaning (for listings and CLI choices).
    pub const ALL: [PlacementMode; 3] = [
        PlacementMode::Draw,
        PlacementMode::Place,
        PlacementMode::None,
    ];

    /// The name used in skill files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            PlacementMode::Draw => "draw",
            PlacementMode::Place => "place",
            PlacementMode::None => "none",
        }
    }

    /// The mode's code in the skill message (`SkillMessage::placement_mode`).
    pub fn code(self) -> u32 {
        match self {
            PlacementMode::None => 0,
            PlacementMode::Draw => 1,
            PlacementMode::Place => 2,
        }
    }

    /// The mode of a wire code; `None` for an unknown code.
    pub fn from_code(code: u32) -> Option<PlacementMode> {
        PlacementMode::ALL.into_iter().find(|m| m.code() == code)
    }

    /// The mode of a wire code, or the error naming the field (`placement.mode`) and the codes
    /// that exist (the daemon's rule for a received skill).
    pub fn decode(code: u32) -> Result<PlacementMode, SkillError> {
        PlacementMode::from_code(code).ok_or_else(|| {
            let mut modes = PlacementMode::ALL;
            modes.sort_by_key(|m| m.code());
            let known: Vec<String> = modes
                .iter()
                .map(|m| format!("{} {}", m.code(), m.as_str()))
                .collect();
            invalid(
                "placement.mode",
                format!("code {code} is unknown ({})", known.join(", ")),
            )
        })
    }
}

impl std::fmt::Display for PlacementMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for PlacementMode {
    type Err = String;
    fn from_str(s: &str) -> Result<PlacementMode, String> {
        PlacementMode::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("{s:?}, expected \"draw\", \"place\" or \"none\""))
    }
}

/// How the skill was placed in the robot workspace and how to place it at run time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// The placement mode.
    pub mode: PlacementMode,
    /// Workspace box `[x0, x1, y0, y1, z0, z1]` in metres (robot frame), if used.
    pub workspace: Option<[f64; 6]>,
    /// Scale applied by workspace fitting (eq. 4), > 0.
    pub scale: f64,
    /// Translation applied after scaling, metres.
    pub translation: [f64; 3],
    /// True if each demonstration's start point was subtracted (pick-and-place).
    pub start_subtracted: bool,
    /// Mean start point that was subtracted, if any.
    pub start_point: Option<[f64; 3]>,
}

impl Default for Placement {
    fn default() -> Self {
        Placement {
            mode: PlacementMode::None,
            workspace: None,
            scale: 1.0,
            translation: [0.0; 3],
            start_subtracted: false,
            start_point: None,
        }
    }
}

/// Where the skill came from and how good it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Producer, e.g. `"mimic learn 0.1.0"`.
    pub created_by: String,
    /// Input files or data set names.
    pub inputs: Vec<String>,
    /// Options used (free-form JSON object).
    pub options: serde_json::Value,
    /// Number of demonstrations.
    pub n_demos: usize,
    /// Fit error (see `metrics`), metres for poses.
    pub fit_error_m: f64,
    /// Reproduction error of the mean, metres for poses.
    pub reproduction_error_m: f64,
    /// Total log-likelihood of the demonstrations.
    pub log_likelihood: f64,
}

impl Default for Provenance {
    fn default() -> Self {
        Provenance {
            created_by: format!("mimic-promp {}", env!("CARGO_PKG_VERSION")),
            inputs: Vec::new(),
            options: serde_json::Value::Null,
            n_demos: 0,
            fit_error_m: 0.0,
            reproduction_error_m: 0.0,
            log_likelihood: 0.0,
        }
    }
}

/// A learned skill on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillFile {
    /// Always [`SKILL_FORMAT_VERSION`] when written by this library.
    pub format_version: u32,
    /// Skill name (1..=63 bytes of `[A-Za-z0-9_.-]`, so it fits the IPC schema).
    pub name: String,
    /// Dimension names, e.g. `["x","y","z","rx","ry","rz"]`; 1..=7 distinct, non-empty.
    pub dims: Vec<String>,
    /// The basis.
    pub basis: BasisSpec,
    /// Mean weights, stacked per dimension, length `dims.len() * basis.n`.
    pub mu_w: Vec<f64>,
    /// Weight covariance, rows of length `dims.len() * basis.n`.
    pub sigma_w: Vec<Vec<f64>>,
    /// Observation noise, `dims.len()` rows of `dims.len()`.
    pub sigma_y: Vec<Vec<f64>>,
    /// Nominal execution duration in seconds (phase 0→1), within the daemon's motion limits
    /// ([`is_motion_duration`]).
    pub duration_s: f64,
    /// Reference orientation `R_ref` as a unit quaternion `[w, x, y, z]`.
    pub reference_orientation_wxyz: [f64; 4],
    /// Workspace placement.
    pub placement: Placement,
    /// Provenance and quality figures.
    pub provenance: Provenance,
}

fn rows_of(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| m.row(r).iter().copied().collect())
        .collect()
}

fn check_finite(field: &str, v: f64) -> Result<(), SkillError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, "not finite"))
    }
}

fn check_matrix(field: &str, m: &[Vec<f64>], size: usize) -> Result<DMatrix<f64>, SkillError> {
    if m.len() != size {
        return Err(invalid(field, format!("{} rows, expected {size}", m.len())));
    }
    for (r, row) in m.iter().enumerate() {
        if row.len() != size {
            return Err(invalid(
                format!("{field}[{r}]"),
                format!("length {}, expected {size}", row.len()),
            ));
        }
        for (c, &v) in row.iter().enumerate() {
            check_finite(&format!("{field}[{r}][{c}]"), v)?;
        }
    }
    let mat = DMatrix::from_fn(size, size, |r, c| m[r][c]);
    let scale = mat.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    for r in 0..size {
        for c in (r + 1)..size {
            if (mat[(r, c)] - mat[(c, r)]).abs() > 1e-9 * scale {
                return Err(invalid(field, format!("not symmetric at ({r},{c})")));
            }
        }
    }
    if nalgebra::Cholesky::new(mat.clone()).is_none() {
        let min = min_eigenvalue(&mat);
        if min < -1e-9 * scale.max(1.0) {
            return Err(invalid(
                field,
                format!("not positive semi-definite (min eigenvalue {min:.3e})"),
            ));
        }
    }
    Ok(mat)
}

impl SkillFile {
    /// A skill file from a ProMP and its metadata. Dimension names default to
    /// `x,y,z,rx,ry,rz` (first `dims`; a 7th is `d6`).
    pub fn from_promp(
        name: &str,
        p: &ProMp,
        duration_s: f64,
        q_ref: &UnitQuaternion<f64>,
        placement: Placement,
        provenance: Provenance,
    ) -> SkillFile {
        const NAMES: [&str; 7] = ["x", "y", "z", "rx", "ry", "rz", "d6"];
        SkillFile {
            format_version: SKILL_FORMAT_VERSION,
            name: name.to_string(),
            dims: NAMES.iter().take(p.dims).map(|s| s.to_string()).collect(),
            basis: BasisSpec {
                n: p.basis.n,
                width: p.basis.width,
            },
            mu_w: p.mu_w.iter().copied().collect(),
            sigma_w: rows_of(&p.sigma_w.to_dense()),
            sigma_y: rows_of(&p.sigma_y),
            duration_s,
            reference_orientation_wxyz: [q_ref.w, q_ref.i, q_ref.j, q_ref.k],
            placement,
            provenance,
        }
    }

    /// The reference orientation as a unit quaternion.
    pub fn reference_orientation(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.reference_orientation_wxyz;
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
    }

    /// Validates, then builds the ProMP.
    pub fn to_promp(&self) -> Result<ProMp, SkillError> {
        self.validate()?;
        let dims = self.dims.len();
        let d = dims * self.basis.n;
        // validate() checked that the matrix is exactly symmetric.
        let sigma_w = SymmetricMatrix::from_lower_fn(d, |r, c| self.sigma_w[r][c]);
        let sigma_y = DMatrix::from_fn(dims, dims, |r, c| self.sigma_y[r][c]);
        Ok(ProMp {
            dims,
            basis: Basis {
                n: self.basis.n,
                width: self.basis.width,
            },
            mu_w: DVector::from_column_slice(&self.mu_w),
            sigma_w,
            sigma_y,
        })
    }

    /// Checks every field, returning the first problem with its field name.
    pub fn validate(&self) -> Result<(), SkillError> {
        check_format_version(self.format_version)?;
        check_name(&self.name).map_err(|reason| invalid("name", reason))?;
        let dims = self.dims.len();
        if dims == 0 || dims > MAX_DIMS {
            return Err(invalid(
                "dims",
                format!("{dims} entries, outside 1..={MAX_DIMS}"),
            ));
        }
        for (i, s) in self.dims.iter().enumerate() {
            if s.is_empty() {
                return Err(invalid(format!("dims[{i}]"), "empty name"));
            }
            if self.dims[..i].contains(s) {
                return Err(invalid(format!("dims[{i}]"), format!("{s:?} repeated")));
            }
        }
        let n = self.basis.n;
        if n == 0 || n > MAX_BASIS {
            return Err(invalid("basis.n", format!("{n} outside 1..={MAX_BASIS}")));
        }
        if !(self.basis.width.is_finite() && self.basis.width > 0.0) {
            return Err(invalid(
                "basis.width",
                format!("{} is not a positive finite number", self.basis.width),
            ));
        }
        let d = dims * n;
        if self.mu_w.len() != d {
            return Err(invalid(
                "mu_w",
                format!("length {}, expected dims*n = {d}", self.mu_w.len()),
            ));
        }
        for (i, &v) in self.mu_w.iter().enumerate() {
            check_finite(&format!("mu_w[{i}]"), v)?;
        }
        check_matrix("sigma_w", &self.sigma_w, d)?;
        check_matrix("sigma_y", &self.sigma_y, dims)?;
        if !is_motion_duration(self.duration_s) {
            return Err(invalid(
                "duration_s",
                format!(
                    "{} s is outside the executable {MIN_DURATION_S}–{MAX_DURATION_S} s",
                    self.duration_s
                ),
            ));
        }
        for (i, &v) in self.reference_orientation_wxyz.iter().enumerate() {
            check_finite(&format!("reference_orientation_wxyz[{i}]"), v)?;
        }
        let norm = self
            .reference_orientation_wxyz
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(invalid(
                "reference_orientation_wxyz",
                format!("norm {norm}, expected a unit quaternion"),
            ));
        }
        let pl = &self.placement;
        if let Some(ws) = &pl.workspace {
            for (i, &v) in ws.iter().enumerate() {
                check_finite(&format!("placement.workspace[{i}]"), v)?;
            }
            for (axis, k) in ["x", "y", "z"].iter().zip([0, 2, 4]) {
                if ws[k] >= ws[k + 1] {
                    return Err(invalid(
                        "placement.workspace",
                        format!("{axis} range [{}, {}] is empty", ws[k], ws[k + 1]),
                    ));
                }
            }
        }
        if !(pl.scale.is_finite() && pl.scale > 0.0) {
            return Err(invalid(
                "placement.scale",
                format!("{} must be > 0", pl.scale),
            ));
        }
        for (i, &v) in pl.translation.iter().enumerate() {
            check_finite(&format!("placement.translation[{i}]"), v)?;
        }
        if let Some(sp) = &pl.start_point {
            for (i, &v) in sp.iter().enumerate() {
                check_finite(&format!("placement.start_point[{i}]"), v)?;
            }
        }
        let pv = &self.provenance;
        for (f, v) in [
            ("provenance.fit_error_m", pv.fit_error_m),
            ("provenance.reproduction_error_m", pv.reproduction_error_m),
            ("provenance.log_likelihood", pv.log_likelihood),
        ] {
            check_finite(f, v)?;
        }
        Ok(())
    }

    /// Parses and validates JSON text; `origin` names it in errors (e.g. the file name).
    pub fn from_json_str_named(text: &str, origin: &str) -> Result<SkillFile, SkillError> {
        let s: SkillFile = serde_json::from_str(text).map_err(|e| SkillError::Json {
            origin: origin.to_string(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        s.validate().map_err(|e| SkillError::InFile {
            origin: origin.to_string(),
            error: Box::new(e),
        })?;
        Ok(s)
    }

    /// Parses and validates JSON text.
    pub fn from_json_str(text: &str) -> Result<SkillFile, SkillError> {
        Self::from_json_str_named(text, "<string>")
    }

    /// Pretty JSON text (validate first if the value was built by hand).
    pub fn to_json_string(&self) -> Result<String, SkillError> {
        serde_json::to_string_pretty(self).map_err(|e| SkillError::Json {
            origin: "<serialise>".into(),
            line: 0,
            column: 0,
            message: e.to_string(),
        })
    }

    /// Reads and validates a skill file.
    pub fn load(path: impl AsRef<Path>) -> Result<SkillFile, SkillError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|error| SkillError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_json_str_named(&text, &path.display().to_string())
    }

    /// Validates, then writes pretty JSON to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), SkillError> {
        self.validate()?;
        let path = path.as_ref();
        let text = self.to_json_string()?;
        std::fs::write(path, text + "\n").map_err(|error| SkillError::Io {
            path: path.to_path_buf(),
            error,
        })
    }
}
