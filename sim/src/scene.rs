//! Scene geometry shared by the scene files (`models/scene_*.xml`), the learning side and the
//! demos. World frame: z = 0 is the table top; the Panda's `link0` stands at the origin facing +x.
//! Each scene's [`Workspace`] (the box the TCP stays in) is defined here too.

use crate::panda;

/// Table top height (m); the world's z = 0.
pub const TABLE_TOP_Z: f64 = 0.0;
/// Table extent along x (m), from [`TABLE_X_MIN`].
pub const TABLE_SIZE_X: f64 = 1.2;
/// Table extent along y (m), centred on y = 0.
pub const TABLE_SIZE_Y: f64 = 1.6;
/// Near edge of the table (m): the robot base stands just inside it.
pub const TABLE_X_MIN: f64 = -0.2;
/// Table thickness (m).
pub const TABLE_THICKNESS: f64 = 0.05;

/// Name of the A4 drawing sheet geom in `scene_digits.xml`.
pub const SHEET_GEOM: &str = "sheet";
/// Centre of the sheet (x, y) on the table (m).
pub const SHEET_CENTER: [f64; 2] = [0.5, 0.0];
/// Sheet size (along x, along y) (m): A4 with the long side along y.
pub const SHEET_SIZE: [f64; 2] = [0.210, 0.297];
/// Height of the sheet's top surface above the table (m); the pen draws within
/// [`PEN_CONTACT_TOL`] of it.
pub const SHEET_TOP_Z: f64 = 0.0002;
/// A TCP closer than this to the sheet surface counts as drawing (m).
pub const PEN_CONTACT_TOL: f64 = 0.001;

/// Cube bodies in `scene_place.xml` (each with a free joint of the same name + `_joint`).
pub const CUBE_NAMES: [&str; 3] = ["cube0", "cube1", "cube2"];
/// Cube edge length (m).
pub const CUBE_SIZE: f64 = 0.04;
/// Initial cube centres (x, y, z) (m): resting on the table near (0.5, 0).
pub const CUBE_POSITIONS: [[f64; 3]; 3] =
    [[0.5, 0.0, 0.02], [0.45, 0.1, 0.02], [0.55, -0.08, 0.02]];
/// Name of the visual-only target area geom in `scene_place.xml`.
pub const TARGET_GEOM: &str = "target_area";
/// Centre of the target area (x, y) (m), on the robot's right.
pub const TARGET_CENTER: [f64; 2] = [0.5, -0.3];
/// Target area size (along x, along y) (m).
pub const TARGET_SIZE: [f64; 2] = [0.2, 0.2];

/// Whether a point (x, y) lies on the sheet.
pub fn on_sheet(x: f64, y: f64) -> bool {
    (x - SHEET_CENTER[0]).abs() <= SHEET_SIZE[0] / 2.0
        && (y - SHEET_CENTER[1]).abs() <= SHEET_SIZE[1] / 2.0
}

/// Whether a point (x, y) lies in the target area.
pub fn in_target(x: f64, y: f64) -> bool {
    (x - TARGET_CENTER[0]).abs() <= TARGET_SIZE[0] / 2.0
        && (y - TARGET_CENTER[1]).abs() <= TARGET_SIZE[1] / 2.0
}

/// Height of the workspace box above the table top (m): well above anything the arm reaches.
pub const WORKSPACE_HEIGHT: f64 = 1.0;

/// The box the TCP must stay in while the arm moves (world frame, m), per scene. Its floor
/// (`min[2]`) is where the finger pads of a TCP pointing down meet the highest surface below
/// them ([`panda::TCP_BEYOND_PADS`] under it): drawing on the sheet — the pen tip pressing into
/// the paper — stays above it, going through the table does not. `x` and `y` span the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// Lower corner (x, y, z); `min[2]` is the floor.
    pub min: [f64; 3],
    /// Upper corner (x, y, z).
    pub max: [f64; 3],
}

/// Axis names of [`Workspace`] coordinates.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// One coordinate of a point outside a [`Workspace`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutsideWorkspace {
    /// Axis (0 = x, 1 = y, 2 = z; names in [`AXES`]).
    pub axis: usize,
    /// The point's coordinate (m).
    pub value: f64,
    /// The bound it crosses (m).
    pub bound: f64,
    /// Whether that bound is the lower one (for z: the floor).
    pub below: bool,
}

impl Workspace {
    /// The floor: the lowest TCP height allowed (m).
    pub fn floor_z(&self) -> f64 {
        self.min[2]
    }

    /// Whether the box is usable: finite corners with `min < max` on every axis.
    pub fn is_valid(&self) -> bool {
        (0..3).all(|k| {
            self.min[k].is_finite() && self.max[k].is_finite() && self.min[k] < self.max[k]
        })
    }

    /// How far `p` lies outside the box (m): the largest distance of a coordinate beyond its
    /// bound, 0 inside, infinite for a NaN coordinate. No allocation.
    pub fn distance_outside(&self, p: [f64; 3]) -> f64 {
        let mut d: f64 = 0.0;
        for ((v, lo), hi) in p.iter().zip(&self.min).zip(&self.max) {
            if v.is_nan() {
                return f64::INFINITY;
            }
            d = d.max(lo - v).max(v - hi);
        }
        d
    }

    /// The first coordinate of `p` outside the box (the floor first), if any; a NaN
    /// coordinate counts as outside. No allocation.
    pub fn outside(&self, p: [f64; 3]) -> Option<OutsideWorkspace> {
        for axis in [2, 0, 1] {
            let v = p[axis];
            // NaN fails both comparisons: outside, below.
            if v.is_nan() || v < self.min[axis] {
                return Some(OutsideWorkspace {
                    axis,
                    value: v,
                    bound: self.min[axis],
                    below: true,
                });
            }
            if v > self.max[axis] {
                return Some(OutsideWorkspace {
                    axis,
                    value: v,
                    bound: self.max[axis],
                    below: false,
                });
            }
        }
        None
    }
}

/// "below the workspace floor (z = −1.8 mm)" and the like, for a coordinate outside the box.
pub fn outside_workspace_phrase(axis: usize, bound_m: f64, below: bool) -> String {
    let name = AXES.get(axis).copied().unwrap_or("?");
    let side = match (axis, below) {
        (2, true) => "below the workspace floor",
        (2, false) => "above the workspace ceiling",
        (_, true) => "beyond the workspace's lower bound",
        (_, false) => "beyond the workspace's upper bound",
    };
    format!("{side} ({name} = {:.1} mm)", bound_m * 1e3)
}

/// The table's box: the table's extent, from where the pads meet the table top up to
/// [`WORKSPACE_HEIGHT`]. The workspace of `scene_place.xml` and of scenes of one's own.
pub const TABLE_WORKSPACE: Workspace = Workspace {
    min: [
        TABLE_X_MIN,
        -TABLE_SIZE_Y / 2.0,
        TABLE_TOP_Z - panda::TCP_BEYOND_PADS,
    ],
    max: [
        TABLE_X_MIN + TABLE_SIZE_X,
        TABLE_SIZE_Y / 2.0,
        TABLE_TOP_Z + WORKSPACE_HEIGHT,
    ],
};

/// The digits scene's box: the table's, with its floor where the pads meet the sheet, the
/// highest surface (conservative by the sheet's thickness off the sheet).
pub const DIGITS_WORKSPACE: Workspace = Workspace {
    min: [
        TABLE_WORKSPACE.min[0],
        TABLE_WORKSPACE.min[1],
        SHEET_TOP_Z - panda::TCP_BEYOND_PADS,
    ],
    max: TABLE_WORKSPACE.max,
};

/// The workspace of a scene given as `mimicd --scene` takes it: [`DIGITS_WORKSPACE`] for
/// `digits`, [`TABLE_WORKSPACE`] for anything else (every scene of ours stands on the table).
pub fn workspace_of(scene: &str) -> Workspace {
    match scene {
        "digits" => DIGITS_WORKSPACE,
        _ => TABLE_WORKSPACE,
    }
}
