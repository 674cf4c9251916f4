//! Franka Emika Panda constants shared by the model (`models/panda.xml`), the controller and
//! the learning side. Values from Franka's datasheet ("Robot and interface specifications").

/// Number of arm joints.
pub const NJ: usize = 7;

/// Arm joint names in `panda.xml`, base to flange.
pub const JOINT_NAMES: [&str; NJ] = [
    "joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "joint7",
];
/// Arm position actuators, one per joint, in joint order.
pub const ACTUATOR_NAMES: [&str; NJ] = [
    "actuator1",
    "actuator2",
    "actuator3",
    "actuator4",
    "actuator5",
    "actuator6",
    "actuator7",
];
/// Link body names `link0` (base) .. `link7` (flange).
pub const LINK_NAMES: [&str; 8] = [
    "link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7",
];
/// Finger slide joints (0 = closed, [`FINGER_MAX`] = open).
pub const FINGER_JOINT_NAMES: [&str; 2] = ["finger_joint1", "finger_joint2"];
/// The hand body and the finger bodies.
pub const HAND_BODY: &str = "hand";
/// Left finger body.
pub const LEFT_FINGER_BODY: &str = "left_finger";
/// Right finger body.
pub const RIGHT_FINGER_BODY: &str = "right_finger";
/// Gripper actuator: `ctrl` is the opening of *each* finger in metres, 0..[`FINGER_MAX`].
pub const GRIPPER_ACTUATOR: &str = "gripper";
/// The tool centre point site, between the fingertips.
pub const TCP_SITE: &str = "tcp";
/// Keyframe with the arm at [`HOME_Q`] and the fingers open.
pub const HOME_KEY: &str = "home";

/// Lower joint position limits (rad).
pub const Q_MIN: [f64; NJ] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper joint position limits (rad).
pub const Q_MAX: [f64; NJ] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits (rad/s).
pub const QD_MAX: [f64; NJ] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Joint acceleration limits (rad/s²).
pub const QDD_MAX: [f64; NJ] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Joint jerk limits (rad/s³).
pub const QDDD_MAX: [f64; NJ] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];
/// Joint torque limits (N·m); the model's actuator force ranges.
pub const TAU_MAX: [f64; NJ] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];

/// Finger opening range per finger (m).
pub const FINGER_MAX: f64 = 0.04;

/// The `home` configuration: q = (0, −π/4, 0, −3π/4, 0, π/2, π/4).
pub const HOME_Q: [f64; NJ] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// Distance from the flange (link7 frame) to the hand frame along z (m).
pub const FLANGE_D: f64 = 0.107;
/// Distance from the hand frame to the TCP along the hand's z (m).
pub const TCP_OFFSET: f64 = 0.1034;
/// How far the TCP lies past the tips of the finger pads along the hand's z (m), as in
/// `panda_robot.xml`: a TCP pointing down may go this far below a surface before the pads meet
/// it (a pen tip at the TCP presses into the paper; see [`crate::scene::Workspace`]).
pub const TCP_BEYOND_PADS: f64 = 0.002;

/// Position-actuator stiffness per joint (N·m/rad), as in `panda.xml`.
pub const KP: [f64; NJ] = [4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0];
/// Position-actuator damping per joint (N·m·s/rad), as in `panda.xml`.
pub const KV: [f64; NJ] = [450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0];

/// Whether `q` lies within the joint position limits (inclusive).
pub fn within_limits(q: &[f64; NJ]) -> bool {
    q.iter()
        .zip(Q_MIN.iter().zip(Q_MAX.iter()))
        .all(|(q, (lo, hi))| *q >= *lo && *q <= *hi)
}

/// Seven joint values (positions, velocities, torques) as a fixed-size vector.
pub type Vector7 = nalgebra::SVector<f64, NJ>;
/// A 6×7 Jacobian: rows 0..3 linear velocity, rows 3..6 angular velocity (world frame).
pub type Matrix6x7 = nalgebra::SMatrix<f64, 6, NJ>;

use crate::{kinematics, ActuatorId, BodyId, Data, Model, SimError, SiteId};
use nalgebra::{UnitQuaternion, Vector3};

/// The Panda's addresses inside one loaded model (any scene that includes `panda_robot.xml`),
/// resolved once by name, and its joint ranges. Immutable, like the `Model` it was read from:
/// the mutable scratch a Jacobian needs is a separate [`JacobianScratch`]. Everything per tick
/// on it is allocation-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    /// `qpos` index of joint1..joint7.
    pub qpos_adr: [usize; NJ],
    /// `qvel`/`qfrc_*` index of joint1..joint7.
    pub dof_adr: [usize; NJ],
    /// actuator1..actuator7 (position servos of the arm joints).
    pub actuator: [ActuatorId; NJ],
    /// `qpos` index of finger_joint1 and finger_joint2.
    pub finger_qpos_adr: [usize; 2],
    /// `qvel`/`qfrc_*` index of finger_joint1 and finger_joint2.
    pub finger_dof_adr: [usize; 2],
    /// The gripper actuator.
    pub gripper: ActuatorId,
    /// The `tcp` site.
    pub tcp: SiteId,
    /// The `hand` body.
    pub hand: BodyId,
    /// Lower position limit of joint1..joint7 in the model (rad).
    pub q_min: [f64; NJ],
    /// Upper position limit of joint1..joint7 in the model (rad).
    pub q_max: [f64; NJ],
    /// Opening range of each finger in the model, (closed, open) (m): the gripper's width
    /// (both fingers together) ranges over twice this ([`Arm::gripper_width_range`]).
    pub finger_range: (f64, f64),
}

/// Scratch space for MuJoCo's 3×nv site Jacobians, sized for one model. Whoever computes
/// Jacobians owns one; [`Arm`] itself stays immutable.
#[derive(Debug, Clone)]
pub struct JacobianScratch {
    jacp: Vec<f64>,
    jacr: Vec<f64>,
}

impl JacobianScratch {
    /// Allocates the two 3×nv buffers for model `m` (once; reused by every call).
    pub fn new(m: &Model) -> JacobianScratch {
        JacobianScratch {
            jacp: vec![0.0; 3 * m.nv()],
            jacr: vec![0.0; 3 * m.nv()],
        }
    }
}

impl Arm {
    /// Resolves the Panda's joints, actuators, `tcp` and `hand` in `m`, and reads the joints'
    /// position ranges (an unlimited arm joint is an error).
    pub fn new(m: &Model) -> Result<Arm, SimError> {
        let mut qpos_adr = [0; NJ];
        let mut dof_adr = [0; NJ];
        let mut actuator = [ActuatorId(0); NJ];
        let mut q_min = [0.0; NJ];
        let mut q_max = [0.0; NJ];
        for i in 0..NJ {
            let j = m.joint(JOINT_NAMES[i])?;
            qpos_adr[i] = m.joint_qpos_adr(j);
            dof_adr[i] = m.joint_dof_adr(j);
            actuator[i] = m.actuator(ACTUATOR_NAMES[i])?;
            (q_min[i], q_max[i]) = m.joint_range(j).ok_or(SimError::UnlimitedJoint {
                joint: JOINT_NAMES[i],
            })?;
        }
        let f1 = m.joint(FINGER_JOINT_NAMES[0])?;
        let f2 = m.joint(FINGER_JOINT_NAMES[1])?;
        let finger_range = m.joint_range(f1).ok_or(SimError::UnlimitedJoint {
            joint: FINGER_JOINT_NAMES[0],
        })?;
        Ok(Arm {
            qpos_adr,
            dof_adr,
            actuator,
            finger_qpos_adr: [m.joint_qpos_adr(f1), m.joint_qpos_adr(f2)],
            finger_dof_adr: [m.joint_dof_adr(f1), m.joint_dof_adr(f2)],
            gripper: m.actuator(GRIPPER_ACTUATOR)?,
            tcp: m.site(TCP_SITE)?,
            hand: m.body(HAND_BODY)?,
            q_min,
            q_max,
            finger_range,
        })
    }

    /// The gripper's width range (m): the distance between the fingers, from closed to open,
    /// as the model's finger joints allow it.
    pub fn gripper_width_range(&self) -> (f64, f64) {
        (2.0 * self.finger_range.0, 2.0 * self.finger_range.1)
    }

    /// Arm joint positions.
    pub fn q(&self, d: &Data) -> Vector7 {
        let qpos = d.qpos();
        Vector7::from_fn(|i, _| qpos[self.qpos_adr[i]])
    }
    /// Arm joint velocities.
    pub fn qd(&self, d: &Data) -> Vector7 {
        let qvel = d.qvel();
        Vector7::from_fn(|i, _| qvel[self.dof_adr[i]])
    }
    /// Sets the arm joint positions (call `kinematics`/`forward` afterwards for poses).
    pub fn set_q(&self, d: &mut Data, q: &Vector7) {
        let qpos = d.qpos_mut();
        for i in 0..NJ {
            qpos[self.qpos_adr[i]] = q[i];
        }
    }
    /// Sets the position-servo targets of actuator1..7 (rad).
    pub fn set_ctrl(&self, d: &mut Data, q_target: &Vector7) {
        let ctrl = d.ctrl_mut();
        for i in 0..NJ {
            ctrl[self.actuator[i].index()] = q_target[i];
        }
    }
    /// Sets the gripper target: opening of each finger in m, clamped to the model's
    /// [`Arm::finger_range`].
    pub fn set_gripper(&self, d: &mut Data, opening: f64) {
        let (lo, hi) = self.finger_range;
        let o = if opening.is_finite() {
            opening.clamp(lo, hi)
        } else {
            lo
        };
        d.ctrl_mut()[self.gripper.index()] = o;
    }
    /// Current finger opening (mean of both fingers, m).
    pub fn gripper_opening(&self, d: &Data) -> f64 {
        let qpos = d.qpos();
        0.5 * (qpos[self.finger_qpos_adr[0]] + qpos[self.finger_qpos_adr[1]])
    }
    /// Gravity (and Coriolis) compensation of the robot's own joints: `qfrc_applied = qfrc_bias`
    /// on the seven arm joints and the two fingers, using the bias forces of the last
    /// `step`/`forward`. This is what `panda.xml` expects a controller to do every tick so the
    /// servos hold poses precisely. Every other degree of freedom (the free joints of loose
    /// objects) is left alone: objects keep their weight.
    pub fn compensate_gravity(&self, d: &mut Data) {
        let mut bias = [0.0; NJ + 2];
        let dofs = self.dof_adr.iter().chain(&self.finger_dof_adr);
        let qfrc_bias = d.qfrc_bias();
        for (b, &dof) in bias.iter_mut().zip(dofs.clone()) {
            *b = qfrc_bias[dof];
        }
        let applied = d.qfrc_applied_mut();
        for (b, &dof) in bias.iter().zip(dofs) {
            applied[dof] = *b;
        }
    }
    /// TCP position and orientation in the world frame (after kinematics/forward/step).
    pub fn tcp_pose(&self, d: &Data) -> (Vector3<f64>, UnitQuaternion<f64>) {
        (d.site_pos(self.tcp), d.site_quat(self.tcp))
    }
    /// Forward kinematics: the TCP pose at arm configuration `q`, computed in `d` (its arm
    /// `qpos` is overwritten; use a scratch `Data`). No allocation.
    pub fn tcp_pose_at(
        &self,
        m: &Model,
        d: &mut Data,
        q: &Vector7,
    ) -> (Vector3<f64>, UnitQuaternion<f64>) {
        self.set_q(d, q);
        kinematics(m, d);
        self.tcp_pose(d)
    }
    /// The 6×7 TCP Jacobian w.r.t. the arm joints (rows: linear, angular; world frame). Needs
    /// `kinematics` on the current `qpos`. No allocation (`scratch` holds MuJoCo's 3×nv rows).
    pub fn tcp_jacobian(
        &self,
        m: &Model,
        d: &mut Data,
        scratch: &mut JacobianScratch,
        out: &mut Matrix6x7,
    ) -> Result<(), SimError> {
        let JacobianScratch { jacp, jacr } = scratch;
        d.site_jacobian(m, self.tcp, jacp, jacr)?;
        let nv = m.nv();
        for c in 0..NJ {
            let dof = self.dof_adr[c];
            for r in 0..3 {
                out[(r, c)] = jacp[r * nv + dof];
                out[(r + 3, c)] = jacr[r * nv + dof];
            }
        }
        Ok(())
    }
}
