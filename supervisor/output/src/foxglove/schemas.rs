//! The messages `swarm export --mcap` writes and their JSON Schemas: Foxglove's
//! well-known `foxglove.SceneUpdate` and `foxglove.Log`, cut down to the
//! fields swarm fills (the names as in Foxglove's published schemas,
//! `schemas/jsonschema/*.json` of foxglove-sdk), and swarm's own metrics row.
//!
//! Messages are JSON (`json` message encoding, `jsonschema` schema encoding),
//! so no protobuf toolchain is needed to write or read them. A field left out
//! of a SceneEntity (cylinders, lines, texts, …) is read as empty by
//! Foxglove's 3D panel.

use serde::Serialize;

/// The schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
pub const LOG: &str = "foxglove.Log";
pub const METRICS: &str = "swarm.Metrics";

// The schemas are assembled from literal pieces with `concat!`, so each is
// one `&'static str` and a shared piece (a time, a pose) is written once.
// Foxglove reads inline schemas; it does not follow `$ref`.
macro_rules! time {
    () => {
        r#"{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]}"#
    };
}
macro_rules! duration {
    () => {
        r#"{"type":"object","title":"duration","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]}"#
    };
}
macro_rules! vector3 {
    () => {
        r#"{"title":"foxglove.Vector3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]}"#
    };
}
macro_rules! pose {
    () => {
        concat!(
            r#"{"title":"foxglove.Pose","type":"object","properties":{"position":"#,
            vector3!(),
            r#","orientation":{"title":"foxglove.Quaternion","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]}},"required":["position","orientation"]}"#
        )
    };
}
macro_rules! color {
    () => {
        r#"{"title":"foxglove.Color","type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}},"required":["r","g","b","a"]}"#
    };
}
/// A cube or a sphere: pose, size, color.
macro_rules! solid {
    ($title:literal) => {
        concat!(
            r#"{"type":"array","items":{"title":""#,
            $title,
            r#"","type":"object","properties":{"pose":"#,
            pose!(),
            r#","size":"#,
            vector3!(),
            r#","color":"#,
            color!(),
            r#"},"required":["pose","size","color"]}}"#
        )
    };
}

/// `foxglove.SceneUpdate` with the primitives swarm draws: cubes (the
/// shape's cells), spheres (robots) and arrows (the reference).
pub const SCENE_UPDATE_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.SceneUpdate","description":"An update to the entities displayed in a 3D scene (the fields swarm writes)","type":"object","properties":{"#,
    r#""deletions":{"type":"array","items":{"title":"foxglove.SceneEntityDeletion","type":"object","properties":{"timestamp":"#,
    time!(),
    r#","type":{"title":"foxglove.SceneEntityDeletionType","oneOf":[{"title":"MATCHING_ID","const":0},{"title":"ALL","const":1}]},"id":{"type":"string"}},"required":["timestamp","type","id"]}},"#,
    r#""entities":{"type":"array","items":{"title":"foxglove.SceneEntity","type":"object","properties":{"timestamp":"#,
    time!(),
    r#","frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":"#,
    duration!(),
    r#","frame_locked":{"type":"boolean"},"arrows":{"type":"array","items":{"title":"foxglove.ArrowPrimitive","type":"object","properties":{"pose":"#,
    pose!(),
    r#","shaft_length":{"type":"number"},"shaft_diameter":{"type":"number"},"head_length":{"type":"number"},"head_diameter":{"type":"number"},"color":"#,
    color!(),
    r#"},"required":["pose","shaft_length","shaft_diameter","head_length","head_diameter","color"]}},"cubes":"#,
    solid!("foxglove.CubePrimitive"),
    r#","spheres":"#,
    solid!("foxglove.SpherePrimitive"),
    r#"},"required":["timestamp","frame_id","id","lifetime","frame_locked"]}}},"required":["deletions","entities"]}"#
);

/// `foxglove.Log`, every field but the optional lineage.
pub const LOG_SCHEMA: &str = concat!(
    r#"{"title":"foxglove.Log","description":"A log message","type":"object","properties":{"timestamp":"#,
    time!(),
    r#","level":{"title":"foxglove.LogLevel","oneOf":[{"title":"UNKNOWN","const":0},{"title":"DEBUG","const":1},{"title":"INFO","const":2},{"title":"WARNING","const":3},{"title":"ERROR","const":4},{"title":"FATAL","const":5}]},"#,
    r#""message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer","minimum":0}},"#,
    r#""required":["timestamp","level","message","name","file","line"]}"#
);

/// One row of `metrics.csv`, its columns as fields (`min_distance_m` is left
/// out where the row has none: fewer than two robots).
pub const METRICS_SCHEMA: &str = concat!(
    r#"{"title":"swarm.Metrics","description":"One metric sample of a swarm run (a row of metrics.csv)","type":"object","properties":{"#,
    r#""time_s":{"type":"number"},"robots":{"type":"integer"},"entering":{"type":"number"},"coverage":{"type":"number"},"#,
    r#""uniformity":{"type":"number"},"min_distance_m":{"type":"number"},"contacts":{"type":"integer"},"collisions":{"type":"integer"},"#,
    r#""negotiation_error_m":{"type":"number"},"mean_speed_mps":{"type":"number"}},"#,
    r#""required":["time_s","robots","entering","coverage","uniformity","contacts","collisions","negotiation_error_m","mean_speed_mps"]}"#
);

/// `time` and `duration`: whole seconds and nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_nanos(ns: u64) -> Time {
        Time { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// A turn of `angle` radians about +z.
    pub fn about_z(angle: f64) -> Quaternion {
        let (s, c) = (angle / 2.0).sin_cos();
        Quaternion { x: 0.0, y: 0.0, z: s, w: c }
    }

    /// A quadrotor's attitude, roll, pitch and yaw in the Crazyflie's
    /// convention (`swarm_core::dynamics`): `Rz(yaw) Ry(−pitch) Rx(roll)`.
    pub fn of_attitude([roll, pitch, yaw]: [f64; 3]) -> Quaternion {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (-pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        Quaternion {
            w: cy * cp * cr + sy * sp * sr,
            x: cy * cp * sr - sy * sp * cr,
            y: cy * sp * cr + sy * cp * sr,
            z: sy * cp * cr - cy * sp * sr,
        }
    }

    /// `self` then, in its own frame, `then` (the Hamilton product).
    pub fn then(self, then: Quaternion) -> Quaternion {
        let (a, b) = (self, then);
        Quaternion {
            w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
            x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
            y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
            z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
        }
    }

    /// An arrow (which points along its +x) turned to point along the
    /// thrust axis of a quadrotor at `attitude`.
    pub fn thrust_arrow(attitude: [f64; 3]) -> Quaternion {
        let (s, c) = (-std::f64::consts::FRAC_PI_4).sin_cos();
        Quaternion::of_attitude(attitude).then(Quaternion { x: 0.0, y: s, z: 0.0, w: c })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// A cube or a sphere (Foxglove's CubePrimitive and SpherePrimitive have
/// the same fields).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Solid {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Arrow {
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub id: String,
    /// Zero: shown until replaced or deleted.
    pub lifetime: Time,
    pub frame_locked: bool,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub arrows: Vec<Arrow>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub cubes: Vec<Solid>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub spheres: Vec<Solid>,
}

/// `SceneEntityDeletionType::ALL`: every entity of the topic older than the
/// deletion's timestamp.
pub const DELETE_ALL: u8 = 1;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    #[serde(rename = "type")]
    pub kind: u8,
    pub id: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneUpdate {
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

/// `LogLevel::INFO`.
pub const INFO: u8 = 2;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Log {
    pub timestamp: Time,
    pub level: u8,
    pub message: String,
    pub name: &'static str,
    pub file: &'static str,
    pub line: usize,
}

/// A row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    pub time_s: f64,
    pub robots: usize,
    pub entering: f64,
    pub coverage: f64,
    pub uniformity: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_distance_m: Option<f64>,
    pub contacts: usize,
    pub collisions: u64,
    pub negotiation_error_m: f64,
    pub mean_speed_mps: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    /// Where a value does not fit its schema: the value's path, and what.
    #[derive(Debug, thiserror::Error)]
    enum Mismatch {
        #[error("{at}: {v} is none of the schema's constants")]
        NotAConstant { at: String, v: Value },
        #[error("{at}: the schema has no type")]
        Untyped { at: String },
        #[error("{at}: {v} is not of type {ty}")]
        Type { at: String, v: Value, ty: String },
        #[error("{at}: not in the schema")]
        Unknown { at: String },
        #[error("{at}: the required {field} is missing")]
        Missing { at: String, field: String },
    }

    /// Checks `v` against the subset of JSON Schema these use: `type`,
    /// `properties` (no other field allowed), `required`, `items`, `const`
    /// in `oneOf`. Returns what is wrong, with its path.
    fn check(schema: &Value, v: &Value, at: &str) -> Result<(), Mismatch> {
        if let Some(options) = schema.get("oneOf").and_then(Value::as_array) {
            return match options.iter().any(|o| o.get("const") == Some(v)) {
                true => Ok(()),
                false => Err(Mismatch::NotAConstant { at: at.into(), v: v.clone() }),
            };
        }
        let ty = schema["type"].as_str().ok_or_else(|| Mismatch::Untyped { at: at.into() })?;
        let fits = match ty {
            "object" => v.is_object(),
            "array" => v.is_array(),
            "string" => v.is_string(),
            "number" => v.is_number(),
            "integer" => v.is_u64() || v.is_i64(),
            "boolean" => v.is_boolean(),
            _ => false,
        };
        if !fits {
            return Err(Mismatch::Type { at: at.into(), v: v.clone(), ty: ty.into() });
        }
        if let (Some(obj), Some(props)) = (v.as_object(), schema.get("properties")) {
            for (k, item) in obj {
                let sub = props.get(k).ok_or_else(|| Mismatch::Unknown { at: format!("{at}.{k}") })?;
                check(sub, item, &format!("{at}.{k}"))?;
            }
            for r in schema["required"].as_array().into_iter().flatten() {
                let r = r.as_str().unwrap_or_default();
                if !obj.contains_key(r) {
                    return Err(Mismatch::Missing { at: at.into(), field: r.into() });
                }
            }
        }
        if let (Some(arr), Some(items)) = (v.as_array(), schema.get("items")) {
            for (i, item) in arr.iter().enumerate() {
                check(items, item, &format!("{at}[{i}]"))?;
            }
        }
        Ok(())
    }

    fn parsed(text: &str) -> Value {
        serde_json::from_str(text).expect("a schema is JSON")
    }

    #[test]
    fn schemas_are_json_and_titled_by_their_names() {
        for (name, text) in [(SCENE_UPDATE, SCENE_UPDATE_SCHEMA), (LOG, LOG_SCHEMA), (METRICS, METRICS_SCHEMA)] {
            assert_eq!(parsed(text)["title"], name);
        }
    }

    #[test]
    fn messages_fit_their_schemas() {
        let at = Time::from_nanos(1_500_000_001);
        assert_eq!(at, Time { sec: 1, nsec: 500_000_001 });
        let pose = Pose { position: Vector3 { x: 1.0, y: 2.0, z: 0.0 }, orientation: Quaternion::about_z(0.5) };
        let color = Color { r: 0.1, g: 0.2, b: 0.3, a: 1.0 };
        let solid = Solid { pose, size: Vector3 { x: 1.0, y: 1.0, z: 0.1 }, color };
        let update = SceneUpdate {
            deletions: vec![SceneEntityDeletion { timestamp: at, kind: DELETE_ALL, id: String::new() }],
            entities: vec![SceneEntity {
                timestamp: at,
                frame_id: "world",
                id: "e".into(),
                lifetime: Time::default(),
                frame_locked: false,
                arrows: vec![Arrow {
                    pose,
                    shaft_length: 1.0,
                    shaft_diameter: 0.1,
                    head_length: 0.3,
                    head_diameter: 0.2,
                    color,
                }],
                cubes: vec![solid],
                spheres: vec![solid],
            }],
        };
        let log = Log { timestamp: at, level: INFO, message: "m".into(), name: "n", file: "f", line: 2 };
        let row = Metrics {
            time_s: 0.1,
            robots: 3,
            entering: 0.5,
            coverage: 0.25,
            uniformity: 1.0,
            min_distance_m: None,
            contacts: 0,
            collisions: 7,
            negotiation_error_m: 0.0,
            mean_speed_mps: 0.2,
        };
        let with_distance = Metrics { min_distance_m: Some(1.5), ..row.clone() };
        let cases = [
            (SCENE_UPDATE_SCHEMA, serde_json::to_value(&update).unwrap()),
            (LOG_SCHEMA, serde_json::to_value(&log).unwrap()),
            (METRICS_SCHEMA, serde_json::to_value(&row).unwrap()),
            (METRICS_SCHEMA, serde_json::to_value(&with_distance).unwrap()),
        ];
        for (schema, value) in cases {
            check(&parsed(schema), &value, "$").unwrap_or_else(|e| panic!("{e}\n{value}"));
        }
        // The checker does find a misfit.
        let mut bad = serde_json::to_value(&log).unwrap();
        bad["level"] = 9.into();
        assert!(check(&parsed(LOG_SCHEMA), &bad, "$").is_err());
        bad["level"] = 2.into();
        bad["extra"] = 1.into();
        assert!(check(&parsed(LOG_SCHEMA), &bad, "$").is_err());
    }

    /// The arrow drawn for a quadrotor points where its thrust does.
    #[test]
    fn a_thrust_arrow_points_along_the_thrust_axis() {
        use swarm_core::dynamics::Attitude;
        for [roll, pitch, yaw] in [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, -0.2, 0.0], [0.25, -0.3, 0.7]] {
            let q = Quaternion::thrust_arrow([roll, pitch, yaw]);
            // q x q*, for x = (1, 0, 0).
            let x = [1.0 - 2.0 * (q.y * q.y + q.z * q.z), 2.0 * (q.x * q.y + q.w * q.z), 2.0 * (q.x * q.z - q.w * q.y)];
            let want = Attitude { roll, pitch, yaw }.thrust_axis();
            let d = (x[0] - want.x).hypot(x[1] - want.y).hypot(x[2] - want.z);
            assert!(d < 1e-12, "{roll} {pitch} {yaw}: {x:?} against {want:?}");
        }
    }
}
