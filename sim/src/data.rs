//! [`Data`]: the mutable simulation state of one [`Model`], and the per-tick wrappers
//! [`step`], [`forward`], [`kinematics`] (no heap allocation: they run on the 1 kHz thread).

use std::ffi::c_int;
use std::ptr::NonNull;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::error::{error_pending, take_error, SimError};
use crate::ffi;
use crate::model::{slice, BodyId, GeomId, Model, SiteId};

/// Counts of MuJoCo's `d->warning[]` statistics since the last reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Warnings {
    /// (Near) singular inertia matrix.
    pub inertia: i32,
    /// Too many contacts for the preallocated contact list.
    pub contact_full: i32,
    /// Too many constraints.
    pub constraint_full: i32,
    /// Too many visual geoms.
    pub vgeom_full: i32,
    /// NaN/Inf/huge value in qpos (MuJoCo reset the state).
    pub bad_qpos: i32,
    /// NaN/Inf/huge value in qvel (MuJoCo reset the state).
    pub bad_qvel: i32,
    /// NaN/Inf/huge value in qacc (MuJoCo reset the state).
    pub bad_qacc: i32,
    /// NaN/Inf/huge value in ctrl (MuJoCo zeroed ctrl).
    pub bad_ctrl: i32,
}

impl Warnings {
    /// Sum of the warnings that mean the state is not trustworthy (bad qpos/qvel/qacc/ctrl).
    pub fn instability(&self) -> i32 {
        self.bad_qpos + self.bad_qvel + self.bad_qacc + self.bad_ctrl
    }
    /// Sum of all warning counts.
    pub fn total(&self) -> i32 {
        self.inertia
            + self.contact_full
            + self.constraint_full
            + self.vgeom_full
            + self.instability()
    }
}

/// One active contact, as read from `d->contact[i]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// First geom.
    pub geom1: GeomId,
    /// Second geom.
    pub geom2: GeomId,
    /// Contact point (midpoint between the surfaces), world frame.
    pub pos: Vector3<f64>,
    /// Contact normal (first row of the contact frame), pointing from geom1 to geom2.
    pub normal: Vector3<f64>,
    /// Signed distance; negative means penetration.
    pub dist: f64,
}

/// Simulation state (`mjData`) made from one [`Model`]. Owned by one thread at a time.
pub struct Data {
    ptr: NonNull<ffi::mjData>,
    /// Which model this was made from, to refuse mixing (address only, never dereferenced).
    model: *const ffi::mjModel,
    nq: usize,
    nv: usize,
    nu: usize,
    na: usize,
    nbody: usize,
    nsite: usize,
    ngeom: usize,
}

// SAFETY: mjData is plain memory owned by this value; MuJoCo has no thread affinity.
unsafe impl Send for Data {}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: we own the pointer, made by mj_makeData and freed exactly once here.
        unsafe { ffi::mj_deleteData(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Data {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Data")
            .field("time", &self.time())
            .field("nq", &self.nq)
            .finish()
    }
}

impl Data {
    /// Allocates the state for `m` (all of MuJoCo's memory is allocated here, none while stepping).
    pub fn new(m: &Model) -> Result<Data, SimError> {
        crate::error::install_handlers();
        // SAFETY: valid model pointer.
        let raw = unsafe { ffi::mj_makeData(m.raw()) };
        let pending = take_error();
        let ptr = NonNull::new(raw).ok_or_else(|| SimError::MakeData {
            message: pending
                .clone()
                .unwrap_or_else(|| "mj_makeData returned NULL".into()),
        })?;
        let d = Data {
            ptr,
            model: m.raw(),
            nq: m.nq(),
            nv: m.nv(),
            nu: m.nu(),
            na: m.na(),
            nbody: m.nbody(),
            nsite: m.nsite(),
            ngeom: m.ngeom(),
        };
        if let Some(message) = pending {
            return Err(SimError::MakeData { message });
        }
        Ok(d)
    }

    fn d(&self) -> &ffi::mjData {
        // SAFETY: valid for the life of self.
        unsafe { self.ptr.as_ref() }
    }

    pub(crate) fn same_model(&self, m: &Model) -> Result<(), SimError> {
        if std::ptr::eq(self.model, m.raw()) {
            Ok(())
        } else {
            Err(SimError::ModelMismatch)
        }
    }

    /// Resets to the model's default state (`qpos0`, zero velocity, time 0, warnings cleared).
    ///
    /// # Panics
    /// If `m` is not the model this `Data` was made from.
    pub fn reset(&mut self, m: &Model) {
        assert!(
            std::ptr::eq(self.model, m.raw()),
            "Data::reset with a different Model"
        );
        // SAFETY: matching model and data.
        unsafe { ffi::mj_resetData(m.raw(), self.ptr.as_ptr()) }
    }

    /// Resets to keyframe `key` (qpos, qvel, act, ctrl, time from the keyframe).
    pub fn reset_keyframe(&mut self, m: &Model, key: &str) -> Result<(), SimError> {
        self.same_model(m)?;
        let k = m.key(key)?;
        // SAFETY: matching model and data, key in range.
        unsafe { ffi::mj_resetDataKeyframe(m.raw(), self.ptr.as_ptr(), k as c_int) }
        Ok(())
    }

    /// Copies the whole simulation state of `src` (same model) into `self` without allocating
    /// (`mj_copyData` into existing memory), e.g. to run a look-ahead on a scratch `Data`.
    pub fn copy_from(&mut self, m: &Model, src: &Data) -> Result<(), SimError> {
        self.same_model(m)?;
        src.same_model(m)?;
        // SAFETY: both made from m; mj_copyData writes into the existing destination buffers.
        unsafe { ffi::mj_copyData(self.ptr.as_ptr(), m.raw(), src.ptr.as_ptr()) };
        Ok(())
    }

    /// Joint positions (`nq`).
    pub fn qpos(&self) -> &[f64] {
        // SAFETY: mjData arrays have the model's sizes and live as long as self.
        unsafe { slice(self.d().qpos, self.nq) }
    }
    /// Joint positions, writable (call [`kinematics`] or [`forward`] afterwards to update poses).
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        // SAFETY: as above; &mut self guarantees exclusive access.
        unsafe { mut_slice(self.d().qpos, self.nq) }
    }
    /// Joint velocities (`nv`).
    pub fn qvel(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().qvel, self.nv) }
    }
    /// Joint velocities, writable.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        // SAFETY: as above.
        unsafe { mut_slice(self.d().qvel, self.nv) }
    }
    /// Actuator controls (`nu`); for the Panda's position actuators these are joint targets.
    pub fn ctrl(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().ctrl, self.nu) }
    }
    /// Actuator controls, writable.
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        // SAFETY: as above.
        unsafe { mut_slice(self.d().ctrl, self.nu) }
    }
    /// Generalised forces applied by the user (`nv`), e.g. gravity compensation.
    pub fn qfrc_applied(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().qfrc_applied, self.nv) }
    }
    /// Generalised forces applied by the user, writable.
    pub fn qfrc_applied_mut(&mut self) -> &mut [f64] {
        // SAFETY: as above.
        unsafe { mut_slice(self.d().qfrc_applied, self.nv) }
    }
    /// Bias forces C(q, q̇) = Coriolis + centrifugal + gravity (`nv`), valid after forward/step.
    pub fn qfrc_bias(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().qfrc_bias, self.nv) }
    }
    /// Actuator forces (`nu`), valid after forward/step.
    pub fn actuator_force(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().actuator_force, self.nu) }
    }
    /// Actuator activations (`na`; empty for the Panda, whose actuators have no dynamics).
    pub fn act(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().act, self.na) }
    }
    /// The constraint solver's warm start (`qacc_warmstart`, `nv`): the accelerations of the
    /// previous step, where the next solve begins.
    pub fn qacc_warmstart(&self) -> &[f64] {
        // SAFETY: as above.
        unsafe { slice(self.d().qacc_warmstart, self.nv) }
    }
    /// Clears the solver's warm start, so the next step's solution does not depend on what the
    /// simulation did before (a state put together by hand then steps as if it had always been).
    pub fn clear_warmstart(&mut self) {
        // SAFETY: as above; `self` is exclusively borrowed.
        unsafe { mut_slice(self.d().qacc_warmstart, self.nv) }.fill(0.0);
    }
    /// Simulated time in seconds.
    pub fn time(&self) -> f64 {
        self.d().time
    }
    /// Advances simulated time by one `timestep` of `m` without stepping the physics, exactly as
    /// `mj_step` advances it: for a world at rest, where a step would change nothing.
    pub fn advance_time(&mut self, m: &Model) {
        // SAFETY: `ptr` is valid and exclusively borrowed; `time` is a plain double.
        unsafe { self.ptr.as_mut().time += m.timestep() };
    }
    /// MuJoCo's warning counters since the last reset.
    pub fn warnings(&self) -> Warnings {
        let w = &self.d().warning;
        Warnings {
            inertia: w[ffi::mjtWarning__mjWARN_INERTIA as usize].number,
            contact_full: w[ffi::mjtWarning__mjWARN_CONTACTFULL as usize].number,
            constraint_full: w[ffi::mjtWarning__mjWARN_CNSTRFULL as usize].number,
            vgeom_full: w[ffi::mjtWarning__mjWARN_VGEOMFULL as usize].number,
            bad_qpos: w[ffi::mjtWarning__mjWARN_BADQPOS as usize].number,
            bad_qvel: w[ffi::mjtWarning__mjWARN_BADQVEL as usize].number,
            bad_qacc: w[ffi::mjtWarning__mjWARN_BADQACC as usize].number,
            bad_ctrl: w[ffi::mjtWarning__mjWARN_BADCTRL as usize].number,
        }
    }
    /// The raw `mjData` pointer, for FFI calls the safe layer does not cover.
    pub fn raw(&mut self) -> *mut ffi::mjData {
        self.ptr.as_ptr()
    }

    /// World position of a site (`site_xpos`), valid after kinematics/forward/step.
    pub fn site_pos(&self, s: SiteId) -> Vector3<f64> {
        // SAFETY: site_xpos has 3*nsite entries.
        let p = unsafe { slice(self.d().site_xpos, 3 * self.nsite) };
        Vector3::new(p[3 * s.0], p[3 * s.0 + 1], p[3 * s.0 + 2])
    }
    /// World orientation of a site (`site_xmat`, stored row-major by MuJoCo).
    pub fn site_rot(&self, s: SiteId) -> Matrix3<f64> {
        // SAFETY: site_xmat has 9*nsite entries.
        let r = unsafe { slice(self.d().site_xmat, 9 * self.nsite) };
        let r = &r[9 * s.0..9 * s.0 + 9];
        // Matrix3::new takes its arguments row by row, matching MuJoCo's layout.
        Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8])
    }
    /// World orientation of a site as a unit quaternion.
    pub fn site_quat(&self, s: SiteId) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.site_rot(s)))
    }
    /// World position of a geom's centre (`geom_xpos`), valid after kinematics/forward/step.
    pub fn geom_pos(&self, g: GeomId) -> Vector3<f64> {
        // SAFETY: geom_xpos has 3*ngeom entries.
        let p = unsafe { slice(self.d().geom_xpos, 3 * self.ngeom) };
        Vector3::new(p[3 * g.0], p[3 * g.0 + 1], p[3 * g.0 + 2])
    }
    /// World position of a body frame (`xpos`).
    pub fn body_pos(&self, b: BodyId) -> Vector3<f64> {
        // SAFETY: xpos has 3*nbody entries.
        let p = unsafe { slice(self.d().xpos, 3 * self.nbody) };
        Vector3::new(p[3 * b.0], p[3 * b.0 + 1], p[3 * b.0 + 2])
    }
    /// World orientation of a body frame (`xquat`, w x y z).
    pub fn body_quat(&self, b: BodyId) -> UnitQuaternion<f64> {
        // SAFETY: xquat has 4*nbody entries.
        let q = unsafe { slice(self.d().xquat, 4 * self.nbody) };
        crate::pose::quat_from_wxyz(&[q[4 * b.0], q[4 * b.0 + 1], q[4 * b.0 + 2], q[4 * b.0 + 3]])
    }

    /// Site Jacobian into caller storage: `jacp` (translation) and `jacr` (rotation), each 3×nv,
    /// row-major like MuJoCo. Needs [`kinematics`] (or forward/step) on the current `qpos`.
    /// No allocation.
    pub fn site_jacobian(
        &mut self,
        m: &Model,
        s: SiteId,
        jacp: &mut [f64],
        jacr: &mut [f64],
    ) -> Result<(), SimError> {
        self.same_model(m)?;
        let n = 3 * self.nv;
        if jacp.len() != n {
            return Err(SimError::Size {
                what: "site_jacobian jacp",
                expected: n,
                got: jacp.len(),
            });
        }
        if jacr.len() != n {
            return Err(SimError::Size {
                what: "site_jacobian jacr",
                expected: n,
                got: jacr.len(),
            });
        }
        if s.0 >= self.nsite {
            return Err(SimError::Size {
                what: "site_jacobian site id (< nsite)",
                expected: self.nsite,
                got: s.0,
            });
        }
        // SAFETY: buffers have 3*nv entries; site id in range; matching model.
        unsafe {
            ffi::mj_jacSite(
                m.raw(),
                self.ptr.as_ptr(),
                jacp.as_mut_ptr(),
                jacr.as_mut_ptr(),
                s.0 as c_int,
            )
        };
        Ok(())
    }

    /// Number of active contacts (`ncon`), valid after forward/step.
    pub fn contacts(&self) -> usize {
        self.d().ncon.max(0) as usize
    }
    /// Contact `i` (< [`Data::contacts`]), or `None` when out of range.
    pub fn contact(&self, i: usize) -> Option<Contact> {
        // SAFETY: d->contact holds ncon valid entries after forward/step.
        let all = unsafe { slice(self.d().contact, self.contacts()) };
        all.get(i).map(|c| Contact {
            geom1: GeomId(c.geom1 as usize),
            geom2: GeomId(c.geom2 as usize),
            pos: Vector3::new(c.pos[0], c.pos[1], c.pos[2]),
            normal: Vector3::new(c.frame[0], c.frame[1], c.frame[2]),
            dist: c.dist,
        })
    }
    /// Contact force of contact `i` in its contact frame: normal force first, then the two
    /// tangential components, then torques (`mj_contactForce`). `None` when out of range.
    pub fn contact_force(&self, m: &Model, i: usize) -> Option<[f64; 6]> {
        if i >= self.contacts() || !std::ptr::eq(self.model, m.raw()) {
            return None;
        }
        let mut f = [0.0; 6];
        // SAFETY: index in range, matching model, 6-element buffer.
        unsafe { ffi::mj_contactForce(m.raw(), self.ptr.as_ptr(), i as c_int, f.as_mut_ptr()) };
        Some(f)
    }
}

/// # Safety
/// `ptr` must point to `n` values exclusively borrowed for `'a`.
unsafe fn mut_slice<'a, T>(ptr: *mut T, n: usize) -> &'a mut [T] {
    if n == 0 || ptr.is_null() {
        &mut []
    } else {
        std::slice::from_raw_parts_mut(ptr, n)
    }
}

/// Checks after an engine call: a recorded `mju_error`, a new instability warning, or a non-finite
/// state. Allocation-free unless an error is reported.
fn check_after(d: &Data, before: Warnings) -> Result<(), SimError> {
    if error_pending() {
        let message = take_error().unwrap_or_default();
        return Err(SimError::Mujoco { message });
    }
    let after = d.warnings();
    let w = &d.d().warning;
    // MuJoCo resets the state on bad qpos/qvel/qacc and then re-counts the warning, so a count
    // that changed (in either direction) means the step did not produce a trustworthy state.
    let checks = [
        (
            after.bad_qpos != before.bad_qpos,
            "NaN/Inf/huge value in qpos",
            ffi::mjtWarning__mjWARN_BADQPOS,
        ),
        (
            after.bad_qvel != before.bad_qvel,
            "NaN/Inf/huge value in qvel",
            ffi::mjtWarning__mjWARN_BADQVEL,
        ),
        (
            after.bad_qacc != before.bad_qacc,
            "NaN/Inf/huge value in qacc",
            ffi::mjtWarning__mjWARN_BADQACC,
        ),
        (
            after.bad_ctrl != before.bad_ctrl,
            "NaN/Inf/huge value in ctrl",
            ffi::mjtWarning__mjWARN_BADCTRL,
        ),
    ];
    for (fired, what, idx) in checks {
        if fired {
            return Err(SimError::Unstable {
                what,
                index: w[idx as usize].lastinfo,
                time: d.time(),
            });
        }
    }
    if let Some(i) = d.qpos().iter().position(|x| !x.is_finite()) {
        return Err(SimError::Unstable {
            what: "non-finite qpos",
            index: i as i32,
            time: d.time(),
        });
    }
    if let Some(i) = d.qvel().iter().position(|x| !x.is_finite()) {
        return Err(SimError::Unstable {
            what: "non-finite qvel",
            index: i as i32,
            time: d.time(),
        });
    }
    Ok(())
}

/// Advances the simulation by one timestep (`mj_step`). `Err` when MuJoCo reported an error or
/// the state became unstable (NaN/Inf, MuJoCo's bad-value warnings). No allocation on success.
pub fn step(m: &Model, d: &mut Data) -> Result<(), SimError> {
    d.same_model(m)?;
    let before = d.warnings();
    // SAFETY: matching model and data.
    unsafe { ffi::mj_step(m.raw(), d.ptr.as_ptr()) };
    check_after(d, before)
}

/// Computes all derived quantities for the current state without advancing time (`mj_forward`).
pub fn forward(m: &Model, d: &mut Data) -> Result<(), SimError> {
    d.same_model(m)?;
    let before = d.warnings();
    // SAFETY: matching model and data.
    unsafe { ffi::mj_forward(m.raw(), d.ptr.as_ptr()) };
    check_after(d, before)
}

/// Forward kinematics only (`mj_kinematics` + `mj_comPos`): body/site poses and what
/// [`Data::site_jacobian`] needs. Cheap; no dynamics, no allocation.
///
/// # Panics
/// If `d` was made from another model (a programming error, checked without cost).
pub fn kinematics(m: &Model, d: &mut Data) {
    assert!(
        std::ptr::eq(d.model, m.raw()),
        "kinematics: Data made from a different Model"
    );
    // SAFETY: matching model and data.
    unsafe {
        ffi::mj_kinematics(m.raw(), d.ptr.as_ptr());
        ffi::mj_comPos(m.raw(), d.ptr.as_ptr());
    }
}
