//! The `/scene` channel: a `foxglove.SceneUpdate` per tick (JSON), so a recording opens as a
//! 3-D scene in Foxglove. UAVs are arrows along their velocity, coloured by mode (blue
//! egalitarian, orange hierarchical, grey lost; informed UAVs carry a red sphere); the target is
//! a translucent green sphere of radius R_arrive; active temporary targets are yellow spheres
//! joined to their UAV by a line; obstacles are grey cylinders and boxes, re-sent every
//! [`OBSTACLE_EVERY`] ticks (entities of lifetime 0 stay until replaced).
use super::{Mode, UavRecord};
use columba_world::Scenario;
use serde::Serialize;
use serde_json::json;

/// Obstacles are sent at the first tick and every this many ticks.
pub const OBSTACLE_EVERY: u64 = 10;
/// The fixed frame of every entity.
pub const FRAME: &str = "world";

#[derive(Serialize, Clone, Copy)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn of(t: f64) -> Time {
        let ns = super::writer::ns(t);
        Time { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Serialize, Clone, Copy)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Serialize, Clone, Copy)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
    /// Yaw about +z, then pitch (nose up positive) about the body y axis.
    pub fn yaw_pitch(yaw: f64, pitch: f64) -> Quaternion {
        let (sy, cy) = (yaw / 2.0).sin_cos();
        let (sp, cp) = (-pitch / 2.0).sin_cos();
        Quaternion { x: -sy * sp, y: cy * sp, z: sy * cp, w: cy * cp }
    }
}

#[derive(Serialize, Clone, Copy)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Serialize, Clone, Copy)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

const BLUE: Color = Color { r: 0.2, g: 0.45, b: 1.0, a: 1.0 };
const ORANGE: Color = Color { r: 1.0, g: 0.55, b: 0.1, a: 1.0 };
const GREY: Color = Color { r: 0.5, g: 0.5, b: 0.5, a: 1.0 };
const RED: Color = Color { r: 0.9, g: 0.1, b: 0.1, a: 1.0 };
const YELLOW: Color = Color { r: 1.0, g: 0.9, b: 0.1, a: 0.9 };
const GREEN: Color = Color { r: 0.1, g: 0.8, b: 0.3, a: 0.25 };
const STONE: Color = Color { r: 0.55, g: 0.5, b: 0.45, a: 0.8 };

#[derive(Serialize, Clone, Copy)]
pub struct Arrow {
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

#[derive(Serialize, Clone, Copy)]
pub struct Cube {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Serialize, Clone, Copy)]
pub struct Sphere {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Serialize, Clone, Copy)]
pub struct Cylinder {
    pub pose: Pose,
    pub size: Vector3,
    pub bottom_scale: f64,
    pub top_scale: f64,
    pub color: Color,
}

#[derive(Serialize, Clone)]
pub struct Line {
    /// 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST.
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Serialize, Clone)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `foxglove.SceneEntity` (the primitives this recorder uses; the others stay empty).
#[derive(Serialize, Clone)]
pub struct Entity {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub id: &'static str,
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValue>,
    pub arrows: Vec<Arrow>,
    pub cubes: Vec<Cube>,
    pub spheres: Vec<Sphere>,
    pub cylinders: Vec<Cylinder>,
    pub lines: Vec<Line>,
    pub triangles: [(); 0],
    pub texts: [(); 0],
    pub models: [(); 0],
}

impl Entity {
    fn new(id: &'static str, t: f64) -> Entity {
        Entity {
            timestamp: Time::of(t),
            frame_id: FRAME,
            id,
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: vec![],
            arrows: vec![],
            cubes: vec![],
            spheres: vec![],
            cylinders: vec![],
            lines: vec![],
            triangles: [],
            texts: [],
            models: [],
        }
    }
}

/// `foxglove.SceneUpdate`.
#[derive(Serialize)]
pub struct SceneUpdate {
    pub deletions: [(); 0],
    pub entities: Vec<Entity>,
}

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

/// Scene coordinates to the millimetre: shorter JSON, less to write and compress (the exact
/// states are in `/uavs`).
fn mm(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Rounded position.
fn v3r(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x: mm(x), y: mm(y), z: mm(z) }
}

impl Quaternion {
    fn rounded(self) -> Quaternion {
        let r = |v: f64| (v * 1e5).round() / 1e5;
        Quaternion { x: r(self.x), y: r(self.y), z: r(self.z), w: r(self.w) }
    }
}

fn at(p: Vector3) -> Pose {
    Pose { position: p, orientation: Quaternion::IDENTITY }
}

/// Builds the scene of each tick; the obstacle entity is built once.
pub struct SceneBuilder {
    obstacles: Entity,
    target: Sphere,
    /// Arrow length (m), from the scenario's scale.
    arrow: f64,
}

impl SceneBuilder {
    pub fn new(s: &Scenario) -> SceneBuilder {
        let mut obstacles = Entity::new("obstacles", 0.0);
        for c in &s.cylinders {
            obstacles.cylinders.push(Cylinder {
                pose: at(v3(c.x, c.y, c.height / 2.0)),
                size: v3(2.0 * c.radius, 2.0 * c.radius, c.height),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: STONE,
            });
        }
        for b in &s.boxes {
            let c = v3((b.min[0] + b.max[0]) / 2.0, (b.min[1] + b.max[1]) / 2.0, (b.min[2] + b.max[2]) / 2.0);
            let size = v3(b.max[0] - b.min[0], b.max[1] - b.min[1], b.max[2] - b.min[2]);
            obstacles.cubes.push(Cube { pose: at(c), size, color: STONE });
        }
        let [tx, ty, tz] = s.mission.target;
        let d = 2.0 * s.mission.r_arrive;
        let target = Sphere { pose: at(v3(tx, ty, tz)), size: v3(d, d, d), color: GREEN };
        let arrow = (s.params.r_collision * 4.0).clamp(2.0, 20.0);
        SceneBuilder { obstacles, target, arrow }
    }

    /// The update after a tick.
    pub fn update(&mut self, tick: u64, t: f64, uavs: &[UavRecord]) -> SceneUpdate {
        let mut swarm = Entity::new("uavs", t);
        let a = self.arrow;
        swarm.arrows.reserve(uavs.len());
        let mut temp = Entity::new("temp_targets", t);
        let mut line = Line {
            kind: 2,
            pose: at(v3(0.0, 0.0, 0.0)),
            thickness: 2.0,
            scale_invariant: true,
            points: vec![],
            color: YELLOW,
            colors: vec![],
            indices: vec![],
        };
        for u in uavs {
            let p = u.position;
            let pitch = u.climb_rate.atan2(u.speed.abs().max(1e-9));
            let color = if u.lost {
                GREY
            } else if u.mode == Mode::Hierarchical {
                ORANGE
            } else {
                BLUE
            };
            swarm.arrows.push(Arrow {
                pose: Pose {
                    position: v3r(p.x, p.y, p.z),
                    orientation: Quaternion::yaw_pitch(u.heading, pitch).rounded(),
                },
                shaft_length: 0.7 * a,
                shaft_diameter: 0.15 * a,
                head_length: 0.3 * a,
                head_diameter: 0.35 * a,
                color,
            });
            if u.informed {
                let d = 0.3 * a;
                swarm.spheres.push(Sphere { pose: at(v3r(p.x, p.y, p.z + 0.3 * a)), size: v3(d, d, d), color: RED });
            }
            let tt = u.temp_target;
            if tt.active {
                let d = 0.4 * a;
                temp.spheres.push(Sphere { pose: at(v3r(tt.x, tt.y, p.z)), size: v3(d, d, d), color: YELLOW });
                line.points.push(v3r(p.x, p.y, p.z));
                line.points.push(v3r(tt.x, tt.y, p.z));
            }
        }
        if !line.points.is_empty() {
            temp.lines.push(line);
        }
        let mut target = Entity::new("target", t);
        target.spheres.push(self.target);
        let mut entities = vec![swarm, temp, target];
        if tick <= 1 || tick.is_multiple_of(OBSTACLE_EVERY) {
            self.obstacles.timestamp = Time::of(t);
            entities.push(self.obstacles.clone());
        }
        SceneUpdate { deletions: [], entities }
    }
}

/// The JSON schema of `foxglove.SceneUpdate` (Foxglove's documented fields).
pub fn schema() -> serde_json::Value {
    let num = json!({ "type": "number" });
    let time = |d: &str| {
        json!({ "type": "object", "title": "time", "description": d, "properties": {
            "sec": { "type": "integer", "minimum": 0 },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 } } })
    };
    let duration = json!({ "type": "object", "title": "duration", "properties": {
        "sec": { "type": "integer" }, "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 } } });
    let vector3 = |d: &str| {
        json!({ "title": "foxglove.Vector3", "description": d, "type": "object",
            "properties": { "x": num, "y": num, "z": num }, "required": ["x", "y", "z"] })
    };
    let quaternion = json!({ "title": "foxglove.Quaternion", "type": "object",
        "properties": { "x": num, "y": num, "z": num, "w": num }, "required": ["x", "y", "z", "w"] });
    let pose = json!({ "title": "foxglove.Pose", "type": "object",
        "properties": { "position": vector3("Position"), "orientation": quaternion },
        "required": ["position", "orientation"] });
    let color = json!({ "title": "foxglove.Color", "description": "RGBA, each between 0 and 1", "type": "object",
        "properties": { "r": num, "g": num, "b": num, "a": num }, "required": ["r", "g", "b", "a"] });
    let primitive = |title: &str, mut props: serde_json::Value| {
        props["pose"] = pose.clone();
        props["color"] = color.clone();
        let mut required: Vec<String> = props.as_object().unwrap().keys().cloned().collect();
        required.sort();
        json!({ "title": title, "type": "object", "properties": props, "required": required })
    };
    let arrow = primitive(
        "foxglove.ArrowPrimitive",
        json!({ "shaft_length": num, "shaft_diameter": num, "head_length": num, "head_diameter": num }),
    );
    let cube = primitive("foxglove.CubePrimitive", json!({ "size": vector3("Size along each axis") }));
    let sphere = primitive("foxglove.SpherePrimitive", json!({ "size": vector3("Size (diameter) along each axis") }));
    let cylinder = primitive(
        "foxglove.CylinderPrimitive",
        json!({ "size": vector3("Size of the bounding box"), "bottom_scale": num, "top_scale": num }),
    );
    let line = json!({ "title": "foxglove.LinePrimitive", "type": "object", "properties": {
        "type": { "title": "foxglove.LineType", "oneOf": [
            { "title": "LINE_STRIP", "const": 0 }, { "title": "LINE_LOOP", "const": 1 },
            { "title": "LINE_LIST", "const": 2 } ] },
        "pose": pose, "thickness": num, "scale_invariant": { "type": "boolean" },
        "points": { "type": "array", "items": vector3("Point") },
        "color": color, "colors": { "type": "array", "items": color },
        "indices": { "type": "array", "items": { "type": "integer", "minimum": 0 } } },
        "required": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"] });
    let text = primitive(
        "foxglove.TextPrimitive",
        json!({ "billboard": { "type": "boolean" }, "font_size": num, "scale_invariant": { "type": "boolean" },
            "text": { "type": "string" } }),
    );
    let triangles = json!({ "title": "foxglove.TriangleListPrimitive", "type": "object", "properties": {
        "pose": pose, "points": { "type": "array", "items": vector3("Vertex") }, "color": color,
        "colors": { "type": "array", "items": color },
        "indices": { "type": "array", "items": { "type": "integer", "minimum": 0 } } } });
    let model = json!({ "title": "foxglove.ModelPrimitive", "type": "object", "properties": {
        "pose": pose, "scale": vector3("Scale"), "color": color, "override_color": { "type": "boolean" },
        "url": { "type": "string" }, "media_type": { "type": "string" },
        "data": { "type": "string", "contentEncoding": "base64" } } });
    let array = |items: serde_json::Value, d: &str| json!({ "type": "array", "items": items, "description": d });
    let entity = json!({
        "title": "foxglove.SceneEntity",
        "description": "A visual element in a 3D scene",
        "type": "object",
        "properties": {
            "timestamp": time("Timestamp of the entity"),
            "frame_id": { "type": "string", "description": "Frame of reference" },
            "id": { "type": "string", "description": "Replaces any prior entity on the same topic with this id" },
            "lifetime": duration,
            "frame_locked": { "type": "boolean" },
            "metadata": array(json!({ "title": "foxglove.KeyValuePair", "type": "object",
                "properties": { "key": { "type": "string" }, "value": { "type": "string" } },
                "required": ["key", "value"] }), "Metadata"),
            "arrows": array(arrow, "Arrow primitives"),
            "cubes": array(cube, "Cube primitives"),
            "spheres": array(sphere, "Sphere primitives"),
            "cylinders": array(cylinder, "Cylinder primitives"),
            "lines": array(line, "Line primitives"),
            "triangles": array(triangles, "Triangle list primitives"),
            "texts": array(text, "Text primitives"),
            "models": array(model, "Model primitives"),
        },
        "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows", "cubes",
            "spheres", "cylinders", "lines", "triangles", "texts", "models"],
    });
    let deletion = json!({
        "title": "foxglove.SceneEntityDeletion",
        "type": "object",
        "properties": {
            "timestamp": time("Only matching entities earlier than this are deleted"),
            "type": { "title": "foxglove.SceneEntityDeletionType", "oneOf": [
                { "title": "MATCHING_ID", "const": 0 }, { "title": "ALL", "const": 1 } ] },
            "id": { "type": "string" },
        },
        "required": ["timestamp", "type", "id"],
    });
    json!({
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": array(deletion, "Scene entities to delete"),
            "entities": array(entity, "Scene entities to add or replace"),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_pitch_rotates_plus_x_onto_the_velocity() {
        for (yaw, pitch) in [(0.0f64, 0.0f64), (1.0, 0.0), (-2.5, 0.3), (0.7, -0.2)] {
            let q = Quaternion::yaw_pitch(yaw, pitch);
            // Rotate (1, 0, 0) by q.
            let (x, y, z, w) = (q.x, q.y, q.z, q.w);
            let v = [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)];
            let e = [pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin()];
            for k in 0..3 {
                assert!((v[k] - e[k]).abs() < 1e-12, "{yaw} {pitch}: {v:?} vs {e:?}");
            }
        }
    }

    #[test]
    fn scene_of_boxes_has_cubes_and_cylinders_of_forest() {
        let s = columba_world::scenario::load("forest").unwrap();
        let mut b = SceneBuilder::new(&s);
        let u = b.update(1, 0.1, &[]);
        let v = serde_json::to_value(&u).unwrap();
        let obs = v["entities"].as_array().unwrap().iter().find(|e| e["id"] == "obstacles").unwrap();
        assert_eq!(obs["cylinders"].as_array().unwrap().len(), s.cylinders.len());
        assert_eq!(obs["cubes"].as_array().unwrap().len(), s.boxes.len());
        assert_eq!(v["entities"][0]["timestamp"]["nsec"], 100_000_000);
    }
}
