//! Moving objects: people (torso, head, and two legs whose gait moves them),
//! hospital beds, delivery robots. Every actor walks a closed route at a
//! constant speed, so its state is a pure function of time: agents that run
//! the same scenario see the same world at the same instant.

use std::f64::consts::TAU;

use corridor_perception::geometry::{Vec2, wrap_angle};

/// What an actor is (the ground-truth class).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ActorClass {
    Person,
    Bed,
    Robot,
}

/// A closed polyline walked at constant speed, parameterised by arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    points: Vec<Vec2>,
    /// cumulative length at each point; `cum[0] = 0`, last = loop length
    cum: Vec<f64>,
}

impl Route {
    /// A closed loop through `waypoints` with corners rounded (quadratic
    /// Bézier fillets whose tangent length is at most `corner_radius_m`;
    /// 0 keeps sharp corners — a sudden turn).
    ///
    /// # Panics
    /// With fewer than two distinct waypoints.
    #[must_use]
    pub fn closed(waypoints: &[Vec2], corner_radius_m: f64) -> Self {
        assert!(waypoints.len() >= 2, "a route needs two waypoints");
        let n = waypoints.len();
        let mut pts = Vec::new();
        for i in 0..n {
            let prev = waypoints[(i + n - 1) % n];
            let p = waypoints[i];
            let next = waypoints[(i + 1) % n];
            let (l_in, l_out) = (p.distance(prev), p.distance(next));
            let r = corner_radius_m.min(0.45 * l_in).min(0.45 * l_out);
            if r <= 1e-6 || n == 2 {
                pts.push(p);
                continue;
            }
            let a = p + (prev - p).normalized() * r;
            let b = p + (next - p).normalized() * r;
            const STEPS: usize = 6;
            for k in 0..=STEPS {
                let t = k as f64 / STEPS as f64;
                let q = a * ((1.0 - t) * (1.0 - t)) + p * (2.0 * t * (1.0 - t)) + b * (t * t);
                pts.push(q);
            }
        }
        pts.dedup_by(|a, b| a.distance(*b) < 1e-9);
        let mut cum = vec![0.0];
        for i in 0..pts.len() {
            let d = pts[i].distance(pts[(i + 1) % pts.len()]);
            cum.push(cum[i] + d);
        }
        assert!(
            *cum.last().unwrap_or(&0.0) > 0.0,
            "a route needs two distinct waypoints"
        );
        Self { points: pts, cum }
    }

    /// The loop length.
    #[must_use]
    pub fn length_m(&self) -> f64 {
        *self.cum.last().unwrap_or(&0.0)
    }

    /// Position and heading at arc length `s_m` (taken modulo the length).
    #[must_use]
    pub fn at(&self, s_m: f64) -> (Vec2, f64) {
        let len = self.length_m();
        let s = s_m.rem_euclid(len);
        // binary search for the segment
        let i = match self.cum.binary_search_by(|c| c.total_cmp(&s)) {
            Ok(i) => i.min(self.points.len() - 1),
            Err(i) => i - 1,
        };
        let a = self.points[i];
        let b = self.points[(i + 1) % self.points.len()];
        let seg = self.cum[i + 1] - self.cum[i];
        let t = if seg > 0.0 {
            (s - self.cum[i]) / seg
        } else {
            0.0
        };
        (a + (b - a) * t, (b - a).angle())
    }

    /// The parallel loop `offset_m` to the left of travel (right if negative),
    /// made of offset segments joined at their intersections.
    #[must_use]
    pub fn offset(&self, offset_m: f64) -> Self {
        let n = self.points.len();
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let prev = self.points[(i + n - 1) % n];
            let p = self.points[i];
            let next = self.points[(i + 1) % n];
            let n_in = (p - prev).normalized().perp();
            let n_out = (next - p).normalized().perp();
            let bis = n_in + n_out;
            let cos_half = bis.norm() / 2.0;
            let q = if cos_half > 0.2 {
                p + bis.normalized() * (offset_m / cos_half)
            } else {
                p + n_out * offset_m
            };
            out.push(q);
        }
        Self::closed(&out, 0.0)
    }

    #[must_use]
    pub fn points(&self) -> &[Vec2] {
        &self.points
    }
}

/// The body of a person.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonBody {
    pub height_m: f64,
    /// Torso width across the shoulders and depth front to back.
    pub torso_width_m: f64,
    pub torso_depth_m: f64,
    pub leg_radius_m: f64,
    /// Phase offset of the gait, radians.
    pub gait_phase_rad: f64,
}

/// An actor: one moving object with its route.
#[derive(Debug, Clone, PartialEq)]
pub struct Actor {
    /// Ground-truth id, unique in the scene, >= 1.
    pub id: u32,
    pub class: ActorClass,
    pub route: Route,
    pub speed_mps: f64,
    /// Arc length at t = 0.
    pub start_m: f64,
    /// For people.
    pub body: Option<PersonBody>,
    /// Surface reflectivity in (0, 1].
    pub reflectivity: f64,
}

/// Hospital bed dimensions (footprint and height of the frame).
pub const BED_LENGTH_M: f64 = 2.1;
pub const BED_WIDTH_M: f64 = 1.0;
pub const BED_HEIGHT_M: f64 = 1.0;
/// Delivery robot dimensions.
pub const ROBOT_LENGTH_M: f64 = 0.7;
pub const ROBOT_WIDTH_M: f64 = 0.5;
pub const ROBOT_HEIGHT_M: f64 = 1.0;
/// The bird's-eye box of a person used as ground truth.
pub const PERSON_BOX_LENGTH_M: f64 = 0.45;
pub const PERSON_BOX_WIDTH_M: f64 = 0.6;

/// A solid the LiDAR and cameras see, standing on the floor or above it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solid {
    /// Upright cylinder.
    Cylinder {
        center: Vec2,
        radius_m: f64,
        z_min_m: f64,
        z_max_m: f64,
    },
    /// Box aligned with `yaw_rad` in the floor plane.
    Box {
        center: Vec2,
        yaw_rad: f64,
        half_length_m: f64,
        half_width_m: f64,
        z_min_m: f64,
        z_max_m: f64,
    },
}

impl Solid {
    /// Centre and radius of a circle that contains the footprint.
    #[must_use]
    pub fn bounding_circle(&self) -> (Vec2, f64) {
        match *self {
            Self::Cylinder {
                center, radius_m, ..
            } => (center, radius_m),
            Self::Box {
                center,
                half_length_m,
                half_width_m,
                ..
            } => (center, half_length_m.hypot(half_width_m)),
        }
    }

    #[must_use]
    pub fn z_range_m(&self) -> (f64, f64) {
        match *self {
            Self::Cylinder {
                z_min_m, z_max_m, ..
            }
            | Self::Box {
                z_min_m, z_max_m, ..
            } => (z_min_m, z_max_m),
        }
    }
}

/// One solid of an actor, tagged with the actor's id and reflectivity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    pub actor_id: u32,
    pub solid: Solid,
    pub reflectivity: f64,
}

/// An actor's state at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorState {
    pub id: u32,
    pub class: ActorClass,
    pub position: Vec2,
    pub yaw_rad: f64,
    pub velocity_mps: Vec2,
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    /// Floor positions of the feet (people only).
    pub feet: Vec<Vec2>,
}

impl Actor {
    /// Pose on the route at time `t_s` (seconds since the scenario's start).
    #[must_use]
    pub fn pose_at(&self, t_s: f64) -> (Vec2, f64) {
        self.route.at(self.start_m + self.speed_mps * t_s)
    }

    /// Ground-truth state at `t_s`.
    #[must_use]
    pub fn state_at(&self, t_s: f64) -> ActorState {
        let (position, yaw) = self.pose_at(t_s);
        let velocity = Vec2::from_angle(yaw) * self.speed_mps;
        let (length_m, width_m, height_m) = match self.class {
            ActorClass::Person => (
                PERSON_BOX_LENGTH_M,
                PERSON_BOX_WIDTH_M,
                self.body.map_or(1.75, |b| b.height_m),
            ),
            ActorClass::Bed => (BED_LENGTH_M, BED_WIDTH_M, BED_HEIGHT_M),
            ActorClass::Robot => (ROBOT_LENGTH_M, ROBOT_WIDTH_M, ROBOT_HEIGHT_M),
        };
        let feet = match self.body {
            Some(body) => self
                .legs(t_s, position, yaw, &body)
                .iter()
                .map(|l| l.foot)
                .collect(),
            None => Vec::new(),
        };
        ActorState {
            id: self.id,
            class: self.class,
            position,
            yaw_rad: wrap_angle(yaw),
            velocity_mps: velocity,
            length_m,
            width_m,
            height_m,
            feet,
        }
    }

    fn legs(&self, t_s: f64, position: Vec2, yaw: f64, body: &PersonBody) -> [Leg; 2] {
        let fwd = Vec2::from_angle(yaw);
        let left = fwd.perp();
        // Walking: step length grows with speed; cadence ≈ speed / step.
        let v = self.speed_mps.max(0.0);
        let step_m = (0.45 * v.sqrt() * (body.height_m / 1.75)).clamp(0.0, 0.8);
        let distance_m = self.start_m + v * t_s;
        let phase = if step_m > 0.0 {
            TAU * distance_m / (2.0 * step_m) + body.gait_phase_rad
        } else {
            0.0
        };
        let swing = 0.5 * step_m * phase.sin();
        let hip = 0.09 * body.height_m / 1.75;
        let mk = |side: f64, s: f64| Leg {
            knee: position + left * (side * hip) + fwd * (0.5 * s),
            foot: position + left * (side * hip) + fwd * s,
        };
        [mk(1.0, swing), mk(-1.0, -swing)]
    }

    /// The solids of the actor at `t_s`, appended to `out`.
    pub fn parts_at(&self, t_s: f64, out: &mut Vec<Part>) {
        let (position, yaw) = self.pose_at(t_s);
        let fwd = Vec2::from_angle(yaw);
        let part = |solid| Part {
            actor_id: self.id,
            solid,
            reflectivity: self.reflectivity,
        };
        match self.class {
            ActorClass::Person => {
                let body = self.body.unwrap_or(PersonBody {
                    height_m: 1.75,
                    torso_width_m: 0.42,
                    torso_depth_m: 0.24,
                    leg_radius_m: 0.07,
                    gait_phase_rad: 0.0,
                });
                let h = body.height_m;
                let knee_z = 0.27 * h;
                let hip_z = 0.5 * h;
                for leg in self.legs(t_s, position, yaw, &body) {
                    out.push(part(Solid::Cylinder {
                        center: leg.foot,
                        radius_m: body.leg_radius_m * 0.85,
                        z_min_m: 0.0,
                        z_max_m: knee_z,
                    }));
                    out.push(part(Solid::Cylinder {
                        center: leg.knee,
                        radius_m: body.leg_radius_m,
                        z_min_m: knee_z,
                        z_max_m: hip_z,
                    }));
                }
                out.push(part(Solid::Box {
                    center: position,
                    yaw_rad: yaw,
                    half_length_m: body.torso_depth_m / 2.0,
                    half_width_m: body.torso_width_m / 2.0,
                    z_min_m: hip_z,
                    z_max_m: 0.82 * h,
                }));
                out.push(part(Solid::Cylinder {
                    center: position + fwd * 0.02,
                    radius_m: 0.095,
                    z_min_m: 0.82 * h,
                    z_max_m: h,
                }));
            }
            ActorClass::Bed => {
                let left = fwd.perp();
                let (hl, hw) = (BED_LENGTH_M / 2.0, BED_WIDTH_M / 2.0);
                // frame and mattress
                out.push(part(Solid::Box {
                    center: position,
                    yaw_rad: yaw,
                    half_length_m: hl,
                    half_width_m: hw,
                    z_min_m: 0.38,
                    z_max_m: 0.62,
                }));
                // patient lying on it
                out.push(part(Solid::Box {
                    center: position + fwd * 0.1,
                    yaw_rad: yaw,
                    half_length_m: 0.85,
                    half_width_m: 0.24,
                    z_min_m: 0.62,
                    z_max_m: 0.82,
                }));
                // headboard (front, in the direction of travel) and footboard
                for (dx, top) in [(hl - 0.03, BED_HEIGHT_M), (-(hl - 0.03), 0.9)] {
                    out.push(part(Solid::Box {
                        center: position + fwd * dx,
                        yaw_rad: yaw,
                        half_length_m: 0.03,
                        half_width_m: hw,
                        z_min_m: 0.2,
                        z_max_m: top,
                    }));
                }
                // legs with castors
                for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                    out.push(part(Solid::Cylinder {
                        center: position + fwd * (sx * (hl - 0.12)) + left * (sy * (hw - 0.1)),
                        radius_m: 0.05,
                        z_min_m: 0.0,
                        z_max_m: 0.38,
                    }));
                }
            }
            ActorClass::Robot => {
                out.push(part(Solid::Box {
                    center: position,
                    yaw_rad: yaw,
                    half_length_m: ROBOT_LENGTH_M / 2.0,
                    half_width_m: ROBOT_WIDTH_M / 2.0,
                    z_min_m: 0.05,
                    z_max_m: 0.85,
                }));
                out.push(part(Solid::Cylinder {
                    center: position,
                    radius_m: 0.08,
                    z_min_m: 0.85,
                    z_max_m: ROBOT_HEIGHT_M,
                }));
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Leg {
    knee: Vec2,
    foot: Vec2,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Route {
        Route::closed(
            &[
                Vec2::new(0.0, 0.0),
                Vec2::new(4.0, 0.0),
                Vec2::new(4.0, 4.0),
                Vec2::new(0.0, 4.0),
            ],
            0.0,
        )
    }

    #[test]
    fn route_is_parameterised_by_arc_length() {
        let r = square();
        assert!((r.length_m() - 16.0).abs() < 1e-12);
        let (p, h) = r.at(5.0);
        assert!(
            p.distance(Vec2::new(4.0, 1.0)) < 1e-12
                && (h - std::f64::consts::FRAC_PI_2).abs() < 1e-12
        );
        let (p, _) = r.at(-1.0);
        assert!(p.distance(Vec2::new(0.0, 1.0)) < 1e-12);
        let rounded = Route::closed(r.points(), 1.0);
        assert!(rounded.length_m() < 16.0 && rounded.length_m() > 14.0);
    }

    #[test]
    fn offset_loop_runs_parallel() {
        // counter-clockwise square: left is inside
        let inner = square().offset(0.5);
        assert!((inner.length_m() - 12.0).abs() < 1e-9);
        assert!(inner.points()[0].distance(Vec2::new(0.5, 0.5)) < 1e-9);
    }

    #[test]
    fn a_walking_person_moves_legs_and_has_six_parts() {
        let a = Actor {
            id: 1,
            class: ActorClass::Person,
            route: square(),
            speed_mps: 1.2,
            start_m: 0.5,
            body: Some(PersonBody {
                height_m: 1.75,
                torso_width_m: 0.42,
                torso_depth_m: 0.24,
                leg_radius_m: 0.07,
                gait_phase_rad: 0.0,
            }),
            reflectivity: 0.5,
        };
        let mut parts = Vec::new();
        a.parts_at(0.0, &mut parts);
        assert_eq!(parts.len(), 6);
        let s0 = a.state_at(0.0);
        let s1 = a.state_at(0.25);
        assert_eq!(s0.feet.len(), 2);
        let spread = |s: &ActorState| s.feet[0].distance(s.feet[1]);
        assert!(
            (spread(&s0) - spread(&s1)).abs() > 0.05,
            "gait moves the feet"
        );
        assert!((s1.position.x - (0.5 + 0.3)).abs() < 1e-9);
        assert!((s1.velocity_mps.x - 1.2).abs() < 1e-12);
    }
}
