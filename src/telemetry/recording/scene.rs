//! The corridor as a 3D scene (`/agvd/scene`, `foxglove.SceneUpdate`, the Foxglove well-known schema):
//! its two walls in the `corridor` frame (see [`super::ticks`]) and the robot's body in the `robot`
//! and `robot_estimate` frames, which `/tf` moves, so that Foxglove's 3D panel shows the robot driving
//! between the walls. Fields agvd never sets are left out of the descriptors.

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};

use super::foxglove::{
    Color, Quaternion, TS, TS_FILE, Vector3, color, foxglove_file, quaternion, vector3,
};
use super::schema::{Schema, Timestamp, field, set, timestamp_file};
use super::ticks::{CORRIDOR_FRAME, ESTIMATE_FRAME, ROBOT_FRAME};
use crate::clock::Time;

/// `foxglove.Pose`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Pose {
    /// Position.
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3>,
    /// Orientation.
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<Quaternion>,
}

/// `foxglove.CubePrimitive`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct CubePrimitive {
    /// Centre and orientation.
    #[prost(message, optional, tag = "1")]
    pub pose: Option<Pose>,
    /// Size along each axis, m.
    #[prost(message, optional, tag = "2")]
    pub size: Option<Vector3>,
    /// Colour.
    #[prost(message, optional, tag = "3")]
    pub color: Option<Color>,
}

/// `foxglove.SceneEntity` (cubes only).
#[derive(Clone, PartialEq, Message)]
pub struct SceneEntity {
    /// Time of the entity.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Its frame.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// Its id (a later entity of the same id replaces it).
    #[prost(string, tag = "3")]
    pub id: String,
    /// Whether it moves with its frame.
    #[prost(bool, tag = "5")]
    pub frame_locked: bool,
    /// Its cubes.
    #[prost(message, repeated, tag = "8")]
    pub cubes: Vec<CubePrimitive>,
}

/// `foxglove.SceneUpdate` (entities only).
#[derive(Clone, PartialEq, Message)]
pub struct SceneUpdate {
    /// Entities to add or replace.
    #[prost(message, repeated, tag = "2")]
    pub entities: Vec<SceneEntity>,
}

/// The Pioneer 2-DX's body, m (length, width, height).
const BODY_M: (f64, f64, f64) = (0.44, 0.38, 0.22);

/// Wall thickness and height drawn, m.
const WALL_M: (f64, f64) = (0.05, 1.0);

fn v(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

fn cube(x: f64, y: f64, z: f64, size: (f64, f64, f64), rgba: [f64; 4]) -> CubePrimitive {
    CubePrimitive {
        pose: Some(Pose {
            position: v(x, y, z),
            orientation: Some(Quaternion::yaw(0.0)),
        }),
        size: v(size.0, size.1, size.2),
        color: Some(Color {
            r: rgba[0],
            g: rgba[1],
            b: rgba[2],
            a: rgba[3],
        }),
    }
}

/// The corridor (`length_m` along x from 0, `width_m` wide about y = 0) and the robot's body in its
/// true and estimated frames, stamped `at`.
pub fn corridor(at: Time, length_m: f64, width_m: f64) -> SceneUpdate {
    let ts = Some(Timestamp::from_nanos(at.as_nanos()));
    let (t, h) = WALL_M;
    let grey = [0.6, 0.6, 0.65, 0.6];
    let wall = |side: f64| {
        cube(
            length_m / 2.0,
            side * (width_m + t) / 2.0,
            h / 2.0,
            (length_m, t, h),
            grey,
        )
    };
    let body = |frame: &str, rgba| SceneEntity {
        timestamp: ts,
        frame_id: frame.to_string(),
        id: format!("body:{frame}"),
        frame_locked: true,
        cubes: vec![cube(0.0, 0.0, BODY_M.2 / 2.0, BODY_M, rgba)],
    };
    SceneUpdate {
        entities: vec![
            SceneEntity {
                timestamp: ts,
                frame_id: CORRIDOR_FRAME.to_string(),
                id: "walls".to_string(),
                frame_locked: false,
                cubes: vec![wall(1.0), wall(-1.0)],
            },
            body(ROBOT_FRAME, [0.9, 0.3, 0.1, 1.0]),
            body(ESTIMATE_FRAME, [0.1, 0.5, 0.9, 0.5]),
        ],
    }
}

/// The schema of `foxglove.SceneUpdate` (with the entity, cube, pose and their parts).
pub fn scene_update() -> Schema {
    use Label::{Optional as O, Repeated as R};
    let m = |n: &str, i, ty: &str, l| field(n, i, Type::Message, l, Some(ty));
    let pose = foxglove_file(
        "Pose",
        vec![
            m("position", 1, ".foxglove.Vector3", O),
            m("orientation", 2, ".foxglove.Quaternion", O),
        ],
        &["foxglove/Vector3.proto", "foxglove/Quaternion.proto"],
    );
    let cube = foxglove_file(
        "CubePrimitive",
        vec![
            m("pose", 1, ".foxglove.Pose", O),
            m("size", 2, ".foxglove.Vector3", O),
            m("color", 3, ".foxglove.Color", O),
        ],
        &[
            "foxglove/Pose.proto",
            "foxglove/Vector3.proto",
            "foxglove/Color.proto",
        ],
    );
    let entity = foxglove_file(
        "SceneEntity",
        vec![
            m("timestamp", 1, TS, O),
            field("frame_id", 2, Type::String, O, None),
            field("id", 3, Type::String, O, None),
            field("frame_locked", 5, Type::Bool, O, None),
            m("cubes", 8, ".foxglove.CubePrimitive", R),
        ],
        &[TS_FILE, "foxglove/CubePrimitive.proto"],
    );
    let update = foxglove_file(
        "SceneUpdate",
        vec![m("entities", 2, ".foxglove.SceneEntity", R)],
        &["foxglove/SceneEntity.proto"],
    );
    Schema {
        name: "foxglove.SceneUpdate",
        data: set(vec![
            timestamp_file(),
            vector3(),
            quaternion(),
            color(),
            pose,
            cube,
            entity,
            update,
        ]),
    }
}
