//! Scene geometry shared by the scene files (`models/scene_*.xml`), the learning side and the
//! demos. World frame: z = 0 is the table top; the Panda's `link0` stands at the origin facing +x.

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
