//! The 3-D scene, in Foxglove's own schemas (protobuf), so a recording or a live run opens as
//! a scene in Foxglove:
//! - `/tf` (`foxglove.FrameTransforms`), every tick: `world` → `uav/I` (position, heading and
//!   climb) and `world` → `swarm` (the centroid of the UAVs not lost, turned to their mean
//!   course), so a camera can follow the swarm or one UAV.
//! - `/scene` (`foxglove.SceneUpdate`): one entity `uav/I` per UAV, locked to its frame: an
//!   arrow along its course coloured by mode (blue egalitarian, orange hierarchical, grey
//!   lost), a red sphere on informed UAVs, metadata id, type, mode, informed, lost. Sent at the
//!   first tick and whenever one UAV's look changed, always whole, so the last message before
//!   any time is the scene at that time.
//! - `/scene/temp_targets` (`foxglove.SceneUpdate`): the active temporary targets, yellow
//!   spheres joined to their UAV by a line; sent while any is active and once when the last ends.
//! - `/obstacles` (`foxglove.SceneUpdate`): once, the cylinders and boxes and the target (a
//!   translucent green sphere of radius R_arrive).
use super::{Mode, UavRecord};
use columba_world::Scenario;
use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, KeyValuePair,
    LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};

/// The fixed frame.
pub const FRAME: &str = "world";
/// The swarm's frame.
pub const SWARM_FRAME: &str = "swarm";

/// The frame (and entity id) of UAV `i`.
pub fn uav_frame(i: usize) -> String {
    format!("uav/{i}")
}

/// A log time (ns since the Unix epoch) as a timestamp.
pub fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// Yaw about +z, then pitch (nose up positive) about the body y axis.
pub fn yaw_pitch(yaw: f64, pitch: f64) -> Quaternion {
    let (sy, cy) = (yaw / 2.0).sin_cos();
    let (sp, cp) = (-pitch / 2.0).sin_cos();
    Quaternion { x: -sy * sp, y: cy * sp, z: sy * cp, w: cy * cp }
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}
const BLUE: Color = rgba(0.2, 0.45, 1.0, 1.0);
const ORANGE: Color = rgba(1.0, 0.55, 0.1, 1.0);
const GREY: Color = rgba(0.5, 0.5, 0.5, 1.0);
const RED: Color = rgba(0.9, 0.1, 0.1, 1.0);
const YELLOW: Color = rgba(1.0, 0.9, 0.1, 0.9);
const GREEN: Color = rgba(0.1, 0.8, 0.3, 0.25);
const STONE: Color = rgba(0.55, 0.5, 0.45, 0.8);

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn p3(x: f64, y: f64, z: f64) -> Point3 {
    Point3 { x, y, z }
}

fn at(x: f64, y: f64, z: f64) -> Option<Pose> {
    Some(Pose { position: Some(v3(x, y, z)), orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) })
}

fn sphere(x: f64, y: f64, z: f64, d: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive { pose: at(x, y, z), size: Some(v3(d, d, d)), color: Some(color) }
}

fn kv(key: &str, value: impl Into<String>) -> KeyValuePair {
    KeyValuePair { key: key.into(), value: value.into() }
}

/// What a UAV's entity shows besides its position: when this changes, `/scene` is sent.
#[derive(Clone, Copy, PartialEq)]
struct Look {
    mode: Mode,
    informed: bool,
    lost: bool,
}

impl Look {
    fn of(u: &UavRecord) -> Look {
        Look { mode: u.mode, informed: u.informed, lost: u.lost }
    }
}

/// Metadata entries of a UAV entity: id, type, mode, informed, lost.
const META_MODE: usize = 2;
const META_INFORMED: usize = 3;
const META_LOST: usize = 4;

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Egalitarian => "egalitarian",
        Mode::Hierarchical => "hierarchical",
    }
}

/// Builds the scene messages, reusing them from tick to tick.
pub struct SceneBuilder {
    obstacles: SceneUpdate,
    uavs: SceneUpdate,
    looks: Vec<Option<Look>>,
    temps: SceneUpdate,
    temps_shown: bool,
    tf: FrameTransforms,
    /// Arrow length (m), from the scenario's scale.
    arrow: f64,
}

impl SceneBuilder {
    pub fn new(s: &Scenario) -> SceneBuilder {
        let mut entities = Vec::new();
        for (k, c) in s.cylinders.iter().enumerate() {
            entities.push(SceneEntity {
                frame_id: FRAME.into(),
                id: format!("obstacle/cylinder/{k}"),
                cylinders: vec![CylinderPrimitive {
                    pose: at(c.x, c.y, c.height / 2.0),
                    size: Some(v3(2.0 * c.radius, 2.0 * c.radius, c.height)),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Some(STONE),
                }],
                ..Default::default()
            });
        }
        for (k, b) in s.boxes.iter().enumerate() {
            let c = |a: usize| (b.min[a] + b.max[a]) / 2.0;
            let d = |a: usize| b.max[a] - b.min[a];
            entities.push(SceneEntity {
                frame_id: FRAME.into(),
                id: format!("obstacle/box/{k}"),
                cubes: vec![CubePrimitive {
                    pose: at(c(0), c(1), c(2)),
                    size: Some(v3(d(0), d(1), d(2))),
                    color: Some(STONE),
                }],
                ..Default::default()
            });
        }
        let [tx, ty, tz] = s.mission.target;
        entities.push(SceneEntity {
            frame_id: FRAME.into(),
            id: "target".into(),
            spheres: vec![sphere(tx, ty, tz, 2.0 * s.mission.r_arrive, GREEN)],
            metadata: vec![kv("r_arrive_m", s.mission.r_arrive.to_string())],
            ..Default::default()
        });
        let arrow = (s.params.r_collision * 4.0).clamp(2.0, 20.0);
        let types = s.uav_types();
        let n = s.n_uavs();
        let uavs = (0..n)
            .map(|i| SceneEntity {
                frame_id: uav_frame(i),
                id: uav_frame(i),
                frame_locked: true,
                metadata: vec![
                    kv("id", i.to_string()),
                    kv("type", types.get(i).copied().unwrap_or("")),
                    kv("mode", ""),
                    kv("informed", ""),
                    kv("lost", ""),
                ],
                arrows: vec![ArrowPrimitive {
                    pose: at(0.0, 0.0, 0.0),
                    shaft_length: 0.7 * arrow,
                    shaft_diameter: 0.15 * arrow,
                    head_length: 0.3 * arrow,
                    head_diameter: 0.35 * arrow,
                    color: Some(BLUE),
                }],
                ..Default::default()
            })
            .collect();
        let mut transforms: Vec<FrameTransform> = (0..n)
            .map(|i| FrameTransform {
                parent_frame_id: FRAME.into(),
                child_frame_id: uav_frame(i),
                ..Default::default()
            })
            .collect();
        transforms.push(FrameTransform {
            parent_frame_id: FRAME.into(),
            child_frame_id: SWARM_FRAME.into(),
            ..Default::default()
        });
        SceneBuilder {
            obstacles: SceneUpdate { deletions: vec![], entities },
            uavs: SceneUpdate { deletions: vec![], entities: uavs },
            looks: vec![None; n],
            temps: SceneUpdate {
                deletions: vec![],
                entities: vec![SceneEntity { frame_id: FRAME.into(), id: "temp_targets".into(), ..Default::default() }],
            },
            temps_shown: false,
            tf: FrameTransforms { transforms },
            arrow,
        }
    }

    /// The obstacles and the target, stamped `ns`.
    pub fn obstacles(&mut self, ns: u64) -> &SceneUpdate {
        for e in &mut self.obstacles.entities {
            e.timestamp = Some(stamp(ns));
        }
        &self.obstacles
    }

    /// Every UAV's frame and the swarm's after a tick.
    pub fn transforms(&mut self, ns: u64, uavs: &[UavRecord]) -> &FrameTransforms {
        let ts = Some(stamp(ns));
        let (mut c, mut v, mut k) = ([0.0; 3], [0.0; 2], 0usize);
        let n = self.tf.transforms.len() - 1;
        for (u, t) in uavs.iter().zip(&mut self.tf.transforms[..n]) {
            let p = u.position;
            let pitch = u.climb_rate.atan2(u.speed.abs().max(1e-9));
            t.timestamp = ts;
            t.translation = Some(v3(p.x, p.y, p.z));
            t.rotation = Some(yaw_pitch(u.heading, pitch));
            if !u.lost {
                (c[0], c[1], c[2], k) = (c[0] + p.x, c[1] + p.y, c[2] + p.z, k + 1);
                (v[0], v[1]) = (v[0] + u.velocity.x, v[1] + u.velocity.y);
            }
        }
        if k == 0 {
            for u in uavs {
                (c[0], c[1], c[2], k) = (c[0] + u.position.x, c[1] + u.position.y, c[2] + u.position.z, k + 1);
            }
        }
        let k = k.max(1) as f64;
        let yaw = if v[0] == 0.0 && v[1] == 0.0 { 0.0 } else { v[1].atan2(v[0]) };
        let swarm = &mut self.tf.transforms[n];
        swarm.timestamp = ts;
        swarm.translation = Some(v3(c[0] / k, c[1] / k, c[2] / k));
        swarm.rotation = Some(yaw_pitch(yaw, 0.0));
        &self.tf
    }

    /// The UAV entities, when one's look changed since the last call (or at the first).
    pub fn uavs(&mut self, ns: u64, uavs: &[UavRecord]) -> Option<&SceneUpdate> {
        let mut changed = false;
        for ((u, e), was) in uavs.iter().zip(&mut self.uavs.entities).zip(&mut self.looks) {
            let look = Look::of(u);
            if *was == Some(look) {
                continue;
            }
            *was = Some(look);
            changed = true;
            let color = match (u.lost, u.mode) {
                (true, _) => GREY,
                (false, Mode::Hierarchical) => ORANGE,
                (false, Mode::Egalitarian) => BLUE,
            };
            e.arrows[0].color = Some(color);
            e.spheres.clear();
            if u.informed {
                let a = self.arrow;
                e.spheres.push(sphere(0.0, 0.0, 0.3 * a, 0.3 * a, RED));
            }
            e.metadata[META_MODE].value = mode_name(u.mode).into();
            e.metadata[META_INFORMED].value = u.informed.to_string();
            e.metadata[META_LOST].value = u.lost.to_string();
        }
        if !changed {
            return None;
        }
        let ts = Some(stamp(ns));
        for e in &mut self.uavs.entities {
            e.timestamp = ts;
        }
        Some(&self.uavs)
    }

    /// The active temporary targets, while any is active and once after the last ended.
    pub fn temp_targets(&mut self, ns: u64, uavs: &[UavRecord]) -> Option<&SceneUpdate> {
        let e = &mut self.temps.entities[0];
        e.spheres.clear();
        e.lines.clear();
        let d = 0.4 * self.arrow;
        let mut points = Vec::new();
        for u in uavs.iter().filter(|u| u.temp_target.active) {
            let (p, t) = (u.position, u.temp_target);
            e.spheres.push(sphere(t.x, t.y, p.z, d, YELLOW));
            points.push(p3(p.x, p.y, p.z));
            points.push(p3(t.x, t.y, p.z));
        }
        let any = !points.is_empty();
        if any {
            e.lines.push(LinePrimitive {
                // LINE_LIST: each pair of points is a segment.
                r#type: 2,
                pose: at(0.0, 0.0, 0.0),
                thickness: 2.0,
                scale_invariant: true,
                points,
                color: Some(YELLOW),
                ..Default::default()
            });
        }
        if !any && !self.temps_shown {
            return None;
        }
        self.temps_shown = any;
        e.timestamp = Some(stamp(ns));
        Some(&self.temps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_pitch_rotates_plus_x_onto_the_velocity() {
        for (yaw, pitch) in [(0.0f64, 0.0f64), (1.0, 0.0), (-2.5, 0.3), (0.7, -0.2)] {
            let q = yaw_pitch(yaw, pitch);
            // Rotate (1, 0, 0) by q.
            let (x, y, z, w) = (q.x, q.y, q.z, q.w);
            let v = [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)];
            let e = [pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin()];
            for k in 0..3 {
                assert!((v[k] - e[k]).abs() < 1e-12, "{yaw} {pitch}: {v:?} vs {e:?}");
            }
        }
    }

    fn uav(i: u32, x: f64, mode: Mode, lost: bool) -> UavRecord {
        let s = columba_world::scenario::load("paper").unwrap();
        let w = columba_world::World::new(&s, 1, columba_world::Variant::Pigeon).unwrap();
        let mut u = UavRecord::of(&w, i as usize, false);
        u.position.x = x;
        u.velocity = super::super::Xyz { x: 1.0, y: 1.0, z: 0.0 };
        u.mode = mode;
        u.lost = lost;
        u
    }

    #[test]
    fn forest_obstacles_are_one_entity_each_and_the_target() {
        let s = columba_world::scenario::load("forest").unwrap();
        let mut b = SceneBuilder::new(&s);
        let o = b.obstacles(5);
        assert_eq!(o.entities.len(), s.cylinders.len() + s.boxes.len() + 1);
        assert_eq!(o.entities.iter().map(|e| e.cylinders.len()).sum::<usize>(), s.cylinders.len());
        assert!(o.entities.iter().all(|e| e.timestamp == Some(stamp(5))));
    }

    #[test]
    fn the_swarm_frame_is_the_centroid_of_the_uavs_not_lost_and_uavs_are_sent_on_change() {
        let s = columba_world::scenario::load("paper").unwrap();
        let mut b = SceneBuilder::new(&s);
        let mut us: Vec<UavRecord> = (0..10).map(|i| uav(i, i as f64, Mode::Egalitarian, false)).collect();
        us[9].lost = true;
        let tf = b.transforms(1_500_000_000, &us);
        assert_eq!(tf.transforms.len(), 11);
        let swarm = tf.transforms.last().unwrap();
        assert_eq!(swarm.child_frame_id, SWARM_FRAME);
        // The mean of 0..=8, the lost UAV left out; course 45°.
        assert_eq!(swarm.translation.unwrap().x, 4.0);
        assert!((swarm.rotation.unwrap().z - (std::f64::consts::FRAC_PI_8).sin()).abs() < 1e-12);
        assert_eq!(tf.transforms[3].child_frame_id, "uav/3");
        assert_eq!(tf.transforms[3].timestamp, Some(Timestamp::new(1, 500_000_000)));
        let first = b.uavs(1, &us).expect("the first tick sends the scene").clone();
        assert_eq!(first.entities.len(), 10);
        assert_eq!(first.entities[9].arrows[0].color, Some(GREY));
        assert!(first.entities.iter().all(|e| e.frame_locked && e.frame_id == e.id));
        assert!(b.uavs(2, &us).is_none(), "nothing changed");
        us[4].mode = Mode::Hierarchical;
        let next = b.uavs(3, &us).expect("a mode changed");
        let e = &next.entities[4];
        assert_eq!((e.arrows[0].color, e.metadata[META_MODE].value.as_str()), (Some(ORANGE), "hierarchical"));
        assert_eq!(next.entities.len(), 10, "always every UAV");
    }

    #[test]
    fn temporary_targets_are_sent_while_active_and_once_after() {
        let s = columba_world::scenario::load("paper").unwrap();
        let mut b = SceneBuilder::new(&s);
        let mut us: Vec<UavRecord> = (0..3).map(|i| uav(i, 0.0, Mode::Egalitarian, false)).collect();
        assert!(b.temp_targets(1, &us).is_none());
        us[1].temp_target = super::super::TempTarget { active: true, x: 5.0, y: 6.0 };
        let t = b.temp_targets(2, &us).unwrap();
        assert_eq!((t.entities[0].spheres.len(), t.entities[0].lines[0].points.len()), (1, 2));
        us[1].temp_target.active = false;
        assert!(b.temp_targets(3, &us).unwrap().entities[0].spheres.is_empty());
        assert!(b.temp_targets(4, &us).is_none());
    }
}
