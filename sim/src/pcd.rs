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

/// Points read from a PCD file: position and, when the file has it, ring.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PcdPoints {
    pub xyz: Vec<[f64; 3]>,
    pub ring: Option<Vec<u16>>,
}

/// Why a PCD file cannot be read.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("PCD: {0}")]
pub struct PcdError(String);

/// Reads a PCD v0.7 file (`DATA ascii` or `DATA binary`; fields x, y, z
/// required, ring optional, any others skipped).
///
/// # Errors
/// On a malformed header, missing fields, truncated data, or
/// `binary_compressed` data.
pub fn read_pcd(bytes: &[u8]) -> Result<PcdPoints, PcdError> {
    let err = |m: String| PcdError(m);
    let mut pos = 0;
    let mut fields: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<char> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut points = None;
    let mut data = None;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_owned();
        pos = (end + 1).min(bytes.len());
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split_whitespace();
        let key = parts.next().unwrap_or("");
        let rest: Vec<&str> = parts.collect();
        let nums = |v: &[&str]| -> Result<Vec<usize>, PcdError> {
            v.iter()
                .map(|x| {
                    x.parse::<usize>()
                        .map_err(|_| err(format!("`{x}` in {key} is not a number")))
                })
                .collect()
        };
        match key {
            "FIELDS" => fields = rest.iter().map(|s| (*s).to_owned()).collect(),
            "SIZE" => sizes = nums(&rest)?,
            "TYPE" => {
                types = rest
                    .iter()
                    .map(|s| s.chars().next().unwrap_or('?'))
                    .collect()
            }
            "COUNT" => counts = nums(&rest)?,
            "POINTS" => points = Some(nums(&rest)?.first().copied().unwrap_or(0)),
            "DATA" => {
                data = Some(rest.first().copied().unwrap_or("").to_owned());
                break;
            }
            _ => {}
        }
    }
    let data = data.ok_or_else(|| err("no DATA line".into()))?;
    let n = points.ok_or_else(|| err("no POINTS line".into()))?;
    if counts.is_empty() {
        counts = vec![1; fields.len()];
    }
    if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
        return Err(err("FIELDS, SIZE, TYPE and COUNT differ in length".into()));
    }
    let find = |name: &str| fields.iter().position(|f| f == name);
    let (ix, iy, iz) = match (find("x"), find("y"), find("z")) {
        (Some(x), Some(y), Some(z)) => (x, y, z),
        _ => {
            return Err(err(format!(
                "fields x, y, z are required, found {fields:?}"
            )));
        }
    };
    let iring = find("ring");
    let mut out = PcdPoints {
        xyz: Vec::with_capacity(n),
        ring: iring.map(|_| Vec::with_capacity(n)),
    };
    match data.as_str() {
        "ascii" => {
            let text = String::from_utf8_lossy(&bytes[pos..]);
            let mut lines = text.lines().filter(|l| !l.trim().is_empty());
            for k in 0..n {
                let line = lines
                    .next()
                    .ok_or_else(|| err(format!("only {k} of {n} points")))?;
                let vals: Vec<f64> = line
                    .split_whitespace()
                    .map(|v| {
                        v.parse::<f64>()
                            .map_err(|_| err(format!("point {k}: `{v}` is not a number")))
                    })
                    .collect::<Result<_, _>>()?;
                let at = |f: usize| -> Result<f64, PcdError> {
                    let off: usize = counts[..f].iter().sum();
                    vals.get(off)
                        .copied()
                        .ok_or_else(|| err(format!("point {k} has too few values")))
                };
                out.xyz.push([at(ix)?, at(iy)?, at(iz)?]);
                if let (Some(r), Some(v)) = (iring, out.ring.as_mut()) {
                    v.push(at(r)? as u16);
                }
            }
        }
        "binary" => {
            let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
            let body = &bytes[pos..];
            if body.len() < stride * n {
                return Err(err(format!(
                    "binary data holds {} bytes, {n} points need {}",
                    body.len(),
                    stride * n
                )));
            }
            let offset = |f: usize| -> usize {
                sizes[..f]
                    .iter()
                    .zip(&counts[..f])
                    .map(|(s, c)| s * c)
                    .sum()
            };
            let read = |rec: &[u8], f: usize| -> Result<f64, PcdError> {
                let o = offset(f);
                let b = &rec[o..o + sizes[f]];
                Ok(match (types[f], sizes[f]) {
                    ('F', 4) => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    ('F', 8) => {
                        f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
                    }
                    ('U', 1) => f64::from(b[0]),
                    ('U', 2) => f64::from(u16::from_le_bytes([b[0], b[1]])),
                    ('U', 4) => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    ('I', 2) => f64::from(i16::from_le_bytes([b[0], b[1]])),
                    ('I', 4) => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    (t, s) => {
                        return Err(err(format!(
                            "field {} has unsupported type {t}{s}",
                            fields[f]
                        )));
                    }
                })
            };
            for k in 0..n {
                let rec = &body[k * stride..(k + 1) * stride];
                out.xyz
                    .push([read(rec, ix)?, read(rec, iy)?, read(rec, iz)?]);
                if let (Some(r), Some(v)) = (iring, out.ring.as_mut()) {
                    v.push(read(rec, r)? as u16);
                }
            }
        }
        other => {
            return Err(err(format!(
                "DATA {other} is not supported (ascii or binary)"
            )));
        }
    }
    Ok(out)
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
        let back = read_pcd(&out).unwrap();
        assert_eq!(back.xyz, vec![[1.0, -2.0, 0.5]; 2]);
        assert_eq!(back.ring, Some(vec![7, 7]));
    }

    #[test]
    fn ascii_pcd_and_clear_errors() {
        let text = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n";
        let p = read_pcd(text).unwrap();
        assert_eq!(p.xyz, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(p.ring, None);
        let e = |b: &[u8]| read_pcd(b).unwrap_err().to_string();
        assert_eq!(
            e(b"FIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n"),
            "PCD: fields x, y, z are required, found [\"x\", \"y\"]"
        );
        assert_eq!(
            e(b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n"),
            "PCD: DATA binary_compressed is not supported (ascii or binary)"
        );
        assert!(
            e(b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 9\nDATA binary\n\x00")
                .contains("9 points need 108")
        );
    }
}
