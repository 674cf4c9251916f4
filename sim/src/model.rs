//! [`Model`]: a compiled, immutable MuJoCo model, and typed ids for its named elements.

use std::ffi::{c_int, CStr, CString};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::Mutex;

use crate::error::SimError;
use crate::{check_version, ffi};

/// MuJoCo 2.2's XML compiler swaps the global error hooks while it runs and keeps global parser
/// state, so loads are serialised (loading is never on the real-time path).
static LOAD_LOCK: Mutex<()> = Mutex::new(());

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub struct $name(pub(crate) usize);
        impl $name {
            /// The element's index in MuJoCo's arrays.
            pub fn index(self) -> usize {
                self.0
            }
        }
    };
}

id_type!(
    /// A joint of a [`Model`], from [`Model::joint`].
    JointId
);
id_type!(
    /// An actuator of a [`Model`], from [`Model::actuator`].
    ActuatorId
);
id_type!(
    /// A site of a [`Model`], from [`Model::site`].
    SiteId
);
id_type!(
    /// A body of a [`Model`], from [`Model::body`].
    BodyId
);
id_type!(
    /// A geom of a [`Model`], from [`Model::geom`].
    GeomId
);

/// A compiled MuJoCo model (`mjModel`). Immutable after loading, so it may be shared between
/// threads; each thread simulates on its own [`crate::Data`].
pub struct Model {
    ptr: NonNull<ffi::mjModel>,
    path: PathBuf,
}

// SAFETY: the safe API never mutates the mjModel after loading, and MuJoCo only reads it
// during simulation, so sharing and sending it across threads is sound.
unsafe impl Send for Model {}
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: we own the pointer, made by mj_loadXML and freed exactly once here.
        unsafe { ffi::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .finish()
    }
}

/// Length of MuJoCo's array `ptr` of `n` elements as a slice (empty when the model has none).
///
/// # Safety
/// `ptr` must point to `n` initialised values that live as long as `'a`.
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, n: usize) -> &'a [T] {
    if n == 0 || ptr.is_null() {
        &[]
    } else {
        std::slice::from_raw_parts(ptr, n)
    }
}

impl Model {
    /// Loads and compiles an MJCF file. Errors name the file and carry MuJoCo's own message.
    pub fn from_xml(path: impl AsRef<Path>) -> Result<Model, SimError> {
        let path = path.as_ref();
        check_version()?;
        let meta = std::fs::metadata(path).map_err(|e| SimError::File {
            path: path.to_path_buf(),
            reason: format!(
                "{e}; check the path (scenes live in {})",
                crate::models_dir().display()
            ),
        })?;
        if !meta.is_file() {
            return Err(SimError::File {
                path: path.to_path_buf(),
                reason: "is not a regular file".into(),
            });
        }
        let cpath =
            CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| SimError::File {
                path: path.to_path_buf(),
                reason: "path contains a NUL byte".into(),
            })?;
        let mut err = [0 as std::ffi::c_char; 1024];
        let raw = {
            let _guard = LOAD_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            // SAFETY: valid C string and error buffer of the stated size; no VFS.
            unsafe {
                ffi::mj_loadXML(
                    cpath.as_ptr(),
                    std::ptr::null(),
                    err.as_mut_ptr(),
                    err.len() as c_int,
                )
            }
        };
        let pending = crate::error::take_error();
        match NonNull::new(raw) {
            Some(ptr) => Ok(Model {
                ptr,
                path: path.to_path_buf(),
            }),
            None => {
                // SAFETY: MuJoCo NUL-terminates the error buffer (it was zeroed, too).
                let mut message = unsafe { CStr::from_ptr(err.as_ptr()) }
                    .to_string_lossy()
                    .trim()
                    .to_string();
                if message.is_empty() {
                    message =
                        pending.unwrap_or_else(|| "unknown error (no message from MuJoCo)".into());
                }
                Err(SimError::Load {
                    path: path.to_path_buf(),
                    message,
                })
            }
        }
    }

    /// The file this model was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub(crate) fn m(&self) -> &ffi::mjModel {
        // SAFETY: the pointer is valid for the life of self and never mutated.
        unsafe { self.ptr.as_ref() }
    }

    /// Number of generalised coordinates (length of `qpos`).
    pub fn nq(&self) -> usize {
        self.m().nq as usize
    }
    /// Number of degrees of freedom (length of `qvel`).
    pub fn nv(&self) -> usize {
        self.m().nv as usize
    }
    /// Number of actuators (length of `ctrl`).
    pub fn nu(&self) -> usize {
        self.m().nu as usize
    }
    /// Number of activation states (length of `act`).
    pub fn na(&self) -> usize {
        self.m().na as usize
    }
    /// Number of joints.
    pub fn njnt(&self) -> usize {
        self.m().njnt as usize
    }
    /// Number of bodies (including the world body 0).
    pub fn nbody(&self) -> usize {
        self.m().nbody as usize
    }
    /// Number of geoms.
    pub fn ngeom(&self) -> usize {
        self.m().ngeom as usize
    }
    /// Number of sites.
    pub fn nsite(&self) -> usize {
        self.m().nsite as usize
    }
    /// Number of keyframes.
    pub fn nkey(&self) -> usize {
        self.m().nkey as usize
    }
    /// Simulation timestep in seconds (`opt.timestep`).
    pub fn timestep(&self) -> f64 {
        self.m().opt.timestep
    }
    /// The raw `mjModel` pointer, for FFI calls the safe layer does not cover. Do not mutate.
    pub fn raw(&self) -> *const ffi::mjModel {
        self.ptr.as_ptr()
    }

    fn count(&self, obj: ffi::mjtObj) -> usize {
        let m = self.m();
        (match obj {
            ffi::mjtObj__mjOBJ_BODY => m.nbody,
            ffi::mjtObj__mjOBJ_JOINT => m.njnt,
            ffi::mjtObj__mjOBJ_GEOM => m.ngeom,
            ffi::mjtObj__mjOBJ_SITE => m.nsite,
            ffi::mjtObj__mjOBJ_ACTUATOR => m.nu,
            ffi::mjtObj__mjOBJ_KEY => m.nkey,
            ffi::mjtObj__mjOBJ_TENDON => m.ntendon,
            _ => 0,
        }) as usize
    }

    /// The name of element `id` of type `obj`, or `None` when it is unnamed or out of range.
    fn name_of(&self, obj: ffi::mjtObj, id: usize) -> Option<&str> {
        if id >= self.count(obj) {
            return None;
        }
        // SAFETY: id is in range; MuJoCo returns NULL or a pointer into m->names.
        let p = unsafe { ffi::mj_id2name(self.raw(), obj as c_int, id as c_int) };
        if p.is_null() {
            return None;
        }
        // SAFETY: names are NUL-terminated and live as long as the model.
        unsafe { CStr::from_ptr(p) }
            .to_str()
            .ok()
            .filter(|s| !s.is_empty())
    }

    /// Names of all elements of type `obj`, in id order (unnamed ones skipped).
    fn names(&self, obj: ffi::mjtObj) -> Vec<&str> {
        (0..self.count(obj))
            .filter_map(|i| self.name_of(obj, i))
            .collect()
    }

    fn lookup(&self, obj: ffi::mjtObj, kind: &'static str, name: &str) -> Result<usize, SimError> {
        let unknown = || {
            let names = self.names(obj);
            let available = if names.is_empty() {
                format!("the model has no named {kind}s")
            } else if names.len() <= 40 {
                format!("available: {}", names.join(", "))
            } else {
                format!(
                    "the model has {} named {kind}s (first: {})",
                    names.len(),
                    names[..10].join(", ")
                )
            };
            SimError::Unknown {
                kind,
                name: name.to_string(),
                available,
            }
        };
        let c = CString::new(name).map_err(|_| unknown())?;
        // SAFETY: valid model and NUL-terminated name.
        let id = unsafe { ffi::mj_name2id(self.raw(), obj as c_int, c.as_ptr()) };
        if id < 0 {
            Err(unknown())
        } else {
            Ok(id as usize)
        }
    }

    /// The joint called `name`.
    pub fn joint(&self, name: &str) -> Result<JointId, SimError> {
        self.lookup(ffi::mjtObj__mjOBJ_JOINT, "joint", name)
            .map(JointId)
    }
    /// The actuator called `name`.
    pub fn actuator(&self, name: &str) -> Result<ActuatorId, SimError> {
        self.lookup(ffi::mjtObj__mjOBJ_ACTUATOR, "actuator", name)
            .map(ActuatorId)
    }
    /// The site called `name`.
    pub fn site(&self, name: &str) -> Result<SiteId, SimError> {
        self.lookup(ffi::mjtObj__mjOBJ_SITE, "site", name)
            .map(SiteId)
    }
    /// The body called `name`.
    pub fn body(&self, name: &str) -> Result<BodyId, SimError> {
        self.lookup(ffi::mjtObj__mjOBJ_BODY, "body", name)
            .map(BodyId)
    }
    /// The geom called `name`.
    pub fn geom(&self, name: &str) -> Result<GeomId, SimError> {
        self.lookup(ffi::mjtObj__mjOBJ_GEOM, "geom", name)
            .map(GeomId)
    }

    /// Name of a geom (`None` if unnamed).
    pub fn geom_name(&self, g: GeomId) -> Option<&str> {
        self.name_of(ffi::mjtObj__mjOBJ_GEOM, g.0)
    }
    /// Name of a body (`None` if unnamed; body 0 is `world`).
    pub fn body_name(&self, b: BodyId) -> Option<&str> {
        self.name_of(ffi::mjtObj__mjOBJ_BODY, b.0)
    }
    /// Name of a joint (`None` if unnamed).
    pub fn joint_name(&self, j: JointId) -> Option<&str> {
        self.name_of(ffi::mjtObj__mjOBJ_JOINT, j.0)
    }
    /// A geom's size parameters (`geom_size`: half-sizes for boxes, radius/half-length for
    /// capsules and cylinders, ...).
    pub fn geom_size(&self, g: GeomId) -> [f64; 3] {
        // SAFETY: geom_size has 3*ngeom entries.
        let s = unsafe { slice(self.m().geom_size, 3 * self.ngeom()) };
        [s[3 * g.0], s[3 * g.0 + 1], s[3 * g.0 + 2]]
    }
    /// The body a geom is attached to.
    pub fn geom_body(&self, g: GeomId) -> BodyId {
        // SAFETY: geom_bodyid has ngeom entries.
        let ids = unsafe { slice(self.m().geom_bodyid, self.ngeom()) };
        BodyId(ids[g.0] as usize)
    }

    /// Index of the joint's first coordinate in `qpos`.
    pub fn joint_qpos_adr(&self, j: JointId) -> usize {
        // SAFETY: jnt_qposadr has njnt entries.
        let adr = unsafe { slice(self.m().jnt_qposadr, self.njnt()) };
        adr[j.0] as usize
    }
    /// The free joints (6-DOF loose bodies: 7 `qpos` coordinates, position then quaternion),
    /// in joint order.
    pub fn free_joints(&self) -> Vec<JointId> {
        // SAFETY: jnt_type has njnt entries.
        let types = unsafe { slice(self.m().jnt_type, self.njnt()) };
        (0..self.njnt())
            .filter(|&j| types[j] == ffi::mjtJoint__mjJNT_FREE as i32)
            .map(JointId)
            .collect()
    }
    /// Index of the joint's first degree of freedom in `qvel`.
    pub fn joint_dof_adr(&self, j: JointId) -> usize {
        // SAFETY: jnt_dofadr has njnt entries.
        let adr = unsafe { slice(self.m().jnt_dofadr, self.njnt()) };
        adr[j.0] as usize
    }
    /// The joint's position range `(min, max)`, or `None` when it is unlimited.
    pub fn joint_range(&self, j: JointId) -> Option<(f64, f64)> {
        let m = self.m();
        // SAFETY: jnt_limited has njnt entries, jnt_range 2*njnt.
        let limited = unsafe { slice(m.jnt_limited, self.njnt()) }[j.0] != 0;
        let range = unsafe { slice(m.jnt_range, 2 * self.njnt()) };
        limited.then(|| (range[2 * j.0], range[2 * j.0 + 1]))
    }
    /// The actuator's control range `(min, max)`, or `None` when it is unlimited.
    pub fn actuator_ctrl_range(&self, a: ActuatorId) -> Option<(f64, f64)> {
        let m = self.m();
        // SAFETY: actuator_ctrllimited has nu entries, actuator_ctrlrange 2*nu.
        let limited = unsafe { slice(m.actuator_ctrllimited, self.nu()) }[a.0] != 0;
        let range = unsafe { slice(m.actuator_ctrlrange, 2 * self.nu()) };
        limited.then(|| (range[2 * a.0], range[2 * a.0 + 1]))
    }

    /// The actuator's gain parameters (`actuator_gainprm`, [`ffi::mjNGAIN`] values): for an
    /// affine (`fixed` gain) actuator, `force = gainprm[0]·ctrl + biasprm[0] + biasprm[1]·length
    /// + biasprm[2]·velocity`.
    pub fn actuator_gainprm(&self, a: ActuatorId) -> &[f64] {
        const N: usize = ffi::mjNGAIN as usize;
        // SAFETY: actuator_gainprm has mjNGAIN*nu entries and lives as long as the model.
        let all = unsafe { slice(self.m().actuator_gainprm, N * self.nu()) };
        &all[N * a.0..N * (a.0 + 1)]
    }
    /// The actuator's bias parameters (`actuator_biasprm`, [`ffi::mjNBIAS`] values); see
    /// [`Model::actuator_gainprm`].
    pub fn actuator_biasprm(&self, a: ActuatorId) -> &[f64] {
        const N: usize = ffi::mjNBIAS as usize;
        // SAFETY: actuator_biasprm has mjNBIAS*nu entries and lives as long as the model.
        let all = unsafe { slice(self.m().actuator_biasprm, N * self.nu()) };
        &all[N * a.0..N * (a.0 + 1)]
    }

    /// Index of the keyframe called `key`.
    pub fn key(&self, key: &str) -> Result<usize, SimError> {
        self.lookup(ffi::mjtObj__mjOBJ_KEY, "keyframe", key)
    }
    /// The full `qpos` (length `nq`) stored in keyframe `key`.
    pub fn key_qpos(&self, key: &str) -> Result<Vec<f64>, SimError> {
        let k = self.key(key)?;
        let nq = self.nq();
        // SAFETY: key_qpos has nkey*nq entries.
        let all = unsafe { slice(self.m().key_qpos, self.nkey() * nq) };
        Ok(all[k * nq..(k + 1) * nq].to_vec())
    }
    /// The `ctrl` (length `nu`) stored in keyframe `key`.
    pub fn key_ctrl(&self, key: &str) -> Result<Vec<f64>, SimError> {
        let k = self.key(key)?;
        let nu = self.nu();
        // SAFETY: key_ctrl has nkey*nu entries.
        let all = unsafe { slice(self.m().key_ctrl, self.nkey() * nu) };
        Ok(all[k * nu..(k + 1) * nu].to_vec())
    }
}
