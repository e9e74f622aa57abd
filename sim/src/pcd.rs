//! PCD (Point Cloud Library) files with fields `x y z intensity ring`, for
//! checking scans against other tools.

use std::io::Write;

use crate::lidar::LidarPoint;

/// Writes `points` as a binary PCD v0.7 (x y z intensity as float32, ring as
/// uint16), unorganized (HEIGHT 1), in the `lidar` frame.
///
/// # Errors
/// When writing fails.
pub fn write_pcd(mut out: impl Write, points: &[LidarPoint]) -> std::io::Result<()> {
    let n = points.len();
    write!(
        out,
        "# .PCD v0.7 - Point Cloud Data file format\n\
         VERSION 0.7\n\
         FIELDS x y z intensity ring\n\
         SIZE 4 4 4 4 2\n\
         TYPE F F F F U\n\
         COUNT 1 1 1 1 1\n\
         WIDTH {n}\n\
         HEIGHT 1\n\
         VIEWPOINT 0 0 0 1 0 0 0\n\
         POINTS {n}\n\
         DATA binary\n"
    )?;
    let mut buf = Vec::with_capacity(n * 18);
    for p in points {
        for v in [p.x_m, p.y_m, p.z_m, p.intensity] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&p.ring.to_le_bytes());
    }
    out.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_payload_have_the_declared_size() {
        let p = LidarPoint {
            x_m: 1.0,
            y_m: -2.0,
            z_m: 0.5,
            intensity: 40.0,
            ring: 7,
            azimuth_rad: 0.0,
            range_m: 2.3,
            ground_truth_id: 0,
        };
        let mut out = Vec::new();
        write_pcd(&mut out, &[p, p]).unwrap();
        let text_end = out.windows(12).position(|w| w == b"DATA binary\n").unwrap() + 12;
        assert_eq!(out.len() - text_end, 2 * 18);
        let header = std::str::from_utf8(&out[..text_end]).unwrap();
        assert!(header.contains("FIELDS x y z intensity ring\n") && header.contains("POINTS 2\n"));
        assert_eq!(&out[text_end..text_end + 4], &1.0_f32.to_le_bytes());
        assert_eq!(&out[text_end + 16..text_end + 18], &7_u16.to_le_bytes());
    }
}
