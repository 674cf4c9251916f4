//! The messages of a mimic recording as serde types of Foxglove's JSON schemas (`schemas/`).
//! Field names and nesting are the schemas'; arrays a message does not use are still written
//! (empty), as Foxglove's JSON decoder requires.

use nalgebra::{UnitQuaternion, Vector3 as NVector3};
use serde::{Deserialize, Serialize};

use crate::NANOS_PER_SECOND;

/// `time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Timestamp {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds within the second, 0..1e9.
    pub nsec: u32,
}

impl Timestamp {
    /// The time `ns` nanoseconds after zero.
    pub fn from_nanos(ns: u64) -> Timestamp {
        Timestamp {
            sec: (ns / NANOS_PER_SECOND) as u32,
            nsec: (ns % NANOS_PER_SECOND) as u32,
        }
    }

    /// Nanoseconds after zero.
    pub fn nanos(self) -> u64 {
        u64::from(self.sec) * NANOS_PER_SECOND + u64::from(self.nsec)
    }
}

/// `foxglove.Vector3` (also used for `foxglove.Point3`, which has the same fields).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<&NVector3<f64>> for Vector3 {
    fn from(v: &NVector3<f64>) -> Self {
        Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<[f64; 3]> for Vector3 {
    fn from(v: [f64; 3]) -> Self {
        Vector3 {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

/// `foxglove.Quaternion` (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// The identity rotation.
    pub const IDENTITY: Quaternion = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
}

impl From<&UnitQuaternion<f64>> for Quaternion {
    fn from(q: &UnitQuaternion<f64>) -> Self {
        Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

impl Pose {
    /// A pose from a position and a rotation.
    pub fn new(p: &NVector3<f64>, q: &UnitQuaternion<f64>) -> Pose {
        Pose {
            position: p.into(),
            orientation: q.into(),
        }
    }

    /// The identity pose.
    pub const IDENTITY: Pose = Pose {
        position: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        orientation: Quaternion::IDENTITY,
    };
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    /// Time of the pose.
    pub timestamp: Timestamp,
    /// Frame the pose is given in.
    pub frame_id: String,
    /// The pose.
    pub pose: Pose,
}

/// `foxglove.FrameTransform`: the pose of `child_frame_id` in `parent_frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// Time of the transform.
    pub timestamp: Timestamp,
    /// Parent frame.
    pub parent_frame_id: String,
    /// Child frame.
    pub child_frame_id: String,
    /// Child origin in the parent frame.
    pub translation: Vector3,
    /// Child orientation in the parent frame.
    pub rotation: Quaternion,
}

/// `foxglove.FrameTransforms`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransforms {
    /// The transforms.
    pub transforms: Vec<FrameTransform>,
}

/// `foxglove.JointState`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Joint name.
    pub name: String,
    /// Position (rad).
    pub position: f64,
    /// Velocity (rad/s).
    pub velocity: f64,
}

/// `foxglove.JointStates`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointStates {
    /// Time of the states.
    pub timestamp: Timestamp,
    /// One per joint.
    pub joints: Vec<JointState>,
}

/// `foxglove.LogLevel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    /// Informational.
    Info = 2,
    /// A warning.
    Warning = 3,
    /// An error.
    Error = 4,
}

/// `foxglove.Log`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Log {
    /// Time of the event.
    pub timestamp: Timestamp,
    /// `foxglove.LogLevel` value.
    pub level: u8,
    /// The text.
    pub message: String,
    /// Who logged it.
    pub name: String,
    /// Source file (empty: none).
    pub file: String,
    /// Source line (0: none).
    pub line: u32,
}

impl Log {
    /// A log line of `name` at `level`, with no source location.
    pub fn new(timestamp: Timestamp, level: LogLevel, name: &str, message: String) -> Log {
        Log {
            timestamp,
            level: level as u8,
            message,
            name: name.to_string(),
            file: String::new(),
            line: 0,
        }
    }
}

/// The per-tick values of `mimic.Telemetry` (`schemas/Telemetry.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Simulated time of the tick.
    pub timestamp: Timestamp,
    /// Tick number since the daemon started.
    pub tick: u64,
    /// Current or last run.
    pub run_id: u64,
    /// Executor state name.
    pub state: String,
    /// Phase in [0, 1].
    pub phase: f64,
    /// Commanded–actual TCP distance (m).
    pub tracking_error_m: f64,
    /// IK position residual (m).
    pub ik_residual_pos_m: f64,
    /// IK orientation residual (rad).
    pub ik_residual_rot_rad: f64,
    /// Gripper opening (m).
    pub gripper_width_m: f64,
    /// Wake-up lateness (ns).
    pub wakeup_lateness_ns: i64,
    /// Compute time of the previous tick (ns).
    pub compute_ns: u64,
    /// Samples the daemon dropped so far.
    pub dropped: u64,
    /// Position of the scene's manipulated object.
    pub object_position: Vector3,
}

/// `foxglove.Color`, components in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity.
    pub a: f64,
}

/// `foxglove.Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nsec: u32,
}

/// `foxglove.SpherePrimitive`: an ellipsoid of diameters `size` along the axes of `pose`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpherePrimitive {
    /// Centre and axes.
    pub pose: Pose,
    /// Diameters along x, y, z.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// `foxglove.LineType` of a line strip.
pub const LINE_STRIP: u8 = 0;

/// `foxglove.LinePrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinePrimitive {
    /// `foxglove.LineType` ([`LINE_STRIP`]).
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of the points.
    pub pose: Pose,
    /// Width (m, or pixels when `scale_invariant`).
    pub thickness: f64,
    /// Whether `thickness` is in pixels.
    pub scale_invariant: bool,
    /// The points.
    pub points: Vec<Vector3>,
    /// Colour of the whole line.
    pub color: Color,
    /// Per-point colours (empty: `color`).
    pub colors: Vec<Color>,
    /// Point order (empty: in order).
    pub indices: Vec<u32>,
}

/// `foxglove.KeyValuePair`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValuePair {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `foxglove.SceneEntity`. Only lines and spheres are drawn by mimic; the other primitive
/// arrays are written empty (Foxglove's JSON decoder needs every array).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntity {
    /// Time of the entity.
    pub timestamp: Timestamp,
    /// Frame of its primitives.
    pub frame_id: String,
    /// Identifier (a later entity of the same id replaces it).
    pub id: String,
    /// How long it is shown (zero: until replaced).
    pub lifetime: Duration,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Key–value pairs shown with it.
    pub metadata: Vec<KeyValuePair>,
    /// Not used (empty).
    pub arrows: Vec<serde_json::Value>,
    /// Not used (empty).
    pub cubes: Vec<serde_json::Value>,
    /// Spheres (the band's ellipsoids).
    pub spheres: Vec<SpherePrimitive>,
    /// Not used (empty).
    pub cylinders: Vec<serde_json::Value>,
    /// Lines (the mean path).
    pub lines: Vec<LinePrimitive>,
    /// Not used (empty).
    pub triangles: Vec<serde_json::Value>,
    /// Not used (empty).
    pub texts: Vec<serde_json::Value>,
    /// Not used (empty).
    pub models: Vec<serde_json::Value>,
}

impl SceneEntity {
    /// An entity with no primitives yet.
    pub fn new(timestamp: Timestamp, frame_id: &str, id: &str) -> SceneEntity {
        SceneEntity {
            timestamp,
            frame_id: frame_id.to_string(),
            id: id.to_string(),
            lifetime: Duration::default(),
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// `foxglove.SceneUpdate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneUpdate {
    /// Not used (empty).
    pub deletions: Vec<serde_json::Value>,
    /// Entities added or replaced.
    pub entities: Vec<SceneEntity>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names a schema lists as `required` at its top level and for the items of `array`.
    fn required(schema: &serde_json::Value) -> Vec<String> {
        schema["required"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|v| v.as_str().unwrap_or("").to_string())
                    .collect()
            })
            .unwrap_or_default()
    }

    fn keys(v: &serde_json::Value) -> Vec<String> {
        v.as_object()
            .map(|o| o.keys().cloned().collect())
            .unwrap_or_default()
    }

    #[test]
    fn messages_carry_every_field_their_schema_requires() {
        use crate::Channel;
        let t = Timestamp::from_nanos(1_500_000_000);
        assert_eq!((t.sec, t.nsec), (1, 500_000_000));
        let scene = SceneUpdate {
            deletions: vec![],
            entities: vec![SceneEntity::new(t, "world", "x")],
        };
        let schema: serde_json::Value =
            serde_json::from_str(Channel::Target.schema()).expect("schema");
        let msg = serde_json::to_value(&scene).expect("json");
        for r in required(&schema) {
            assert!(keys(&msg).contains(&r), "SceneUpdate lacks {r}");
        }
        let entity_schema = &schema["properties"]["entities"]["items"];
        for r in required(entity_schema) {
            assert!(
                keys(&msg["entities"][0]).contains(&r),
                "SceneEntity lacks {r}"
            );
        }
        let log =
            serde_json::to_value(Log::new(t, LogLevel::Info, "mimicd", "hi".into())).expect("json");
        let log_schema: serde_json::Value =
            serde_json::from_str(Channel::Events.schema()).expect("schema");
        for r in required(&log_schema) {
            assert!(keys(&log).contains(&r), "Log lacks {r}");
        }
    }
}
