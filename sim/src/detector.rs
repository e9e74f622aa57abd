//! Camera + 2D detector model: what a YOLOv8-class detector at confidence 0.4
//! would report for a pinhole camera — person, foot (one per visible foot)
//! and bed boxes, with occlusion by depth order, pixel jitter, misses that
//! grow with occlusion, false positives and confidence scores.

use corridor_perception::camera::Camera;
use corridor_perception::geometry::{Vec2, Vec3};
use corridor_proto::v1;

use crate::actors::{ActorClass, ActorState};
use crate::rng::Rng;
use crate::site::Site;

/// Classes the simulated detector reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxClass {
    Person,
    Foot,
    Bed,
    Robot,
}

impl BoxClass {
    #[must_use]
    pub fn to_proto(self) -> v1::DetectionClass {
        match self {
            Self::Person => v1::DetectionClass::Person,
            Self::Foot => v1::DetectionClass::Foot,
            Self::Bed => v1::DetectionClass::Bed,
            Self::Robot => v1::DetectionClass::Robot,
        }
    }

    /// The class of a recorded detection; `None` for unspecified or unknown values.
    #[must_use]
    pub fn from_proto(c: i32) -> Option<Self> {
        match v1::DetectionClass::try_from(c).ok()? {
            v1::DetectionClass::Person => Some(Self::Person),
            v1::DetectionClass::Foot => Some(Self::Foot),
            v1::DetectionClass::Bed => Some(Self::Bed),
            v1::DetectionClass::Robot => Some(Self::Robot),
            v1::DetectionClass::Unspecified => None,
        }
    }
}

/// One simulated detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimDetection {
    pub class: BoxClass,
    pub score: f64,
    /// x_min, y_min, x_max, y_max, pixels.
    pub box_px: [f64; 4],
    /// The actor it belongs to, 0 for a false positive.
    pub ground_truth_id: u32,
}

/// Parameters of the detector model (documented defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorModel {
    /// Miss probability of a fully visible person or bed.
    pub miss_base: f64,
    /// Miss probability of a fully visible foot.
    pub foot_miss_base: f64,
    /// Objects less visible than this are never detected.
    pub min_visible: f64,
    /// Box edge jitter: constant part (px) and part proportional to the box size.
    pub jitter_px: f64,
    pub jitter_fraction: f64,
    /// Mean number of false-positive boxes per image.
    pub false_positives_per_image: f64,
    /// The detector's confidence threshold (YOLOv8 at 0.4 in the paper).
    pub score_threshold: f64,
    /// Camera exposure lag behind the LiDAR trigger.
    pub lag_mean_s: f64,
    pub lag_sd_s: f64,
}

impl Default for DetectorModel {
    fn default() -> Self {
        Self {
            miss_base: 0.02,
            foot_miss_base: 0.08,
            min_visible: 0.3,
            jitter_px: 1.5,
            jitter_fraction: 0.02,
            false_positives_per_image: 0.05,
            score_threshold: 0.4,
            lag_mean_s: 0.004,
            lag_sd_s: 0.001,
        }
    }
}

/// Image-space box of a 3D object with its depth.
#[derive(Debug, Clone, Copy)]
struct Projected {
    box_px: [f64; 4],
    depth_m: f64,
    owner: u32,
}

/// A box on the floor: centre, yaw, half extents, height range.
fn corners(center: Vec2, yaw: f64, hl: f64, hw: f64, z0: f64, z1: f64) -> [Vec3; 8] {
    let f = Vec2::from_angle(yaw);
    let l = f.perp();
    let mut out = [Vec3::default(); 8];
    let mut k = 0;
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            let p = center + f * (sx * hl) + l * (sy * hw);
            for z in [z0, z1] {
                out[k] = Vec3::new(p.x, p.y, z);
                k += 1;
            }
        }
    }
    out
}

fn project_box(camera: &Camera, pts: &[Vec3; 8], owner: u32) -> Option<Projected> {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut depth = 0.0;
    for p in pts {
        let (u, v, d) = camera.project(*p)?;
        b[0] = b[0].min(u);
        b[1] = b[1].min(v);
        b[2] = b[2].max(u);
        b[3] = b[3].max(v);
        depth += d / 8.0;
    }
    Some(Projected {
        box_px: b,
        depth_m: depth,
        owner,
    })
}

/// Colours of the flat-shaded camera image ([`render_image`]): each class in
/// its own channel, so a detector trained on them (or the generated test
/// model, which reads one class per channel) can find it.
pub const IMAGE_BACKGROUND_RGB: [u8; 3] = [100, 100, 100];
pub const IMAGE_PERSON_RGB: [u8; 3] = [230, 40, 40];
pub const IMAGE_FOOT_RGB: [u8; 3] = [40, 230, 40];
pub const IMAGE_BED_RGB: [u8; 3] = [40, 40, 230];
pub const IMAGE_ROBOT_RGB: [u8; 3] = [200, 200, 40];
pub const IMAGE_PILLAR_RGB: [u8; 3] = [80, 80, 80];

/// A flat-shaded picture of what `camera` sees: every actor's box (and each
/// person's feet) filled in its class colour, pillars in grey, nearest on
/// top, over a grey background. `(width, height, rgb)`, row-major RGB8. An
/// image source for image detectors (the ONNX path); the simulator's own
/// detector model ([`detect`]) needs none.
#[must_use]
pub fn render_image(camera: &Camera, site: &Site, states: &[ActorState]) -> (u32, u32, Vec<u8>) {
    let (w, h) = (camera.intrinsics.width_px, camera.intrinsics.height_px);
    let mut rgb: Vec<u8> = IMAGE_BACKGROUND_RGB.repeat(w as usize * h as usize);
    // (depth, box, colour); a person's feet sort just in front of them
    let mut shapes: Vec<(f64, [f64; 4], [u8; 3])> = Vec::new();
    for s in states {
        let (colour, hl, hw) = match s.class {
            ActorClass::Person => (IMAGE_PERSON_RGB, 0.25, 0.25),
            ActorClass::Bed => (IMAGE_BED_RGB, s.length_m / 2.0, s.width_m / 2.0),
            ActorClass::Robot => (IMAGE_ROBOT_RGB, s.length_m / 2.0, s.width_m / 2.0),
        };
        let body = corners(s.position, s.yaw_rad, hl, hw, 0.0, s.height_m);
        let Some(p) = project_box(camera, &body, s.id) else {
            continue;
        };
        shapes.push((p.depth_m, p.box_px, colour));
        for foot in &s.feet {
            let c = corners(*foot, s.yaw_rad, 0.13, 0.06, 0.0, 0.12);
            if let Some(f) = project_box(camera, &c, s.id) {
                shapes.push((p.depth_m - 1e-3, f.box_px, IMAGE_FOOT_RGB));
            }
        }
    }
    for pillar in &site.pillars {
        let c = Vec2::new(pillar.center[0], pillar.center[1]);
        let r = pillar.radius_m;
        if let Some(p) = project_box(camera, &corners(c, 0.0, r, r, 0.0, pillar.height_m), 0) {
            shapes.push((p.depth_m, p.box_px, IMAGE_PILLAR_RGB));
        }
    }
    shapes.sort_by(|a, b| b.0.total_cmp(&a.0)); // far first
    for (_, b, colour) in shapes {
        let c = clip(&b, f64::from(w), f64::from(h));
        let (x0, y0) = (c[0].max(0.0) as usize, c[1].max(0.0) as usize);
        let (x1, y1) = (c[2].max(0.0) as usize, c[3].max(0.0) as usize);
        for y in y0..y1.min(h as usize) {
            let row = y * w as usize * 3;
            for x in x0..x1.min(w as usize) {
                rgb[row + x * 3..row + x * 3 + 3].copy_from_slice(&colour);
            }
        }
    }
    (w, h, rgb)
}

fn area(b: &[f64; 4]) -> f64 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

fn clip(b: &[f64; 4], w: f64, h: f64) -> [f64; 4] {
    [b[0].max(0.0), b[1].max(0.0), b[2].min(w), b[3].min(h)]
}

/// Fraction of `target` not covered by nearer occluders (8×8 samples).
fn visible_fraction(target: &Projected, occluders: &[Projected]) -> f64 {
    const N: usize = 8;
    let b = target.box_px;
    let mut visible = 0;
    for i in 0..N {
        for j in 0..N {
            let u = b[0] + (b[2] - b[0]) * (i as f64 + 0.5) / N as f64;
            let v = b[1] + (b[3] - b[1]) * (j as f64 + 0.5) / N as f64;
            let hidden = occluders.iter().any(|o| {
                o.owner != target.owner
                    && o.depth_m < target.depth_m - 0.2
                    && u >= o.box_px[0]
                    && u <= o.box_px[2]
                    && v >= o.box_px[1]
                    && v <= o.box_px[3]
            });
            if !hidden {
                visible += 1;
            }
        }
    }
    f64::from(visible) / (N * N) as f64
}

/// What the detector reports for one image of `camera` with the actors in
/// `states` (at the image's exposure instant).
#[must_use]
pub fn detect(
    camera: &Camera,
    site: &Site,
    states: &[ActorState],
    model: &DetectorModel,
    rng: &mut Rng,
) -> Vec<SimDetection> {
    let (w, h) = (
        f64::from(camera.intrinsics.width_px),
        f64::from(camera.intrinsics.height_px),
    );
    let mut targets: Vec<(BoxClass, Projected)> = Vec::new();
    let mut occluders: Vec<Projected> = Vec::new();
    for s in states {
        let (class, hl, hw) = match s.class {
            ActorClass::Person => (BoxClass::Person, 0.25, 0.25),
            ActorClass::Bed => (BoxClass::Bed, s.length_m / 2.0, s.width_m / 2.0),
            ActorClass::Robot => (BoxClass::Robot, s.length_m / 2.0, s.width_m / 2.0),
        };
        let Some(p) = project_box(
            camera,
            &corners(s.position, s.yaw_rad, hl, hw, 0.0, s.height_m),
            s.id,
        ) else {
            continue;
        };
        occluders.push(p);
        targets.push((class, p));
        for foot in &s.feet {
            let c = corners(*foot, s.yaw_rad, 0.13, 0.06, 0.0, 0.12);
            if let Some(p) = project_box(camera, &c, s.id) {
                targets.push((BoxClass::Foot, p));
            }
        }
    }
    for pillar in &site.pillars {
        let c = Vec2::new(pillar.center[0], pillar.center[1]);
        let r = pillar.radius_m;
        if let Some(p) = project_box(camera, &corners(c, 0.0, r, r, 0.0, pillar.height_m), 0) {
            occluders.push(p);
        }
    }

    let mut out = Vec::new();
    for (class, t) in &targets {
        let full = area(&t.box_px);
        let clipped = clip(&t.box_px, w, h);
        if full <= 0.0 || area(&clipped) < 0.35 * full || clipped[3] - clipped[1] < 6.0 {
            continue; // out of the image or mostly cut off
        }
        let vis = visible_fraction(t, &occluders) * area(&clipped) / full;
        if vis < model.min_visible {
            continue;
        }
        let base = if *class == BoxClass::Foot {
            model.foot_miss_base
        } else {
            model.miss_base
        };
        if rng.chance(base + 0.9 * (1.0 - vis).powi(2)) {
            continue;
        }
        let size = (clipped[2] - clipped[0]).max(clipped[3] - clipped[1]);
        let sd = model.jitter_px + model.jitter_fraction * size;
        let mut b = [
            clipped[0] + rng.normal(0.0, sd),
            clipped[1] + rng.normal(0.0, sd),
            clipped[2] + rng.normal(0.0, sd),
            clipped[3] + rng.normal(0.0, sd),
        ];
        b = clip(&b, w, h);
        if b[2] - b[0] < 2.0 || b[3] - b[1] < 2.0 {
            continue;
        }
        let score = (0.5 + 0.45 * vis + rng.normal(0.0, 0.05)).clamp(0.0, 0.99);
        if score < model.score_threshold {
            continue;
        }
        out.push(SimDetection {
            class: *class,
            score,
            box_px: b,
            ground_truth_id: t.owner,
        });
    }
    for _ in 0..rng.poisson(model.false_positives_per_image) {
        let bh = rng.range(60.0, 400.0);
        let bw = bh * rng.range(0.3, 0.6);
        let x = rng.range(0.0, w - bw);
        let y = rng.range(h * 0.2, h - bh).max(0.0);
        out.push(SimDetection {
            class: if rng.chance(0.8) {
                BoxClass::Person
            } else {
                BoxClass::Foot
            },
            score: rng.range(model.score_threshold, 0.6),
            box_px: [x, y, x + bw, y + bh],
            ground_truth_id: 0,
        });
    }
    out
}

/// The contract's message for one image's detections.
#[must_use]
pub fn to_detection_frame(
    node_id: &str,
    camera_id: &str,
    node_capture_unix_ns: i64,
    frame_index: u64,
    detections: &[SimDetection],
) -> v1::DetectionFrame {
    v1::DetectionFrame {
        node_id: node_id.to_owned(),
        camera_id: camera_id.to_owned(),
        node_capture_unix_ns,
        detections: detections
            .iter()
            .map(|d| v1::Detection2 {
                detection_class: d.class.to_proto() as i32,
                score: d.score,
                r#box: Some(v1::BoundingBox2 {
                    x_min_px: d.box_px[0],
                    y_min_px: d.box_px[1],
                    x_max_px: d.box_px[2],
                    y_max_px: d.box_px[3],
                }),
                ground_truth_id: d.ground_truth_id,
            })
            .collect(),
        frame_index,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{ScenarioSpec, Scene};

    #[test]
    fn people_in_view_are_detected_with_their_feet_and_occlusion_hides_some() {
        let scene = Scene::build(
            Site::hospital_hall(),
            ScenarioSpec::named("nine-people", 1).unwrap(),
        )
        .unwrap();
        let model = DetectorModel::default();
        let mut persons = 0;
        let mut feet = 0;
        let mut fps = 0;
        let mut frames = 0;
        for k in 0..50 {
            let t = f64::from(k) * 0.1;
            let states = scene.states_at(t);
            for node in &scene.site.nodes {
                for cam in node.cameras() {
                    frames += 1;
                    let d = detect(
                        &cam,
                        &scene.site,
                        &states,
                        &model,
                        &mut Rng::derive(1, &[k as u64]),
                    );
                    for x in &d {
                        assert!(x.box_px[0] < x.box_px[2] && x.box_px[1] < x.box_px[3]);
                        assert!(
                            x.box_px[0] >= 0.0 && x.box_px[2] <= 1920.0 && x.box_px[3] <= 1200.0
                        );
                        assert!(x.score >= 0.4 && x.score < 1.0);
                        match (x.class, x.ground_truth_id) {
                            (_, 0) => fps += 1,
                            (BoxClass::Person, _) => persons += 1,
                            (BoxClass::Foot, _) => feet += 1,
                            _ => {}
                        }
                    }
                }
            }
        }
        // Four cameras over nine people: on average a few people per image.
        let per_image = f64::from(persons) / f64::from(frames);
        assert!(
            per_image > 1.0 && per_image < 9.0,
            "{per_image} persons per image"
        );
        assert!(feet > persons / 2, "{feet} feet for {persons} persons");
        assert!(fps < frames / 5);
    }

    #[test]
    fn a_person_straight_ahead_projects_where_expected() {
        let site = Site::hospital_hall();
        let node = &site.nodes[0];
        let cam = &node.cameras()[0];
        let state = ActorState {
            id: 7,
            class: ActorClass::Person,
            position: Vec2::new(6.0, 2.0),
            yaw_rad: 0.0,
            velocity_mps: Vec2::default(),
            length_m: 0.45,
            width_m: 0.6,
            height_m: 1.75,
            feet: vec![],
        };
        let model = DetectorModel {
            miss_base: 0.0,
            false_positives_per_image: 0.0,
            ..DetectorModel::default()
        };
        let d = detect(cam, &site, &[state], &model, &mut Rng::new(3));
        assert_eq!(d.len(), 1);
        let (u, v, _) = cam.project(Vec3::new(6.0, 2.0, 0.0)).unwrap();
        let b = d[0].box_px;
        assert!(
            u > b[0] && u < b[2],
            "foot point inside the box horizontally"
        );
        assert!(
            (v - b[3]).abs() < 40.0,
            "box bottom near the ground contact"
        );
    }
}
