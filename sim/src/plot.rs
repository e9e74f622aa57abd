//! A bird's-eye SVG of one frame: floor plan, nodes, every node's LiDAR
//! returns between floor and ceiling (in `map`), and the ground-truth boxes.

use std::fmt::Write as _;

use corridor_perception::geometry::{Vec2, Vec3};

use crate::actors::ActorClass;
use crate::render::Renderer;

/// Pixels per metre.
const SCALE: f64 = 40.0;
const MARGIN_M: f64 = 1.0;
/// Points outside this height band (floor, ceiling) are not drawn.
const BAND_M: (f64, f64) = (0.08, 2.3);

fn color(id: u32) -> String {
    // distinct hues by golden-ratio steps
    let h = (f64::from(id) * 137.508) % 360.0;
    format!("hsl({h:.0},70%,45%)")
}

/// The SVG text of frame `k`.
#[must_use]
pub fn frame_svg(renderer: &Renderer, k: u64) -> String {
    let site = &renderer.scene.site;
    let mut pts: Vec<Vec2> = site
        .walls
        .iter()
        .flat_map(|w| [Vec2::new(w.from[0], w.from[1]), Vec2::new(w.to[0], w.to[1])])
        .collect();
    pts.extend(site.nodes.iter().map(|n| Vec2::new(n.x_m, n.y_m)));
    let min_x = pts.iter().map(|p| p.x).fold(f64::INFINITY, f64::min) - MARGIN_M;
    let max_x = pts.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max) + MARGIN_M;
    let min_y = pts.iter().map(|p| p.y).fold(f64::INFINITY, f64::min) - MARGIN_M;
    let max_y = pts.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max) + MARGIN_M;
    let (w, h) = ((max_x - min_x) * SCALE, (max_y - min_y) * SCALE);
    // map y up → SVG y down
    let px = |p: Vec2| ((p.x - min_x) * SCALE, (max_y - p.y) * SCALE);

    let frame = renderer.frame(k);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#fbfbf8"/>"##);
    for a in &site.walkable {
        let (x0, y1) = px(Vec2::new(a.min[0], a.min[1]));
        let (x1, y0) = px(Vec2::new(a.max[0], a.max[1]));
        let _ = writeln!(
            s,
            r##"<rect x="{x0:.1}" y="{y0:.1}" width="{:.1}" height="{:.1}" fill="#eef4ee"/>"##,
            x1 - x0,
            y1 - y0
        );
    }
    for node in &frame.nodes {
        let cfg = site
            .node(&node.node_id)
            .expect("frame nodes come from the site");
        let to_map = cfg.lidar_to_map();
        for p in node.points.iter().step_by(2) {
            let m = to_map.apply(Vec3::new(
                f64::from(p.x_m),
                f64::from(p.y_m),
                f64::from(p.z_m),
            ));
            if m.z < BAND_M.0 || m.z > BAND_M.1 {
                continue;
            }
            let (x, y) = px(m.xy());
            let fill = if p.ground_truth_id == 0 {
                "#9a9a9a".to_owned()
            } else {
                color(p.ground_truth_id)
            };
            let _ = writeln!(
                s,
                r#"<circle cx="{x:.1}" cy="{y:.1}" r="1.1" fill="{fill}"/>"#
            );
        }
    }
    for wall in &site.walls {
        let (x0, y0) = px(Vec2::new(wall.from[0], wall.from[1]));
        let (x1, y1) = px(Vec2::new(wall.to[0], wall.to[1]));
        let _ = writeln!(
            s,
            r##"<line x1="{x0:.1}" y1="{y0:.1}" x2="{x1:.1}" y2="{y1:.1}" stroke="#333" stroke-width="4"/>"##
        );
    }
    for p in &site.pillars {
        let (x, y) = px(Vec2::new(p.center[0], p.center[1]));
        let _ = writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="{:.1}" fill="#555"/>"##,
            p.radius_m * SCALE
        );
    }
    for a in &frame.ground_truth {
        let f = Vec2::from_angle(a.yaw_rad) * (a.length_m / 2.0);
        let l = Vec2::from_angle(a.yaw_rad).perp() * (a.width_m / 2.0);
        let corners = [
            a.position + f + l,
            a.position + f - l,
            a.position - f - l,
            a.position - f + l,
        ];
        let poly: Vec<String> = corners
            .iter()
            .map(|c| {
                let (x, y) = px(*c);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let dash = if a.class == ActorClass::Person {
            ""
        } else {
            r#" stroke-dasharray="6 3""#
        };
        let _ = writeln!(
            s,
            r#"<polygon points="{}" fill="none" stroke="{}" stroke-width="2"{dash}/>"#,
            poly.join(" "),
            color(a.id)
        );
        let (x, y) = px(a.position + f * 1.6);
        let _ = writeln!(
            s,
            r##"<text x="{x:.1}" y="{y:.1}" fill="#111">{}</text>"##,
            a.id
        );
    }
    for n in &site.nodes {
        let o = Vec2::new(n.x_m, n.y_m);
        let tip = o + Vec2::from_angle(n.yaw_rad) * 0.6;
        let side = Vec2::from_angle(n.yaw_rad).perp() * 0.3;
        let poly: Vec<String> = [tip, o + side, o - side]
            .iter()
            .map(|c| {
                let (x, y) = px(*c);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let _ = writeln!(s, r##"<polygon points="{}" fill="#c03"/>"##, poly.join(" "));
        let (x, y) = px(o + Vec2::new(0.0, 0.5));
        let _ = writeln!(
            s,
            r##"<text x="{x:.1}" y="{y:.1}" fill="#c03">{}</text>"##,
            n.id
        );
    }
    let _ = writeln!(
        s,
        r##"<text x="8" y="16" fill="#111">{} · seed {} · frame {k} · t = {:.1} s · grey: background returns, colour: returns on object id, boxes: ground truth</text>"##,
        renderer.scene.spec.name,
        renderer.scene.spec.seed,
        renderer.time_s(k)
    );
    s.push_str("</svg>\n");
    s
}

/// One colour per series (a scenario, a seed set), in turn.
const COLOURS: [&str; 6] = ["#c03", "#36c", "#393", "#c80", "#639", "#088"];

/// Table III as a picture (`corridor eval delay --svg`): precision, recall
/// and Avg. DE against the mean delay, one panel each; one colour per
/// scenario, the baseline dashed and delay-aware solid. Each panel's value
/// axis spans its own values (precision and recall sit near 1, and their
/// differences are small), so read the axis labels, not the heights.
#[must_use]
pub fn table3_svg(rows: &[crate::eval_delay::DelayRow]) -> String {
    const PANEL_W: f64 = 300.0;
    const PANEL_H: f64 = 240.0;
    const LEFT: f64 = 70.0;
    const TOP: f64 = 50.0;
    const GAP: f64 = 40.0;
    type Metric = fn(&crate::eval_delay::DelayRow) -> f64;
    let metrics: [(&str, Metric); 3] = [
        ("precision", |r| r.precision),
        ("recall", |r| r.recall),
        ("Avg. DE (m)", |r| r.avg_de_m),
    ];
    let mut scenarios: Vec<&str> = Vec::new();
    for r in rows {
        if !scenarios.contains(&r.scenario.as_str()) {
            scenarios.push(&r.scenario);
        }
    }
    // a recording's scenario is its file name: any character
    let names: Vec<String> = scenarios.iter().map(|n| xml_escape(n)).collect();
    let mut delays: Vec<f64> = rows.iter().map(|r| r.delay_ms).collect();
    delays.sort_by(f64::total_cmp);
    delays.dedup();
    let max_delay = delays.last().copied().unwrap_or(1.0).max(1.0);
    let width = LEFT + 3.0 * PANEL_W + 2.0 * GAP + 20.0;
    let legend_y = TOP + PANEL_H + 50.0;
    let height = legend_y + 20.0 * (scenarios.len() as f64 + 1.0).max(2.0);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/>"#
    );
    let sd = rows.first().map_or(0.0, |r| r.sd_ms);
    let _ = write!(
        s,
        r#"<text x="{:.1}" y="22" text-anchor="middle" font-size="14">Cooperative perception under delay (Table III): baseline vs delay-aware, delay ± {sd} ms</text>"#,
        width / 2.0
    );
    for (p, (label, get)) in metrics.iter().enumerate() {
        let x0 = LEFT + p as f64 * (PANEL_W + GAP);
        let values: Vec<f64> = rows.iter().map(get).filter(|v| v.is_finite()).collect();
        let (lo, hi) = value_range(&values, *label == "Avg. DE (m)");
        let x = |d: f64| x0 + PANEL_W * d / (max_delay * 1.1);
        let y = |v: f64| TOP + PANEL_H * (1.0 - (v - lo) / (hi - lo));
        let _ = write!(
            s,
            r##"<rect x="{x0:.1}" y="{TOP}" width="{PANEL_W}" height="{PANEL_H}" fill="none" stroke="#999"/><text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="13">{label}</text>"##,
            x0 + PANEL_W / 2.0,
            TOP - 8.0
        );
        for k in 0..=4 {
            let v = lo + (hi - lo) * f64::from(k) / 4.0;
            let digits = if hi - lo < 0.01 { 4 } else { 3 };
            let _ = write!(
                s,
                r##"<line x1="{x0:.1}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end">{v:.digits$}</text>"##,
                x0 + PANEL_W,
                x0 - 5.0,
                y(v) + 4.0,
                yy = y(v),
            );
        }
        for &d in &delays {
            let _ = write!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{d}</text>"#,
                x(d),
                TOP + PANEL_H + 16.0
            );
        }
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">mean delay (ms)</text>"#,
            x0 + PANEL_W / 2.0,
            TOP + PANEL_H + 32.0
        );
        for (c, (scenario, name)) in scenarios.iter().zip(&names).enumerate() {
            let colour = COLOURS[c % COLOURS.len()];
            for (method, dash) in [
                ("baseline", r#" stroke-dasharray="6 4""#),
                ("delay-aware", ""),
            ] {
                let mut pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.scenario == *scenario && r.method == method)
                    .map(|r| (r.delay_ms, get(r)))
                    .filter(|(_, v)| v.is_finite())
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let line: Vec<String> = pts
                    .iter()
                    .map(|&(d, v)| format!("{:.1},{:.1}", x(d), y(v)))
                    .collect();
                let _ = write!(
                    s,
                    r#"<polyline class="series" data-scenario="{name}" data-method="{method}" data-metric="{label}" points="{}" fill="none" stroke="{colour}" stroke-width="2"{dash}/>"#,
                    line.join(" ")
                );
                for &(d, v) in &pts {
                    let fill = if method == "baseline" {
                        "white"
                    } else {
                        colour
                    };
                    let _ = write!(
                        s,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="3.5" fill="{fill}" stroke="{colour}"><title>{name}, {method}, {d} ms: {v:.4}</title></circle>"#,
                        x(d),
                        y(v)
                    );
                }
            }
        }
    }
    for (c, name) in names.iter().enumerate() {
        let colour = COLOURS[c % COLOURS.len()];
        let yy = legend_y + 20.0 * c as f64;
        let _ = write!(
            s,
            r#"<line x1="{LEFT}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="{colour}" stroke-width="2"/><text x="{:.1}" y="{:.1}">{name}</text>"#,
            LEFT + 30.0,
            LEFT + 38.0,
            yy + 4.0
        );
    }
    let (lx, ly) = (LEFT + PANEL_W + GAP, legend_y);
    for (k, (dash, what)) in [
        (r#" stroke-dasharray="6 4""#, "baseline (lists as received)"),
        ("", "delay-aware (predicted from capture)"),
    ]
    .into_iter()
    .enumerate()
    {
        let yy = ly + 20.0 * k as f64;
        let _ = write!(
            s,
            r##"<line x1="{lx:.1}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="#333" stroke-width="2"{dash}/><text x="{:.1}" y="{:.1}">{what}</text>"##,
            lx + 30.0,
            lx + 38.0,
            yy + 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}

/// One `eval delay --json` file's differences for [`differences_svg`].
#[derive(Debug, Clone)]
pub struct DifferenceSet {
    /// What the legend calls it (e.g. "seeds 1–32, gate 0.5 m").
    pub label: String,
    pub comparisons: Vec<crate::paired::Comparison>,
}

/// The differences under Table III as a picture (`corridor eval
/// differences`): delay-aware − baseline with its 95 % interval, one panel
/// per metric, one row per (scenario, delay), one colour per set (a seed set
/// or a gate: one `eval delay --json` file each). A filled point is beyond
/// noise, an open one within it. Each panel's axis spans zero and every
/// interval; precision and recall read in units of 10⁻⁴.
#[must_use]
pub fn differences_svg(sets: &[DifferenceSet]) -> String {
    use crate::paired::{Metric, Verdict};
    const PANEL_W: f64 = 280.0;
    const LEFT: f64 = 190.0;
    const TOP: f64 = 76.0;
    const GAP: f64 = 30.0;
    const LANE_H: f64 = 12.0;
    // the (scenario, delay) rows, in the order the files give them
    let row_of = |cells: &[(&str, f64)], c: &crate::paired::Comparison| {
        cells
            .iter()
            .position(|&(n, d)| n == c.scenario && d.to_bits() == c.delay_ms.to_bits())
    };
    let mut cells: Vec<(&str, f64)> = Vec::new();
    for c in sets.iter().flat_map(|s| &s.comparisons) {
        if row_of(&cells, c).is_none() {
            cells.push((&c.scenario, c.delay_ms));
        }
    }
    let row_h = LANE_H * sets.len().max(1) as f64 + 8.0;
    let plot_h = row_h * cells.len().max(1) as f64;
    let width = LEFT + 3.0 * PANEL_W + 2.0 * GAP + 20.0;
    let legend_y = TOP + plot_h + 48.0;
    let height = legend_y + 18.0 * (sets.len() as f64 + 1.0);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/>"#
    );
    let _ = write!(
        s,
        r#"<text x="{:.1}" y="22" text-anchor="middle" font-size="14">Delay-aware − baseline, 95 % intervals (filled: beyond noise; open: within it)</text>"#,
        width / 2.0
    );
    for (r, &(scenario, delay_ms)) in cells.iter().enumerate() {
        let y0 = TOP + row_h * r as f64;
        if r % 2 == 1 {
            let _ = write!(
                s,
                r##"<rect x="{:.1}" y="{y0:.1}" width="{:.1}" height="{row_h:.1}" fill="#f4f4f4"/>"##,
                LEFT - 180.0,
                width - LEFT + 170.0
            );
        }
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{} · {delay_ms} ms</text>"#,
            LEFT - 10.0,
            y0 + row_h / 2.0 + 4.0,
            xml_escape(scenario)
        );
    }
    for (p, metric) in Metric::ALL.into_iter().enumerate() {
        let x0 = LEFT + p as f64 * (PANEL_W + GAP);
        let (unit, title) = match metric {
            Metric::Precision => (1e4, "precision (×10⁻⁴)"),
            Metric::Recall => (1e4, "recall (×10⁻⁴)"),
            Metric::AvgDeM => (1.0, "Avg. DE (m)"),
        };
        let better = if metric.higher_is_better() {
            "delay-aware better →"
        } else {
            "← delay-aware better"
        };
        let of = |c: &&crate::paired::Comparison| c.metric == metric;
        let values: Vec<f64> = sets
            .iter()
            .flat_map(|set| set.comparisons.iter().filter(of))
            .flat_map(|c| [c.ci_low, c.ci_high, c.difference])
            .filter(|v| v.is_finite())
            .map(|v| v * unit)
            .chain([0.0])
            .collect();
        let (lo, hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let pad = ((hi - lo) * 0.08).max(if unit > 1.0 { 0.5 } else { 0.005 });
        let (lo, hi) = (lo - pad, hi + pad);
        let x = |v: f64| x0 + PANEL_W * (v * unit - lo) / (hi - lo);
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="13">{title}</text><text x="{:.1}" y="{:.1}" text-anchor="middle" fill="#555">{better}</text>"##,
            x0 + PANEL_W / 2.0,
            TOP - 26.0,
            x0 + PANEL_W / 2.0,
            TOP - 10.0
        );
        let step = nice_step((hi - lo) / 6.0);
        let decimals = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        let mut t = (lo / step).ceil() * step;
        while t <= hi {
            let xx = x0 + PANEL_W * (t - lo) / (hi - lo);
            let label = if t.abs() < step * 1e-6 {
                "0".to_owned()
            } else {
                // a minus sign, not a hyphen
                format!("{t:+.decimals$}").replacen('-', "−", 1)
            };
            let _ = write!(
                s,
                r##"<line x1="{xx:.1}" y1="{TOP}" x2="{xx:.1}" y2="{:.1}" stroke="#ddd"/><text x="{xx:.1}" y="{:.1}" text-anchor="middle">{label}</text>"##,
                TOP + plot_h,
                TOP + plot_h + 16.0
            );
            t += step;
        }
        let _ = write!(
            s,
            r##"<rect x="{x0:.1}" y="{TOP}" width="{PANEL_W}" height="{plot_h:.1}" fill="none" stroke="#999"/><line class="zero" x1="{z:.1}" y1="{TOP}" x2="{z:.1}" y2="{:.1}" stroke="#333"/>"##,
            TOP + plot_h,
            z = x(0.0)
        );
        for (i, set) in sets.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            for c in set.comparisons.iter().filter(of) {
                let Some(r) = row_of(&cells, c) else {
                    continue;
                };
                if ![c.ci_low, c.ci_high, c.difference]
                    .iter()
                    .all(|v| v.is_finite())
                {
                    continue;
                }
                let y = TOP + row_h * r as f64 + 4.0 + LANE_H * (i as f64 + 0.5);
                let fill = if matches!(c.verdict, Verdict::Better | Verdict::Worse) {
                    colour
                } else {
                    "white"
                };
                let _ = write!(
                    s,
                    r#"<g class="interval" data-set="{i}" data-scenario="{}" data-delay="{}" data-metric="{}" data-verdict="{}"><line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{colour}" stroke-width="2"/><circle cx="{:.1}" cy="{y:.1}" r="3.5" fill="{fill}" stroke="{colour}"/><title>{}: {}, {} ms, {}: {:+.2} [{:+.2}, {:+.2}] {}</title></g>"#,
                    xml_escape(&c.scenario),
                    c.delay_ms,
                    metric.name(),
                    c.verdict.name(),
                    x(c.ci_low),
                    x(c.ci_high),
                    x(c.difference),
                    xml_escape(&set.label),
                    xml_escape(&c.scenario),
                    c.delay_ms,
                    title,
                    c.difference * unit,
                    c.ci_low * unit,
                    c.ci_high * unit,
                    c.verdict.name()
                );
            }
        }
    }
    for (i, set) in sets.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let yy = legend_y + 18.0 * i as f64;
        let _ = write!(
            s,
            r#"<line x1="{LEFT}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="{colour}" stroke-width="2"/><circle cx="{:.1}" cy="{yy:.1}" r="3.5" fill="{colour}" stroke="{colour}"/><text x="{:.1}" y="{:.1}">{}</text>"#,
            LEFT + 30.0,
            LEFT + 15.0,
            LEFT + 38.0,
            yy + 4.0,
            xml_escape(&set.label)
        );
    }
    s.push_str("</svg>\n");
    s
}

/// 1, 2 or 5 times a power of ten, at least `raw` (> 0).
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10_f64.powf(raw.log10().floor());
    let f = raw / p;
    p * if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    }
}

/// `text` as XML character data or an attribute value.
fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// A value axis for `values`: from 0 for a distance (`from_zero`), else
/// around the values with a margin, never above 1 for a ratio that reaches
/// it; never empty.
fn value_range(values: &[f64], from_zero: bool) -> (f64, f64) {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if from_zero {
        return (0.0, (hi * 1.1).max(1e-3));
    }
    let margin = ((hi - lo) * 0.1).max(5e-4);
    let top = if hi <= 1.0 {
        (hi + margin).min(1.0)
    } else {
        hi + margin
    };
    let bottom = lo - margin;
    if top - bottom < 1e-3 {
        (top - 1e-3, top)
    } else {
        (bottom, top)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval_delay::DelayRow;

    fn row(scenario: &str, delay_ms: f64, method: &str, avg_de_m: f64) -> DelayRow {
        DelayRow {
            scenario: scenario.into(),
            delay_ms,
            sd_ms: 8.0,
            method: method.into(),
            precision: 0.998,
            recall: 0.99 - delay_ms * 1e-5,
            avg_de_m,
            mota: 0.98,
            idf1: 0.99,
            switches: 0,
        }
    }

    #[test]
    fn table_iii_draws_a_line_per_scenario_method_and_metric() {
        let mut rows = Vec::new();
        for scenario in ["nine-people", "four-people"] {
            for d in [50.0, 100.0, 150.0] {
                rows.push(row(scenario, d, "baseline", 0.05 + d / 1000.0));
                rows.push(row(scenario, d, "delay-aware", 0.04));
            }
        }
        let svg = table3_svg(&rows);
        let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
        let series: Vec<_> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("series"))
            .collect();
        assert_eq!(series.len(), 2 * 2 * 3);
        let ys = |scenario: &str, method: &str, metric: &str| -> Vec<f64> {
            let line = series
                .iter()
                .find(|n| {
                    n.attribute("data-scenario") == Some(scenario)
                        && n.attribute("data-method") == Some(method)
                        && n.attribute("data-metric") == Some(metric)
                })
                .expect("the series");
            line.attribute("points")
                .unwrap()
                .split(' ')
                .map(|p| p.split_once(',').unwrap().1.parse().unwrap())
                .collect()
        };
        // the baseline's error grows with the delay (up the page), delay-aware's stays
        let base = ys("four-people", "baseline", "Avg. DE (m)");
        assert_eq!(base.len(), 3);
        assert!(base[0] > base[1] && base[1] > base[2], "{base:?}");
        let aware = ys("four-people", "delay-aware", "Avg. DE (m)");
        assert!(
            aware.windows(2).all(|w| (w[0] - w[1]).abs() < 1e-9),
            "{aware:?}"
        );
        // an error 0.04 m sits lower on the page than 0.10 m
        assert!(aware[0] > base[0], "{aware:?} vs {base:?}");
        // every point says its value
        assert_eq!(
            doc.descendants()
                .filter(|n| n.has_tag_name("title"))
                .count(),
            2 * 2 * 3 * 3
        );
        assert!(
            svg.contains("nine-people, baseline, 150 ms: 0.2000"),
            "{svg}"
        );
    }

    fn comparison(
        scenario: &str,
        delay_ms: f64,
        metric: crate::paired::Metric,
        (difference, ci_low, ci_high): (f64, f64, f64),
    ) -> crate::paired::Comparison {
        let verdict = crate::paired::verdict(metric, ci_low, ci_high, false);
        crate::paired::Comparison {
            scenario: scenario.into(),
            delay_ms,
            metric,
            baseline: 0.99,
            delay_aware: 0.99 + difference,
            difference,
            ci_low,
            ci_high,
            verdict,
        }
    }

    #[test]
    fn differences_draw_an_interval_per_set_cell_and_metric_on_the_side_of_zero_it_lies() {
        use crate::paired::Metric;
        let cells = [
            ("nine-people", 50.0),
            ("nine-people", 150.0),
            ("ward <3>", 50.0),
        ];
        // set 0: precision and recall within noise, Avg. DE better (lower)
        // set 1: precision and recall better, Avg. DE better
        let set = |label: &str, shift: f64| DifferenceSet {
            label: label.into(),
            comparisons: cells
                .iter()
                .flat_map(|&(n, d)| {
                    [
                        comparison(n, d, Metric::Precision, (shift, shift - 2e-4, shift + 2e-4)),
                        comparison(n, d, Metric::Recall, (shift, shift - 2e-4, shift + 2e-4)),
                        comparison(n, d, Metric::AvgDeM, (-0.1, -0.11, -0.09)),
                    ]
                })
                .collect(),
        };
        let svg = differences_svg(&[set("seeds 1–32, gate 0.5 m", 0.0), set("gate 0.3 m", 5e-4)]);
        let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
        let intervals: Vec<_> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("interval"))
            .collect();
        assert_eq!(intervals.len(), 2 * 3 * 3);
        let zeros: Vec<f64> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("zero"))
            .map(|n| n.attribute("x1").unwrap().parse().unwrap())
            .collect();
        assert_eq!(zeros.len(), 3, "a zero line per panel");
        for g in &intervals {
            let panel = ["precision", "recall", "avg_de_m"]
                .iter()
                .position(|m| g.attribute("data-metric") == Some(*m))
                .unwrap();
            let zero = zeros[panel];
            let line = g.children().find(|n| n.has_tag_name("line")).unwrap();
            let circle = g.children().find(|n| n.has_tag_name("circle")).unwrap();
            let at = |n: roxmltree::Node<'_, '_>, a: &str| -> f64 {
                n.attribute(a).unwrap().parse().unwrap()
            };
            let (x1, x2, cx) = (at(line, "x1"), at(line, "x2"), at(circle, "cx"));
            assert!(x1 < cx && cx < x2, "the point inside its interval");
            let open = circle.attribute("fill") == Some("white");
            match (g.attribute("data-set"), panel) {
                (_, 2) => assert!(x2 < zero && !open, "lower error: left of zero, filled"),
                (Some("0"), _) => assert!(
                    x1 < zero && zero < x2 && open,
                    "within noise: open, across zero"
                ),
                _ => assert!(zero < x1 && !open, "better: right of zero, filled"),
            }
        }
        // every row is labelled, a recording's name escaped
        assert!(svg.contains("ward &lt;3&gt; · 50 ms"), "{svg}");
        assert!(
            intervals
                .iter()
                .any(|g| g.attribute("data-scenario") == Some("ward <3>"))
        );
        assert!(svg.contains("seeds 1–32, gate 0.5 m"));
    }

    #[test]
    fn axis_steps_are_one_two_or_five_times_a_power_of_ten() {
        for (raw, step) in [
            (0.3, 0.5),
            (1.2, 2.0),
            (7.0, 10.0),
            (40.0, 50.0),
            (1e-3, 1e-3),
        ] {
            assert!(
                (nice_step(raw) - step).abs() < step * 1e-9,
                "{raw}: {}",
                nice_step(raw)
            );
        }
        assert!((nice_step(0.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_recordings_file_name_is_escaped() {
        let name = r#"ward <3> & "night".bag"#;
        let rows = [
            row(name, 50.0, "baseline", 0.1),
            row(name, 50.0, "delay-aware", 0.04),
        ];
        let svg = table3_svg(&rows);
        let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
        assert!(
            doc.descendants()
                .any(|n| n.attribute("data-scenario") == Some(name)),
            "{svg}"
        );
    }

    #[test]
    fn a_value_axis_is_never_empty_and_a_ratio_stays_at_most_one() {
        let (lo, hi) = value_range(&[], false);
        assert!(lo.abs() < 1e-12 && (hi - 1.0).abs() < 1e-12, "{lo} {hi}");
        let (lo, hi) = value_range(&[1.0, 1.0], false);
        assert!(hi <= 1.0 && hi - lo >= 1e-3 - 1e-12, "{lo} {hi}");
        let (lo, hi) = value_range(&[0.95, 0.99], false);
        assert!(lo < 0.95 && (0.99..=1.0).contains(&hi), "{lo} {hi}");
        assert!(value_range(&[0.1, 0.2], true).0.abs() < 1e-12);
    }
}
