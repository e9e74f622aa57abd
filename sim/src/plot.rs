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
