//! Ground-truth labels of a recording, as frame → objects (id and floor
//! position in `map`), from two formats:
//!
//! - the CSV of `corridor metrics` (`frame,id,x,y`, metres in `map`);
//! - CVAT XML exports ("CVAT for video 1.1" tracks, or "CVAT for images 1.1"
//!   with a `track_id` attribute) of oriented boxes drawn on bird's-eye-view
//!   images, as the paper's dataset is labelled. A BEV image is placed in
//!   `map` like a map_server map: `origin` is the map position of its
//!   lower-left corner and `resolution` metres per pixel, so pixel (u, v)
//!   lies at (origin.x + u·res, origin.y + (height − v)·res). A box's centre
//!   is the object's position (its rotation turns it about the centre, so
//!   the centre is the same either way).
//!
//! Frame numbers are the scans' order in the recording (0 = first scan).

use std::collections::BTreeMap;

use corridor_perception::metrics::{Labeled, parse_frame_table};

/// frame → the labelled objects.
pub type Labels = BTreeMap<u64, Vec<Labeled>>;

/// Where a BEV image lies in `map`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevGeometry {
    pub resolution_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
}

/// One CVAT box with its class, before placement.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelBox {
    pub frame: u64,
    pub track_id: u64,
    pub label: String,
    pub centre_px: [f64; 2],
    pub rotation_deg: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LabelError {
    #[error("CSV: {0}")]
    Csv(#[from] corridor_perception::metrics::CsvError),
    #[error("XML: {0}")]
    Xml(String),
    #[error("CVAT: {0}")]
    Cvat(String),
    #[error("BEV geometry: resolution {0} m/px must be > 0 and finite")]
    Resolution(f64),
}

/// Reads a `frame,id,x,y` CSV.
///
/// # Errors
/// As `corridor metrics`: a wrong header or a malformed row, by line.
pub fn from_csv(text: &str) -> Result<Labels, LabelError> {
    Ok(parse_frame_table(text)?)
}

/// An attribute's text, or an error naming the element and attribute.
fn attr<'a>(n: roxmltree::Node<'a, '_>, name: &str) -> Result<&'a str, LabelError> {
    n.attribute(name).ok_or_else(|| {
        LabelError::Cvat(format!(
            "<{}> at byte {} has no `{name}`",
            n.tag_name().name(),
            n.range().start
        ))
    })
}

fn attr_f64(n: roxmltree::Node<'_, '_>, name: &str) -> Result<f64, LabelError> {
    let v = attr(n, name)?;
    match v.trim().parse::<f64>() {
        Ok(f) if f.is_finite() => Ok(f),
        _ => Err(LabelError::Cvat(format!(
            "`{name}=\"{v}\"` is not a finite number"
        ))),
    }
}

fn attr_u64(n: roxmltree::Node<'_, '_>, name: &str) -> Result<u64, LabelError> {
    let v = attr(n, name)?;
    v.trim()
        .parse()
        .map_err(|_| LabelError::Cvat(format!("`{name}=\"{v}\"` is not a non-negative integer")))
}

fn centre(b: roxmltree::Node<'_, '_>) -> Result<[f64; 2], LabelError> {
    let (x0, y0) = (attr_f64(b, "xtl")?, attr_f64(b, "ytl")?);
    let (x1, y1) = (attr_f64(b, "xbr")?, attr_f64(b, "ybr")?);
    Ok([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
}

fn rotation(b: roxmltree::Node<'_, '_>) -> Result<f64, LabelError> {
    if b.attribute("rotation").is_some() {
        attr_f64(b, "rotation")
    } else {
        Ok(0.0)
    }
}

/// The boxes of a CVAT XML export and the BEV image height (pixels).
///
/// # Errors
/// Not XML, not a CVAT export, a box without a track id or with bad numbers.
pub fn cvat_boxes(xml: &str) -> Result<(Vec<LabelBox>, u64), LabelError> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| LabelError::Xml(e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "annotations" {
        return Err(LabelError::Cvat(format!(
            "the root element is <{}>, not <annotations>",
            root.tag_name().name()
        )));
    }
    let mut boxes = Vec::new();
    let mut height: Option<u64> = None;
    // Video export: <meta><task><original_size><height>…
    if let Some(h) = root
        .descendants()
        .find(|n| n.has_tag_name("original_size"))
        .and_then(|n| n.children().find(|c| c.has_tag_name("height")))
        .and_then(|n| n.text())
    {
        height = h.trim().parse().ok();
    }
    for track in root.children().filter(|n| n.has_tag_name("track")) {
        let id = attr_u64(track, "id")?;
        let label = track.attribute("label").unwrap_or_default().to_owned();
        for b in track.children().filter(|n| n.has_tag_name("box")) {
            // CVAT writes a box with outside="1" where the track ends.
            if b.attribute("outside") == Some("1") {
                continue;
            }
            boxes.push(LabelBox {
                frame: attr_u64(b, "frame")?,
                track_id: id,
                label: label.clone(),
                centre_px: centre(b)?,
                rotation_deg: rotation(b)?,
            });
        }
    }
    for image in root.children().filter(|n| n.has_tag_name("image")) {
        let frame = attr_u64(image, "id")?;
        let h = attr_u64(image, "height")?;
        if height.is_some_and(|known| known != h) {
            return Err(LabelError::Cvat("BEV images of different heights".into()));
        }
        height = Some(h);
        for b in image.children().filter(|n| n.has_tag_name("box")) {
            let track = b
                .children()
                .find(|a| a.has_tag_name("attribute") && a.attribute("name") == Some("track_id"))
                .and_then(|a| a.text())
                .ok_or_else(|| {
                    LabelError::Cvat(format!(
                        "a box of image {frame} has no track_id attribute (identities are needed for IDF1; export as \"CVAT for video\" or add the attribute)"
                    ))
                })?;
            boxes.push(LabelBox {
                frame,
                track_id: track.trim().parse().map_err(|_| {
                    LabelError::Cvat(format!("track_id `{track}` is not an integer"))
                })?,
                label: b.attribute("label").unwrap_or_default().to_owned(),
                centre_px: centre(b)?,
                rotation_deg: rotation(b)?,
            });
        }
    }
    let height = height.ok_or_else(|| {
        LabelError::Cvat("no image height (<original_size> or <image height>)".into())
    })?;
    Ok((boxes, height))
}

/// Reads a CVAT XML export into labels placed by `bev`; `keep` picks the
/// labels (classes) to evaluate.
///
/// # Errors
/// As [`cvat_boxes`], or a bad BEV geometry, or one track twice in a frame.
pub fn from_cvat(
    xml: &str,
    bev: &BevGeometry,
    keep: impl Fn(&str) -> bool,
) -> Result<Labels, LabelError> {
    if !(bev.resolution_m.is_finite() && bev.resolution_m > 0.0) {
        return Err(LabelError::Resolution(bev.resolution_m));
    }
    let (boxes, height) = cvat_boxes(xml)?;
    let mut labels = Labels::new();
    for b in boxes.iter().filter(|b| keep(&b.label)) {
        let rows = labels.entry(b.frame).or_default();
        if rows.iter().any(|r| r.id == b.track_id) {
            return Err(LabelError::Cvat(format!(
                "track {} appears twice in frame {}",
                b.track_id, b.frame
            )));
        }
        rows.push(Labeled {
            id: b.track_id,
            x_m: bev.origin_x_m + b.centre_px[0] * bev.resolution_m,
            y_m: bev.origin_y_m + (height as f64 - b.centre_px[1]) * bev.resolution_m,
        });
    }
    Ok(labels)
}

/// Writes labels as a CVAT for video 1.1 export of `box_m`-sized BEV boxes
/// (for tests and for loading corridor's tracks into CVAT to correct them).
#[must_use]
pub fn to_cvat_video(
    labels: &Labels,
    bev: &BevGeometry,
    width_px: u64,
    height_px: u64,
    label: &str,
    box_m: f64,
    rotation_deg: f64,
) -> String {
    let mut tracks: BTreeMap<u64, Vec<(u64, f64, f64)>> = BTreeMap::new();
    for (frame, rows) in labels {
        for r in rows {
            let u = (r.x_m - bev.origin_x_m) / bev.resolution_m;
            let v = height_px as f64 - (r.y_m - bev.origin_y_m) / bev.resolution_m;
            tracks.entry(r.id).or_default().push((*frame, u, v));
        }
    }
    let half = box_m / bev.resolution_m / 2.0;
    let mut out = format!(
        "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<annotations>\n  <version>1.1</version>\n  <meta><task><original_size><width>{width_px}</width><height>{height_px}</height></original_size></task></meta>\n"
    );
    for (id, boxes) in &tracks {
        out.push_str(&format!(
            "  <track id=\"{id}\" label=\"{label}\" source=\"corridor\">\n"
        ));
        for (frame, u, v) in boxes {
            out.push_str(&format!(
                "    <box frame=\"{frame}\" keyframe=\"1\" outside=\"0\" occluded=\"0\" xtl=\"{:.6}\" ytl=\"{:.6}\" xbr=\"{:.6}\" ybr=\"{:.6}\" rotation=\"{rotation_deg}\" z_order=\"0\"></box>\n",
                u - half,
                v - half,
                u + half,
                v + half
            ));
        }
        out.push_str("  </track>\n");
    }
    out.push_str("</annotations>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const BEV: BevGeometry = BevGeometry {
        resolution_m: 0.05,
        origin_x_m: -10.0,
        origin_y_m: -5.0,
    };

    #[test]
    fn cvat_images_and_video_exports_place_box_centres_in_map() {
        let images = r#"<annotations><version>1.1</version>
            <image id="0" name="bev_0.png" width="400" height="200">
              <box label="person" xtl="10" ytl="20" xbr="30" ybr="40" rotation="45"><attribute name="track_id">7</attribute></box>
              <box label="bed" xtl="100" ytl="100" xbr="140" ybr="120"><attribute name="track_id">8</attribute></box>
            </image>
            <image id="1" name="bev_1.png" width="400" height="200"/>
          </annotations>"#;
        let l = from_cvat(images, &BEV, |c| c == "person").unwrap();
        assert_eq!(l.len(), 1, "frame 1 has no person: no entry");
        let p = l[&0][0];
        assert_eq!(p.id, 7);
        assert!((p.x_m - (-10.0 + 20.0 * 0.05)).abs() < 1e-12);
        assert!((p.y_m - (-5.0 + (200.0 - 30.0) * 0.05)).abs() < 1e-12);
        assert_eq!(from_cvat(images, &BEV, |_| true).unwrap()[&0].len(), 2);

        // The video writer's output reads back to the same positions.
        let video = to_cvat_video(&l, &BEV, 400, 200, "person", 0.6, 30.0);
        let back = from_cvat(&video, &BEV, |_| true).unwrap();
        assert_eq!(back[&0].len(), 1);
        assert!((back[&0][0].x_m - p.x_m).abs() < 1e-6 && (back[&0][0].y_m - p.y_m).abs() < 1e-6);
    }

    #[test]
    fn bad_exports_are_named() {
        let no_id = r#"<annotations><image id="0" width="4" height="4"><box label="person" xtl="0" ytl="0" xbr="1" ybr="1"/></image></annotations>"#;
        assert!(
            from_cvat(no_id, &BEV, |_| true)
                .unwrap_err()
                .to_string()
                .contains("track_id")
        );
        assert!(
            from_cvat("<nope/>", &BEV, |_| true)
                .unwrap_err()
                .to_string()
                .contains("<annotations>")
        );
        assert!(matches!(
            from_cvat("not xml", &BEV, |_| true),
            Err(LabelError::Xml(_))
        ));
        let bad_bev = BevGeometry {
            resolution_m: 0.0,
            ..BEV
        };
        assert!(matches!(
            from_cvat(no_id, &bad_bev, |_| true),
            Err(LabelError::Resolution(_))
        ));
        let nan = r#"<annotations><track id="1" label="person"><box frame="0" xtl="NaN" ytl="0" xbr="1" ybr="1"/></track><meta><task><original_size><height>4</height></original_size></task></meta></annotations>"#;
        assert!(
            from_cvat(nan, &BEV, |_| true)
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
        assert!(from_csv("frame,id,x\n").is_err());
        assert_eq!(from_csv("frame,id,x,y\n3,1,0.5,2\n").unwrap()[&3][0].id, 1);
    }
}
