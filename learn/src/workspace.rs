//! Fitting demonstrations into the robot workspace (METHOD.md §3, eqs 3–4).
//!
//! - Draw mode: `s = min_r Δr_workspace / Δr_trajectory` over all demos (z uses the box height
//!   above the clearance); if `s < 1`, every point moves to `s (x − x_0) + x_0` about its own demo's
//!   start `x_0`. Then one translation for all demos centres their x–y bounding box in the box and
//!   puts their lowest point `z_clearance` above the box floor (for drawing: the sheet surface plus
//!   a fraction of a millimetre, so the pen touches the paper).
//!   Eq. 4 scales each demo about its own start, so the spread *between* demos is not scaled; if
//!   their union still does not fit, a second uniform scale about the union's centre
//!   (`spread_scale`, **ours**) makes it fit, so every point ends inside the box.
//! - Place mode: each demo's start is subtracted (objects sit anywhere; the skill is shifted to the
//!   object at run time), then the same scaling about the (now zero) start; no translation.
//! - None: points are left as they are.

use glam::DVec3;
pub use mimic_promp::skill::PlacementMode;
use serde::{Deserialize, Serialize};

use crate::error::InvalidOption;

/// Axis-aligned box in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Workspace {
    /// Lower corner (x0, y0, z0).
    pub min: DVec3,
    /// Upper corner (x1, y1, z1).
    pub max: DVec3,
}

impl Workspace {
    /// The default drawing workspace: reachable with the tool pointing straight down over the
    /// sheet centred at (0.5, 0, 0): x ∈ [0.40, 0.60], y ∈ [−0.12, 0.12], z ∈ [0, 0.10].
    pub const DRAW: Workspace = Workspace {
        min: DVec3::new(0.40, -0.12, 0.0),
        max: DVec3::new(0.60, 0.12, 0.10),
    };

    /// The default placing workspace: from the table centre to the target area on the right
    /// (0.5, −0.3) with room to lift: x ∈ [0.25, 0.75], y ∈ [−0.5, 0.2], z ∈ [0, 0.35]. In place
    /// mode the box only bounds the size of the start-relative motion (eq. 3).
    pub const PLACE: Workspace = Workspace {
        min: DVec3::new(0.25, -0.5, 0.0),
        max: DVec3::new(0.75, 0.2, 0.35),
    };

    /// The default box of a placement mode: [`Workspace::PLACE`] for place mode, else
    /// [`Workspace::DRAW`].
    pub fn default_for(mode: PlacementMode) -> Workspace {
        match mode {
            PlacementMode::Place => Workspace::PLACE,
            PlacementMode::Draw | PlacementMode::None => Workspace::DRAW,
        }
    }

    /// From `[x0, x1, y0, y1, z0, z1]`; each lower bound must be below its upper bound.
    pub fn from_array(a: [f64; 6]) -> Result<Workspace, String> {
        if a.iter().any(|v| !v.is_finite()) {
            return Err(format!("{a:?}: every bound must be finite"));
        }
        for (axis, i) in [("x", 0), ("y", 2), ("z", 4)] {
            if a[i] >= a[i + 1] {
                return Err(format!(
                    "{axis}: lower bound {} not below upper bound {}",
                    a[i],
                    a[i + 1]
                ));
            }
        }
        Ok(Workspace {
            min: DVec3::new(a[0], a[2], a[4]),
            max: DVec3::new(a[1], a[3], a[5]),
        })
    }

    /// As `[x0, x1, y0, y1, z0, z1]`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.min.x, self.max.x, self.min.y, self.max.y, self.min.z, self.max.z,
        ]
    }

    /// Whether `p` lies inside (with a tolerance `tol` in metres).
    pub fn contains(&self, p: DVec3, tol: f64) -> bool {
        p.cmpge(self.min - DVec3::splat(tol)).all() && p.cmple(self.max + DVec3::splat(tol)).all()
    }
}

/// Options of [`fit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlaceOptions {
    /// Placement mode.
    pub mode: PlacementMode,
    /// Target box.
    pub workspace: Workspace,
    /// Height of the lowest point above `workspace.min.z` in draw mode (metres). Default 0.7 mm:
    /// the sheet's top (0.2 mm) plus 0.5 mm so the pen tip touches without pressing through.
    pub z_clearance: f64,
}

impl PlaceOptions {
    /// Checks the options, naming the first bad field: a workspace box with each lower bound
    /// below its upper bound, and (in draw mode) a clearance ≥ 0 below the box's height.
    pub fn validate(&self) -> Result<(), InvalidOption> {
        Workspace::from_array(self.workspace.to_array())
            .map_err(|m| InvalidOption::new("workspace", m))?;
        let height = self.workspace.max.z - self.workspace.min.z;
        if !(self.z_clearance.is_finite() && self.z_clearance >= 0.0 && self.z_clearance < height) {
            return Err(InvalidOption::new(
                "z_clearance",
                format!(
                    "{} m must be ≥ 0 and below the workspace height {height} m",
                    self.z_clearance
                ),
            ));
        }
        Ok(())
    }
}

impl Default for PlaceOptions {
    fn default() -> Self {
        PlaceOptions {
            mode: PlacementMode::Draw,
            workspace: Workspace::DRAW,
            z_clearance: 0.0007,
        }
    }
}

/// What [`fit`] did, so any other point set (e.g. ground truth) can be mapped the same way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Applied {
    /// Mode used.
    pub mode: PlacementMode,
    /// Workspace used (draw and place).
    pub workspace: Option<Workspace>,
    /// Scale s (1 when the demos fit).
    pub scale: f64,
    /// Second scale (≤ 1) about `spread_centre` when the demos' union still does not fit.
    pub spread_scale: f64,
    /// Centre of the second scale.
    pub spread_centre: DVec3,
    /// Translation added after scaling (draw mode; zero otherwise).
    pub translation: DVec3,
    /// Each demo's original start point x_0 (the scaling centre; subtracted in place mode).
    pub starts: Vec<DVec3>,
    /// Whether starts were subtracted (place mode).
    pub start_subtracted: bool,
}

impl Applied {
    /// Maps point `p` of demo `demo` (original coordinates) as [`fit`] mapped that demo.
    pub fn map(&self, demo: usize, p: DVec3) -> DVec3 {
        let x0 = self.starts.get(demo).copied().unwrap_or(DVec3::ZERO);
        match self.mode {
            PlacementMode::None => p,
            PlacementMode::Draw => {
                let q = self.scale * (p - x0) + x0;
                self.spread_scale * (q - self.spread_centre) + self.spread_centre + self.translation
            }
            PlacementMode::Place => {
                let q = self.scale * (p - x0);
                self.spread_scale * (q - self.spread_centre) + self.spread_centre
            }
        }
    }

    /// The mean of the original start points (recorded in the skill file in place mode).
    pub fn mean_start(&self) -> DVec3 {
        if self.starts.is_empty() {
            return DVec3::ZERO;
        }
        self.starts.iter().copied().sum::<DVec3>() / self.starts.len() as f64
    }
}

/// Places `demos` (positions per demo, modified in place) and returns what was applied.
/// Empty demos are ignored. Errors only for non-finite input or a clearance taller than the box.
pub fn fit(demos: &mut [Vec<DVec3>], opts: &PlaceOptions) -> Result<Applied, String> {
    let starts: Vec<DVec3> = demos
        .iter()
        .map(|d| d.first().copied().unwrap_or(DVec3::ZERO))
        .collect();
    if demos.iter().flatten().any(|p| !p.is_finite()) {
        return Err("a position is not finite".into());
    }
    let ws = opts.workspace;
    let mut applied = Applied {
        mode: opts.mode,
        workspace: (opts.mode != PlacementMode::None).then_some(ws),
        scale: 1.0,
        spread_scale: 1.0,
        spread_centre: DVec3::ZERO,
        translation: DVec3::ZERO,
        starts,
        start_subtracted: opts.mode == PlacementMode::Place,
    };
    if opts.mode == PlacementMode::None {
        return Ok(applied);
    }
    opts.validate().map_err(|e| e.to_string())?;
    if opts.mode == PlacementMode::Place {
        for (d, x0) in demos.iter_mut().zip(&applied.starts) {
            d.iter_mut().for_each(|p| *p -= *x0);
        }
    }
    let Some((lo, hi)) = bounds(demos) else {
        return Ok(applied);
    };
    let room = DVec3::new(
        ws.max.x - ws.min.x,
        ws.max.y - ws.min.y,
        ws.max.z - ws.min.z - opts.z_clearance,
    );
    let s = scale_to_fit(hi - lo, room);
    applied.scale = s;
    if s < 1.0 {
        let origins: Vec<DVec3> = match opts.mode {
            PlacementMode::Place => vec![DVec3::ZERO; demos.len()],
            _ => applied.starts.clone(),
        };
        for (d, x0) in demos.iter_mut().zip(origins) {
            d.iter_mut().for_each(|p| *p = s * (*p - x0) + x0);
        }
    }
    if let Some((lo, hi)) = bounds(demos) {
        let s2 = scale_to_fit(hi - lo, room);
        if s2 < 1.0 {
            let c = DVec3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), lo.z);
            demos
                .iter_mut()
                .flatten()
                .for_each(|p| *p = s2 * (*p - c) + c);
            applied.spread_scale = s2;
            applied.spread_centre = c;
        }
    }
    if opts.mode == PlacementMode::Draw {
        let Some((lo, hi)) = bounds(demos) else {
            return Ok(applied);
        };
        let centre = (ws.min + ws.max) * 0.5;
        let t = DVec3::new(
            centre.x - 0.5 * (lo.x + hi.x),
            centre.y - 0.5 * (lo.y + hi.y),
            ws.min.z + opts.z_clearance - lo.z,
        );
        demos.iter_mut().flatten().for_each(|p| *p += t);
        applied.translation = t;
    }
    Ok(applied)
}

/// Eq. 3: the largest s ≤ 1 that fits `range` into `room`; flat axes (a drawing's z) put no bound.
fn scale_to_fit(range: DVec3, room: DVec3) -> f64 {
    let mut s = 1.0f64;
    for r in 0..3 {
        if range[r] > 1e-12 {
            s = s.min(room[r] / range[r]);
        }
    }
    s
}

fn bounds(demos: &[Vec<DVec3>]) -> Option<(DVec3, DVec3)> {
    let mut it = demos.iter().flatten();
    let first = *it.next()?;
    Some(it.fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))))
}
