//! The offscreen renderer against geometry computed here, independently of it: the forward
//! kinematics of the simulator, a pinhole camera built from MuJoCo's documented free-camera
//! convention, and ray–plane intersections with the table.
#![cfg(feature = "egl")]

use mimic_sim::render::{Decor, RenderSettings, Renderer, View};
use mimic_sim::{panda, scene, scene_path, Data, Model};

const W: u32 = 320;
const H: u32 = 240;

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// A pinhole camera built from a free camera's parameters (MuJoCo's convention: azimuth about
/// z from +x, elevation negative looking down, world z up), `fovy` degrees vertical.
struct Pinhole {
    pos: [f64; 3],
    fwd: [f64; 3],
    right: [f64; 3],
    down: [f64; 3],
    f: f64,
}

impl Pinhole {
    fn new(v: &View, fovy_deg: f64) -> Pinhole {
        let (az, el) = (v.azimuth_deg.to_radians(), v.elevation_deg.to_radians());
        let fwd = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let up = [-el.sin() * az.cos(), -el.sin() * az.sin(), el.cos()];
        let right = cross(fwd, up);
        let pos = [0, 1, 2].map(|k| v.lookat[k] - v.distance * fwd[k]);
        Pinhole {
            pos,
            fwd,
            right,
            down: up.map(|c| -c),
            f: 0.5 * f64::from(H) / (0.5 * fovy_deg.to_radians()).tan(),
        }
    }

    /// Pixel (column, row) and depth along the viewing axis of a world point.
    fn project(&self, p: [f64; 3]) -> (usize, usize, f64) {
        let rel = [0, 1, 2].map(|k| p[k] - self.pos[k]);
        let z = dot(rel, self.fwd);
        let u = self.f * dot(rel, self.right) / z + 0.5 * f64::from(W);
        let v = self.f * dot(rel, self.down) / z + 0.5 * f64::from(H);
        (u.floor() as usize, v.floor() as usize, z)
    }

    /// Depth along the viewing axis where the ray through pixel centre (col, row) meets the
    /// plane z = `plane_z`.
    fn depth_on_plane(&self, col: usize, row: usize, plane_z: f64) -> f64 {
        let x = (col as f64 + 0.5 - 0.5 * f64::from(W)) / self.f;
        let y = (row as f64 + 0.5 - 0.5 * f64::from(H)) / self.f;
        let dir = [0, 1, 2].map(|k| self.fwd[k] + x * self.right[k] + y * self.down[k]);
        // `dir` has a unit component along the axis, so the ray parameter is the depth.
        (plane_z - self.pos[2]) / dir[2]
    }
}

fn home_scene(name: &str) -> (Model, Data) {
    let m = Model::from_xml(scene_path(name).unwrap()).unwrap();
    let mut d = Data::new(&m).unwrap();
    d.reset_keyframe(&m, panda::HOME_KEY).unwrap();
    mimic_sim::forward(&m, &mut d).unwrap();
    (m, d)
}

/// The tests' own camera (the table fills the lower image, the arm stands in its middle), so
/// a change of the default view leaves them as they are.
const TEST_VIEW: View = View {
    lookat: [0.35, 0.0, 0.25],
    distance: 1.7,
    azimuth_deg: 150.0,
    elevation_deg: -25.0,
};

fn renderer(m: &Model) -> Renderer {
    let mut r = Renderer::new(
        m,
        RenderSettings {
            width: W,
            height: H,
            ..RenderSettings::default()
        },
    )
    .unwrap();
    r.set_view(TEST_VIEW);
    r
}

/// Half-diagonal of the `hand_body` box (half-sizes 0.03, 0.1, 0.026 m in panda_robot.xml).
const HAND_HALF_DIAGONAL: f64 = 0.107;

const FOVY_DEG: f64 = 45.0; // MuJoCo's default `visual/global/fovy`, which the scenes keep

#[test]
fn the_arm_is_where_forward_kinematics_projects_it_and_the_table_at_its_distance() {
    let (m, mut d) = home_scene("digits");
    let mut r = renderer(&m);
    r.render(&m, &mut d, &[], None).unwrap();
    let cam = Pinhole::new(&r.view(), FOVY_DEG);
    let depth = r.depth_m();
    let at = |c: usize, row: usize| f64::from(depth[W as usize * row + c]);

    // The hand: its box's centre projects onto pixels of the hand, at most the box's
    // half-diagonal nearer than the centre, and well in front of the table behind it.
    let g = m.geom("hand_body").unwrap();
    let centre = d.geom_pos(g);
    let (c, row, z) = cam.project([centre.x, centre.y, centre.z]);
    assert!(
        c < W as usize && row < H as usize,
        "hand off screen at {c},{row}"
    );
    let seen = at(c, row);
    assert!(
        (z - HAND_HALF_DIAGONAL..=z + 0.005).contains(&seen),
        "depth at the hand's pixel ({c},{row}) is {seen:.3} m, the hand centre is at {z:.3} m"
    );
    assert!(cam.depth_on_plane(c, row, 0.0) > z + 0.2);

    // The TCP between the fingertips: some pixel within 6 px shows the fingers at its depth.
    let (tcp, _) = panda::Arm::new(&m).unwrap().tcp_pose(&d);
    let (c, row, z) = cam.project([tcp.x, tcp.y, tcp.z]);
    let nearest = (row.saturating_sub(6)..row + 6)
        .flat_map(|rr| (c.saturating_sub(6)..c + 6).map(move |cc| (cc, rr)))
        .map(|(cc, rr)| (at(cc, rr) - z).abs())
        .fold(f64::INFINITY, f64::min);
    assert!(
        nearest < 0.02,
        "no finger pixel near the TCP's projection ({nearest:.3} m off)"
    );

    // A table pixel left of the arm (the robot's +y side, off the sheet): depth is the
    // distance to the table top along the viewing axis; this also pins the row order (the
    // table fills the lower half of the image, the depth grows towards the top).
    let (c, row) = (W as usize / 8, H as usize * 7 / 8);
    let expected = cam.depth_on_plane(c, row, scene::TABLE_TOP_Z);
    let seen = at(c, row);
    assert!(
        (seen - expected).abs() < 0.005,
        "table pixel ({c},{row}): depth {seen:.4} m, expected {expected:.4} m"
    );
    let higher = cam.depth_on_plane(c, H as usize * 5 / 8, scene::TABLE_TOP_Z);
    assert!((at(c, H as usize * 5 / 8) - higher).abs() < 0.005 && higher > expected);

    // Lit, not black: the table is the scene's wood colour, brighter in red than in blue.
    let px = &r.rgb()[3 * (W as usize * row + c)..][..3];
    assert!(px[0] > 60 && px[0] > px[2], "table pixel colour {px:?}");
}

#[test]
fn decor_appears_at_its_projection_in_its_colour() {
    let (m, mut d) = home_scene("digits");
    let mut r = renderer(&m);
    let centre = [0.5, 0.25, 0.05];
    let sphere = Decor::Sphere {
        center: centre,
        radius_m: 0.02,
        rgba: [0.0, 1.0, 0.0, 1.0],
    };
    r.render(&m, &mut d, &[sphere], None).unwrap();
    let cam = Pinhole::new(&r.view(), FOVY_DEG);
    let (c, row, z) = cam.project(centre);
    let i = W as usize * row + c;
    let px = &r.rgb()[3 * i..3 * i + 3];
    assert!(
        px[1] > 120 && px[0] < 80 && px[2] < 80,
        "sphere pixel {px:?}"
    );
    let seen = f64::from(r.depth_m()[i]);
    assert!(
        (seen - (z - 0.02)).abs() < 0.004,
        "sphere depth {seen} vs {}",
        z - 0.02
    );

    // Without the decor the same pixel shows the table, not green.
    r.render(&m, &mut d, &[], None).unwrap();
    let px = &r.rgb()[3 * i..3 * i + 3];
    assert!(
        !(px[1] > 120 && px[0] < 80),
        "pixel {px:?} is green without the sphere"
    );
}

#[test]
fn a_moved_arm_moves_in_the_image() {
    let (m, mut d) = home_scene("digits");
    let mut r = renderer(&m);
    let arm = panda::Arm::new(&m).unwrap();
    let cam = Pinhole::new(&r.view(), FOVY_DEG);
    let hand = m.geom("hand_body").unwrap();
    let before = d.geom_pos(hand);
    let mut q = arm.q(&d);
    q[0] += 0.6; // swing the arm about its base
    arm.set_q(&mut d, &q);
    r.render(&m, &mut d, &[], None).unwrap();
    let after = d.geom_pos(hand);
    assert!((after - before).norm() > 0.1);
    let (c, row, z) = cam.project([after.x, after.y, after.z]);
    let seen = f64::from(r.depth_m()[W as usize * row + c]);
    assert!(
        (z - HAND_HALF_DIAGONAL..=z + 0.005).contains(&seen),
        "{seen} vs {z}"
    );
    let (c, row, z_old) = cam.project([before.x, before.y, before.z]);
    let seen = f64::from(r.depth_m()[W as usize * row + c]);
    assert!(
        seen > z_old + 0.1,
        "the hand's old place still shows something at {seen} m"
    );
}

#[test]
fn bad_sizes_are_refused_by_name() {
    let (m, _) = home_scene("digits");
    let e = Renderer::new(
        &m,
        RenderSettings {
            width: 0,
            height: 10,
            ..RenderSettings::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("0×10"), "{e}");
}

/// A path's pixel is its colour where nothing is in front of it (green dominant).
fn is_green(px: &[u8]) -> bool {
    px[1] > 150 && px[0] < 90 && px[2] < 90
}

#[test]
fn a_path_is_drawn_at_its_projection_and_hidden_behind_the_arm() {
    let (m, mut d) = home_scene("digits");
    let mut r = renderer(&m);
    let cam = Pinhole::new(&r.view(), FOVY_DEG);
    // The renderer's projection is the pinhole built here.
    let camera = r.camera();
    for p in [[0.5, 0.2, 0.0], [0.1, -0.3, 0.4], [0.7, 0.0, 0.02]] {
        let [u, v, z] = camera.project(p).unwrap();
        let (c, row, zp) = cam.project(p);
        assert_eq!((u.floor() as usize, v.floor() as usize), (c, row), "{p:?}");
        assert!((z - zp).abs() < 1e-9);
    }

    // Through the hand's centre, 0.3 m behind it as the camera sees it, and sideways along the
    // image rows: hidden where the hand is in front, drawn beside it.
    let hand = d.geom_pos(m.geom("hand_body").unwrap());
    let hand = [hand.x, hand.y, hand.z];
    let pose = r.view().pose();
    let right = cross(pose.forward, pose.up);
    let ray = [0, 1, 2].map(|k| hand[k] - pose.position[k]);
    let ray_len = dot(ray, ray).sqrt();
    let behind = [0, 1, 2].map(|k| hand[k] + 0.3 * ray[k] / ray_len);
    let path: Vec<[f64; 3]> = (-20..=20)
        .map(|i| {
            let s = 0.4 * f64::from(i) / 20.0;
            [0, 1, 2].map(|k| behind[k] + s * right[k])
        })
        .collect();
    let decor = [Decor::Path {
        points: &path,
        width_px: 4.0,
        rgba: [0.0, 1.0, 0.0, 1.0],
    }];
    r.render(&m, &mut d, &decor, None).unwrap();
    let rgb = r.rgb().to_vec();
    let depth = r.depth_m().to_vec();
    let px = |(c, row): (usize, usize)| &rgb[3 * (W as usize * row + c)..][..3];

    let (c, row, _) = cam.project(hand);
    assert!(
        !is_green(px((c, row))),
        "the path shows through the hand at ({c},{row}): {:?}",
        px((c, row))
    );
    // Beside the arm, where the depth buffer shows something behind the path, it is drawn.
    let mut drawn = 0;
    let mut open = 0;
    for p in &path {
        let (c, row, z) = cam.project(*p);
        if c >= W as usize || row >= H as usize {
            continue;
        }
        // Compare against the scene without the path: the depth of this frame is the scene's.
        if f64::from(depth[W as usize * row + c]) > z + 0.05 {
            open += 1;
            drawn += usize::from(is_green(px((c, row))));
        }
    }
    assert!(open >= 10, "only {open} unoccluded points");
    assert_eq!(
        drawn, open,
        "{drawn} of {open} unoccluded path points drawn"
    );

    // Without the path no pixel on it is green.
    r.render(&m, &mut d, &[], None).unwrap();
    let rgb = r.rgb();
    let green = path
        .iter()
        .map(|p| cam.project(*p))
        .filter(|&(c, row, _)| c < W as usize && row < H as usize)
        .filter(|&(c, row, _)| is_green(&rgb[3 * (W as usize * row + c)..][..3]))
        .count();
    assert_eq!(green, 0);
}
