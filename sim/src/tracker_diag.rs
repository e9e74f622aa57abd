//! Tracker diagnostics (ignored tests): the scan-pattern pipeline's
//! measurements of every scenario, node and seed are computed once, then
//! the tracker alone runs over them, so tracker settings are compared on the
//! same inputs (scored as Table II: visible truth, gate 0.5 m).
//!
//! `cargo test -p corridor-sim --release tracker_sweep -- --ignored --nocapture`
//! - `DIAG_SEEDS=1,2,3,4` (the default): the seeds;
//! - `DIAG_VARIANTS=name=accel:yaw_accel:position_sd:gate_chi2,...`: person
//!   models to compare with the default;
//! - `DIAG_REPORT=0,1,2`: the default with these `report_max_misses` (the
//!   output rule: how long a coasting track is still reported);
//! - `DIAG_MIN_RETURNS=0,8,10`: the default with these `report_min_returns`
//!   (the returns a measurement needs for its track to be reported);
//! - `DIAG_CONFIRM=2:1,3:2`: the default with these `confirm_hits` and
//!   `tentative_max_misses`;
//! - `DIAG_EVENTS=1`: each change of the track nearest a truth, with the
//!   last variant;
//! - `DIAG_DUMP=scenario,node,seed,a-b`: truth, measurements and tracks at
//!   frames a..=b, with the last variant.
//!
//! `cargo test -p corridor-sim --release velocity_consistency -- --ignored --nocapture`
//! (`DIAG_SEEDS`): how far off reported people's speed and heading are by
//! the track's age, against the spread their covariance claims (NEES).
//!
//! `cargo test -p corridor-sim --release where_recall_goes -- --ignored --nocapture`
//! (`DIAG_SEEDS`): why each visible person or bed the default tracker's
//! output misses is missed.

#[cfg(test)]
mod tests {
    use corridor_perception::geometry::Vec2;
    use corridor_perception::metrics::{Labeled, MotAccumulator};
    use corridor_perception::pipeline::{LocalConfig, LocalPipeline};
    use corridor_perception::tracking::{Measurement, Tracker, TrackerConfig};

    use crate::eval::{learn_roi, measurements, scan_point, track_labels, visible_ground_truth};
    use crate::render::{RenderOptions, Renderer};
    use crate::scenario::{ScenarioSpec, Scene};
    use crate::site::Site;

    struct Frame {
        k: u64,
        time_s: f64,
        meas: Vec<Measurement>,
        gt: Vec<Labeled>,
        /// Ids of the beds in the truth.
        beds: Vec<u64>,
        /// Every actor's id, position and velocity (visible or not).
        motion: Vec<(u64, Vec2, Vec2)>,
    }

    struct Case {
        name: String,
        node: usize,
        seed: u64,
        frames: Vec<Frame>,
    }

    fn cases(seeds: &[u64]) -> Vec<Case> {
        let site = Site::hospital_hall();
        let mut out = Vec::new();
        for name in ["nine-people", "four-people", "three-people-bed"] {
            for &seed in seeds {
                let renderer = Renderer::new(
                    Scene::build(site.clone(), ScenarioSpec::named(name, seed).unwrap()).unwrap(),
                    RenderOptions::default(),
                );
                for n in 0..site.nodes.len() {
                    let rig = renderer.rig(n);
                    let roi = learn_roi(&site, rig, 10, seed).unwrap();
                    let pipe = LocalPipeline {
                        geometry: rig.geometry.clone(),
                        lidar_to_map: rig.lidar_to_map,
                        roi: roi.clone(),
                        config: LocalConfig {
                            abreast_min_separation_m: std::env::var("DIAG_ABREAST_M")
                                .ok()
                                .and_then(|v| v.parse().ok())
                                .unwrap_or(LocalConfig::default().abreast_min_separation_m),
                            ..LocalConfig::default()
                        },
                    };
                    let cameras = site.nodes[n].cameras();
                    let frames = (0..300)
                        .map(|k| {
                            let nf = renderer.node_frame(n, k);
                            let pts: Vec<_> = nf.points.iter().map(scan_point).collect();
                            let o = pipe.process(&pts);
                            let truth = renderer.ground_truth(k);
                            Frame {
                                k,
                                time_s: renderer.time_s(k),
                                meas: measurements(
                                    &cameras,
                                    &nf,
                                    &o.candidates,
                                    &pipe.config.large,
                                ),
                                gt: visible_ground_truth(&renderer, &roi, rig, &nf.points, k),
                                beds: truth
                                    .iter()
                                    .filter(|a| a.class == crate::actors::ActorClass::Bed)
                                    .map(|a| u64::from(a.id))
                                    .collect(),
                                motion: truth
                                    .iter()
                                    .map(|a| (u64::from(a.id), a.position, a.velocity_mps))
                                    .collect(),
                            }
                        })
                        .collect();
                    out.push(Case {
                        name: name.to_owned(),
                        node: n,
                        seed,
                        frames,
                    });
                }
            }
        }
        out
    }

    fn run(case: &Case, config: TrackerConfig) -> corridor_perception::metrics::Summary {
        let mut tracker = Tracker::new(config);
        let mut acc = MotAccumulator::new(0.5).unwrap();
        for f in &case.frames {
            tracker.step(f.time_s, &f.meas);
            acc.update(f.k, &f.gt, &track_labels(&tracker)).unwrap();
        }
        acc.summary()
    }

    /// `DIAG_SEEDS`, seeds 1–4 by default.
    fn diag_seeds() -> Vec<u64> {
        std::env::var("DIAG_SEEDS")
            .ok()
            .map(|v| v.split(',').filter_map(|s| s.parse().ok()).collect())
            .unwrap_or_else(|| vec![1, 2, 3, 4])
    }

    #[test]
    #[ignore = "diagnostic printout"]
    fn tracker_sweep() {
        let seeds = diag_seeds();
        let cases = cases(&seeds);
        let mut variants: Vec<(String, TrackerConfig)> =
            vec![("default".into(), TrackerConfig::default())];
        if let Ok(v) = std::env::var("DIAG_VARIANTS") {
            // name=accel:yawaccel:possd:gatechi2,...
            for spec in v.split(',') {
                let (name, vals) = spec.split_once('=').unwrap();
                let x: Vec<f64> = vals.split(':').map(|s| s.parse().unwrap()).collect();
                let mut c = TrackerConfig::default();
                c.person.accel_sd_mps2 = x[0];
                c.person.yaw_accel_sd_radps2 = x[1];
                c.person.position_sd_m = x[2];
                c.person.gate_chi2 = x[3];
                variants.push((name.into(), c));
            }
        }
        if let Ok(v) = std::env::var("DIAG_REPORT") {
            for m in v.split(',') {
                let c = TrackerConfig {
                    report_max_misses: m.parse().unwrap(),
                    ..TrackerConfig::default()
                };
                variants.push((format!("report{m}"), c));
            }
        }
        if let Ok(v) = std::env::var("DIAG_MIN_RETURNS") {
            for m in v.split(',') {
                let c = TrackerConfig {
                    report_min_returns: m.parse().unwrap(),
                    ..TrackerConfig::default()
                };
                variants.push((format!("min_returns{m}"), c));
            }
        }
        if let Ok(v) = std::env::var("DIAG_CONFIRM") {
            // hits:tentative_max_misses,...
            for spec in v.split(',') {
                let (hits, misses) = spec.split_once(':').unwrap_or((spec, "1"));
                let c = TrackerConfig {
                    confirm_hits: hits.parse().unwrap(),
                    tentative_max_misses: misses.parse().unwrap(),
                    ..TrackerConfig::default()
                };
                variants.push((format!("confirm{hits}:{misses}"), c));
            }
        }
        for (label, config) in &variants {
            let config = *config;
            println!("== {label}");
            let mut by_cell: std::collections::BTreeMap<(String, usize), Vec<_>> =
                Default::default();
            for c in &cases {
                by_cell
                    .entry((c.name.clone(), c.node))
                    .or_default()
                    .push(run(c, config));
            }
            let (mut sw, mut idf1, mut p, mut r, mut n) = (0, 0.0, 0.0, 0.0, 0.0);
            for ((name, node), s) in &by_cell {
                let m = |f: fn(&corridor_perception::metrics::Summary) -> f64| {
                    s.iter().map(f).sum::<f64>() / s.len() as f64
                };
                let isw: u64 = s.iter().map(|s| s.id_switches).sum();
                println!(
                    "{name:18} {node}  P {:.4} R {:.4} MOTA {:.4} IDF1 {:.4} idsw {isw:3}  per seed IDF1/P/R {}",
                    m(|s| s.precision),
                    m(|s| s.recall),
                    m(|s| s.mota),
                    m(|s| s.idf1),
                    s.iter()
                        .map(|s| format!("{:.3}/{:.3}/{:.3}", s.idf1, s.precision, s.recall))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
                sw += isw;
                idf1 += m(|s| s.idf1);
                p += m(|s| s.precision);
                r += m(|s| s.recall);
                n += 1.0;
            }
            println!(
                "ALL  P {:.4} R {:.4} IDF1 {:.4} idsw {sw}",
                p / n,
                r / n,
                idf1 / n
            );
        }
        if let Ok(spec) = std::env::var("DIAG_DUMP") {
            // scenario,node,seed,a-b
            let v: Vec<&str> = spec.split(',').collect();
            let (a, b) = v[3].split_once('-').unwrap();
            let range = a.parse::<u64>().unwrap()..=b.parse::<u64>().unwrap();
            for c in cases.iter().filter(|c| {
                c.name == v[0] && c.node.to_string() == v[1] && c.seed.to_string() == v[2]
            }) {
                let mut tracker = Tracker::new(variants.last().unwrap().1);
                for f in &c.frames {
                    tracker.step(f.time_s, &f.meas);
                    if !range.contains(&f.k) {
                        continue;
                    }
                    println!("-- k {}", f.k);
                    for g in &f.gt {
                        println!("   truth {:3} ({:6.2}, {:6.2})", g.id, g.x_m, g.y_m);
                    }
                    for m in &f.meas {
                        println!(
                            "   meas ({:6.2}, {:6.2}) {:?} {:.2}x{:.2}x{:.2}",
                            m.position.x, m.position.y, m.class, m.length_m, m.width_m, m.height_m
                        );
                    }
                    for t in tracker.tracks() {
                        println!(
                            "   track {:3} ({:6.2}, {:6.2}) v {:5.2} yaw {:5.2} w {:5.2} miss {} {:?} sd {:.2}",
                            t.id,
                            t.state[0],
                            t.state[1],
                            t.state[3],
                            t.state[2],
                            t.state[4],
                            t.misses,
                            t.stage,
                            (t.covariance[0][0] + t.covariance[1][1]).sqrt()
                        );
                    }
                }
            }
        }
        if std::env::var("DIAG_BEDS").is_ok() {
            for (label, config) in &variants {
                for c in cases.iter().filter(|c| c.name == "three-people-bed") {
                    beds(c, *config, label);
                }
            }
        }
        if std::env::var("DIAG_EVENTS").is_ok() {
            for c in &cases {
                events(c, variants.last().unwrap().1);
            }
        }
    }

    #[test]
    #[ignore = "diagnostic printout"]
    fn velocity_consistency() {
        // Reported people's tracks against the truth they are nearest
        // (within 0.5 m), by the track's age in hits: how far off its speed
        // and heading are, and how far off for the spread it claims (the
        // normalised estimation error squared, NEES: 1 a component, 2 for
        // the velocity, when the filter is consistent).
        let cases = cases(&diag_seeds());
        let buckets: [(u32, u32); 8] = [
            (2, 2),
            (3, 3),
            (4, 4),
            (5, 5),
            (6, 8),
            (9, 15),
            (16, 40),
            (41, u32::MAX),
        ];
        #[derive(Default, Clone, Copy)]
        struct Sums {
            n: f64,
            speed_err2: f64,
            speed_nees: f64,
            headed: f64,
            heading_err2: f64,
            heading_nees: f64,
            reversed: f64,
            velocity_nees: f64,
            /// Velocity NEES beyond the χ² (2 dof) 95 % point, 5.99.
            velocity_outside: f64,
        }
        let mut sums = [Sums::default(); 8];
        for c in &cases {
            let mut tracker = Tracker::new(TrackerConfig::default());
            for f in &c.frames {
                tracker.step(f.time_s, &f.meas);
                for t in tracker.reported() {
                    if t.class != corridor_perception::tracking::TrackClass::Person {
                        continue;
                    }
                    let at = Vec2::new(t.state[0], t.state[1]);
                    let Some(&(_, _, w)) = f
                        .motion
                        .iter()
                        .filter(|(id, p, _)| !f.beds.contains(id) && p.distance(at) <= 0.5)
                        .min_by(|a, b| a.1.distance(at).total_cmp(&b.1.distance(at)))
                    else {
                        continue;
                    };
                    let Some(b) = buckets
                        .iter()
                        .position(|&(lo, hi)| (lo..=hi).contains(&t.hits))
                    else {
                        continue;
                    };
                    let (yaw, v) = (t.state[2], t.state[3]);
                    let p = &t.covariance;
                    let s = &mut sums[b];
                    s.n += 1.0;
                    let de = v - w.norm();
                    s.speed_err2 += de * de;
                    s.speed_nees += de * de / p[3][3];
                    if w.norm() > 0.3 {
                        let dh = corridor_perception::geometry::wrap_angle(yaw - w.angle());
                        s.headed += 1.0;
                        s.heading_err2 += dh * dh;
                        s.heading_nees += dh * dh / p[2][2];
                        if dh.abs() > std::f64::consts::FRAC_PI_2 {
                            s.reversed += 1.0;
                        }
                    }
                    // Cartesian velocity u = v (cos yaw, sin yaw): J = du/d(yaw, v).
                    let (sy, cy) = yaw.sin_cos();
                    let j = [[-v * sy, cy], [v * cy, sy]];
                    let q = [[p[2][2], p[2][3]], [p[3][2], p[3][3]]];
                    let mut pu = [[0.0; 2]; 2];
                    for r in 0..2 {
                        for k in 0..2 {
                            pu[r][k] = (0..2)
                                .map(|a| {
                                    (0..2).map(|bb| j[r][a] * q[a][bb] * j[k][bb]).sum::<f64>()
                                })
                                .sum::<f64>();
                        }
                    }
                    pu[0][0] += 1e-4;
                    pu[1][1] += 1e-4;
                    let e = [v * cy - w.x, v * sy - w.y];
                    let det = pu[0][0] * pu[1][1] - pu[0][1] * pu[1][0];
                    let nees = (e[0] * (pu[1][1] * e[0] - pu[0][1] * e[1])
                        + e[1] * (pu[0][0] * e[1] - pu[1][0] * e[0]))
                        / det;
                    s.velocity_nees += nees;
                    if nees > 5.99 {
                        s.velocity_outside += 1.0;
                    }
                }
            }
        }
        println!(
            "hits      n   speed rms  speed NEES  heading rms  heading NEES  reversed  velocity NEES  > 5.99"
        );
        for (&(lo, hi), s) in buckets.iter().zip(&sums) {
            let hh = s.headed.max(1.0);
            println!(
                "{:>5} {:6}   {:6.3}     {:7.2}     {:7.3}     {:7.2}      {:6.3}     {:7.2}     {:6.3}",
                if lo == hi {
                    lo.to_string()
                } else if hi == u32::MAX {
                    format!("{lo}+")
                } else {
                    format!("{lo}-{hi}")
                },
                s.n,
                (s.speed_err2 / s.n).sqrt(),
                s.speed_nees / s.n,
                (s.heading_err2 / hh).sqrt(),
                s.heading_nees / hh,
                s.reversed / hh,
                s.velocity_nees / s.n,
                s.velocity_outside / s.n,
            );
        }
    }

    /// The beds alone: frames one is visible, matched (nearest reported
    /// track within 0.5 m), mean error of the matches, changes of the
    /// matched id.
    fn beds(case: &Case, config: TrackerConfig, label: &str) {
        let mut tracker = Tracker::new(config);
        let (mut vis, mut hit, mut err, mut changes) = (0_u32, 0_u32, 0.0, 0);
        let mut last = None;
        let mut bad: Vec<u64> = Vec::new();
        for f in &case.frames {
            tracker.step(f.time_s, &f.meas);
            let hyp = track_labels(&tracker);
            for g in f.gt.iter().filter(|g| f.beds.contains(&g.id)) {
                vis += 1;
                let nearest = hyp
                    .iter()
                    .map(|h| (h.x_m - g.x_m).hypot(h.y_m - g.y_m))
                    .fold(f64::INFINITY, f64::min);
                if nearest > 0.3 {
                    bad.push(f.k);
                }
                if let Some((id, d)) = hyp
                    .iter()
                    .map(|h| (h.id, (h.x_m - g.x_m).hypot(h.y_m - g.y_m)))
                    .filter(|(_, d)| *d < 0.5)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                {
                    hit += 1;
                    err += d;
                    if last.is_some_and(|l| l != id) {
                        changes += 1;
                    }
                    last = Some(id);
                }
            }
        }
        let mut ranges: Vec<String> = Vec::new();
        let mut i = 0;
        while i < bad.len() {
            let mut j = i;
            while j + 1 < bad.len() && bad[j + 1] == bad[j] + 1 {
                j += 1;
            }
            ranges.push(format!("{}-{}", bad[i], bad[j]));
            i = j + 1;
        }
        println!(
            "bed {label:10} n{} s{}: visible {vis:3} matched {hit:3} ({:.3}) error {:.3} m id changes {changes}; off by > 0.3 m at {}",
            case.node,
            case.seed,
            f64::from(hit) / f64::from(vis.max(1)),
            err / f64::from(hit.max(1)),
            ranges.join(" ")
        );
    }

    /// Prints each change of the track nearest a truth (within 0.5 m), with
    /// what the tracker had then: how old the new track is, what it followed
    /// before, and how many measurements lay near the truth in the frames
    /// before.
    fn events(case: &Case, config: TrackerConfig) {
        let mut tracker = Tracker::new(config);
        let mut last: std::collections::HashMap<u64, u64> = Default::default();
        let mut followed: std::collections::HashMap<u64, u64> = Default::default(); // track -> truth
        let mut born: std::collections::HashMap<u64, u64> = Default::default();
        let mut history: Vec<(Vec<Labeled>, Vec<Measurement>)> = Vec::new();
        for f in &case.frames {
            tracker.step(f.time_s, &f.meas);
            for t in tracker.tracks() {
                born.entry(t.id).or_insert(f.k);
            }
            history.push((f.gt.clone(), f.meas.clone()));
            let hyp = track_labels(&tracker);
            for g in &f.gt {
                let best = hyp
                    .iter()
                    .map(|h| (h.id, (h.x_m - g.x_m).hypot(h.y_m - g.y_m)))
                    .filter(|(_, d)| *d < 0.5)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                let Some((id, _)) = best else { continue };
                if let Some(&prev) = last.get(&g.id)
                    && prev != id
                {
                    let before = followed.get(&id).copied();
                    let other =
                        f.gt.iter()
                            .filter(|o| o.id != g.id)
                            .map(|o| (o.x_m - g.x_m).hypot(o.y_m - g.y_m))
                            .fold(f64::INFINITY, f64::min);
                    // measurements near the truth over the last 6 frames
                    let near: Vec<String> = history
                        .iter()
                        .rev()
                        .take(6)
                        .map(|(gt, ms)| {
                            let Some(me) = gt.iter().find(|o| o.id == g.id) else {
                                return "-".into();
                            };
                            let m = ms
                                .iter()
                                .filter(|m| {
                                    (m.position.x - me.x_m).hypot(m.position.y - me.y_m) < 0.4
                                })
                                .count();
                            let t = gt
                                .iter()
                                .filter(|o| (o.x_m - me.x_m).hypot(o.y_m - me.y_m) < 0.8)
                                .count();
                            format!("{m}/{t}")
                        })
                        .collect();
                    println!(
                        "{} n{} s{} k{:3} truth {:3}: {prev} -> {id} (born {}, followed {:?}) nearest other {other:.2} m; meas/truth near, newest first {}",
                        case.name,
                        case.node,
                        case.seed,
                        f.k,
                        g.id,
                        born.get(&id).copied().unwrap_or(0),
                        before,
                        near.join(" ")
                    );
                }
                last.insert(g.id, id);
                followed.insert(id, g.id);
            }
        }
    }

    /// Why a visible object is missed: per scenario and node, each visible
    /// object no reported track matched (the same 0.5 m gate, one optimal
    /// assignment per frame) is put in the first class that holds:
    /// - `no measurement`: no measurement within twice the gate (the
    ///   clustering or the candidate stage lost it);
    /// - `merged`: none within the gate, the nearest within twice the gate
    ///   nearer to another visible object (one candidate for two, placed
    ///   off both);
    /// - `off`: none within the gate, the nearest within twice the gate
    ///   its own (a candidate placed too far from it);
    /// - `shared`: its nearest measurement within the gate is nearer to
    ///   another visible object (one candidate for two people);
    /// - `tentative`: a tentative track within the gate (not yet confirmed);
    /// - `thin`: a confirmed track within the gate updated by fewer than
    ///   `report_min_returns` returns (the thin-track rule);
    /// - `coasting`: a confirmed track within the gate not updated this frame;
    /// - `taken`: a reported track within the gate, matched to another object;
    /// - `no track`: a measurement within the gate but no track there (the
    ///   track is farther off, or the tracker gave the measurement to another).
    ///
    /// `DIAG_PRINT=1` lists each `no measurement` miss (frame, truth id,
    /// whether it is a bed, the nearest candidate).
    #[test]
    #[ignore = "diagnostic printout"]
    fn where_recall_goes() {
        use corridor_perception::assignment::solve_sparse;
        use corridor_perception::tracking::Stage;
        const CLASSES: [&str; 9] = [
            "no measurement",
            "merged",
            "off",
            "shared",
            "tentative",
            "thin",
            "coasting",
            "taken",
            "no track",
        ];
        let seeds = diag_seeds();
        let config = TrackerConfig::default();
        let gate = corridor_perception::metrics::DEFAULT_GATE_M;
        let mut by_cell: std::collections::BTreeMap<(String, usize), (usize, [usize; 9])> =
            Default::default();
        for case in cases(&seeds) {
            let cell = by_cell.entry((case.name.clone(), case.node)).or_default();
            let mut tracker = Tracker::new(config);
            for f in &case.frames {
                tracker.step(f.time_s, &f.meas);
                let hyp = track_labels(&tracker);
                let dist = |g: &Labeled, x: f64, y: f64| (g.x_m - x).hypot(g.y_m - y);
                let pairs: Vec<(usize, usize, f64)> =
                    f.gt.iter()
                        .enumerate()
                        .flat_map(|(i, g)| {
                            hyp.iter().enumerate().filter_map(move |(j, h)| {
                                let d = dist(g, h.x_m, h.y_m);
                                (d <= gate).then_some((i, j, d))
                            })
                        })
                        .collect();
                let matched = solve_sparse(f.gt.len(), hyp.len(), &pairs);
                let gt_matched: Vec<bool> = (0..f.gt.len())
                    .map(|i| matched.iter().any(|p| p.row == i))
                    .collect();
                let hyp_matched: Vec<bool> = (0..hyp.len())
                    .map(|j| matched.iter().any(|p| p.col == j))
                    .collect();
                cell.0 += f.gt.len();
                for (i, g) in f.gt.iter().enumerate().filter(|(i, _)| !gt_matched[*i]) {
                    let nearest = f
                        .meas
                        .iter()
                        .map(|m| (dist(g, m.position.x, m.position.y), m))
                        .min_by(|a, b| a.0.total_cmp(&b.0));
                    let nearer_to_another = |m: &Measurement, d: f64| {
                        f.gt.iter()
                            .enumerate()
                            .any(|(o, other)| o != i && dist(other, m.position.x, m.position.y) < d)
                    };
                    let near_meas = nearest.filter(|(d, _)| *d <= gate);
                    let near_tracks: Vec<_> = tracker
                        .tracks()
                        .iter()
                        .filter(|t| dist(g, t.state[0], t.state[1]) <= gate)
                        .collect();
                    let class = match near_meas {
                        None => match nearest {
                            Some((d, m)) if d <= 2.0 * gate => {
                                if nearer_to_another(m, d) {
                                    1
                                } else {
                                    2
                                }
                            }
                            _ => 0,
                        },
                        Some((d, m)) if nearer_to_another(m, d) => 3,
                        Some(_) => {
                            if near_tracks.iter().any(|t| t.stage == Stage::Tentative) {
                                4
                            } else if near_tracks
                                .iter()
                                .any(|t| t.misses == 0 && t.returns < config.report_min_returns)
                            {
                                5
                            } else if near_tracks
                                .iter()
                                .any(|t| t.misses > config.report_max_misses)
                            {
                                6
                            } else if hyp
                                .iter()
                                .enumerate()
                                .any(|(j, h)| hyp_matched[j] && dist(g, h.x_m, h.y_m) <= gate)
                            {
                                7
                            } else {
                                8
                            }
                        }
                    };
                    cell.1[class] += 1;
                    if class == 0 && std::env::var("DIAG_PRINT").is_ok() {
                        println!(
                            "no measurement: {} node {} seed {} frame {} truth {}{}, nearest candidate {}",
                            case.name,
                            case.node,
                            case.seed,
                            f.k,
                            g.id,
                            if f.beds.contains(&g.id) { " (bed)" } else { "" },
                            nearest.map_or("none".into(), |(d, _)| format!("{d:.2} m"))
                        );
                    }
                }
            }
        }
        println!(
            "missed visible objects per class, seeds {seeds:?} (share of the visible objects)"
        );
        for ((name, node), (visible, counts)) in &by_cell {
            let missed: usize = counts.iter().sum();
            let parts: Vec<String> = CLASSES
                .iter()
                .zip(counts)
                .map(|(c, n)| format!("{c} {n} ({:.4})", *n as f64 / *visible as f64))
                .collect();
            println!(
                "{name:<17} node {node}: recall {:.4}, missed {missed}: {}",
                1.0 - missed as f64 / *visible as f64,
                parts.join(", ")
            );
        }
    }
}

#[cfg(test)]
mod bed_geometry {
    use corridor_perception::geometry::Vec2;
    use corridor_perception::pipeline::{LocalConfig, LocalPipeline};

    use crate::actors::ActorClass;
    use crate::eval::{learn_roi, scan_point};
    use crate::render::{RenderOptions, Renderer};
    use crate::scenario::{ScenarioSpec, Scene};
    use crate::site::Site;

    /// `DIAG_BED=node,seed,a-b`: per frame, the bed's candidates in the
    /// true bed's frame (along its length, across it; the bed spans ±1.05 m
    /// and ±0.5 m): the returns' extent, the placed centre's error, and where
    /// the sensor and the other people are in that frame. `DIAG_BEDPTS=1`
    /// adds the bed's own returns by the cluster that took them.
    /// `cargo test -p corridor-sim --release bed_pieces -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn bed_pieces() {
        let spec = std::env::var("DIAG_BED").unwrap_or_else(|_| "1,2,8-20".into());
        let v: Vec<&str> = spec.split(',').collect();
        let (n, seed): (usize, u64) = (v[0].parse().unwrap(), v[1].parse().unwrap());
        let (a, b) = v[2].split_once('-').unwrap();
        let site = Site::hospital_hall();
        let renderer = Renderer::new(
            Scene::build(
                site.clone(),
                ScenarioSpec::named("three-people-bed", seed).unwrap(),
            )
            .unwrap(),
            RenderOptions::default(),
        );
        let rig = renderer.rig(n);
        let roi = learn_roi(&site, rig, 10, seed).unwrap();
        let pipe = LocalPipeline {
            geometry: rig.geometry.clone(),
            lidar_to_map: rig.lidar_to_map,
            roi,
            config: LocalConfig::default(),
        };
        let sensor = rig.lidar_to_map.translation.xy();
        for k in a.parse::<u64>().unwrap()..=b.parse::<u64>().unwrap() {
            let nf = renderer.node_frame(n, k);
            let pts: Vec<_> = nf.points.iter().map(scan_point).collect();
            let out = pipe.process(&pts);
            let truth = renderer.ground_truth(k);
            let Some(bed) = truth.iter().find(|a| a.class == ActorClass::Bed) else {
                continue;
            };
            let (u, w) = (
                Vec2::from_angle(bed.yaw_rad),
                Vec2::from_angle(bed.yaw_rad).perp(),
            );
            let local = |p: Vec2| ((p - bed.position).dot(u), (p - bed.position).dot(w));
            let s = local(sensor);
            println!(
                "-- k {k} bed v {:.2} m/s, sensor at ({:.1}, {:.1})",
                bed.velocity_mps.norm(),
                s.0,
                s.1
            );
            for o in truth.iter().filter(|o| o.class != ActorClass::Bed) {
                let p = local(o.position);
                if p.0.abs() < 3.0 && p.1.abs() < 3.0 {
                    println!("   person {} at ({:5.2}, {:5.2})", o.id, p.0, p.1);
                }
            }
            if std::env::var("DIAG_BEDPTS").is_ok() {
                // the bed's own returns in the ROI, by the cluster that took
                // them (-1: noise): how many, of how many in the cluster,
                // their height, rings and extent in the bed's frame
                struct Part {
                    n: usize,
                    z_m: (f64, f64),
                    along_m: (f64, f64),
                    across_m: (f64, f64),
                    rings: std::collections::BTreeSet<u16>,
                }
                let widen = |r: &mut (f64, f64), v: f64| *r = (r.0.min(v), r.1.max(v));
                let mut parts: std::collections::BTreeMap<i32, Part> = Default::default();
                for (i, p) in nf.points.iter().enumerate() {
                    let q = rig.lidar_to_map.apply(pts[i].position);
                    if p.ground_truth_id != bed.id || !pipe.roi.keep(q) {
                        continue;
                    }
                    let empty = (f64::INFINITY, f64::NEG_INFINITY);
                    let e = parts.entry(out.labels[i]).or_insert(Part {
                        n: 0,
                        z_m: empty,
                        along_m: empty,
                        across_m: empty,
                        rings: Default::default(),
                    });
                    let (a, w) = local(q.xy());
                    e.n += 1;
                    widen(&mut e.z_m, q.z);
                    widen(&mut e.along_m, a);
                    widen(&mut e.across_m, w);
                    e.rings.insert(p.ring);
                }
                for (label, e) in &parts {
                    let total = out.labels.iter().filter(|l| *l == label).count();
                    println!(
                        "   bed returns in cluster {label}: {} of its {total}, z [{:.2}, {:.2}] along [{:5.2}, {:5.2}] across [{:5.2}, {:5.2}] rings {:?}",
                        e.n,
                        e.z_m.0,
                        e.z_m.1,
                        e.along_m.0,
                        e.along_m.1,
                        e.across_m.0,
                        e.across_m.1,
                        e.rings
                    );
                }
            }
            for c in &out.candidates {
                let pl = local(c.position);
                if pl.0.abs() > 3.0 || pl.1.abs() > 3.0 {
                    continue;
                }
                let (mut e0, mut e1, mut f0, mut f1) = (
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                );
                for &i in &c.point_indices {
                    let q = rig.lidar_to_map.apply(pts[i as usize].position).xy();
                    let (x, y) = local(q);
                    e0 = e0.min(x);
                    e1 = e1.max(x);
                    f0 = f0.min(y);
                    f1 = f1.max(y);
                }
                println!(
                    "   cand {:4} pts z<={:.2} {}x{:.2}: along [{e0:5.2}, {e1:5.2}] across [{f0:5.2}, {f1:5.2}] placed at ({:5.2}, {:5.2})",
                    c.points,
                    c.z_max_m,
                    if c.measurement(&pipe.config.large).class
                        == corridor_perception::tracking::TrackClass::Bed
                    {
                        "BED "
                    } else {
                        "    "
                    },
                    c.length_m,
                    pl.0,
                    pl.1
                );
            }
        }
    }
}
