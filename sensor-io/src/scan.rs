//! From a cloud as a driver wrote it to a scan in corridor's conventions:
//! rings numbered in elevation order (0 = lowest, as the clustering's
//! Δθ table expects), azimuth and range per return, no invalid returns.
//!
//! - A `ring` field is kept, but its order is checked against elevation:
//!   drivers that number beams top-down (Ouster) are reversed.
//! - Without one (organized or not), the ring is the nearest of the
//!   geometry's ring elevations to the return's own elevation.
//! - Returns that are not finite, or outside the geometry's range limits
//!   (the zeros of an organized cloud's empty cells among them), are dropped
//!   and counted.

use std::f64::consts::TAU;

use corridor_perception::geometry::LidarGeometry;

use crate::msgs::CloudPoint;

/// One return in the LiDAR frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPoint {
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    pub intensity: f32,
    /// Elevation order, 0 = lowest ring.
    pub ring: u16,
    /// [0, 2π).
    pub azimuth_rad: f32,
    pub range_m: f32,
    /// Relative to the cloud's stamp, 0 when the cloud has no time field.
    pub time_offset_s: f32,
}

/// Where the ring indices came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum RingSource {
    /// The cloud's ring field, already in elevation order.
    Field,
    /// The cloud's ring field, numbered top-down: reversed.
    FieldReversed,
    /// Recovered from each return's elevation.
    Elevation,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    pub points: Vec<ScanPoint>,
    pub ring_source: RingSource,
    /// Returns left out (not finite, or outside the range limits).
    pub dropped: usize,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScanError {
    #[error(
        "the cloud has ring {ring}, but the {model} geometry has {rings} rings: configure the node's LiDAR model"
    )]
    RingOutOfRange {
        ring: u16,
        model: String,
        rings: usize,
    },
    #[error("LiDAR geometry: {0}")]
    Geometry(String),
}

fn elevation(p: &CloudPoint) -> f64 {
    let (x, y, z) = (f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m));
    z.atan2(x.hypot(y))
}

/// Index of the ring elevation nearest `e`.
fn nearest_ring(elevations: &[f64], e: f64) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, &r) in elevations.iter().enumerate() {
        let d = (r - e).abs();
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

/// Converts a cloud's points (LiDAR frame) into a scan of `geometry`.
///
/// # Errors
/// When the geometry is invalid or the cloud's ring field does not fit it.
pub fn to_scan(points: &[CloudPoint], geometry: &LidarGeometry) -> Result<Scan, ScanError> {
    geometry.validate().map_err(ScanError::Geometry)?;
    let rings = geometry.rings();
    let valid = |p: &CloudPoint| {
        let r = f64::from(p.x_m)
            .hypot(f64::from(p.y_m))
            .hypot(f64::from(p.z_m));
        r.is_finite() && r >= geometry.min_range_m && r <= geometry.max_range_m
    };
    let kept: Vec<&CloudPoint> = points.iter().filter(|p| valid(p)).collect();
    let has_ring = kept.iter().all(|p| p.ring.is_some()) && !kept.is_empty();
    let ring_source = if has_ring {
        if let Some(bad) = kept
            .iter()
            .filter_map(|p| p.ring)
            .find(|&r| usize::from(r) >= rings)
        {
            return Err(ScanError::RingOutOfRange {
                ring: bad,
                model: geometry.model.clone(),
                rings,
            });
        }
        // Mean elevation per ring; their order against the ring index.
        let mut sum = vec![(0.0, 0_u32); rings];
        for p in &kept {
            let s = &mut sum[usize::from(p.ring.unwrap_or(0))];
            s.0 += elevation(p);
            s.1 += 1;
        }
        let means: Vec<(f64, f64)> = sum
            .iter()
            .enumerate()
            .filter(|(_, s)| s.1 > 0)
            .map(|(i, s)| (i as f64, s.0 / f64::from(s.1)))
            .collect();
        let (mut up, mut down) = (0, 0);
        for w in means.windows(2) {
            if w[1].1 > w[0].1 {
                up += 1;
            } else {
                down += 1;
            }
        }
        if down > up {
            RingSource::FieldReversed
        } else {
            RingSource::Field
        }
    } else {
        RingSource::Elevation
    };
    let out = kept
        .iter()
        .map(|p| {
            let ring = match ring_source {
                RingSource::Field => p.ring.unwrap_or(0),
                RingSource::FieldReversed => (rings - 1) as u16 - p.ring.unwrap_or(0),
                RingSource::Elevation => {
                    nearest_ring(&geometry.ring_elevations_rad, elevation(p)) as u16
                }
            };
            let (x, y, z) = (f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m));
            ScanPoint {
                x_m: p.x_m,
                y_m: p.y_m,
                z_m: p.z_m,
                intensity: p.intensity,
                ring,
                azimuth_rad: y.atan2(x).rem_euclid(TAU) as f32,
                range_m: x.hypot(y).hypot(z) as f32,
                time_offset_s: p.time_offset_s.unwrap_or(0.0) as f32,
            }
        })
        .collect();
    Ok(Scan {
        points: out,
        ring_source,
        dropped: points.len() - kept.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One return per ring of a VLP-16 at 5 m, azimuth 30°.
    fn column(ring_of: impl Fn(usize) -> Option<u16>) -> Vec<CloudPoint> {
        let g = LidarGeometry::vlp16();
        g.ring_elevations_rad
            .iter()
            .enumerate()
            .map(|(i, &e)| {
                let (r, az) = (5.0_f64, 30.0_f64.to_radians());
                CloudPoint {
                    x_m: (r * e.cos() * az.cos()) as f32,
                    y_m: (r * e.cos() * az.sin()) as f32,
                    z_m: (r * e.sin()) as f32,
                    intensity: i as f32,
                    ring: ring_of(i),
                    time_offset_s: Some(0.001),
                }
            })
            .collect()
    }

    #[test]
    fn rings_from_field_reversed_field_or_elevation_agree() {
        let g = LidarGeometry::vlp16();
        let field = to_scan(&column(|i| Some(i as u16)), &g).unwrap();
        let reversed = to_scan(&column(|i| Some(15 - i as u16)), &g).unwrap();
        let recovered = to_scan(&column(|_| None), &g).unwrap();
        assert_eq!(field.ring_source, RingSource::Field);
        assert_eq!(reversed.ring_source, RingSource::FieldReversed);
        assert_eq!(recovered.ring_source, RingSource::Elevation);
        let rings = |s: &Scan| s.points.iter().map(|p| p.ring).collect::<Vec<_>>();
        assert_eq!(rings(&field), (0..16).collect::<Vec<u16>>());
        assert_eq!(rings(&reversed), rings(&field));
        assert_eq!(rings(&recovered), rings(&field));
        let p = field.points[3];
        assert!((f64::from(p.azimuth_rad) - 30.0_f64.to_radians()).abs() < 1e-6);
        assert!((p.range_m - 5.0).abs() < 1e-5);
        assert!((p.time_offset_s - 0.001).abs() < 1e-9);
    }

    #[test]
    fn invalid_returns_are_dropped_and_bad_rings_refused() {
        let g = LidarGeometry::vlp16();
        let mut pts = column(|i| Some(i as u16));
        pts[0].x_m = f32::NAN;
        pts[1] = CloudPoint {
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.0,
            ..pts[1]
        };
        let s = to_scan(&pts, &g).unwrap();
        assert_eq!((s.points.len(), s.dropped), (14, 2));
        let err = to_scan(&column(|i| Some(i as u16 + 16)), &g).unwrap_err();
        assert!(err.to_string().contains("16 rings"), "{err}");
    }
}
