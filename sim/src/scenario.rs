//! Scenarios: who walks where. The three of the paper (`nine-people`,
//! `four-people`, `three-people-bed`) and custom ones from parameters; all
//! generated from a seed, deterministically.

use corridor_perception::geometry::Vec2;

use crate::actors::{Actor, ActorClass, BED_LENGTH_M, PersonBody, Route};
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
}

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
        let mut next_id = 1_u32;

        // Beds, each pushed by a person walking behind it.
        for _ in 0..spec.beds {
            let bed_id = next_id;
            let route = make_route(&site, &mut rng, Style::Lane, 0.8, bed_id)?;
            let speed = rng.range(0.6, 0.9);
            let start = rng.range(0.0, route.length_m());
            actors.push(Actor {
                id: bed_id,
                class: ActorClass::Bed,
                route: route.clone(),
                speed_mps: speed,
                start_m: start,
                body: None,
                reflectivity: 0.7,
            });
            actors.push(Actor {
                id: bed_id + 1,
                class: ActorClass::Person,
                route,
                speed_mps: speed,
                start_m: start - (BED_LENGTH_M / 2.0 + 0.45),
                body: Some(random_body(&mut rng)),
                reflectivity: rng.range(0.3, 0.6),
            });
            next_id += 2;
        }
        for _ in 0..spec.robots {
            let route = make_route(&site, &mut rng, Style::Lane, 0.6, next_id)?;
            actors.push(Actor {
                id: next_id,
                class: ActorClass::Robot,
                speed_mps: rng.range(0.5, 1.0),
                start_m: rng.range(0.0, route.length_m()),
                route,
                body: None,
                reflectivity: 0.8,
            });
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
            let base = make_route(&site, &mut rng, Style::Wander, 0.6 + half_width, next_id)?;
            let speed = rng.range(0.7, 1.4);
            let start = rng.range(0.0, base.length_m());
            for k in 0..size {
                let off = -half_width + spacing * k as f64;
                let route = if off.abs() < 1e-9 {
                    base.clone()
                } else {
                    base.offset(off)
                };
                // Same loop period keeps the group abreast.
                let speed_k = speed * route.length_m() / base.length_m();
                let start_k = start * route.length_m() / base.length_m() + rng.range(-0.1, 0.1);
                actors.push(Actor {
                    id: next_id,
                    class: ActorClass::Person,
                    route,
                    speed_mps: speed_k,
                    start_m: start_k,
                    body: Some(random_body(&mut rng)),
                    reflectivity: rng.range(0.3, 0.6),
                });
                next_id += 1;
            }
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
            let route = make_route(&site, &mut rng, style, 0.5, next_id)?;
            let speed = match style {
                Style::Turn => rng.range(0.5, 1.1),
                _ => rng.range(0.5, 1.6),
            };
            actors.push(Actor {
                id: next_id,
                class: ActorClass::Person,
                speed_mps: speed,
                start_m: rng.range(0.0, route.length_m()),
                route,
                body: Some(random_body(&mut rng)),
                reflectivity: rng.range(0.3, 0.6),
            });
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
