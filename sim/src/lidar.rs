//! Ray-cast LiDAR: one ray per ring and azimuth column against the floor,
//! ceiling, walls, pillars and every actor's solids.
//!
//! The node is static, so everything that does not move is cast once when
//! the rig is built: each ray's direction in `map`, its azimuth bin, and its
//! nearest static hit. A frame then only bins the moving solids by azimuth
//! (as seen from the sensor) and tests each ray against the few solids in its
//! bin.

use std::f64::consts::TAU;

use corridor_perception::geometry::{Iso3, LidarGeometry, Vec2, Vec3};
use corridor_proto::v1;

use crate::actors::{Part, Solid};
use crate::rng::Rng;
use crate::site::{NodeConfig, Site};

/// Azimuth bins used to cull solids per ray (0.25° each).
const BINS: usize = 1440;
/// Reflectivity of the static surfaces.
const FLOOR_REFLECTIVITY: f64 = 0.25;
const CEILING_REFLECTIVITY: f64 = 0.35;
const WALL_REFLECTIVITY: f64 = 0.5;
const PILLAR_REFLECTIVITY: f64 = 0.45;
/// Rays parallel to a surface within this never hit it.
const EPS: f64 = 1e-9;

/// Measurement noise of the simulated LiDAR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarNoise {
    /// Gaussian range noise, 1 σ.
    pub range_sd_m: f64,
    /// Probability that a return is lost.
    pub dropout: f64,
}

impl Default for LidarNoise {
    /// ±2 cm (the Helios data sheet) and 0.2 % dropout.
    fn default() -> Self {
        Self {
            range_sd_m: 0.02,
            dropout: 0.002,
        }
    }
}

/// One LiDAR return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarPoint {
    /// Position in the `lidar` frame.
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    /// 0..255.
    pub intensity: f32,
    pub ring: u16,
    /// Column azimuth in the `lidar` frame, [0, 2π).
    pub azimuth_rad: f32,
    pub range_m: f32,
    /// Ground-truth actor id, 0 for static background.
    pub ground_truth_id: u32,
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f64,
    /// |cos| of the incidence angle.
    cos_incidence: f64,
    reflectivity: f64,
    id: u32,
}

const NO_HIT: Hit = Hit {
    t: f64::INFINITY,
    cos_incidence: 0.0,
    reflectivity: 0.0,
    id: 0,
};

/// A LiDAR placed in a site, with its static hits precomputed.
#[derive(Debug, Clone)]
pub struct LidarRig {
    pub node_id: String,
    pub geometry: LidarGeometry,
    pub lidar_to_map: Iso3,
    origin: Vec3,
    /// Per ray (column-major: column outer, ring inner): map direction.
    dirs: Vec<Vec3>,
    /// Per ray: unit direction in the lidar frame.
    sensor_dirs: Vec<[f32; 3]>,
    bins: Vec<u16>,
    statics: Vec<Hit>,
    col_azimuth_rad: Vec<f64>,
}

impl LidarRig {
    /// Builds the rig of `node` in `site`.
    #[must_use]
    pub fn new(site: &Site, node: &NodeConfig) -> Self {
        let geometry = node.lidar_geometry();
        let lidar_to_map = node.lidar_to_map();
        let origin = lidar_to_map.translation;
        let cols = geometry.columns();
        let rings = geometry.rings();
        let col_azimuth_rad: Vec<f64> = (0..cols).map(|c| c as f64 * TAU / cols as f64).collect();
        let mut dirs = Vec::with_capacity(cols * rings);
        let mut bins = Vec::with_capacity(cols * rings);
        let mut statics = Vec::with_capacity(cols * rings);
        let mut sensor_dirs = Vec::with_capacity(cols * rings);
        for &az in &col_azimuth_rad {
            let (sa, ca) = az.sin_cos();
            for &el in &geometry.ring_elevations_rad {
                let (se, ce) = el.sin_cos();
                sensor_dirs.push([(ce * ca) as f32, (ce * sa) as f32, se as f32]);
                let d = lidar_to_map.apply_vector(Vec3::new(ce * ca, ce * sa, se));
                dirs.push(d);
                bins.push(bin_of(d.y.atan2(d.x)));
                statics.push(static_hit(site, origin, d));
            }
        }
        Self {
            node_id: node.id.clone(),
            geometry,
            lidar_to_map,
            origin,
            dirs,
            sensor_dirs,
            bins,
            statics,
            col_azimuth_rad,
        }
    }

    /// The sensor's position in `map`.
    #[must_use]
    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// Casts every ray against the static scene and `parts`.
    #[must_use]
    pub fn scan(&self, parts: &[Part], noise: &LidarNoise, rng: &mut Rng) -> Vec<LidarPoint> {
        let index = BinIndex::build(self.origin.xy(), parts);
        let rings = self.geometry.rings();
        let (min_r, max_r) = (self.geometry.min_range_m, self.geometry.max_range_m);
        let mut out = Vec::with_capacity(self.dirs.len());
        for (ray, (&d, &bin)) in self.dirs.iter().zip(&self.bins).enumerate() {
            let mut best = self.statics[ray];
            for &pi in index.candidates(bin) {
                let p = &parts[pi as usize];
                if let Some((t, cos)) = intersect(&p.solid, self.origin, d)
                    && t < best.t
                {
                    best = Hit {
                        t,
                        cos_incidence: cos,
                        reflectivity: p.reflectivity,
                        id: p.actor_id,
                    };
                }
            }
            if !best.t.is_finite() {
                continue;
            }
            if noise.dropout > 0.0 && rng.chance(noise.dropout) {
                continue;
            }
            let r = if noise.range_sd_m > 0.0 {
                best.t + rng.normal(0.0, noise.range_sd_m)
            } else {
                best.t
            };
            if !(min_r..=max_r).contains(&r) {
                continue;
            }
            let ring = ray % rings;
            let col = ray / rings;
            let [dx, dy, dz] = self.sensor_dirs[ray];
            let rf = r as f32;
            let intensity = 255.0 * best.reflectivity * (0.3 + 0.7 * best.cos_incidence);
            out.push(LidarPoint {
                x_m: rf * dx,
                y_m: rf * dy,
                z_m: rf * dz,
                intensity: intensity as f32,
                ring: ring as u16,
                azimuth_rad: self.col_azimuth_rad[col] as f32,
                range_m: r as f32,
                ground_truth_id: best.id,
            });
        }
        out
    }
}

/// The contract's message for a scan.
#[must_use]
pub fn to_point_cloud(
    node_id: &str,
    node_capture_unix_ns: i64,
    frame_index: u64,
    points: &[LidarPoint],
    with_ground_truth: bool,
) -> v1::PointCloud {
    v1::PointCloud {
        node_id: node_id.to_owned(),
        node_capture_unix_ns,
        x_m: points.iter().map(|p| p.x_m).collect(),
        y_m: points.iter().map(|p| p.y_m).collect(),
        z_m: points.iter().map(|p| p.z_m).collect(),
        intensity: points.iter().map(|p| p.intensity).collect(),
        ring: points.iter().map(|p| u32::from(p.ring)).collect(),
        azimuth_rad: points.iter().map(|p| p.azimuth_rad).collect(),
        range_m: points.iter().map(|p| p.range_m).collect(),
        ground_truth_id: if with_ground_truth {
            points.iter().map(|p| p.ground_truth_id).collect()
        } else {
            Vec::new()
        },
        frame_index,
    }
}

fn bin_of(azimuth_rad: f64) -> u16 {
    let b = (azimuth_rad.rem_euclid(TAU) / TAU * BINS as f64) as usize;
    b.min(BINS - 1) as u16
}

/// Solids per azimuth bin, as seen from the sensor (compressed rows).
struct BinIndex {
    start: Vec<u32>,
    items: Vec<u32>,
}

impl BinIndex {
    fn build(origin: Vec2, parts: &[Part]) -> Self {
        let spans: Vec<(usize, usize)> = parts
            .iter()
            .map(|p| {
                let (c, r) = p.solid.bounding_circle();
                let to = c - origin;
                let dist = to.norm();
                if dist <= r + 0.05 {
                    return (0, BINS); // around the sensor: every bin
                }
                let half = (r / dist).min(1.0).asin() + TAU / BINS as f64;
                let az = to.angle();
                let lo = ((az - half).rem_euclid(TAU) / TAU * BINS as f64).floor() as usize % BINS;
                let width = ((2.0 * half) / TAU * BINS as f64).ceil() as usize + 1;
                (lo, width.min(BINS))
            })
            .collect();
        let mut count = vec![0_u32; BINS + 1];
        for &(lo, w) in &spans {
            for k in 0..w {
                count[(lo + k) % BINS + 1] += 1;
            }
        }
        for b in 0..BINS {
            count[b + 1] += count[b];
        }
        let mut fill = count.clone();
        let mut items = vec![0_u32; count[BINS] as usize];
        for (i, &(lo, w)) in spans.iter().enumerate() {
            for k in 0..w {
                let b = (lo + k) % BINS;
                items[fill[b] as usize] = i as u32;
                fill[b] += 1;
            }
        }
        Self {
            start: count,
            items,
        }
    }

    fn candidates(&self, bin: u16) -> &[u32] {
        let b = bin as usize;
        &self.items[self.start[b] as usize..self.start[b + 1] as usize]
    }
}

fn static_hit(site: &Site, o: Vec3, d: Vec3) -> Hit {
    let mut best = NO_HIT;
    let mut take = |t: f64, cos: f64, refl: f64| {
        if t > EPS && t < best.t {
            best = Hit {
                t,
                cos_incidence: cos,
                reflectivity: refl,
                id: 0,
            };
        }
    };
    if d.z < -EPS {
        take(-o.z / d.z, d.z.abs(), FLOOR_REFLECTIVITY);
    }
    if let Some(h) = site.ceiling_height_m
        && d.z > EPS
    {
        take((h - o.z) / d.z, d.z.abs(), CEILING_REFLECTIVITY);
    }
    for w in &site.walls {
        let a = Vec2::new(w.from[0], w.from[1]);
        let b = Vec2::new(w.to[0], w.to[1]);
        if let Some((t, cos)) = ray_wall(o, d, a, b, w.height_m) {
            take(t, cos, WALL_REFLECTIVITY);
        }
    }
    for p in &site.pillars {
        let solid = Solid::Cylinder {
            center: Vec2::new(p.center[0], p.center[1]),
            radius_m: p.radius_m,
            z_min_m: 0.0,
            z_max_m: p.height_m,
        };
        if let Some((t, cos)) = intersect(&solid, o, d) {
            take(t, cos, PILLAR_REFLECTIVITY);
        }
    }
    best
}

fn ray_wall(o: Vec3, d: Vec3, a: Vec2, b: Vec2, height_m: f64) -> Option<(f64, f64)> {
    let dxy = d.xy();
    let ab = b - a;
    let denom = dxy.cross(ab);
    if denom.abs() < EPS {
        return None;
    }
    let ao = a - o.xy();
    let t = ao.cross(ab) / denom;
    let u = ao.cross(dxy) / denom;
    if t <= EPS || !(0.0..=1.0).contains(&u) {
        return None;
    }
    let z = o.z + t * d.z;
    if !(0.0..=height_m).contains(&z) {
        return None;
    }
    let n = ab.perp().normalized();
    Some((t, (dxy.dot(n)).abs()))
}

/// Nearest intersection of the ray o + t·d (|d| = 1) with a solid: (t, |cos
/// incidence|).
fn intersect(solid: &Solid, o: Vec3, d: Vec3) -> Option<(f64, f64)> {
    match *solid {
        Solid::Cylinder {
            center,
            radius_m,
            z_min_m,
            z_max_m,
        } => {
            let mut best: Option<(f64, f64)> = None;
            let f = o.xy() - center;
            let a = d.x * d.x + d.y * d.y;
            if a > EPS {
                let b = 2.0 * (f.x * d.x + f.y * d.y);
                let c = f.dot(f) - radius_m * radius_m;
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 && c > 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    let z = o.z + t * d.z;
                    if t > EPS && z >= z_min_m && z <= z_max_m {
                        let n = (f + d.xy() * t) * (1.0 / radius_m);
                        best = Some((t, (n.x * d.x + n.y * d.y).abs()));
                    }
                }
            }
            // top cap, seen from above
            if d.z < -EPS && o.z > z_max_m {
                let t = (z_max_m - o.z) / d.z;
                let q = f + d.xy() * t;
                if q.dot(q) <= radius_m * radius_m && best.is_none_or(|(bt, _)| t < bt) {
                    best = Some((t, d.z.abs()));
                }
            }
            best
        }
        Solid::Box {
            center,
            yaw_rad,
            half_length_m,
            half_width_m,
            z_min_m,
            z_max_m,
        } => {
            // into the box frame
            let (s, c) = yaw_rad.sin_cos();
            let rel = o.xy() - center;
            let ox = c * rel.x + s * rel.y;
            let oy = -s * rel.x + c * rel.y;
            let dx = c * d.x + s * d.y;
            let dy = -s * d.x + c * d.y;
            let mut t_near = f64::NEG_INFINITY;
            let mut t_far = f64::INFINITY;
            let mut axis = 0;
            for (k, (oo, dd, lo, hi)) in [
                (ox, dx, -half_length_m, half_length_m),
                (oy, dy, -half_width_m, half_width_m),
                (o.z, d.z, z_min_m, z_max_m),
            ]
            .into_iter()
            .enumerate()
            {
                if dd.abs() < EPS {
                    if oo < lo || oo > hi {
                        return None;
                    }
                    continue;
                }
                let (mut t0, mut t1) = ((lo - oo) / dd, (hi - oo) / dd);
                if t0 > t1 {
                    std::mem::swap(&mut t0, &mut t1);
                }
                if t0 > t_near {
                    t_near = t0;
                    axis = k;
                }
                t_far = t_far.min(t1);
            }
            if t_near > t_far || t_near <= EPS {
                return None;
            }
            let cos = match axis {
                0 => dx.abs(),
                1 => dy.abs(),
                _ => d.z.abs(),
            };
            Some((t_near, cos))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{ScenarioSpec, Scene};

    #[test]
    fn a_ray_hits_the_nearest_surface() {
        let o = Vec3::new(0.0, 0.0, 1.0);
        let d = Vec3::new(1.0, 0.0, 0.0);
        let cyl = Solid::Cylinder {
            center: Vec2::new(5.0, 0.0),
            radius_m: 0.5,
            z_min_m: 0.0,
            z_max_m: 2.0,
        };
        let (t, cos) = intersect(&cyl, o, d).unwrap();
        assert!((t - 4.5).abs() < 1e-12 && (cos - 1.0).abs() < 1e-12);
        let bx = Solid::Box {
            center: Vec2::new(3.0, 0.0),
            yaw_rad: std::f64::consts::FRAC_PI_2,
            half_length_m: 0.5,
            half_width_m: 0.25,
            z_min_m: 0.5,
            z_max_m: 1.5,
        };
        let (t, _) = intersect(&bx, o, d).unwrap();
        assert!((t - 2.75).abs() < 1e-12, "rotated box: {t}");
        let low = Solid::Box {
            center: Vec2::new(3.0, 0.0),
            yaw_rad: 0.0,
            half_length_m: 0.5,
            half_width_m: 0.5,
            z_min_m: 0.0,
            z_max_m: 0.5,
        };
        assert!(intersect(&low, o, d).is_none(), "passes over a low box");
        // From above onto a cylinder's top.
        let down = Vec3::new(0.0, 0.0, -1.0);
        let (t, _) = intersect(&cyl, Vec3::new(5.1, 0.0, 3.0), down).unwrap();
        assert!((t - 1.0).abs() < 1e-12);
    }

    #[test]
    fn helios_scan_of_the_hall_sees_people_and_background() {
        let scene = Scene::build(
            crate::site::Site::hospital_hall(),
            ScenarioSpec::named("nine-people", 1).unwrap(),
        )
        .unwrap();
        let node = &scene.site.nodes[0];
        let rig = LidarRig::new(&scene.site, node);
        let parts = scene.parts_at(0.0);
        let pts = rig.scan(&parts, &LidarNoise::default(), &mut Rng::new(1));
        // Indoors nearly every ray returns.
        assert!(pts.len() > 55_000, "{} points", pts.len());
        let on_people = pts.iter().filter(|p| p.ground_truth_id != 0).count();
        assert!(on_people > 500, "{on_people} points on people");
        // Noise-free points lie on their rays: range equals |xyz|.
        let exact = rig.scan(
            &parts,
            &LidarNoise {
                range_sd_m: 0.0,
                dropout: 0.0,
            },
            &mut Rng::new(1),
        );
        for p in exact.iter().step_by(97) {
            let n = (p.x_m * p.x_m + p.y_m * p.y_m + p.z_m * p.z_m).sqrt();
            assert!((n - p.range_m).abs() < 1e-3);
            // floor points are at z = 0 in map
            if p.ground_truth_id == 0 {
                let m = rig.lidar_to_map.apply(Vec3::new(
                    f64::from(p.x_m),
                    f64::from(p.y_m),
                    f64::from(p.z_m),
                ));
                assert!(m.z > -1e-3 && m.z < 3.2 + 1e-3);
            }
        }
        // Culling is exact: a brute-force cast of the same rays agrees.
        let brute = |ray: usize| {
            let mut best = rig.statics[ray].t;
            for p in &parts {
                if let Some((t, _)) = intersect(&p.solid, rig.origin, rig.dirs[ray]) {
                    best = best.min(t);
                }
            }
            best
        };
        let res = rig.geometry.horizontal_resolution_rad;
        let by_ray: std::collections::HashMap<(usize, usize), f32> = exact
            .iter()
            .map(|p| {
                (
                    (
                        usize::from(p.ring),
                        (f64::from(p.azimuth_rad) / res).round() as usize,
                    ),
                    p.range_m,
                )
            })
            .collect();
        let mut k = 0;
        for ray in (0..rig.dirs.len()).step_by(13) {
            let want = brute(ray);
            let key = (ray % rig.geometry.rings(), ray / rig.geometry.rings());
            if let Some(&got) = by_ray.get(&key) {
                assert!(
                    (f64::from(got) - want).abs() < 1e-3,
                    "ray {ray}: {got} vs {want}"
                );
                k += 1;
            } else {
                assert!(
                    !want.is_finite() || want > rig.geometry.max_range_m,
                    "ray {ray} lost"
                );
            }
        }
        assert!(k > 3000);
    }
}

#[cfg(test)]
mod fidelity {
    //! The paper's failure modes must be possible in the simulated data.
    use super::*;
    use crate::render::{RenderOptions, Renderer};
    use crate::scenario::{ScenarioSpec, Scene};

    /// On the low rings that cut a walker's legs, the legs appear as separate
    /// runs of returns (the scan-pattern clustering must re-join them).
    #[test]
    fn legs_split_into_two_segments_on_low_rings() {
        let scene = Scene::build(
            crate::site::Site::hospital_hall(),
            ScenarioSpec::named("four-people", 3).unwrap(),
        )
        .unwrap();
        let r = Renderer::new(scene, RenderOptions::default());
        let to_map = r.rig(0).lidar_to_map;
        let mut split = 0;
        let mut seen = 0;
        for k in (0..100).step_by(5) {
            let nf = r.node_frame(0, k);
            let mut runs: std::collections::BTreeMap<(u32, u16), Vec<u32>> = Default::default();
            let res = r.rig(0).geometry.horizontal_resolution_rad;
            for p in &nf.points {
                let m = to_map.apply(Vec3::new(
                    f64::from(p.x_m),
                    f64::from(p.y_m),
                    f64::from(p.z_m),
                ));
                if p.ground_truth_id != 0 && m.z < 0.35 {
                    runs.entry((p.ground_truth_id, p.ring))
                        .or_default()
                        .push((f64::from(p.azimuth_rad) / res).round() as u32);
                }
            }
            for cols in runs.values_mut() {
                cols.sort_unstable();
                if cols.len() < 3 {
                    continue;
                }
                seen += 1;
                if cols.windows(2).any(|w| w[1] - w[0] > 2) {
                    split += 1;
                }
            }
        }
        assert!(seen > 10, "legs seen on {seen} ring cuts");
        assert!(
            split * 4 > seen,
            "legs split in {split} of {seen} ring cuts"
        );
    }

    /// People hide each other: some walkers lose most of the returns they
    /// would give if they were alone in the hall.
    #[test]
    fn people_occlude_each_other() {
        let scene = Scene::build(
            crate::site::Site::hospital_hall(),
            ScenarioSpec::named("nine-people", 1).unwrap(),
        )
        .unwrap();
        let rig = LidarRig::new(&scene.site, &scene.site.nodes[0]);
        let exact = LidarNoise {
            range_sd_m: 0.0,
            dropout: 0.0,
        };
        let mut hidden = std::collections::BTreeSet::new();
        for k in (0..300).step_by(10) {
            let t = f64::from(k) * 0.1;
            let parts = scene.parts_at(t);
            let all = rig.scan(&parts, &exact, &mut Rng::new(0));
            for a in &scene.actors {
                let alone: Vec<Part> = parts
                    .iter()
                    .copied()
                    .filter(|p| p.actor_id == a.id)
                    .collect();
                let n_alone = rig
                    .scan(&alone, &exact, &mut Rng::new(0))
                    .iter()
                    .filter(|p| p.ground_truth_id == a.id)
                    .count();
                let n_crowd = all.iter().filter(|p| p.ground_truth_id == a.id).count();
                if n_alone > 50 && n_crowd * 2 < n_alone {
                    hidden.insert(a.id);
                }
            }
        }
        assert!(
            hidden.len() >= 2,
            "people ever half hidden by others: {hidden:?}"
        );
    }
}
