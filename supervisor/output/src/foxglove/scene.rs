//! A frame as Foxglove's well-known `foxglove.SceneUpdate`, in the SDK's
//! message types (`foxglove::messages`, protobuf-encoded, their schemas the
//! SDK's): what `swarm export --mcap` writes and what the live Foxglove
//! channel (`--foxglove`) sends, built from the same recorded [`Frame`].
//!
//! Entities are in the frame `world` (metres, z up; the swarm lives in the
//! plane z = 0). Every SceneUpdate first deletes the topic's older entities,
//! so a robot that left is gone from the next frame on. Robot entities are
//! named by slot, the operator's handle (as in `--csv`); robots never see it.
//! A frozen robot is drawn in ice blue with a `frozen` label over it, an
//! inert body in grey; each robot entity's metadata says which
//! (`activity`: `acting`, `frozen`, `inert`).

use crate::figures::placement_among;
use crate::recording::{Activity, Frame};
use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, Duration, KeyValuePair, Pose, Quaternion, SceneEntity, SceneEntityDeletion,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3, scene_entity_deletion,
};
use swarm_experiment::config::Experiment;
use swarm_shape::GrayShape;

/// The frame every entity is placed in.
pub const WORLD: &str = "world";

const fn rgb(r: u8, g: u8, b: u8, a: f64) -> Color {
    Color { r: r as f64 / 255.0, g: g as f64 / 255.0, b: b as f64 / 255.0, a }
}

const ACTING: Color = rgb(25, 25, 35, 1.0);
const FROZEN: Color = rgb(70, 160, 235, 1.0);
const INERT: Color = rgb(150, 150, 150, 0.8);
const CELL: Color = rgb(176, 206, 240, 0.8);
const REFERENCE: Color = rgb(200, 30, 30, 1.0);
/// Thickness of the shape's cells, m (a slab just under the plane).
const SLAB: f64 = 0.01;

/// Nanoseconds of a simulated time in seconds (checked finite and
/// non-negative by the reader; `as` saturates anything else).
pub fn nanos(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

/// A simulated time as a Foxglove timestamp (seconds past 2^32 saturate).
pub fn timestamp(t: f64) -> Timestamp {
    let ns = nanos(t);
    Timestamp::new((ns / 1_000_000_000).min(u32::MAX as u64) as u32, (ns % 1_000_000_000) as u32)
}

fn vector(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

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

/// `a` then, in its own frame, `b` (the Hamilton product).
fn then(a: Quaternion, b: Quaternion) -> Quaternion {
    Quaternion {
        w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
        x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
    }
}

/// An arrow (which points along its +x) turned to point along the thrust
/// axis of a quadrotor at `attitude`.
pub fn thrust_arrow(attitude: [f64; 3]) -> Quaternion {
    let (s, c) = (-std::f64::consts::FRAC_PI_4).sin_cos();
    then(of_attitude(attitude), Quaternion { x: 0.0, y: s, z: 0.0, w: c })
}

fn pose(x: f64, y: f64, z: f64, orientation: Quaternion) -> Pose {
    Pose { position: Some(vector(x, y, z)), orientation: Some(orientation) }
}

/// An entity of the frame `world`, shown until replaced (zero lifetime).
fn entity(time: f64, id: String) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(time)),
        frame_id: WORLD.into(),
        id,
        lifetime: Some(Duration::new(0, 0)),
        ..SceneEntity::default()
    }
}

/// A SceneUpdate that replaces everything the topic showed before `time`.
fn replacing(time: f64, entities: Vec<SceneEntity>) -> SceneUpdate {
    let all = SceneEntityDeletion {
        timestamp: Some(timestamp(time)),
        r#type: scene_entity_deletion::Type::All as i32,
        id: String::new(),
    };
    SceneUpdate { deletions: vec![all], entities }
}

/// What each activity is called in an entity's metadata.
pub fn activity_name(a: Activity) -> &'static str {
    match a {
        Activity::Acting => "acting",
        Activity::Frozen => "frozen",
        Activity::Inert => "inert",
    }
}

/// A robot's colour: acting, frozen and inert robots drawn apart.
pub fn colour(a: Activity) -> Color {
    match a {
        Activity::Acting => ACTING,
        Activity::Frozen => FROZEN,
        Activity::Inert => INERT,
    }
}

/// `/robots` of a frame: a sphere of the body's diameter per live robot,
/// resting on the plane, coloured by what it is doing (a frozen one also
/// labelled); a quadrotor's sphere carries its attitude in its pose, and an
/// arrow along its thrust axis shows its lean.
pub fn robots(frame: &Frame, r_body: f64) -> SceneUpdate {
    let d = 2.0 * r_body;
    let entities = frame
        .robots
        .iter()
        .map(|r| {
            let mut e = entity(frame.time, format!("robot/{}", r.slot));
            let color = colour(r.activity);
            e.metadata.push(KeyValuePair { key: "activity".into(), value: activity_name(r.activity).into() });
            let mut body = pose(r.p[0], r.p[1], r_body, about_z(0.0));
            if let Some(a) = r.attitude {
                body.orientation = Some(of_attitude(a));
                e.arrows.push(ArrowPrimitive {
                    pose: Some(pose(r.p[0], r.p[1], r_body, thrust_arrow(a))),
                    shaft_length: 2.0 * r_body,
                    shaft_diameter: r_body / 4.0,
                    head_length: r_body,
                    head_diameter: r_body / 2.0,
                    color: Some(color),
                });
            }
            if r.activity == Activity::Frozen {
                e.texts.push(TextPrimitive {
                    pose: Some(pose(r.p[0], r.p[1], 3.0 * r_body, about_z(0.0))),
                    billboard: true,
                    font_size: 12.0,
                    scale_invariant: true,
                    color: Some(color),
                    text: "frozen".into(),
                });
            }
            e.spheres.push(SpherePrimitive { pose: Some(body), size: Some(vector(d, d, d)), color: Some(color) });
            e
        })
        .collect();
    replacing(frame.time, entities)
}

/// The black cells of `shape`, row by row, as runs `(y, x_first, x_last)`:
/// one cube per run draws the same cells with far fewer primitives (a
/// 3x-scaled triangle has about 1200 cells but 40 runs).
pub(crate) fn black_runs(shape: &GrayShape) -> Vec<(usize, usize, usize)> {
    let mut runs = Vec::new();
    for y in 0..shape.height {
        let row = &shape.xi[y * shape.width..(y + 1) * shape.width];
        let mut x = 0;
        while x < row.len() {
            if row[x] == 0.0 {
                let first = x;
                while x + 1 < row.len() && row[x + 1] == 0.0 {
                    x += 1;
                }
                runs.push((y, first, x));
            }
            x += 1;
        }
    }
    runs
}

/// `/shape` of a frame: the target shape among `shapes` (the run's, drawn
/// ones included) with its black cells placed as `swarm report` places
/// them, and the reference, if the run has one.
pub fn shape(exp: &Experiment, shapes: &[GrayShape], frame: &Frame) -> SceneUpdate {
    let mut entities = Vec::new();
    if let Some((shape, pl)) = placement_among(exp, shapes, frame) {
        let mut cells = entity(frame.time, "shape".into());
        for (y, first, last) in black_runs(shape) {
            let centre = pl.to_world([(first + last) as f64 / 2.0, y as f64].into());
            cells.cubes.push(CubePrimitive {
                pose: Some(pose(centre[0], centre[1], -SLAB / 2.0, about_z(pl.heading))),
                size: Some(vector((last - first + 1) as f64 * pl.cell, pl.cell, SLAB)),
                color: Some(CELL),
            });
        }
        entities.push(cells);
    }
    if let Some([x, y, heading]) = frame.reference {
        let mut e = entity(frame.time, "reference".into());
        let r = exp.robot.r_body;
        e.arrows.push(ArrowPrimitive {
            pose: Some(pose(x, y, r, about_z(heading))),
            shaft_length: 4.0 * r,
            shaft_diameter: r / 2.0,
            head_length: 2.0 * r,
            head_diameter: r,
            color: Some(REFERENCE),
        });
        entities.push(e);
    }
    replacing(frame.time, entities)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::RobotState;
    use swarm_shape::shape::BinaryGrid;

    #[test]
    fn runs_cover_exactly_the_black_cells() {
        let grid = BinaryGrid::parse_ascii("#.##\n####\n..#.\n").unwrap();
        let shape = GrayShape::new(&grid, 1);
        let runs = black_runs(&shape);
        let mut from_runs: Vec<(usize, usize)> =
            runs.iter().flat_map(|&(y, a, b)| (a..=b).map(move |x| (x, y))).collect();
        from_runs.sort_unstable();
        let mut black: Vec<(usize, usize)> = (0..shape.height)
            .flat_map(|y| (0..shape.width).map(move |x| (x, y)))
            .filter(|&(x, y)| shape.xi[y * shape.width + x] == 0.0)
            .collect();
        black.sort_unstable();
        assert_eq!(from_runs, black);
        assert_eq!(black.len(), 8);
        // Rows "#.##", "####", "..#.": 2 + 1 + 1 runs.
        assert_eq!(runs.len(), 4, "{runs:?}");
    }

    #[test]
    fn times_are_whole_nanoseconds() {
        assert_eq!(nanos(0.0), 0);
        assert_eq!(nanos(0.1), 100_000_000);
        assert_eq!(nanos(20.0), 20_000_000_000);
        assert_eq!(timestamp(2.5), Timestamp::new(2, 500_000_000));
        // Out-of-range values saturate rather than panic (the reader refuses them).
        assert_eq!(nanos(-1.0), 0);
        assert_eq!(nanos(f64::INFINITY), u64::MAX);
    }

    /// Frozen and inert robots are drawn apart from acting ones: their own
    /// colour, a label on a frozen one, and their activity in the metadata.
    #[test]
    fn frozen_and_inert_robots_are_drawn_apart() {
        let robot =
            |slot, activity| RobotState { slot, p: [1.0, 2.0], v: [0.0; 2], interp: None, activity, attitude: None };
        let frame = Frame {
            tick: 3,
            time: 0.3,
            target: 0,
            reference: None,
            robots: vec![robot(0, Activity::Acting), robot(1, Activity::Frozen), robot(4, Activity::Inert)],
        };
        let update = robots(&frame, 0.1);
        assert_eq!(update.deletions[0].r#type, scene_entity_deletion::Type::All as i32);
        let colours: Vec<Color> = update.entities.iter().map(|e| e.spheres[0].color.unwrap()).collect();
        assert_eq!(colours, [ACTING, FROZEN, INERT]);
        assert_ne!(ACTING, FROZEN);
        let labels: Vec<usize> = update.entities.iter().map(|e| e.texts.len()).collect();
        assert_eq!(labels, [0, 1, 0]);
        let said: Vec<&str> = update.entities.iter().map(|e| e.metadata[0].value.as_str()).collect();
        assert_eq!(said, ["acting", "frozen", "inert"]);
        assert_eq!(update.entities[2].id, "robot/4");
    }

    /// The arrow drawn for a quadrotor points where its thrust does.
    #[test]
    fn a_thrust_arrow_points_along_the_thrust_axis() {
        use swarm_core::dynamics::Attitude;
        for [roll, pitch, yaw] in [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, -0.2, 0.0], [0.25, -0.3, 0.7]] {
            let q = thrust_arrow([roll, pitch, yaw]);
            // q x q*, for x = (1, 0, 0).
            let x = [1.0 - 2.0 * (q.y * q.y + q.z * q.z), 2.0 * (q.x * q.y + q.w * q.z), 2.0 * (q.x * q.z - q.w * q.y)];
            let want = Attitude { roll, pitch, yaw }.thrust_axis();
            let d = (x[0] - want.x).hypot(x[1] - want.y).hypot(x[2] - want.z);
            assert!(d < 1e-12, "{roll} {pitch} {yaw}: {x:?} against {want:?}");
        }
    }
}
