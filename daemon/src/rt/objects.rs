//! The scene's loose objects (bodies on free joints): the one telemetry follows, and where each
//! started, for runs that ask for their objects back.

use mimic_sim::{scene, Data, Model};

/// Coordinates of a free joint in `qpos`: position, then a unit quaternion.
const FREE_QPOS: usize = 7;

/// The loose objects of one model, resolved once.
#[derive(Debug, Clone)]
pub struct LooseObjects {
    /// `qpos` address of the manipulated object (the first of [`scene::CUBE_NAMES`]), if any.
    tracked: Option<usize>,
    /// Every free joint's `qpos` address and its coordinates when this was built.
    start: Vec<(usize, [f64; FREE_QPOS])>,
}

impl LooseObjects {
    /// Finds the free joints of `m` and remembers their poses in `d` (the scene's start).
    pub fn new(m: &Model, d: &Data) -> LooseObjects {
        let tracked = m
            .joint(&format!("{}_joint", scene::CUBE_NAMES[0]))
            .ok()
            .map(|j| m.joint_qpos_adr(j));
        let start = m
            .free_joints()
            .into_iter()
            .map(|j| {
                let a = m.joint_qpos_adr(j);
                (a, std::array::from_fn(|k| d.qpos()[a + k]))
            })
            .collect();
        LooseObjects { tracked, start }
    }

    /// Position (x, y, z) of the manipulated object in `d`; zeros when the scene has none.
    pub fn tracked_position(&self, d: &Data) -> [f64; 3] {
        self.tracked.map_or([0.0; 3], |a| {
            [d.qpos()[a], d.qpos()[a + 1], d.qpos()[a + 2]]
        })
    }

    /// Moves the manipulated object to `p` in `qpos`, keeping its orientation: what a replay of
    /// telemetry (which carries only this position) shows. Nothing when the scene has none.
    pub fn place_tracked(&self, qpos: &mut [f64], p: [f64; 3]) {
        if let Some(a) = self.tracked {
            qpos[a..a + 3].copy_from_slice(&p);
        }
    }

    /// Puts every loose object back at its start pose in `qpos` (velocities are the caller's).
    pub fn reset(&self, qpos: &mut [f64]) {
        for (a, pose) in &self.start {
            qpos[*a..*a + FREE_QPOS].copy_from_slice(pose);
        }
    }
}
