//! Scenarios: who walks where. The three of the paper (`nine-people`,
//! `four-people`, `three-people-bed`) and custom ones from parameters; all
//! generated from a seed, deterministically.

use corridor_perception::geometry::Vec2;

use crate::actors::{
    Actor, ActorClass, BED_LENGTH_M, BED_WIDTH_M, PersonBody, ROBOT_LENGTH_M, ROBOT_WIDTH_M, Route,
};
use crate::rng::Rng;
use crate::site::Site;

/// The paper's scenarios by name.
pub const SCENARIOS: [&str; 3] = ["nine-people", "four-people", "three-people-bed"];

/// The start of simulated time in recordings: 2026-01-01T00:00:00Z.
pub const DEFAULT_START_UNIX_NS: i64 = 1_767_225_600_000_000_000;

/// What to put in a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSpec {
    /// A name from [`SCENARIOS`] or "custom".
    pub name: String,
    /// People in all, including one pusher per bed.
    pub people: usize,
    pub beds: usize,
    pub robots: usize,
    /// Walk side by side in groups (group sizes, summing to at most the
    /// walkers that push no bed).
    pub groups: Vec<usize>,
    pub seed: u64,
    /// Walkers keep at least this centre-to-centre distance from each other
    /// (and from beds and robots) over the first [`GAP_HORIZON_S`] of the
    /// scene, metres; 0 lets them walk through each other.
    pub walker_gap_m: f64,
}

/// The default [`ScenarioSpec::walker_gap_m`]: people passing strangers keep
/// out of each other's intimate zone (Hall's proxemics: 0.45 m), so their
/// centres stay half a metre apart or more.
pub const WALKER_GAP_M: f64 = 0.5;
/// How far into a scene [`ScenarioSpec::walker_gap_m`] is guaranteed
/// (routes are closed loops of different periods: later they may meet).
pub const GAP_HORIZON_S: f64 = 40.0;
/// Time step of the gap check (a 3 m/s closing speed moves 0.15 m).
const GAP_STEP_S: f64 = 0.05;
/// Draws tried per unit (a walker, a group, a bed and its pusher) before the
/// one that came least close is kept.
const PLACEMENT_TRIES: usize = 128;
/// At most this many tries × actors already placed per unit.
const PLACEMENT_WORK: usize = 2000;
/// Redraws on one route before another route is drawn.
const TRIES_PER_ROUTE: usize = 16;

/// Why a scenario cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    #[error(
        "unknown scenario `{0}` (one of nine-people, four-people, three-people-bed, or give --people/--beds)"
    )]
    Unknown(String),
    #[error("{people} people cannot push {beds} beds: every bed needs a pusher")]
    TooFewPeople { people: usize, beds: usize },
    #[error("at most 200 actors, asked for {0}")]
    TooMany(usize),
    #[error(
        "no route fits the walkable area for actor {0}; make the area larger or the scene smaller"
    )]
    NoRoute(u32),
    /// A node's region of interest could not be learned over the site.
    #[error("learning a node's region of interest over the site: {0}")]
    Roi(#[from] corridor_perception::roi::RoiError),
}

impl ScenarioSpec {
    /// The named scenario with its defaults.
    ///
    /// # Errors
    /// For an unknown name.
    pub fn named(name: &str, seed: u64) -> Result<Self, ScenarioError> {
        let (people, beds, groups) = match name {
            // crowded: a group of three, a pair, four more crossing and turning
            "nine-people" => (9, 0, vec![3, 2]),
            "four-people" => (4, 0, vec![2]),
            "three-people-bed" => (3, 1, vec![]),
            _ => return Err(ScenarioError::Unknown(name.to_owned())),
        };
        Ok(Self {
            name: name.to_owned(),
            people,
            beds,
            robots: 0,
            groups,
            seed,
            walker_gap_m: WALKER_GAP_M,
        })
    }

    /// A custom scene. Groups of two are formed from about a third of the
    /// free walkers.
    #[must_use]
    pub fn custom(people: usize, beds: usize, robots: usize, seed: u64) -> Self {
        let free = people.saturating_sub(beds);
        let groups = vec![2; free / 6];
        Self {
            name: "custom".into(),
            people,
            beds,
            robots,
            groups,
            seed,
            walker_gap_m: WALKER_GAP_M,
        }
    }
}

/// A scene as a user asks for it on the command line: a named scenario,
/// optionally overridden by counts.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRequest {
    pub scenario: String,
    pub people: Option<usize>,
    pub beds: Option<usize>,
    pub robots: Option<usize>,
    pub seed: u64,
}

impl SceneRequest {
    /// The spec: the named scenario, or a custom one when any count is given
    /// (counts not given come from the named scenario).
    ///
    /// # Errors
    /// For an unknown scenario name.
    pub fn spec(&self) -> Result<ScenarioSpec, ScenarioError> {
        let base = ScenarioSpec::named(&self.scenario, self.seed)?;
        if self.people.is_none() && self.beds.is_none() && self.robots.is_none() {
            return Ok(base);
        }
        let beds = self.beds.unwrap_or(base.beds);
        let people = self.people.unwrap_or(base.people.max(beds));
        Ok(ScenarioSpec::custom(
            people,
            beds,
            self.robots.unwrap_or(0),
            self.seed,
        ))
    }
}

/// A site with actors: everything needed to render any instant.
#[derive(Debug, Clone)]
pub struct Scene {
    pub site: Site,
    pub spec: ScenarioSpec,
    pub actors: Vec<Actor>,
}

/// Kinds of routes, for variety in behaviour.
#[derive(Debug, Clone, Copy)]
enum Style {
    /// Gentle loop over the hall.
    Wander,
    /// Long diagonals that cross the others' paths.
    Cross,
    /// Zig-zag with sharp, sudden turns.
    Turn,
    /// A long loop along the hall with wide corners (beds, robots).
    Lane,
}

impl Scene {
    /// Builds the actors of `spec` in `site`.
    ///
    /// # Errors
    /// When the spec is inconsistent or no route fits.
    pub fn build(site: Site, spec: ScenarioSpec) -> Result<Self, ScenarioError> {
        if spec.people < spec.beds {
            return Err(ScenarioError::TooFewPeople {
                people: spec.people,
                beds: spec.beds,
            });
        }
        let total = spec.people + spec.beds + spec.robots;
        if total > 200 {
            return Err(ScenarioError::TooMany(total));
        }
        let mut rng = Rng::derive(spec.seed, &[0x5CE4E]);
        let mut actors = Vec::new();
        let mut placer = Placer::new(spec.walker_gap_m);
        let mut next_id = 1_u32;

        // Beds, each pushed by a person walking behind it.
        for _ in 0..spec.beds {
            let bed_id = next_id;
            let draw = Draw::new(&site, &mut rng, Style::Lane, 0.8, bed_id, (0.6, 0.9))?;
            let body = random_body(&mut rng);
            let pusher_reflectivity = rng.range(0.3, 0.6);
            let unit = |route: &Route, speed: f64, start: f64| {
                vec![
                    Actor {
                        id: bed_id,
                        class: ActorClass::Bed,
                        route: route.clone(),
                        speed_mps: speed,
                        start_m: start,
                        body: None,
                        reflectivity: 0.7,
                    },
                    Actor {
                        id: bed_id + 1,
                        class: ActorClass::Person,
                        route: route.clone(),
                        speed_mps: speed,
                        start_m: start - (BED_LENGTH_M / 2.0 + 0.45),
                        body: Some(body),
                        reflectivity: pusher_reflectivity,
                    },
                ]
            };
            actors.extend(placer.place(&site, spec.seed, draw, unit));
            next_id += 2;
        }
        for _ in 0..spec.robots {
            let id = next_id;
            let draw = Draw::new(&site, &mut rng, Style::Lane, 0.6, id, (0.5, 1.0))?;
            let unit = |route: &Route, speed_mps: f64, start_m: f64| {
                vec![Actor {
                    id,
                    class: ActorClass::Robot,
                    speed_mps,
                    start_m,
                    route: route.clone(),
                    body: None,
                    reflectivity: 0.8,
                }]
            };
            actors.extend(placer.place(&site, spec.seed, draw, unit));
            next_id += 1;
        }

        // Walkers: groups side by side, then singles with varied styles.
        let mut free = spec.people - spec.beds;
        for &size in &spec.groups {
            if size == 0 || size > free {
                continue;
            }
            let spacing = 0.65;
            let half_width = spacing * (size as f64 - 1.0) / 2.0;
            let draw = Draw::new(
                &site,
                &mut rng,
                Style::Wander,
                0.6 + half_width,
                next_id,
                (0.7, 1.4),
            )?;
            let members: Vec<(f64, f64, PersonBody, f64)> = (0..size)
                .map(|k| {
                    let off = -half_width + spacing * k as f64;
                    let jitter = rng.range(-0.1, 0.1);
                    (off, jitter, random_body(&mut rng), rng.range(0.3, 0.6))
                })
                .collect();
            let first_id = next_id;
            let unit = |base: &Route, speed: f64, start: f64| {
                members
                    .iter()
                    .zip(first_id..)
                    .map(|(&(off, jitter, body, reflectivity), id)| {
                        let route = if off.abs() < 1e-9 {
                            base.clone()
                        } else {
                            base.offset(off)
                        };
                        // Same loop period keeps the group abreast.
                        let scale = route.length_m() / base.length_m();
                        Actor {
                            id,
                            class: ActorClass::Person,
                            route,
                            speed_mps: speed * scale,
                            start_m: start * scale + jitter,
                            body: Some(body),
                            reflectivity,
                        }
                    })
                    .collect()
            };
            actors.extend(placer.place(&site, spec.seed, draw, unit));
            next_id += size as u32;
            free -= size;
        }
        let styles = [
            Style::Cross,
            Style::Turn,
            Style::Wander,
            Style::Cross,
            Style::Turn,
        ];
        for k in 0..free {
            let style = styles[k % styles.len()];
            let speeds = match style {
                Style::Turn => (0.5, 1.1),
                _ => (0.5, 1.6),
            };
            let id = next_id;
            let draw = Draw::new(&site, &mut rng, style, 0.5, id, speeds)?;
            let body = random_body(&mut rng);
            let reflectivity = rng.range(0.3, 0.6);
            let unit = |route: &Route, speed_mps: f64, start_m: f64| {
                vec![Actor {
                    id,
                    class: ActorClass::Person,
                    speed_mps,
                    start_m,
                    route: route.clone(),
                    body: Some(body),
                    reflectivity,
                }]
            };
            actors.extend(placer.place(&site, spec.seed, draw, unit));
            next_id += 1;
        }
        Ok(Self { site, spec, actors })
    }

    /// Ground truth at `t_s` seconds after the start.
    #[must_use]
    pub fn states_at(&self, t_s: f64) -> Vec<crate::actors::ActorState> {
        self.actors.iter().map(|a| a.state_at(t_s)).collect()
    }

    /// Every solid at `t_s`.
    #[must_use]
    pub fn parts_at(&self, t_s: f64) -> Vec<crate::actors::Part> {
        let mut out = Vec::with_capacity(self.actors.len() * 8);
        for a in &self.actors {
            a.parts_at(t_s, &mut out);
        }
        out
    }
}

/// Places actors one unit (a walker, a group, a bed and its pusher) at a
/// time, so that each keeps [`ScenarioSpec::walker_gap_m`] from those placed
/// before it (and its members from each other): a unit whose first draw
/// comes too close is drawn again (starts and speeds on the same route, then
/// other routes of its style), and after [`PLACEMENT_TRIES`] the draw that
/// came least close is kept. A first draw that keeps clear is used as is.
struct Placer {
    gap_m: f64,
    steps: usize,
    /// Footprints of every placed actor at every step.
    placed: Vec<Vec<Capsule>>,
    /// Their bounding boxes over the horizon (min x, min y, max x, max y).
    bounds: Vec<[f64; 4]>,
}

/// A footprint: the points within `radius_m` of the segment `a`–`b`.
#[derive(Debug, Clone, Copy)]
struct Capsule {
    a: Vec2,
    b: Vec2,
    radius_m: f64,
}

impl Capsule {
    fn of(actor: &Actor, t_s: f64, gap_m: f64) -> Self {
        let (p, yaw) = actor.pose_at(t_s);
        // Half the segment and the radius: a person is a disc of half the
        // gap; beds and robots are their footprint, rounded.
        let (half_m, radius_m) = match actor.class {
            ActorClass::Person => (0.0, gap_m / 2.0),
            ActorClass::Bed => ((BED_LENGTH_M - BED_WIDTH_M) / 2.0, BED_WIDTH_M / 2.0),
            ActorClass::Robot => ((ROBOT_LENGTH_M - ROBOT_WIDTH_M) / 2.0, ROBOT_WIDTH_M / 2.0),
        };
        let d = Vec2::from_angle(yaw) * half_m;
        Self {
            a: p + d,
            b: p - d,
            radius_m,
        }
    }

    /// Distance between the two footprints (negative: they overlap).
    fn clearance_m(&self, other: &Self) -> f64 {
        segment_distance_m(self.a, self.b, other.a, other.b) - self.radius_m - other.radius_m
    }
}

fn segment_distance_m(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> f64 {
    let cross = |o: Vec2, p: Vec2, q: Vec2| (p - o).cross(q - o);
    let (d1, d2) = (cross(a, b, c), cross(a, b, d));
    let (d3, d4) = (cross(c, d, a), cross(c, d, b));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    crate::site::segment_distance(a, c, d)
        .min(crate::site::segment_distance(b, c, d))
        .min(crate::site::segment_distance(c, a, b))
        .min(crate::site::segment_distance(d, a, b))
}

impl Placer {
    fn new(gap_m: f64) -> Self {
        Self {
            gap_m,
            steps: (GAP_HORIZON_S / GAP_STEP_S).round() as usize,
            placed: Vec::new(),
            bounds: Vec::new(),
        }
    }

    fn footprints(&self, actor: &Actor) -> (Vec<Capsule>, [f64; 4]) {
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let caps: Vec<Capsule> = (0..self.steps)
            .map(|k| {
                let c = Capsule::of(actor, k as f64 * GAP_STEP_S, self.gap_m);
                for p in [c.a, c.b] {
                    bounds[0] = bounds[0].min(p.x - c.radius_m);
                    bounds[1] = bounds[1].min(p.y - c.radius_m);
                    bounds[2] = bounds[2].max(p.x + c.radius_m);
                    bounds[3] = bounds[3].max(p.y + c.radius_m);
                }
                c
            })
            .collect();
        (caps, bounds)
    }

    /// The least clearance of `unit` from the placed actors and of its
    /// members from each other (a group's offset routes close in at corners)
    /// over the horizon, stopping early once below `stop_below_m`.
    fn clearance_m(&self, unit: &[(Vec<Capsule>, [f64; 4])], stop_below_m: f64) -> f64 {
        let mut least = f64::INFINITY;
        for (i, (caps, b)) in unit.iter().enumerate() {
            let others = self.placed.iter().zip(&self.bounds);
            let mates = unit[i + 1..].iter().map(|(c, b)| (c, b));
            for (other, ob) in others.chain(mates) {
                if b[0] > ob[2] || ob[0] > b[2] || b[1] > ob[3] || ob[1] > b[3] {
                    continue;
                }
                for (c, o) in caps.iter().zip(other) {
                    least = least.min(c.clearance_m(o));
                    if least < stop_below_m {
                        return least;
                    }
                }
            }
        }
        least
    }

    /// Places the unit of `draw`'s first route, speed and start, or a redraw
    /// that keeps clear. Redraws come from a generator of their own (seeded by
    /// the scene and the unit's first id), so the scene's other draws do not
    /// depend on how many were needed: first other starts and speeds on the
    /// same route, then other routes of the same style.
    fn place(
        &mut self,
        site: &Site,
        seed: u64,
        mut draw: Draw,
        unit: impl Fn(&Route, f64, f64) -> Vec<Actor>,
    ) -> Vec<Actor> {
        let mut actors = unit(&draw.route, draw.speed_mps, draw.start_m);
        if self.gap_m <= 0.0 {
            return actors;
        }
        let mut rng = Rng::derive(seed, &[0x6A9, u64::from(draw.id)]);
        let mut prints: Vec<_> = actors.iter().map(|a| self.footprints(a)).collect();
        let mut clearance = self.clearance_m(&prints, f64::NEG_INFINITY);
        // In a large crowd each try meets more actors and the gap is rarely
        // kept anyway: fewer tries bound the work.
        let tries = (PLACEMENT_WORK / self.placed.len().max(1)).clamp(4, PLACEMENT_TRIES);
        for attempt in 1..tries {
            if clearance >= 0.0 {
                break;
            }
            if attempt % TRIES_PER_ROUTE == 0
                && let Ok(route) = make_route(site, &mut rng, draw.style, draw.clearance_m, draw.id)
            {
                draw.route = route;
            }
            let speed = rng.range(draw.speeds_mps.0, draw.speeds_mps.1);
            let start = rng.range(0.0, draw.route.length_m());
            let cand = unit(&draw.route, speed, start);
            let cand_prints: Vec<_> = cand.iter().map(|a| self.footprints(a)).collect();
            let c = self.clearance_m(&cand_prints, clearance);
            if c > clearance {
                (actors, prints, clearance) = (cand, cand_prints, c);
            }
        }
        for (caps, b) in prints {
            self.placed.push(caps);
            self.bounds.push(b);
        }
        actors
    }
}

/// A unit's first draw: its route, speed and start, and what redraws need.
struct Draw {
    id: u32,
    style: Style,
    clearance_m: f64,
    speeds_mps: (f64, f64),
    route: Route,
    speed_mps: f64,
    start_m: f64,
}

impl Draw {
    fn new(
        site: &Site,
        rng: &mut Rng,
        style: Style,
        clearance_m: f64,
        id: u32,
        speeds_mps: (f64, f64),
    ) -> Result<Self, ScenarioError> {
        let route = make_route(site, rng, style, clearance_m, id)?;
        let speed_mps = rng.range(speeds_mps.0, speeds_mps.1);
        let start_m = rng.range(0.0, route.length_m());
        Ok(Self {
            id,
            style,
            clearance_m,
            speeds_mps,
            route,
            speed_mps,
            start_m,
        })
    }
}

fn random_body(rng: &mut Rng) -> PersonBody {
    let height_m = rng.range(1.55, 1.92);
    PersonBody {
        height_m,
        torso_width_m: rng.range(0.38, 0.48) * height_m / 1.75,
        torso_depth_m: rng.range(0.2, 0.28),
        leg_radius_m: rng.range(0.06, 0.08),
        gait_phase_rad: rng.range(0.0, std::f64::consts::TAU),
    }
}

/// A closed route of `style` whose every point keeps `clearance_m` from walls
/// and pillars and stays in the walkable area.
fn make_route(
    site: &Site,
    rng: &mut Rng,
    style: Style,
    clearance_m: f64,
    actor: u32,
) -> Result<Route, ScenarioError> {
    let area = &site.walkable[rng.below(site.walkable.len())];
    let margin = clearance_m.min(1.0);
    let (x0, x1) = (area.min[0] + margin, area.max[0] - margin);
    let (y0, y1) = (area.min[1] + margin, area.max[1] - margin);
    for _ in 0..500 {
        let p = |rng: &mut Rng, fx: (f64, f64), fy: (f64, f64)| {
            Vec2::new(
                x0 + (x1 - x0) * rng.range(fx.0, fx.1),
                y0 + (y1 - y0) * rng.range(fy.0, fy.1),
            )
        };
        let (points, radius) = match style {
            Style::Wander => (
                vec![
                    p(rng, (0.0, 0.5), (0.0, 0.5)),
                    p(rng, (0.5, 1.0), (0.0, 0.5)),
                    p(rng, (0.5, 1.0), (0.5, 1.0)),
                    p(rng, (0.0, 0.5), (0.5, 1.0)),
                ],
                1.2,
            ),
            Style::Cross => (
                vec![
                    p(rng, (0.0, 0.2), (0.0, 0.3)),
                    p(rng, (0.8, 1.0), (0.7, 1.0)),
                    p(rng, (0.8, 1.0), (0.0, 0.3)),
                    p(rng, (0.0, 0.2), (0.7, 1.0)),
                ],
                0.8,
            ),
            Style::Turn => {
                let cx = rng.range(0.2, 0.8);
                let w = rng.range(0.12, 0.25);
                (
                    vec![
                        p(rng, (cx - w, cx - w + 0.01), (0.0, 0.2)),
                        p(rng, (cx + w, cx + w + 0.01), (0.3, 0.45)),
                        p(rng, (cx - w, cx - w + 0.01), (0.55, 0.7)),
                        p(rng, (cx + w, cx + w + 0.01), (0.8, 1.0)),
                    ],
                    0.05,
                )
            }
            Style::Lane => {
                let ya = rng.range(0.0, 0.8);
                let yb = (ya + rng.range(0.15, 0.4)).min(1.0);
                let xa = rng.range(0.0, 0.3);
                let xb = rng.range(0.7, 1.0);
                (
                    vec![
                        p(rng, (xa, xa), (ya, ya)),
                        p(rng, (xb, xb), (ya, ya)),
                        p(rng, (xb, xb), (yb, yb)),
                        p(rng, (xa, xa), (yb, yb)),
                    ],
                    1.5,
                )
            }
        };
        let route = Route::closed(&points, radius);
        let ok = sample_route(&route, 0.1).all(|q| {
            site.walkable.iter().any(|a| a.contains(q)) && site.clearance_m(q) >= clearance_m
        });
        if ok && route.length_m() > 4.0 {
            return Ok(route);
        }
    }
    Err(ScenarioError::NoRoute(actor))
}

fn sample_route(route: &Route, step_m: f64) -> impl Iterator<Item = Vec2> + '_ {
    let n = (route.length_m() / step_m).ceil() as usize;
    (0..n).map(move |k| route.at(k as f64 * step_m).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_scenarios_have_the_papers_populations() {
        for (name, people, beds) in [
            ("nine-people", 9, 0),
            ("four-people", 4, 0),
            ("three-people-bed", 3, 1),
        ] {
            let scene =
                Scene::build(Site::hospital_hall(), ScenarioSpec::named(name, 1).unwrap()).unwrap();
            let count = |c| scene.actors.iter().filter(|a| a.class == c).count();
            assert_eq!(
                (count(ActorClass::Person), count(ActorClass::Bed)),
                (people, beds),
                "{name}"
            );
            let ids: std::collections::HashSet<u32> = scene.actors.iter().map(|a| a.id).collect();
            assert_eq!(ids.len(), scene.actors.len());
        }
        assert!(matches!(
            ScenarioSpec::named("ten-people", 1),
            Err(ScenarioError::Unknown(_))
        ));
    }

    #[test]
    fn same_seed_same_scene_other_seed_other_scene() {
        let build = |seed| {
            Scene::build(
                Site::hospital_hall(),
                ScenarioSpec::named("nine-people", seed).unwrap(),
            )
            .unwrap()
        };
        let (a, b, c) = (build(3), build(3), build(4));
        assert_eq!(a.actors, b.actors);
        assert_ne!(a.actors, c.actors);
    }

    #[test]
    fn walkers_keep_clear_of_pillars_and_speeds_are_human() {
        let scene = Scene::build(
            Site::hospital_hall(),
            ScenarioSpec::named("nine-people", 9).unwrap(),
        )
        .unwrap();
        for a in &scene.actors {
            assert!((0.45..=1.7).contains(&a.speed_mps), "speed {}", a.speed_mps);
            for k in 0..200 {
                let s = a.state_at(f64::from(k) * 0.5);
                assert!(scene.site.clearance_m(s.position) > 0.3);
            }
        }
    }

    #[test]
    fn walkers_keep_the_gap_and_nobody_walks_through_a_bed() {
        for name in SCENARIOS {
            for seed in 1..=4 {
                let spec = ScenarioSpec::named(name, seed).unwrap();
                let scene = Scene::build(Site::hospital_hall(), spec).unwrap();
                let mut least = f64::INFINITY;
                for k in 0..(GAP_HORIZON_S / 0.1) as usize {
                    let t = k as f64 * 0.1;
                    let caps: Vec<Capsule> = scene
                        .actors
                        .iter()
                        .map(|a| Capsule::of(a, t, WALKER_GAP_M))
                        .collect();
                    for i in 0..caps.len() {
                        for j in i + 1..caps.len() {
                            least = least.min(caps[i].clearance_m(&caps[j]));
                        }
                    }
                }
                // the gap, less what one 0.05 s check step can hide
                assert!(least > -0.05, "{name} seed {seed}: clearance {least}");
            }
        }
        // without the gap people may overlap (the scene before the check)
        let mut spec = ScenarioSpec::named("nine-people", 1).unwrap();
        spec.walker_gap_m = 0.0;
        let scene = Scene::build(Site::hospital_hall(), spec).unwrap();
        let people: Vec<&Actor> = scene
            .actors
            .iter()
            .filter(|a| a.class == ActorClass::Person)
            .collect();
        let mut closest = f64::INFINITY;
        for k in 0..300 {
            let t = f64::from(k) * 0.1;
            for (i, a) in people.iter().enumerate() {
                for b in &people[i + 1..] {
                    closest = closest.min(a.pose_at(t).0.distance(b.pose_at(t).0));
                }
            }
        }
        assert!(closest < 0.3, "{closest}");
    }

    #[test]
    fn footprint_distances() {
        let v = Vec2::new;
        // crossing segments touch; parallel ones are their offset apart
        assert!(segment_distance_m(v(0.0, -1.0), v(0.0, 1.0), v(-1.0, 0.0), v(1.0, 0.0)) < 1e-12);
        let d = segment_distance_m(v(0.0, 0.0), v(2.0, 0.0), v(0.0, 0.7), v(2.0, 0.7));
        assert!((d - 0.7).abs() < 1e-12);
        // a point beyond a segment's end is measured to that end
        assert!(
            (crate::site::segment_distance(v(3.0, 4.0), v(-1.0, 0.0), v(0.0, 0.0)) - 5.0).abs()
                < 1e-12
        );
    }

    #[test]
    fn a_bed_is_pushed_from_behind() {
        let scene = Scene::build(
            Site::hospital_hall(),
            ScenarioSpec::named("three-people-bed", 2).unwrap(),
        )
        .unwrap();
        let bed = scene
            .actors
            .iter()
            .find(|a| a.class == ActorClass::Bed)
            .unwrap();
        let pusher = scene.actors.iter().find(|a| a.id == bed.id + 1).unwrap();
        for t in [0.0, 3.0, 7.5] {
            let (b, p) = (bed.state_at(t), pusher.state_at(t));
            let gap = b.position.distance(p.position);
            assert!((1.0..1.6).contains(&gap), "gap {gap}");
        }
        let err =
            Scene::build(Site::hospital_hall(), ScenarioSpec::custom(1, 2, 0, 1)).unwrap_err();
        assert_eq!(err, ScenarioError::TooFewPeople { people: 1, beds: 2 });
    }
}
